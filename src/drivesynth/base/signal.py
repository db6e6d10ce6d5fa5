"""Signal filters shared by the design and the verification stages."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import signal as _sig

__all__ = ["lowpass_zero_phase"]

@lru_cache(maxsize=64)
def _butter_sos(fs: float, fc: float, order: int) -> np.ndarray:
    return _sig.butter(order, fc, btype="low", fs=fs, output="sos")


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
    forward and backward with ``scipy.signal.sosfiltfilt``: magnitude
    ``|H(f)|^2 = 1 / (1 + (f/fc)^(2 order))``, i.e. -6 dB at ``fc``, zero
    phase.  The ends are handled by odd extension over ``ceil(3 fs / fc)``
    samples (repeated for records shorter than that), which is exact for a
    locally linear signal.  ``fc`` None or at/above 0.49 fs returns a copy.
    """
    x = np.array(a, dtype=float, copy=True)
    n = x.shape[-1] if x.ndim else 0
    if fc is None or n < 2 or not (0.0 < fc < 0.49 * fs):
        return x
    sos = _butter_sos(float(fs), float(fc), int(order)).copy()  # sosfilt needs writable
    pad = int(math.ceil(3.0 * fs / fc))
    if pad <= n - 1:
        return _sig.sosfiltfilt(sos, x, axis=-1, padtype="odd", padlen=pad)
    ext = _odd_extend(x, pad)
    return _sig.sosfiltfilt(sos, ext, axis=-1, padtype=None)[..., pad : pad + n]
