"""The H_m-vs-H_M comparison drawn: one figure per scenario and the comparison folder (JSON + PNG)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from drivesynth.base.interrupt import Interrupted
from drivesynth.base.io import atomic_write, atomic_write_text, output_folder, unchanged
from drivesynth.report.plots import pyplot
from drivesynth.verify.agreement import SCENARIOS, compare

__all__ = ["plot_comparison", "write_comparison"]


def plot_comparison(hM, hm, path, ht=None, title=None):
    """Engine speed, vehicle speed, vehicle acceleration and clutch state of H_M and H_m over each other.

    Parameters
    ----------
    hM, hm : SimulationResult or drivesynth.verify.evidence.Trace
        The runs of H_M and H_m (``.t`` in s; ``engine_speed_rpm``, ``v_vehicle_kmh``, ``a_vehicle`` in
        m/s^2, ``clutch``; H_M's ``omega_clutch`` in rad/s).
    path : path
        The PNG to write (90 dpi).
    ht : SimulationResult or Trace, optional
        H_m with H_M's friction table (a diagnostic, dotted).
    title : str, optional
    """
    plt = pyplot()
    fig, ax = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    runs = [(hM, "H_M", dict(color="C0", lw=1.4)), (hm, "H_m", dict(color="C3", lw=1.1, ls="--"))]
    if ht is not None:
        runs.append((ht, "H_m with H_M's T_fric table (diagnostic)", dict(color="C2", lw=0.8, ls=":")))
    for r, lab, st in runs:
        ax[0].plot(r.t, r["engine_speed_rpm"], label=lab, **st)
        ax[1].plot(r.t, r["v_vehicle_kmh"], label=lab, **st)
        ax[2].plot(r.t, r["a_vehicle"], label=lab, **st)
        ax[3].step(r.t, r["clutch"], where="post", label=lab, **st)
    ax[0].plot(hM.t, hM["omega_clutch"] * 30 / np.pi, color="C0", lw=0.6, alpha=0.5, label="H_M clutch plate")
    ax[0].set_ylabel("engine speed [rpm]")
    ax[1].set_ylabel("vehicle [km/h]")
    ax[2].set_ylabel("accel. [m/s²]")
    ax[3].set_ylabel("clutch")
    ax[3].set_yticks([0, 1, 2], ["Open", "Slip", "Close"])
    ax[3].set_xlabel("time [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=7)
    fig.suptitle(title or f"H_m vs H_M: {hM.scenario} ({hM.vehicle})")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_comparison(veh, out_dir, rm=None, scenarios=SCENARIOS) -> dict:
    """Run the comparison and write the folder ``out_dir``: ``comparison.json`` and one ``<scenario>.png`` each.

    The runs come first; the files are then written into a staged folder that replaces ``out_dir`` as a
    whole (:func:`drivesynth.base.io.output_folder`): an interrupted or failed run leaves the previous
    folder exactly as it was.

    Parameters
    ----------
    veh : Vehicle
    out_dir : path
        The comparison's own folder (checked by the caller, e.g. with
        :func:`drivesynth.base.io.check_output_folder`).
    rm : ReducedModel, optional
        The reduced model (default: derived from ``veh``).
    scenarios : sequence
        The comparison scenarios (default :data:`drivesynth.verify.agreement.SCENARIOS`).

    Returns
    -------
    dict
        The comparison's figures and the ``files`` written (in ``out_dir``).
    """
    out_dir = Path(out_dir)
    try:
        cmp = compare(veh, rm, scenarios, keep_results=True)
    except Interrupted as e:
        e.note = unchanged(out_dir)
        raise
    results = cmp.pop("_results")
    with output_folder(out_dir) as st:
        files = []
        for name, (hM, hm, ht) in results.items():
            atomic_write(st.path / f"{name}.png", lambda tmp, a=hM, b=hm, c=ht: plot_comparison(a, b, tmp, c))
            files.append(str(out_dir / f"{name}.png"))
        cmp["files"] = files + [str(out_dir / "comparison.json")]
        atomic_write_text(st.path / "comparison.json", json.dumps(cmp, indent=2, default=_json_default) + "\n")
    return cmp


def _json_default(o):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, complex):
        return [o.real, o.imag]
    raise TypeError(type(o).__name__)
