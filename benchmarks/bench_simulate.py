"""Benchmark: the fast compiled path against the solve_ivp reference, in one run.

The same 10 s closed-loop tip-in / tip-out scenario in 2nd gear
(specs/scenarios/bench_tip_in_tip_out.toml) under a 100 Hz linear
state-feedback law on the measured speeds (T_e = T_demand - K (ω_e - r ω_v)),
simulated by the fast path (median of N runs, compiled beforehand) and by the
reference path (scipy solve_ivp DOP853 at rtol 1e-10 with located events;
median of M runs).  Accuracy: backlash contact times and impact speeds of the
fast path against the reference; the fast path's energy residual.

    python benchmarks/bench_simulate.py [--json] [--repeat N] [--ref-repeat M]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from drivesynth.sim.controllers import speed_difference_damper
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--ref-repeat", type=int, default=2)
    ap.add_argument("--gain", type=float, default=2.0, help="damper gain K [N m s/rad]")
    a = ap.parse_args(argv)
    veh = load_vehicle(default_vehicle_path())
    scen = load_scenario(scenario_path("bench_tip_in_tip_out"))
    ctrl = speed_difference_damper(veh, gear=2, gain=a.gain)
    simulate(veh, scen, controller=ctrl)  # compile (or load the cache)
    fast = []
    for _ in range(a.repeat):
        r = simulate(veh, scen, controller=ctrl)
        fast.append(r.wall_time_s)
    refs = []
    for _ in range(a.ref_repeat):
        rr = simulate(veh, scen, controller=ctrl, method="reference")
        refs.append(rr.wall_time_s)
    cf, cr = r.backlash_contacts(), rr.backlash_contacts()
    n = min(len(cf), len(cr))
    dt_err = max((abs(cf[i][0] - cr[i][0]) for i in range(n)), default=float("nan"))
    v_err = max((abs(cf[i][2] - cr[i][2]) / max(abs(cr[i][2]), 1e-9) for i in range(n)), default=float("nan"))
    out = {
        "baseline": "reference path: scipy solve_ivp DOP853 rtol 1e-10, located events, same run",
        "fast_ms": float(np.median(fast) * 1e3),
        "fast_ms_p95": float(np.percentile(fast, 95) * 1e3),
        "reference_ms": float(np.median(refs) * 1e3),
        "speedup": float(np.median(refs) / np.median(fast)),
        "contacts_fast": len(cf),
        "contacts_reference": len(cr),
        "contact_time_err_ms": float(dt_err * 1e3),
        "impact_speed_err_rel": float(v_err),
        "energy_residual_rel": float(r.energy.relative),
        "fast_steps": r.counters["accepted_steps"],
        "fast_rejected": r.counters["rejected_steps"],
        "fast_rhs_evaluations": r.counters["rhs_evaluations"],
        "events": r.counters["events"],
    }
    if a.json:
        print(json.dumps(out))
    else:
        print(f"{'quantity':<28}{'value':>14}")
        for k, v in out.items():
            if k == "baseline":
                continue
            print(f"{k:<28}{v:>14.4g}" if isinstance(v, float) else f"{k:<28}{v:>14}")
        print(f"baseline: {out['baseline']}")


if __name__ == "__main__":
    main()
