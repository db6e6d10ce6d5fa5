"""Clutch damper springs (paper Sec. 2.3), 8 linear segments (Figs. 10-11).

    dα_springs/dt = ω_clutch - ω_p
    T_springs = K_fi (α_springs - α_0^i) + B_fi (ω_clutch - ω_p) + T_springs^i       (eq. 7)

In segment i, α_0^i is the segment's left breakpoint (its right breakpoint for
the first segment) and T_springs^i the static characteristic there, so the
static characteristic is continuous and passes through (0, 0).  The outer
segments are the mechanical stops.  The segment is an FSM whose guards are
the breakpoints; the segment index is carried as a mode and switched at the
located crossing.
"""

from drivesynth.base.jit import njit_leaf
from drivesynth.models.detailed import layout as L

__all__ = ["breakpoint", "springs_damping", "springs_elastic", "t_springs"]


@njit_leaf
def t_springs(P, seg, alpha, domega):
    """Clutch-springs torque T_springs (eq. 7) [N m] in segment ``seg`` (0..7).

    ``alpha`` = α_springs [rad], ``domega`` = ω_clutch - ω_p [rad/s].
    """
    off = int(P[L.SPR_OFF])
    k = P[off + 7 + seg]
    b = P[off + 15 + seg]
    if seg == 0:
        a0 = P[off]
    else:
        a0 = P[off + seg - 1]
    t0 = P[off + 23 + seg]
    return k * (alpha - a0) + t0 + b * domega


@njit_leaf
def springs_elastic(P, seg, alpha):
    """Static (elastic) part of eq. 7 [N m] in segment ``seg`` at α_springs = ``alpha`` [rad]."""
    off = int(P[L.SPR_OFF])
    k = P[off + 7 + seg]
    if seg == 0:
        a0 = P[off]
    else:
        a0 = P[off + seg - 1]
    return k * (alpha - a0) + P[off + 23 + seg]


@njit_leaf
def springs_damping(P, seg):
    """Damping B_fi of segment ``seg`` [N m s/rad] (eq. 7)."""
    return P[int(P[L.SPR_OFF]) + 15 + seg]


@njit_leaf
def breakpoint(P, i):
    """i-th breakpoint (0..6) of the characteristic [rad]."""
    return P[int(P[L.SPR_OFF]) + i]
