"""Replays of a plan on H_m or H_M and the figures its constraints promise (jerk, torque, speed, events)."""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.base.signal import lowpass_zero_phase
from drivesynth.models.detailed import layout as L
from drivesynth.reduction import simulate
from drivesynth.spec.plan import scenario_from_gains
from drivesynth.synth.trajopt.tracking import FeedforwardOnly, controller_from_gains

__all__ = ["replay_check"]


def _filtered_jerk(t, a):
    """d a_f/dt [m/s^3] of the acceleration ``a`` [m/s^2] sampled at ``t`` [s], a_f low-passed at 10 Hz, zero phase."""
    fs = 1.0 / (t[1] - t[0])
    af = lowpass_zero_phase(a, fs, 10.0)
    return np.gradient(af, 1.0 / fs)


def replay_check(veh, data: dict, *, model="Hm", controller: str = "tracking", res=None) -> dict:
    """Replay a plan on H_m or H_M and measure what its constraints promise.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    data : dict
        The plan's gain-file content (kind "shift" or "launch").
    model : str
        "Hm" (H_m) or "HM" (H_M), as ``drivesynth.reduction.simulate`` takes it.
    controller : str
        "tracking" (the gain file's controller), "feedforward" (the feedforward through the
        protocol, no feedback) or "none" (the scenario's T_e table, open loop).
    res : SimulationResult, optional
        A replay already simulated (then ``model`` and ``controller`` only label the figures).

    Returns
    -------
    dict
        The measured figures: the gear and clutch events in order (time in s, from, to), the time the
        manoeuvre takes [s] (from its start to the last gear / lock-up event), the peak filtered jerk
        [m/s^3] (verify.indices: |d a_f/dt|, a_f low-passed at 10 Hz, zero phase) and the raw peak jerk
        over the manoeuvre, the torque range used against the bounds [N m], the lowest engine speed
        [rad/s], lock-up, the backlash crossings (H_M) and their impact speeds.
    """
    scen = scenario_from_gains(data)
    ctrl = None
    if controller == "tracking":
        ctrl = controller_from_gains(data)
    elif controller == "feedforward":
        ctrl = FeedforwardOnly(data)
    elif controller != "none":
        raise InputError(f"controller: unknown '{controller}'; fix: use tracking, feedforward or none")
    if res is None:
        res = simulate(veh, scen, controller=ctrl, model=model)
    plan = data["plan"]
    t = res.t
    a = res["a_vehicle"]
    t0, t1 = plan["t_start"], plan["t_end"]
    m = (t >= t0) & (t <= t1 + 0.3)
    jf = _filtered_jerk(t, a)
    jr = np.gradient(a, t)
    ev = res.events_table()
    gear_ev = [(e["time"], e["from"], e["to"]) for e in ev if e["fsm"] == "gearbox"]
    clutch_ev = [(e["time"], e["from"], e["to"]) for e in ev if e["fsm"] == "clutch"]
    backlash = [e for e in ev if e["fsm"] == "backlash"]
    te_cmd = res.u_command if res.u_command is not None else res["T_e"][::scen.output_per_sample]
    we = res["omega_e"]
    fl_w = np.asarray(data["tracking"]["full_load"]["omega"])
    fl_T = np.asarray(data["tracking"]["full_load"]["T"])
    we_s = we[::scen.output_per_sample][: len(te_cmd)]
    over = te_cmd[: len(we_s)] - np.interp(we_s, fl_w, fl_T)
    lock = [e for e in clutch_ev if e[2] == "Close" and e[0] >= t0 - 1e-9]
    last_event = max([e[0] for e in gear_ev] + [e[0] for e in lock] + [t0])
    cl = res["clutch"]
    out = {
        "model": res.model, "controller": controller, "status": res.counters["status"],
        "gear_events": gear_ev, "clutch_events": clutch_ev,
        "shift_time_s": float(last_event - t0),
        "plan_time_s": float(t1 - t0),
        "peak_jerk_filtered": float(np.max(np.abs(jf[m]))),
        "peak_jerk_raw": float(np.max(np.abs(jr[m]))),
        "jerk_max": float(data["limits"]["jerk_max"]),
        "T_e_max_over_full_load": float(np.max(over)),
        "T_e_min_command": float(np.min(te_cmd)),
        "T_e_min_bound": float(data["limits"]["T_e_min"]),
        "omega_e_min": float(np.min(we[t >= t0])),
        "omega_e_min_bound": float(data["limits"]["omega_e_min"]),
        "locked_at_end": bool(cl[-1] == L.CLUTCH_CLOSE),
        "lockup_time_s": float(lock[0][0] - t0) if lock else float("nan"),
        "backlash_crossings": len([e for e in backlash if e["time"] >= t0 - 1e-9]),
        "backlash_impact_speeds": [float(e.get("value", float("nan"))) for e in backlash if e["time"] >= t0 - 1e-9],
        "engine_speed_at_end": float(we[-1]),
        "chatter": bool(res.chatter),
    }
    return out
