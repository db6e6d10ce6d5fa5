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
only part that differs between runs).  Both are written atomically
(temporary file, then rename).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.base.io import atomic_write_text
from drivesynth.base.parallel import default_workers
from drivesynth.spec.campaign import Campaign, campaign_path, load_campaign
from drivesynth.spec.common import repo_root
from drivesynth.spec.requirements import Requirements, load_requirements
from drivesynth.verify.backlash import BACKLASH_KEYS
from drivesynth.verify.cases import (
    EVENT_AGG_KEYS,
    INDEX_KEYS,
    META_KEYS,
    PARAM_PREFIX,
    PER_EVENT_KEYS,
    SIM_KEYS,
    TRACE_KEYS,
    Context,
    expand,
)
from drivesynth.verify.confidence import CONFIDENCE, thin_operating_points
from drivesynth.verify.manoeuvre import MANOEUVRE_KEYS
from drivesynth.verify.sweep import run_cases
from drivesynth.verify.verdicts import check_requirements, evaluate_all, index_statistics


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

    @property
    def passed(self) -> bool:
        """True when no requirement fails."""
        return all(v["verdict"] != "fail" for v in self.verdicts)

    @property
    def exit_code(self) -> int:
        """0 when every requirement passes, 1 when one fails."""
        return 0 if self.passed else 1


def as_campaign(campaign: Campaign | str | os.PathLike | None) -> Campaign:
    """A campaign from a Campaign, a path, a name in verification/campaigns/ or None (default).

    Parameters
    ----------
    campaign : Campaign, str, path or None

    Returns
    -------
    Campaign
    """
    if isinstance(campaign, Campaign):
        return campaign
    return load_campaign(campaign_path(campaign))


def load_campaign_requirements(campaign: Campaign) -> list[Requirements]:
    """The campaign's requirement files, each checked against its indices and controllers.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    list of Requirements

    Raises
    ------
    drivesynth.base.errors.SpecError
        For an unknown index or controller name.
    """
    out = []
    for p in campaign.requirement_paths:
        r = load_requirements(p)
        check_requirements(r, campaign.controllers)
        out.append(r)
    return out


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
    """Rows of an indices.csv as dicts of strings (for :func:`~drivesynth.verify.cases.case_from_row`).

    Parameters
    ----------
    path : path

    Returns
    -------
    list of dict
    """
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _json_clean(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if hasattr(x, "item"):          # numpy scalars
        return _json_clean(x.item())
    return x


def to_json(obj) -> str:
    """JSON text of ``obj`` (indented, NaN and infinities as null, numpy scalars as numbers)."""
    return json.dumps(_json_clean(obj), indent=2, allow_nan=False) + "\n"



def default_out(campaign: Campaign) -> Path:
    """The default report folder, ``reports/<campaign name>/`` under the repository (or the working folder)."""
    root = repo_root() or Path.cwd()
    return root / "reports" / campaign.name


def _prepare_out(out) -> Path:
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise InputError(f"--out {p}: exists and is not a folder; fix: give a folder for indices.csv and summary.json")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {p}: cannot create the folder ({exc.strerror or exc}); fix: choose a writable "
                         "folder") from None
    return p


def verify_campaign(campaign: Campaign | str | os.PathLike | None = None, out=None, workers: int | None = None,
                    scheduler: str | None = None, progress: bool | None = None, client=None,
                    write: bool = True) -> Verification:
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

    Returns
    -------
    Verification
    """
    camp = as_campaign(campaign)
    reqs = load_campaign_requirements(camp)
    out_dir = None
    if write:
        out_dir = _prepare_out(out if out is not None else default_out(camp))
    cases = expand(camp)
    ctx = Context.of(camp)
    t0 = time.perf_counter()
    rows = run_cases(cases, ctx, workers=workers, scheduler=scheduler, progress=progress, client=client)
    wall = time.perf_counter() - t0
    ref = _campaign_ref(camp)
    verdicts = evaluate_all(reqs, rows, ref)
    summary = build_summary(camp, reqs, rows, verdicts, wall, workers, scheduler or (client and "client"))
    summary["by_controller"] = controller_verdicts(reqs, rows, ref)
    v = Verification(camp, reqs, rows, verdicts, summary, out_dir, wall)
    if write and out_dir is not None:
        csv_p, js_p = out_dir / "indices.csv", out_dir / "summary.json"
        atomic_write_text(csv_p, rows_to_csv(rows))
        atomic_write_text(js_p, to_json(summary))
        v.files = [csv_p, js_p]
    return v


def _campaign_ref(camp: Campaign) -> str:
    src = Path(camp.source)
    root = repo_root()
    try:
        if root is not None and src.resolve().parent == (root / "verification" / "campaigns").resolve():
            return src.stem
        return str(src.resolve().relative_to(Path.cwd().resolve()))
    except (ValueError, OSError):
        return str(src)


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
            "name": camp.name, "description": camp.campaign.description, "source": camp.source,
            "spec_hash": camp.spec_hash, "seed": camp.seed, "n_cases": len(rows),
            "vehicle": {"name": camp.vehicle.meta.name, "source": camp.vehicle.source,
                        "spec_hash": camp.vehicle.spec_hash},
            "controllers": sorted(camp.controllers),
            "requirements": [{"name": r.name, "source": r.source, "spec_hash": r.spec_hash} for r in reqs],
        },
        "verdict": "fail" if n_fail else "pass",
        "n_requirements": len(verdicts),
        "n_failed": n_fail,
        "requirements": verdicts,
        "simulation": {"status": statuses},
        "evidence": {"confidence": CONFIDENCE, "operating_points": thin_operating_points(rows)},
        "indices": index_statistics(rows, INDEX_KEYS),
        "run": {"wall_s": wall, "scenarios_per_s": len(rows) / wall if wall > 0 else None,
                "workers": workers if workers is not None else (None if scheduler else default_workers()),
                "scheduler": scheduler},
    }


__all__ = ["Verification", "as_campaign", "build_summary", "columns", "controller_verdicts", "default_out",
           "load_campaign_requirements", "read_indices_csv", "rows_to_csv", "to_json", "verify_campaign"]
