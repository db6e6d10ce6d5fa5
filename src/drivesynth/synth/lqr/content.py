"""The LQR design and its gain-file content: per gear the LQR, the Kalman filter, the compiled law and
the closed loop's checks, plus what ``drivesynth design lqr --json`` prints."""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.reduction import reduce
from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.synth.common.settings import settings_source
from drivesynth.synth.gains import vehicle_block
from drivesynth.synth.lqr.law import controller_matrices, passthrough_matrices
from drivesynth.synth.lqr.layout import (
    CONTROLLER_STATES,
    DESIGN_STATES,
    ESTIMATOR_STATES,
    INPUT_NAMES,
    KIND,
    REF_NAMES,
    SETTINGS_REL,
    controller_gears,
)
from drivesynth.synth.lqr.limits import full_load_curve, reserve_block, torque_limits
from drivesynth.synth.lqr.model import closed_loop_matrix, kalman_design, lqr_design_model, lqr_weights
from drivesynth.synth.lqr.settings import LqrSettings, coerce_settings

__all__ = ["design", "design_summary", "eigenvalue_list", "gear_design", "shuffle_of"]


def design(veh, settings=None, rm=None) -> dict:
    """Design the gear-scheduled LQR + Kalman filter for vehicle ``veh``.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : LqrSettings, dict, str, os.PathLike or None
        The design settings (None: controllers/settings/lqr.toml).
    rm : ReducedModel or None
        H_m of ``veh``; None to reduce it with ``design.b_method``.

    Returns
    -------
    dict
        The gain-file content: limits [N m], ``dt`` [s], the plant constants, per designed gear
        (:func:`gear_design`) and the pass-through law of the other gear slots (-1, 0, 1..N of ``veh``).

    Raises
    ------
    InputError
        On bad limits, an H_m of another vehicle or a closed loop that is not stable; SpecError (one line
        naming the key and the vehicle's gear count) for a design gear the vehicle lacks or a per-gear list
        with not one entry per forward gear.
    """
    st = coerce_settings(settings)
    st.check_vehicle(veh, settings_source(settings, SETTINGS_REL, "lqr settings"))
    dt = st.design.dt
    u_min, u_max, how = torque_limits(veh, st)
    if rm is None:
        rm = reduce(veh, b_method=st.design.b_method)
    elif rm.vehicle_hash != veh.spec_hash:
        raise InputError("rm: the reduced model was built for another vehicle; fix: pass reduce(veh)")
    gears = {str(g): gear_design(rm, g, st) for g in sorted(st.design.gears)}
    pt = passthrough_matrices()
    return {
        "format": GAINS_FORMAT, "kind": KIND, "name": st.design.name, "vehicle": vehicle_block(veh),
        "settings": st.model_dump(mode="json"), "dt": dt,
        "u_min": u_min, "u_max": u_max, "limits": how, "u_max_curve": full_load_curve(veh, st),
        "tip_out_reserve": reserve_block(st, u_min, {g: gm["ratio"] for g, gm in gears.items()}, veh.n_gears),
        "ref_names": list(REF_NAMES), "inputs": list(INPUT_NAMES), "outputs": ["T_e"],
        "controller_states": list(CONTROLLER_STATES),
        "plant": {"model": "H_m", "b_method": st.design.b_method, "J_1": rm.J_1, "J_v_eq": rm.J_v_eq,
                  "b_e": rm.b_e, "B_p": rm.B_p, "b_v_eq": rm.b_v_eq, "T_offset": rm.T_offset,
                  "T_roll": rm.T_roll, "air_coef": rm.air_coef, "v_eps": rm.v_eps},
        "gears": gears,
        "passthrough": {"gears": [g for g in controller_gears(veh.n_gears) if str(g) not in gears], **pt},
    }


def gear_design(rm, g: int, st: LqrSettings) -> dict:
    """The design of one gear: LQR, Kalman filter, the law's matrices and the closed loop on H_m.

    Parameters
    ----------
    rm : ReducedModel
        H_m of the vehicle.
    g : int
        The forward gear 1..N.
    st : LqrSettings
        The design settings.

    Returns
    -------
    dict
        ``ratio``, ``k``, ``b``; ``lqr`` (design model, weights, K, Riccati solution, design-loop
        eigenvalues), ``kalman`` (the filter), ``controller`` (A..E), ``reference`` and ``loop`` (spectral
        radius and eigenvalues of the closed loop on H_m, shuffle open and closed loop [Hz]).

    Raises
    ------
    InputError
        When the closed loop on H_m is not stable.
    """
    # python-control loads on first use: importing it takes seconds, and the registry imports this
    # package for every design kind and run
    import control

    dt = st.design.dt
    A, B, info = lqr_design_model(rm, g, dt)
    Q, R = lqr_weights(st, info["k"], info["b"], g)
    K, P, cl = control.dlqr(A, B, Q, R)
    K = np.asarray(K, float)
    P = np.asarray(P, float)
    P = 0.5 * (P + P.T)
    kf = kalman_design(rm, g, st)
    ctrl = controller_matrices(rm, g, K, kf, st)
    lam_design = np.linalg.eigvals(A - B @ K)
    lam_est = np.linalg.eigvals(kf["Phi"] - kf["L"] @ kf["C"])
    lam_loop = np.linalg.eigvals(closed_loop_matrix(rm, g, ctrl, dt))
    rho = float(np.max(np.abs(lam_loop)))
    if not rho < 1.0:
        raise InputError(f"gear {g}: the closed loop on H_m is unstable (spectral radius {rho:.4f}); "
                         "fix: change the [lqr] / [kalman] settings")
    sh_open = rm.shuffle(g)
    return {
        "gear": g, "ratio": info["ratio"], "k": info["k"], "b": info["b"],
        "lqr": {"states": list(DESIGN_STATES), "input": "dT = T_e - T_e_demand",
                "A_continuous": info["A_continuous"], "B_continuous": info["B_continuous"],
                "A": A, "B": B, "Q": Q, "R": R, "K": K, "P": P,
                "closed_loop_eigenvalues": eigenvalue_list(lam_design)},
        "kalman": {"states": list(ESTIMATOR_STATES), "outputs": ["omega_e", "omega_v"],
                   "Phi": kf["Phi"], "Gamma": kf["Gamma"], "C": kf["C"], "G": kf["G"],
                   "Qn": kf["Qn"], "Rn": kf["Rn"], "P": kf["P"], "M": kf["M"], "L": kf["L"],
                   "error_eigenvalues": eigenvalue_list(lam_est)},
        "controller": {k: ctrl[k] for k in "ABCDE"},
        "reference": ctrl["reference"],
        "loop": {"spectral_radius": rho, "eigenvalues": eigenvalue_list(lam_loop),
                 "shuffle_open_loop": {"f_d_hz": sh_open["f_d_hz"], "zeta": sh_open["zeta"]},
                 "shuffle_closed_loop": shuffle_of(lam_design, dt)},
    }


def eigenvalue_list(lam) -> list:
    """Eigenvalues as [re, im] pairs, by decreasing magnitude (then increasing imaginary part).

    Parameters
    ----------
    lam : array_like of complex
        The eigenvalues (discrete: dimensionless).

    Returns
    -------
    list of [float, float]
    """
    lam = np.asarray(lam, complex)
    order = np.lexsort((lam.imag, -np.abs(lam)))
    return [[float(v.real), float(v.imag)] for v in lam[order]]


def shuffle_of(lam_d, dt: float) -> dict:
    """The shuffle of the LQR design loop (eig(A - B K)): its complex pair as f_n, f_d [Hz] and zeta.

    A loop whose poles are all real (the weights damp the shuffle past critical) has no shuffle
    frequency: f_n null, f_d 0, zeta 1 and ``overdamped`` true.

    Parameters
    ----------
    lam_d : array_like of complex
        The discrete eigenvalues of the design loop.
    dt : float
        The sample time [s].

    Returns
    -------
    dict
        ``f_n_hz`` [Hz] or None, ``f_d_hz`` [Hz], ``zeta`` [-] (and ``overdamped``).
    """
    lam = np.asarray(lam_d, complex)
    s = np.log(lam[np.abs(lam) > 0]) / dt
    cand = s[s.imag > 1e-9]
    if cand.size == 0:
        return {"f_n_hz": None, "f_d_hz": 0.0, "zeta": 1.0, "overdamped": True}
    c = cand[np.argmax(cand.imag)]
    wn = abs(c)
    return {"f_n_hz": float(wn / (2 * np.pi)), "f_d_hz": float(c.imag / (2 * np.pi)), "zeta": float(-c.real / wn)}


def design_summary(content: dict) -> dict:
    """What ``drivesynth design lqr --json`` prints.

    Parameters
    ----------
    content : dict
        An LQR gain-file content.

    Returns
    -------
    dict
        The limits [N m], ``dt`` [s] and per gear the discrete A, B, Q, R, K, the Kalman M and L, the
        loop's spectral radius and the shuffle open and closed loop.
    """
    out = {"kind": KIND, "name": content["name"], "vehicle": content["vehicle"], "dt": content["dt"],
           "u_min": content["u_min"], "u_max": content["u_max"], "design_states": list(DESIGN_STATES),
           "gears": {}}
    for g, d in content["gears"].items():
        lq, kf = d["lqr"], d["kalman"]
        out["gears"][g] = {"A": lq["A"], "B": lq["B"], "Q": lq["Q"], "R": lq["R"], "K": lq["K"],
                           "kalman_M": kf["M"], "kalman_L": kf["L"],
                           "spectral_radius": d["loop"]["spectral_radius"],
                           "shuffle_open_loop": d["loop"]["shuffle_open_loop"],
                           "shuffle_closed_loop": d["loop"]["shuffle_closed_loop"]}
    return out
