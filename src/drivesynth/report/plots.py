"""Plots of a simulation result (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_result", "pyplot"]


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed), imported on first use.

    Returns
    -------
    module
        ``matplotlib.pyplot``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_result(res, path=None, title=None, others=()):
    """Six stacked panels: speeds, acceleration, torques, clutch, backlash/springs, gear/tire.

    Parameters
    ----------
    res : SimulationResult
        The run (speeds drawn in rpm and km/h, acceleration in m/s^2, torques in N m).
    path : path, optional
        Write the figure there (PNG, 90 dpi) and close it.
    title : str, optional
    others : sequence of SimulationResult
        Further results (e.g. the reference path or H_m) drawn dashed on top.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    fig, ax = plt.subplots(6, 1, figsize=(10, 13), sharex=True)
    t = res.t
    ax[0].plot(t, res["engine_speed_rpm"], label="engine (rpm)")
    ax[0].plot(t, res["omega_clutch"] * 30 / np.pi, label="clutch plate (rpm)", lw=0.8)
    ax[0].set_ylabel("speed [rpm]")
    ax0b = ax[0].twinx()
    ax0b.plot(t, res["v_vehicle_kmh"], color="C3", label="vehicle (km/h)")
    ax0b.set_ylabel("vehicle [km/h]", color="C3")
    ax[1].plot(t, res["a_vehicle"], label="a_vehicle")
    ax[1].set_ylabel("accel. [m/s²]")
    ax[2].plot(t, res["T_e"], label="T_e")
    ax[2].plot(t, res["T_clutch"], label="T_clutch", lw=0.8)
    ax[2].plot(t, res["T_sma"], label="T_sma (semi-axle)", lw=0.8)
    ax[2].set_ylabel("torque [N m]")
    ax[3].step(t, res["clutch"], where="post", label="clutch 0 Open 1 Slip 2 Close")
    ax[3].plot(t, res["P_clutch"] / max(res["P_clutch"].max(), 1.0) * 2, lw=0.8, label="P_clutch (scaled)")
    ax[3].set_ylabel("clutch")
    ax[4].step(t, res["backlash"], where="post", label="backlash 0 Down 1 Free 2 Up")
    ax[4].step(t, res["clutch_springs"] / 7 * 2, where="post", lw=0.8, label="springs segment (scaled)")
    ax[4].set_ylabel("backlash")
    ax[5].step(t, res["gearbox"], where="post", label="gear")
    ax[5].step(t, res["tire"], where="post", lw=0.8, label="tire branch 0..4")
    ax[5].set_ylabel("gear / tire")
    ax[5].set_xlabel("time [s]")
    for o in others:
        lab = f" ({o.method if o.model == res.model else o.model})"
        ax[0].plot(o.t, o["engine_speed_rpm"], "k--", lw=0.8, label="engine" + lab)
        ax[1].plot(o.t, o["a_vehicle"], "k--", lw=0.8, label="a_vehicle" + lab)
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=7)
    fig.suptitle(title or f"{res.model} {res.scenario} ({res.vehicle})")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=90)
        plt.close(fig)
    return fig
