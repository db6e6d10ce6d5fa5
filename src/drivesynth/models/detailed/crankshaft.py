"""Crankshaft and flywheel (paper Sec. 2.1).

    T_e = J_e dω_e/dt + T_fric(ω_e, t_engine) + T_clutch          (eq. 2)

T_fric is the lookup table of Fig. 6, data in the vehicle spec
(``engine.friction_*``), interpolated bilinearly in (speed, temperature) and
clamped at the table's ends.  The table is given for ω >= 0; for ω < 0 it is
extended as an odd function (friction opposes motion), and its first point
(0 rad/s, 0 N m) keeps it continuous through zero speed (docs/model.md).
"""

import numpy as np

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["bracket", "interp1", "t_fric", "t_fric_py"]


@njit_leaf
def interp1(P, off_x, off_y, n, xq):
    """Piecewise-linear interpolation of the table (P[off_x:off_x+n], P[off_y:...]), clamped."""
    if xq <= P[off_x]:
        return P[off_y]
    if xq >= P[off_x + n - 1]:
        return P[off_y + n - 1]
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if P[off_x + mid] <= xq:
            lo = mid
        else:
            hi = mid
    x0 = P[off_x + lo]
    x1 = P[off_x + lo + 1]
    y0 = P[off_y + lo]
    y1 = P[off_y + lo + 1]
    return y0 + (y1 - y0) * (xq - x0) / (x1 - x0)


@njit_leaf
def bracket(P, off_x, n, xq):
    """(i, f): xq lies at fraction f between breakpoints i and i+1 (clamped to the table)."""
    if xq <= P[off_x]:
        return 0, 0.0
    if xq >= P[off_x + n - 1]:
        return n - 2, 1.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if P[off_x + mid] <= xq:
            lo = mid
        else:
            hi = mid
    x0 = P[off_x + lo]
    return lo, (xq - x0) / (P[off_x + lo + 1] - x0)


@njit_leaf
def t_fric(P, omega_e, t_engine):
    """Friction torque on the crankshaft T_fric(ω_e, t_engine) [N m] (Fig. 6), bilinear."""
    nw = int(P[L.FR_NW])
    nt = int(P[L.FR_NT])
    off = int(P[L.FR_OFF])
    off_t = off + nw
    off_q = off_t + nt
    i, fw = bracket(P, off, nw, abs(omega_e))
    if nt == 1:
        val = P[off_q + i] + fw * (P[off_q + i + 1] - P[off_q + i])
    else:
        j, ft = bracket(P, off_t, nt, t_engine)
        r0 = off_q + j * nw + i
        r1 = r0 + nw
        v0 = P[r0] + fw * (P[r0 + 1] - P[r0])
        v1 = P[r1] + fw * (P[r1 + 1] - P[r1])
        val = v0 + ft * (v1 - v0)
    if omega_e < 0.0:
        return -val
    return val


def t_fric_py(vehicle_params, omega_e, t_engine):
    """Vectorised Python-side T_fric, for plots and the H_m reduction.

    Parameters
    ----------
    vehicle_params : ndarray
        The kernel's parameter vector (:func:`~drivesynth.models.detailed.params.build_params`).
    omega_e : float or array_like
        Engine speed(s) [rad/s].
    t_engine : float
        Engine temperature [degC].

    Returns
    -------
    float or ndarray
        T_fric [N m], the shape of ``omega_e``.
    """
    w = np.atleast_1d(np.asarray(omega_e, dtype=float))
    out = np.array([t_fric(vehicle_params, float(v), float(t_engine)) for v in w])
    return out if np.ndim(omega_e) else float(out[0])
