"""Benchmark: the worst-case search (``drivesynth falsify``) against uniform random sampling on seeded faults.

What it measures.  For each seeded fault below (a small campaign written to a temporary folder, one
closed-loop target, the default requirements) and each search seed 1..N: the number of simulated
runs until the first requirement violation (``TargetResult.first_violation_run``) of

* the search: ``drivesynth.verify.falsify.falsify`` with ``method="cma"`` (CMA-ES) and ``method="de"``
  (differential evolution), both reported;
* the named baseline, uniform random sampling of the same box: ``method="random"``;

each with the same box, the same budget cap (``--budget`` runs per search) and the same seeds, as
``drivesynth falsify FAULT.toml --method M --seed S --budget B`` runs them (nothing written).  A method
that finds no violation within the budget counts as budget + 1 and is flagged (``found: false``).
Every search spends its whole budget, so the random runs of all seeds together (seeds x budget uniform
points) also measure the fault's *violation fraction*: the share of the box that violates, with its
exact 95 % Clopper-Pearson interval.  Runs are counted, not timed; the wall time is reported only as
an aside.

The faults.  Each is a real design or calibration error on the default car, judged by the default
requirements (specs/requirements/default.toml) over a box the default campaign itself uses
(verification/campaigns/default.toml); each leaves a small region of that box in violation (the
campaigns' own few cases, ``drivesynth verify FAULT.toml``, pass for the LQR and the hill start; the
damper's three draws at the 80 km/h operating point, a face of the box, hit it once):

* ``damper_5th_gain`` -- the speed-difference damper with its 5th-gear gain calibrated at 8.75 instead of
  16 N m s/rad (gears 1-4 as the default: 4, 4, 4, 12), a tip-in in 5th at 80-120 km/h over the default
  tolerance spread (mass, backlash, both half-shaft stiffnesses, shaft damping, tire stiffness, engine
  temperature: 8 dimensions).  The impact speed at the backlash rises as the gap shrinks, as the engine
  warms up (less friction torque) and as the speed falls; it passes ``impact_speed`` (3 rad/s at the wheel)
  except in that corner of three of the eight ranges (with 16 the default campaign's worst is 1.4 rad/s).
* ``lqr_softer_shaft`` -- the anti-shuffle LQR + Kalman filter designed by ``drivesynth design lqr`` for a
  car whose half-shafts are 25 % softer (k_l = k_r = 4.5 kN m/rad; designed into the temporary folder)
  and run on the default car (k_l, k_r over the default car's +-20 %, 4.8-7.2 kN m/rad) in a 1st-gear
  tip-in at 15-25 km/h with the rest of the default spread.  Tuned on a driveline that shuffles slower
  than the real one, the law lets the first shuffle swing grow with the real shafts' stiffness:
  ``shuffle_first_pp`` (0.6 times the step) fails only for a light car on the stiffest shafts at low
  speed with a hot engine (the default car's own design stays below 0.5 over the default campaign).
* ``hill_start_steep`` -- the hill-start plan designed for a 6 % slope
  (controllers/gains/launch_slope_6.json) launched on 4-8 % slopes over its own tolerance box (mass,
  clutch friction, backlash, engine temperature, with the default campaign's sensor noise).  It drags
  the engine below ``engine_speed_floor`` (0.85 x idle) for a laden car on the steepest hills, and a
  light car on the shallowest hills shunts past ``manoeuvre_jerk`` (30 m/s^3): two corners.

All three regions lie at faces or corners of their boxes (the indices are monotone in the parameters
that matter, as in most driveline faults).  DE and CMA-ES search a slightly wider cube clipped onto the
box (``BOUND_PAD`` in falsify.py), so a share of their points lands on the faces: the figures measure
that advantage too, and a violation region inside the box would not get it.

How to read the JSON (``--json``).  ``faults``: one object per fault with ``name``, ``description``,
``target`` (the searched target), ``box`` (its free dimensions), ``violation_fraction`` (the violating
share of the random runs) with ``violation_count`` / ``violation_samples`` and
``violation_fraction_ci95``, ``method`` (the better of ``cma`` / ``de`` on this fault: found in every
seed, then the smaller median), ``runs_to_violation_search`` and ``runs_to_violation_random`` (medians
over the seeds, budget + 1 for a miss: when random sampling misses in most seeds its median is the cap
and the ratio a lower bound), ``ratio`` (random / search, of the medians), ``found_search`` (the search
found it in every seed), ``per_seed`` (``seeds`` and each method's runs to the first violation per seed),
``found`` (per method and seed), ``medians``, ``ratio_by_method``, ``violated`` (the requirements each
method violated), ``search_runs_violating`` (the share of a search's whole budget spent inside the
region); with ``--taliro`` the per-method figures include PSY-TaLiRo's DualAnnealing
(``taliro_dual_annealing``).  ``ratio_min``: the smallest ``ratio`` over the faults (target >= 5);
``found_every_fault``: the search found every fault within its budget in every seed.  Picking the better
method per fault after the fact flatters the search a little; ``ratio_min_by_method`` and
``single_method`` (the one method that does best over all faults, as a user who picks one method
beforehand would see it) give the stricter figure.  ``host``: cpu count, python, load average before and
after (other work on the machine slows the wall time, never the run counts).

PSY-TaLiRo (``--taliro``, ``pip install -e ".[bench]"``): its ``DualAnnealing`` optimiser (scipy's
generalised simulated annealing, no local search) minimises the same objective,
:func:`drivesynth.verify.falsify.objective` of the target's requirements on the row of
:func:`drivesynth.verify.case_run.run_case` for the point of the same unit cube
(:mod:`drivesynth.verify.falsify_space`), with ``min_cost = 0`` (it stops at the first violation; the
runs until then are those of a full run), the same budget and the search seed as its seed.  Its
``UniformRandom`` is the same uniform sampling as ``method="random"`` and is not run again.

    python benchmarks/bench_falsify.py [--json] [--seeds N] [--budget N] [--workers N] [--taliro]
                                       [--fault NAME ...]

``--workers N`` runs N searches side by side (each search runs its cases in its own process, one after
the other: the runs of a search are the same however it ran).  Default: 5 seeds, budget 200, all cores.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from scipy.stats import beta

SEARCH_METHODS = ("cma", "de")
BASELINE = "random"
TALIRO = "taliro_dual_annealing"
RATIO_TARGET = 5.0

# The default tolerance spread of the default campaign's "tips" / "high_gears" sweeps.
SPREAD = """\
"body.M_v" = { uniform = [1100.0, 1450.0] }
"semi_axle.alpha_backlash" = { uniform = [0.6, 1.4], relative = true }
"semi_axle.k_l" = { uniform = [0.8, 1.2], relative = true }
"semi_axle.k_r" = { uniform = [0.8, 1.2], relative = true }
"semi_axle.b_sma" = { uniform = [0.7, 1.3], relative = true }
"tire.k_lin" = { uniform = [0.8, 1.2], relative = true }
"inputs.t_engine" = { uniform = [20.0, 110.0] }
"""

DAMPER_5TH = """\
[campaign]
name = "fault_damper_5th_gain"
description = "the speed-difference damper with a 5th-gear gain of 8.75 instead of 16 N m s/rad"
seed = 1
requirements = ["default"]

[controllers]
damper = { kind = "damper", gain = [4.0, 4.0, 4.0, 12.0, 8.75] }

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "tips_5th"
controllers = ["damper"]
scenarios = ["tip_in"]
points = [[5, 80.0], [5, 120.0]]
draws = 3

[sweep.random]
""" + SPREAD

# The LQR designed for the softer-shaft car, run on the default car: the campaign's vehicle must be the
# design's (gain files carry its spec hash), so the sweep states the default car's own shaft stiffness
# (6 kN m/rad +-20 %) in absolute values; every other key is the same in both vehicles.
LQR_SOFT = """\
[campaign]
name = "fault_lqr_softer_shaft"
description = "the LQR designed for 25 % softer half-shafts, on the default car in a 1st-gear tip-in"
seed = 1
vehicle = "{vehicle}"
requirements = ["default"]

[controllers]
lqr = "{gains}"

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "tips_1st"
controllers = ["lqr"]
scenarios = ["tip_in"]
points = [[1, 15.0], [1, 25.0]]
draws = 3

[sweep.random]
"body.M_v" = {{ uniform = [1100.0, 1450.0] }}
"semi_axle.alpha_backlash" = {{ uniform = [0.6, 1.4], relative = true }}
"semi_axle.k_l" = {{ uniform = [4800.0, 7200.0] }}
"semi_axle.k_r" = {{ uniform = [4800.0, 7200.0] }}
"semi_axle.b_sma" = {{ uniform = [0.7, 1.3], relative = true }}
"tire.k_lin" = {{ uniform = [0.8, 1.2], relative = true }}
"inputs.t_engine" = {{ uniform = [20.0, 110.0] }}
"""
SOFT_SHAFT = 4.5e3          # N m/rad, each half-shaft of the design's vehicle (default car: 6e3)

HILL_START = """\
[campaign]
name = "fault_hill_start_steep"
description = "the 6 % hill-start plan on 4-8 % slopes over its tolerance box"
seed = 1
requirements = ["default"]

[controllers]
launch_slope_6 = "controllers/gains/launch_slope_6.json"

[scenarios.plan]
plan = "controllers/gains/launch_slope_6.json"
class = "slope_start"

[[sweep]]
name = "hill"
controllers = ["launch_slope_6"]
scenarios = ["plan"]
draws = 3

[sweep.random]
"body.M_v" = { uniform = [1100.0, 1450.0] }
"clutch.mu_d" = { uniform = [0.9, 1.1], relative = true }
"semi_axle.alpha_backlash" = { uniform = [0.6, 1.4], relative = true }
"inputs.t_engine" = { uniform = [20.0, 110.0] }
"inputs.slope" = { uniform = [4.0, 8.0] }

[sweep.sensors]
noise_omega_e = 0.5
noise_omega_vehicle = 0.02
quant_omega_e = 0.1
quant_omega_vehicle = 0.005
"""


@dataclass(frozen=True)
class Fault:
    """A seeded fault: its campaign text (a format string over the prepared files) and what it is."""

    name: str
    description: str
    text: str


FAULTS = (
    Fault("damper_5th_gain",
          "speed-difference damper, 5th-gear gain 8.75 instead of 16 N m s/rad; tip-in in 5th at 80-120 km/h over "
          "the default spread; impact_speed fails at small backlash, hot engine, low speed", DAMPER_5TH),
    Fault("lqr_softer_shaft",
          "LQR + Kalman filter designed for 25 % softer half-shafts (4.5 kN m/rad) on the default car (4.8-7.2); "
          "1st-gear tip-in at 15-25 km/h; shuffle_first_pp fails for a light car on stiff shafts", LQR_SOFT),
    Fault("hill_start_steep",
          "hill-start plan designed for 6 % launched on 4-8 % over its tolerance box; engine_speed_floor fails "
          "for a laden car on the steepest hills, manoeuvre_jerk for a light car on the shallowest", HILL_START),
)


# --------------------------------------------------------------------------
# preparing the fault campaigns
# --------------------------------------------------------------------------


def softer_shaft_vehicle(folder: Path) -> Path:
    """The default vehicle spec with both half-shafts at :data:`SOFT_SHAFT`, written to ``folder``."""
    from drivesynth.spec import default_vehicle_path, load_vehicle

    text = Path(default_vehicle_path()).read_text(encoding="utf-8")
    new, n = re.subn(r"(?m)^(k_[lr])\s*=\s*[0-9.eE+]+", lambda m: f"{m.group(1)} = {SOFT_SHAFT:g}", text)
    new, m = re.subn(r'(?m)^name\s*=\s*"default"', 'name = "softer_shaft"', new, count=1)
    if n != 2 or m != 1:
        raise RuntimeError("specs/vehicles/default.toml: cannot find semi_axle.k_l / k_r and meta.name to change")
    p = folder / "softer_shaft.toml"
    p.write_text(new, encoding="utf-8")
    veh = load_vehicle(p)
    assert veh.semi_axle.k_l == veh.semi_axle.k_r == SOFT_SHAFT
    return p


def prepare(folder: Path, names: list[str]) -> dict[str, Path]:
    """Write the fault campaigns (and the LQR designed for the softer shaft) into ``folder``."""
    files = {}
    for f in FAULTS:
        if f.name not in names:
            continue
        text = f.text
        if f.name == "lqr_softer_shaft":
            from drivesynth.synth.registry import run_design

            veh = softer_shaft_vehicle(folder)
            gains = folder / "lqr_softer_shaft.json"
            run_design("lqr", vehicle=veh, out=gains)      # drivesynth design lqr --vehicle VEH --out GAINS
            text = text.format(vehicle=veh.as_posix(), gains=gains.as_posix())
        p = folder / f"{f.name}.toml"
        p.write_text(text, encoding="utf-8")
        files[f.name] = p
    return files


# --------------------------------------------------------------------------
# one search
# --------------------------------------------------------------------------


def run_search(job: tuple[str, str, str, int, int]) -> dict:
    """One search of one fault: falsify(campaign, budget, method, seed) on one worker (nothing written)."""
    name, path, method, seed, budget = job
    t0 = time.perf_counter()
    if method == TALIRO:
        out = run_taliro(path, seed, budget)
    else:
        from drivesynth.verify.falsify import falsify

        f = falsify(path, budget=budget, method=method, seed=seed, workers=1, write=False)
        (r,) = f.targets
        out = {"target": r.target.id, "runs": r.runs, "first": r.first_violation_run,
               "history": [float(x) for x in r.history], "violated": r.violated,
               "space": [d.as_json() for d in r.target.free]}
    out.update(fault=name, method=method, seed=seed, wall_s=time.perf_counter() - t0)
    return out


def run_taliro(path: str, seed: int, budget: int) -> dict:
    """PSY-TaLiRo's DualAnnealing on the fault target's objective over the same unit cube."""
    from staliro import TestOptions, costfunc, staliro
    from staliro.optimizers import DualAnnealing

    from drivesynth.spec import load_campaign
    from drivesynth.verify.case_run import run_case
    from drivesynth.verify.cases import Context
    from drivesynth.verify.falsify import normalised_margin, objective
    from drivesynth.verify.falsify_space import find_targets
    from drivesynth.verify.run import load_campaign_requirements

    camp = load_campaign(path)
    ctx = Context.of(camp)
    (t,) = find_targets(camp, ctx, load_campaign_requirements(camp), seed)
    names = [f"u{i}" for i in range(len(t.free))]
    n_runs = [0]
    bad: set[str] = set()

    @costfunc
    def cost(inputs):
        u = [inputs.static[k] for k in names]
        row = run_case(t.case(t.coordinates(u), index=n_runs[0]), ctx).row
        n_runs[0] += 1
        v = objective(t.requirements, row)
        if v < 0:
            bad.update(q.id for q in t.requirements if (m := normalised_margin(q, row)) is not None and m < 0)
        return float(v)

    opts = TestOptions(static_inputs={k: (0.0, 1.0) for k in names}, iterations=budget, runs=1, seed=seed)
    (run,) = staliro(cost, DualAnnealing(min_cost=0.0), opts)
    hist = [float(e.cost) for e in run.evaluations][:budget]
    first = next((i + 1 for i, v in enumerate(hist) if v < 0), None)
    return {"target": t.id, "runs": len(hist), "first": first, "history": hist, "violated": sorted(bad),
            "space": [d.as_json() for d in t.free]}


def warm_up(files: dict[str, Path]) -> None:
    """Run one case of every fault here, so that forked workers inherit the compiled simulator."""
    from drivesynth.spec import load_campaign
    from drivesynth.verify.case_run import run_case
    from drivesynth.verify.cases import Context
    from drivesynth.verify.falsify_space import find_targets
    from drivesynth.verify.run import load_campaign_requirements

    for p in files.values():
        camp = load_campaign(p)
        ctx = Context.of(camp)
        (t,) = find_targets(camp, ctx, load_campaign_requirements(camp), 1)
        run_case(t.case(t.coordinates([0.5] * len(t.free))), ctx)


def run_all(jobs: list[tuple], workers: int) -> list[dict]:
    """Every search, ``workers`` at a time (a fork pool when safe, else the platform's default); a progress bar
    on stderr when it is a terminal."""
    from drivesynth.base.parallel import start_method
    from drivesynth.verify.sweep import Progress

    bar = Progress(len(jobs), None, label="searches")
    out = []
    try:
        if workers <= 1:
            for j in jobs:
                out.append(run_search(j))
                bar.update()
            return out
        method = start_method()
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context(method) if method else None) as ex:
            for fut in as_completed([ex.submit(run_search, j) for j in jobs]):
                out.append(fut.result())
                bar.update()
        return out
    finally:
        bar.close()


# --------------------------------------------------------------------------
# figures
# --------------------------------------------------------------------------


def clopper_pearson(k: int, n: int, conf: float = 0.95) -> list[float]:
    """The exact two-sided interval of a binomial proportion k / n."""
    a = (1.0 - conf) / 2.0
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1.0 - a, k + 1, n - k))
    return [lo, hi]


def _runs_to_violation(res: list[dict], budget: int) -> tuple[list[int], list[bool]]:
    res = sorted(res, key=lambda r: r["seed"])
    return [r["first"] if r["first"] is not None else budget + 1 for r in res], [r["first"] is not None for r in res]


def fault_figures(fault: Fault, results: list[dict], budget: int, methods: list[str]) -> dict:
    """Per-method runs to the first violation, medians, ratios and the violation fraction of one fault."""
    mine = [r for r in results if r["fault"] == fault.name]
    by = {m: [r for r in mine if r["method"] == m] for m in methods}
    runs, found, med, violated = {}, {}, {}, {}
    for m, rs in by.items():
        runs[m], found[m] = _runs_to_violation(rs, budget)
        med[m] = statistics.median(runs[m])
        violated[m] = sorted({v for r in rs for v in r["violated"]})
    hist = [v for r in by[BASELINE] for v in r["history"]]
    k, n = sum(1 for v in hist if v < 0), len(hist)
    rnd = by[BASELINE][0]
    return {
        "name": fault.name, "description": fault.description, "target": rnd["target"],
        "box": rnd["space"],
        "violation_fraction": k / n if n else None, "violation_count": k, "violation_samples": n,
        "violation_fraction_ci95": clopper_pearson(k, n) if n else None,
        "runs_to_violation_random": med[BASELINE],
        "per_seed": {"seeds": sorted(r["seed"] for r in by[BASELINE]), **runs},
        "found": found, "medians": med, "violated": violated,
        "ratio_by_method": {m: med[BASELINE] / med[m] for m in methods if m != BASELINE},
        "search_runs_violating": {m: _violating_share(by[m]) for m in SEARCH_METHODS},
        "wall_s": {m: round(sum(r["wall_s"] for r in rs), 1) for m, rs in by.items()},
    }


def _violating_share(rs: list[dict]) -> float:
    """The share of a method's runs (all seeds) that violate: how much of its budget it spends in the region."""
    h = [v for r in rs for v in r["history"]]
    return sum(1 for v in h if v < 0) / len(h) if h else 0.0


def better_search(f: dict) -> str:
    """The better of ``cma`` / ``de`` on one fault: found in every seed, then the smaller median, then the smaller
    mean of the runs to the first violation."""
    return min(SEARCH_METHODS, key=lambda m: (not all(f["found"][m]), f["medians"][m],
                                               statistics.fmean(f["per_seed"][m])))


def summary(faults: list[dict], args, workers: int, wall: float, load0) -> dict:
    """The JSON object of the benchmark."""
    for f in faults:
        m = better_search(f)
        f["method"] = m
        f["runs_to_violation_search"] = f["medians"][m]
        f["ratio"] = f["ratio_by_method"][m]
        f["found_search"] = all(f["found"][m])
    ratio_min = min(f["ratio"] for f in faults)
    found_all = all(f["found_search"] for f in faults)
    by_method = {k: min(f["ratio_by_method"][k] for f in faults) for k in faults[0]["ratio_by_method"]}
    single = max(SEARCH_METHODS, key=lambda k: (all(all(f["found"][k]) for f in faults), by_method[k]))
    return {
        "benchmark": "falsify: runs to the first violation, search against uniform random sampling",
        "baseline": "uniform random sampling of the same box (method random), same budget cap and seeds, same run",
        "budget": args.budget, "seeds": list(range(1, args.seeds + 1)), "workers": workers,
        "faults": faults, "ratio_min": ratio_min, "found_every_fault": found_all,
        "ratio_min_by_method": by_method,
        "single_method": {"method": single, "ratio_min": by_method[single],
                          "found_every_fault": all(all(f["found"][single]) for f in faults)},
        "targets": {"found_every_fault": found_all, "ratio_min_at_least": RATIO_TARGET,
                    "met": found_all and ratio_min >= RATIO_TARGET,
                    "met_by_single_method": all(all(f["found"][single]) for f in faults)
                    and by_method[single] >= RATIO_TARGET},
        "wall_s": round(wall, 1),
        "host": {"cpu_count": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform(),
                 "loadavg_before": [round(x, 2) for x in load0], "loadavg_after": _loadavg()},
    }


def _loadavg() -> list[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:       # pragma: no cover
        return []


def print_table(s: dict) -> None:
    """The human-readable summary."""
    print(f"falsify benchmark: budget {s['budget']}, seeds {s['seeds'][0]}..{s['seeds'][-1]}, "
          f"{s['workers']} workers, {s['wall_s']} s")
    for f in s["faults"]:
        lo, hi = f["violation_fraction_ci95"]
        print(f"\n{f['name']}: {f['description']}\n  target {f['target']}, search = {f['method']}; violation fraction "
              f"{100 * f['violation_fraction']:.2f} % ({f['violation_count']}/{f['violation_samples']} random "
              f"runs; 95 % CI {100 * lo:.2f}-{100 * hi:.2f} %)")
        for m, runs in f["per_seed"].items():
            if m == "seeds":
                continue
            miss = sum(1 for x in f["found"][m] if not x)
            ratio = f["ratio_by_method"].get(m)
            print(f"  {m:22s} median {f['medians'][m]:7.1f}  per seed {runs}"
                  f"{f'  ratio {ratio:.1f}' if ratio is not None else ''}{f'  MISSED {miss}' if miss else ''}"
                  f"  violated {', '.join(f['violated'][m]) or '-'}")
    one = s["single_method"]
    print(f"\nratio_min {s['ratio_min']:.2f} (the better search per fault; target >= {RATIO_TARGET:g}); search found "
          f"every fault: {s['found_every_fault']}; one method for all faults: {one['method']}, ratio_min "
          f"{one['ratio_min']:.2f}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--seeds", type=int, default=5, help="search seeds 1..N (default 5)")
    ap.add_argument("--budget", type=int, default=200, help="runs per search, every method (default 200)")
    ap.add_argument("--workers", type=int, default=None, help="searches side by side (default: all cores)")
    ap.add_argument("--taliro", action="store_true", help="also PSY-TaLiRo's DualAnnealing (pip install psy-taliro)")
    ap.add_argument("--fault", action="append", choices=[f.name for f in FAULTS], help="only these faults")
    a = ap.parse_args(argv)
    if a.seeds < 1 or a.budget < 1 or (a.workers is not None and a.workers < 1):
        ap.error("--seeds, --budget and --workers must be >= 1")
    if a.taliro:
        try:
            import staliro  # noqa: F401
        except ImportError:
            ap.error("--taliro: psy-taliro is not installed; fix: pip install -e '.[bench]'")
    from drivesynth.base.parallel import default_workers

    workers = a.workers or default_workers()
    names = a.fault or [f.name for f in FAULTS]
    methods = [BASELINE, *SEARCH_METHODS] + ([TALIRO] if a.taliro else [])
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bench_falsify_") as tmp:
        files = prepare(Path(tmp), names)
        warm_up(files)
        jobs = [(n, str(files[n]), m, s, a.budget) for n in names for m in methods for s in range(1, a.seeds + 1)]
        jobs.sort(key=lambda j: j[2] != BASELINE)          # the full-budget baselines first: better packing
        results = run_all(jobs, workers)
    faults = [fault_figures(f, results, a.budget, methods) for f in FAULTS if f.name in names]
    s = summary(faults, a, workers, time.perf_counter() - t0, load0)
    if a.json:
        print(json.dumps(s, indent=2))
    else:
        print_table(s)
    return 0


if __name__ == "__main__":
    sys.exit(main())
