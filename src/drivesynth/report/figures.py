"""The report's figures as data: plain dicts the page draws in the browser (:mod:`drivesynth.report.script`).

Nothing is rendered here: each function returns a figure *spec* (JSON-ready) that
:func:`drivesynth.report.markup.figure` embeds in the page, and the page's own script draws it on a
canvas when the page is opened (no network: the script is inline).  The figures carry their data at
full resolution, so that the page can show the values under the pointer:

* :func:`boxplot_index`: one index per scenario class, one box per controller (quartiles, whiskers at
  1.5 IQR and outliers, as matplotlib draws them);
* :func:`trace_figure`: the time traces of a replayed case (:class:`~drivesynth.verify.evidence.CaseEvidence`);
* :func:`energy_figure`: the energy residual of every case;
* :func:`comparison_figure`: H_m against H_M on one scenario.

A sampled channel travels as :func:`encode`: its samples quantised to 16 bits over its own range
(the error is at most 1/131070 of that range, far below a pixel), base64; a state channel as its
change points (:func:`steps`).
"""

from __future__ import annotations

import base64
import math

import numpy as np

from drivesynth.base.signal import lowpass_zero_phase
from drivesynth.report.markup import num

__all__ = [
    "CTRL_COLORS",
    "TAB10",
    "boxplot_index",
    "box_stats",
    "comparison_figure",
    "ctrl_color",
    "decode",
    "encode",
    "energy_figure",
    "steps",
    "gear_ticks",
    "trace_figure",
]

#: matplotlib's tab10 colours ("C0" .. "C9").
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
         "#17becf")
#: The fixed colours of the four anti-shuffle controllers.
CTRL_COLORS = {"open_loop": "#888888", "damper": "#1f77b4", "lqr": "#2ca02c", "mpc": "#d62728"}
#: The labels of the finite-state machines' states on a trace's y axis.
CLUTCH_TICKS = [[0, "Open"], [1, "Slip"], [2, "Close"]]
BACKLASH_TICKS = [[0, "Coupled-Down"], [1, "Free"], [2, "Coupled-Up"]]

_Q = 65534          # the largest quantisation level; 65535 marks a NaN


def gear_ticks(n_gears: int) -> list:
    """The labels of the gearbox's states on a trace's y axis: R, N, 1..``n_gears``."""
    return [[-1, "R"], [0, "N"]] + [[g, str(g)] for g in range(1, int(n_gears) + 1)]


def ctrl_color(c, ctrls) -> str:
    """The controller's colour (CSS hex): fixed for the four anti-shuffle ones, else one of the colours
    they leave free (in the order of ``ctrls``)."""
    if c in CTRL_COLORS:
        return CTRL_COLORS[c]
    free = [TAB10[i] for i in (1, 4, 5, 6, 8, 9)] + ["#17becf", "#bcbd22", "#8c564b", "#e377c2", "#393b79",
                                                     "#637939", "#8c6d31", "#843c39", "#7b4173"]
    others = [x for x in ctrls if x not in CTRL_COLORS]
    return free[others.index(c) % len(free)] if c in others else TAB10[7]


def encode(y) -> list:
    """A sampled channel for the page: ``[lo, step, base64 of little-endian uint16 levels]``.

    Parameters
    ----------
    y : array_like
        The samples (any unit); NaN and infinities are kept as "no value".

    Returns
    -------
    list
        ``lo + step * level`` is a sample's value; level 65535 marks a non-finite sample.
    """
    y = np.asarray(y, dtype=float)
    fin = np.isfinite(y)
    lo, hi = (float(y[fin].min()), float(y[fin].max())) if fin.any() else (0.0, 0.0)
    step = (hi - lo) / _Q if hi > lo else 1.0
    q = np.full(y.shape, _Q + 1, dtype="<u2")
    q[fin] = np.rint((y[fin] - lo) / step).astype("<u2")
    return [lo, step, base64.b64encode(q.tobytes()).decode("ascii")]


def decode(enc) -> np.ndarray:
    """The samples :func:`encode` encoded (NaN where it marked no value), as the page decodes them."""
    lo, step, b64 = enc
    q = np.frombuffer(base64.b64decode(b64), dtype="<u2")
    return np.where(q == _Q + 1, np.nan, lo + step * q.astype(float))


def steps(t, v) -> dict:
    """A state channel as its change points: ``{"x": times (s), "y": states, "end": last time}``."""
    t, v = np.asarray(t, dtype=float), np.asarray(v)
    i = np.concatenate(([0], np.flatnonzero(v[1:] != v[:-1]) + 1))
    return {"x": [float(x) for x in t[i]], "y": [float(x) for x in v[i]], "end": float(t[-1])}


def _axis(t) -> dict:
    """The time axis of a trace: ``{"x0", "dx"}`` for a uniform grid, else every time :func:`encode`-d."""
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    if t.size > 1 and np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
        return {"x0": float(t[0]), "dx": float(dt[0]), "n": int(t.size)}
    return {"xs": encode(t), "n": int(t.size)}


def _line(axis, y, label, color, lw=1.0, dash=None) -> dict:
    s = {"t": "line", "x": axis, "y": encode(y), "label": label, "color": color, "lw": lw}
    if dash:
        s["dash"] = dash
    return s


def _step(t, v, label, color, lw=1.0, dash=None) -> dict:
    s = {"t": "step", **steps(t, v), "label": label, "color": color, "lw": lw}
    if dash:
        s["dash"] = dash
    return s


def _percentiles(v, ps) -> list[float]:
    """Linear-interpolated percentiles of a sorted array (numpy's default method)."""
    out = []
    for p in ps:
        x = p / 100.0 * (v.size - 1)
        i = int(math.floor(x))
        j = min(i + 1, v.size - 1)
        out.append(float(v[i] + (x - i) * (v[j] - v[i])))
    return out


def box_stats(v) -> dict:
    """Quartiles, whiskers and outliers of one box, as matplotlib's box plot computes them.

    Parameters
    ----------
    v : array_like
        Finite values (the index's unit), at least one.

    Returns
    -------
    dict
        ``n``, ``q1``, ``med``, ``q3`` (linear-interpolated percentiles), ``lo`` and ``hi`` (the furthest
        values within 1.5 IQR of the box) and ``out`` (the values beyond them).
    """
    v = np.sort(np.asarray(v, dtype=float))
    q1, med, q3 = _percentiles(v, (25, 50, 75))
    iqr = q3 - q1
    inside = v[(v >= q1 - 1.5 * iqr) & (v <= q3 + 1.5 * iqr)]
    lo, hi = (float(inside.min()), float(inside.max())) if inside.size else (q1, q3)
    return {"n": int(v.size), "q1": q1, "med": med, "q3": q3, "lo": min(lo, q1), "hi": max(hi, q3),
            "out": [float(f"{x:.6g}") for x in v[(v < lo) | (v > hi)]]}


def boxplot_index(groups, key, classes, ctrls, req_lines) -> dict:
    """Box plots of one index per scenario class, one box per controller that has values in that class.

    Parameters
    ----------
    groups : dict
        (scenario class, controller) -> the values of its cases (the index's unit); NaN values are left
        out, and so are the classes without any value (e.g. the pedal steps for a shift index).
    key : str
        The index (the y label; ``energy_residual`` is drawn on a log scale).
    classes, ctrls : sequence of str
        The scenario classes (x axis) and the controllers (the box order and colours).
    req_lines : sequence of (float, str)
        Requirement limits on the index, in its unit, and their labels (dashed red lines).

    Returns
    -------
    dict
        The figure spec (``kind`` "box").
    """
    vals = {}
    for g, v in groups.items():
        v = np.asarray(v, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            vals[g] = v
    classes = [cl for cl in classes if any((cl, c) in vals for c in ctrls)]
    shown = [c for c in ctrls if any((cl, c) in vals for cl in classes)]
    boxes = []
    for i, cl in enumerate(classes):
        here = [c for c in ctrls if (cl, c) in vals]
        w = 0.8 / len(here)
        for j, c in enumerate(here):
            boxes.append({"x": i - 0.4 + w * (j + 0.5), "w": w * 0.85, "c": shown.index(c), **box_stats(vals[(cl, c)])})
    return {"kind": "box", "ylabel": key, "ylog": key == "energy_residual", "classes": classes, "ctrls": shown,
            "colors": [ctrl_color(c, ctrls) for c in shown], "boxes": boxes,
            "limits": [[float(v), lab] for v, lab in req_lines], "h": 230}


def energy_figure(rows, classes, ctrls) -> dict:
    """|energy residual| of every case (log scale) per scenario class, one column of dots per controller.

    Parameters
    ----------
    rows : sequence of dict
        Case rows with ``class``, ``controller`` and ``energy_residual`` (relative; strings are fine).
    classes, ctrls : sequence of str
        The scenario classes (x axis) and the controllers (colours).

    Returns
    -------
    dict
        The figure spec (``kind`` "dots"); the dashed red line is the 1e-6 limit of the ``energy_balance``
        requirement.
    """
    groups: dict = {}
    for r in rows:
        v = abs(num(r["energy_residual"]))
        if math.isfinite(v):
            groups.setdefault((r["class"], r["controller"]), []).append(max(v, 1e-16))
    dots = []
    for j, c in enumerate(ctrls):
        for i, cl in enumerate(classes):
            v = groups.get((cl, c))
            if v:
                dots.append({"x": i - 0.3 + 0.6 * (j + 0.5) / len(ctrls), "c": j, "v": [float(f"{x:.3g}") for x in v]})
    return {"kind": "dots", "ylabel": "|energy residual| (relative)", "ylog": True, "classes": list(classes),
            "ctrls": list(ctrls), "colors": [ctrl_color(c, ctrls) for c in ctrls], "dots": dots,
            "limits": [[1e-6, "energy_balance ≤ 1e-06"]], "h": 250}


def trace_figure(ev, title) -> dict:
    """The panels of a replayed case: acceleration, jerk, speeds, torques, clutch (and gear), backlash.

    Parameters
    ----------
    ev : drivesynth.verify.evidence.CaseEvidence
        The replayed case: its trace (s, m/s^2, rpm, rad/s, N m, FSM states), its row (``man_t0``,
        ``man_t1`` in s shade a shift or launch) and its backlash crossings (a red line at each contact).
    title : str

    Returns
    -------
    dict
        The figure spec (``kind`` "lines"); the jerk is the derivative of the acceleration low-passed at
        10 Hz (zero phase), as the indices compute it.
    """
    res = ev.trace
    t = res.t
    fs = 1.0 / float(t[1] - t[0])
    a = res["a_vehicle"]
    af = lowpass_zero_phase(a, fs, 10.0)
    jerk = np.gradient(af, 1.0 / fs)
    x = _axis(t)
    gear, clutch = res["gearbox"], res["clutch"]
    shifting = bool(np.any(gear != gear[0]) or np.any(clutch != clutch[0]))
    speeds = [_line(x, res["engine_speed_rpm"], "engine", TAB10[0], 1.4),
              _line(x, res["omega_w"] * 30 / np.pi, "wheel", TAB10[2], 1.4)]
    if shifting:
        speeds.append(_line(x, res["omega_clutch"] * 30 / np.pi, "clutch plate", TAB10[1], 0.8, [5, 3]))
    panels = [
        {"ylabel": "accel. [m/s²]", "series": [_line(x, a, "a_vehicle", TAB10[0], 0.8),
                                                _line(x, af, "low-passed 10 Hz", TAB10[1], 1.2)]},
        {"ylabel": "jerk [m/s³]", "series": [_line(x, jerk, "jerk d(a_f)/dt", TAB10[3])]},
        {"ylabel": "speed [rpm]", "series": speeds},
        {"ylabel": "torque [N m]", "series": [_line(x, res["T_sma"], "semi-axle (shaft) torque T_sma", TAB10[0], 1.4),
                                               _line(x, res["T_e"], "engine torque T_e (applied)", TAB10[1], 0.8)]},
        {"ylabel": "clutch", "yticks": CLUTCH_TICKS, "ylim": [-0.15, 2.15], "h": 70,
         "series": [_step(t, clutch, "clutch", TAB10[0], 1.4)]},
    ]
    if shifting:
        top = int(res.n_gears) if res.n_gears is not None else max(1, int(np.max(gear)))
        panels.append({"ylabel": "gear", "yticks": gear_ticks(top), "ylim": [-1.3, top + 0.3], "h": 80,
                       "series": [_step(t, gear, "gear engaged", TAB10[5], 1.4)]})
    panels.append({"ylabel": "backlash", "yticks": BACKLASH_TICKS, "ylim": [-0.15, 2.15], "h": 70,
                   "series": [_step(t, res["backlash"], "backlash", TAB10[4], 1.4)]})
    t0, t1 = num(ev.row.get("man_t0")), num(ev.row.get("man_t1"))
    shade = [[t0, t1 if math.isfinite(t1) else float(t[-1])]] if math.isfinite(t0) else []
    return {"kind": "lines", "title": title, "panels": panels, "xr": [float(t[0]), float(t[-1])],
            "xlabel": "time [s]  (red lines: backlash contacts after a crossing; grey: the shift or launch)",
            "vlines": [float(c.t_contact) for c in ev.crossings], "shade": shade}


def comparison_figure(hM, hm, ht=None, title=None) -> dict:
    """Engine speed, vehicle speed, vehicle acceleration and clutch state of H_M and H_m over each other.

    Parameters
    ----------
    hM, hm : drivesynth.verify.evidence.Trace
        The runs of H_M and H_m (``.t`` in s; ``engine_speed_rpm``, ``v_vehicle_kmh``, ``a_vehicle`` in
        m/s^2, ``clutch``; H_M's ``omega_clutch`` in rad/s).
    ht : drivesynth.verify.evidence.Trace, optional
        H_m with H_M's friction table (a diagnostic, dotted).
    title : str, optional

    Returns
    -------
    dict
        The figure spec (``kind`` "lines"): H_M solid, H_m dashed, the diagnostic dotted.
    """
    runs = [(hM, "H_M", TAB10[0], 1.4, None), (hm, "H_m", TAB10[3], 1.1, [6, 4])]
    if ht is not None:
        runs.append((ht, "H_m with H_M's T_fric table (diagnostic)", TAB10[2], 0.9, [1.5, 2.5]))
    chans = [("engine_speed_rpm", "engine speed [rpm]"), ("v_vehicle_kmh", "vehicle [km/h]"),
             ("a_vehicle", "accel. [m/s²]")]
    panels = []
    for ch, ylab in chans:
        panels.append({"ylabel": ylab, "h": 150, "series": [_line(_axis(r.t), r[ch], lab, col, lw, dash)
                                                            for r, lab, col, lw, dash in runs]})
    panels[0]["series"].append(_line(_axis(hM.t), hM["omega_clutch"] * 30 / np.pi, "H_M clutch plate",
                                     "rgba(31,119,180,0.5)", 0.6))
    panels.append({"ylabel": "clutch", "yticks": CLUTCH_TICKS, "ylim": [-0.15, 2.15], "h": 90,
                   "series": [_step(r.t, r["clutch"], lab, col, lw, dash) for r, lab, col, lw, dash in runs]})
    return {"kind": "lines", "title": title or f"H_m vs H_M: {hM.scenario} ({hM.vehicle})", "panels": panels,
            "xr": [float(hM.t[0]), float(hM.t[-1])], "xlabel": "time [s]", "vlines": [], "shade": []}
