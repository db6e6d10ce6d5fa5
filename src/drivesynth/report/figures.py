"""The report's figures (matplotlib, Agg), each returned as a base64 PNG for a ``data:`` URI.

* :func:`boxplot_index`: one index per scenario class, one box per controller;
* :func:`trace_figure`: the time traces of a replayed case (:class:`~drivesynth.verify.evidence.CaseEvidence`);
* :func:`energy_figure`: the energy residual of every case;
* :func:`comparison_png`: H_m against H_M on one scenario (:func:`~drivesynth.report.comparison.plot_comparison`).
"""

from __future__ import annotations

import base64
import io
import math
import tempfile
from pathlib import Path

import numpy as np

from drivesynth.base.signal import lowpass_zero_phase
from drivesynth.report.comparison import plot_comparison
from drivesynth.report.markup import num
from drivesynth.report.plots import pyplot

__all__ = ["CTRL_COLORS", "boxplot_index", "comparison_png", "ctrl_color", "energy_figure", "png", "trace_figure"]

#: The fixed colours of the four anti-shuffle controllers.
CTRL_COLORS = {"open_loop": "#888888", "damper": "#1f77b4", "lqr": "#2ca02c", "mpc": "#d62728"}


def png(fig, dpi=80) -> str:
    """A matplotlib figure as a base64 PNG (``dpi`` dots per inch); the figure is closed."""
    plt = pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def ctrl_color(c, ctrls):
    """The controller's colour: fixed for the four anti-shuffle ones, else one of the tab10 colours they
    leave free (in the order of ``ctrls``)."""
    if c in CTRL_COLORS:
        return CTRL_COLORS[c]
    free = [f"C{i}" for i in (1, 4, 5, 6, 8, 9)] + ["#17becf", "#bcbd22", "#8c564b", "#e377c2", "#393b79",
                                                     "#637939", "#8c6d31", "#843c39", "#7b4173"]
    others = [x for x in ctrls if x not in CTRL_COLORS]
    return free[others.index(c) % len(free)] if c in others else "C7"


def boxplot_index(samples, key, classes, ctrls, req_lines) -> str:
    """Box plots of one index per scenario class, one box per controller that has values in that class.

    Parameters
    ----------
    samples : sequence of (str, str, float)
        (scenario class, controller, value) of every case, in the order of the cases; NaN values are left
        out, and so are the classes without any value (e.g. the pedal steps for a shift index).
    key : str
        The index (the y label; ``energy_residual`` is drawn on a log scale).
    classes, ctrls : sequence of str
        The scenario classes (x axis) and the controllers (the box order and colours).
    req_lines : sequence of (float, str)
        Requirement limits on the index, in its unit, and their labels (dashed red lines).

    Returns
    -------
    str
        The base64 PNG.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 2.7))
    vals = {}
    for cl, c, v in samples:
        if math.isfinite(v):
            vals.setdefault((cl, c), []).append(v)
    classes = [cl for cl in classes if any((cl, c) in vals for c in ctrls)]
    handles = {}
    for i, cl in enumerate(classes):
        here = [c for c in ctrls if (cl, c) in vals]
        w = 0.8 / len(here)
        for j, c in enumerate(here):
            col = ctrl_color(c, ctrls)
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
    return png(fig, dpi=70)


def _gear_panel(ax, t, res) -> None:
    """A shift or launch: the clutch plate's speed beside the engine's, the engaged gear beside the clutch."""
    ax[2].plot(t, res["omega_clutch"] * 30 / np.pi, lw=0.8, ls="--", color="C1", label="clutch plate")
    g2 = ax[4].twinx()
    g2.step(t, res["gearbox"], where="post", color="C5", lw=1.0, label="gear engaged")
    g2.set_ylim(-1.3, 5.3)
    g2.set_yticks(range(-1, 6), ["R", "N", "1", "2", "3", "4", "5"], fontsize=7)
    g2.set_ylabel("gear", fontsize=8)
    g2.legend(loc="lower right", fontsize=7)


def trace_figure(ev, title) -> str:
    """Six panels of a replayed case: acceleration, jerk, speeds, torques, clutch (and gear), backlash.

    Parameters
    ----------
    ev : drivesynth.verify.evidence.CaseEvidence
        The replayed case: its trace (s, m/s^2, rpm, rad/s, N m, FSM states), its row (``man_t0``,
        ``man_t1`` in s shade a shift or launch) and its backlash crossings (a red line at each contact).
    title : str

    Returns
    -------
    str
        The base64 PNG.
    """
    plt = pyplot()
    res = ev.trace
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
        _gear_panel(ax, t, res)
    t0, t1 = num(ev.row.get("man_t0")), num(ev.row.get("man_t1"))
    if math.isfinite(t0):
        for a_ in ax:
            a_.axvspan(t0, t1 if math.isfinite(t1) else t[-1], color="0.85", alpha=0.5, lw=0)
    ax[5].step(t, res["backlash"], where="post", color="C4", label="backlash")
    ax[5].set_yticks([0, 1, 2], ["Coupled-Down", "Free", "Coupled-Up"], fontsize=7)
    for c in ev.crossings:
        for a_ in ax:
            a_.axvline(c.t_contact, color="r", lw=0.5, alpha=0.5)
    for a_ in ax:
        a_.grid(alpha=0.3)
        a_.legend(loc="upper right", fontsize=7)
    ax[5].set_xlabel("time [s]  (red lines: backlash contacts after a crossing; grey: the shift or launch)")
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.96, bottom=0.06, top=0.95, hspace=0.12)
    return png(fig, dpi=70)


def energy_figure(rows, classes, ctrls) -> str:
    """|energy residual| of every case (log scale) per scenario class, one column of dots per controller.

    Parameters
    ----------
    rows : sequence of dict
        Case rows with ``class``, ``controller`` and ``energy_residual`` (relative; strings are fine).
    classes, ctrls : sequence of str
        The scenario classes (x axis) and the controllers (colours).

    Returns
    -------
    str
        The base64 PNG; the dashed red line is the 1e-6 limit of the ``energy_balance`` requirement.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(12, 3))
    for j, c in enumerate(ctrls):
        for i, cl in enumerate(classes):
            v = np.array([num(r["energy_residual"]) for r in rows if r["class"] == cl and r["controller"] == c])
            v = np.abs(v[np.isfinite(v)])
            if v.size:
                x = i - 0.3 + 0.6 * (j + 0.5) / len(ctrls) + np.linspace(-0.03, 0.03, v.size)
                ax.scatter(x, np.maximum(v, 1e-16), s=12, color=ctrl_color(c, ctrls),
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
    return png(fig, dpi=70)


def comparison_png(hM, hm, ht, dir_) -> str:
    """H_m against H_M on one scenario (:func:`~drivesynth.report.comparison.plot_comparison`), as base64.

    Parameters
    ----------
    hM, hm : drivesynth.verify.evidence.Trace
        The runs of H_M and H_m.
    ht : drivesynth.verify.evidence.Trace or None
        H_m with H_M's friction table (a diagnostic), or None.
    dir_ : path
        A folder for the temporary PNG file (removed before returning).

    Returns
    -------
    str
        The base64 PNG.
    """
    # imported here: drivesynth.report.comparison loads the reduction (H_m, about 1 s) through
    # drivesynth.verify.agreement, which only this figure needs
    with tempfile.TemporaryDirectory(dir=dir_) as td:
        p = Path(td) / "c.png"
        plot_comparison(hM, hm, p, ht)
        return base64.b64encode(p.read_bytes()).decode("ascii")
