"""The worst-case search and the counterexample replays that ``drivesynth verify`` runs beside the sampling.

A campaign with a ``[falsify]`` table (:class:`~drivesynth.spec.campaign.FalsifySettings`) is judged on
three kinds of evidence, and a requirement passes only when none of them violates it:

* the sampled cases of its sweeps (:mod:`drivesynth.verify.verdicts`);
* a search of every closed-loop target's box (:mod:`drivesynth.verify.falsify`), ``budget`` runs each,
  on the same runner (local pool or Dask) as the sampled cases;
* the replay of every counterexample campaign its ``replay`` entries name (a violation found once, kept
  as a one-case campaign, must stay fixed): each is loaded and run as ``drivesynth verify FILE`` would.

:func:`merge` writes the evidence into each verdict: ``sampling_margin`` (the sampled worst case's
normalised margin), ``search`` (the worst normalised margin the search found over the targets the
requirement applies to, the runs it spent there, its counterexamples) and ``replay`` (files run, files
failing); the verdict is ``fail`` when any of the three fails.  The normalised margin is the search's
objective (:func:`~drivesynth.verify.falsify.normalised_margin`): margin / |limit|, the margin itself for a
zero limit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivesynth.spec.campaign import Campaign, load_campaign
from drivesynth.spec.project import portable
from drivesynth.spec.requirements import Requirements
from drivesynth.verify.cases import Context, expand
from drivesynth.verify.falsify import TargetResult, counterexample_texts, objective, search_targets, violations
from drivesynth.verify.falsify_space import Target, find_targets
from drivesynth.verify.inputs import load_campaign_requirements
from drivesynth.verify.sweep import CaseRunner, run_cases
from drivesynth.verify.verdicts import case_verdicts

__all__ = ["COUNTEREXAMPLES_DIR", "Replay", "Search", "merge", "merge_by_controller", "replay_counterexamples",
           "run_search", "sampled_starts", "search_summary"]

#: The folder of a verification's output that holds the counterexamples its search found.
COUNTEREXAMPLES_DIR = "counterexamples"


@dataclass
class Search:
    """The search a verification ran: its settings, per-target results and counterexample files' texts."""

    method: str
    seed: int
    budget: int
    results: list[TargetResult]
    files: dict[str, str] = field(default_factory=dict)   # file name in COUNTEREXAMPLES_DIR -> text

    @property
    def runs(self) -> int:
        """The runs spent over all targets."""
        return sum(r.runs for r in self.results)


@dataclass
class Replay:
    """One counterexample campaign replayed: its file and the requirements its case(s) failed."""

    path: Path
    n_cases: int
    failed: dict[str, str] = field(default_factory=dict)   # requirement id -> the failing case's id


def sampled_starts(targets: list[Target], rows: list[dict]) -> dict[str, np.ndarray]:
    """Each target's start: the point of its box where the sampled cases came closest to a violation.

    Parameters
    ----------
    targets : list of Target
    rows : list of dict
        The sampled cases' rows.

    Returns
    -------
    dict
        Target id -> a point of the unit cube of its free dimensions (targets without a sampled case, or
        without free dimensions, are left out).
    """
    out: dict[str, np.ndarray] = {}
    for t in targets:
        if not t.free:
            continue
        best = None
        for row in rows:
            if not t.owns(row):
                continue
            obj = objective(t.requirements, row)
            if best is None or obj < best[0]:
                u = t.unit_point(row)
                if u is not None:
                    best = (obj, u)
        if best is not None:
            out[t.id] = best[1]
    return out


def run_search(camp: Campaign, ctx: Context, reqs: list[Requirements], runner: CaseRunner,
               budget: int | None = None, progress: bool | None = None,
               on_target: Callable[[TargetResult], None] | None = None,
               rows: list[dict] | None = None) -> Search | None:
    """Search every closed-loop target of the campaign as its ``[falsify]`` table says.

    With the sampled cases' ``rows`` each target starts where the sampling came closest to a violation
    (:func:`sampled_starts`): the search then spends its budget around the known worst case and over the
    box, not on finding the region again.

    Parameters
    ----------
    camp : Campaign
    ctx : Context
        The campaign's context (the runner's).
    reqs : list of Requirements
    runner : CaseRunner
        An open runner of ``ctx``.
    budget : int, optional
        Runs per target instead of the table's.
    progress : bool, optional
        One progress bar over all runs (None: on a terminal).
    on_target : callable, optional
        Called with each target's result.
    rows : list of dict, optional
        The sampled cases' rows (the starts).

    Returns
    -------
    Search or None
        None when the campaign has no ``[falsify]`` table.
    """
    fs = camp.falsify
    if fs is None:
        return None
    seed = camp.seed if fs.seed is None else int(fs.seed)
    n = int(fs.budget if budget is None else budget)
    targets = find_targets(camp, ctx, reqs, seed) if n > 0 else []
    results = search_targets(targets, ctx, n, fs.method, seed, runner, on_target=on_target, progress=progress,
                             starts=sampled_starts(targets, rows or []))
    files = counterexample_texts(camp, results, fs.method, seed)
    for r, rid, name in violations(camp, results):
        r.worst[rid].counterexample = Path(COUNTEREXAMPLES_DIR) / name
    return Search(fs.method, seed, n, results, files)


def replay_counterexamples(camp: Campaign, workers: int | None = 1) -> list[Replay]:
    """Run every counterexample campaign of ``[falsify].replay`` and judge each case on its requirements.

    Parameters
    ----------
    camp : Campaign
    workers : int, optional
        Local workers per file (a counterexample is one case: serially by default).

    Returns
    -------
    list of Replay
        One per file, in the order of :attr:`~drivesynth.spec.campaign.Campaign.replay_paths`.
    """
    out: list[Replay] = []
    for path in camp.replay_paths:
        cx = load_campaign(path)
        cx_reqs = load_campaign_requirements(cx)
        rows = run_cases(expand(cx), Context.of(cx), workers=workers, progress=False)
        rep = Replay(path, len(rows))
        for row in rows:
            for v in case_verdicts(cx_reqs, row):
                if v["verdict"] == "fail":
                    rep.failed.setdefault(v["id"], str(row["case_id"]))
        out.append(rep)
    return out


def _normalised(v: dict) -> float | None:
    """The sampled worst case's normalised margin of a verdict (None: no margin)."""
    m = v.get("margin")
    if m is None:
        return None
    thr = float(v["threshold"])
    return m / abs(thr) if thr != 0 else m


def merge(verdicts: list[dict], search: Search | None, replays: list[Replay]) -> None:
    """Write the search's and the replays' evidence into each verdict and fail what they violate (in place).

    Parameters
    ----------
    verdicts : list of dict
        :func:`~drivesynth.verify.verdicts.evaluate_all`.
    search : Search or None
    replays : list of Replay
    """
    for v in verdicts:
        rid = v["id"]
        v["sampling_verdict"] = v["verdict"]
        v["sampling_margin"] = _normalised(v)
        failed = v["verdict"] == "fail"
        if search is not None:
            mine = [r for r in search.results if rid in r.worst]
            worst = None
            for r in mine:
                w = r.worst[rid]
                if w.margin is not None and (worst is None or w.margin < worst[1].margin):
                    worst = (r, w)
            cx = [str(r.worst[rid].counterexample) for r in mine if r.worst[rid].counterexample is not None]
            s = {"runs": sum(r.runs for r in mine), "targets": len(mine),
                 "worst_margin": None if worst is None else worst[1].margin,
                 "worst_value": None if worst is None else worst[1].value,
                 "worst_target": None if worst is None else worst[0].target.id,
                 "parameters": None if worst is None else worst[1].values,
                 "violated": any(r.worst[rid].violated for r in mine), "counterexamples": cx}
            v["search"] = s
            failed = failed or s["violated"]
        if replays:
            bad = [str(rp.path) for rp in replays if rid in rp.failed]
            v["replay"] = {"files": len(replays), "failed": bad}
            failed = failed or bool(bad)
        if failed and v["verdict"] != "fail":
            v["verdict"] = "fail"


def merge_by_controller(by_controller: dict, search: Search | None) -> None:
    """Fail, in the per-controller view, each requirement the search violated on that controller (in place).

    Parameters
    ----------
    by_controller : dict
        :func:`~drivesynth.verify.run.controller_verdicts`: controller -> requirement id -> verdict entry.
    search : Search or None
    """
    if search is None:
        return
    for r in search.results:
        entry = by_controller.setdefault(r.target.controller, {})
        for rid in r.worst:
            e = entry.setdefault(rid, {"verdict": "no_cases", "n_cases": 0, "n_failed": 0, "worst_value": None,
                                       "margin": None, "worst_case_id": None})
            e["search_runs"] = e.get("search_runs", 0) + r.runs
            if rid in r.violated:
                e["verdict"] = "fail"
                e["search_violated"] = True


def search_summary(search: Search | None, replays: list[Replay]) -> dict | None:
    """The ``falsification`` part of summary.json (None when the campaign has no ``[falsify]`` table).

    Parameters
    ----------
    search : Search or None
    replays : list of Replay

    Returns
    -------
    dict or None
        Method, seed, budget per target, runs, targets (id, runs, worst normalised margin and its
        requirement, violated requirements, first violating run), the replayed files and what failed there.
    """
    if search is None and not replays:
        return None
    d: dict = {"replayed": [{"file": portable(rp.path), "cases": rp.n_cases, "failed": rp.failed} for rp in replays]}
    if search is not None:
        tgts = []
        for r in search.results:
            ms = [(w.margin, k) for k, w in r.worst.items() if w.margin is not None]
            m, k = min(ms) if ms else (None, None)
            tgts.append({"id": r.target.id, "runs": r.runs, "worst_margin": m, "worst_requirement": k,
                         "violated": r.violated, "first_violation_run": r.first_violation_run})
        d.update(method=search.method, seed=search.seed, budget=search.budget, runs=search.runs,
                 n_targets=len(search.results), n_violated=sum(1 for r in search.results if r.violated),
                 targets=tgts)
        d["counterexamples"] = sorted(f"{COUNTEREXAMPLES_DIR}/{n}" for n in search.files)
    return d
