"""The slow, obviously-correct event-driven path: scipy ``solve_ivp`` with located events.

Two layers:

* :func:`run_events`, a generic driver for any hybrid model given as an
  :class:`EventModel` (flow, guards, transitions, sample-time update, the
  guard-to-FSM map and the measurement): it integrates sample by sample with
  ``solve_ivp`` (scipy's own event location, ``events=`` with direction -1,
  terminal), restarts at every event and every sample, records the outputs on
  the dense output, runs an optional controller once per sample and applies the
  same chatter policy as the compiled path (more than ``MAX_EV_SAMPLE`` events
  in a sample freezes the chattering FSM to the sample's end).
* :func:`run_reference`, the H_M reference path: the compiled kernel's own
  flow, guards and transitions (the model is shared) driven by
  :func:`run_events` with DOP853 at rtol 1e-10.  Tests and benchmarks compare
  the fast path against it.

The reduced model H_m (``drivesynth.models.reduced``) is simulated by the same
:func:`run_events` (it has four continuous states and one guard, so a compiled
kernel would buy little).
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from ..models.detailed import layout as L
from ..models.detailed import hybrid as H
from ..models.detailed._jit import njit
from ..models.detailed.rhs import rhs
from . import kernel as K

REF_RTOL = 1e-10
REF_ATOL_FACTOR = 1e-4
GUARD_INACTIVE = 1e299   # a guard value at or above this is "inactive" (INF)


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


class EventModel:
    """What :func:`run_events` needs to know about a hybrid model.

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
        raise NotImplementedError

    def guards(self, x, u, mode, mem, P):  # pragma: no cover - interface
        raise NotImplementedError

    def apply(self, slot, t, x, u, mode, mem, P, ev, cnt):  # pragma: no cover - interface
        raise NotImplementedError

    def freeze(self, fsm, mode, mem, cnt):  # pragma: no cover - interface
        raise NotImplementedError

    def sample_update(self, t, x, u, mode, mem, P, ev, cnt):  # pragma: no cover - interface
        raise NotImplementedError

    def measure(self, x, noise, quant):  # pragma: no cover - interface
        raise NotImplementedError


class _DetailedEvents(EventModel):
    """H_M as seen by the driver: the compiled kernel's own flow, guards and transitions."""

    guard_fsm = L.GUARD_FSM

    def rhs(self, x, u, mode, mem, P):
        return _rhs(x, u, mode, mem, P)

    def guards(self, x, u, mode, mem, P):
        return _guards(x, u, mode, mem, P)

    def apply(self, slot, t, x, u, mode, mem, P, ev, cnt):
        _apply(slot, t, x, u, mode, mem, P, ev, cnt)

    def freeze(self, fsm, mode, mem, cnt):
        _freeze(fsm, mode, mem, cnt)

    def sample_update(self, t, x, u, mode, mem, P, ev, cnt):
        _sample_update(t, x, u, mode, mem, P, ev, cnt)

    def measure(self, x, noise, quant):
        from .simulate import _measure

        return _measure(x, noise, quant)


DETAILED = _DetailedEvents()


def _make_event(model, slot, u, mode, mem, P):
    def ev(t, y):
        return model.guards(y, u, mode, mem, P)[slot]
    ev.terminal = True
    ev.direction = -1
    return ev


def run_events(run, model, controller, ref, y_noise, y_quant, delay, *, rtol, atol, method="DOP853"):
    """Integrate ``run`` (the run context: P, x, mode, mem, u_sched, n, dt, out_dt, out_*, ev, cnt, work)
    through every sample with ``solve_ivp`` and located events; see the module docstring."""
    P, x, mode, mem = run.P, run.x, run.mode, run.mem
    dt, out_dt = run.dt, run.out_dt
    n_out = run.out_x.shape[0]
    ng = len(model.guard_fsm)
    j_out = 0

    def record(tj, y, u):
        nonlocal j_out
        run.out_x[j_out] = y
        run.out_mode[j_out] = mode
        run.out_mem[j_out] = mem
        run.out_u[j_out] = u
        j_out += 1

    record(0.0, x.copy(), run.u_sched[0])
    if controller is not None:
        from .controllers import SampledController

        sc = SampledController(controller, delay, run.u_sched[0, L.U_TE])
        run.u_cmd = np.zeros(run.n)
    for k in range(run.n):
        t0, t1 = k * dt, (k + 1) * dt
        u = run.u_sched[k].copy()
        if controller is not None:
            y = model.measure(x, y_noise[k], y_quant)
            u[L.U_TE] = run.u_cmd[k] = sc.command(k, t0, y, ref[k], int(mode[L.M_GEAR]))
            if sc.has_pressure:
                u[L.U_PCLUTCH] = sc.pressure(t0, y, ref[k], u[L.U_PCLUTCH], int(mode[L.M_GEAR]))
        model.sample_update(t0, x, u, mode, mem, P, run.ev, run.cnt)
        t = t0
        n_ev_sample = 0
        frozen = set()
        while t < t1 - 1e-13:
            g_now = model.guards(x, u, mode, mem, P)
            slots = [s for s in range(ng) if g_now[s] < GUARD_INACTIVE and model.guard_fsm[s] not in frozen]
            events = [_make_event(model, s, u, mode, mem, P) for s in slots]
            sol = solve_ivp(lambda tt, yy: model.rhs(yy, u, mode, mem, P), (t, t1), x.copy(),
                            method=method, rtol=rtol, atol=atol, events=events,
                            dense_output=True)
            run.cnt[K.C_STEPS] += sol.t.size - 1
            run.cnt[K.C_RHS] += sol.nfev
            t_end = sol.t[-1]
            # outputs in (t, t_end]
            while j_out < n_out and j_out * out_dt <= t_end + 1e-9 * out_dt:
                record(j_out * out_dt, sol.sol(min(j_out * out_dt, t_end)), u)
            if sol.status == 1:
                # which event fired
                fired = [(ev_t[0], slots[i]) for i, ev_t in enumerate(sol.t_events) if ev_t.size]
                t_ev, slot = min(fired)
                i_ev = slots.index(slot)
                x[:] = sol.y_events[i_ev][0]
                model.apply(slot, t_ev, x, u, mode, mem, P, run.ev, run.cnt)
                t = t_ev
                n_ev_sample += 1
                if n_ev_sample > K.MAX_EV_SAMPLE:
                    # the same policy as the fast path: freeze the chattering FSM to the sample's end
                    fsm = model.guard_fsm[slot]
                    if fsm not in frozen:
                        frozen.add(fsm)
                        if run.cnt[K.C_CHATTER] == 0:
                            run.cnt[K.C_FIRST_CHATTER_FSM] = fsm
                            run.work[K.W_FIRST_CHATTER_T] = t_ev
                        model.freeze(fsm, mode, mem, run.cnt)
            else:
                x[:] = sol.y[:, -1]
                t = t1
    run.cnt[K.C_OUT] = j_out


def run_reference(run, controller, ref, y_noise, y_quant, delay):
    """H_M on the reference path: DOP853 at rtol 1e-10, atol 1e-4 x the fast path's."""
    atol = np.concatenate([run.atol * REF_ATOL_FACTOR, np.full(L.NX - L.NS, 1e-6)])
    run_events(run, DETAILED, controller, ref, y_noise, y_quant, delay, rtol=REF_RTOL, atol=atol)
