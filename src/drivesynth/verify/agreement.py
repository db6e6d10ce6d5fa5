"""H_m against H_M (Sec. 4.6, Fig. 23): shuffle per gear, clutch timing, steady state; plots.

:func:`compare` returns a JSON-ready dict:

* ``shuffle``: per forward gear 1..N of the vehicle, H_m's shuffle mode (eigenvalues of A_i:
  damped frequency f_d, natural frequency f_n, ζ) against the frequency and
  damping ratio of H_M's response to a small torque step in that gear (the
  experiment of :mod:`drivesynth.reduction.identify`), with the relative frequency error
  f_d(H_m) / f_d(H_M) − 1;
* ``scenarios``: per scenario (launch from stop, 2 → 3 shift, tip-out /
  tip-in), time spent in each clutch state, lock-up times, the steady-state
  speed error (mean vehicle and engine speed over the last ``SETTLE_S`` s of
  the run, after the transients of the last input change have decayed), and
  the rms / largest engine-speed difference;  each scenario is also run on
  the diagnostic variant of H_m with H_M's friction table
  (``ReducedModel.with_table_friction``), which separates the error of the
  friction line (eq. 29, Fig. 21, the paper's own explanation of Fig. 23's
  differences) from the rest of the reduction;
* ``targets``: the agreement targets (:data:`TARGETS`), measured, each with ``met`` true/false.

The figures (H_M and H_m traces over each other) and the comparison folder are drawn by
:mod:`drivesynth.report.comparison`.
"""

from __future__ import annotations

import numpy as np

from drivesynth.models.detailed import layout as L
from drivesynth.reduction import reduce
from drivesynth.sim.simulate import simulate
from drivesynth.spec import load_scenario, scenario_path

__all__ = ["SCENARIOS", "TARGETS", "compare", "scenario_metrics", "shuffle_table", "targets"]

SCENARIOS = ("launch_1st", "shift_2_3", "tip_out_tip_in_2nd")
SETTLE_S = 0.5
TARGETS = {"shuffle_rel": 0.05, "steady_state_rel": 0.005, "slip_time_rel": 0.10,
           "shuffle_band_hz": (1.0, 10.0)}


def _clutch_times(res) -> dict:
    cl = res["clutch"]
    dt = res.t[1] - res.t[0]
    return {name: float(np.sum(cl == sid) * dt) for sid, name in L.CLUTCH_STATES.items()}


def _lockups(res) -> list:
    return [float(e["time"]) for e in res.events_table()
            if e["fsm"] == "clutch" and e["to"] == "Close" and e["from"] != "Close"]


def _rel(a, b):
    return float(a / b - 1.0) if b != 0 else float("nan")


def scenario_metrics(hm, hM) -> dict:
    """Figures of one scenario: H_m (``hm``) against H_M (``hM``)."""
    n = int(round(SETTLE_S / (hM.t[1] - hM.t[0])))
    v_m, v_M = float(np.mean(hm["v_vehicle_kmh"][-n:])), float(np.mean(hM["v_vehicle_kmh"][-n:]))
    w_m, w_M = float(np.mean(hm["omega_e"][-n:])), float(np.mean(hM["omega_e"][-n:]))
    tm, tM = _clutch_times(hm), _clutch_times(hM)
    de = (hm["engine_speed_rpm"] - hM["engine_speed_rpm"])
    return {
        "clutch_time_s": {"H_m": tm, "H_M": tM},
        "slip_time_rel_error": _rel(tm["Slip"], tM["Slip"]) if tM["Slip"] > 0 else None,
        "close_time_rel_error": _rel(tm["Close"], tM["Close"]) if tM["Close"] > 0 else None,
        "lockup_times_s": {"H_m": _lockups(hm), "H_M": _lockups(hM)},
        "steady_state": {"window_s": SETTLE_S, "v_kmh": {"H_m": v_m, "H_M": v_M},
                         "omega_e": {"H_m": w_m, "H_M": w_M},
                         "v_rel_error": _rel(v_m, v_M), "omega_e_rel_error": _rel(w_m, w_M)},
        "engine_speed_rpm_diff": {"rms": float(np.sqrt(np.mean(de ** 2))), "max_abs": float(np.max(np.abs(de)))},
        "status": {"H_m": hm.counters["status"], "H_M": hM.counters["status"]},
    }


def shuffle_table(rm) -> list:
    rows = []
    for g in rm.forward_gears:
        gm = rm.gears[g]
        sh = rm.shuffle(g)
        f = gm.fit
        row = {"gear": g, "ratio": gm.ratio, "k": gm.k, "b": gm.b,
               "H_m": {"f_d_hz": sh["f_d_hz"], "f_n_hz": sh["f_n_hz"], "zeta": sh["zeta"]},
               "H_M": None, "f_rel_error": None}
        if f is not None and f.method != "given":
            row["H_M"] = {"f_d_hz": f.f_HM_hz, "f_n_hz": f.f_n_HM_hz, "zeta": f.zeta_HM,
                          "sine_fit_residual": f.sine_fit_residual}
            row["f_rel_error"] = _rel(sh["f_d_hz"], f.f_HM_hz)
            row["f_n_rel_error"] = _rel(sh["f_n_hz"], f.f_n_HM_hz)
            row["b_fit"] = {"method": f.method, "residual": f.residual,
                            "residual_omega_e": f.residual_omega_e, "residual_omega_v": f.residual_omega_v,
                            "hm_events_after_step": f.hm_events_after_step}
        rows.append(row)
    return rows


def compare(veh, rm=None, scenarios=SCENARIOS, keep_results: bool = False) -> dict:
    """Run H_M, H_m and the diagnostic H_m (table friction) on ``scenarios``; see the module docstring."""
    rm = reduce(veh) if rm is None else rm
    out = {"vehicle": veh.meta.name, "vehicle_hash": veh.spec_hash, "b_method": rm.gears[1].fit.method
           if rm.gears[1].fit else None, "shuffle": shuffle_table(rm), "scenarios": {}}
    results = {}
    for name in scenarios:
        scen = load_scenario(scenario_path(name))
        v = scen.apply_to(veh)
        rmv = rm if v.spec_hash == rm.vehicle_hash else reduce(v)
        hM = simulate(v, scen)
        hm = simulate(v, scen, model=rmv)
        ht = simulate(v, scen, model=rmv.with_table_friction())
        m = scenario_metrics(hm, hM)
        m["table_friction_diagnostic"] = scenario_metrics(ht, hM)
        m["description"] = scen.scenario.description
        out["scenarios"][name] = m
        results[name] = (hM, hm, ht)
    out["targets"] = targets(out)
    if keep_results:
        out["_results"] = results
    return out


def targets(cmp: dict) -> dict:
    sh = cmp["shuffle"]
    errs = [r["f_rel_error"] for r in sh if r["f_rel_error"] is not None]
    f_m = [r["H_m"]["f_d_hz"] for r in sh]
    lo, hi = TARGETS["shuffle_band_hz"]
    t = {"shuffle_within_5pct": {"worst_rel_error": max(errs, key=abs) if errs else None,
                                 "per_gear": errs,
                                 "met": bool(errs) and all(abs(e) <= TARGETS["shuffle_rel"] for e in errs)},
         "shuffle_in_1_10_hz_rising": {"f_d_hz": f_m, "met": all(lo <= f <= hi for f in f_m)
                                       and all(b > a for a, b in zip(f_m, f_m[1:]))}}
    ss = {n: s["steady_state"]["v_rel_error"] for n, s in cmp["scenarios"].items()}
    t["steady_state_within_0.5pct"] = {"v_rel_error": ss,
                                       "met": all(abs(v) <= TARGETS["steady_state_rel"] for v in ss.values())}
    if "launch_1st" in cmp["scenarios"]:
        e = cmp["scenarios"]["launch_1st"]["slip_time_rel_error"]
        t["launch_slip_time_within_10pct"] = {"rel_error": e,
                                              "met": e is not None and abs(e) <= TARGETS["slip_time_rel"]}
    return t
