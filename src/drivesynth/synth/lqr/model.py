"""The LQR's design models on H_m: the shuffle subsystem, the augmented discrete design model and its
weights, the Kalman filter, and the closed loop the design is checked on."""

from __future__ import annotations

import numpy as np

from drivesynth.synth.common.discrete import zoh
from drivesynth.synth.common.kalman import estimator_model, steady_state_gain
from drivesynth.synth.lqr.settings import LqrSettings

__all__ = ["closed_loop_matrix", "kalman_design", "lqr_design_model", "lqr_weights", "shuffle_model"]


def shuffle_model(rm, gear: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The continuous shuffle subsystem (alpha_t, s) of H_m in gear ``gear``, input dT = T_e - T_e_demand.

    Derived from ``rm.statespace(gear)``: move the engine friction (b_e + B_p) omega_e into the
    input and b_v omega_v into the load, change variables to (alpha_t, s, omega_v); the first two
    rows then no longer depend on omega_v (checked) and are the subsystem.

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    gear : int
        The forward gear 1..N.

    Returns
    -------
    A : ndarray, (2, 2)
        The state matrix of (alpha_t [rad], s [rad/s]) [1/s].
    B : ndarray, (2, 1)
        The input matrix of dT [N m].
    info : dict
        ``ratio`` r [-], ``k`` [N m/rad], ``b`` [N m s/rad], ``c`` = 1/(r^2 J_1) + 1/J_v [1/(kg m^2)] and
        ``coupling_residual``, the rigid-body speed's relative weight in the subsystem (0 up to rounding).
    """
    ss = rm.statespace(gear)
    A, B = np.asarray(ss.A, float), np.asarray(ss.B, float)
    gm = rm.gear_model(gear)
    r = gm.ratio
    Af = A + np.outer(B[:, 0], [0.0, rm.b_e + rm.B_p, 0.0]) + np.outer(B[:, 1], [0.0, 0.0, -rm.b_v_eq])
    T = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 / r, -1.0], [0.0, 0.0, 1.0]])
    Ti = np.linalg.inv(T)
    At = T @ Af @ Ti
    Bt = T @ B
    scale = np.max(np.abs(At[:2, :2]))
    coupling = float(np.max(np.abs(At[:2, 2])) / scale)
    if coupling > 1e-12:  # a bug in H_m or here, not a user error
        raise RuntimeError(f"gear {gear}: the rigid-body speed does not decouple from the twist ({coupling:.2e})")
    info = {"ratio": r, "k": gm.k, "b": gm.b,
            "c": 1.0 / (r * r * rm.J_1) + 1.0 / rm.J_v_eq, "coupling_residual": coupling}
    return At[:2, :2].copy(), Bt[:2, :1].copy(), info


def lqr_design_model(rm, gear: int, dt: float):
    """The discrete augmented design model z = (eps, s, x_i), z+ = A z + B dT.

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    gear : int
        The forward gear 1..N.
    dt : float
        The sample time [s].

    Returns
    -------
    A : ndarray, (3, 3)
        [[Ad, 0], [-dt k, -dt b, 1]]: the shuffle subsystem by zero-order hold and the integral of the
        tracking error e = -(k eps + b s) [N m s].
    B : ndarray, (3, 1)
        [Bd; 0], the input dT = T_e - T_e_demand [N m].
    info : dict
        :func:`shuffle_model`'s info with the continuous ``A_continuous`` and ``B_continuous``.
    """
    A2, B2, info = shuffle_model(rm, gear)
    Ad, Bd = zoh(A2, B2, dt)
    k, b = info["k"], info["b"]
    A = np.zeros((3, 3))
    A[:2, :2] = Ad
    A[2] = [-dt * k, -dt * b, 1.0]
    B = np.zeros((3, 1))
    B[:2] = Bd
    return A, B, {**info, "A_continuous": A2, "B_continuous": B2}


def lqr_weights(st: LqrSettings, k: float, b: float, gear: int) -> tuple[np.ndarray, np.ndarray]:
    """Q on z = (eps, s, x_i) and R on dT from the Bryson maxima of the [lqr] settings.

    Parameters
    ----------
    st : LqrSettings
        The design settings.
    k : float
        The gear's shaft stiffness [N m/rad].
    b : float
        The gear's shaft damping [N m s/rad].
    gear : int
        The forward gear 1..N whose maxima apply (a maximum given as a list has one per forward gear).

    Returns
    -------
    Q : ndarray, (3, 3)
        q_s s^2 + q_e e^2 + q_i x_i^2 with e = -(k eps + b s) and q = 1 / max^2.
    R : ndarray, (1, 1)
        1 / torque_max^2 [1/(N m)^2].
    """
    mx = st.lqr.maxima(gear)
    q_s = 1.0 / mx["twist_rate_max"] ** 2
    q_e = 1.0 / mx["error_max"] ** 2
    q_i = 1.0 / mx["integral_max"] ** 2
    c_s = np.array([0.0, 1.0, 0.0])
    c_e = np.array([-k, -b, 0.0])        # e = T_ref - T_sma = -(k eps + b s)
    c_i = np.array([0.0, 0.0, 1.0])
    Q = q_s * np.outer(c_s, c_s) + q_e * np.outer(c_e, c_e) + q_i * np.outer(c_i, c_i)
    R = np.array([[1.0 / mx["torque_max"] ** 2]])
    return Q, R


def kalman_design(rm, gear: int, st: LqrSettings) -> dict:
    """The steady-state Kalman filter of gear ``gear`` (:mod:`drivesynth.synth.common.kalman`).

    Process noise in physical units: sigma_engine_torque on the engine-torque input (held over the
    sample) and sigma_load_torque^2 dt per sample on the road load's random walk; measurement noise
    sigma_omega_e, sigma_omega_v ([kalman] settings).

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    gear : int
        The forward gear 1..N.
    st : LqrSettings
        The design settings (``design.dt`` [s], [kalman]).

    Returns
    -------
    dict
        ``Phi`` (4, 4), ``Gamma`` (4, 1) of T_e [N m], ``C`` (2, 4): the discrete estimator model of
        x_e = (alpha_t, omega_e, omega_v, T_load); ``G`` (4, 2) the noise input, ``Qn`` (2, 2) [N m^2] and
        ``Rn`` (2, 2) [(rad/s)^2] the noise covariances, ``P`` the prior covariance, ``M`` (4, 2) the
        filter gain and ``L`` = Phi M the predictor gain.
    """
    dt = st.design.dt
    ss = rm.statespace(gear)
    Ad, Bd = zoh(np.asarray(ss.A, float), np.asarray(ss.B, float), dt)
    Phi, g_u, _, C = estimator_model(Ad, Bd, rm.T_offset)
    Gamma = g_u.reshape(4, 1)
    G = np.zeros((4, 2))
    G[:, 0] = Gamma[:, 0]
    G[3, 1] = 1.0
    kf = st.kalman
    Qn = np.diag([kf.sigma_engine_torque ** 2, kf.sigma_load_torque ** 2 * dt])
    Rn = np.diag([kf.sigma_omega_e ** 2, kf.sigma_omega_v ** 2])
    P, M = steady_state_gain(Phi, C, G @ Qn @ G.T, Rn, where=f"kalman (gear {gear})",
                             fix="change the [kalman] noise levels")
    return {"Phi": Phi, "Gamma": Gamma, "C": C, "G": G, "Qn": Qn, "Rn": Rn, "P": P, "M": M, "L": Phi @ M}


def closed_loop_matrix(rm, gear: int, ctrl: dict, dt: float) -> np.ndarray:
    """The discrete closed loop of H_m (zero-order hold, gear ``gear``) and the controller.

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    gear : int
        The forward gear 1..N.
    ctrl : dict
        The law's matrices ``A``, ``B``, ``C``, ``D``, ``E`` in this gear.
    dt : float
        The sample time [s].

    Returns
    -------
    ndarray, (8, 8)
        The state matrix of (alpha_t, omega_e, omega_v, x_c), inputs held at zero.
    """
    ss = rm.statespace(gear)
    Phi, Gam = zoh(np.asarray(ss.A, float), np.asarray(ss.B, float)[:, :1], dt)
    Cp = np.asarray(ss.C, float)
    Ac, Bc, Cc, Dc, Ec = (np.asarray(ctrl[k], float) for k in "ABCDE")
    Dy = Dc[:, :2]
    Ec = Ec.reshape(-1, 1)
    top = np.hstack([Phi + Gam @ Dy @ Cp, Gam @ Cc])
    bot = np.hstack([Bc[:, :2] @ Cp + Ec @ Dy @ Cp, Ac + Ec @ Cc])
    return np.vstack([top, bot])
