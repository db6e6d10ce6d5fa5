"""Clutch plate (paper Sec. 2.2): FSM Open / Slip / Close (Fig. 8).

    T_clutch^max = μ_s n_s (2π/3) (R_ext³ - R_int³) P_clutch                   (eq. 3)
    Close: T_clutch = (T_e - T_fric) J_clutch/(J_clutch+J_e)
                      + T_springs J_e/(J_clutch+J_e)                           (eq. 4)
    Slip:  T_clutch = μ_d(ω_e - ω_clutch) n_s (2π/3)(R_ext³ - R_int³) P_clutch
                      sign(ω_e - ω_clutch)                                     (eq. 5)
    Open:  T_clutch = 0
    T_clutch - T_springs = J_clutch dω_clutch/dt                              (eq. 6)

Deviation (docs/model.md): eqs. 3 and 5 print an extra factor 1/3 after
(2π/3); the uniform-pressure friction torque of an annular face is
μ P (2π/3)(R_ext³ - R_int³), which is what is implemented.

Guards: Close -> Slip when |T_clutch(eq. 4)| > T_clutch^max (1 + band); Slip ->
Close when ω_e - ω_clutch crosses zero and |T_clutch(eq. 4)| <= T_clutch^max (1 + band),
otherwise the slip restarts in the direction of that torque (which then exceeds the
kinetic torque, since μ_s >= μ_d(0), so the slip grows and the guard cannot refire at
once).  The same threshold on both sides is what keeps the FSM from chattering at the
edge of the capacity; ``band`` (``clutch.stick_band``) lets a locked clutch carry up
to (1 + band) times its static capacity.  Lock-up merges the two inertias conserving
angular momentum.  P_clutch = 0 -> Open.
"""

from drivesynth.models.detailed import layout as L
from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed.crankshaft import interp1
from drivesynth.models.detailed.wheel import sat

SLIP_EPS = 1e-3  # rad/s: regularisation of sign() while the clutch FSM is frozen by chatter


@njit_leaf
def mu_d(P, slip_speed):
    """Kinetic friction coefficient μ_d(|ω_e - ω_clutch|) (Fig. 9 table)."""
    n = int(P[L.MU_N])
    off = int(P[L.MU_OFF])
    return interp1(P, off, off + n, n, abs(slip_speed))


@njit_leaf
def t_clutch_max(P, p_clutch):
    """Static torque capacity T_clutch^max [N m] (eq. 3)."""
    return P[L.MU_S] * P[L.CLUTCH_CAP] * p_clutch


@njit_leaf
def t_clutch_slip(P, p_clutch, slip_speed, slip_sign):
    """Slipping clutch torque (eq. 5); the sign is the FSM's slip direction.

    ``slip_sign == 0`` marks a clutch whose FSM was frozen after chatter (see
    hybrid.py): sign() is then regularised as sat(slip / SLIP_EPS), so the
    friction still opposes the actual slip until the next sample.
    """
    s = slip_sign
    if s == 0.0:
        s = sat(slip_speed, SLIP_EPS)
    return mu_d(P, slip_speed) * P[L.CLUTCH_CAP] * p_clutch * s


@njit_leaf
def t_clutch_locked(P, t_e, t_fr, t_springs):
    """Torque the locked clutch must carry (eq. 4)."""
    je = P[L.J_E]
    jc = P[L.J_CLUTCH]
    return ((t_e - t_fr) * jc + t_springs * je) / (jc + je)
