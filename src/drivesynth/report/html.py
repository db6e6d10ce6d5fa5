"""The verification report: one self-contained ``DIR/index.html`` (``drivesynth report DIR``).

    from drivesynth.report.html import write_report
    write_report("reports/ci")          # reads summary.json and indices.csv, writes index.html

Everything is in the one file: plots are PNGs (matplotlib, Agg) embedded as
base64 ``data:`` URIs, the style sheet is inline, nothing is loaded from the
network.  Sections: what was verified (vehicle, controllers, hashes,
version), the requirement table (each worst case links to its traces), the
distribution of every index per scenario class with the controllers side by
side, the worst cases re-simulated (replayed from their seed and
parameters) with their traces and backlash crossings, H_m against H_M, and
the energy residuals.

The file is written atomically (temporary file in DIR, then rename): a run
that fails or is interrupted leaves the previous ``index.html`` as it was.
"""

from __future__ import annotations

import base64
import hashlib
import html
import io
import json
import math
import time
from pathlib import Path

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.base.io import atomic_write_text
from drivesynth.report.plots import pyplot

CTRL_COLORS = {"open_loop": "#888888", "damper": "#1f77b4", "lqr": "#2ca02c", "mpc": "#d62728"}
#: Indices shown first (and their short explanation); every other index follows.
EXPLAIN = {
    "peak_jerk": "largest |da/dt| of the 10 Hz low-passed acceleration over the run (m/s^3); lower is better",
    "event_peak_jerk": "largest |da/dt| after a pedal step (m/s^3); lower is better",
    "first_shuffle_pp": "peak-to-peak of the first shuffle oscillation after a step (m/s^2); lower is better",
    "first_shuffle_pp_rel": "first shuffle peak-to-peak / size of the acceleration step; lower is better",
    "damping_ratio": "damping ratio of the shuffle oscillation (from the decay of successive peaks); higher is better",
    "response_delay": "time from the pedal step until the acceleration responds (s); lower is better",
    "rise_time": "10 % -> 90 % time of the acceleration step (s); lower is better",
    "bl_max_impact_speed": "largest relative speed at a backlash contact, the clunk (rad/s); lower is better",
    "energy_residual": "relative error of the whole-driveline energy balance (a check of the simulation)",
    "vdv": "vibration dose value of the ISO 2631 Wd-weighted acceleration (m/s^1.75); lower is better",
    "manoeuvre_time": "shifts and launches: from the start of the manoeuvre to the last gear change or clutch "
                      "lock-up (s); lower is better",
    "manoeuvre_peak_jerk": "shifts and launches: largest |da/dt| of the 10 Hz low-passed acceleration from the start "
                           "of the manoeuvre to 0.3 s after its end, the shunt (m/s^3); lower is better",
    "manoeuvre_impact_speed": "shifts and launches: largest relative speed at a backlash contact during the manoeuvre, "
                              "the clonk (rad/s); lower is better",
    "omega_e_min": "shifts and launches: lowest engine speed from the start of the manoeuvre (rad/s); a stall shows "
                   "here; higher is better",
    "omega_e_min_idle": "shifts and launches: the lowest engine speed over the idle speed (the stall requirement "
                        "judges this ratio); higher is better",
    "clutch_energy": "shifts and launches: energy dissipated by the slipping clutch (J), its wear; lower is better",
    "post_shift_pp": "shifts and launches: peak-to-peak of the low-passed acceleration in the 1 s after the end, the "
                     "shuffle left behind (m/s^2); lower is better",
}


# --------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------


def _png(fig, dpi=80) -> str:
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


#: What the figure tasks read (set by build_report before the pool forks; workers inherit it).
_SHARED: dict = {}


def _pool(workers, n_tasks):
    """A fork-based process pool for the figures, or None: one worker, one task, or no safe fork (not
    available, or other threads alive in this process: the sweep's own rule). The workers inherit _SHARED."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from drivesynth.base.parallel import default_workers, start_method

    n = min(default_workers() if workers is None else int(workers), n_tasks)
    if n <= 1 or start_method() != "fork":
        return None
    pyplot()          # imported once here: the forked workers inherit it
    return ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("fork"))


class _Now:
    """A finished "future" (the figures drawn here, without a pool)."""

    def __init__(self, value):
        self._v = value

    def result(self):
        return self._v


def _submitter(pool):
    """submit(fn, *args) -> an object with .result(): on the pool, or called at once without one."""
    if pool is None:
        return lambda fn, *a: _Now(fn(*a))
    return pool.submit


def _img(b64: str, alt: str, width: str = "100%") -> str:
    return f'<img alt="{html.escape(alt)}" style="max-width:{width}" src="data:image/png;base64,{b64}">'


def _e(x) -> str:
    return html.escape(str(x))


def _fmt(v, nd=4) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.{nd}g}"
    return str(v)


def _sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _anchor(case_id: str) -> str:
    return "case-" + "".join(c if c.isalnum() else "-" for c in str(case_id))


def _f(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


CSS = """
body{font-family:DejaVu Sans,Arial,sans-serif;margin:24px auto;max-width:1300px;color:#222;line-height:1.4}
h1{font-size:26px;margin-bottom:4px} h2{border-bottom:2px solid #ccc;padding-bottom:3px;margin-top:36px}
h3{margin-bottom:4px} p.explain{color:#444;background:#f4f6f8;border-left:4px solid #9ab;padding:6px 10px;margin:6px 0 12px}
table{border-collapse:collapse;margin:8px 0;font-size:13px} th,td{border:1px solid #ccc;padding:3px 7px;text-align:left}
th{background:#eef1f4} td.num{white-space:nowrap;text-align:right;font-family:DejaVu Sans Mono,monospace}
.pass{background:#dff3df;font-weight:bold;color:#185018} .fail{background:#f8d7d7;font-weight:bold;color:#801818}
.no_cases{background:#eee} .badge{display:inline-block;padding:2px 10px;border-radius:4px;font-size:18px}
code{background:#f0f0f0;padding:0 3px;font-size:12px} .small{font-size:12px;color:#555}
nav a{margin-right:14px}
"""


# --------------------------------------------------------------------------
# data
# --------------------------------------------------------------------------


def _load(dir_: Path):
    from drivesynth.verify.run import read_indices_csv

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
    from drivesynth.verify.run import as_campaign

    src = campaign if campaign is not None else summary["campaign"].get("source")
    try:
        return as_campaign(src)
    except (InputError, OSError, ValueError):
        return None


# --------------------------------------------------------------------------
# sections
# --------------------------------------------------------------------------


def _section_header(summary, camp) -> str:
    from drivesynth import __version__

    c = summary["campaign"]
    verdict = summary.get("verdict", "?")
    out = [f"<h1>Driveline verification report: campaign <code>{_e(c['name'])}</code></h1>",
           f"<p>{_e(c.get('description') or '')}</p>",
           f'<p><span class="badge {_e(verdict)}">{_e(verdict.upper())}</span> &nbsp; '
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
    rows.append(("simulation status", ", ".join(f"{k}: {n}" for k, n in sorted(status.items()))))
    out += [f"<tr><td>{_e(k)}</td><td><code>{_e(v)}</code></td></tr>" for k, v in rows]
    out.append("</table>")
    out.append("<h3>Controllers</h3><table><tr><th>name</th><th>kind</th><th>settings / gain file</th>"
               "<th>gain-file hash (sha256)</th></tr>")
    if camp is not None:
        from drivesynth.verify.cases import Context

        ctx = Context.of(camp)
        for name, spec in sorted(ctx.controllers.items()):
            kind = spec.get("kind", "?")
            if kind == "gain_file":
                f = spec.get("file")
                try:
                    h = _sha256(f)
                except OSError:
                    h = "(file missing)"
                out.append(f"<tr><td>{_e(name)}</td><td>gain file</td><td><code>{_e(f)}</code></td>"
                           f"<td><code>{_e(h)}</code></td></tr>")
            else:
                sets = ", ".join(f"{k} = {v}" for k, v in spec.items() if k != "kind") or "-"
                out.append(f"<tr><td>{_e(name)}</td><td>{_e(kind)}</td><td>{_e(sets)}</td><td>-</td></tr>")
    else:
        for name in c.get("controllers", []):
            out.append(f"<tr><td>{_e(name)}</td><td colspan=3>(campaign file not found: settings unknown)</td></tr>")
    out.append("</table>")
    return "\n".join(out)


def _section_requirements(summary) -> str:
    out = ['<h2 id="req">2. Requirements</h2>',
           '<p class="explain">One row per requirement. <b>limit</b>: the index must stay below (&le;) or above '
           "(&ge;) this value in every case the requirement applies to (scenario classes, controllers). "
           "<b>worst</b>: the worst value over those cases; <b>margin</b>: how far the worst case is from the "
           "limit (positive = passes). The worst case links to its re-simulated traces below; the command "
           "replays it alone.</p>",
           "<table><tr><th>requirement</th><th>what</th><th>index</th><th>applies to</th><th>verdict</th>"
           "<th>cases</th><th>failed</th><th>worst</th><th>limit</th><th>margin</th><th>worst case</th></tr>"]
    for r in summary.get("requirements", []):
        lim = f"{'&le;' if r['sense'] == 'max' else '&ge;'} {_fmt(r['threshold'])}"
        wc = r.get("worst_case")
        wcs = (f'<a href="#{_anchor(wc["case_id"])}">{_e(wc["case_id"])}</a><br>'
               f'<span class="small"><code>{_e(wc.get("replay", ""))}</code></span>') if wc else "–"
        cls = r["classes"] if isinstance(r["classes"], str) else ", ".join(r["classes"])
        ctl = r["controllers"] if isinstance(r["controllers"], str) else ", ".join(r["controllers"])
        out.append(f'<tr id="req-{_e(r["id"])}"><td><b>{_e(r["id"])}</b></td><td>{_e(r.get("description", ""))}</td>'
                   f"<td><code>{_e(r['index'])}</code></td><td>{_e(cls)}; {_e(ctl)}</td>"
                   f'<td class="{_e(r["verdict"])}">{_e(r["verdict"])}</td><td class="num">{r["n_cases"]}</td>'
                   f'<td class="num">{r["n_failed"]}</td><td class="num">{_fmt(r.get("worst_value"))}</td>'
                   f'<td class="num">{lim}</td><td class="num">{_fmt(r.get("margin"))}</td><td>{wcs}</td></tr>')
    out.append("</table>")
    out.append(_controller_matrix(summary))
    return "\n".join(out)


def _controller_matrix(summary) -> str:
    """Requirements x controllers: each requirement judged on each controller's cases alone."""
    byc = summary.get("by_controller") or {}
    if not byc:
        return ""
    ctrls = list(byc)
    out = ["<h3>Per controller</h3>",
           '<p class="explain">The same requirements judged on each controller\'s own cases, side by side: '
           "verdict, worst value and (in brackets) failed / judged cases. A dash: the requirement does not apply "
           "to that controller (e.g. the closed-loop requirements to the open loop).</p>",
           "<table><tr><th>requirement</th>" + "".join(f"<th>{_e(c)}</th>" for c in ctrls) + "</tr>"]
    for r in summary.get("requirements", []):
        cells = []
        for c in ctrls:
            x = byc[c].get(r["id"])
            if x is None or x["verdict"] == "no_cases":
                cells.append('<td class="no_cases">&ndash;</td>')
                continue
            link = (f' <a href="#{_anchor(x["worst_case_id"])}">&#8599;</a>'
                    if x["verdict"] == "fail" and x.get("worst_case_id") else "")
            cells.append(f'<td class="{_e(x["verdict"])}">{_e(x["verdict"])} {_fmt(x["worst_value"])} '
                         f'<span class="small">({x["n_failed"]}/{x["n_cases"]})</span>{link}</td>')
        out.append(f'<tr><td><a href="#req-{_e(r["id"])}">{_e(r["id"])}</a></td>{"".join(cells)}</tr>')
    out.append("</table>")
    return "\n".join(out)


def _ctrl_color(c, ctrls):
    """The controller's colour: fixed for the four anti-shuffle ones, else one of the tab10 colours they
    leave free (in the order of ``ctrls``)."""
    if c in CTRL_COLORS:
        return CTRL_COLORS[c]
    free = [f"C{i}" for i in (1, 4, 5, 6, 8, 9)] + ["#17becf", "#bcbd22", "#8c564b", "#e377c2", "#393b79",
                                                     "#637939", "#8c6d31", "#843c39", "#7b4173"]
    others = [x for x in ctrls if x not in CTRL_COLORS]
    return free[others.index(c) % len(free)] if c in others else "C7"


def _boxplot_index(rows, key, classes, ctrls, req_lines):
    """Box plots of ``key`` per scenario class, one box per controller that has values in that class (the
    classes without any value for it, e.g. the pedal steps for a shift index, are left out)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 2.7))
    vals = {}
    for r in rows:
        v = _f(r.get(key))
        if math.isfinite(v):
            vals.setdefault((r["class"], r["controller"]), []).append(v)
    classes = [cl for cl in classes if any((cl, c) in vals for c in ctrls)]
    handles = {}
    for i, cl in enumerate(classes):
        here = [c for c in ctrls if (cl, c) in vals]
        w = 0.8 / len(here)
        for j, c in enumerate(here):
            col = _ctrl_color(c, ctrls)
            bp = ax.boxplot([np.asarray(vals[(cl, c)])], positions=[i - 0.4 + w * (j + 0.5)], widths=w * 0.85,
                            patch_artist=True, manage_ticks=False, flierprops=dict(markersize=3, markeredgecolor=col))
            for b in bp["boxes"]:
                b.set_facecolor(col)
                b.set_alpha(0.55)
            handles.setdefault(c, bp["boxes"][0])
    for val, lab in req_lines:
        ax.axhline(val, color="r", ls="--", lw=0.9)
        ax.text(len(classes) - 0.5, val, f" {lab}", color="r", fontsize=7, va="bottom", ha="right")
    if key == "energy_residual":          # spans decades: 1e-10 .. the 1e-6 limit
        ax.set_yscale("log")
    ax.set_xticks(range(len(classes)), classes, fontsize=8)
    ax.set_xlim(-0.5, len(classes) - 0.5)
    ax.set_ylabel(key, fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    if handles:
        order = [c for c in ctrls if c in handles]
        ax.legend([handles[c] for c in order], order, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.subplots_adjust(left=0.07, right=0.91, bottom=0.12, top=0.96)
    return _png(fig, dpi=70)


def _section_distributions(summary, rows, submit=_submitter(None)) -> str:
    from drivesynth.verify.cases import INDEX_KEYS

    classes = sorted({r["class"] for r in rows})
    ctrls = sorted({r["controller"] for r in rows}, key=lambda c: (c != "open_loop", c))
    req_lines: dict[str, list] = {}
    for r in summary.get("requirements", []):
        req_lines.setdefault(r["index"], []).append((r["threshold"], f"{r['id']} {'≤' if r['sense'] == 'max' else '≥'} "
                                                     f"{_fmt(r['threshold'])}"))
    out = ['<h2 id="dist">3. Distribution of every index per scenario class</h2>',
           '<p class="explain">Box plots over all cases of each scenario class (x axis), one box per controller '
           "side by side (grey: open loop, no controller; blue: speed-difference damper; green: LQR; red: MPC; "
           "other colours: the shift and launch plans, each on its own scenario). A class appears only where "
           "the index has values (the shift and launch indices on the shifts and launches). "
           "The box spans the middle half of the cases, the line is the median, whiskers and dots show the "
           "spread and outliers. Dashed red lines are requirement limits on that index (a limit may apply "
           "only to some classes or controllers, see the table above). Indices with the same value in every "
           "case are listed at the end.</p>"]
    keys = [k for k in EXPLAIN if k in INDEX_KEYS] + [k for k in INDEX_KEYS if k not in EXPLAIN]
    const = []
    blocks = [f.result() for f in [submit(_dist_block, k, classes, ctrls, req_lines.get(k, [])) for k in keys]]
    for k, b in zip(keys, blocks):
        if b is None:
            v = np.array([_f(r.get(k)) for r in rows])
            fin = v[np.isfinite(v)]
            const.append(f"{k} = {_fmt(float(fin[0])) if fin.size else 'nan'}")
        else:
            out.append(b)
    if const:
        out.append(f'<p class="small">Same value in every case: {_e(", ".join(const))}.</p>')
    return "\n".join(out)


def _dist_block(key, classes, ctrls, req_lines) -> str | None:
    """The heading, explanation and box plot of one index (None: the same value in every case)."""
    from drivesynth.verify.catalogue import INDEX_UNITS

    rows = _SHARED["rows"]          # set by build_report (and inherited by the pool's workers)
    v = np.array([_f(r.get(key)) for r in rows])
    fin = v[np.isfinite(v)]
    if fin.size == 0 or np.all(fin == fin[0]):
        return None
    unit = INDEX_UNITS.get(key, "")
    out = [f"<h3>{_e(key)}{f' [{_e(unit)}]' if unit else ''}</h3>"]
    if key in EXPLAIN:
        out.append(f'<p class="small">{_e(EXPLAIN[key])}</p>')
    out.append(_img(_boxplot_index(rows, key, classes, ctrls, req_lines), f"distribution of {key}"))
    return "\n".join(out)


def _trace_figure(cr, title):
    from drivesynth.verify.indices import lowpass_zero_phase

    plt = pyplot()
    res = cr.result
    t = res.t
    fs = 1.0 / float(t[1] - t[0])
    a = res["a_vehicle"]
    af = lowpass_zero_phase(a, fs, 10.0)
    jerk = np.gradient(af, 1.0 / fs)
    fig, ax = plt.subplots(6, 1, figsize=(11, 10), sharex=True)
    ax[0].plot(t, a, lw=0.8, label="a_vehicle")
    ax[0].plot(t, af, lw=1.2, label="low-passed 10 Hz")
    ax[0].set_ylabel("accel. [m/s²]")
    ax[1].plot(t, jerk, color="C3", lw=1.0, label="jerk d(a_f)/dt")
    ax[1].set_ylabel("jerk [m/s³]")
    ax[2].plot(t, res["engine_speed_rpm"], label="engine")
    ax[2].plot(t, res["omega_w"] * 30 / np.pi, label="wheel", color="C2")
    ax[2].set_ylabel("speed [rpm]")
    ax[3].plot(t, res["T_sma"], label="semi-axle (shaft) torque T_sma")
    ax[3].plot(t, res["T_e"], lw=0.8, label="engine torque T_e (applied)")
    ax[3].set_ylabel("torque [N m]")
    ax[4].step(t, res["clutch"], where="post", label="clutch")
    ax[4].set_yticks([0, 1, 2], ["Open", "Slip", "Close"])
    gear = res["gearbox"]
    if np.any(gear != gear[0]) or np.any(res["clutch"] != res["clutch"][0]):
        # a shift or launch: the clutch plate's speed beside the engine's, the engaged gear beside the clutch
        ax[2].plot(t, res["omega_clutch"] * 30 / np.pi, lw=0.8, ls="--", color="C1", label="clutch plate")
        g2 = ax[4].twinx()
        g2.step(t, gear, where="post", color="C5", lw=1.0, label="gear engaged")
        g2.set_ylim(-1.3, 5.3)
        g2.set_yticks(range(-1, 6), ["R", "N", "1", "2", "3", "4", "5"], fontsize=7)
        g2.set_ylabel("gear", fontsize=8)
        g2.legend(loc="lower right", fontsize=7)
    t0, t1 = _f(cr.row.get("man_t0")), _f(cr.row.get("man_t1"))
    if math.isfinite(t0):
        for a_ in ax:
            a_.axvspan(t0, t1 if math.isfinite(t1) else t[-1], color="0.85", alpha=0.5, lw=0)
    ax[5].step(t, res["backlash"], where="post", color="C4", label="backlash")
    ax[5].set_yticks([0, 1, 2], ["Coupled-Down", "Free", "Coupled-Up"], fontsize=7)
    for c in cr.backlash.crossings:
        for a_ in ax:
            a_.axvline(c.t_contact, color="r", lw=0.5, alpha=0.5)
    for a_ in ax:
        a_.grid(alpha=0.3)
        a_.legend(loc="upper right", fontsize=7)
    ax[5].set_xlabel("time [s]  (red lines: backlash contacts after a crossing; grey: the shift or launch)")
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.96, bottom=0.06, top=0.95, hspace=0.12)
    return _png(fig, dpi=70)


def _worst_cases(summary):
    seen: dict[str, list[str]] = {}
    for r in summary.get("requirements", []):
        wc = r.get("worst_case")
        if wc:
            seen.setdefault(wc["case_id"], []).append(r["id"])
    # a controller's own worst case of a requirement it fails (linked from the per-controller table)
    for c, vs in (summary.get("by_controller") or {}).items():
        for rid, x in vs.items():
            if x["verdict"] == "fail" and x.get("worst_case_id"):
                tag = f"{rid} ({c})"
                lst = seen.setdefault(x["worst_case_id"], [])
                if rid not in lst and tag not in lst:
                    lst.append(tag)
    return seen


def _section_worst(summary, camp, futures=None) -> tuple[str, str, dict]:
    """Section 4 and 5; ``futures``: the results of :func:`_worst_block` per worst case, in the order of
    :func:`_worst_cases` (default: computed here)."""
    worst = _worst_cases(summary)
    out = ['<h2 id="worst">4. Worst cases: time traces</h2>',
           '<p class="explain">Every case that is the worst case of some requirement, re-simulated from its '
           "seed and parameters (the same run as in the campaign). Panels: vehicle acceleration (raw and "
           "10 Hz low-passed), the jerk (its derivative, the felt \"kick\"), engine and wheel speed, the "
           "semi-axle shaft torque with the engine torque, the clutch state and the backlash state (Free = "
           "the gear teeth are in the gap, no torque is transmitted; each Free -> Coupled transition is an "
           "impact).</p>"]
    bl = ['<h2 id="backlash">5. Backlash crossings of the worst cases</h2>',
          '<p class="explain">A <i>crossing</i> is a traversal of the backlash gap from one flank to the '
          "other; its impact speed (relative speed at contact) makes the clunk. The requirement is at most "
          "one crossing per torque reversal, none back against the torque.</p>",
          "<table><tr><th>case</th><th>crossing</th><th>direction</th><th>leave [s]</th><th>contact [s]</th>"
          "<th>time in gap [s]</th><th>impact speed [rad/s]</th><th>torque reversal</th><th>against torque</th></tr>"]
    energy = {}
    if camp is None:
        out.append("<p>The campaign file was not found, so the worst cases could not be replayed.</p>")
        bl.append("</table>")
        return "\n".join(out), "\n".join(bl), energy
    if futures is None:
        futures = [_Now(_worst_block(cid, reqs)) for cid, reqs in worst.items()]
    for o, b, (cid, e) in [f.result() for f in futures]:
        out.extend(o)
        bl.extend(b)
        energy[cid] = e
    bl.append("</table>")
    return "\n".join(out), "\n".join(bl), energy


def _worst_block(cid, reqs):
    """Re-simulate one worst case: its heading, figures and trace (out), its backlash rows (bl), its energy."""
    from drivesynth.verify.cases import Context, expand, find_case, run_case

    camp = _SHARED["camp"]
    if "cases" not in _SHARED:
        _SHARED["ctx"], _SHARED["cases"] = Context.of(camp), expand(camp)
        _SHARED["by_id"] = {r["case_id"]: r for r in _SHARED["rows"]}
    ctx, cases, by_id = _SHARED["ctx"], _SHARED["cases"], _SHARED["by_id"]
    out, bl = [], []
    case = find_case(cases, cid)
    cr = run_case(case, ctx, keep=True)
    r = cr.row
    st = by_id.get(cid, {})
    same = all(abs(_f(st.get(k)) - _f(r.get(k))) <= 1e-9 * max(1.0, abs(_f(r.get(k))))
               or (math.isnan(_f(st.get(k))) and math.isnan(_f(r.get(k))))
               for k in ("peak_jerk", "first_shuffle_pp", "damping_ratio", "energy_residual",
                         "manoeuvre_peak_jerk", "omega_e_min")) if st else None
    energy = cr.result.energy.as_dict()
    links = ", ".join(f'<a href="#req-{_e(x)}">{_e(x)}</a>' for x in reqs)
    params = ", ".join(f"{k} = {_fmt(v, 5) if not isinstance(v, list) else '[' + ', '.join(_fmt(x, 3) for x in v) + ']'}"
                       for k, v in case.params.items()) or "nominal"
    out.append(f'<h3 id="{_anchor(cid)}">{_e(cid)}: {_e(r["controller"])} on {_e(r["scenario"])} '
               f"({_e(r['class'])})</h3>")
    out.append(f'<p class="small">worst case of: {links}. Gear {r["gear"]}, {_fmt(r["speed_kmh"])} km/h, '
               f"seed {case.seed}; parameters: {_e(params)}. Replay: "
               f"<code>{_e(f'drivesynth verify {camp.source} --case {cid} --trace case.csv')}</code>. "
               + ("Replayed indices equal the stored ones." if same else
                  "<b>Replayed indices differ from indices.csv (the code or the specs changed since the "
                  "run).</b>" if same is False else "") + "</p>")
    if math.isnan(_f(r.get("man_t0"))):
        out.append(f'<p class="small">peak jerk {_fmt(r["peak_jerk"])} m/s³, first shuffle p-p '
                   f"{_fmt(r['first_shuffle_pp'])} m/s², damping ratio {_fmt(r['damping_ratio'])}, response "
                   f"delay {_fmt(r['response_delay'])} s, backlash crossings {_fmt(r['bl_crossings'])}, max "
                   f"impact {_fmt(r['bl_max_impact_speed'])} rad/s, energy residual "
                   f"{_fmt(r['energy_residual'])}</p>")
    else:                   # a shift or launch: its own figures
        out.append(f'<p class="small">{_e(r["class"])} from {_fmt(r["man_t0"])} s to '
                   f"{_fmt(r['man_t1'])} s ({_fmt(r['manoeuvre_time'])} s), locked at the end: "
                   f"{'yes' if r['lockup'] == 1.0 else 'no'}; peak jerk {_fmt(r['manoeuvre_peak_jerk'])} m/s³, "
                   f"max impact {_fmt(r['manoeuvre_impact_speed'])} rad/s, lowest engine speed "
                   f"{_fmt(r['omega_e_min'])} rad/s, clutch energy {_fmt(r['clutch_energy'])} J, energy "
                   f"residual {_fmt(r['energy_residual'])}</p>")
    out.append(_img(_trace_figure(cr, f"{cid}: {r['controller']} on {r['scenario']}"), f"traces of {cid}"))
    cs = cr.backlash.crossings
    if not cs:
        bl.append(f'<tr><td><a href="#{_anchor(cid)}">{_e(cid)}</a></td><td colspan=8>no crossing</td></tr>')
    for i, c in enumerate(cs, start=1):
        bl.append(f'<tr><td><a href="#{_anchor(cid)}">{_e(cid)}</a></td><td class="num">{i}</td>'
                  f"<td>{'Down → Up' if c.direction > 0 else 'Up → Down'}</td>"
                  f'<td class="num">{c.t_leave:.4f}</td><td class="num">{c.t_contact:.4f}</td>'
                  f'<td class="num">{c.time_in_gap:.4f}</td><td class="num">{c.impact_speed:+.3f}</td>'
                  f'<td class="num">{c.reversal if c.reversal >= 0 else "before first"}</td>'
                  f"<td class=\"{'fail' if c.against else ''}\">{'yes' if c.against else 'no'}</td></tr>")
    return out, bl, (cid, energy)


def _section_hm(summary, camp, dir_: Path, compare_models: bool) -> str:
    out = ['<h2 id="hm">6. Reduced model H_m against the detailed model H_M</h2>',
           '<p class="explain">The controllers are designed on the reduced model H_m (a few linear modes per '
           "gear) and verified here on the detailed hybrid model H_M. This section shows how close the two "
           "models are: the shuffle (driveline oscillation) frequency and damping per gear, and three "
           "manoeuvres simulated on both (H_M solid, H_m dashed). Small differences mean the design model "
           "is trustworthy.</p>"]
    if not compare_models:
        out.append("<p>Left out (<code>--no-compare</code>).</p>")
        return "\n".join(out)
    if camp is None:
        out.append("<p>The campaign file was not found: vehicle unknown.</p>")
        return "\n".join(out)
    from drivesynth.report.comparison import plot_comparison
    from drivesynth.verify.agreement import compare

    cmp = compare(camp.vehicle, keep_results=True)
    results = cmp.pop("_results")
    out.append("<table><tr><th>gear</th><th>H_m f_d [Hz]</th><th>H_m ζ</th><th>H_M f_d [Hz]</th><th>H_M ζ</th>"
               "<th>frequency error</th></tr>")
    for r in cmp["shuffle"]:
        hM = r["H_M"] or {}
        err = f"{100 * r['f_rel_error']:+.2f} %" if r["f_rel_error"] is not None else "n/a"
        out.append(f'<tr><td>{r["gear"]}</td><td class="num">{_fmt(r["H_m"]["f_d_hz"])}</td>'
                   f'<td class="num">{_fmt(r["H_m"]["zeta"])}</td><td class="num">{_fmt(hM.get("f_d_hz"))}</td>'
                   f'<td class="num">{_fmt(hM.get("zeta"))}</td><td class="num">{err}</td></tr>')
    out.append("</table>")
    out.append("<p>Targets: " + ", ".join(f"{_e(k)} <b class=\"{'pass' if v['met'] else 'fail'}\">"
                                          f"{'met' if v['met'] else 'missed'}</b>" for k, v in cmp["targets"].items())
               + "</p>")
    import tempfile

    for name, (hM, hm, ht) in results.items():
        s = cmp["scenarios"][name]
        with tempfile.TemporaryDirectory(dir=dir_) as td:
            p = Path(td) / "c.png"
            plot_comparison(hM, hm, p, ht)
            b64 = base64.b64encode(p.read_bytes()).decode("ascii")
        ss = s["steady_state"]["v_rel_error"]
        out.append(f"<h3>{_e(name)}</h3><p class=\"small\">{_e(s.get('description') or '')} Steady-state speed "
                   f"error {100 * ss:+.3f} %, engine speed difference rms {_fmt(s['engine_speed_rpm_diff']['rms'])} "
                   "rpm.</p>")
        out.append(_img(b64, f"H_m vs H_M on {name}", "900px"))
    return "\n".join(out)


def _hm_task(summary, dir_, compare_models):
    return _section_hm(summary, _SHARED["camp"], dir_, compare_models)


def _section_energy(summary, rows, energy) -> str:
    plt = pyplot()
    out = ['<h2 id="energy">7. Energy residuals</h2>',
           '<p class="explain">A check of the simulation itself, not of the controllers: in every case the '
           "energy put in by the engine must equal the change of kinetic and elastic energy plus the work "
           "of the tyre, slope and friction losses. The residual is the relative imbalance; values near "
           "1e-9 mean the integration is accurate, the requirement <code>energy_balance</code> allows 1e-6.</p>"]
    classes = sorted({r["class"] for r in rows})
    ctrls = sorted({r["controller"] for r in rows}, key=lambda c: (c != "open_loop", c))
    fig, ax = plt.subplots(figsize=(12, 3))
    for j, c in enumerate(ctrls):
        for i, cl in enumerate(classes):
            v = np.array([_f(r["energy_residual"]) for r in rows if r["class"] == cl and r["controller"] == c])
            v = np.abs(v[np.isfinite(v)])
            if v.size:
                x = i - 0.3 + 0.6 * (j + 0.5) / len(ctrls) + np.linspace(-0.03, 0.03, v.size)
                ax.scatter(x, np.maximum(v, 1e-16), s=12, color=_ctrl_color(c, ctrls),
                           label=c if i == 0 or c not in ax.get_legend_handles_labels()[1] else None)
    ax.set_yscale("log")
    ax.axhline(1e-6, color="r", ls="--", lw=0.9)
    ax.set_xticks(range(len(classes)), classes, fontsize=8)
    ax.set_ylabel("|energy residual| (relative)")
    ax.grid(alpha=0.3)
    h, lab = ax.get_legend_handles_labels()
    uniq = dict(zip(lab, h))
    ax.legend(uniq.values(), uniq.keys(), fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.subplots_adjust(left=0.07, right=0.91, bottom=0.12, top=0.96)
    out.append(_img(_png(fig, dpi=70), "energy residuals"))
    st = (summary.get("indices") or {}).get("energy_residual", {})
    out.append(f"<p>Over all {st.get('n')} cases: max {_fmt(st.get('max'))}, median {_fmt(st.get('p50'))}.</p>")
    if energy:
        out.append("<p class=\"small\">Energy balance of the worst cases (J): W_in = ΔE_kin + ΔE_el + W_tire + "
                   "W_slope + W_diss + W_reset + residual.</p><table><tr><th>case</th>"
                   + "".join(f"<th>{k}</th>" for k in next(iter(energy.values()))) + "</tr>")
        for cid, e in energy.items():
            out.append(f'<tr><td><a href="#{_anchor(cid)}">{_e(cid)}</a></td>'
                       + "".join(f'<td class="num">{_fmt(v)}</td>' for v in e.values()) + "</tr>")
        out.append("</table>")
    return "\n".join(out)


# --------------------------------------------------------------------------
# the report
# --------------------------------------------------------------------------


def build_report(dir_, campaign=None, compare_models: bool = True, workers: int | None = None) -> str:
    """The HTML text of the report of the verification in ``dir_``.

    The figures (box plots, re-simulated worst cases, the H_m comparison) are drawn by ``workers``
    processes (default: all cores; 1 draws them here); the text is the same for any number."""
    dir_ = Path(dir_)
    t0 = time.perf_counter()
    summary, rows = _load(dir_)
    camp = _campaign(summary, campaign)
    _SHARED.clear()
    _SHARED.update(rows=rows, camp=camp)
    worst_items = list(_worst_cases(summary).items()) if camp is not None else []
    pool = None
    try:
        # the first worst case here, before any fork: it loads the compiled simulator and matplotlib once, and
        # the workers inherit them (a cold worker spends 3 s on that, seven times a worst case's replay)
        worst_f = [_Now(_worst_block(*worst_items[0]))] if worst_items else []
        pool = _pool(workers, n_tasks=len(worst_items) + 40)
        submit = _submitter(pool)
        # the longest tasks go out first (the H_m comparison, the re-simulated worst cases), the box plots
        # after them; each section then collects its results in order
        hm = submit(_hm_task, summary, dir_, compare_models)
        worst_f += [submit(_worst_block, cid, reqs) for cid, reqs in worst_items[1:]]
        parts = [_section_header(summary, camp), _section_requirements(summary),
                 _section_distributions(summary, rows, submit)]
        worst, bl, energy = _section_worst(summary, camp, worst_f)
        hm_html = hm.result()
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        _SHARED.clear()
    parts += [worst, bl, hm_html, _section_energy(summary, rows, energy)]
    run = summary.get("run") or {}
    parts.append(f'<hr><p class="small">Written by drivesynth report from {_e(dir_ / "summary.json")} and '
                 f"{_e(dir_ / 'indices.csv')} (verification wall time {_fmt(run.get('wall_s'), 3)} s; report "
                 f"{time.perf_counter() - t0:.1f} s). Regenerate with <code>drivesynth report {_e(dir_)}</code>; "
                 "compare two runs with <code>drivesynth regress BASELINE.json CURRENT/summary.json</code>.</p>")
    name = summary["campaign"]["name"]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>drivesynth verification: {_e(name)}</title><style>{CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def write_report(dir_, campaign=None, compare_models: bool = True, workers: int | None = None) -> Path:
    """Build the report and write ``dir_/index.html`` atomically; return its path."""

    dir_ = Path(dir_)
    if not dir_.is_dir():
        raise InputError(f"{dir_}: not a folder; fix: give the --out folder of drivesynth verify")
    text = build_report(dir_, campaign, compare_models, workers)
    p = dir_ / "index.html"
    atomic_write_text(p, text)
    return p


__all__ = ["build_report", "write_report"]
