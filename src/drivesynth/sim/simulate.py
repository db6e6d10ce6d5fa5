"""simulate(vehicle, scenario, controller=None, method="fast"|"reference") -> SimulationResult."""

from __future__ import annotations

import time as _time

import numpy as np

from ..errors import InputError
from ..models.detailed import layout as L
from ..models.detailed.params import build_params, default_atol
from . import kernel as K
from .derived import ND, compute_derived
from .controllers import LinearController
from .initial import initial_state
from .result import ClutchPowerCheck, EnergyCheck, SimulationResult

MAX_EVENTS = 50000
STATUS = {0: "ok", 1: "too many steps in one sample", 2: "non-finite state", 3: "step size underflow"}


def input_schedule(scenario) -> np.ndarray:
    """(n_samples, NU) array of the scheduled inputs, sample k held over [k dt, (k+1) dt)."""
    n = int(round(scenario.scenario.duration / scenario.scenario.dt))
    s = scenario.sample_inputs(n)
    u = np.empty((n, L.NU))
    for i, name in enumerate(L.INPUT_NAMES):
        u[:, i] = s[name]
    return u


class _Run:
    """Buffers of one run (the kernel's context: the model object holds no run state)."""

    def __init__(self, veh, scen, rtol, atol, P=None):
        sc = scen.scenario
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


MODELS = ("HM", "Hm")


def simulate(vehicle, scenario, controller=None, *, method="fast", rtol=1e-6, atol=None,
             ref=None, y_noise=None, y_quant=(0.0, 0.0), delay=0, P=None, model="HM") -> SimulationResult:
    """Simulate H_M (``model="HM"``, the default) or H_m (``model="Hm"``) on ``scenario``.

    model: "HM" (the detailed model, this function's own path), "Hm" (the
    reduced model of ``drivesynth.models.reduced.reduce(vehicle)``, cached per
    vehicle) or a ``ReducedModel`` instance; H_m runs on the solve_ivp event
    driver (see ``drivesynth.models.reduced.simulation``), ``P`` is ignored.

    controller: None (open loop: the scenario's T_e is applied), a linear
    controller with ``A, B, C, D, dt, u_min, u_max, x0`` (run inside the
    compiled loop), or any object with ``dt``, ``reset()`` and
    ``step(t, y, ref) -> T_e`` (called once per sample).  Measurements
    y = [ω_e, ω_vehicle]; ``ref`` defaults to the scenario's T_e (the
    driver's demand), shape (n_samples, n_ref).
    """
    if not (isinstance(model, str) and model == "HM"):
        return _simulate_reduced(vehicle, scenario, controller, model, method=method, rtol=rtol, atol=atol,
                                 ref=ref, y_noise=y_noise, y_quant=y_quant, delay=delay)
    if method not in ("fast", "reference"):
        raise InputError(f"method: unknown '{method}'; fix: use 'fast' or 'reference'")
    run = _Run(vehicle, scenario, rtol, atol, P)
    from .controllers import loop_signals

    ref, y_noise = loop_signals(controller, run.dt, run.u_sched, L.U_TE, ref, y_noise)
    compiled_before = bool(K.run_lti.signatures) if method == "fast" else True
    t_start = _time.perf_counter()
    if method == "reference":
        from .reference import run_reference

        run_reference(run, controller, ref, y_noise, y_quant, delay)
    elif controller is None or isinstance(controller, LinearController):
        _run_fast_lti(run, controller, ref, y_noise, y_quant, delay)
    else:
        _run_fast_python(run, controller, ref, y_noise, y_quant, delay)
    wall = _time.perf_counter() - t_start
    res = finish(run, method, wall)
    res.counters["includes_compilation"] = not compiled_before
    return res


def _simulate_reduced(vehicle, scenario, controller, model, **kw):
    """The model="Hm" path (or a ReducedModel instance): see drivesynth.models.reduced.simulation."""
    from ..models.reduced.reduction import ReducedModel
    from ..models.reduced.simulation import simulate_reduced

    if isinstance(model, ReducedModel):
        rm = model
    elif isinstance(model, str) and model == "Hm":
        rm = None
    else:
        raise InputError(f"model: unknown '{model}'; fix: use one of {', '.join(MODELS)} or a ReducedModel")
    return simulate_reduced(vehicle, scenario, rm, controller, **kw)


def _run_fast_lti(run, ctrl, ref, y_noise, y_quant, delay):
    from .controllers import N_GEARS

    if ctrl is None:
        nv = 2 + ref.shape[1]
        A = np.zeros((N_GEARS, 0, 0)); B = np.zeros((N_GEARS, 0, nv)); C = np.zeros((N_GEARS, 1, 0))
        D = np.zeros((N_GEARS, 1, nv)); E = np.zeros((N_GEARS, 0))
        xc = np.zeros(0)
        lo, hi = -np.inf, np.inf
        hi_w = hi_T = np.zeros(0)
    else:
        A, B, C, D, E = ctrl.A, ctrl.B, ctrl.C, ctrl.D, ctrl.E
        y0 = _measure(run.x, y_noise[0], y_quant)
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


def _measure(x, noise, quant):
    y = np.array([x[L.OMEGA_E], x[L.OMEGA_V]]) + noise
    for i in range(2):
        if quant[i] > 0:
            y[i] = np.round(y[i] / quant[i]) * quant[i]
    return y


def _run_fast_python(run, ctrl, ref, y_noise, y_quant, delay):
    from .controllers import SampledController

    sc = SampledController(ctrl, delay, run.u_sched[0, L.U_TE])
    run.u_cmd = np.zeros(run.n)
    u_s = run.u_sched.copy()
    for k in range(run.n):
        y = _measure(run.x, y_noise[k], y_quant)
        u_s[k, L.U_TE] = run.u_cmd[k] = sc.command(k, k * run.dt, y, ref[k], int(run.mode[L.M_GEAR]))
        if sc.has_pressure:
            u_s[k, L.U_PCLUTCH] = sc.pressure(k * run.dt, y, ref[k], u_s[k, L.U_PCLUTCH], int(run.mode[L.M_GEAR]))
        K.run_span(k, k + 1, run.x, run.mode, run.mem, run.P, run.atol, run.rtol, run.work, run.cnt,
                   run.ev, u_s, run.dt, run.out_dt, run.out_x, run.out_mode, run.out_mem, run.out_u)
        if run.cnt[K.C_STATUS] >= 2:
            break
    run.u_sched = u_s


def finish(run, method, wall) -> SimulationResult:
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
        clutch_power=cp, u_command=run.u_cmd, wall_time_s=wall)


def run_counters(run, n_out, repairs=True) -> dict:
    """The counters of a finished run (kernel or event driver): status, steps, events, chatter."""
    status = STATUS.get(int(run.cnt[K.C_STATUS]), "unknown")
    if n_out < run.out_x.shape[0] and status == "ok":
        status = "incomplete"
    return {
        "status": status,
        "accepted_steps": int(run.cnt[K.C_STEPS]),
        "rejected_steps": int(run.cnt[K.C_REJECT]),
        "rhs_evaluations": int(run.cnt[K.C_RHS]),
        "events": int(run.cnt[K.C_NEV]),
        "event_log_overflow": bool(run.cnt[K.C_OVERFLOW]),
        "mode_repairs": int(run.cnt[K.C_REPAIRS]) if repairs else 0,
        "chatter_samples": int(run.cnt[K.C_CHATTER]),
        "first_chatter": ({"time": float(run.work[K.W_FIRST_CHATTER_T]),
                           "fsm": L.FSM_NAMES[int(run.cnt[K.C_FIRST_CHATTER_FSM])]}
                          if run.cnt[K.C_CHATTER] else None),
    }


def energy_check(x, der, mem) -> EnergyCheck:
    from .derived import DERIVED

    names = [d[0] for d in DERIVED]
    ek = der[:, names.index("E_kinetic")]
    ee = der[:, names.index("E_elastic")]
    w_in = x[-1, L.W_IN] - x[0, L.W_IN]
    dk = ek[-1] - ek[0]
    de = ee[-1] - ee[0]
    wt = x[-1, L.W_TIRE] - x[0, L.W_TIRE]
    ws = x[-1, L.W_SLOPE] - x[0, L.W_SLOPE]
    wd = x[-1, L.W_DISS] - x[0, L.W_DISS]
    wr = mem[-1, L.MEM_W_RESET] - mem[0, L.MEM_W_RESET]
    res = w_in - (dk + de + wt + ws + wd + wr)
    scale = max(abs(w_in), abs(dk) + abs(de) + abs(wt) + abs(ws) + abs(wd) + abs(wr), 1e-12)
    return EnergyCheck(float(w_in), float(dk), float(de), float(wt), float(ws), float(wd), float(wr),
                       float(res), float(abs(res) / scale))


def clutch_power_check(t, der, modes) -> ClutchPowerCheck:
    from .derived import DERIVED

    names = [d[0] for d in DERIVED]
    pin = der[:, names.index("P_in")]
    pout = der[:, names.index("P_out")]
    pth = der[:, names.index("P_th")]
    res = pin - pout - pth
    denom = max(float(np.trapezoid(np.abs(pin), t)), 1e-12)
    by = {}
    cl = modes[:, L.M_CLUTCH]
    for sid, name in L.FSM_STATES["clutch"].items():
        m = cl == sid
        if m.any():
            by[name] = {"time_s": float(m.sum() * (t[1] - t[0]) if t.size > 1 else 0.0),
                        "max_abs_residual_W": float(np.max(np.abs(res[m]))),
                        "mean_P_th_W": float(np.mean(pth[m]))}
    return ClutchPowerCheck(
        residual_rel=float(np.trapezoid(np.abs(res), t) / denom),
        slip_loss_J=float(np.trapezoid(pth, t)),
        min_slip_power_W=float(pth.min()) if pth.size else 0.0,
        by_state=by)
