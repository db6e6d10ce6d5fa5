"""A whole verification: campaign -> cases -> rows -> verdicts -> indices.csv, summary.json.

    from drivesynth.verify import verify_campaign
    v = verify_campaign("ci", out="reports/ci")       # or a path / a Campaign
    v.passed, v.verdicts, v.rows

``indices.csv`` has one row per case (its identity, parameters, seed and
every index; floats written with ``repr`` so they read back exactly), and is
bit-identical for the same campaign whether it ran serially, on a process
pool or on Dask.  ``summary.json`` has the verdict of every requirement
(margin, worst case with its seed, parameters and the command that replays
it), statistics of every index, and a ``run`` section with the timing (the
only part that differs between runs).

The output folder is the verification's own: the results (and, through
``finish``, the report) are written into a fresh hidden folder beside it
(:func:`drivesynth.base.io.staged_folder`), which replaces the folder as a
whole only when everything is complete.  A failed or interrupted run leaves
the previous folder exactly as it was.  A folder that is not empty and holds
no summary.json is not a verification's, and is refused before any work.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.base.interrupt import Interrupted
from drivesynth.base.io import atomic_write_text, check_output_folder, output_folder, unchanged
from drivesynth.base.parallel import default_workers
from drivesynth.spec.campaign import Campaign
from drivesynth.spec.names import CAMPAIGNS_REL
from drivesynth.spec.project import folders, portable, write_root
from drivesynth.spec.requirements import Requirements
from drivesynth.verify.backlash import BACKLASH_KEYS
from drivesynth.verify.case_run import (
    EVENT_AGG_KEYS,
    INDEX_KEYS,
    META_KEYS,
    PARAM_PREFIX,
    PER_EVENT_KEYS,
    SIM_KEYS,
    TRACE_KEYS,
    check_controllers,
)
from drivesynth.verify.cases import MAX_CASES, Context, check_case_count, expand
from drivesynth.verify.confidence import CONFIDENCE, thin_operating_points
from drivesynth.verify.falsify import falsification_summary
from drivesynth.verify.inputs import as_campaign, load_campaign_requirements, to_json
from drivesynth.verify.manoeuvre import MANOEUVRE_KEYS
from drivesynth.verify.resume import CaseCache, cache_key
from drivesynth.verify.searched import (
    COUNTEREXAMPLES_DIR,
    Replay,
    Search,
    merge,
    merge_by_controller,
    replay_counterexamples,
    run_search,
    search_summary,
)
from drivesynth.verify.sweep import CaseRunner, Progress
from drivesynth.verify.verdicts import evaluate_all, index_statistics


@dataclass
class Verification:
    """A verification's campaign, requirements, rows, verdicts and summary, and what it wrote."""

    campaign: Campaign
    requirements: list[Requirements]
    rows: list[dict]
    verdicts: list[dict]
    summary: dict
    out: Path | None = None
    wall_s: float = math.nan
    files: list[Path] = field(default_factory=list)
    search: Search | None = None
    resumed: int = 0                       # sampled cases read back from an interrupted run

    @property
    def passed(self) -> bool:
        """True when no requirement fails."""
        return all(v["verdict"] != "fail" for v in self.verdicts)

    @property
    def exit_code(self) -> int:
        """0 when every requirement passes, 1 when one fails."""
        return 0 if self.passed else 1


def columns(rows: list[dict]) -> list[str]:
    """The CSV column order: identity, parameters, simulation, indices, backlash, manoeuvre, per-event.

    Parameters
    ----------
    rows : list of dict
        The case rows (their parameters and the largest number of events set the columns).

    Returns
    -------
    list of str
    """
    params = sorted({k for r in rows for k in r if k.startswith(PARAM_PREFIX)})
    n_ev = max((int(r.get("n_events", 0)) for r in rows), default=0)
    per_ev = [f"e{i}.{k}" for i in range(1, n_ev + 1) for k in PER_EVENT_KEYS]
    return list(META_KEYS) + params + list(SIM_KEYS) + list(TRACE_KEYS) + list(EVENT_AGG_KEYS) \
        + list(BACKLASH_KEYS) + list(MANOEUVRE_KEYS) + per_ev


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)                      # exact round trip; 'nan' for NaN
    if isinstance(v, (list, tuple)):
        return json.dumps([float(x) for x in v])
    return str(v)


def rows_to_csv(rows: list[dict]) -> str:
    """The text of ``indices.csv``: the :func:`columns`, floats with ``repr`` (exact round trip).

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    str
    """
    cols = columns(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_cell(r.get(c)) for c in cols])      # a column a case lacks is left empty
    return buf.getvalue()


def read_indices_csv(path) -> list[dict]:
    """Rows of an indices.csv as dicts of strings (for :func:`~drivesynth.verify.case_run.case_from_row`).

    Parameters
    ----------
    path : path

    Returns
    -------
    list of dict
    """
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def default_out(campaign: Campaign) -> Path:
    """The default report folder, ``reports/<campaign name>/`` under the project (or the working folder)."""
    return write_root() / "reports" / campaign.name


def check_out(out) -> Path:
    """Check the output folder before any work: creatable, and a verification's own (nothing is created).

    Parameters
    ----------
    out : path

    Returns
    -------
    Path

    Raises
    ------
    drivesynth.base.errors.InputError
        When ``out`` is a file, a folder that is not empty and has no summary.json (not a verification's
        folder, so not replaced), or cannot be created (:func:`drivesynth.base.io.check_output_folder`).
    """
    return check_output_folder(out, "summary.json", "verification", "indices.csv and summary.json")


def _write(v: Verification, out_dir: Path, finish) -> list[Path]:
    """Write the results into a staged folder, then swap it in for ``out_dir`` (see the module docstring)."""
    with output_folder(out_dir) as st:
        written = [atomic_write_text(st.path / "indices.csv", rows_to_csv(v.rows)),
                   atomic_write_text(st.path / "summary.json", to_json(v.summary))]
        if v.search is not None:
            written.append(atomic_write_text(st.path / "falsification.json", to_json(
                falsification_summary(v.campaign, v.search.method, v.search.seed, v.search.budget,
                                      v.search.results))))
            for name, text in v.search.files.items():
                atomic_write_text(st.path / COUNTEREXAMPLES_DIR / name, text, make_parents=True)
        if finish is not None:
            written += list(finish(st.path, v))
    return [out_dir / p.name for p in written]


def verify_campaign(campaign: Campaign | str | os.PathLike | None = None, out=None, workers: int | None = None,
                    scheduler: str | None = None, progress: bool | None = None, client=None,
                    write: bool = True, finish: Callable[[Path, Verification], list[Path]] | None = None,
                    max_cases: int = MAX_CASES, search_budget: int | None = None,
                    resume: bool = False) -> Verification:
    """Run a campaign and judge it (see the module docstring).

    Parameters
    ----------
    campaign : Campaign, str, path or None
        A Campaign, a path, a bare name in verification/campaigns/, or None for default.toml.
    out : path, optional
        The report folder (default reports/<campaign name>/).
    workers : int, optional
        Local worker processes (default: all cores).
    scheduler : str, optional
        The address of a Dask scheduler to run on instead.
    progress : bool, optional
        Show a progress bar (default: on a terminal).
    client : dask.distributed.Client, optional
        A Dask client to run on.
    write : bool
        False writes nothing.
    finish : callable, optional
        ``finish(folder, verification)`` writes more files (the report) into ``folder``, the staged output
        folder that holds indices.csv and summary.json, and returns their paths; the output folder is
        replaced only when it returns.
    max_cases : int
        The most cases the campaign may have (a SpecError before anything is drawn otherwise).
    search_budget : int, optional
        Runs per closed-loop target of the ``[falsify]`` search instead of the campaign's (0: no search;
        the counterexamples of ``[falsify].replay`` are replayed all the same).
    resume : bool
        Reuse the cases an interrupted run of the same campaign, seed and code left beside ``out``
        (:mod:`drivesynth.verify.resume`); the results are those of an uninterrupted run, byte for byte.

    Returns
    -------
    Verification
    """
    camp = as_campaign(campaign)
    reqs = load_campaign_requirements(camp)
    check_case_count(camp, max_cases)          # before any folder is looked at or any case is drawn
    check_controllers(camp)                    # every gain file's controller builds, before any case runs
    out_dir = None
    if write:
        out_dir = check_out(out if out is not None else default_out(camp))
    search = None
    replays: list[Replay] = []
    cache = CaseCache(out_dir, cache_key(camp, max_cases), resume) if out_dir is not None else None
    try:
        cases = expand(camp, max_cases)
        ctx = Context.of(camp)
        t0 = time.perf_counter()
        done = dict(cache.rows) if cache is not None else {}
        todo = [c for c in cases if c.index not in done]
        with CaseRunner(ctx, workers, scheduler, client) as runner:
            bar = Progress(len(cases), progress)
            bar.update(len(cases) - len(todo))
            try:
                rows = runner.run(todo, bar.update, cache.writer() if cache is not None else None)
            finally:
                bar.close()
                if cache is not None:
                    cache.close()
            rows = sorted(list(done.values()) + rows, key=lambda r: r["case"])
            wall = time.perf_counter() - t0
            if search_budget != 0:
                search = run_search(camp, ctx, reqs, runner, budget=search_budget, progress=progress, rows=rows)
        replays = replay_counterexamples(camp)
    except Interrupted as e:
        if out_dir is not None:
            e.note = unchanged(out_dir)
            if cache is not None and cache.kept:
                e.note += f"; {cache.kept} finished cases kept for the same command with --resume"
        raise
    search_s = time.perf_counter() - t0 - wall
    ref = campaign_ref(camp)
    verdicts = evaluate_all(reqs, rows, ref)
    by_controller = controller_verdicts(reqs, rows, ref)
    merge(verdicts, search, replays)
    merge_by_controller(by_controller, search)
    summary = build_summary(camp, reqs, rows, verdicts, wall, workers, scheduler or (client and "client"))
    summary["falsification"] = search_summary(search, replays)
    if summary["falsification"] is not None:
        summary["run"]["search_s"] = search_s
    summary["by_controller"] = by_controller
    v = Verification(camp, reqs, rows, verdicts, summary, out_dir, wall, search=search)
    v.resumed = len(done)
    if write and out_dir is not None:
        try:
            v.files = _write(v, out_dir, finish)
        except Interrupted as e:
            if cache is not None and cache.kept and "results complete" not in (e.note or ""):
                e.note = (e.note or "") + f"; {cache.kept} finished cases kept for the same command with --resume"
            raise
        except InputError as e:
            if cache is None or not cache.kept:
                raise
            raise InputError(f"{e}; {cache.kept} finished cases kept for the same command with --resume") from None
        cache.clear()
    return v


def campaign_ref(camp: Campaign) -> str:
    """The campaign as a command names it: its bare name when that finds it, else its path relative to the
    project (or the shipped defaults), else the absolute path."""
    src = Path(camp.source)
    try:
        if any(src.resolve().parent == d.resolve() for d in folders(CAMPAIGNS_REL)):
            return src.stem
    except OSError:
        return str(src)
    return portable(src)


def controller_verdicts(reqs: list[Requirements], rows: list[dict], ref=None) -> dict:
    """Every requirement judged on each controller's cases alone (the side-by-side view of the report).

    Parameters
    ----------
    reqs : list of Requirements
    rows : list of dict
    ref : str, optional
        How the replay command names the campaign.

    Returns
    -------
    dict
        {controller: {requirement id: {verdict, n_cases, n_failed, worst_value, margin, worst_case_id}}}
    """
    out: dict[str, dict] = {}
    for c in sorted({str(r["controller"]) for r in rows}):
        mine = [r for r in rows if str(r["controller"]) == c]
        out[c] = {v["id"]: {"verdict": v["verdict"], "n_cases": v["n_cases"], "n_failed": v["n_failed"],
                            "worst_value": v["worst_value"], "margin": v["margin"],
                            "worst_case_id": (v["worst_case"] or {}).get("case_id")}
                  for v in evaluate_all(reqs, mine, ref)}
    return out


def build_summary(camp: Campaign, reqs: list[Requirements], rows: list[dict], verdicts: list[dict], wall: float,
                  workers, scheduler) -> dict:
    """The ``summary.json`` of a verification (all but its ``by_controller`` part).

    Parameters
    ----------
    camp : Campaign
    reqs : list of Requirements
    rows : list of dict
    verdicts : list of dict
    wall : float
        The sweep's wall time (s).
    workers : int or None
    scheduler : str or None

    Returns
    -------
    dict
        Campaign identity and hashes, verdicts (each with its Clopper-Pearson bound), simulation status
        counts, the operating points with fewer draws than a bound below 5 % needs, index statistics, the
        run's timing.
    """
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[str(r["status"])] = statuses.get(str(r["status"]), 0) + 1
    n_fail = sum(1 for v in verdicts if v["verdict"] == "fail")
    return {
        "campaign": {
            "name": camp.name, "description": camp.campaign.description, "source": portable(camp.source),
            "spec_hash": camp.spec_hash, "seed": camp.seed, "n_cases": len(rows),
            "vehicle": {"name": camp.vehicle.meta.name, "source": portable(camp.vehicle.source),
                        "spec_hash": camp.vehicle.spec_hash},
            "controllers": sorted(camp.controllers),
            "requirements": [{"name": r.name, "source": portable(r.source), "spec_hash": r.spec_hash} for r in reqs],
        },
        "verdict": "fail" if n_fail else "pass",
        "n_requirements": len(verdicts),
        "n_failed": n_fail,
        "requirements": verdicts,
        "simulation": {"method": camp.campaign.method, "status": statuses},
        "evidence": {"confidence": CONFIDENCE, "operating_points": thin_operating_points(rows)},
        "indices": index_statistics(rows, INDEX_KEYS),
        "run": {"wall_s": wall, "scenarios_per_s": len(rows) / wall if wall > 0 else None,
                "workers": workers if workers is not None else (None if scheduler else default_workers()),
                "scheduler": scheduler},
    }


__all__ = ["Verification", "as_campaign", "build_summary", "campaign_ref", "check_out", "columns",
           "controller_verdicts", "default_out", "load_campaign_requirements", "read_indices_csv", "rows_to_csv",
           "to_json", "verify_campaign"]
