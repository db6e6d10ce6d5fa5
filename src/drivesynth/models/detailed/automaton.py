"""H_M as a hybrid automaton for the event driver: the compiled kernel's own flow, guards and transitions."""

from __future__ import annotations

import numpy as np

from drivesynth.base.jit import njit
from drivesynth.models.automaton import HybridAutomaton, measure_speeds
from drivesynth.models.detailed import hybrid as H
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.rhs import rhs

__all__ = ["DETAILED", "DetailedAutomaton", "measure"]


def measure(x, noise, quant) -> np.ndarray:
    """H_M's measurements y = [omega_e, omega_vehicle] [rad/s] (noise added, then quantised)."""
    return measure_speeds(x, L.OMEGA_E, L.OMEGA_V, noise, quant)


@njit
def _rhs(x, u, mode, mem, P):
    dx = np.empty(L.NX)
    rhs(x, u, mode, mem, P, dx)
    return dx


@njit
def _guards(x, u, mode, mem, P):
    g = np.empty(L.NG)
    H.guard_values(x, u, mode, mem, P, g)
    return g


@njit
def _apply(slot, t, x, u, mode, mem, P, ev, cnt):
    H.apply_guard(slot, t, x, u, mode, mem, P, ev, cnt)
    g = np.empty(L.NG)
    H.cascade(t, x, u, mode, mem, P, g, ev, cnt)


@njit
def _freeze(fsm, mode, mem, cnt):
    H.freeze(fsm, mode, mem, cnt)


@njit
def _sample_update(t, x, u, mode, mem, P, ev, cnt):
    H.repair_segments(x, mode, P, cnt)
    g = np.empty(L.NG)
    H.sample_update(t, x, u, mode, mem, P, g, ev, cnt)


class DetailedAutomaton(HybridAutomaton):
    """H_M as seen by the driver: the compiled kernel's own flow, guards and transitions."""

    guard_fsm = L.GUARD_FSM

    def rhs(self, x, u, mode, mem, P):
        """dx/dt of H_M (:func:`drivesynth.models.detailed.rhs.rhs`), a new array."""
        return _rhs(x, u, mode, mem, P)

    def guards(self, x, u, mode, mem, P):
        """The NG guards of the current mode (:func:`drivesynth.models.detailed.hybrid.guard_values`)."""
        return _guards(x, u, mode, mem, P)

    def apply(self, slot, t, x, u, mode, mem, P, ev, cnt):
        """The transition of guard ``slot`` at ``t`` [s], then the cascade (hybrid.py)."""
        _apply(slot, t, x, u, mode, mem, P, ev, cnt)

    def freeze(self, fsm, mode, mem, cnt):
        """Freeze the chattering FSM ``fsm`` until the next sample (hybrid.freeze)."""
        _freeze(fsm, mode, mem, cnt)

    def sample_update(self, t, x, u, mode, mem, P, ev, cnt):
        """The segment repair and the input-driven transitions at the sample instant ``t`` [s] (hybrid.py)."""
        _sample_update(t, x, u, mode, mem, P, ev, cnt)

    def measure(self, x, noise, quant):
        """H_M's measurements y = [omega_e, omega_vehicle] [rad/s] (:func:`measure`)."""
        return measure(x, noise, quant)


DETAILED = DetailedAutomaton()
