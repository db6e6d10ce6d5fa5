"""ISO 2631-1 frequency weightings (as specified in ISO 8041) and derived quantities.

The weightings are cascades of analog filters (ISO 8041, after ISO 2631-1
Annex A), with ``w_i = 2 pi f_i`` and ``Q1 = Q2 = 1/sqrt(2)``:

- band-limiting high-pass ``Hh(s) = 1 / (1 + w1/(Q1 s) + (w1/s)^2)``
- band-limiting low-pass  ``Hl(s) = 1 / (1 + s/(Q2 w2) + (s/w2)^2)``
- a-v transition          ``Ht(s) = K (1 + s/w3) / (1 + s/(Q4 w4) + (s/w4)^2)``
- upward step             ``Hs(s) = (w5/w6)^2 (1 + s/(Q5 w5) + (s/w5)^2)
  / (1 + s/(Q6 w6) + (s/w6)^2)``

``Wd`` (horizontal x/y, used for longitudinal vehicle acceleration) has no
upward step; ``Wk`` (vertical z) has one.

Discrete weighting (:func:`weight`) is done in the frequency domain: the
zero-padded record is transformed with a real FFT, multiplied by the exact
analog response ``H(j 2 pi f)`` at the FFT bin frequencies and transformed
back.  This has no frequency warping (a plain bilinear transform at 1 kHz is
off by several per cent near 100 Hz) and works for any sampling rate: when the
100 Hz band-limiting low-pass lies above Nyquist it simply has no effect
in-band.  The padding is long enough for the slowest pole of the weighting to
decay by 1e-6 before it wraps around, so the result is the linear (causal)
response of the analog filter to the sampled signal.  See docs/indices.md.
"""

from __future__ import annotations

import math
from functools import cache, lru_cache

import numpy as np
from scipy import fft as _fft

__all__ = [
    "WEIGHTINGS",
    "weighting_sections",
    "weighting_analog",
    "wd_analog",
    "wk_analog",
    "weighting_gain",
    "weighting_response",
    "weight",
    "vdv",
    "rms",
    "running_rms",
    "running_rms_mtvv",
    "crest_factor",
    "comfort_figures",
    "clear_caches",
]

#: Quality factor of the band-limiting high- and low-pass (Butterworth).
Q_BAND = 1.0 / math.sqrt(2.0)

#: ISO 8041 weighting constants (frequencies in Hz).
WEIGHTINGS: dict[str, dict[str, float]] = {
    "Wd": {"f1": 0.4, "f2": 100.0, "f3": 2.0, "f4": 2.0, "Q4": 0.63, "K": 1.0},
    "Wk": {
        "f1": 0.4,
        "f2": 100.0,
        "f3": 12.5,
        "f4": 12.5,
        "Q4": 0.63,
        "f5": 2.37,
        "Q5": 0.91,
        "f6": 3.35,
        "Q6": 0.91,
        "K": 1.0,
    },
}

# Relative size at which the slowest weighting pole is considered decayed
# (sets the zero padding of the FFT weighting).
_TAIL_TOL = 1e-6


def _canonical(name: str) -> str:
    for key in WEIGHTINGS:
        if str(name).lower() == key.lower():
            return key
    raise ValueError(f"unknown weighting {name!r}; expected one of {sorted(WEIGHTINGS)}")


def weighting_sections(
    f1: float | None,
    f2: float | None,
    f3: float | None,
    f4: float | None,
    Q4: float | None,
    f5: float | None = None,
    Q5: float | None = None,
    f6: float | None = None,
    Q6: float | None = None,
    K: float = 1.0,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Second-order analog sections of a weighting.

    Parameters
    ----------
    f1, f2 : float or None
        Band-limiting high- and low-pass corner frequencies (Hz); None drops the filter.
    f3, f4 : float or None
        The a-v transition's zero and pole frequencies (Hz); ``f4`` None drops the transition, ``f3`` None
        keeps it without its zero.
    Q4 : float or None
        The transition's pole quality factor.
    f5, Q5, f6, Q6 : float, optional
        The upward step (Hz, quality factors); included only when all four are given.
    K : float
        The gain.

    Returns
    -------
    list of (ndarray, ndarray)
        The sections ``(b, a)``, coefficients in descending powers of s.
    """
    two_pi = 2.0 * math.pi
    secs: list[tuple[np.ndarray, np.ndarray]] = []
    if f1 is not None:
        w1 = two_pi * f1
        secs.append((np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / Q_BAND, w1 * w1])))
    if f2 is not None:
        w2 = two_pi * f2
        secs.append((np.array([w2 * w2]), np.array([1.0, w2 / Q_BAND, w2 * w2])))
    if f4 is not None:
        if Q4 is None:
            raise ValueError("Q4 is required with f4")
        w4 = two_pi * f4
        den = np.array([1.0, w4 / Q4, w4 * w4])
        if f3 is None:
            num = np.array([K * w4 * w4])
        else:
            w3 = two_pi * f3
            num = K * w4 * w4 / w3 * np.array([1.0, w3])
        secs.append((num, den))
    elif K != 1.0:
        secs.append((np.array([float(K)]), np.array([1.0])))
    step = (f5, Q5, f6, Q6)
    if any(v is not None for v in step):
        if any(v is None for v in step):
            raise ValueError("the upward step needs all of f5, Q5, f6, Q6")
        w5, w6 = two_pi * float(f5), two_pi * float(f6)  # type: ignore[arg-type]
        q5, q6 = float(Q5), float(Q6)  # type: ignore[arg-type]
        secs.append((np.array([1.0, w5 / q5, w5 * w5]), np.array([1.0, w6 / q6, w6 * w6])))
    return secs


def weighting_analog(
    f1: float | None,
    f2: float | None,
    f3: float | None,
    f4: float | None,
    Q4: float | None,
    f5: float | None = None,
    Q5: float | None = None,
    f6: float | None = None,
    Q6: float | None = None,
    K: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Analog weighting ``H(s) = b(s)/a(s)`` from the ISO 8041 filter definitions (see module docstring).

    Parameters
    ----------
    f1, f2, f3, f4, Q4, f5, Q5, f6, Q6, K
        As :func:`weighting_sections` takes them (frequencies in Hz).

    Returns
    -------
    (ndarray, ndarray)
        ``b`` and ``a``, polynomial coefficients in s (descending powers).
    """
    b = np.array([1.0])
    a = np.array([1.0])
    for bs, as_ in weighting_sections(f1, f2, f3, f4, Q4, f5, Q5, f6, Q6, K):
        b = np.polymul(b, bs)
        a = np.polymul(a, as_)
    return b, a


def wd_analog() -> tuple[np.ndarray, np.ndarray]:
    """ISO 2631-1 / ISO 8041 ``Wd`` (horizontal) weighting.

    Returns
    -------
    (ndarray, ndarray)
        ``(b, a)``, polynomial coefficients in s (descending powers).
    """
    return weighting_analog(**WEIGHTINGS["Wd"])


def wk_analog() -> tuple[np.ndarray, np.ndarray]:
    """ISO 2631-1 / ISO 8041 ``Wk`` (vertical) weighting.

    Returns
    -------
    (ndarray, ndarray)
        ``(b, a)``, polynomial coefficients in s (descending powers).
    """
    return weighting_analog(**WEIGHTINGS["Wk"])


@cache
def _sections(name: str) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    return tuple(weighting_sections(**WEIGHTINGS[name]))


def weighting_response(freq_hz, name: str = "Wd") -> np.ndarray:
    """Complex analog response ``H(j 2 pi f)`` (evaluated section by section).

    Parameters
    ----------
    freq_hz : array_like
        Frequencies (Hz).
    name : str
        "Wd" or "Wk".

    Returns
    -------
    ndarray
        The complex response (dimensionless).
    """
    key = _canonical(name)
    s = 2j * math.pi * np.asarray(freq_hz, dtype=float)
    h = np.ones_like(s)
    for b, a in _sections(key):
        h = h * (np.polyval(b, s) / np.polyval(a, s))
    return h


def weighting_gain(freq_hz, name: str = "Wd") -> np.ndarray | float:
    """``|H(j 2 pi f)|`` of the analog weighting ``name``.

    Parameters
    ----------
    freq_hz : float or array_like
        Frequencies (Hz).
    name : str
        "Wd" or "Wk".

    Returns
    -------
    float or ndarray
        The gain (dimensionless).
    """
    g = np.abs(weighting_response(freq_hz, name))
    return float(g) if g.ndim == 0 else g


@cache
def _tail_seconds(name: str) -> float:
    sigma = min(float(np.min(-np.roots(a).real)) for _, a in _sections(name) if len(a) > 1)
    return math.log(1.0 / _TAIL_TOL) / sigma


@lru_cache(maxsize=128)
def _fft_response(name: str, fs: float, m: int) -> np.ndarray:
    h = weighting_response(_fft.rfftfreq(m, 1.0 / fs), name)
    h.setflags(write=False)
    return h


def clear_caches() -> None:
    """Forget the cached weighting responses (the results do not depend on them; the tests check that)."""
    _fft_response.cache_clear()


def _check_fs(fs: float) -> float:
    fs = float(fs)
    if not (math.isfinite(fs) and fs > 0.0):
        raise ValueError(f"sampling rate fs must be positive and finite, got {fs!r}")
    return fs


def weight(a, fs: float, name: str = "Wd", initial: str = "steady") -> np.ndarray:
    """Frequency-weighted acceleration ``a_w`` of a uniformly sampled record.

    Parameters
    ----------
    a : array_like
        Acceleration in m/s^2, time along the last axis (batches allowed).
    fs : float
        Sampling rate in Hz (any value; >= 50 Hz covers the comfort band).
    name : "Wd" or "Wk"
    initial : "steady" or "rest"
        "steady" (default): the record is assumed to have been at its first
        value forever before t = 0; since the weightings have zero gain at DC
        this is done by subtracting ``a[..., 0]`` and removes the start-up
        transient of the 0.4 Hz high-pass.  "rest": the filter starts at rest
        with the input switched on at t = 0.

    Method
    ------
    Frequency-domain weighting: the record (after the initial-value
    subtraction) is padded by holding its last value for half the filter tail,
    then zeros for a full filter tail (time for the slowest pole to decay by
    1e-6, about 7.8 s for Wd and Wk), transformed with ``rfft``, multiplied by the
    exact analog ``H(j 2 pi f_k)`` and transformed back with ``irfft``; the
    first ``n`` samples are returned.  No warping at any ``fs``; bins above
    100 Hz are simply absent when Nyquist is lower.  The padded length is
    ``scipy.fft.next_fast_len``; the response is cached by (name, fs, length).
    """
    key = _canonical(name)
    fs = _check_fs(fs)
    x = np.asarray(a, dtype=float)
    if x.ndim == 0:
        raise ValueError("weight() needs a 1-D (or batched) time history")
    n = x.shape[-1]
    if n == 0:
        return x.copy()
    if initial not in ("steady", "rest"):
        raise ValueError(f"initial must be 'steady' or 'rest', got {initial!r}")
    tail = int(math.ceil(_tail_seconds(key) * fs))
    hold = tail // 2
    m = _fft.next_fast_len(n + hold + tail, real=True)
    xp = np.zeros(x.shape[:-1] + (m,))
    xp[..., :n] = x
    if initial == "steady":
        xp[..., :n] -= x[..., :1]
    xp[..., n : n + hold] = xp[..., n - 1 : n]
    spec = _fft.rfft(xp, axis=-1)
    spec *= _fft_response(key, fs, m)
    return _fft.irfft(spec, n=m, axis=-1, overwrite_x=True)[..., :n]


def vdv(a, fs: float, name: str | None = "Wd") -> np.ndarray | float:
    """Vibration dose value ``(integral a_w^4 dt)^(1/4)`` (ISO 2631-1).

    The integral is the rectangle sum ``sum(a_w^4) / fs``.

    Parameters
    ----------
    a : array_like
        Acceleration (m/s^2), along the last axis.
    fs : float
        Sampling rate (Hz).
    name : str or None
        The weighting applied first ("Wd", "Wk"); None when ``a`` is already the weighted acceleration.

    Returns
    -------
    float or ndarray
        VDV in m/s^1.75; NaN for an empty record.
    """
    fs = _check_fs(fs)
    aw = np.asarray(a, dtype=float) if name is None else weight(a, fs, name)
    if aw.shape[-1] == 0:
        return _scalar(np.full(aw.shape[:-1], np.nan))
    sq = aw * aw  # (x*x)**2: numpy's x**4 calls pow() and is ~100x slower
    return _scalar((np.sum(sq * sq, axis=-1) / fs) ** 0.25)


def rms(a_w) -> np.ndarray | float:
    """r.m.s. ``sqrt(mean(a_w^2))`` along the last axis.

    Parameters
    ----------
    a_w : array_like
        Weighted acceleration (m/s^2).

    Returns
    -------
    float or ndarray
        m/s^2; NaN if empty.
    """
    x = np.asarray(a_w, dtype=float)
    if x.shape[-1] == 0:
        return _scalar(np.full(x.shape[:-1], np.nan))
    return _scalar(np.sqrt(np.mean(x * x, axis=-1)))


def running_rms(a_w, fs: float, tau: float = 1.0) -> np.ndarray:
    """Running r.m.s. by linear integration over ``[t - tau, t]`` (ISO 2631-1, 6.3.2).

    Returns the values for the complete windows only (length ``n - m + 1``
    with ``m = round(tau fs)`` samples); empty when the record is shorter than
    ``tau``.
    """
    fs = _check_fs(fs)
    x = np.asarray(a_w, dtype=float)
    m = max(1, int(round(tau * fs)))
    n = x.shape[-1]
    if n < m:
        return np.empty(x.shape[:-1] + (0,))
    c = np.cumsum(x * x, axis=-1)
    c = np.concatenate([np.zeros(x.shape[:-1] + (1,)), c], axis=-1)
    ms = (c[..., m:] - c[..., :-m]) / m
    return np.sqrt(np.maximum(ms, 0.0))


def running_rms_mtvv(a_w, fs: float, tau: float = 1.0) -> np.ndarray | float:
    """Maximum transient vibration value: max of :func:`running_rms`.

    Parameters
    ----------
    a_w : array_like
        Weighted acceleration (m/s^2).
    fs : float
        Sampling rate (Hz).
    tau : float
        Integration time of the running r.m.s. (s).

    Returns
    -------
    float or ndarray
        MTVV in m/s^2; a record shorter than ``tau`` gives its plain r.m.s., an empty one NaN.
    """
    r = running_rms(a_w, fs, tau)
    if r.shape[-1] == 0:
        return rms(a_w)
    return _scalar(np.max(r, axis=-1))


def crest_factor(a_w) -> np.ndarray | float:
    """Crest factor ``max |a_w| / rms(a_w)``.

    Parameters
    ----------
    a_w : array_like
        Weighted acceleration (m/s^2).

    Returns
    -------
    float or ndarray
        Dimensionless; NaN for an empty or all-zero record.
    """
    x = np.asarray(a_w, dtype=float)
    if x.shape[-1] == 0:
        return _scalar(np.full(x.shape[:-1], np.nan))
    r = np.sqrt(np.mean(x * x, axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        cf = np.where(r > 0, np.max(np.abs(x), axis=-1) / np.where(r > 0, r, 1.0), np.nan)
    return _scalar(cf)


def comfort_figures(a_w, fs: float, tau: float = 1.0) -> tuple[float, float, float, float]:
    """:func:`vdv`, :func:`rms`, :func:`running_rms_mtvv` and :func:`crest_factor` of one weighted record.

    The same values as the four functions give (the same operations), with ``a_w^2`` formed once.

    Parameters
    ----------
    a_w : array_like
        Weighted acceleration (m/s^2), 1-D.
    fs : float
        Sampling rate (Hz).
    tau : float
        Integration time of the running r.m.s. (s).

    Returns
    -------
    (float, float, float, float)
        VDV (m/s^1.75), r.m.s. (m/s^2), MTVV (m/s^2), crest factor; NaN each for an empty record (the
        crest factor also for an all-zero one).
    """
    fs = _check_fs(fs)
    x = np.asarray(a_w, dtype=float)
    if x.ndim != 1:
        raise ValueError("comfort_figures() needs a 1-D record")
    n = x.size
    if n == 0:
        return math.nan, math.nan, math.nan, math.nan
    sq = x * x
    v = float(((sq * sq).sum() / fs) ** 0.25)
    r = np.sqrt(sq.sum() / n)
    m = max(1, int(round(tau * fs)))
    if n < m:
        mtvv = float(r)
    else:
        c = np.concatenate([np.zeros(1), np.cumsum(sq)])
        mtvv = float(np.sqrt(np.maximum(((c[m:] - c[:-m]) / m).max(), 0.0)))   # sqrt is monotonic
    cf = float(np.abs(x).max() / r) if r > 0 else math.nan
    return v, float(r), mtvv, cf


def _scalar(x):
    x = np.asarray(x)
    return float(x) if x.ndim == 0 else x
