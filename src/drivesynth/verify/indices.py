"""Driveability indices of a longitudinal vehicle acceleration trace.

Pure numpy / scipy functions on a uniformly sampled trace ``(t, a)``; no
simulator dependency.  Definitions follow the anti-jerk literature and
ISO 2631-1 (see the reference note "Reference for driveability indices"
and docs/indices.md, which states every choice made here).

Conventions
-----------
- ``a_f``: ``a`` after a zero-phase Butterworth low-pass (order 2, 10 Hz,
  ``scipy.signal.sosfiltfilt``: effective magnitude ``|H|^2``, -6 dB at fc,
  no phase lag).  All level crossings, extrema and derivatives use ``a_f``.
- ``a0``: mean of the raw ``a`` over ``[t0 - 0.2 s, t0)`` (what exists of it;
  the sample at ``t0`` when nothing precedes it).
- ``a_ss``: mean of the raw ``a`` over the last 0.5 s of the event window
  (over its second half when the window is shorter than 1 s).
- ``delta = a_ss - a0``; ``x = (a_f - a_ss) * sign(delta)`` is the
  sign-aware deviation from the new level (so tip-outs give positive
  magnitudes).
- Undefined indices are ``float('nan')``; nothing here raises on degenerate
  data (constant, too short, non-finite, event outside the trace).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import fft as _fft
from scipy import signal as _sig

from drivesynth.base import signal as _signal
from drivesynth.base.signal import detrend_linear, lowpass_zero_phase
from drivesynth.verify import iso2631
from drivesynth.verify.catalogue import EVENT_RENAMED

__all__ = [
    "EVENT_KEYS",
    "TRACE_KEYS",
    "PreparedTrace",
    "clear_caches",
    "lowpass_zero_phase",
    "detect_events",
    "event_indices",
    "prepare_trace",
    "trace_indices",
]

#: Keys of the dict returned by :func:`event_indices`.
EVENT_KEYS = (
    "t0",
    "t_end",
    "a0",
    "a_ss",
    "delta",
    "response_delay",
    "rise_time",
    "peak_jerk",
    "first_shuffle_pp",
    "shuffle_frequency_hz",
    "damping_ratio",
    "settling_time",
    "overshoot",
    "shuffle_band_energy",
    "vdv",
)

#: Whole-trace keys of :func:`trace_indices`.
TRACE_KEYS = ("vdv", "rms_w", "mtvv", "crest_factor", "peak_jerk")

# Event keys that clash with whole-trace keys are merged under these names.
_RENAMED = EVENT_RENAMED

PRE_WINDOW = 0.2  # s, a0 estimation window before t0
SS_WINDOW = 0.5  # s, a_ss estimation window at the end of the event window
SETTLING_BAND = 0.05  # fraction of |delta|
NOISE_SIGMAS = 5.0  # shuffle peaks must also clear this many standard deviations of the tail's noise
NOISE_TAIL_MIN_WINDOW = 2.0  # s, event windows at least this long also estimate the noise in their tail
NOISE_MAX_FRACTION = 0.02  # a tail within this fraction of |delta| (1 sigma) is noise ...
NOISE_MAX_SWING = 0.5  # ... and so is one whose floor stays below this fraction of the largest swing after t90
#: Settle the noise floor from a closed-form estimate where it decides nothing (see _noise_floor); False fits
#: scipy's least-squares line on every event window that has a tail (the indices are the same: tested).
NOISE_FLOOR_ESTIMATE = True


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def _nan_event(t0=math.nan, t_end=math.nan) -> dict:
    out = dict.fromkeys(EVENT_KEYS, math.nan)
    out["t0"] = float(t0)
    out["t_end"] = float(t_end)
    return out


def _prepare(t, a):
    """Validated float arrays and fs, or None when unusable."""
    try:
        t = np.asarray(t, dtype=float).ravel()
        a = np.asarray(a, dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    n = t.size
    if n < 4 or a.size != n:
        return None
    if not (np.isfinite(t).all() and np.isfinite(a).all()):
        return None
    span = t[-1] - t[0]
    if not span > 0:
        return None
    dt = float(span) / (n - 1)
    if (np.diff(t) <= 0).any():
        return None
    return t, a, 1.0 / dt


def _crossing(tw: np.ndarray, y: np.ndarray, level: float, k_from: int = 0) -> tuple[float, int]:
    """First time ``y`` reaches ``level`` at or after index ``k_from`` (linear interpolation).

    Returns (time, index of first sample at/above level); (nan, -1) if never.
    """
    hit = y[k_from:] >= level
    k = int(hit.argmax()) if hit.size else 0      # the first hit, or 0 when there is none
    if not hit.size or not hit[k]:
        return math.nan, -1
    k += k_from
    if k == 0 or y[k - 1] >= level:
        return float(tw[k]), k
    y0, y1 = y[k - 1], y[k]
    return float(tw[k - 1] + (level - y0) / (y1 - y0) * (tw[k] - tw[k - 1])), k


def _parabola(ym: float, y0: float, yp: float) -> tuple[float, float]:
    """The vertex of the parabola through three equally spaced samples around ``y0``: (offset in samples,
    clipped to +-0.5, and value)."""
    den = ym - 2.0 * y0 + yp
    p = 0.5 * (ym - yp) / den if den != 0 else 0.0
    p = min(max(p, -0.5), 0.5)
    return p, y0 - 0.25 * (ym - yp) * p


def _refine(y: np.ndarray, k: np.ndarray):
    """Parabolic sub-sample refinement of extrema at indices ``k``: (offset, value) arrays (the sample
    itself at the ends of ``y``).  A loop over the few peaks of a window: numpy's per-call cost exceeds
    the arithmetic here."""
    k = np.asarray(k, dtype=int)
    off = np.zeros(k.shape)
    val = y[k].astype(float)
    last = y.size - 1
    for j, i in enumerate(k.tolist()):
        if 0 < i < last:
            off[j], val[j] = _parabola(float(y[i - 1]), float(y[i]), float(y[i + 1]))
    return off, val


@lru_cache(maxsize=64)
def _energy_window(n: int, taper: int | None) -> tuple[np.ndarray, float]:
    if taper is None:
        w = _sig.windows.hann(n, sym=False)
    else:
        w = _sig.windows.tukey(n, min(1.0, 2.0 * taper / n), sym=True)
    w.setflags(write=False)
    return w, float(np.sum(w * w))


@lru_cache(maxsize=64)
def _detrend_ramp(n: int) -> tuple[np.ndarray, float]:
    """The centred sample index ``k = i - (n - 1) / 2`` of a segment of n samples and ``k . k``."""
    k = np.arange(n) - 0.5 * (n - 1)
    k.setflags(write=False)
    return k, float(np.dot(k, k))


@lru_cache(maxsize=64)
def _band_bins(m: int, fs: float, lo: float, hi: float) -> tuple[int, int]:
    """The bins ``[b0, b1)`` of an m-point rfft at fs whose frequencies ``f_k = k fs / m`` lie in [lo, hi]
    (the f_k increase with k, so the band is one run of bins)."""
    f = np.arange(m // 2 + 1) * (fs / m)
    sel = np.flatnonzero((f >= lo) & (f <= hi))
    return (int(sel[0]), int(sel[-1]) + 1) if sel.size else (0, 0)


def _band_energy(seg: np.ndarray, fs: float, band, taper_s: float | None) -> float:
    """Band energy (m^2/s^3) of the linearly detrended, windowed segment.

    ``E = T * sum_{f_lo <= f_k <= f_hi} P(f_k) * df`` with ``P`` the one-sided
    PSD exactly as ``scipy.signal.periodogram(seg, fs, window=w, nfft=M,
    detrend='linear', scaling='density')`` computes it (done here with one
    rfft, faster), ``M = scipy.fft.next_fast_len(N)``, ``df = fs/M`` and
    ``T = N/fs``.  ``w`` is a Tukey window with cosine tapers of ``taper_s``
    seconds at each end, or the periodic Hann window when ``taper_s`` is
    None.  A sine of amplitude A well inside the band gives ``A^2 T / 2``.
    """
    n = seg.size
    if n < 8 or band is None:
        return math.nan
    lo, hi = float(band[0]), float(band[1])
    k, kk = _detrend_ramp(n)
    xm = seg - seg.sum() / n
    xd = xm - k * (np.dot(k, xm) / kk)
    taper = None if taper_s is None else max(1, int(round(taper_s * fs)))
    w, s2 = _energy_window(n, taper)
    m = _fft.next_fast_len(n, real=True)
    spec = _fft.rfft(w * xd, n=m)
    # the PSD on the band's bins only (the sum runs over the same values in the same order)
    b0, b1 = _band_bins(m, fs, lo, hi)
    sb = spec[b0:b1]
    p = (sb.real**2 + sb.imag**2) / (fs * s2)
    p[max(1 - b0, 0) : max((m + 1) // 2 - b0, 0)] *= 2.0  # one-sided; DC and (even m) Nyquist not doubled
    return float(p.sum() * (fs / m) * (n / fs))


def clear_caches() -> None:
    """Forget every cached filter design, weighting response, window and kernel of the indices.

    They are built once per sampling rate or segment length and reused; the indices do not depend on
    whether they were cached (the tests compare both).
    """
    for f in (_energy_window, _detrend_ramp, _band_bins, _gauss_deriv_kernel):
        f.cache_clear()
    iso2631.clear_caches()
    _signal.clear_caches()


# --------------------------------------------------------------------------
# event indices
# --------------------------------------------------------------------------


def _merge_shallow(x: np.ndarray, k: np.ndarray, prom: float) -> np.ndarray:
    """Maxima k of x with neighbours merged where the dip between two is less than prom below the lower
    one (the higher of the two is kept): what is left are maxima that a real swing separates."""
    if k.size < 2:
        return k
    keep = [int(k[0])]
    for j in k[1:]:
        i = keep[-1]
        dip = float(x[i:j + 1].min())
        if min(x[i], x[j]) - dip < prom:
            if x[j] > x[i]:
                keep[-1] = int(j)
        else:
            keep.append(int(j))
    return np.asarray(keep, dtype=k.dtype)


def _levels(t: np.ndarray, a: np.ndarray, t0: float, i0: int, i1: int) -> tuple[float, float, int]:
    """The levels of an event on the raw ``a`` over its window ``[i0, i1)``: (a0, a_ss, iss).

    ``a0`` (m/s^2): the mean over ``[t0 - PRE_WINDOW, t0)`` (the sample at ``t0`` when nothing precedes
    it); ``a_ss`` (m/s^2): the mean over the last ``SS_WINDOW`` of the window (its second half when the
    window is shorter than ``2 SS_WINDOW``), which starts at sample ``iss``.
    """
    tw = t[i0:i1]
    ipre = int(t.searchsorted(t0 - PRE_WINDOW, side="left"))
    a0 = float(a[ipre:i0].sum() / (i0 - ipre)) if i0 > ipre else float(a[i0])
    ss_len = min(SS_WINDOW, 0.5 * (tw[-1] - tw[0]))
    iss = i0 + int(tw.searchsorted(tw[-1] - ss_len, side="left"))
    iss = min(iss, i1 - 1)
    a_ss = float(a[iss:i1].sum() / (i1 - iss))
    return a0, a_ss, iss


def _delay_and_rise(t: np.ndarray, a_f: np.ndarray, t0: float, i0: int, i1: int, a0: float, delta: float,
                    out: dict) -> tuple[int, int]:
    """``response_delay`` and ``rise_time`` (s) into ``out``, from the 10 % and 90 % crossings of the
    normalised low-passed response ``(a_f - a0) / delta``.

    The sample before ``t0`` is taken along so that a crossing between samples is interpolated.  Returns
    (k90, j0): the index of the first sample at or past 90 % (-1: never) counted from ``i0 - j0``, and
    ``j0`` (1 when a sample precedes the window, else 0).
    """
    j0 = 1 if i0 > 0 else 0
    tt = t[i0 - j0 : i1]
    y = (a_f[i0 - j0 : i1] - a0) / delta
    t10, _ = _crossing(tt, y, 0.1, k_from=j0)
    t90, k90 = _crossing(tt, y, 0.9, k_from=j0)
    if math.isfinite(t10):
        t10 = max(t10, t0)
        out["response_delay"] = t10 - t0
    if math.isfinite(t90):
        t90 = max(t90, t0)
        if math.isfinite(t10):
            out["rise_time"] = t90 - t10
    return k90, j0


def _settling_time(x: np.ndarray, tw: np.ndarray, mag: float, t0: float) -> float:
    """Time after ``t0`` (s) of the last exit of ``|x|`` from ``SETTLING_BAND |delta|`` (interpolated);
    0 when never outside, NaN when still outside at the window's end."""
    e = np.abs(x)
    bnd = SETTLING_BAND * mag
    back = (e > bnd)[::-1]
    kb = int(back.argmax())     # the last exit counted from the end, or 0 when never outside
    if not back[kb]:
        return 0.0
    k = int(back.size - 1 - kb)
    if k < back.size - 1:
        ts = tw[k] + (e[k] - bnd) / (e[k] - e[k + 1]) * (tw[k + 1] - tw[k])
        return float(ts - t0)
    return math.nan


def _noise_floor(tw: np.ndarray, a_f: np.ndarray, iss: int, i1: int, xs: np.ndarray, mag: float,
                 below: float = 0.0) -> float:
    """The standard deviation (m/s^2) of the tail's noise that shuffle peaks must clear, or 0.

    Peaks of noise are not a shuffle: in event windows of NOISE_TAIL_MIN_WINDOW or more the threshold is
    also NOISE_SIGMAS x the standard deviation of the detrended low-passed acceleration over the
    steady-state window at the end, where the event no longer moves it (sensor noise passed by a closed
    loop, road).  A noise-free trace has ~0 there and keeps peak_threshold |delta|; a residual shuffle in
    the tail only raises the floor above its own last peaks, which leaves the decrement of an exponential
    decay unchanged.  Shorter windows (braking's 0.5-1.7 s) end inside the shuffle: no floor.  The
    window before t0 is no noise reference either: it holds the previous event's tail, and a closed
    loop pinned at a torque limit there passes less noise than at the new operating point.
    A tail is taken for noise when it is small against the step (1 sigma at most NOISE_MAX_FRACTION |delta|:
    a sine that small stays under the 5 % threshold anyway) or against the response's largest swing (its
    floor under NOISE_MAX_SWING of it); otherwise it is a swing that matters (an undamped or growing
    shuffle: 5 sigma of a sine is 3.5 times its amplitude) and there is no floor.

    ``below`` (m/s^2): the caller's threshold without the floor.  With NOISE_FLOOR_ESTIMATE the deviation
    is first bounded by half the tail's range, then estimated from a closed-form least-squares line, which
    agrees with scipy's fit to rounding (below 1e-15 of the tail's values, far inside the margins of 1e-6
    relative and 1e-9 of its largest value allowed here); when that settles the outcome (NOISE_SIGMAS
    times the floor stays below ``below``, or the tail is surely not noise), 0 is returned without the
    exact fit: the caller's threshold is the same.
    """
    noise = 0.0
    if tw[-1] - tw[0] >= NOISE_TAIL_MIN_WINDOW and i1 - iss >= 10 and xs.size:
        tail = a_f[iss:i1]
        swing = float(np.abs(xs).max())
        if NOISE_FLOOR_ESTIMATE:
            t_hi, t_lo = float(tail.max()), float(tail.min())
            slack = 1e-9 * max(abs(t_hi), abs(t_lo))
            # at most half the range (Popoviciu: the deviation about the mean is, and about a line it is less)
            if NOISE_SIGMAS * (0.5 * (t_hi - t_lo) * (1.0 + 1e-6) + slack) < below:
                return 0.0
            k, kk = _detrend_ramp(tail.size)
            xm = tail - tail.sum() / tail.size
            r = xm - k * (np.dot(k, xm) / kk)
            est = math.sqrt(float(np.dot(r, r)) / r.size)
            lo, hi = est * (1.0 - 1e-6) - slack, est * (1.0 + 1e-6) + slack
            if NOISE_SIGMAS * hi < below or (lo > NOISE_MAX_FRACTION * mag
                                             and NOISE_SIGMAS * lo > NOISE_MAX_SWING * swing):
                return 0.0
        noise = float(np.std(detrend_linear(tail)))
        if not (noise <= NOISE_MAX_FRACTION * mag or NOISE_SIGMAS * noise <= NOISE_MAX_SWING * swing):
            noise = 0.0
    return noise


def _shuffle_extrema(xs: np.ndarray, prom: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the maxima and minima of ``xs`` that stand out by at least ``prom`` (m/s^2).

    Without a maximum the minima are not searched (an empty list: nothing reads them then, the first
    peak-to-peak is 0 and there is no frequency or damping).
    """
    # quantise to prom/1000 so that rounding-level wiggles on flat stretches
    # are not local extrema (keeps find_peaks' prominence search cheap)
    xq = np.round(xs * (1000.0 / prom)) if prom > 0 else xs
    pq = 1000.0 if prom > 0 else 0.0
    kmax, _ = _sig.find_peaks(xq, prominence=pq)
    if kmax.size == 0:
        return kmax, kmax
    kmin, _ = _sig.find_peaks(-xq, prominence=pq)
    # the quantisation can give two maxima of a flat top the same height, and then each one's prominence
    # reaches past the other; judged on x itself, the ripple between them is what it is
    return _merge_shallow(xs, kmax, prom), _merge_shallow(-xs, kmin, prom)


def _first_shuffle_pp(xs: np.ndarray, kmax: np.ndarray, kmin: np.ndarray) -> float:
    """The first maximum of ``xs`` minus the next minimum (m/s^2; sub-sample refined); 0 without a maximum."""
    if kmax.size == 0:
        return 0.0
    m = int(kmax[0])
    n = xs.size
    vmax = _parabola(float(xs[m - 1]), float(xs[m]), float(xs[m + 1]))[1] if 0 < m < n - 1 else float(xs[m])
    later = kmin[kmin > m]
    if later.size:
        j = int(later[0])
        # refined on -xs, as the minima were found
        vmin = -_parabola(-float(xs[j - 1]), -float(xs[j]), -float(xs[j + 1]))[1] if 0 < j < n - 1 else float(xs[j])
    else:
        vmin = float(xs[m:].min())
    return float(vmax - vmin)


def _frequency_and_damping(xs: np.ndarray, kmax: np.ndarray, prom: float, fs: float, band, out: dict) -> None:
    """``shuffle_frequency_hz`` and ``damping_ratio`` into ``out`` from the positive peaks of ``xs``
    above ``prom``: their mean spacing, and their mean logarithmic decrement ``d`` as
    ``zeta = d / sqrt(4 pi^2 + d^2)``; nothing with fewer than two peaks."""
    pos = kmax[xs[kmax] > prom]
    if pos.size < 2:
        return
    off, val = _refine(xs, pos)
    tp = (pos + off) * (1.0 / fs)
    out["shuffle_frequency_hz"] = float((pos.size - 1) / (tp[-1] - tp[0]))
    with np.errstate(divide="ignore", invalid="ignore"):
        d1 = float(np.mean(np.log(val[:-1] / val[1:])))
    # a damping ratio of the shuffle only from peaks at a shuffle's pace: peaks slower than the shuffle
    # band (a drift, an estimator wandering under noise) have no decrement per shuffle period
    in_band = band is None or band[0] <= out["shuffle_frequency_hz"] <= band[1]
    if math.isfinite(d1) and in_band:
        out["damping_ratio"] = d1 / math.sqrt(4.0 * math.pi**2 + d1 * d1)


def _event_core(
    t: np.ndarray,
    a: np.ndarray,
    a_f: np.ndarray,
    abs_jerk: np.ndarray,
    a_w: np.ndarray,
    fs: float,
    t0: float,
    t_end: float,
    band,
    min_delta: float,
    peak_threshold: float,
    energy_taper: float | None,
) -> dict:
    """The indices of one event (see :func:`event_indices`) on the prepared trace and its derived signals.

    ``a_f``, ``abs_jerk`` and ``a_w`` are the low-passed acceleration, its derivative's magnitude and the Wd-weighted
    acceleration of the whole trace (:func:`_derived`); the event's window is ``[t0, t_end]`` (s).  The
    steps: the window and its levels (:func:`_levels`), the indices that need no step size, then with a
    step of at least ``min_delta`` the delay and rise (:func:`_delay_and_rise`), the overshoot and
    settling (:func:`_settling_time`) of the sign-aware deviation ``x`` from the new level, and the
    shuffle after the 90 % crossing: its extrema above the noise floor (:func:`_noise_floor`,
    :func:`_shuffle_extrema`), the first peak-to-peak (:func:`_first_shuffle_pp`), frequency and damping
    (:func:`_frequency_and_damping`).
    """
    out = _nan_event(t0, t_end)
    i0 = int(t.searchsorted(t0, side="left"))
    i1 = int(t.searchsorted(t_end, side="right"))
    if i1 - i0 < 4:
        return out
    tw = t[i0:i1]
    a0, a_ss, iss = _levels(t, a, t0, i0, i1)
    delta = a_ss - a0
    out.update(a0=a0, a_ss=a_ss, delta=delta)

    # indices that do not need delta
    out["peak_jerk"] = float(abs_jerk[i0:i1].max())
    sq = a_w[i0:i1] * a_w[i0:i1]
    out["vdv"] = float(((sq * sq).sum() / fs) ** 0.25)       # iso2631.vdv of the window's a_w
    out["shuffle_band_energy"] = _band_energy(a[i0:i1], fs, band, energy_taper)

    if not (abs(delta) >= min_delta and math.isfinite(delta)):
        return out
    sgn = 1.0 if delta > 0 else -1.0
    mag = abs(delta)
    k90, j0 = _delay_and_rise(t, a_f, t0, i0, i1, a0, delta, out)

    # sign-aware deviation from the new level
    x = (a_f[i0:i1] - a_ss) * sgn
    out["overshoot"] = float(x.max()) / mag
    out["settling_time"] = _settling_time(x, tw, mag, t0)

    # shuffle: extrema of x after the 90 % crossing
    if k90 < 0:
        return out
    xs = x[max(k90 - j0, 0):]
    if xs.size < 3:
        return out
    base = peak_threshold * mag
    prom = max(base, NOISE_SIGMAS * _noise_floor(tw, a_f, iss, i1, xs, mag, below=base))
    kmax, kmin = _shuffle_extrema(xs, prom)
    out["first_shuffle_pp"] = _first_shuffle_pp(xs, kmax, kmin)
    _frequency_and_damping(xs, kmax, prom, fs, band, out)
    return out


def _derived(a: np.ndarray, fs: float, fc: float | None):
    a_f = lowpass_zero_phase(a, fs, fc)
    jerk = np.gradient(a_f, 1.0 / fs)
    a_w = iso2631.weight(a, fs, "Wd")
    return a_f, jerk, a_w


@dataclass(frozen=True)
class PreparedTrace:
    """A validated trace and the signals every index is read from (see :func:`prepare_trace`)."""

    t: np.ndarray       # s, uniform
    a: np.ndarray       # m/s^2
    fs: float           # Hz, (n - 1) / (t[-1] - t[0])
    fc: float | None    # Hz, the low-pass cut-off (None: none)
    a_f: np.ndarray     # m/s^2, zero-phase low-passed a
    jerk: np.ndarray    # m/s^3, d a_f / dt
    a_w: np.ndarray     # m/s^2, Wd-weighted a


def prepare_trace(t, a, fc: float | None = 10.0) -> PreparedTrace | None:
    """The trace checked and its derived signals computed once, for :func:`trace_indices` and other readers.

    Parameters
    ----------
    t, a : array_like
        Uniformly sampled time (s) and acceleration (m/s^2).
    fc : float or None
        Cut-off of the zero-phase low-pass (Hz), see :func:`lowpass_zero_phase`.

    Returns
    -------
    PreparedTrace or None
        None for an unusable trace (too short, non-finite, not increasing).
    """
    prep = _prepare(t, a)
    if prep is None:
        return None
    t, a, fs = prep
    with np.errstate(all="ignore"):
        a_f, jerk, a_w = _derived(a, fs, fc)
    return PreparedTrace(t, a, fs, fc, a_f, jerk, a_w)


def event_indices(
    t,
    a,
    t0: float,
    window: float | None = None,
    fc: float | None = 10.0,
    band: tuple[float, float] | None = (1.0, 10.0),
    min_delta: float = 0.01,
    peak_threshold: float = 0.05,
    energy_taper: float | None = 0.05,
) -> dict:
    """Driveability indices of one event (pedal step at ``t0``) of the trace ``(t, a)``.

    Parameters
    ----------
    t, a : 1-D arrays, uniform sampling (s, m/s^2).
    t0 : event time (s).
    window : event window length after ``t0`` (s); default: to the trace end.
    fc : cut-off of the zero-phase low-pass (Hz), see :func:`lowpass_zero_phase`.
    band : shuffle band (Hz) for ``shuffle_band_energy``; a damping ratio is
        given only for peaks whose frequency lies in it.
    min_delta : below this ``|delta|`` (m/s^2) the normalised indices are NaN.
    peak_threshold : extrema of ``x = (a_f - a_ss) sign(delta)`` whose
        prominence is below ``peak_threshold * |delta|`` are ignored (the
        zero-phase low-pass alone overshoots a step by 3.4 %), and so are those
        below ``NOISE_SIGMAS`` (5) standard deviations of the detrended ``a_f``
        over the steady-state window at the end, in windows of 2 s or more and
        when that deviation is within 2 % of ``|delta|`` or the floor below half
        the largest swing (sensor or road noise: its peaks would otherwise enter the logarithmic
        decrement and bias the damping low).
    energy_taper : taper length (s) of the Tukey window used for
        ``shuffle_band_energy``; None uses a Hann window over the whole event
        window (which all but hides a shuffle at the start of a long window).

    Returns a dict with :data:`EVENT_KEYS`: ``response_delay`` (s, first time
    after t0 at which ``(a_f - a0)/delta`` reaches 0.1, interpolated),
    ``rise_time`` (s, 10 % -> 90 %), ``peak_jerk`` (m/s^3, max ``|d a_f/dt|``
    in the window), ``first_shuffle_pp`` (m/s^2, first maximum of ``x``
    after the 90 % crossing minus the next minimum; 0 when there is no
    maximum), ``shuffle_frequency_hz`` (from the mean spacing of the positive
    peaks of ``x``), ``damping_ratio`` (mean logarithmic decrement of
    successive positive peaks, ``zeta = d/sqrt(4 pi^2 + d^2)``; NaN with
    fewer than 2 peaks or a peak frequency outside ``band``), ``settling_time`` (s after t0, last exit of
    ``|a_f - a_ss|`` from 5 % of ``|delta|``; NaN when not settled in the
    window), ``overshoot`` (``max x / |delta|``), ``shuffle_band_energy``
    (m^2/s^3, see docs/indices.md), ``vdv`` (m/s^1.75, Wd over the window),
    ``delta``, ``a0``, ``a_ss``, ``t0``, ``t_end``.
    """
    prep = _prepare(t, a)
    t0 = float(t0)
    if prep is None or not math.isfinite(t0):
        return _nan_event(t0)
    t, a, fs = prep
    t_end = t[-1] if window is None else min(t[-1], t0 + float(window))
    if not (t[0] <= t0 < t[-1]) or not t_end > t0:
        return _nan_event(t0, t_end)
    a_f, jerk, a_w = _derived(a, fs, fc)
    with np.errstate(all="ignore"):
        return _event_core(
            t, a, a_f, np.abs(jerk), a_w, fs, t0, t_end, band, min_delta, peak_threshold, energy_taper
        )


# --------------------------------------------------------------------------
# event detection and whole-trace indices
# --------------------------------------------------------------------------


DETECT_SIGMA = 0.25  # s, Gaussian smoothing of the event detector


@lru_cache(maxsize=32)
def _gauss_deriv_kernel(fs: float, sigma: float) -> np.ndarray:
    """Derivative-of-Gaussian kernel scaled so that a step of size D gives a peak D."""
    half = int(math.ceil(4.0 * sigma * fs))
    u = np.arange(-half, half + 1) / fs
    g = np.exp(-0.5 * (u / sigma) ** 2)
    g /= g.sum()
    # convolution kernel of d/dt (Gaussian smoothing) = g'(u) = -u/sigma^2 g(u),
    # times sigma sqrt(2 pi) (1 / peak of the unit-area Gaussian)
    k = -(u / sigma**2) * g * sigma * math.sqrt(2.0 * math.pi)
    k.setflags(write=False)
    return k


def _detect(t, a, jerk, fs, threshold, min_separation) -> list[float]:
    n = a.size
    sigma = max(DETECT_SIGMA, 2.0 / fs)
    k = _gauss_deriv_kernel(float(fs), sigma)
    half = k.size // 2
    edge = int(math.ceil(sigma * fs))
    if n < 2 * edge + 3:
        return []
    # edge-value padding, then a "valid" convolution: D(t) = scaled
    # derivative of the Gaussian-smoothed acceleration (a step D -> peak D)
    ap = np.concatenate([np.full(half, a[0]), a, np.full(half, a[-1])])
    d = _sig.fftconvolve(ap, k, mode="valid")
    dist = max(1, int(round(min_separation * fs)))
    pk, _ = _sig.find_peaks(np.abs(d), height=threshold, prominence=threshold, distance=dist)
    pk = pk[(pk >= edge) & (pk < n - edge)]
    look = max(1, int(round(0.5 * fs)))
    events = []
    for i in pk:
        sg = 1.0 if d[i] > 0 else -1.0
        lo, hi = max(i - look, 0), min(i + look, n)
        j = jerk[lo:hi] * sg
        kj = int(np.argmax(j))
        jmax = j[kj]
        if not jmax > 0:
            events.append(float(t[i]))
            continue
        jb = j[: kj + 1]
        low = jb < 0.05 * jmax
        # deep local minima of the jerk (onset on top of a still ringing shuffle)
        lmin = np.zeros(jb.size, dtype=bool)
        lmin[1:-1] = (jb[1:-1] <= jb[:-2]) & (jb[1:-1] < jb[2:]) & (jb[1:-1] < 0.5 * jmax)
        cand = np.nonzero(low | lmin)[0]
        if cand.size == 0:
            events.append(float(t[lo]))
            continue
        kb = int(cand[-1])
        frac = 0.0
        if low[kb] and kb + 1 < j.size and j[kb + 1] != j[kb]:
            # interpolate the 5 % crossing between kb and kb + 1
            frac = min(1.0, max(0.0, (0.05 * jmax - j[kb]) / (j[kb + 1] - j[kb])))
        events.append(float(t[lo + kb] + frac / fs))
    return sorted(events)


def detect_events(
    t,
    a,
    threshold: float = 0.3,
    min_separation: float = 0.5,
    fc: float | None = 10.0,
) -> list[float]:
    """Step events of an acceleration trace (list of onset times t0, s).

    ``D(t) = sigma sqrt(2 pi) d/dt (G_sigma * a)``, the derivative of the
    acceleration smoothed by a Gaussian of ``sigma = 0.25 s`` (no side lobes,
    so a ringing 2-10 Hz shuffle does not look like new steps), scaled so
    that a step of size S gives a peak S (m/s^2).  Candidates are the peaks
    of ``|D|`` with height and prominence above ``threshold``, at least
    ``min_separation`` apart (``scipy.signal.find_peaks``), not within sigma
    of the trace ends.  Each candidate's onset t0 is found from the largest
    jerk ``d a_f/dt`` of the step's sign within 0.5 s of it (``a_f``
    low-passed at ``fc``): searching back, the last sample where that jerk
    is below 5 % of its peak (interpolated) or at a local minimum below 50 %
    of it (onset during a still ringing shuffle).  Because ``a_f`` is
    zero-phase, t0 falls a few tens of ms before the first visible change.
    See docs/indices.md for the known limits.

    Parameters
    ----------
    t, a : array_like
        Uniformly sampled time (s) and acceleration (m/s^2).
    threshold : float
        Smallest step (m/s^2) that is an event.
    min_separation : float
        Smallest time between two events (s).
    fc : float or None
        Cut-off of the zero-phase low-pass (Hz); None: no low-pass.

    Returns
    -------
    list of float
        The onset times t0 (s), sorted; empty for an unusable trace.
    """
    prep = _prepare(t, a)
    if prep is None:
        return []
    t, a, fs = prep
    a_f = lowpass_zero_phase(a, fs, fc)
    jerk = np.gradient(a_f, 1.0 / fs)
    return _detect(t, a, jerk, fs, threshold, min_separation)


def _event_times(events) -> tuple[list[float], list[float]]:
    """Given event times (s): the finite ones sorted, and the non-finite ones (kept as NaN events)."""
    given = [float(e) for e in np.atleast_1d(np.asarray(events, dtype=float))]
    return sorted(e for e in given if math.isfinite(e)), [e for e in given if not math.isfinite(e)]


def trace_indices(
    t,
    a,
    events: list[float] | None = None,
    fc: float | None = 10.0,
    band: tuple[float, float] | None = (1.0, 10.0),
    min_delta: float = 0.01,
    peak_threshold: float = 0.05,
    threshold: float = 0.3,
    energy_taper: float | None = 0.05,
    prepared: PreparedTrace | None = None,
) -> dict:
    """Whole-trace indices plus the indices of the first event.

    Whole trace: ``vdv`` (m/s^1.75, Wd), ``rms_w`` (Wd-weighted r.m.s.,
    m/s^2), ``mtvv`` (max 1 s running r.m.s. of a_w), ``crest_factor``,
    ``peak_jerk`` (max ``|d a_f/dt|`` over the whole trace, m/s^3).

    Events: ``events`` (list of t0) or, when None, :func:`detect_events`.
    Each event's window runs from its t0 to the next event's t0 (or the trace
    end).  ``out["events"]`` is the list of per-event dicts
    (:func:`event_indices` keys, each with its ``t0``); the first event's
    indices are merged into ``out`` under the same names, except ``vdv`` and
    ``peak_jerk`` which are the whole-trace values: the first event's are
    ``event_vdv`` and ``event_peak_jerk``.  Without events these are NaN.

    Parameters
    ----------
    t, a : array_like
        Uniformly sampled time (s) and acceleration (m/s^2).
    events : list of float, optional
        Event times t0 (s); None: detected (:func:`detect_events` with ``threshold``).
    fc, band, min_delta, peak_threshold, energy_taper
        As :func:`event_indices` takes them.
    threshold : float
        The detector's smallest step (m/s^2) when ``events`` is None.
    prepared : PreparedTrace, optional
        :func:`prepare_trace` of this ``(t, a)`` with this ``fc``, when the caller has it (the signals are
        then not computed again); None, or one with another ``fc``: computed here.

    Returns
    -------
    dict
        The whole-trace indices, the first event's and ``events`` (units: :mod:`drivesynth.verify.catalogue`).
    """
    out: dict = dict.fromkeys(TRACE_KEYS, math.nan)
    for k in EVENT_KEYS:
        out[_RENAMED.get(k, k)] = math.nan
    out["events"] = []
    if prepared is None or prepared.fc != fc:
        prepared = prepare_trace(t, a, fc)
    if prepared is None:
        return out
    t, a, fs, a_f, jerk, a_w = prepared.t, prepared.a, prepared.fs, prepared.a_f, prepared.jerk, prepared.a_w
    with np.errstate(all="ignore"):
        out["vdv"], out["rms_w"], out["mtvv"], out["crest_factor"] = iso2631.comfort_figures(a_w, fs, 1.0)
        abs_jerk = np.abs(jerk)
        out["peak_jerk"] = float(abs_jerk.max())

        if events is None:
            t0s, bad = _detect(t, a, jerk, fs, threshold, 0.5), []
        else:
            t0s, bad = _event_times(events)
        evs = []
        for i, t0 in enumerate(t0s):
            t_end = t0s[i + 1] if i + 1 < len(t0s) else float(t[-1])
            if t[0] <= t0 < t[-1] and t_end > t0:
                evs.append(_event_core(t, a, a_f, abs_jerk, a_w, fs, t0, t_end, band, min_delta, peak_threshold,
                                       energy_taper))
            else:
                evs.append(_nan_event(t0, t_end))
        evs.extend(_nan_event(e) for e in bad)  # non-finite event times last
    out["events"] = evs
    if evs:
        for k, v in evs[0].items():
            out[_RENAMED.get(k, k)] = v
    return out
