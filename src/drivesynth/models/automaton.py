"""The hybrid-automaton interface the simulator runs: flow, guards (witness functions), resets.

A model (H_M in :mod:`drivesynth.models.detailed.automaton`, H_m in
:mod:`drivesynth.models.reduced.hybrid`) is a :class:`HybridAutomaton`; the event driver in
:mod:`drivesynth.sim.reference` integrates any of them.  A guard slot is a witness function of the
state: it is >= 0 while the mode is valid and crosses zero downwards (direction -1) at a transition.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GUARD_INACTIVE", "HybridAutomaton", "measure_speeds"]

GUARD_INACTIVE = 1e299   # a guard value at or above this is "inactive" (INF)


def measure_speeds(x, i_engine: int, i_vehicle: int, noise, quant) -> np.ndarray:
    """The measurements a controller sees, y = [omega_e, omega_vehicle] [rad/s] of ``x``.

    ``noise`` (2,) is added, then each channel is rounded to its quantisation step ``quant[i]``
    when that is > 0.
    """
    y = np.array([x[i_engine], x[i_vehicle]]) + noise
    for i in range(2):
        if quant[i] > 0:
            y[i] = np.round(y[i] / quant[i]) * quant[i]
    return y


class HybridAutomaton:
    """A hybrid automaton as the simulator's event driver runs it (:func:`drivesynth.sim.reference.run_events`).

    Subclass and override; every method works in place on ``x`` (continuous
    state incl. accumulators), ``mode`` (int64 discrete state), ``mem`` (FSM
    memory), with ``u`` the inputs held over the sample (``u[L.U_TE]`` is the
    engine torque a controller commands) and ``P`` the model's parameters.

    * ``rhs(x, u, mode, mem, P) -> dx``
    * ``guards(x, u, mode, mem, P) -> g``: one value per slot, >= 0 while the
      mode is valid, ``>= GUARD_INACTIVE`` when the slot is inactive;
    * ``apply(slot, t, x, u, mode, mem, P, ev, cnt)``: take the transition of
      ``slot`` (and any cascade), log it in ``ev`` / ``cnt``;
    * ``freeze(fsm, mode, mem, cnt)``: stop locating the guards of a chattering FSM;
    * ``sample_update(t, x, u, mode, mem, P, ev, cnt)``: input-driven transitions
      at a sample instant;
    * ``guard_fsm``: the FSM id of each guard slot (for the freeze policy);
    * ``measure(x, noise, quant) -> y``: the measurements a controller sees.
    """

    guard_fsm: tuple = ()

    def rhs(self, x, u, mode, mem, P):  # pragma: no cover - interface
        """dx/dt at ``x`` (rad/s^2 for the speeds, rad/s for the twists, W for the energy accumulators)."""
        raise NotImplementedError

    def guards(self, x, u, mode, mem, P):  # pragma: no cover - interface
        """The guard of every slot at ``x``: >= 0 while the mode is valid, ``>= GUARD_INACTIVE`` if inactive."""
        raise NotImplementedError

    def apply(self, slot, t, x, u, mode, mem, P, ev, cnt):  # pragma: no cover - interface
        """Take the transition of guard ``slot`` at time ``t`` [s] (and any cascade); log it in ``ev`` / ``cnt``."""
        raise NotImplementedError

    def freeze(self, fsm, mode, mem, cnt):  # pragma: no cover - interface
        """Stop locating the guards of the chattering FSM ``fsm`` until the next sample; count it in ``cnt``."""
        raise NotImplementedError

    def sample_update(self, t, x, u, mode, mem, P, ev, cnt):  # pragma: no cover - interface
        """The input-driven transitions at the sample instant ``t`` [s] (gear lever, clutch pressure)."""
        raise NotImplementedError

    def measure(self, x, noise, quant):  # pragma: no cover - interface
        """The measurements y = [omega_e, omega_vehicle] [rad/s] a controller sees (see :func:`measure_speeds`)."""
        raise NotImplementedError
