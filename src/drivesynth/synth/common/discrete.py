"""Zero-order-hold discretisation of the linear design models (the LQR's and the MPC's H_m alike).

One method serves both designs: the matrix exponential of the block matrix [[A, B], [0, 0]] dt.
It is the computation ``control.c2d(..., method="zoh")`` performs (through
``scipy.signal.cont2discrete``: ``expm(dt * [[A, B], [0, 0]])``), so the two give the same
doubles, and the gain files do not depend on python-control being importable.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["zoh"]


def zoh(A, B, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The zero-order-hold discretisation of dx/dt = A x + B u.

    Parameters
    ----------
    A : array_like, (n, n)
        The continuous state matrix [1/s].
    B : array_like, (n, m)
        The continuous input matrix (units of the state per s and per unit of the input).
    dt : float
        The sample time [s].

    Returns
    -------
    Ad : ndarray, (n, n)
        The discrete state matrix, x[k+1] = Ad x[k] + Bd u[k] with u held over the sample.
    Bd : ndarray, (n, m)
        The discrete input matrix (units of the state per unit of the input).
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]
