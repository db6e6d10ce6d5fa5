"""Wheel group (paper Sec. 2.7, eq. 18).

    T_sma - T_brake - T̂_tire = J_w dω_w/dt + b_w ω_w                        (eq. 18)

Deviation (docs/model.md): T_brake is a friction torque; it is applied as
T_brake · sat(ω_w / ε) (ε = ``V_EPS``) so that it opposes motion and vanishes
continuously at standstill instead of driving the wheel backwards.
"""

from drivesynth.models.detailed import layout as L
from drivesynth.base.jit import njit_leaf


@njit_leaf
def sat(v, eps):
    if v > eps:
        return 1.0
    if v < -eps:
        return -1.0
    return v / eps


@njit_leaf
def t_brake_applied(P, t_brake, omega_w):
    return t_brake * sat(omega_w, P[L.V_EPS])
