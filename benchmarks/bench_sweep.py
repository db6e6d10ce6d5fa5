"""Benchmark: verification sweeps on H_M, serial vs local process pool vs Dask, and the default campaign.

The same N ten-second closed-loop cases (specs/scenarios/bench_tip_in_tip_out.toml
under the speed-difference damper K = 4 N m s/rad, run inside the compiled
loop, with a Monte Carlo spread of mass and backlash) are run end to end
(simulation, backlash analysis and every index) three ways in this run:

* serially in this process: the named baseline;
* on the local process pool (``--workers``, default all cores);
* on a Dask ``LocalCluster`` with as many single-threaded worker processes,
  after one warm-up pass (workers load the compiled simulator once).

The three must give bit-identical rows.  What a case costs beyond its
simulation is measured in one more serial pass in this process: every case
end to end as ``run_case`` runs it (the plant, the simulation, the backlash
analysis, every index, the row: ``case_ms``) with its simulation step timed
alone (``simulation_ms``); ``case_cost_over_simulation`` is their ratio.
Then ``drivesynth verify`` runs the default campaign
(verification/campaigns/default.toml) in a fresh process, end to end, as a
user would (``default_campaign_s``).

    python benchmarks/bench_sweep.py [--json] [--cases N] [--workers N] [--no-dask] [--no-default]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

BENCH = {
    "campaign": {"name": "bench_sweep", "description": "10 s closed-loop tip-in / tip-out / tip-in", "seed": 1,
                 "requirements": ["default"]},
    "controllers": {"damper": {"kind": "damper", "gain": 4.0}},
    "scenarios": {"tips_10s": {"file": "bench_tip_in_tip_out", "class": "tip_out_tip_in"}},
    "sweep": [{"name": "bench", "controllers": ["damper"], "scenarios": ["tips_10s"], "points": [[2, 40.0]],
               "draws": 64,
               "random": {"body.M_v": {"uniform": [1100.0, 1450.0]},
                          "semi_axle.alpha_backlash": {"uniform": [0.6, 1.4], "relative": True}}}],
}


def _rate(n, f):
    t = time.perf_counter()
    rows = f()
    dt = time.perf_counter() - t
    return n / dt, dt, rows


def _case_cost(cases, ctx):
    """(mean end-to-end ms per case, mean simulation-alone ms per case) of one serial pass.

    Each case runs as ``run_case`` runs it, its three steps timed: the plant (``case_plant``), the
    simulation (``CasePlant.simulate``) and the row (``case_row``: the backlash analysis, every index).
    End to end is the sum, the simulation alone the middle step: the same runs, nothing run twice (a
    second simulation of a case right after its first would find warm caches and look faster).
    """
    from drivesynth.verify.case_run import case_plant, case_row

    case_s = sim_s = 0.0
    for c in cases:
        t0 = time.perf_counter()
        plant = case_plant(c, ctx)
        t1 = time.perf_counter()
        res = plant.simulate()
        t2 = time.perf_counter()
        case_row(c, ctx, plant, res)
        t3 = time.perf_counter()
        case_s += t3 - t0
        sim_s += t2 - t1
    n = len(cases)
    return 1e3 * case_s / n, 1e3 * sim_s / n


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--cases", type=int, default=64, help="number of 10 s cases (default 64)")
    ap.add_argument("--workers", type=int, default=None, help="local / Dask worker processes (default: all cores)")
    ap.add_argument("--no-dask", action="store_true")
    ap.add_argument("--no-default", action="store_true", help="skip the default-campaign run")
    a = ap.parse_args(argv)

    from drivesynth.base.parallel import default_workers
    from drivesynth.spec.campaign import Campaign
    from drivesynth.verify.case_run import run_case
    from drivesynth.verify.cases import Context, expand
    from drivesynth.verify.run import rows_to_csv
    from drivesynth.verify.sweep import run_cases, warm_dask

    workers = a.workers or default_workers()
    spec = json.loads(json.dumps(BENCH))
    spec["sweep"][0]["draws"] = a.cases
    camp = Campaign.from_dict(spec, source="benchmarks/bench_sweep.py").resolve()
    cases = expand(camp)
    ctx = Context.of(camp)
    run_case(cases[0], ctx)                       # compile / load the simulator here first
    n = len(cases)
    serial, serial_s, rows_s = _rate(n, lambda: run_cases(cases, ctx, workers=1, progress=False))
    par, par_s, rows_p = _rate(n, lambda: run_cases(cases, ctx, workers=workers, progress=False))
    ref_csv = rows_to_csv(rows_s)
    identical = rows_to_csv(rows_p) == ref_csv
    case_ms, sim_ms = _case_cost(cases, ctx)
    out = {
        "baseline": "serial: the same cases in one process (workers=1), same run",
        "scenario": "bench_tip_in_tip_out: 10 s, closed loop (damper K = 4 N m s/rad in the compiled loop)",
        "cases": n,
        "workers": workers,
        "cpu_count": os.cpu_count(),
        "serial_scenarios_per_s": serial,
        "scenarios_per_s": par,
        "speedup_vs_serial": par / serial,
        "case_ms": case_ms,
        "simulation_ms": sim_ms,
        "case_cost_over_simulation": case_ms / sim_ms,
        "dask_scenarios_per_s": None,
        "dask_vs_local": None,
        "default_campaign_s": None,
    }
    if not a.no_dask:
        from dask.distributed import Client, LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                          silence_logs=40) as cluster, Client(cluster) as client:
            warm_dask(client)
            run_cases(cases[: 2 * workers], ctx, client=client, progress=False)   # warm the index code too
            dk, dk_s, rows_d = _rate(n, lambda: run_cases(cases, ctx, client=client, progress=False))
        identical = identical and rows_to_csv(rows_d) == ref_csv
        out["dask_scenarios_per_s"] = dk
        out["dask_vs_local"] = dk / par
    out["bit_identical"] = identical
    if not a.no_default:
        with tempfile.TemporaryDirectory() as d:
            cmd = [sys.executable, "-m", "drivesynth.cli", "verify", "default", "--out", d]
            if a.workers:
                cmd += ["--workers", str(a.workers)]
            t = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            out["default_campaign_s"] = time.perf_counter() - t
            out["default_campaign_exit"] = p.returncode
            with open(os.path.join(d, "summary.json")) as f:
                s = json.load(f)
            out["default_campaign_cases"] = s["campaign"]["n_cases"]
            out["default_campaign_verdict"] = s["verdict"]
    if a.json:
        print(json.dumps(out))
    else:
        _report(out, serial_s, par_s)
    return 0


def _report(out, serial_s, par_s):
    """The figures as text."""
    serial, par = out["serial_scenarios_per_s"], out["scenarios_per_s"]
    print(f"{out['cases']} x 10 s closed-loop cases, {out['workers']} workers (baseline: {out['baseline']})")
    print(f"  serial         {serial:8.1f} scenarios/s   ({serial_s:.2f} s)")
    print(f"  process pool   {par:8.1f} scenarios/s   ({par_s:.2f} s, {par / serial:.2f} x serial)")
    print(f"  a case end to end {out['case_ms']:.2f} ms, its simulation alone {out['simulation_ms']:.2f} ms "
          f"({out['case_cost_over_simulation']:.3f} x)")
    if out["dask_scenarios_per_s"] is not None:
        print(f"  Dask local     {out['dask_scenarios_per_s']:8.1f} scenarios/s   "
              f"({out['dask_vs_local']:.2f} x the process pool)")
    print(f"  bit-identical: {out['bit_identical']}")
    if out["default_campaign_s"] is not None:
        print(f"  default campaign: {out['default_campaign_cases']} cases in {out['default_campaign_s']:.1f} s "
              f"end to end (verdict {out['default_campaign_verdict']}, exit {out['default_campaign_exit']})")


if __name__ == "__main__":
    sys.exit(main())
