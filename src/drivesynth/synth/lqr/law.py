"""The whole LQR law as the matrices of one gear-scheduled linear controller.

x_c = (x_p (4), x_u), v = (omega_e, omega_v, T_e_demand, one):
u = C x_c + D v, x_c+ = A x_c + B v + E u_applied (the compiled loop's
:class:`~drivesynth.sim.controllers.LinearController`).
"""

from __future__ import annotations

import numpy as np

from drivesynth.synth.common.reference import rigid_shares
from drivesynth.synth.lqr.settings import LqrSettings

__all__ = ["controller_matrices", "passthrough_matrices"]


def controller_matrices(rm, gear: int, K: np.ndarray, kf: dict, st: LqrSettings) -> dict:
    """A, B, C, D, E of the whole law (filter, reference, LQR, integrator, offsets) in gear ``gear``.

    The filter runs in the current-estimate form on the applied torque; the integrator x_u = -K_i x_i
    [N m] integrates the error of the realisable demand (Hanus conditioning with ``lqr.anti_windup``).

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    gear : int
        The forward gear 1..N.
    K : ndarray, (1, 3)
        The LQR gain on z = (eps [rad], s [rad/s], x_i [N m s]), dT = -K z [N m].
    kf : dict
        The gear's Kalman filter (:func:`~drivesynth.synth.lqr.model.kalman_design`).
    st : LqrSettings
        The design settings (``design.dt`` [s], ``lqr.anti_windup`` [-]).

    Returns
    -------
    dict
        ``A`` (5, 5), ``B`` (5, 4), ``C`` (1, 5), ``D`` (1, 4), ``E`` (5,) and ``reference``: the rigid
        shares ``a_n``, ``a_w`` [-] and T_ref = t_x . x_f + t_d T_dem + t_1 (``t_x``, ``t_d``, ``t_1``) [N m].
    """
    gm = rm.gear_model(gear)
    r, k, b = gm.ratio, gm.k, gm.b
    dt = st.design.dt
    gamma = st.lqr.anti_windup
    Phi, Gam, Ce, M = kf["Phi"], kf["Gamma"], kf["C"], kf["M"]
    F = np.eye(4) - M @ Ce
    a_n, a_w = rigid_shares(r, rm.J_1, rm.J_v_eq)
    # T_ref = t_x x_f + t_d T_dem + t_1 one
    t_x = np.array([0.0, -a_n * r * (rm.b_e + rm.B_p), a_w * rm.b_v_eq, a_w])
    t_d = a_n * r
    t_1 = -a_n * r * rm.T_offset
    a_x = np.array([1.0, 0.0, 0.0, 0.0])
    s_x = np.array([0.0, 1.0 / r, -1.0, 0.0])
    h_x = np.array([k, b / r, -b, 0.0])     # T_sma
    K_eps, K_s, K_i = (float(v) for v in np.ravel(K))
    # dT_fb = -K_eps (alpha - T_ref / k) - K_s s  =  G_x x_f + G_d T_dem + G_1
    G_x = -K_eps * (a_x - t_x / k) - K_s * s_x
    G_d = K_eps * t_d / k
    G_1 = K_eps * t_1 / k
    n = 5
    C = np.zeros((1, n))
    C[0, :4] = G_x @ F
    C[0, 4] = 1.0
    D = np.zeros((1, 4))
    D[0, :2] = G_x @ M
    D[0, 2] = 1.0 + G_d
    D[0, 3] = G_1
    # e = T_ref - T_sma = (t_x - h_x) x_f + t_d T_dem + t_1
    e_x = t_x - h_x
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    E = np.zeros(n)
    A[:4, :4] = Phi @ F
    B[:4, :2] = Phi @ M
    B[:4, 3] = -Gam[:, 0] * rm.T_offset
    E[:4] = Gam[:, 0]
    # x_u+ = x_u - K_i dt e(T_dem_r): the integrator sees the realisable demand (Hanus conditioning)
    # T_dem_r = T_dem + gamma (u_applied - u_command) / D_dem, u_command = C x_c + D v, which is the
    # demand that would have given the applied torque; linear in (x_c, v, u_applied).
    c_aw = -K_i * dt * t_d * gamma / D[0, 2]
    A[4, :4] = -K_i * dt * (e_x @ F) - c_aw * C[0, :4]
    A[4, 4] = 1.0 - c_aw * C[0, 4]
    B[4, :2] = -K_i * dt * (e_x @ M) - c_aw * D[0, :2]
    B[4, 2] = -K_i * dt * t_d - c_aw * D[0, 2]
    B[4, 3] = -K_i * dt * t_1 - c_aw * D[0, 3]
    E[4] = c_aw
    return {"A": A, "B": B, "C": C, "D": D, "E": E,
            "reference": {"a_n": a_n, "a_w": a_w, "t_x": t_x, "t_d": t_d, "t_1": t_1}}


def passthrough_matrices() -> dict:
    """The law in neutral, reverse and the gears without a design: T_e = T_e_demand.

    The filter follows the measured speeds with alpha_t = 0, the load estimate is held and the
    integrator is reset.

    Returns
    -------
    dict
        ``A`` (5, 5), ``B`` (5, 4), ``C`` (1, 5), ``D`` (1, 4) = [0, 0, 1, 0], ``E`` (5,).
    """
    n = 5
    A = np.zeros((n, n))
    A[3, 3] = 1.0
    B = np.zeros((n, 4))
    B[1, 0] = 1.0
    B[2, 1] = 1.0
    C = np.zeros((1, n))
    D = np.array([[0.0, 0.0, 1.0, 0.0]])
    return {"A": A, "B": B, "C": C, "D": D, "E": np.zeros(n)}
