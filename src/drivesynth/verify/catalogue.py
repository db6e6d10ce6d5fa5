"""The catalogue of every index a case row carries: its unit, what it means and which way is better.

One table for the console, the CSV, the report and the regression gate; the indices themselves are
computed by :mod:`drivesynth.verify.indices` (trace and event indices), :mod:`drivesynth.verify.backlash`
(backlash crossings), :mod:`drivesynth.verify.manoeuvre` (shifts and launches) and
:mod:`drivesynth.verify.case_run` (the simulation's own checks and the aggregation over events).

:data:`CATALOGUE` maps each index name to an :class:`IndexInfo`: its unit ("" for a ratio, a
fraction, a flag or a count), a one-line description and its direction (:data:`LOWER` is better,
:data:`HIGHER` is better, :data:`NO_DIRECTION` for a frequency, a time stamp or a count that is
neither good nor bad).  The per-event columns ``e<k>.<key>`` of ``indices.csv`` are found with
:func:`lookup`: their key names the event's index (``e2.peak_jerk`` is the second event's
``event_peak_jerk``, see :data:`EVENT_RENAMED`).

This module imports nothing heavy: the command line reads it before any simulation is loaded.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = [
    "CATALOGUE",
    "EVENT_RENAMED",
    "HIGHER",
    "INDEX_UNITS",
    "IndexInfo",
    "LOWER",
    "NO_DIRECTION",
    "TRACE_ACC",
    "TRACE_TIME",
    "describe",
    "direction",
    "lookup",
    "unit",
]

#: The columns a trace file gives the indices: time and the longitudinal vehicle acceleration.
TRACE_TIME = "time[s]"
TRACE_ACC = "a_vehicle[m/s^2]"

#: Directions of an index: higher is better, lower is better, neither.
HIGHER, LOWER, NO_DIRECTION = +1, -1, 0

#: Event indices that share a name with a whole-trace index carry these names in a case row.
EVENT_RENAMED = {"vdv": "event_vdv", "peak_jerk": "event_peak_jerk"}

_BETTER = {HIGHER: "higher is better", LOWER: "lower is better", NO_DIRECTION: ""}


@dataclass(frozen=True)
class IndexInfo:
    """One index: ``unit`` ("" when it has none), ``description`` (one line, without the unit and the
    direction) and ``direction`` (:data:`HIGHER`, :data:`LOWER` or :data:`NO_DIRECTION`)."""

    unit: str
    description: str
    direction: int = NO_DIRECTION

    @property
    def better(self) -> str:
        """"lower is better", "higher is better" or "" (no direction)."""
        return _BETTER[self.direction]

    def explain(self) -> str:
        """The line a reader sees: the description, the unit in brackets, the direction after a semicolon."""
        text = self.description + (f" ({self.unit})" if self.unit else "")
        return text + (f"; {self.better}" if self.better else "")


def _i(unit: str, description: str, direction: int = NO_DIRECTION) -> IndexInfo:
    return IndexInfo(unit, description, direction)


_MAN = "shifts and launches: "

#: Every index of a case row (and of a trace's events), in the order of the CSV columns.
CATALOGUE: dict[str, IndexInfo] = {
    # the simulation itself
    "sim_ok": _i("", "1 when the simulation ran to its end, 0 when the simulator failed", HIGHER),
    "energy_residual": _i("", "relative error of the whole-driveline energy balance (a check of the simulation)",
                          LOWER),
    "chatter_samples": _i("", "samples at which a chattering FSM was frozen until the next sample (a check of "
                          "the simulation)", LOWER),
    "mode_repairs": _i("", "samples at which a memoryless FSM's mode disagreed with the state and was repaired "
                       "(a check of the simulation, expected 0)", LOWER),
    "n_sim_events": _i("", "FSM transitions the simulator located over the run (clutch, gearbox, backlash, "
                       "tyre, ...)"),
    "u_saturation": _i("", "fraction of controller samples pinned at a torque limit while the driver's demand "
                       "is inside the limits (0 in open loop)", LOWER),
    # the whole trace
    "vdv": _i("m/s^1.75", "vibration dose value of the ISO 2631 Wd-weighted acceleration", LOWER),
    "rms_w": _i("m/s^2", "r.m.s. of the ISO 2631 Wd-weighted acceleration over the run", LOWER),
    "mtvv": _i("m/s^2", "maximum transient vibration value: the largest 1 s running r.m.s. of the Wd-weighted "
               "acceleration", LOWER),
    "crest_factor": _i("", "peak over r.m.s. of the Wd-weighted acceleration", LOWER),
    "peak_jerk": _i("m/s^3", "largest |da/dt| of the 10 Hz low-passed acceleration over the run", LOWER),
    # the events (pedal steps, brake steps): the worst over the case's events
    "n_events": _i("", "pedal-step and brake events judged in the case"),
    "response_delay": _i("s", "time from the pedal step until the acceleration responds", LOWER),
    "rise_time": _i("s", "10 % -> 90 % time of the acceleration step", LOWER),
    "event_peak_jerk": _i("m/s^3", "largest |da/dt| after a pedal step", LOWER),
    "first_shuffle_pp": _i("m/s^2", "peak-to-peak of the first shuffle oscillation after a step", LOWER),
    "first_shuffle_pp_rel": _i("", "first shuffle peak-to-peak / size of the acceleration step", LOWER),
    "shuffle_frequency_hz": _i("Hz", "frequency of the shuffle oscillation of the least damped event, from the "
                               "spacing of its peaks"),
    "damping_ratio": _i("", "damping ratio of the shuffle oscillation (from the decay of successive peaks)", HIGHER),
    "settling_time": _i("s", "time from the pedal step until the acceleration stays within 5 % of the step "
                        "around its new level, NaN when it does not settle in the event's window", LOWER),
    "overshoot": _i("", "largest excursion of the low-passed acceleration past its new level / size of the step",
                    LOWER),
    "shuffle_band_energy": _i("m^2/s^3", "energy of the acceleration in the shuffle band (1-10 Hz) after a step",
                              LOWER),
    "event_vdv": _i("m/s^1.75", "vibration dose value of the Wd-weighted acceleration after a pedal step", LOWER),
    # the backlash
    "bl_contacts": _i("", "backlash contacts: crossings, rebounds and closures"),
    "bl_crossings": _i("", "traversals of the backlash gap from one flank to the other"),
    "bl_rebounds": _i("", "departures from a flank of the backlash that come back to the same flank", LOWER),
    "bl_reversals": _i("", "reversals of the quasi-static semi-axle torque of the driver's demand"),
    "bl_max_crossings_per_reversal": _i("", "most crossings of the backlash gap within one torque reversal", LOWER),
    "bl_back_crossings": _i("", "crossings of the backlash gap against the torque", LOWER),
    "bl_once_per_reversal": _i("", "1 when the backlash gap is crossed at most once per torque reversal and never "
                               "back, else 0", HIGHER),
    "bl_max_impact_speed": _i("rad/s", "largest relative speed at a backlash contact, the clunk", LOWER),
    "bl_max_crossing_impact_speed": _i("rad/s", "largest relative speed at the contact that ends a crossing of the "
                                       "backlash gap", LOWER),
    "bl_max_time_in_gap": _i("s", "longest time spent in the backlash gap by a crossing"),
    "bl_first_crossing_time": _i("s", "time at which the first crossing of the backlash gap leaves its flank"),
    # shifts and launches
    "manoeuvre_time": _i("s", _MAN + "from the start of the manoeuvre to the last gear change or clutch lock-up",
                         LOWER),
    "lockup": _i("", _MAN + "1 when the run ends with the clutch closed and a gear engaged, else 0", HIGHER),
    "manoeuvre_peak_jerk": _i("m/s^3", _MAN + "largest |da/dt| of the 10 Hz low-passed acceleration from the start "
                              "of the manoeuvre to 0.3 s after its end, the shunt", LOWER),
    "manoeuvre_impact_speed": _i("rad/s", _MAN + "largest relative speed at a backlash contact during the "
                                 "manoeuvre, the clonk", LOWER),
    "post_shift_pp": _i("m/s^2", _MAN + "peak-to-peak of the low-passed acceleration in the 1 s after the end, the "
                        "shuffle left behind", LOWER),
    "omega_e_min": _i("rad/s", _MAN + "lowest engine speed from the start of the manoeuvre, where a stall shows",
                      HIGHER),
    "omega_e_min_idle": _i("", _MAN + "the lowest engine speed over the idle speed (the stall requirement judges "
                           "this ratio)", HIGHER),
    "clutch_energy": _i("J", _MAN + "energy dissipated by the slipping clutch, its wear", LOWER),
    "man_t0": _i("s", _MAN + "time at which the manoeuvre starts"),
    "man_t1": _i("s", _MAN + "time at which the manoeuvre ends: the last gear change or clutch lock-up"),
    # the levels of an event (the trace indices of a trace file, and its per-event columns)
    "t0": _i("s", "time of the event: the onset of the pedal step"),
    "t_end": _i("s", "end of the event's window: the next event or the end of the trace"),
    "a0": _i("m/s^2", "acceleration before the event: the mean over the 0.2 s before t0"),
    "a_ss": _i("m/s^2", "acceleration after the event: the mean over the last 0.5 s of its window"),
    "delta": _i("m/s^2", "size of the acceleration step, a_ss - a0"),
}

#: Index -> unit ("" for a ratio, a fraction, a flag or a count).
INDEX_UNITS = {k: v.unit for k, v in CATALOGUE.items()}

_EVENT_COLUMN = re.compile(r"^e\d+\.(.+)$")


def lookup(key: str) -> IndexInfo | None:
    """The catalogue entry of an index or of a per-event column.

    Parameters
    ----------
    key : str
        An index name (``"peak_jerk"``) or a per-event column of ``indices.csv`` (``"e2.peak_jerk"``:
        the second event's ``event_peak_jerk``).

    Returns
    -------
    IndexInfo or None
        None when the catalogue does not know the key.
    """
    m = _EVENT_COLUMN.match(key)
    if m:
        key = EVENT_RENAMED.get(m.group(1), m.group(1))
    return CATALOGUE.get(key)


def unit(key: str) -> str:
    """The unit of an index.

    Parameters
    ----------
    key : str
        An index name or a per-event column (see :func:`lookup`).

    Returns
    -------
    str
        The unit, "" for a ratio, a count or an unknown key.
    """
    e = lookup(key)
    return e.unit if e is not None else ""


def direction(key: str) -> int:
    """Which way an index is better.

    Parameters
    ----------
    key : str
        An index name or a per-event column (see :func:`lookup`).

    Returns
    -------
    int
        :data:`HIGHER` (+1), :data:`LOWER` (-1) or :data:`NO_DIRECTION` (0, also for an unknown key).
    """
    e = lookup(key)
    return e.direction if e is not None else NO_DIRECTION


def describe(key: str) -> str:
    """The one-line explanation of an index (:meth:`IndexInfo.explain`).

    Parameters
    ----------
    key : str
        An index name or a per-event column (see :func:`lookup`).

    Returns
    -------
    str
        Description, unit and direction; "" for an unknown key.
    """
    e = lookup(key)
    return e.explain() if e is not None else ""
