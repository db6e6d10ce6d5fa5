"""Falsification: search each closed-loop target's worst case inside the campaign's own box.

    from drivesynth.verify.falsify import falsify
    f = falsify("ci", budget=200, method="de", seed=1, out="reports/ci-falsify")
    f.violated, f.targets[0].worst["shuffle_damping"].margin

For every target (:mod:`drivesynth.verify.falsify_space`: one closed-loop controller, scenario and gear
of a sweep, its box and the requirements that apply to it) an optimiser searches the box for the
smallest normalised margin (robustness)

    rho(x) = min over the target's requirements of margin(x) / |limit|

(:func:`drivesynth.verify.verdicts.evaluate`: ``max - value`` or ``value - min``; a zero limit divides by
one).  An undefined value follows the requirement's ``nan`` rule: a passing NaN does not count, a
failing one is :data:`NAN_FAIL`, below any real margin.  ``rho < 0`` is a violation.  A pass / fail
flag passing exactly at its limit (margin 0) gives way to the smallest positive margin
(:func:`governing`), so that flags do not flatten the objective.

Methods: ``random`` (uniform sampling of the box, the baseline), ``de`` (scipy's
``differential_evolution``, ``polish=False``, its population and generations derived from the budget)
and ``cma`` (CMA-ES of the ``cma`` package, bounds from the box).  All work in the unit cube of the free
dimensions (DE and CMA-ES on a slightly wider cube clipped onto it, :data:`BOUND_PAD`), are seeded from
the search seed and the target's id (:func:`~drivesynth.verify.falsify_space.target_seed`) and stop at
exactly ``budget`` simulated runs (a method that converges early restarts with a fresh seed until the
budget is spent).  Every run is a :class:`~drivesynth.verify.cases.Case` run by
:func:`~drivesynth.verify.case_run.run_case`; each batch (a random batch, a DE generation, a CMA-ES
population) goes to one :class:`~drivesynth.verify.sweep.CaseRunner` (serially with ``workers=1``, else
its local process pool or Dask).  :func:`search_targets` searches several targets at once (each in its own
thread, :func:`search_concurrency`), so that the pool always holds the populations of several targets
instead of idling at the end of each small batch; a target's search depends only on its own runs (CMA-ES
draws from its own generator, not numpy's global one), so the results are the same however and in
whatever order the runs go.

Each violated requirement of a target gets a counterexample campaign (:mod:`drivesynth.verify.falsify_files`)
beside ``falsification.json``.  The output folder is written as a whole once the search is complete
(:func:`drivesynth.base.io.output_folder`): an interrupted or failed run leaves the previous folder as it was.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.base.interrupt import Interrupted
from drivesynth.base.io import atomic_write_text, check_output_folder, output_folder, unchanged
from drivesynth.spec.campaign import SEARCH_METHODS, Campaign
from drivesynth.spec.project import portable, write_root
from drivesynth.spec.requirements import Requirement
from drivesynth.verify.case_run import check_controllers
from drivesynth.verify.cases import Context
from drivesynth.verify.falsify_files import counterexample_name, counterexample_toml, write_counterexample
from drivesynth.verify.falsify_space import Target, find_targets, target_seed
from drivesynth.verify.inputs import as_campaign, load_campaign_requirements, to_json
from drivesynth.verify.sweep import CaseRunner, Progress

__all__ = ["DEFAULT_BUDGET", "METHODS", "NAN_FAIL", "NAN_PASS", "BudgetSpent", "Evaluator", "Falsification",
           "TargetResult", "Worst", "counterexample_texts", "counterexamples", "de_settings", "default_falsify_out",
           "falsification_summary", "falsify", "governing", "normalised_margin", "objective", "search_target",
           "search_concurrency", "search_targets", "violations"]

#: The search methods.
METHODS = SEARCH_METHODS
#: Runs per target when no budget is given.
DEFAULT_BUDGET = 100
#: The normalised margin of a failing NaN: below any real margin.
NAN_FAIL = -1.0e3
#: The objective of a run that no requirement judges (every value a passing NaN).
NAN_PASS = 1.0e3
#: Random points per batch (one call of run_cases).
RANDOM_BATCH = 16
#: Initial step of CMA-ES, as a fraction of each range.
CMA_SIGMA0 = 0.3
#: Initial step of CMA-ES started from a known bad point (the sampling's worst case): a local search first.
CMA_SIGMA0_WARM = 0.15
#: DE and CMA-ES search [-BOUND_PAD, 1 + BOUND_PAD] per range, clipped onto [0, 1] before a run: the faces
#: and corners of the box, where the worst case of a monotone index lies, get a share of the points (every
#: run stays inside the box).
BOUND_PAD = 0.15


def normalised_margin(req: Requirement, row: dict) -> float | None:
    """The normalised margin of one requirement on one row (None: a passing NaN, which does not count).

    Parameters
    ----------
    req : Requirement
    row : dict
        A case's row (:func:`~drivesynth.verify.case_run.run_case`).

    Returns
    -------
    float or None
        margin / |limit| (dimensionless; the margin itself for a zero limit), :data:`NAN_FAIL` for a failing NaN.
    """
    try:
        v = float(row.get(req.index, math.nan))
    except (TypeError, ValueError):
        v = math.nan
    if math.isnan(v):
        return None if req.nan == "pass" else NAN_FAIL
    thr = req.threshold
    m = thr - v if req.sense == "max" else v - thr
    return m / abs(thr) if thr != 0 else m


def governing(margins: dict[str, float | None]) -> tuple[str, float] | None:
    """The requirement that sets the objective, and its normalised margin.

    The smallest margin, except that a margin of exactly zero (a pass / fail flag such as ``sim_ok``,
    ``bl_once_per_reversal`` or ``lockup`` passing at its limit, which says nothing of how far a
    violation is) gives way to the smallest positive one: a flag would otherwise hold the objective at
    zero over the whole box and leave the optimiser blind to every graded requirement.

    Parameters
    ----------
    margins : dict
        Requirement id -> normalised margin (None: does not count).

    Returns
    -------
    (str, float) or None
        None when no margin counts.
    """
    ms = [(m, k) for k, m in margins.items() if m is not None]
    if not ms:
        return None
    m, k = min(ms)
    if m == 0:
        pos = [(x, j) for x, j in ms if x > 0]
        if pos:
            m, k = min(pos)
    return k, m


def objective(reqs: list[Requirement], row: dict) -> float:
    """The objective of a run: the :func:`governing` normalised margin over ``reqs``.

    Parameters
    ----------
    reqs : list of Requirement
    row : dict

    Returns
    -------
    float
        Negative when a requirement is violated; :data:`NAN_PASS` when no requirement counts.
    """
    g = governing({r.id: normalised_margin(r, row) for r in reqs})
    return NAN_PASS if g is None else g[1]


@dataclass
class Worst:
    """The worst run of one requirement on one target."""

    margin: float | None = None          # normalised; None while no run counted
    value: float | None = None           # the index value (None: NaN)
    run: int | None = None               # the run number (0-based)
    coords: dict = field(default_factory=dict)
    values: dict = field(default_factory=dict)
    row: dict | None = None
    counterexample: Path | None = None

    @property
    def violated(self) -> bool:
        """True when the worst run violates the requirement."""
        return self.margin is not None and self.margin < 0


@dataclass
class TargetResult:
    """What the search of one target found."""

    target: Target
    runs: int = 0
    best: float = math.inf                   # the smallest objective
    first_violation_run: int | None = None   # runs spent until the first violation (1-based count)
    worst: dict[str, Worst] = field(default_factory=dict)
    history: list[float] = field(default_factory=list)   # the objective of every run, in order

    @property
    def violated(self) -> list[str]:
        """The ids of the violated requirements."""
        return [k for k, w in self.worst.items() if w.violated]


class _Stopped(Exception):
    """Raised in a search thread at its next batch once another search failed or the search was interrupted."""


class BudgetSpent(Exception):
    """Raised inside an optimiser's objective when the budget is spent (the search ends there)."""


class Evaluator:
    """Runs batches of points of a target's unit cube and keeps the worst per requirement."""

    def __init__(self, target: Target, runner: CaseRunner, budget: int, on_run: Callable[[int], None] | None = None):
        self.target, self.runner, self.budget, self.on_run = target, runner, int(budget), on_run
        self.result = TargetResult(target, worst={r.id: Worst() for r in target.requirements})

    def __call__(self, U: np.ndarray) -> np.ndarray:
        """The objectives of the points ``U`` (rows, in [0, 1]); raises BudgetSpent once the budget is spent."""
        U = np.atleast_2d(np.asarray(U, float))
        res = self.result
        take = min(len(U), self.budget - res.runs)
        coords = [self.target.coordinates(u) for u in U[:take]]
        cases = [self.target.case(c, index=res.runs + i) for i, c in enumerate(coords)]
        rows = self.runner.run(cases) if cases else []
        out = np.full(len(U), NAN_PASS)
        for i, (c, row) in enumerate(zip(coords, rows)):
            out[i] = self._record(c, row)
        if self.on_run is not None and take:
            self.on_run(take)
        if take < len(U) or res.runs >= self.budget:
            raise BudgetSpent
        return out

    def _record(self, coords: dict, row: dict) -> float:
        res = self.result
        run = res.runs
        res.runs += 1
        for req in self.target.requirements:
            m = normalised_margin(req, row)
            w = res.worst[req.id]
            if m is not None and (w.margin is None or m < w.margin):
                v = float(row.get(req.index, math.nan))
                w.margin, w.value, w.run = m, (None if math.isnan(v) else v), run
                w.coords, w.values, w.row = dict(coords), self.target.values(coords), row
        obj = objective(self.target.requirements, row)
        res.history.append(obj)
        res.best = min(res.best, obj)
        if obj < 0 and res.first_violation_run is None:
            res.first_violation_run = run + 1
        return obj


# --------------------------------------------------------------------------
# the methods
# --------------------------------------------------------------------------


def _search_random(ev: Evaluator, n: int, seed: int, x0: np.ndarray | None = None) -> None:
    """Uniform sampling of the unit cube, :data:`RANDOM_BATCH` points per batch (``x0`` is not used: the
    baseline knows nothing)."""
    rng = np.random.default_rng(seed)
    U = rng.random((ev.budget, n))
    for i in range(0, ev.budget, RANDOM_BATCH):
        ev(U[i:i + RANDOM_BATCH])


def de_settings(budget: int, n: int) -> tuple[int, int]:
    """The population multiplier and generations of differential evolution for a budget.

    Parameters
    ----------
    budget : int
        Runs.
    n : int
        Free dimensions.

    Returns
    -------
    (int, int)
        ``popsize`` (scipy's multiplier: the population is ``max(5, popsize * n)``) and ``maxiter``, so
        that the population is about sqrt(budget) and the generations fill the budget.
    """
    popsize = int(min(15, max(2, math.ceil(math.sqrt(budget) / n))))
    pop = max(5, popsize * n)
    return popsize, max(1, math.ceil(budget / pop) - 1)


def _search_de(ev: Evaluator, n: int, seed: int, x0: np.ndarray | None = None) -> None:
    """scipy's differential evolution on the padded unit cube (:data:`BOUND_PAD`), one generation per batch,
    restarted until the budget is spent; ``x0`` (first start only) replaces a member of the initial
    population."""
    from scipy.optimize import differential_evolution  # noqa: PLC0415 - scipy.optimize loads with the search only

    ss = np.random.SeedSequence(seed)
    while True:
        popsize, maxiter = de_settings(ev.budget - ev.result.runs, n)
        before = ev.result.runs
        differential_evolution(lambda X: ev(X.T), [(-BOUND_PAD, 1.0 + BOUND_PAD)] * n, popsize=popsize, maxiter=maxiter,
                               polish=False, tol=0.0, rng=np.random.default_rng(ss.spawn(1)[0]),
                               vectorized=True, updating="deferred", init="latinhypercube",
                               x0=x0 if before == 0 else None)
        if ev.result.runs == before:          # nothing evaluated: cannot happen with a budget left
            return


def _search_cma(ev: Evaluator, n: int, seed: int, x0: np.ndarray | None = None) -> None:
    """CMA-ES on the padded unit cube (:data:`BOUND_PAD`), one population per batch, restarted until the budget
    is spent.

    A one-dimensional box is searched by :func:`_search_de` instead (the ``cma`` package's bound handling
    needs two dimensions or more).  The first start is ``x0`` (the sampling's worst case of the target, when
    given: with
    :data:`CMA_SIGMA0_WARM`) or the centre of the box, restarts a random point.  Its normal draws come from a
    generator of its own, seeded from the search seed (not numpy's global one, which the ``cma`` package
    would otherwise seed and draw from), so that searches running at the same time share no random stream.
    """
    if n < 2:                   # the cma package's bound handling needs two dimensions or more
        _search_de(ev, n, seed, x0)
        return
    try:
        import cma  # noqa: PLC0415 - an optional dependency, loaded by the cma method only
    except ImportError:
        raise InputError("--method cma: the cma package is not installed; fix: pip install 'cma>=3.3' "
                         "or use --method de") from None
    ss = np.random.SeedSequence(seed)
    while True:
        rng = np.random.default_rng(ss.spawn(1)[0])
        warm = x0 is not None and not ev.result.runs
        start = rng.random(n) if ev.result.runs else (np.asarray(x0, float) if warm else np.full(n, 0.5))
        gauss = np.random.default_rng(int(rng.integers(1, 2**31)))
        opts = {"bounds": [-BOUND_PAD, 1.0 + BOUND_PAD], "verbose": -9, "maxfevals": ev.budget - ev.result.runs,
                "randn": lambda *shape, g=gauss: g.standard_normal(shape)}
        es = cma.CMAEvolutionStrategy(start, CMA_SIGMA0_WARM if warm else CMA_SIGMA0, opts)
        while not es.stop():
            X = np.asarray(es.ask())
            es.tell(list(X), list(ev(X)))


_METHODS = {"random": _search_random, "de": _search_de, "cma": _search_cma}


def search_target(target: Target, ctx: Context, budget: int, method: str = "de", seed: int = 0,
                  workers: int | None = None, scheduler: str | None = None, client=None,
                  on_run: Callable[[int], None] | None = None, runner: CaseRunner | None = None,
                  x0: np.ndarray | None = None) -> TargetResult:
    """Search one target's box for its worst case.

    Parameters
    ----------
    target : Target
    ctx : Context
    budget : int
        The simulated runs to spend (>= 1).
    method : str
        One of :data:`METHODS`.
    seed : int
        The search seed (the optimiser's seed is :func:`~drivesynth.verify.falsify_space.target_seed`).
    workers, scheduler, client
        Where each batch runs (:class:`drivesynth.verify.sweep.CaseRunner`): ``workers=1`` serially, None all
        cores.
    on_run : callable, optional
        Called with the number of runs of each batch (a progress bar).
    runner : CaseRunner, optional
        An open runner of ``ctx`` to use instead (``workers``, ``scheduler`` and ``client`` are then ignored).
    x0 : numpy.ndarray, optional
        A start in the unit cube of the free dimensions (e.g. the sampling's worst case): CMA-ES starts
        there, DE puts it in its first population, random sampling ignores it.

    Returns
    -------
    TargetResult
        Exactly ``budget`` runs (one when the box is a single point).
    """
    if runner is None:
        with CaseRunner(ctx, workers, scheduler, client) as own:
            return search_target(target, ctx, budget, method, seed, on_run=on_run, runner=own, x0=x0)
    ev = Evaluator(target, runner, budget, on_run)
    n = len(target.free)
    try:
        if n == 0:
            ev.budget = 1
            ev(np.zeros((1, 0)))
        else:
            _METHODS[method](ev, n, target_seed(seed, target.id), x0)
    except BudgetSpent:
        pass
    return ev.result


# --------------------------------------------------------------------------
# a whole falsification
# --------------------------------------------------------------------------


@dataclass
class Falsification:
    """A falsification's campaign, settings, per-target results and what it wrote."""

    campaign: Campaign
    method: str
    seed: int
    budget: int
    targets: list[TargetResult]
    summary: dict
    out: Path | None = None
    files: list[Path] = field(default_factory=list)

    @property
    def violated(self) -> bool:
        """True when a target violates a requirement."""
        return any(t.violated for t in self.targets)

    @property
    def exit_code(self) -> int:
        """0 when no violation was found, 1 when one was."""
        return 1 if self.violated else 0


def default_falsify_out(camp: Campaign) -> Path:
    """``reports/<campaign>-falsify/`` under the project (or the working folder)."""
    return write_root() / "reports" / f"{camp.name}-falsify"


def _check_options(budget: int, method: str, workers: int | None) -> None:
    if not isinstance(budget, int) or budget < 1:
        raise InputError(f"--budget {budget}: must be a whole number >= 1; fix: give the runs per target, e.g. "
                         f"--budget {DEFAULT_BUDGET}")
    if method not in METHODS:
        raise InputError(f"--method {method}: unknown; fix: use one of {', '.join(METHODS)}")
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers}: must be >= 1; fix: give a positive number of worker processes")


def _prepare(out) -> Path:
    """The output folder, checked before any work (nothing is created): it is replaced as a whole."""
    return check_output_folder(out, "falsification.json", "falsification",
                               "falsification.json and the counterexamples")


def falsify(campaign: Campaign | str | os.PathLike | None, budget: int = DEFAULT_BUDGET, method: str = "de",
            seed: int | None = None, controllers: list[str] | None = None, requirements: list[str] | None = None,
            out=None, workers: int | None = None, scheduler: str | None = None, client=None, write: bool = True,
            on_target: Callable[[TargetResult], None] | None = None,
            progress: bool | None = False) -> Falsification:
    """Search every target of a campaign for a requirement violation (see the module docstring).

    Parameters
    ----------
    campaign : Campaign, str, path or None
        A campaign, a path or a name in verification/campaigns/ (None: default).
    budget : int
        Simulated runs per target (>= 1).
    method : str
        ``random``, ``de`` or ``cma``.
    seed : int, optional
        The search seed (default: the campaign's seed).
    controllers, requirements : list of str, optional
        Search only these controllers / requirement ids.
    out : path, optional
        The folder of falsification.json and the counterexamples (default reports/<campaign>-falsify/),
        replaced as a whole when the search completes; a folder that is not empty and holds no
        falsification.json is refused before any work.
    workers, scheduler, client
        Where the runs go (:func:`drivesynth.verify.sweep.run_cases`): ``workers=1`` serially, None all cores.
    write : bool
        False writes nothing (counterexample texts are still made and checked).
    on_target : callable, optional
        Called with each target's result, in the order of the targets.
    progress : bool, optional
        A progress bar over all runs on stderr (None: only on a terminal).

    Returns
    -------
    Falsification

    Raises
    ------
    drivesynth.base.errors.InputError
        Bad options, unknown names, nothing to search.
    """
    _check_options(budget, method, workers)
    camp = as_campaign(campaign)
    seed = camp.seed if seed is None else int(seed)
    if seed < 0:
        raise InputError(f"--seed {seed}: must be >= 0; fix: give a non-negative integer seed")
    reqs = load_campaign_requirements(camp)
    check_controllers(camp)                    # every gain file's controller builds, before any run
    ctx = Context.of(camp)
    targets = find_targets(camp, ctx, reqs, seed, controllers, requirements)
    out_dir = _prepare(out if out is not None else default_falsify_out(camp)) if write else None
    try:
        with CaseRunner(ctx, workers, scheduler, client) as runner:
            results = search_targets(targets, ctx, budget, method, seed, runner, on_target, progress)
    except Interrupted as e:
        if out_dir is not None:
            e.note = unchanged(out_dir)
        raise
    if out_dir is None:
        summary = falsification_summary(camp, method, seed, budget, results)
        return Falsification(camp, method, seed, budget, results, summary, None,
                             counterexamples(camp, results, method, seed, None))
    with output_folder(out_dir) as st:         # the folder as a whole, or nothing
        files = counterexamples(camp, results, method, seed, st.path, shown_as=out_dir)
        summary = falsification_summary(camp, method, seed, budget, results)
        files.append(atomic_write_text(st.path / "falsification.json", to_json(summary)))
    return Falsification(camp, method, seed, budget, results, summary, out_dir, [out_dir / p.name for p in files])


def search_concurrency(runner: CaseRunner, n_targets: int) -> int:
    """How many targets :func:`search_targets` searches at once on ``runner``: two per worker (one population
    waiting while the other runs keeps every worker busy), one when the runner runs serially."""
    n = runner.parallelism()
    return max(1, min(n_targets, 2 * n if n > 1 else 1))


def search_targets(targets: list[Target], ctx: Context, budget: int, method: str, seed: int, runner: CaseRunner,
                   on_target: Callable[[TargetResult], None] | None = None,
                   progress: bool | None = False, starts: dict[str, np.ndarray] | None = None) -> list[TargetResult]:
    """Search every target on one runner, :func:`search_concurrency` of them at a time.

    Each target is searched by :func:`search_target` in a thread of its own; the threads only ask and tell
    their optimisers and wait for their batches, the runs go to the runner's workers.  The results (and the
    calls of ``on_target``) come in the order of ``targets``, and are those of searching one target after
    the other.  An interruption or a failure of one search stops every other search at its next batch, and
    that failure is what this raises.

    Parameters
    ----------
    targets : list of Target
    ctx : Context
    budget : int
        Runs per target.
    method : str
    seed : int
    runner : CaseRunner
        An open runner of ``ctx``.
    on_target : callable, optional
        Called with each target's result, in the order of ``targets``.
    progress : bool, optional
        One progress bar over the runs of all targets on stderr (None: only on a terminal).
    starts : dict, optional
        Target id -> a start point (``x0`` of :func:`search_target`).

    Returns
    -------
    list of TargetResult
    """
    starts = starts or {}
    bar = Progress(budget * len(targets), progress, label="search runs")
    lock = threading.Lock()
    stop = threading.Event()
    errors: list[BaseException] = []      # the first failure of a search thread

    def on_run(k: int) -> None:
        if stop.is_set():
            raise _Stopped
        with lock:
            bar.update(k)

    def one(t: Target) -> TargetResult:
        try:
            if stop.is_set():
                raise _Stopped
            return search_target(t, ctx, budget, method, seed, on_run=on_run, runner=runner, x0=starts.get(t.id))
        except _Stopped:
            raise
        except BaseException as e:
            with lock:
                errors.append(e)
            stop.set()                     # the other searches end at their next batch
            raise

    results: list[TargetResult] = []
    width = search_concurrency(runner, len(targets))
    if width == 1:
        try:
            for t in targets:
                results.append(one(t))
                if on_target is not None:
                    on_target(results[-1])
        finally:
            bar.close()
        return results
    runner.ready()                         # the workers start before the threads that share them
    pool = ThreadPoolExecutor(max_workers=width, thread_name_prefix="drivesynth-search")
    try:
        futs = [pool.submit(one, t) for t in targets]
        for f in futs:
            try:
                r = f.result()
            except _Stopped:               # stopped by another target's failure: that failure is the error
                raise errors[0] from None
            results.append(r)
            if on_target is not None:
                on_target(r)
    except BaseException:
        stop.set()                         # the other searches end at their next batch
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    finally:
        bar.close()
    pool.shutdown(wait=True)
    return results


def counterexample_texts(camp: Campaign, results: list[TargetResult], method: str,
                         seed: int) -> dict[str, str]:
    """The counterexample campaign of every violated requirement of every target.

    Parameters
    ----------
    camp : Campaign
        The campaign searched.
    results : list of TargetResult
    method : str
    seed : int

    Returns
    -------
    dict
        File name (``<name>.toml``, :func:`~drivesynth.verify.falsify_files.counterexample_name`) -> text.
    """
    texts: dict[str, str] = {}
    for r, rid, name in violations(camp, results):
        w = r.worst[rid]
        req = next(q for q in r.target.requirements if q.id == rid)
        note = (f"{req.index} = {w.value!r} against {req.sense} {req.threshold:g}, normalised margin "
                f"{w.margin:.6g}, run {w.run} of {method} seed {seed}")
        texts[name] = counterexample_toml(camp, r.target, w.coords, seed, rid, note)
    return texts


def violations(camp: Campaign, results: list[TargetResult]):
    """Each violated requirement of each target with its counterexample's file name.

    Yields
    ------
    (TargetResult, str, str)
        The target's result, the requirement id and ``<name>.toml``
        (:func:`~drivesynth.verify.falsify_files.counterexample_name`).
    """
    for r in results:
        for rid in r.violated:
            yield r, rid, f"{counterexample_name(camp.name, r.target, rid)}.toml"


def counterexamples(camp: Campaign, results: list[TargetResult], method: str, seed: int,
                    out_dir: Path | None, shown_as: Path | None = None) -> list[Path]:
    """Write a counterexample campaign for every violated requirement of every target into ``out_dir``.

    Each :class:`Worst` that violates gets its file's path in ``counterexample`` (under ``shown_as``
    instead of ``out_dir`` when given: a folder the files are moved to, or a relative one); with
    ``out_dir`` None the texts are made (and so checked) but nothing is written.

    Parameters
    ----------
    camp : Campaign
        The campaign searched.
    results : list of TargetResult
    method : str
    seed : int
    out_dir : Path or None
    shown_as : Path, optional

    Returns
    -------
    list of Path
        The files written.
    """
    texts = counterexample_texts(camp, results, method, seed)
    files: list[Path] = []
    if out_dir is None:
        return files
    shown = out_dir if shown_as is None else Path(shown_as)
    for r, rid, name in violations(camp, results):
        files.append(write_counterexample(out_dir / name, texts[name]))
        r.worst[rid].counterexample = shown / name
    return files


def _target_json(r: TargetResult) -> dict:
    d: dict[str, Any] = r.target.as_json()
    d.update(runs=r.runs, objective=r.best if math.isfinite(r.best) else None,
             first_violation_run=r.first_violation_run, verdict="fail" if r.violated else "pass")
    reqs = []
    for q in r.target.requirements:
        w = r.worst[q.id]
        reqs.append({"id": q.id, "index": q.index, "sense": q.sense, "threshold": q.threshold, "nan": q.nan,
                     "verdict": "fail" if w.violated else "pass", "worst_margin": w.margin, "worst_value": w.value,
                     "run": w.run, "parameters": w.values,
                     "counterexample": None if w.counterexample is None else str(w.counterexample)})
    d["results"] = reqs
    return d


def falsification_summary(camp: Campaign, method: str, seed: int, budget: int, results: list[TargetResult]) -> dict:
    """The content of ``falsification.json``.

    Parameters
    ----------
    camp : Campaign
    method : str
    seed : int
    budget : int
        Runs per target.
    results : list of TargetResult

    Returns
    -------
    dict
        Campaign identity, the settings, the verdict, and per target: its box, runs spent, the worst
        normalised margin per requirement with its index value, run number, named parameter vector
        (absolute values; ``speed_kmh`` in km/h) and counterexample file.
    """
    n_bad = sum(1 for r in results if r.violated)
    return {
        "campaign": {"name": camp.name, "source": portable(camp.source), "spec_hash": camp.spec_hash,
                     "seed": camp.seed, "simulation_method": camp.campaign.method},
        "method": method, "seed": seed, "budget": budget,
        "verdict": "fail" if n_bad else "pass", "n_targets": len(results), "n_violated": n_bad,
        "runs": sum(r.runs for r in results),
        "targets": [_target_json(r) for r in results],
    }
