"""The H_M runner: one run of the detailed model on the compiled kernel (fast), the exponential path (exact,
:mod:`drivesynth.sim.exact`) or the solve_ivp reference."""

from __future__ import annotations

import time as _time

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.automaton import measure
from drivesynth.models.detailed.params import build_params, default_atol
from drivesynth.sim import kernel as K
from drivesynth.sim.checks import clutch_power_check, energy_check
from drivesynth.sim.context import MAX_EVENTS, input_schedule, run_counters
from drivesynth.sim.controllers import LinearController, SampledController, empty_stacks, loop_signals
from drivesynth.sim.derived import ND, compute_derived
from drivesynth.sim.exact import exact_loop, run_exact
from drivesynth.sim.initial import initial_state
from drivesynth.sim.reference import run_reference
from drivesynth.sim.result import SimulationResult

__all__ = ["finish", "simulate_detailed"]


class _Run:
    """Buffers of one run (the kernel's context: the model object holds no run state)."""

    def __init__(self, veh, scen, rtol, atol, P=None):
        sc = scen.scenario
        scen.check_gears(veh)          # every gear the run asks for is one of the vehicle's (-1, 0, 1..N)
        self.veh = veh
        self.scen = scen
        self.dt = float(sc.dt)
        self.out_dt = float(sc.output_dt)
        self.P = build_params(veh) if P is None else P
        self.u_sched = input_schedule(scen)
        self.n = self.u_sched.shape[0]
        n_out = int(round(sc.duration / self.out_dt)) + 1
        self.x, self.mode, self.mem = initial_state(veh, self.P, scen, self.u_sched[0])
        self.x0 = self.x.copy()
        self.mode0 = self.mode.copy()
        self.mem0 = self.mem.copy()
        self.atol = default_atol(veh) if atol is None else np.asarray(atol, float)
        self.rtol = float(rtol)
        self.work = np.zeros(K.NWORK)
        self.work[K.W_H] = min(1e-4, self.dt)
        self.work[K.W_ERR_OLD] = 1e-4
        self.cnt = np.zeros(K.NCNT, dtype=np.int64)
        self.ev = np.zeros((MAX_EVENTS, 5))
        self.out_x = np.zeros((n_out, L.NX))
        self.out_mode = np.zeros((n_out, L.NM), dtype=np.int64)
        self.out_mem = np.zeros((n_out, L.NMEM))
        self.out_u = np.zeros((n_out, L.NU))
        self.u_cmd = None


def simulate_detailed(vehicle, scenario, controller=None, *, method="fast", rtol=1e-6, atol=None,
                      ref=None, y_noise=None, y_quant=(0.0, 0.0), delay=0, P=None) -> SimulationResult:
    """Simulate H_M on ``scenario``; the arguments are :func:`drivesynth.sim.simulate.simulate`'s."""
    if method not in ("fast", "reference", "exact"):
        raise InputError(f"method: unknown '{method}'; fix: use 'fast', 'exact' or 'reference'")
    run = _Run(vehicle, scenario, rtol, atol, P)
    if isinstance(controller, LinearController):      # its gear slots are the vehicle's, on every path
        controller.check_gears(vehicle.n_gears)
    ref, y_noise = loop_signals(controller, run.dt, run.u_sched, L.U_TE, ref, y_noise)
    compiled_before = (bool(K.run_lti.signatures) if method == "fast"
                       else bool(exact_loop.signatures) if method == "exact" else True)
    t_start = _time.perf_counter()
    if method == "reference":
        run_reference(run, controller, ref, y_noise, y_quant, delay)
    elif method == "exact":
        run_exact(run, controller, ref, y_noise, y_quant, delay)
    elif controller is None or isinstance(controller, LinearController):
        _run_fast_lti(run, controller, ref, y_noise, y_quant, delay)
    else:
        _run_fast_python(run, controller, ref, y_noise, y_quant, delay)
    wall = _time.perf_counter() - t_start
    res = finish(run, method, wall)
    res.counters.update(getattr(run, "extra_counters", {}))
    res.counters["includes_compilation"] = not compiled_before
    return res


def _run_fast_lti(run, ctrl, ref, y_noise, y_quant, delay):
    if ctrl is None:
        A, B, C, D, E = empty_stacks(run.veh.n_gears, 2 + ref.shape[1])
        xc = np.zeros(0)
        lo, hi = -np.inf, np.inf
        hi_w = hi_T = np.zeros(0)
    else:
        A, B, C, D, E = ctrl.stacks(run.veh.n_gears)
        y0 = measure(run.x, y_noise[0], y_quant)
        xc = np.ascontiguousarray(ctrl.initial_state(y0, ref[0], int(run.mode[L.M_GEAR])), float).copy()
        lo, hi = ctrl.u_min, ctrl.u_max
        hi_w = np.ascontiguousarray(getattr(ctrl, "u_max_w", np.zeros(0)), float)
        hi_T = np.ascontiguousarray(getattr(ctrl, "u_max_T", np.zeros(0)), float)
    run.u_cmd = np.zeros(run.n)
    K.run_lti(run.x, run.mode, run.mem, run.P, run.atol, run.rtol, run.work, run.cnt, run.ev,
              run.u_sched, run.dt, run.out_dt, run.out_x, run.out_mode, run.out_mem, run.out_u,
              ctrl is not None, A, B, C, D, E, xc, ref, np.ascontiguousarray(y_noise, float),
              np.asarray(y_quant, float), int(delay), lo, hi, hi_w, hi_T, run.u_cmd)
    if ctrl is None:
        run.u_cmd = None


def _run_fast_python(run, ctrl, ref, y_noise, y_quant, delay):
    sc = SampledController(ctrl, delay, run.u_sched[0, L.U_TE])
    run.u_cmd = np.zeros(run.n)
    u_s = run.u_sched.copy()
    for k in range(run.n):
        y = measure(run.x, y_noise[k], y_quant)
        u_s[k, L.U_TE] = run.u_cmd[k] = sc.command(k, k * run.dt, y, ref[k], int(run.mode[L.M_GEAR]))
        if sc.has_pressure:
            u_s[k, L.U_PCLUTCH] = sc.pressure(k * run.dt, y, ref[k], u_s[k, L.U_PCLUTCH], int(run.mode[L.M_GEAR]))
        K.run_span(k, k + 1, run.x, run.mode, run.mem, run.P, run.atol, run.rtol, run.work, run.cnt,
                   run.ev, u_s, run.dt, run.out_dt, run.out_x, run.out_mode, run.out_mem, run.out_u)
        if run.cnt[K.C_STATUS] >= 2:
            break
    run.u_sched = u_s


def finish(run, method, wall) -> SimulationResult:
    """The :class:`SimulationResult` of a finished H_M run: trace, derived signals, events, counters and
    the physics checks; ``method`` "fast" or "reference", ``wall`` the run's wall time [s]."""
    n_out = int(run.cnt[K.C_OUT])
    x = run.out_x[:n_out]
    modes = run.out_mode[:n_out]
    mem = run.out_mem[:n_out]
    u = run.out_u[:n_out]
    t = np.arange(n_out) * run.out_dt
    der = np.zeros((n_out, ND))
    compute_derived(run.P, x, modes, mem, u, der)
    nev = int(run.cnt[K.C_NEV])
    events = run.ev[:nev].copy()
    counters = run_counters(run, n_out)
    energy = energy_check(x, der, mem)
    cp = clutch_power_check(t, der, modes)
    sc = run.scen.scenario
    return SimulationResult(
        model="H_M", method=method, scenario=sc.name, vehicle=run.veh.meta.name,
        vehicle_hash=run.veh.spec_hash, t=t, x=x.copy(), modes=modes.copy(), mem=mem.copy(),
        u=u.copy(), derived=der, events=events, counters=counters, energy=energy,
        clutch_power=cp, u_command=run.u_cmd, wall_time_s=wall, n_gears=run.veh.n_gears)


