"""Gear-shift and launch indices: what a shift or launch controller is judged on.

A case is a **manoeuvre** when its scenario changes the gear lever or the
clutch pressure, or starts with the clutch not closed (a launch).  Pedal-step
indices (verify.indices) do not apply to it; these do:

* ``man_t0``: the manoeuvre starts at a plan's ``t_start`` when the scenario
  replays a shift / launch plan (``plan =`` in the campaign); otherwise, for
  a launch (the clutch not closed at t = 0), the first sample at which
  P_clutch leaves its initial value (the engagement starts); for a shift,
  the first sample at which T_e, P_clutch or the gear lever leaves its
  initial value (the torque reduction or the clutch opening starts).
* ``man_t1``: the manoeuvre ends at the last gearbox transition or the last
  clutch lock-up (Slip -> Close) after ``man_t0``.
* ``manoeuvre_time = man_t1 - man_t0`` [s]: for a launch the lock-up time
  after the engagement starts (0.5 to 1 s is usual), for a shift with torque
  interruption the whole shift (0.5 to 1 s), see the reference note
  "Reference parameters for the default vehicle".  NaN when it never ends.
* ``lockup``: 1 when the run ends with the clutch closed and a gear engaged.
* ``manoeuvre_peak_jerk`` [m/s^3]: max |d a_f / dt| with a_f the 10 Hz
  zero-phase low-pass of the acceleration (the same filter as the pedal-step
  peak jerk), over [man_t0, man_t1 + 0.3 s]: the shunt of the engagement.
* ``manoeuvre_impact_speed`` [rad/s]: the largest backlash contact speed
  (any contact: crossing, rebound or closure) in [man_t0, man_t1 + 0.3 s].
* ``post_shift_pp`` [m/s^2]: peak-to-peak of a_f over the 1 s after
  ``man_t1`` (the shuffle the engagement leaves).
* ``omega_e_min`` [rad/s]: the lowest engine speed from ``man_t0`` to the
  end of the run (a stall shows here first); ``omega_e_min_idle``: the same
  over the case's idle speed (what a stall requirement judges, the same for
  any engine).
* ``clutch_energy`` [J]: the energy the clutch dissipates while slipping
  over the run, the integral of eq. 28's slip power P_th (the simulator's
  clutch power check, ``res.clutch_power.slip_loss_J``).

Non-manoeuvre cases get NaN for all of them.
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.base.signal import lowpass_zero_phase
from drivesynth.models.detailed import layout as L
from drivesynth.verify.indices import PreparedTrace

#: the low-pass of the shunt's jerk and the post-shift peak-to-peak [Hz] (the pedal-step indices' own)
FC = 10.0
#: the backlash FSM's Free state (verify.backlash: 0 Coupled-Down, 1 Free, 2 Coupled-Up)
FREE = 1

#: the judged / plotted indices, then the window they were taken over
MANOEUVRE_INDEX_KEYS = ("manoeuvre_time", "lockup", "manoeuvre_peak_jerk", "manoeuvre_impact_speed",
                        "post_shift_pp", "omega_e_min", "omega_e_min_idle", "clutch_energy")
MANOEUVRE_KEYS = MANOEUVRE_INDEX_KEYS + ("man_t0", "man_t1")

#: after the manoeuvre's end, the window of the engagement shunt [s]
SHUNT_WINDOW = 0.3
#: after the manoeuvre's end, the window of the post-shift shuffle [s]
POST_WINDOW = 1.0


def is_manoeuvre(scen, inputs: dict | None = None) -> bool:
    """Whether a scenario shifts, opens / closes the clutch or launches.

    Parameters
    ----------
    scen : Scenario
    inputs : dict, optional
        ``scen.sample_inputs()`` when the caller has it.

    Returns
    -------
    bool
        True when the gear lever or the clutch pressure moves, or the clutch starts not closed.
    """
    if scen.initial.clutch != "close":
        return True
    u = scen.sample_inputs(scen.n_samples) if inputs is None else inputs
    return bool(np.any(u["gear"] != u["gear"][0]) or np.any(u["P_clutch"] != u["P_clutch"][0]))


def manoeuvre_start(scen, plan_start: float | None = None, inputs: dict | None = None) -> float:
    """``man_t0`` (see the module docstring).

    Parameters
    ----------
    scen : Scenario
    plan_start : float, optional
        The plan's ``t_start`` (s) for a ``plan =`` scenario.
    inputs : dict, optional
        ``scen.sample_inputs()`` when the caller has it.

    Returns
    -------
    float
        The start in s; NaN when the scenario is not a manoeuvre.
    """
    if plan_start is not None:
        return float(plan_start)
    if inputs is None:
        inputs = scen.sample_inputs(scen.n_samples)
    if not is_manoeuvre(scen, inputs):
        return math.nan
    u = inputs
    names = ("P_clutch",) if scen.initial.clutch != "close" else ("T_e", "P_clutch", "gear")
    first = scen.n_samples
    for nm in names:
        v = np.asarray(u[nm], float)
        moved = np.flatnonzero(v != v[0])
        if moved.size:
            first = min(first, int(moved[0]))
    if first >= scen.n_samples:
        return 0.0          # a launch with the pressure applied from t = 0
    return first * scen.dt


def manoeuvre_indices(res, scen, plan_start: float | None = None, idle: float | None = None, *,
                      inputs: dict | None = None, prepared: PreparedTrace | None = None) -> dict[str, float]:
    """The manoeuvre columns of one case (:data:`MANOEUVRE_KEYS`) from its H_M result.

    Parameters
    ----------
    res : SimulationResult
        The case's run on H_M.
    scen : Scenario
        Its scenario.
    plan_start : float, optional
        The plan's ``t_start`` (s), see :func:`manoeuvre_start`.
    idle : float, optional
        The engine's idle speed (rad/s), for ``omega_e_min_idle`` (NaN without it).
    inputs : dict, optional
        ``scen.sample_inputs()`` when the caller has it.
    prepared : PreparedTrace, optional
        :func:`~drivesynth.verify.indices.prepare_trace` of ``res.t`` and ``res["a_vehicle"]``, when the
        caller has it: its low-pass is used when it was made at this function's rate and cut-off.

    Returns
    -------
    dict
        Index -> value (units in the module docstring); all NaN when the case is not a manoeuvre.
    """
    out = {k: math.nan for k in MANOEUVRE_KEYS}
    t0 = manoeuvre_start(scen, plan_start, inputs)
    if math.isnan(t0):
        return out
    t = res.t
    # the event log's columns: time, FSM, from, to, value (SimulationResult.events)
    ev = np.asarray(res.events, dtype=float).reshape(-1, 5)
    ev_t, ev_f, ev_to = ev[:, 0], ev[:, 1].astype(np.int64), ev[:, 3].astype(np.int64)
    end = (ev_t >= t0 - 1e-9) & ((ev_f == L.M_GEAR) | ((ev_f == L.M_CLUTCH) & (ev_to == L.CLUTCH_CLOSE)))
    ends = ev_t[end]
    cl = res["clutch"]
    locked = bool(cl[-1] == L.CLUTCH_CLOSE and res["gearbox"][-1] != 0)
    out["man_t0"] = t0
    out["lockup"] = 1.0 if locked else 0.0
    t1 = max(ends.tolist()) if ends.size else math.nan
    if locked and not math.isnan(t1):
        out["man_t1"] = t1
        out["manoeuvre_time"] = t1 - t0
    t_hi = (t1 if not math.isnan(t1) else t[-1]) + SHUNT_WINDOW
    a = res["a_vehicle"]
    fs = 1.0 / (t[1] - t[0])
    if prepared is not None and prepared.fc == FC and prepared.fs == fs and prepared.a_f.size == t.size:
        af = prepared.a_f
    else:
        af = lowpass_zero_phase(a, fs, FC)
    jf = np.gradient(af, t)
    m = (t >= t0) & (t <= t_hi)
    out["manoeuvre_peak_jerk"] = float(np.max(np.abs(jf[m]))) if np.any(m) else math.nan
    hit = (ev_f == L.M_BACKLASH) & (ev_to != FREE) & (t0 - 1e-9 <= ev_t) & (ev_t <= t_hi)
    out["manoeuvre_impact_speed"] = max((abs(v) for v in ev[hit, 4].tolist()), default=0.0)
    if not math.isnan(out["man_t1"]):
        mp = (t >= t1) & (t <= t1 + POST_WINDOW)
        out["post_shift_pp"] = float(np.ptp(af[mp])) if np.count_nonzero(mp) > 1 else math.nan
    we = res["omega_e"]
    out["omega_e_min"] = float(np.min(we[t >= t0 - 1e-12]))
    if idle is not None:
        out["omega_e_min_idle"] = out["omega_e_min"] / float(idle)
    out["clutch_energy"] = float(res.clutch_power.slip_loss_J)      # eq. 28's P_th, integrated by the simulator
    return out


__all__ = ["MANOEUVRE_INDEX_KEYS", "MANOEUVRE_KEYS", "is_manoeuvre", "manoeuvre_indices", "manoeuvre_start"]
