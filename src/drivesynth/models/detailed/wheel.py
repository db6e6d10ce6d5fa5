"""Wheel group (paper Sec. 2.7, eq. 18).

    T_sma - T_brake - T̂_tire = J_w dω_w/dt + b_w ω_w                        (eq. 18)

Deviation (docs/model.md): T_brake is a friction torque; it is applied as
T_brake · sat(ω_w / ε) (ε = ``V_EPS``) so that it opposes motion and vanishes
continuously at standstill instead of driving the wheel backwards.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["sat", "t_brake_applied"]


@njit_leaf
def sat(v, eps):
    """sat(v / eps): v / eps clipped to [-1, 1], the regularised sign of a Coulomb term."""
    if v > eps:
        return 1.0
    if v < -eps:
        return -1.0
    return v / eps


@njit_leaf
def t_brake_applied(P, t_brake, omega_w):
    """The brake torque acting on the wheel [N m]: ``t_brake`` [N m] times sat(ω_w / ε), ``omega_w`` [rad/s]."""
    return t_brake * sat(omega_w, P[L.V_EPS])
