"""The shaft-torque reference both anti-shuffle designs track: the rigid driveline's wheel torque.

With r = tau_g tau_diff, J_1 = J_e + J_clutch_eq, J_v = J_v_eq, the net engine torque
n = T_e - T_offset - c_e omega_e (c_e = b_e + B_p) and the wheel-side load w = b_v omega_v + T_load,
H_m's twist obeys exactly

    d alpha_t/dt = s,   ds/dt = n / (r J_1) - c T_sma + w / J_v,   c = 1/(r^2 J_1) + 1/J_v,

s = omega_e / r - omega_v the twist rate and T_sma = k alpha_t + b s the wheel (semi-axle) torque.  A rigid,
shuffle-free driveline with the same inertias (ds/dt = s = 0) carries

    T_ref = (J_v r n_dem + r^2 J_1 w) / (J_v + r^2 J_1) = a_n r n_dem + a_w w,
    n_dem = T_e_demand - T_offset - c_e omega_e,   a_n = J_v / (J_v + r^2 J_1),   a_w = 1 - a_n,

the wheel torque under which the vehicle accelerates as the open-loop car with the demanded engine
torque, without the shuffle (at constant speed T_ref = r n_dem).  It is also the quasi-static solution of
H_m with omega_e = r omega_v, so T_e = T_e_demand makes the tracking error zero at steady state.

Two evaluations of the one formula, each rounded as the gain file it feeds stores it:
:func:`rigid_shares` (the LQR: its law and its quasi-static start are written with a_n and a_w) and
:func:`shaft_reference_coefficients` (the MPC: the coefficients of T_ref over its signals).
"""

from __future__ import annotations

import numpy as np

__all__ = ["rigid_shares", "shaft_reference_coefficients"]


def rigid_shares(r: float, J1: float, Jv: float) -> tuple[float, float]:
    """The engine-side and wheel-side shares (a_n, a_w) of the rigid driveline's wheel torque.

    Parameters
    ----------
    r : float
        The overall ratio tau_g tau_diff [-].
    J1 : float
        The engine-side inertia J_e + J_clutch_eq [kg m^2].
    Jv : float
        The vehicle's equivalent inertia at the wheel J_v_eq [kg m^2].

    Returns
    -------
    a_n : float
        J_v / (J_v + r^2 J_1) [-], the share of r n_dem in T_ref.
    a_w : float
        r^2 J_1 / (J_v + r^2 J_1) [-], the share of the wheel-side load w in T_ref.
    """
    a_n = Jv / (Jv + r * r * J1)
    a_w = r * r * J1 / (Jv + r * r * J1)
    return a_n, a_w


def shaft_reference_coefficients(r: float, J1: float, Jv: float, c_e: float, b_v: float,
                                 T_offset: float) -> np.ndarray:
    """The coefficients a of T_ref = a . (T_d, omega_e, omega_v, T_load, 1).

    Parameters
    ----------
    r : float
        The overall ratio tau_g tau_diff [-].
    J1 : float
        The engine-side inertia J_e + J_clutch_eq [kg m^2].
    Jv : float
        The vehicle's equivalent inertia at the wheel J_v_eq [kg m^2].
    c_e : float
        The engine-side viscous friction b_e + B_p [N m s/rad].
    b_v : float
        The wheel-side viscous friction b_v_eq [N m s/rad].
    T_offset : float
        H_m's engine-torque offset [N m].

    Returns
    -------
    ndarray, (5,)
        The coefficients of the demand T_d [-], omega_e [N m s/rad], omega_v [N m s/rad], the road load
        T_load [-] and the constant [N m]; T_ref in N m at the wheel.
    """
    den = Jv + r * r * J1
    return np.array([Jv * r, -Jv * r * c_e, r * r * J1 * b_v, r * r * J1, -Jv * r * T_offset]) / den
