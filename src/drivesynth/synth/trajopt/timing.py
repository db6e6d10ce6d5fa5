"""Solve times of the trajectory optimisation (benchmarks/bench_synthesis.py reports them)."""

from __future__ import annotations

import time

import numpy as np

from drivesynth.synth.trajopt.settings import ShiftSettings, load_shift_settings, settings_with
from drivesynth.synth.trajopt.solve import ShiftOptimizer

__all__ = ["benchmark_times"]


def benchmark_times(veh, settings: ShiftSettings | None = None, *, repeats: int = 5) -> dict:
    """Cold and warm solve times of the gear shift without the clutch.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : ShiftSettings, optional
        Default: controllers/settings/shift.toml; a clutch variant is timed as "no_clutch".
    repeats : int
        The solves timed of each kind.

    Returns
    -------
    dict
        trajopt_cold_s [s]: one solve from the interpolated initial guess with the solver Function already
        built (``Opti.to_function``; the median of ``repeats``); trajopt_warm_s [s]: one solve for a new
        condition (the initial speed + 5 km/h) started from the previous solution's primal and dual values
        with ipopt's warm start (the median of ``repeats``, each from the same previous solution).  Also:
        the one-off build time [s], iteration counts, whether every solve succeeded and the new
        condition's trajectory's residuals.
    """
    settings = load_shift_settings() if settings is None else settings
    if settings.design.variant != "no_clutch":
        settings = settings_with(settings, {"design.variant": "no_clutch"})
    t0 = time.perf_counter()
    opt = ShiftOptimizer(veh, settings)
    opt.problem.solver("warm")
    build = time.perf_counter() - t0
    opt.solve(warm=False)                       # first call: one-off allocations
    cold = [opt.solve(warm=False) for _ in range(repeats)]
    base = cold[-1]
    new = settings_with(settings, {"condition.speed_kmh": settings.condition.speed_kmh + 5.0}).condition
    warm = []
    for _ in range(repeats):
        opt.last = base
        warm.append(opt.solve(new, warm=True))
    med = lambda sols: float(np.median([s.wall_s for s in sols]))
    w = warm[-1]
    return {"trajopt_cold_s": med(cold), "trajopt_warm_s": med(warm), "trajopt_build_s": build,
            "trajopt_cold_min_s": float(min(s.wall_s for s in cold)),
            "trajopt_warm_min_s": float(min(s.wall_s for s in warm)),
            "cold_iterations": cold[-1].stats[0]["iterations"], "warm_iterations": w.stats[0]["iterations"],
            "all_succeeded": all(s.stats[0]["success"] for s in cold + warm),
            "warm_condition": {"speed_kmh": new.speed_kmh},
            "warm_solution": {"duration_s": float(sum(w.T)), "max_defect_scaled": w.check["defect_max"],
                              "peak_jerk": w.check["jerk_max"]},
            "solver": settings.solver.name, "hessian": settings.solver.hessian,
            "intervals_per_phase": settings.grid.intervals, "substeps": settings.grid.substeps,
            "phases": len(opt.phases)}
