"""The MPC design and its gain-file content: per gear the discrete H_m (in contact and with the shaft free
in the backlash gap), the Kalman gains and the shaft-torque reference; the engine-torque tables; and what
``drivesynth design mpc --json`` prints."""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.reduced.reduction import a_matrix
from drivesynth.reduction import reduce
from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.synth.common.discrete import zoh
from drivesynth.synth.common.kalman import estimator_model, steady_state_gain
from drivesynth.synth.common.limits import full_load_table, torque_floor_table
from drivesynth.synth.common.reference import shaft_reference_coefficients
from drivesynth.synth.common.settings import as_settings, settings_source
from drivesynth.synth.gains import vehicle_block
from drivesynth.synth.mpc.layout import DEFAULT_SETTINGS_REL, KIND
from drivesynth.synth.mpc.qp import GearQP
from drivesynth.synth.mpc.settings import Estimator, MPCSettings, settings_from_dict

__all__ = ["design", "design_summary", "gear_content", "kalman_gain", "limits_block"]


def kalman_gain(F, G, H, est: Estimator, scale_xi, where="estimator"):
    """Steady-state Kalman filter gain M (current-estimator form) of an augmented model, in physical units.

    States: the driveline states then the road load (last); H selects the measured states (omega_e,
    omega_v).  Process noise: torque_noise on the engine-torque input, load_noise on the road-load random
    walk; measurement noise omega_e_noise, omega_v_noise.  Solved in scaled coordinates
    (:func:`drivesynth.synth.common.kalman.steady_state_gain`).

    Parameters
    ----------
    F : ndarray, (n, n)
        The discrete state matrix of the augmented model.
    G : ndarray, (n,)
        Its engine-torque input vector (per N m).
    H : ndarray, (2, n)
        Its measurement matrix.
    est : Estimator
        The [estimator] noise levels (N m, rad/s).
    scale_xi : array_like, (n,)
        The scales of the states (rad, rad/s, N m).
    where : str
        What the filter is, for the error messages.

    Returns
    -------
    ndarray, (n, 2)
        The filter gain M in physical units (state units per rad/s).
    """
    n = F.shape[0]
    scale_xi = np.asarray(scale_xi, float)
    S = np.diag(scale_xi)
    Si = np.diag(1.0 / scale_xi)
    Sy = np.diag(H @ scale_xi)
    Fs = Si @ F @ S
    Hs = np.linalg.inv(Sy) @ H @ S
    gs = Si @ G
    dn = np.zeros(n)
    dn[-1] = 1.0 / scale_xi[-1]
    Q = est.torque_noise ** 2 * np.outer(gs, gs) + est.load_noise ** 2 * np.outer(dn, dn)
    R = np.diag([(est.omega_e_noise / Sy[0, 0]) ** 2, (est.omega_v_noise / Sy[1, 1]) ** 2])
    _, Ms = steady_state_gain(Fs, Hs, Q, R, where=where)
    return S @ Ms @ np.linalg.inv(Sy)


def gear_content(rm, g: int, s: MPCSettings) -> dict:
    """The gain-file content of one gear.

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    g : int
        The forward gear 1..N.
    s : MPCSettings
        The design settings.

    Returns
    -------
    dict
        ``ratio`` [-], ``k`` [N m/rad], ``b`` [N m s/rad]; H_m's continuous ``A``, ``B`` and discrete ``Ad``,
        ``Bd`` (inputs T_e - T_offset, T_load), the same with the shaft free (``A_gap``, ``Ad_gap``,
        ``Bd_gap``), the Kalman gains ``kalman_gain`` and ``kalman_gain_gap``, the ``shaft_reference``
        coefficients and the open-loop ``shuffle_hz`` [Hz].
    """
    dt = s.horizon.dt
    c_e = rm.b_e + rm.B_p
    gm = rm.gear_model(g)
    A = rm.A(g)
    B = rm.B(g)
    Ad, Bd = zoh(A, B, dt)
    F, G, c, H = estimator_model(Ad, Bd, rm.T_offset)
    sc = s.scaling
    scale_xi = [sc.alpha_t, sc.omega_e, sc.omega_v, sc.torque * gm.ratio]
    M = kalman_gain(F, G, H, s.estimator, scale_xi, where=f"estimator (gear {g})")
    # the backlash gap: the same driveline with the shaft free (k = b = 0); its first state is then the
    # position in the gap, which no measurement sees, so its filter is the 3-state one of (omega_e, omega_v, d)
    A_gap = a_matrix(gm.ratio, 0.0, 0.0, rm.J_1, rm.J_v_eq, rm.b_e, rm.B_p, rm.b_v_eq)
    Ad_gap, Bd_gap = zoh(A_gap, B, dt)
    Fg, Gg, cg, Hg = estimator_model(Ad_gap, Bd_gap, rm.T_offset)
    M_gap = np.zeros((4, 2))
    M_gap[1:] = kalman_gain(Fg[1:, 1:], Gg[1:], Hg[:, 1:], s.estimator, scale_xi[1:],
                            where=f"estimator in the gap (gear {g})")
    return {
        "gear": g, "ratio": gm.ratio, "k": gm.k, "b": gm.b,
        "A": A, "B": B, "Ad": Ad, "Bd": Bd,
        "A_gap": A_gap, "Ad_gap": Ad_gap, "Bd_gap": Bd_gap, "kalman_gain_gap": M_gap,
        "shaft_reference": shaft_reference_coefficients(gm.ratio, rm.J_1, rm.J_v_eq, c_e, rm.b_v_eq,
                                                        rm.T_offset),
        "kalman_gain": M,
        "shuffle_hz": rm.shuffle(g)["f_d_hz"],
    }


def limits_block(veh, s: MPCSettings) -> dict:
    """The ``limits`` of the gain file: the engine-torque tables, the rate limit and the clutch hand-over.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    s : MPCSettings
        The design settings.

    Returns
    -------
    dict
        The full-load and floor tables (rad/s, N m), ``lower_bound``, ``torque_rate_max`` [N m/s],
        ``torque_step_max`` [N m per sample], ``slip_speed``, ``release_speed`` [rad/s], ``engage_samples``.

    Raises
    ------
    InputError
        When the floor reaches the full-load curve.
    """
    fl_w, fl_T = full_load_table(veh)
    fr_w, floor_T = torque_floor_table(veh, s.limits.lower_bound, s.limits.t_engine)
    if max(floor_T) >= min(fl_T):
        raise InputError("limits.lower_bound: the torque floor reaches the full-load curve, so no engine torque "
                         "is feasible; fix: check engine.full_load_torque or use lower_bound = \"closed_throttle\"")
    return {"full_load_speed": fl_w, "full_load_torque": fl_T, "floor_speed": fr_w, "floor_torque": floor_T,
            "lower_bound": s.limits.lower_bound, "torque_rate_max": s.limits.torque_rate_max,
            "torque_step_max": s.limits.torque_rate_max * s.horizon.dt, "slip_speed": s.limits.slip_speed,
            "release_speed": s.limits.release_speed,
            "engage_samples": s.limits.engage_samples}


def design(veh, settings: MPCSettings, name: str = "mpc_default") -> dict:
    """The MPC gain-file content for vehicle ``veh``.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : MPCSettings, dict, str or os.PathLike
        The design settings (a dict is validated, a path read).
    name : str
        The design name written to the file.

    Returns
    -------
    dict
        Per gear the discrete H_m, Kalman gains and shaft reference (:func:`gear_content`), H_m's
        constants and the vehicle's engine friction table, the limits (:func:`limits_block`), the settings
        and ``dt`` [s].
    """
    s = as_settings(MPCSettings, settings, DEFAULT_SETTINGS_REL, source="<settings>")
    s.check_vehicle(veh, settings_source(settings, DEFAULT_SETTINGS_REL, "mpc settings"))
    rm = reduce(veh)
    dt = s.horizon.dt
    limits = limits_block(veh, s)
    gears = {str(g): gear_content(rm, g, s) for g in s.limits.gears}
    return {
        "format": GAINS_FORMAT, "kind": KIND, "name": name,
        "vehicle": vehicle_block(veh), "settings": s.model_dump(mode="json"), "dt": dt,
        "model": {"source": "H_m (drivesynth.models.reduced.reduce)", "T_offset": rm.T_offset, "b_e": rm.b_e,
                  "B_p": rm.B_p, "J_1": rm.J_1, "J_v_eq": rm.J_v_eq, "b_v_eq": rm.b_v_eq, "T_roll": rm.T_roll,
                  "air_coef": rm.air_coef, "alpha_backlash": float(veh.semi_axle.alpha_backlash),
                  # the vehicle's engine friction table T_fric(omega_e, t_engine) (N m; rad/s, degC), for
                  # friction.model = "table"
                  "friction_speed": [float(w) for w in veh.engine.friction_speed],
                  "friction_temperature": [float(t) for t in veh.engine.friction_temperature],
                  "friction_torque": [[float(v) for v in row] for row in veh.engine.friction_torque],
                  "states": ["alpha_t", "omega_e", "omega_v"], "inputs": ["T_e", "T_load"],
                  "estimator_states": ["alpha_t", "omega_e", "omega_v", "T_load"],
                  "measurements": ["omega_e", "omega_vehicle"]},
        "limits": limits,
        "gears": gears,
    }


def design_summary(content: dict) -> dict:
    """What ``drivesynth design mpc --json`` prints.

    Parameters
    ----------
    content : dict
        An MPC gain-file content.

    Returns
    -------
    dict
        ``dt`` [s], the horizon, weights, limits and OSQP settings, and per gear the discrete model, the
        Kalman gain, the shaft-torque reference and the QP's size and conditioning (rebuilt from the content).
    """
    settings = settings_from_dict(content["settings"], "gain file: settings")
    gears = {}
    for key, gd in sorted(content["gears"].items(), key=lambda kv: int(kv[0])):
        q = GearQP(gd, settings, content["model"])
        ev = np.linalg.eigvalsh(q.H)
        gears[key] = {"Ad": gd["Ad"], "Bd": gd["Bd"], "kalman_gain": gd["kalman_gain"],
                      "shaft_reference": gd["shaft_reference"], "shuffle_hz": gd["shuffle_hz"],
                      "qp": {"variables": q.N, "constraints": 2 * q.N, "nnz_P": int(q.P.nnz), "nnz_A": int(q.A.nnz),
                             "P_eigenvalues": [float(ev.min()), float(ev.max())]}}
    return {"kind": KIND, "name": content["name"], "vehicle": content["vehicle"], "dt": content["dt"],
            "horizon": content["settings"]["horizon"], "weights": content["settings"]["weights"],
            "limits": content["limits"], "osqp": content["settings"]["osqp"], "gears": gears}
