"""Signal filters shared by the design and the verification stages.

:func:`lowpass_zero_phase` is ``scipy.signal.sosfiltfilt`` of a Butterworth
low-pass, taken apart into its steps (odd extension, the initial conditions
``sosfilt_zi`` scaled by the first sample, a forward and a backward
``scipy.signal.sosfilt``), so its result is bit-identical to scipy's; the
filter and its initial conditions are designed once per (fs, fc, order)
instead of on every call.  The tests compare it with ``scipy.signal.sosfiltfilt``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import linalg as _linalg
from scipy import signal as _sig

__all__ = ["clear_caches", "detrend_linear", "lowpass_zero_phase"]


@lru_cache(maxsize=64)
def _design(fs: float, fc: float, order: int) -> tuple[np.ndarray, np.ndarray]:
    """``sos = scipy.signal.butter(order, fc, fs=fs, output="sos")`` and ``sosfilt_zi(sos)`` (cached; the
    sos stays writable because sosfilt's typed memoryview needs it, and nothing here writes to it)."""
    sos = _sig.butter(order, fc, btype="low", fs=fs, output="sos")
    zi = _sig.sosfilt_zi(sos)
    zi.setflags(write=False)
    return sos, zi


@lru_cache(maxsize=64)
def _trend_design(n: int) -> np.ndarray:
    """``scipy.signal.detrend``'s design matrix of a line over n samples: columns ``i / n`` (i = 1..n) and 1."""
    A = np.ones((n, 2))
    A[:, 0] = np.arange(1, n + 1, dtype="d") / n
    A.setflags(write=False)
    return A


def detrend_linear(x) -> np.ndarray:
    """``scipy.signal.detrend(x)`` (type "linear", no breakpoints) of a 1-D record, bit-identical.

    The same least-squares line (``scipy.linalg.lstsq`` on detrend's design matrix) is subtracted; the
    design matrix is cached per length and detrend's general axis and breakpoint handling, most of its
    cost on a short record, is left out.  The tests compare it with ``scipy.signal.detrend``.

    Parameters
    ----------
    x : array_like
        The record, 1-D.

    Returns
    -------
    ndarray
        The record less its least-squares line (same unit), float.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError("detrend_linear() needs a 1-D record")
    n = x.size
    if n == 0:
        return x.copy()
    A = _trend_design(n)
    col = x.reshape(n, 1)
    coef = _linalg.lstsq(A, col, check_finite=False)[0]
    return (col - A @ coef).reshape(n)


def clear_caches() -> None:
    """Forget the cached filter designs (the results do not depend on them; the tests check that)."""
    _design.cache_clear()
    _trend_design.cache_clear()


def _odd_extend(x: np.ndarray, pad: int) -> np.ndarray:
    """Odd (point-symmetric) extension by ``pad`` samples at both ends of the last axis.

    Repeated when ``pad >= n`` (the extension of a line is the same line).
    """
    ext = x
    left = right = 0
    while left < pad or right < pad:
        n = ext.shape[-1]
        kl = min(pad - left, n - 1)
        kr = min(pad - right, n - 1)
        parts = []
        if kl > 0:
            parts.append(2.0 * ext[..., :1] - ext[..., kl:0:-1])
        parts.append(ext)
        if kr > 0:
            parts.append(2.0 * ext[..., -1:] - ext[..., -2 : -kr - 2 : -1])
        ext = np.concatenate(parts, axis=-1)
        left += max(kl, 0)
        right += max(kr, 0)
    return ext


def lowpass_zero_phase(a, fs: float, fc: float | None = 10.0, order: int = 2) -> np.ndarray:
    """Zero-phase Butterworth low-pass along the last axis.

    The order-``order`` digital Butterworth (``scipy.signal.butter``, cut-off
    ``fc`` Hz, bilinear with pre-warping, cached by (fs, fc, order)) is run
    forward and backward as ``scipy.signal.sosfiltfilt`` runs it (bit-identical, see the module
    docstring): magnitude ``|H(f)|^2 = 1 / (1 + (f/fc)^(2 order))``, i.e. -6 dB at ``fc``, zero
    phase.  The ends are handled by odd extension over ``ceil(3 fs / fc)``
    samples (repeated for records shorter than that), which is exact for a
    locally linear signal.  ``fc`` None or at/above 0.49 fs returns a copy.

    Parameters
    ----------
    a : array_like
        The signal, time along the last axis (batches allowed).
    fs : float
        Sampling rate (Hz).
    fc : float or None
        Cut-off (Hz).
    order : int
        Butterworth order.

    Returns
    -------
    ndarray
        The filtered signal, the shape of ``a`` (float).
    """
    x = np.asarray(a, dtype=float)
    n = x.shape[-1] if x.ndim else 0
    if fc is None or n < 2 or not (0.0 < fc < 0.49 * fs):
        return x.copy()
    sos, zi = _design(float(fs), float(fc), int(order))
    pad = edge = int(math.ceil(3.0 * fs / fc))
    if pad <= n - 1:
        # sosfiltfilt(padtype="odd", padlen=pad): scipy's odd_ext, then the two passes
        ext = np.concatenate((2 * x[..., :1] - x[..., pad:0:-1], x,
                              2 * x[..., -1:] - x[..., -2:-(pad + 2):-1]), axis=-1)
    else:
        ext = _odd_extend(x, pad)    # then sosfiltfilt(padtype=None) of it, cut back to the record
    zi = zi.reshape((zi.shape[0],) + (1,) * (x.ndim - 1) + (2,))
    y, _ = _sig.sosfilt(sos, ext, axis=-1, zi=zi * ext[..., :1])
    y, _ = _sig.sosfilt(sos, y[..., ::-1], axis=-1, zi=zi * y[..., -1:])
    return y[..., ::-1][..., edge : edge + n]
