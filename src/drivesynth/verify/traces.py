"""Acceleration traces from files: reading a CSV trace and its driveability indices (``drivesynth indices``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from drivesynth.base.errors import InputError
from drivesynth.verify.catalogue import TRACE_ACC, TRACE_TIME
from drivesynth.verify.indices import detect_events, trace_indices

__all__ = ["read_trace", "trace_summary"]

def read_trace(path):
    """Read a CSV trace with ``time[s]`` and ``a_vehicle[m/s^2]`` columns.

    A non-uniformly sampled trace (steps differing by more than 1 %) is
    linearly resampled onto a uniform grid at its median step.

    Parameters
    ----------
    path : path
        The CSV file.

    Returns
    -------
    (ndarray, ndarray, bool)
        Time (s), acceleration (m/s^2) and whether the trace was resampled.

    Raises
    ------
    drivesynth.base.errors.InputError
        On a missing file, missing columns or unusable values (one line with the fix).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: file not found; fix: give the path of a CSV trace with columns "
                         f"{TRACE_TIME} and {TRACE_ACC}")
    try:
        df = pd.read_csv(p)
    except (ValueError, UnicodeDecodeError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{p}: not a readable CSV ({msg}); fix: give a comma-separated file with a header row "
                         f"naming {TRACE_TIME} and {TRACE_ACC}") from None
    for col in (TRACE_TIME, TRACE_ACC):
        if col not in df.columns:
            have = ", ".join(map(str, df.columns[:8])) or "none"
            raise InputError(f"{p}: column {col} missing (columns: {have}); fix: name the time column {TRACE_TIME} "
                             f"and the longitudinal acceleration column {TRACE_ACC}")
    try:
        t = df[TRACE_TIME].to_numpy(dtype=float)
        a = df[TRACE_ACC].to_numpy(dtype=float)
    except (ValueError, TypeError):
        raise InputError(f"{p}: columns {TRACE_TIME} / {TRACE_ACC} are not all numbers; fix: remove text and "
                         "empty cells from them") from None
    if t.size < 8:
        raise InputError(f"{p}: {t.size} samples; fix: give a trace of at least 8 samples")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(a))):
        k = int(np.flatnonzero(~(np.isfinite(t) & np.isfinite(a)))[0])
        raise InputError(f"{p}: row {k + 2} has an empty or non-finite value; fix: remove or fill that row")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.flatnonzero(dt <= 0)[0])
        raise InputError(f"{p}: {TRACE_TIME} is not strictly increasing at row {k + 3} ({t[k + 1]!r} after "
                         f"{t[k]!r}); fix: sort the trace by time and drop repeated times")
    h = float(np.median(dt))
    resampled = bool(np.max(np.abs(dt - h)) > 0.01 * h)
    if resampled:
        n = int(math.floor((t[-1] - t[0]) / h + 1e-9)) + 1
        tu = t[0] + np.arange(n) * h
        a = np.interp(tu, t, a)
        t = tu
    return t, a, resampled


def trace_summary(t, a, events=None) -> dict:
    """The ``indices`` JSON of a trace: whole-trace values and the first event's, plus every event.

    Parameters
    ----------
    t, a : ndarray
        Uniformly sampled time (s) and acceleration (m/s^2).
    events : sequence of float, optional
        Event times (s); default: detected.

    Returns
    -------
    dict
        ``n_samples``, ``fs_hz``, ``events_detected`` and the indices of
        :func:`~drivesynth.verify.indices.trace_indices` (units: :mod:`drivesynth.verify.catalogue`),
        ``events`` one dict per event.
    """
    evs = list(events) if events is not None else detect_events(t, a)
    ti = trace_indices(t, a, events=evs)
    out = {"n_samples": int(len(t)), "fs_hz": float((len(t) - 1) / (t[-1] - t[0])),
           "events_detected": events is None}
    for k, v in ti.items():
        if k != "events":
            out[k] = v
    out["events"] = ti["events"]
    return out
