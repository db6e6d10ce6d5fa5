"""The gain-file content of a shift / launch plan: the plan in scenario time, its per-sample schedule.

``_plan_content`` puts a :class:`~drivesynth.synth.trajopt.solve.Solution` on the scenario's clock
(each phase that ends in a commanded event followed by a wait to the next ECU sample);
``_sample_plan`` turns it into the per-sample feedforward (T_e, P_clutch, gear lever) and ``_content``
writes the whole gain file: settings, plan, hold, schedule, tracking law and limits.
:func:`design_shift` / :func:`design_launch` plan and return it; :func:`design_summary` is what the
design command prints.
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.synth.trajopt.flow import WAIT_ENDS
from drivesynth.synth.trajopt.settings import LaunchSettings, ShiftSettings, load_launch_settings, load_shift_settings
from drivesynth.synth.trajopt.solve import LaunchOptimizer, ShiftOptimizer, Solution, _Optimizer
from drivesynth.synth.trajopt.tracking import _phase_index

__all__ = ["SNAP_TOL", "design_launch", "design_shift", "design_summary"]

SNAP_TOL = 1e-3     # samples: a phase of 5.00001 samples (the solver's tolerance) is 5 samples


def _f(v):
    """``v`` as a Python float (for the JSON gain file)."""
    return float(v)


def _fl(a):
    """``a`` flattened to a list of Python floats (for the JSON gain file)."""
    return [float(v) for v in np.asarray(a, float).ravel()]


def _plan_content(opt: _Optimizer, sol: Solution, cond) -> dict:
    """The plan in scenario time: phases (each followed, if it ends in a commanded event, by a wait to the
    next ECU sample with T_e and P_clutch held) and the node trajectories (the NLP's nodes plus the end of
    each wait)."""
    hm, dt, idx = opt.hm, opt.dt, opt.problem.idx
    t_start = float(cond.t_before)
    phases, t = [], t_start
    keys = ("t", "phase", "T_e", "P_clutch", "omega_e", "omega_clutch", "omega_v", "alpha_t", "a_vehicle",
            "jerk", "d_ref")
    nodes = {k: [] for k in keys}
    N = opt.problem.N
    for i, ph in enumerate(opt.phases):
        T = sol.T[i]
        t0, t1 = t, t + T
        if ph.end in WAIT_ENDS:
            t_next = t_start + dt * math.ceil((t1 - t_start) / dt - SNAP_TOL)
        else:
            t_next = t1            # lock-up is physical: the next phase starts when it happens
        X = sol.X[i]
        ev = sol.check["phases"][i]
        r = hm.ratio[ph.gear] if ph.gear != 0 else 0.0
        for j in range(N + 2 if t_next > t1 else N + 1):
            jj = min(j, N)
            nodes["t"].append(t0 + T * j / N if j <= N else t_next)
            nodes["phase"].append(i)
            nodes["T_e"].append(X[idx["T_e"], jj])
            nodes["P_clutch"].append(X[idx["P"], jj] if opt.has_clutch else hm.P_max)
            we = X[idx["omega_e"], jj]
            nodes["omega_e"].append(we)
            nodes["omega_clutch"].append(X[idx["omega_c"], jj] if opt.has_clutch and ph.mode in ("slip", "open")
                                         else we)
            nodes["omega_v"].append(X[idx["omega_v"], jj])
            nodes["alpha_t"].append(X[idx["alpha_t"], jj])
            nodes["a_vehicle"].append(ev["a_vehicle"][jj])
            nodes["jerk"].append(ev["jerk"][jj])
            nodes["d_ref"].append(we - r * X[idx["omega_v"], jj])
        phases.append({"name": ph.name, "mode": ph.mode, "gear": ph.gear, "end": ph.end,
                       "t0": _f(t0), "t1": _f(t1), "t_next": _f(t_next), "duration_s": _f(T),
                       "wait_s": _f(max(t_next - t1, 0.0)), "slip_sign": _f(ph.sign)})
        t = t_next
    nodes = {k: (_fl(v) if k != "phase" else [int(q) for q in v]) for k, v in nodes.items()}
    return {"t_start": _f(t_start), "t_end": _f(t), "phases": phases, "nodes": nodes}


def _sample_plan(plan: dict, dt: float, t_total: float, before: dict, after: dict):
    """Per-sample ZOH schedules: T_e (the plan's mean over each sample: its value at mid-sample, the plan
    being linear), P_clutch (likewise), gear lever (the gear of the phase the sample starts in)."""
    n = int(round(t_total / dt))
    tk = np.arange(n) * dt
    nodes = plan["nodes"]
    tn = np.asarray(nodes["t"])
    te_n = np.asarray(nodes["T_e"])
    p_n = np.asarray(nodes["P_clutch"])
    te_s, p_s, g_s = np.empty(n), np.empty(n), np.empty(n, dtype=int)
    phases = plan["phases"]
    for k in range(n):
        tm = tk[k] + 0.5 * dt
        i = _phase_index(phases, tk[k])
        if i < 0:
            te_s[k], p_s[k], g_s[k] = before["T_e"], before["P_clutch"], before["gear"]
        elif i >= len(phases):
            te_s[k] = after["T_e"]
            p_s[k] = min(after["P_clutch_end"], after["P_clutch"] + after["P_rate"] * (tm - plan["t_end"]))
            g_s[k] = after["gear"]
        else:
            te_s[k] = np.interp(tm, tn, te_n)
            p_s[k] = 0.0 if phases[i]["mode"] == "open" else np.interp(tm, tn, p_n)
            g_s[k] = phases[i]["gear"]
    p_s = np.maximum(p_s, 0.0)
    return tk, te_s, p_s, g_s


def _compress_steps(tk, v, integer=False):
    """(t, value) breakpoints of a per-sample step signal (only where it changes)."""
    ts, vs = [float(tk[0])], [int(v[0]) if integer else float(v[0])]
    for k in range(1, len(tk)):
        if v[k] != v[k - 1]:
            ts.append(float(tk[k]))
            vs.append(int(v[k]) if integer else float(v[k]))
    return {"t": ts, "value": vs, "interp": "step"}


def _content(opt: _Optimizer, sol: Solution, kind: str) -> dict:
    """The gain-file content of a solved plan (``kind`` "shift" or "launch"), see drivesynth.synth.gains."""
    s = opt.settings
    cond = s.condition
    hm, dt = opt.hm, opt.dt
    plan = _plan_content(opt, sol, cond)
    t_total = plan["t_end"] + cond.t_after
    lim = s.limits
    last = opt.phases[-1]
    if kind == "shift":
        before = {"T_e": cond.T_e_before, "P_clutch": hm.P_max, "gear": cond.from_gear}
        initial = {"gear": cond.from_gear, "speed_kmh": cond.speed_kmh, "clutch": "close"}
    else:
        before = {"T_e": float(opt.hold[1][opt.problem.idx["T_e"], 0]), "P_clutch": 0.0, "gear": cond.gear}
        initial = {"gear": cond.gear, "speed_kmh": 0.0, "clutch": "open", "omega_e": cond.omega_e_start}
    p_end_plan = plan["nodes"]["P_clutch"][-1]
    after = {"T_e": cond.T_e_after, "P_clutch": p_end_plan, "P_clutch_end": hm.P_max, "P_rate": lim.P_rate_max,
             "gear": last.gear}
    tk, te_s, p_s, g_s = _sample_plan(plan, dt, t_total, before, after)
    hold_t, hold_x = opt.hold
    idx = opt.problem.idx
    tk = np.round(tk, 12)          # k dt without the binary noise (the scenario samples at k dt, tol 1e-9 dt)
    sched = {
        "duration": _f(round(t_total, 12)),
        "T_e": {"t": _fl(tk), "value": _fl(te_s), "interp": "step"},
        "P_clutch": _compress_steps(tk, p_s),
        "gear": _compress_steps(tk, g_s, integer=True),
        "slope": _f(cond.slope), "t_engine": _f(cond.t_engine),
        "T_brake": 0.0,
        "initial": initial,
    }
    if kind == "launch" and cond.slope != 0.0 and plan["t_start"] > 0.0:
        # the brake holds the car on the slope until the launch starts (released at once)
        sched["T_brake"] = {"t": [0.0, plan["t_start"]], "value": [_f(2.0 * abs(sol.t_slope) + 100.0), 0.0],
                            "interp": "step"}
    ch = sol.check
    law = ("T_e = sat(T_ff(t) + K_speed (omega_e_ref(t) - omega_e) - K_twist ((omega_e - r omega_v) - d_ref(t))), "
           "r the plan phase's overall gear ratio (0 in neutral), d_ref = omega_e - r omega_v along the plan; "
           "K_twist with the clutch Close and a gear engaged (also before and after the plan), K_speed in neutral "
           "or Open (K_speed_neutral) and in Slip (K_speed_slip, plus K_speed_slip_i times the integral of the "
           "engine-speed error over the Slip phase, held while the command saturates); T_ff = the plan's T_e "
           "averaged over the sample, "
           "before the plan T_e_before, after it the reference T_e_demand; sat to [T_e_min, full-load(omega_e)]. "
           "In Slip, with clutch_adapt_tau > 0, P_clutch = P_ff(t) / s: s estimates the clutch's friction against "
           "H_m's, the clutch torque the engine feels (T_e - T_fric(omega_e, t_engine) - J_e domega_e/dt, with "
           "the engine's friction map and measured temperature) over cap_d P, low-passed with clutch_adapt_tau")
    content = {
        "format": GAINS_FORMAT, "kind": kind, "name": s.design.name,
        "vehicle": {"name": opt.veh.meta.name, "spec_hash": opt.veh.spec_hash},
        "settings": s.model_dump(mode="json"),
        "dt": _f(dt),
        "model": "H_m",
        "variant": getattr(s.design, "variant", "launch"),
        "condition": {"x0": {k: _f(sol.x0[i]) for k, i in idx.items()}, "T_slope_N_m": _f(sol.t_slope)},
        "plan": plan,
        "hold": {"t": _fl(hold_t), "omega_e": _fl(hold_x[idx["omega_e"]]), "omega_v": _fl(hold_x[idx["omega_v"]])},
        "schedule": sched,
        "tracking": {"law": law, "K_twist": _f(s.tracking.K_twist), "K_speed_neutral": _f(s.tracking.K_speed_neutral),
                     "K_speed_slip": _f(s.tracking.K_speed_slip),
                     "K_speed_slip_i": _f(s.tracking.K_speed_slip_i),
                     "clutch_adapt_tau": _f(s.tracking.clutch_adapt_tau),
                     "clutch_model": {"J_e": _f(hm.J_e), "cap_d": _f(hm.cap_d), "P_max": _f(hm.P_max),
                                      "friction": {"omega": _fl(opt.veh.engine.friction_speed),
                                                   "t_engine": _fl(opt.veh.engine.friction_temperature),
                                                   "T": [_fl(r) for r in opt.veh.engine.friction_torque]}},
                     "ratios": {str(g): _f(r) for g, r in hm.ratio.items()},
                     "T_e_min": _f(lim.T_e_min), "full_load": {"omega": _fl(hm.fl_w), "T": _fl(hm.fl_T)},
                     "ref_names": ["T_e_demand", "t_engine"] if s.tracking.clutch_adapt_tau > 0 else ["T_e_demand"]},
        "limits": {"jerk_max": _f(lim.jerk_max), "T_e_min": _f(lim.T_e_min), "T_e_rate_max": _f(lim.T_e_rate_max),
                   "P_rate_max": _f(lim.P_rate_max), "omega_e_min": _f(lim.omega_e_min_factor * hm.idle)},
        "result": {"duration_s": _f(plan["t_end"] - plan["t_start"]), "duration_min_time_s": _f(sum(sol.T)),
                   "plan_peak_jerk": _f(ch["jerk_max"]), "plan_min_omega_e": _f(ch["omega_e_min"]),
                   "plan_max_defect_scaled": _f(ch["defect_max"]),
                   "solver": [{"status": st["status"], "iterations": st["iterations"]} for st in sol.stats]},
    }
    return content


def design_summary(content: dict) -> dict:
    """What ``drivesynth design shift|launch --json`` prints.

    Parameters
    ----------
    content : dict
        The gain-file content of a plan (:func:`design_shift` / :func:`design_launch`).

    Returns
    -------
    dict
        The plan's phases (times in s), the result, the limits, the schedule of the gear lever and the
        tracking law (the full node trajectories are in the gain file).
    """
    plan = content["plan"]
    return {"kind": content["kind"], "name": content["name"], "variant": content["variant"],
            "vehicle": content["vehicle"], "dt": content["dt"], "model": content["model"],
            "phases": plan["phases"], "t_start": plan["t_start"], "t_end": plan["t_end"],
            "result": content["result"], "limits": content["limits"],
            "gear_lever": content["schedule"]["gear"], "tracking": content["tracking"]["law"],
            "condition": content["condition"]}


def design_shift(veh, settings: ShiftSettings | None = None) -> dict:
    """Plan the gear shift of ``settings`` on H_m.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : ShiftSettings, optional
        Default: controllers/settings/shift.toml (:func:`load_shift_settings`).

    Returns
    -------
    dict
        The gain-file content (kind "shift"): the plan in scenario time (s), its per-sample feedforward
        (T_e in N m, P_clutch in Pa, the gear lever) and the tracking law.

    Raises
    ------
    InputError
        When the limits make the shift impossible (naming the limit) or the solver finds no plan.
    """
    settings = load_shift_settings() if settings is None else settings
    opt = ShiftOptimizer(veh, settings)
    sol = opt.solve(warm=False)
    return _content(opt, sol, "shift")


def design_launch(veh, settings: LaunchSettings | None = None) -> dict:
    """Plan the launch of ``settings`` on H_m.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : LaunchSettings, optional
        Default: controllers/settings/launch.toml (:func:`load_launch_settings`).

    Returns
    -------
    dict
        The gain-file content (kind "launch"): the plan in scenario time (s), its per-sample feedforward
        (T_e in N m, P_clutch in Pa, the gear lever), the brake on a slope and the tracking law.

    Raises
    ------
    InputError
        When the limits make the launch impossible (naming the limit) or the solver finds no plan.
    """
    settings = load_launch_settings() if settings is None else settings
    opt = LaunchOptimizer(veh, settings)
    sol = opt.solve(warm=False)
    return _content(opt, sol, "launch")
