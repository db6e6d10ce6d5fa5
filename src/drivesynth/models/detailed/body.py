"""Vehicle body (paper Sec. 2.8, eqs. 24-27).

    T_tire - T_slope - T_air = J_v dω_vehicle/dt                              (eq. 24)
    J_v = M_v R_eff²                                                          (eq. 25)
    T_slope = g M_v R_eff sin(atan(P%/100))                                    (eq. 26)
    T_air = 0.5 ρ C_x A R_eff (R_eff ω_vehicle)² sign(ω_vehicle)              (eq. 27)
    T_roll = c_roll M_v g R_eff sign(ω_vehicle)                               (eq. 23, "Constant")

Deviations (docs/model.md): eq. 26 is the small-angle form g M_v R_eff P%;
the exact sin(atan(P%/100)) is used (0.1 % apart at 5 %).  The sign() of the
rolling friction is regularised as sat(ω/ε) like the brake, so that the
torque is continuous through standstill (the paper sets it to 0 at ω = 0).
"""

import math

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.wheel import sat

__all__ = ["t_air", "t_roll", "t_slope"]


@njit_leaf
def t_slope(P, slope_pct):
    """Slope torque T_slope [N m] at the wheel (eq. 26, exact sin(atan)) for a road slope ``slope_pct`` [%]."""
    q = slope_pct * 0.01
    return P[L.G_ACC] * P[L.M_V] * P[L.R_EFF] * q / math.sqrt(1.0 + q * q)  # sin(atan(q))


@njit_leaf
def t_air(P, omega_v):
    """Aerodynamic drag torque T_air [N m] (eq. 27) at the vehicle speed ``omega_v`` [rad/s]."""
    return P[L.AIR_COEF] * omega_v * abs(omega_v)


@njit_leaf
def t_roll(P, omega_v):
    """Rolling resistance torque T_roll [N m] (eq. 23), sign regularised as sat(ω_v / ε); ``omega_v`` [rad/s]."""
    return P[L.T_ROLL] * sat(omega_v, P[L.V_EPS])
