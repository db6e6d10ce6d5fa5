"""The verification report: one self-contained ``DIR/index.html`` (``drivesynth report DIR``).

    from drivesynth.report.html import write_report
    write_report("reports/ci")          # reads summary.json and indices.csv, writes index.html

Everything is in the one file: each figure is its data, embedded as JSON
(:mod:`drivesynth.report.figures`), and the page's own inline script draws it
when the page is opened (:mod:`drivesynth.report.script`); the style sheet is
inline, nothing is loaded from the network.  Sections: what was verified (vehicle, controllers, hashes,
version), the requirement table (each worst case links to its traces), the
distribution of every index per scenario class with the controllers side by
side, the worst cases re-simulated (replayed from their seed and
parameters) with their traces and backlash crossings, H_m against H_M, and
the energy residuals.

This module assembles the page; the sections are drawn by
:mod:`drivesynth.report.sections` (from summary.json and indices.csv) and
:mod:`drivesynth.report.evidence` (from what :mod:`drivesynth.verify.evidence`
replays).  The only slow pieces are simulations, the worst cases' replays and
the H_m-vs-H_M runs: they run on the process pool of
:mod:`drivesynth.report.pool` (and the comparison, which depends on the
vehicle alone, is kept in the user's cache folder by
:func:`~drivesynth.verify.evidence.model_agreement`).

A section that cannot be drawn (its drawing raises an InputError or a
SpecError: a scenario the comparison needs cannot be found, a worst case
cannot be replayed) is marked missing in the page with the reason, and the
caller is told (``missing``); the other sections are drawn all the same.

The file is written atomically (temporary file in DIR, then rename): a run
that fails or is interrupted leaves the previous ``index.html`` as it was.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.base.io import atomic_write_text
from drivesynth.report.evidence import hm_section, section_worst, worst_block
from drivesynth.report.markup import CSS, esc, fmt
from drivesynth.report.pool import fork_pool, run_now, submitter
from drivesynth.report.script import SCRIPT
from drivesynth.report.sections import section_distributions, section_energy, section_header, section_requirements
from drivesynth.spec.names import find_file
from drivesynth.spec.project import portable, search_roots
from drivesynth.verify.evidence import model_agreement, worst_cases
from drivesynth.verify.run import as_campaign, read_indices_csv
from drivesynth.verify.sweep import warm_integrators

__all__ = ["SECTIONS", "build_report", "missing_section", "write_report"]


def _load(dir_: Path):
    """(summary, rows) of the verification in ``dir_``; InputError naming the fix when they are missing."""
    sp, cp = dir_ / "summary.json", dir_ / "indices.csv"
    for p in (sp, cp):
        if not p.is_file():
            raise InputError(f"{p}: file not found; fix: run drivesynth verify CAMPAIGN --out {dir_} first "
                             "(it writes summary.json and indices.csv)")
    try:
        summary = json.loads(sp.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise InputError(f"{sp}: not JSON ({str(exc).splitlines()[0]}); fix: rerun drivesynth verify") from None
    if not isinstance(summary, dict) or "campaign" not in summary or "requirements" not in summary:
        raise InputError(f"{sp}: not a summary.json of drivesynth verify; fix: rerun drivesynth verify --out {dir_}")
    rows = read_indices_csv(cp)
    return summary, rows


def _campaign(summary: dict, campaign):
    """The campaign to replay from: ``campaign`` or the file summary.json names; None when not found."""
    src = campaign if campaign is not None else summary["campaign"].get("source")
    if isinstance(src, str):         # a summary names its files relative to the project (or the shipped defaults)
        src = find_file(src, Path.cwd(), search_roots()) or src
    try:
        return as_campaign(src)
    except (InputError, OSError, ValueError):
        return None


#: The report's sections: (anchor, title).
SECTIONS = (("what", "1. What was verified"), ("req", "2. Requirements"),
            ("dist", "3. Distribution of every index per scenario class"), ("worst", "4. Worst cases: time traces"),
            ("backlash", "5. Backlash crossings of the worst cases"),
            ("hm", "6. Reduced model H_m against the detailed model H_M"), ("energy", "7. Energy residuals"))


def missing_section(id_: str, title: str, reason: str) -> str:
    """The stand-in of a section that could not be drawn: its heading and the reason."""
    return (f'<h2 id="{esc(id_)}">{esc(title)}</h2>\n<p class="fail">This section is missing: it could not be '
            f"drawn ({esc(reason)}).</p>")


def build_report(dir_, campaign=None, compare_models: bool = True, workers: int | None = None,
                 missing: list | None = None) -> str:
    """The HTML text of the report of the verification in ``dir_``.

    A section whose drawing raises an :class:`~drivesynth.base.errors.InputError` (a SpecError too: e.g. a
    scenario the H_m-vs-H_M comparison needs cannot be found) is marked missing with the reason, and the
    other sections are drawn all the same.

    Parameters
    ----------
    dir_ : path
        The ``--out`` folder of ``drivesynth verify`` (summary.json, indices.csv).
    campaign : Campaign or path, optional
        The campaign to replay the worst cases from (default: the file summary.json names).
    compare_models : bool
        Draw section 6, H_m against H_M (False: left out, faster when it is not cached).
    workers : int, optional
        Processes running the simulations (replayed worst cases, the H_m comparison); default all
        cores, 1 runs them here.  The text is the same for any number.
    missing : list, optional
        Gets a ``(section title, reason)`` for each section marked missing.

    Returns
    -------
    str
        The page.
    """
    dir_ = Path(dir_)
    t0 = time.perf_counter()
    summary, rows = _load(dir_)
    camp = _campaign(summary, campaign)
    by_id = {r["case_id"]: r for r in rows}
    worst = [(cid, reqs, by_id.get(cid)) for cid, reqs in worst_cases(summary).items()] if camp is not None else []
    compare = compare_models and camp is not None
    why_not = ("Left out (<code>--no-compare</code>)." if not compare_models else
               "The campaign file was not found: vehicle unknown.")
    missing = [] if missing is None else missing

    def draw(heads, fn, *args):
        """``fn(*args)``, or each of ``heads`` marked missing with the reason when it raises an InputError."""
        try:
            return fn(*args)
        except InputError as exc:       # SpecError too: this section is marked, the others are drawn
            reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            missing.extend((title, reason) for _, title in heads)
            html = "\n".join(missing_section(id_, title, reason) for id_, title in heads)
            return html if len(heads) == 1 else (html, "", {})

    pool = None
    try:
        # the first worst case here, before any fork: it loads the compiled simulator once, and the
        # workers inherit it (a cold worker spends seconds on that, many times a worst case's replay)
        worst_f = [run_now(worst_block, camp, *worst[0])] if worst else []
        if compare:
            warm_integrators(("fast",))      # the comparison's H_M runs (the worst cases run on the campaign's)
        pool = fork_pool(workers, n_tasks=len(worst) + (3 if compare else 0))
        submit = submitter(pool)
        worst_f += [submit(worst_block, camp, *w) for w in worst[1:]]
        # sections 1-3 here while the pool replays
        parts = [draw([SECTIONS[0]], section_header, summary, camp), draw([SECTIONS[1]], section_requirements, summary),
                 draw([SECTIONS[2]], section_distributions, summary, rows)]
        # the comparison (cached, or its scenarios on the pool after the replays)
        hm_html = (draw([SECTIONS[5]], lambda: hm_section(model_agreement(
            camp.vehicle, submit if pool is not None else None), why_not)) if compare else hm_section(None, why_not))
        worst_html, bl, energy = draw(SECTIONS[3:5], section_worst, camp, worst_f)
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    parts += [worst_html, bl, hm_html, draw([SECTIONS[6]], section_energy, summary, rows, energy)]
    run = summary.get("run") or {}
    shown = portable(dir_)                     # the folder relative to the project: no machine's path in the page
    parts.append(f'<hr><p class="small">Written by drivesynth report from summary.json and indices.csv in '
                 f"{esc(shown)} (verification wall time {fmt(run.get('wall_s'), 3)} s; report "
                 f"{time.perf_counter() - t0:.1f} s). Regenerate with <code>drivesynth report {esc(shown)}</code>; "
                 "compare two runs with <code>drivesynth regress BASELINE.json CURRENT/summary.json</code>.</p>")
    name = summary["campaign"]["name"]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>drivesynth verification: {esc(name)}</title><style>{CSS}</style></head><body>\n"
            "<noscript><p><b>The figures of this report are drawn by its own script (inline, nothing is "
            "loaded): allow JavaScript for this page to see them.</b></p></noscript>\n"
            + "\n".join(parts) + f"\n<script>{SCRIPT}</script>\n</body></html>\n")


def write_report(dir_, campaign=None, compare_models: bool = True, workers: int | None = None,
                 shown_as=None, missing: list | None = None) -> Path:
    """Build the report (:func:`build_report`) and write ``dir_/index.html`` atomically.

    Parameters
    ----------
    dir_, campaign, compare_models, workers, missing
        As :func:`build_report` takes them.
    shown_as : path, optional
        The folder the page names as its source (default ``dir_``): the final folder when ``dir_`` is a
        staged folder that will replace it (:func:`drivesynth.base.io.staged_folder`).

    Returns
    -------
    Path
        ``dir_/index.html``.

    Raises
    ------
    drivesynth.base.errors.InputError
        When ``dir_`` is not a folder or lacks summary.json or indices.csv.
    """
    dir_ = Path(dir_)
    if not dir_.is_dir():
        raise InputError(f"{dir_}: not a folder; fix: give the --out folder of drivesynth verify")
    text = build_report(dir_, campaign, compare_models, workers, missing)
    if shown_as is not None:
        text = text.replace(esc(dir_), esc(Path(shown_as)))
    p = dir_ / "index.html"
    atomic_write_text(p, text)
    return p
