"""The report's sections drawn from ``summary.json`` and ``indices.csv``: what was verified, the
requirements, the distribution of every index and the energy residuals.

Each ``section_*`` function returns the HTML of its section; its figures are specs the page draws
(:mod:`drivesynth.report.figures`), so a section costs milliseconds.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from drivesynth import __version__
from drivesynth.report.figures import boxplot_index, energy_figure
from drivesynth.report.markup import anchor, esc, figure, fmt, sha256
from drivesynth.spec.project import portable
from drivesynth.verify.case_run import INDEX_KEYS
from drivesynth.verify.cases import Context
from drivesynth.verify.catalogue import describe, unit

__all__ = [
    "FEATURED",
    "column",
    "controller_matrix",
    "controller_order",
    "dist_block",
    "section_distributions",
    "section_energy",
    "section_header",
    "section_requirements",
]

#: The indices whose distributions come first, in this order; every other index follows.
FEATURED = (
    "peak_jerk", "event_peak_jerk", "first_shuffle_pp", "first_shuffle_pp_rel", "damping_ratio", "response_delay",
    "rise_time", "bl_max_impact_speed", "energy_residual", "vdv", "manoeuvre_time", "manoeuvre_peak_jerk",
    "manoeuvre_impact_speed", "omega_e_min", "omega_e_min_idle", "clutch_energy", "post_shift_pp",
)


def controller_order(rows) -> list[str]:
    """The controllers of the rows: the open loop first, then by name."""
    return sorted({r["controller"] for r in rows}, key=lambda c: (c != "open_loop", c))


def section_header(summary, camp) -> str:
    """The title, the verdict and section 1, what was verified (inputs, hashes, controllers).

    Parameters
    ----------
    summary : dict
        The ``summary.json`` of the verification.
    camp : Campaign or None
        The campaign (None: its file was not found; the controllers' settings are then unknown).

    Returns
    -------
    str
        HTML.
    """
    c = summary["campaign"]
    verdict = summary.get("verdict", "?")
    out = [f"<h1>Driveline verification report: campaign <code>{esc(c['name'])}</code></h1>",
           f"<p>{esc(c.get('description') or '')}</p>",
           f'<p><span class="badge {esc(verdict)}">{esc(verdict.upper())}</span> &nbsp; '
           f"{summary.get('n_requirements', 0) - summary.get('n_failed', 0)} of {summary.get('n_requirements', 0)} "
           f"requirements pass over {c.get('n_cases')} simulated cases.</p>",
           '<p class="explain">This report checks whether the driveline controllers meet the driveability '
           "requirements. Each <i>case</i> is one simulation of the detailed hybrid driveline model H_M (engine, "
           "clutch, gearbox, backlash, elastic shafts, tyre, vehicle) with one controller, one manoeuvre "
           "(a tip-in = sudden pedal press, tip-out = sudden release, launch, gear shift), one gear and speed "
           "and one sample of the uncertain vehicle parameters (mass, backlash gap, friction, ...). From the "
           "simulated longitudinal acceleration we compute comfort indices (jerk, shuffle oscillation, delay, "
           "backlash clunk) and compare the worst case over all cases with each requirement's limit.</p>",
           '<nav><a href="#what">What was verified</a><a href="#req">Requirements</a>'
           '<a href="#dist">Distributions</a><a href="#worst">Worst cases</a><a href="#backlash">Backlash</a>'
           '<a href="#hm">H_m vs H_M</a><a href="#energy">Energy</a></nav>',
           '<h2 id="what">1. What was verified</h2>',
           '<p class="explain">The exact inputs of this run: the hashes identify the spec files and gain files, '
           "so a reader can check that the report belongs to the controllers at hand.</p>",
           "<table><tr><th>item</th><th>value</th></tr>"]
    veh = c.get("vehicle") or {}
    rows = [("drivesynth version", __version__), ("campaign file", c.get("source")),
            ("campaign spec hash (sha256)", c.get("spec_hash")), ("master seed", c.get("seed")),
            ("vehicle", f"{veh.get('name')} ({veh.get('source')})"), ("vehicle spec hash", veh.get("spec_hash"))]
    for r in c.get("requirements", []):
        rows.append((f"requirements '{r.get('name')}'", f"{r.get('source')} (sha256 {r.get('spec_hash')})"))
    rows.append(("cases", c.get("n_cases")))
    status = summary.get("simulation", {}).get("status", {})
    rows.append(("H_M integrator ([campaign] method)", summary.get("simulation", {}).get("method", "fast")))
    rows.append(("simulation status", ", ".join(f"{k}: {n}" for k, n in sorted(status.items()))))
    out += [f"<tr><td>{esc(k)}</td><td><code>{esc(v)}</code></td></tr>" for k, v in rows]
    out.append("</table>")
    out.append("<h3>Controllers</h3><table><tr><th>name</th><th>kind</th><th>settings / gain file</th>"
               "<th>gain-file hash (sha256)</th></tr>")
    out += _controller_rows(c, camp)
    out.append("</table>")
    return "\n".join(out)


def _controller_rows(c, camp) -> list[str]:
    """The rows of the controllers table: kind, settings or gain file and its hash."""
    out = []
    if camp is None:
        for name in c.get("controllers", []):
            out.append(f"<tr><td>{esc(name)}</td><td colspan=3>(campaign file not found: settings unknown)</td></tr>")
        return out
    for name, spec in sorted(Context.of(camp).controllers.items()):
        kind = spec.get("kind", "?")
        if kind == "gain_file":
            f = spec.get("file")
            try:
                h = sha256(f)
            except OSError:
                h = "(file missing)"
            out.append(f"<tr><td>{esc(name)}</td><td>gain file</td><td><code>{esc(portable(f) if f else f)}</code></td>"
                       f"<td><code>{esc(h)}</code></td></tr>")
        else:
            sets = ", ".join(f"{k} = {v}" for k, v in spec.items() if k != "kind") or "-"
            out.append(f"<tr><td>{esc(name)}</td><td>{esc(kind)}</td><td>{esc(sets)}</td><td>-</td></tr>")
    return out


def section_requirements(summary) -> str:
    """Section 2: one row per requirement (verdict, worst value, limit, margin, worst case), then the
    requirements judged per controller (:func:`controller_matrix`).

    When the summary has them, the table also shows the normalised worst margin of the sampled cases
    (``sampling_margin``) and the worst-case search's result (``search``: its worst normalised margin and
    runs, its counterexamples), with a line on the search itself (``summary["falsification"]``); a summary
    without them gets the table without those columns.

    Parameters
    ----------
    summary : dict
        The ``summary.json`` of the verification.

    Returns
    -------
    str
        HTML.
    """
    reqs = summary.get("requirements", [])
    sampling = any("sampling_margin" in r for r in reqs)
    search = any(isinstance(r.get("search"), dict) for r in reqs)
    extra_head = (("<th>worst margin (sampling)</th>" if sampling else "")
                  + ("<th>worst margin (search)</th><th>search runs</th>" if search else ""))
    out = ['<h2 id="req">2. Requirements</h2>',
           '<p class="explain">One row per requirement. <b>limit</b>: the index must stay below (&le;) or above '
           "(&ge;) this value in every case the requirement applies to (scenario classes, controllers). "
           "<b>worst</b>: the worst value over those cases; <b>margin</b>: how far the worst case is from the "
           "limit (positive = passes). <b>P(violation) &le;</b>: how sure the verdict is: the 95 % "
           "Clopper-Pearson upper bound on the probability that a case drawn as the campaign draws them "
           "violates the requirement (100 clean cases bound it at 2.95 %). The worst case links to its "
           "re-simulated traces below; the command replays it alone."
           + (" <b>worst margin (sampling)</b>: the sampled worst case's margin normalised by the limit "
              "(margin / |limit|; the margin itself for a zero limit)." if sampling else "")
           + (" <b>worst margin (search)</b>: the smallest normalised margin a search over the campaign's "
              "parameter ranges found (negative = it found a violation, whose counterexample files are "
              "listed); <b>search runs</b>: the simulations the search spent on the requirement. A "
              "requirement passes only if neither the sampled cases nor the search violate it." if search else "")
           + "</p>",
           '<div class="wide"><table><tr><th>requirement</th><th>what</th><th>index</th><th>applies to</th>'
           "<th>verdict</th>"
           "<th>cases</th><th>failed</th><th>worst</th><th>limit</th><th>margin</th><th>P(violation) &le;</th>"
           f"{extra_head}<th>worst case</th></tr>"]
    for r in reqs:
        lim = f"{'&le;' if r['sense'] == 'max' else '&ge;'} {fmt(r['threshold'])}"
        wc = r.get("worst_case")
        wcs = (f'<a href="#{anchor(wc["case_id"])}">{esc(wc["case_id"])}</a><br>'
               f'<span class="small"><code>{esc(wc.get("replay", ""))}</code></span>') if wc else "–"
        cls = r["classes"] if isinstance(r["classes"], str) else ", ".join(r["classes"])
        ctl = r["controllers"] if isinstance(r["controllers"], str) else ", ".join(r["controllers"])
        extra = (f'<td class="num">{fmt(r.get("sampling_margin"))}</td>' if sampling else "") + (
            _search_cells(r.get("search")) if search else "")
        out.append(f'<tr id="req-{esc(r["id"])}"><td><b>{esc(r["id"])}</b></td><td>{esc(r.get("description", ""))}</td>'
                   f"<td><code>{esc(r['index'])}</code></td><td>{esc(cls)}; {esc(ctl)}</td>"
                   f'<td class="{esc(r["verdict"])}">{esc(r["verdict"])}</td><td class="num">{r["n_cases"]}</td>'
                   f'<td class="num">{r["n_failed"]}</td><td class="num">{fmt(r.get("worst_value"))}</td>'
                   f'<td class="num">{lim}</td><td class="num">{fmt(r.get("margin"))}</td>'
                   f'<td class="num">{_percent(r.get("p_violation_upper"))}</td>{extra}<td>{wcs}</td></tr>')
    out.append("</table></div>")
    out.append(_search_note(summary.get("falsification")))
    out.append(_thin_points(summary))
    out.append(controller_matrix(summary))
    return "\n".join(out)


def _search_cells(s) -> str:
    """The "worst margin (search)" and "search runs" cells of a requirement (dashes without a search)."""
    if not isinstance(s, dict):
        return '<td class="num">–</td><td class="num">–</td>'
    cx = s.get("counterexamples") or []
    files = "".join(f'<div class="cx"><code>{esc(c)}</code></div>' for c in cx)
    cls = ' fail' if s.get("violated") else ""
    note = " violated" if s.get("violated") else ""
    return (f'<td class="num{cls}">{fmt(s.get("worst_margin"))}{note}{files}</td>'
            f'<td class="num">{fmt(s.get("runs"))}</td>')


def _search_note(f) -> str:
    """A line on the worst-case search of ``summary["falsification"]`` ("" without one)."""
    if not isinstance(f, dict) or "method" not in f:
        return ""
    viol = f" ({f['n_violated']} with a violation)" if f.get("n_violated") else ""
    return (f'<p class="small">Worst-case search: {esc(f.get("method"))}, seed {esc(f.get("seed"))}, budget '
            f"{esc(f.get('budget'))} runs per target, {esc(f.get('runs'))} runs over {esc(f.get('n_targets'))} "
            f"targets{viol}.</p>")


def _percent(p) -> str:
    """A probability as a percentage ("–" for none)."""
    return "–" if p is None else f"{100 * p:.3g} %"


def _thin_points(summary) -> str:
    """A note on the operating points with too few draws for a bound below 5 % ("" when none)."""
    ops = (summary.get("evidence") or {}).get("operating_points")
    if not ops or not ops["n_thin"]:
        return ""
    rows = "".join(f"<tr><td>{esc(p['controller'])}</td><td>{esc(p['scenario'])}</td><td>{esc(p['gear'])}</td>"
                   f'<td class="num">{fmt(p["speed_kmh"])}</td><td class="num">{p["draws"]}</td></tr>'
                   for p in ops["points"][:20])
    more = f"<p class=\"small\">(and {ops['n_thin'] - 20} more)</p>" if ops["n_thin"] > 20 else ""
    return (f'<p class="small">{ops["n_thin"]} of {ops["n_points"]} operating points have fewer than '
            f"{ops['min_draws']} draws: too few for any verdict there to bound the violation probability below "
            "5 % even with no failure. The fewest:</p><table><tr><th>controller</th><th>scenario</th><th>gear</th>"
            f"<th>speed [km/h]</th><th>draws</th></tr>{rows}</table>{more}")


def controller_matrix(summary) -> str:
    """Requirements x controllers: each requirement judged on each controller's cases alone ("" when the
    summary has no per-controller verdicts)."""
    byc = summary.get("by_controller") or {}
    if not byc:
        return ""
    ctrls = list(byc)
    out = ["<h3>Per controller</h3>",
           '<p class="explain">The same requirements judged on each controller\'s own cases, side by side: '
           "verdict, worst value and (in brackets) failed / judged cases. A dash: the requirement does not apply "
           "to that controller (e.g. the closed-loop requirements to the open loop).</p>",
           "<table><tr><th>requirement</th>" + "".join(f"<th>{esc(c)}</th>" for c in ctrls) + "</tr>"]
    for r in summary.get("requirements", []):
        cells = []
        for c in ctrls:
            x = byc[c].get(r["id"])
            if x is None or x["verdict"] == "no_cases":
                cells.append('<td class="no_cases">&ndash;</td>')
                continue
            link = (f' <a href="#{anchor(x["worst_case_id"])}">&#8599;</a>'
                    if x["verdict"] == "fail" and x.get("worst_case_id") else "")
            cells.append(f'<td class="{esc(x["verdict"])}">{esc(x["verdict"])} {fmt(x["worst_value"])} '
                         f'<span class="small">({x["n_failed"]}/{x["n_cases"]})</span>{link}</td>')
        out.append(f'<tr><td><a href="#req-{esc(r["id"])}">{esc(r["id"])}</a></td>{"".join(cells)}</tr>')
    out.append("</table>")
    return "\n".join(out)


def section_distributions(summary, rows) -> str:
    """Section 3: the box plots of every index per scenario class (:func:`dist_block` for each).

    Parameters
    ----------
    summary : dict
        The ``summary.json`` (its requirements give the limit lines).
    rows : sequence of dict
        The rows of ``indices.csv``.

    Returns
    -------
    str
        HTML.
    """
    classes = sorted({r["class"] for r in rows})
    ctrls = controller_order(rows)
    req_lines: dict[str, list] = {}
    for r in summary.get("requirements", []):
        req_lines.setdefault(r["index"], []).append((r["threshold"], f"{r['id']} {'≤' if r['sense'] == 'max' else '≥'} "
                                                     f"{fmt(r['threshold'])}"))
    out = ['<h2 id="dist">3. Distribution of every index per scenario class</h2>',
           '<p class="explain">Box plots over all cases of each scenario class (x axis), one box per controller '
           "side by side (grey: open loop, no controller; blue: speed-difference damper; green: LQR; red: MPC; "
           "other colours: the shift and launch plans, each on its own scenario). A class appears only where "
           "the index has values (the shift and launch indices on the shifts and launches). "
           "The box spans the middle half of the cases, the line is the median, whiskers and dots show the "
           "spread and outliers. Dashed red lines are requirement limits on that index (a limit may apply "
           "only to some classes or controllers, see the table above). Point at a box for its numbers (cases, "
           "median, quartiles, whiskers, outliers). Indices with the same value in every case are listed at "
           "the end.</p>"]
    keys = [k for k in FEATURED if k in INDEX_KEYS] + [k for k in INDEX_KEYS if k not in FEATURED]
    where: dict = {}
    for i, r in enumerate(rows):
        where.setdefault((r["class"], r["controller"]), []).append(i)
    where = {g: np.asarray(ix) for g, ix in where.items()}
    const = []
    for k in keys:
        v = column(rows, k)
        b = dist_block(k, {g: v[ix] for g, ix in where.items()}, classes, ctrls, req_lines.get(k, []))
        if b is None:
            fin = v[np.isfinite(v)]
            const.append(f"{k} = {fmt(float(fin[0])) if fin.size else 'nan'}")
        else:
            out.append(b)
    if const:
        out.append(f'<p class="small">Same value in every case: {esc(", ".join(const))}.</p>')
    return "\n".join(out)


def column(rows, key) -> np.ndarray:
    """One column of the rows as floats (NaN where a cell is empty or not a number)."""
    return pd.to_numeric(pd.Series([r.get(key) for r in rows], dtype=object), errors="coerce").to_numpy(float)


def dist_block(key, groups, classes, ctrls, req_lines) -> str | None:
    """The heading, explanation and box plot of one index.

    Parameters
    ----------
    key : str
        The index.
    groups : dict
        (scenario class, controller) -> the values of its cases (the index's unit; NaN for none).
    classes, ctrls, req_lines
        As :func:`~drivesynth.report.figures.boxplot_index` takes them.

    Returns
    -------
    str or None
        HTML; None when the index has the same value in every case (nothing to plot).
    """
    v = np.concatenate(list(groups.values())) if groups else np.array([])
    fin = v[np.isfinite(v)]
    if fin.size == 0 or np.all(fin == fin[0]):
        return None
    u = unit(key)
    out = [f"<h3>{esc(key)}{f' [{esc(u)}]' if u else ''}</h3>"]
    text = describe(key)
    if text:
        out.append(f'<p class="small">{esc(text)}</p>')
    out.append(figure(boxplot_index(groups, key, classes, ctrls, req_lines), f"distribution of {key}"))
    return "\n".join(out)


def section_energy(summary, rows, energy) -> str:
    """Section 7: the energy residual of every case and the energy balance of the worst cases.

    Parameters
    ----------
    summary : dict
        The ``summary.json`` (the residual's statistics).
    rows : sequence of dict
        The rows of ``indices.csv``.
    energy : dict
        Case id -> energy balance (J) of each replayed worst case, in the order of the report.

    Returns
    -------
    str
        HTML.
    """
    out = ['<h2 id="energy">7. Energy residuals</h2>',
           '<p class="explain">A check of the simulation itself, not of the controllers: in every case the '
           "energy put in by the engine must equal the change of kinetic and elastic energy plus the work "
           "of the tyre, slope and friction losses. The residual is the relative imbalance; values near "
           "1e-9 mean the integration is accurate, the requirement <code>energy_balance</code> allows 1e-6.</p>"]
    classes = sorted({r["class"] for r in rows})
    out.append(figure(energy_figure(rows, classes, controller_order(rows)), "energy residuals"))
    st = (summary.get("indices") or {}).get("energy_residual", {})
    out.append(f"<p>Over all {st.get('n')} cases: max {fmt(st.get('max'))}, median {fmt(st.get('p50'))}.</p>")
    if energy:
        out.append("<p class=\"small\">Energy balance of the worst cases (J): W_in = ΔE_kin + ΔE_el + W_tire + "
                   "W_slope + W_diss + W_reset + residual.</p><table><tr><th>case</th>"
                   + "".join(f"<th>{k}</th>" for k in next(iter(energy.values()))) + "</tr>")
        for cid, e in energy.items():
            out.append(f'<tr><td><a href="#{anchor(cid)}">{esc(cid)}</a></td>'
                       + "".join(f'<td class="num">{fmt(v)}</td>' for v in e.values()) + "</tr>")
        out.append("</table>")
    return "\n".join(out)
