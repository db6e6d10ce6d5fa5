"""Cylinder block on the engine suspensions (paper Sec. 2.4, eqs. 8-9).

    dα_b/dt = ω_b
    T_susp = k_low α_b + B_low ω_b                          |α_b| <= α_1   (Low)
           = k_high (α_b - α_1) + k_low α_1 + B_high ω_b     α_b > α_1     (High2)
           = k_high (α_b + α_1) - k_low α_1 + B_high ω_b     α_b < -α_1    (High1)
    J_b dω_b/dt = -T_susp - τ_i τ_diff T_p                                    (eq. 8, see below)

Deviations (docs/model.md): eq. 8 prints T_susp - T_sma = J_b dω_b/dt, which
with eq. 9's sign makes the mounts a negative spring; the restoring torque
is -T_susp.  The block's reaction is taken as -τ_i τ_diff T_p (the torque the
gearbox output exerts on its housing), which equals the paper's -T_sma in
quasi-static conditions and is the reaction that makes the energy balance
close with the ω_b term of eq. 10.  The text calls this "8-states" but eq. 9
and Fig. 12 define three regimes; three are implemented.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["susp_damping", "t_susp"]


@njit_leaf
def t_susp(P, seg, alpha_b, omega_b):
    """Engine-suspension torque T_susp (eq. 9) [N m] in segment ``seg``: 0 High1, 1 Low, 2 High2.

    ``alpha_b`` [rad], ``omega_b`` [rad/s]: the cylinder block's roll angle and speed.
    """
    a1 = P[L.ALPHA_1]
    if seg == 1:
        return P[L.K_LOW] * alpha_b + P[L.B_LOW] * omega_b
    if seg == 2:
        return P[L.K_HIGH] * (alpha_b - a1) + P[L.K_LOW] * a1 + P[L.B_HIGH] * omega_b
    return P[L.K_HIGH] * (alpha_b + a1) - P[L.K_LOW] * a1 + P[L.B_HIGH] * omega_b


@njit_leaf
def susp_damping(P, seg):
    """Damping of the suspension regime ``seg`` [N m s/rad]: B_low in Low, B_high otherwise (eq. 9)."""
    if seg == 1:
        return P[L.B_LOW]
    return P[L.B_HIGH]
