"""Benchmark: the fast compiled path and the exponential path against the solve_ivp reference, in one run.

The same 10 s closed-loop tip-in / tip-out scenario in 2nd gear
(specs/scenarios/bench_tip_in_tip_out.toml) under a 100 Hz linear
state-feedback law on the measured speeds (T_e = T_demand - K (ω_e - r ω_v)),
simulated by the fast path (median of N runs, compiled beforehand), by the
exponential path (``method="exact"``, median of N runs with the vehicle's modes
cached; and once with a cold mode cache, ``exact_cold_ms``) and by the
reference path (scipy solve_ivp DOP853 at rtol 1e-10 with located events;
median of M runs).  Accuracy: backlash contact times and impact speeds of the
fast and exact paths against the reference; their energy residuals.  Times are
``SimulationResult.wall_time_s`` (the integration, not the trace's derived
signals and checks); ``*_call_cpu_ms`` are the process CPU time of whole ``simulate()`` calls
(integration, derived signals and checks), a figure less sensitive to other load on the host.

    python benchmarks/bench_simulate.py [--json] [--repeat N] [--ref-repeat M]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from drivesynth.sim.controllers import speed_difference_damper
from drivesynth.sim.exact_cache import clear_caches
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path


def _contact_errors(res, ref):
    """(max contact time error [s], max relative impact speed error) of ``res`` against ``ref``."""
    cf, cr = res.backlash_contacts(), ref.backlash_contacts()
    n = min(len(cf), len(cr))
    dt_err = max((abs(cf[i][0] - cr[i][0]) for i in range(n)), default=float("nan"))
    v_err = max((abs(cf[i][2] - cr[i][2]) / max(abs(cr[i][2]), 1e-9) for i in range(n)), default=float("nan"))
    return len(cf), dt_err, v_err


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
    simulate(veh, scen, controller=ctrl, method="exact")
    clear_caches()
    re_cold = simulate(veh, scen, controller=ctrl, method="exact")
    fast, exact, fast_cpu, exact_cpu = [], [], [], []
    for _ in range(a.repeat):
        c0 = time.process_time()
        r = simulate(veh, scen, controller=ctrl)
        c1 = time.process_time()
        re = simulate(veh, scen, controller=ctrl, method="exact")
        c2 = time.process_time()
        fast.append(r.wall_time_s)
        exact.append(re.wall_time_s)
        fast_cpu.append(c1 - c0)
        exact_cpu.append(c2 - c1)
    refs = []
    for _ in range(a.ref_repeat):
        rr = simulate(veh, scen, controller=ctrl, method="reference")
        refs.append(rr.wall_time_s)
    cf = r.backlash_contacts()
    cr = rr.backlash_contacts()
    _, dt_err, v_err = _contact_errors(r, rr)
    n_ex, dt_ex, v_ex = _contact_errors(re, rr)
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
        "exact_ms": float(np.median(exact) * 1e3),
        "exact_ms_p95": float(np.percentile(exact, 95) * 1e3),
        "exact_cold_ms": float(re_cold.wall_time_s * 1e3),
        "exact_speedup": float(np.median(refs) / np.median(exact)),
        "exact_vs_fast": float(np.median(fast) / np.median(exact)),
        "fast_call_cpu_ms": float(np.median(fast_cpu) * 1e3),
        "exact_call_cpu_ms": float(np.median(exact_cpu) * 1e3),
        "contacts_exact": n_ex,
        "exact_contact_time_err_ms": float(dt_ex * 1e3),
        "exact_impact_speed_err_rel": float(v_ex),
        "exact_energy_residual_rel": float(re.energy.relative),
        "exact_steps": re.counters["exact_steps"],
        "exact_dp5_steps": re.counters["dp5_steps"],
        "exact_rhs_evaluations": re.counters["rhs_evaluations"],
        "exact_guard_handovers": re.counters["guard_handovers"],
        "exact_modes": re.counters["modes_cached"],
        "exact_cold_matrix_exponentials": re_cold.counters["matrix_exponentials"],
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
