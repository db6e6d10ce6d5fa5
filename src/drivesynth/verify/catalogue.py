"""The catalogue of every index a case row carries: its unit (and, where one is written, what it means).

One table for the console, the CSV, the report and the regression gate; the indices themselves are
computed by :mod:`drivesynth.verify.indices`, :mod:`drivesynth.verify.backlash` and
:mod:`drivesynth.verify.manoeuvre`.
"""

from __future__ import annotations

__all__ = ["INDEX_UNITS", "TRACE_ACC", "TRACE_TIME", "unit"]

#: The columns a trace file gives the indices: time and the longitudinal vehicle acceleration.
TRACE_TIME = "time[s]"
TRACE_ACC = "a_vehicle[m/s^2]"

INDEX_UNITS = {
    "vdv": "m/s^1.75", "rms_w": "m/s^2", "mtvv": "m/s^2", "crest_factor": "", "peak_jerk": "m/s^3",
    "response_delay": "s", "rise_time": "s", "event_peak_jerk": "m/s^3", "first_shuffle_pp": "m/s^2",
    "shuffle_frequency_hz": "Hz", "damping_ratio": "", "settling_time": "s", "overshoot": "",
    "shuffle_band_energy": "m^2/s^3", "event_vdv": "m/s^1.75", "a0": "m/s^2", "a_ss": "m/s^2",
    "delta": "m/s^2", "t0": "s", "t_end": "s",
    "manoeuvre_time": "s", "manoeuvre_peak_jerk": "m/s^3", "manoeuvre_impact_speed": "rad/s",
    "post_shift_pp": "m/s^2", "omega_e_min": "rad/s", "clutch_energy": "J",
}


def unit(key: str) -> str:
    """The unit of index ``key`` ("" for a ratio, a count or an unknown key)."""
    return INDEX_UNITS.get(key, "")
