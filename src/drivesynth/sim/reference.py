"""The slow, obviously-correct event-driven path: scipy ``solve_ivp`` with located events.

Two layers:

* :func:`run_events`, a generic driver for any hybrid model given as an
  :class:`~drivesynth.models.automaton.HybridAutomaton` (flow, guards, transitions, sample-time update, the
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

from drivesynth.models.automaton import GUARD_INACTIVE
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.automaton import DETAILED
from drivesynth.sim import kernel as K
from drivesynth.sim.controllers import SampledController

__all__ = ["REF_ATOL_FACTOR", "REF_RTOL", "run_events", "run_reference"]

REF_RTOL = 1e-10
REF_ATOL_FACTOR = 1e-4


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
            sol = solve_ivp(lambda tt, yy, u=u: model.rhs(yy, u, mode, mem, P), (t, t1), x.copy(),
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
