"""Simulation of H_m: initial state, the run context for the event driver, and the result.

``drivesynth.sim.simulate.simulate(veh, scenario, model=rm)`` lands here.
The simulator is the generic solve_ivp event driver of
:mod:`drivesynth.sim.reference` (DOP853, scipy's event location, a restart at
every event and every input sample); method "fast" runs it at the given rtol
(1e-6 by default), "reference" at rtol 1e-10.

The result is a ``ReducedSimulationResult``, a :class:`~drivesynth.sim.result.SimulationResult`
with H_M's columns, so that every consumer (CSV / .mat export, plots,
indices) takes it as it takes H_M's.  Columns of H_M's layout that H_m does
not have:

* α_springs, α_p, α_dw, α_tire: NaN (their twist is lumped into α_t);
* ω_p = ω_clutch (the primary axle is merged with the clutch plate, eq. 32);
  ω_diff = ω_w = ω_vehicle (differential and wheels merged with the body,
  eq. 40); α_b = ω_b = 0 (engine suspensions rigid, Sec. 4.3);
* FSM columns clutch_springs, suspension, backlash, tire: ``ABSENT`` = -1;
* derived T_springs, T_p, T_tire: NaN; T_fric is H_m's friction line;
  T_sma is H_m's T̆_sma (eq. 35);
* tire memory (α_0, T_0): NaN.

Two columns are added: ``alpha_t`` [rad] and ``T_load`` [N m] (eq. 35).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.models.reduced import hybrid as RH
from drivesynth.models.reduced import layout as RL
from drivesynth.sim import kernel as K
from drivesynth.sim.checks import clutch_power_check, energy_check
from drivesynth.sim.context import MAX_EVENTS, input_schedule, run_counters
from drivesynth.sim.controllers import LinearController, loop_signals
from drivesynth.sim.derived import DERIVED
from drivesynth.sim.reference import run_events
from drivesynth.sim.result import SimulationResult

__all__ = ["REF_RTOL", "ReducedSimulationResult", "default_atol", "finish", "initial_state", "simulate_reduced",
           "to_detailed_layout"]

REF_RTOL = 1e-10


# ---------------------------------------------------------------------------
# initial state
# ---------------------------------------------------------------------------


def initial_state(P: RH.HmParams, veh, scen, u0):
    """(x, mode, mem) of H_m at t = 0: quasi-static, as H_M's (sim/initial.py).

    Every group of inertias joined by the closed clutch or an engaged gear
    accelerates as one body under the inputs at t = 0 and α_t carries the
    torque this common acceleration needs (α̇_t = 0 at the start).
    """
    ini = scen.initial
    gear = int(ini.gear)
    clutch = {"open": L.CLUTCH_OPEN, "slip": L.CLUTCH_SLIP, "close": L.CLUTCH_CLOSE}[ini.clutch]
    if u0[L.U_PCLUTCH] <= 0.0:
        clutch = L.CLUTCH_OPEN
    wv = ini.speed_kmh / 3.6 / P.rm.R_eff
    r = P.r[gear + 1]
    w_idle = ini.omega_e if ini.omega_e is not None else veh.engine.idle_speed
    if gear != 0:
        wc = r * wv
        we = wc if clutch == L.CLUTCH_CLOSE else w_idle
    else:
        we = w_idle
        wc = we
    x = np.zeros(RL.NX)
    x[RL.OMEGA_E], x[RL.OMEGA_C], x[RL.OMEGA_V] = we, wc, wv
    mode = np.full(L.NM, RL.ABSENT, dtype=np.int64)
    mode[L.M_CLUTCH] = clutch
    mode[L.M_GEAR] = gear
    mem = np.zeros(L.NMEM)
    mem[L.MEM_TIRE_A0] = mem[L.MEM_TIRE_T0] = np.nan
    mem[L.MEM_SLIP_SIGN] = 1.0
    if clutch == L.CLUTCH_SLIP:
        if we == wc:
            raise InputError("initial.clutch: 'slip' needs omega_e different from the clutch plate speed; "
                             "fix: give initial.omega_e or start with clutch = 'close'")
        mem[L.MEM_SLIP_SIGN] = math.copysign(1.0, we - wc)
    if gear != 0:
        tsl, tres = RH.road_load(P, u0, wv)
        t_v = -P.b_v * wv - tsl - tres               # external torque on the vehicle
        t_c = -P.B_p * wc                            # on the clutch plate
        if clutch == L.CLUTCH_CLOSE:
            t_c += u0[L.U_TE] - RH.friction(P, we, u0[L.U_TENG])
            j_c = P.J_e + P.J_c
        else:
            if clutch == L.CLUTCH_SLIP:
                t_c += RH.slip_torque(P, u0, mem, we - wc)
            j_c = P.J_c
        a_v = (r * t_c + t_v) / (j_c * r * r + P.J_v)    # common acceleration at the wheel
        tsma = P.J_v * a_v - t_v
        x[RL.ALPHA_T] = tsma / P.k[gear + 1]
    return x, mode, mem


# ---------------------------------------------------------------------------
# run context and result
# ---------------------------------------------------------------------------


class _Run:
    """Buffers of one H_m run, with the attribute names the event driver uses."""

    def __init__(self, rm, veh, scen):
        sc = scen.scenario
        scen.check_gears(veh)          # every gear the run asks for is one of the vehicle's (-1, 0, 1..N)
        self.rm = rm
        self.veh = veh
        self.scen = scen
        self.dt = float(sc.dt)
        self.out_dt = float(sc.output_dt)
        self.P = RH.HmParams(rm, veh)
        self.u_sched = input_schedule(scen)
        self.n = self.u_sched.shape[0]
        n_out = int(round(sc.duration / self.out_dt)) + 1
        self.x, self.mode, self.mem = initial_state(self.P, veh, scen, self.u_sched[0])
        self.work = np.zeros(K.NWORK)
        self.cnt = np.zeros(K.NCNT, dtype=np.int64)
        self.ev = np.zeros((MAX_EVENTS, 5))
        self.out_x = np.zeros((n_out, RL.NX))
        self.out_mode = np.zeros((n_out, L.NM), dtype=np.int64)
        self.out_mem = np.zeros((n_out, L.NMEM))
        self.out_u = np.zeros((n_out, L.NU))
        self.u_cmd = None


def default_atol(rm) -> np.ndarray:
    """Absolute tolerances: speeds 1e-5 rad/s, α_t 1e-3 N m / k_max, accumulators 1e-6 J."""
    atol = np.full(RL.NX, 1e-6)
    atol[[RL.OMEGA_E, RL.OMEGA_C, RL.OMEGA_V]] = 1e-5
    atol[RL.ALPHA_T] = 1e-3 / max(gm.k for gm in rm.gears.values())
    return atol


@dataclass
class ReducedSimulationResult(SimulationResult):
    """A SimulationResult of H_m: H_M's columns (see the module docstring) plus alpha_t, T_load."""

    extra: dict = field(default_factory=dict)   # name -> (unit, array)

    def __getitem__(self, name):
        if name in self.extra:
            return self.extra[name][1]
        return SimulationResult.__getitem__(self, name)

    def columns(self):
        """(name, unit, array) for every exported column: H_M's, then alpha_t [rad] and T_load [N m]."""
        cols = SimulationResult.columns(self)
        return cols + [(n, un, a) for n, (un, a) in self.extra.items()]


def simulate_reduced(vehicle, scenario, rm, controller=None, *, method="fast", rtol=1e-6, atol=None,
                     ref=None, y_noise=None, y_quant=(0.0, 0.0), delay=0):
    """Simulate H_m (``rm``, :func:`drivesynth.reduction.reduce` of ``vehicle``) on ``scenario``.

    The arguments are :func:`drivesynth.sim.simulate.simulate`'s; ``rm`` must be built for this vehicle
    (its spec hash), else InputError.
    """
    if method not in ("fast", "reference"):
        raise InputError(f"method: unknown '{method}'; fix: use 'fast' or 'reference'")
    if rm.vehicle_hash != vehicle.spec_hash:
        raise InputError(f"model: the reduced model was built for vehicle '{rm.vehicle}' "
                         f"(spec hash {rm.vehicle_hash[:12]}), not for this one ({vehicle.spec_hash[:12]}); "
                         "fix: build it with reduce(vehicle) on this vehicle (scenario overrides included)")
    run = _Run(rm, vehicle, scenario)
    if isinstance(controller, LinearController):      # its gear slots are the vehicle's
        controller.check_gears(vehicle.n_gears)

    ref, y_noise = loop_signals(controller, run.dt, run.u_sched, L.U_TE, ref, y_noise)
    atol = default_atol(rm) if atol is None else np.asarray(atol, float)
    rt = REF_RTOL if method == "reference" else float(rtol)
    if method == "reference":
        atol = atol * 1e-4
    t0 = _time.perf_counter()
    run_events(run, RH.REDUCED, controller, ref, y_noise, y_quant, delay, rtol=rt, atol=atol)
    wall = _time.perf_counter() - t0
    return finish(run, method, wall)


def _derived(P: RH.HmParams, x, modes, mem, u):
    """H_M's derived columns for an H_m trace (NaN where H_m has no such torque)."""

    names = [d[0] for d in DERIVED]
    n = x.shape[0]
    out = np.full((n, len(names)), np.nan)
    col = {nm: i for i, nm in enumerate(names)}
    tload = np.zeros(n)
    for j in range(n):
        xj, mj, uj = x[j], modes[j], u[j]
        dx = RH.rhs(xj, uj, mj, mem[j], P)
        f, tsma, tl, _ = RH.torques(xj, uj, mj, P)
        tload[j] = tl
        we, wc = xj[RL.OMEGA_E], xj[RL.OMEGA_C]
        cl = mj[L.M_CLUTCH]
        if cl == L.CLUTCH_CLOSE:
            tc = RH.clutch_torque_locked(xj, uj, mj, P)
        elif cl == L.CLUTCH_SLIP:
            tc = RH.slip_torque(P, uj, mem[j], we - wc)
        else:
            tc = 0.0
        out[j, col["T_fric"]] = f
        out[j, col["T_clutch"]] = tc
        out[j, col["T_sma"]] = tsma
        out[j, col["v_vehicle"]] = xj[RL.OMEGA_V] * P.rm.R_eff
        out[j, col["v_vehicle_kmh"]] = xj[RL.OMEGA_V] * P.rm.R_eff * 3.6
        out[j, col["a_vehicle"]] = dx[RL.OMEGA_V] * P.rm.R_eff
        out[j, col["engine_speed_rpm"]] = we * 30.0 / math.pi
        out[j, col["domega_e"]] = dx[RL.OMEGA_E]
        out[j, col["domega_clutch"]] = dx[RL.OMEGA_C]
        # clutch power balance, eq. 28 / Fig. 19, with H_m's plate (eq. 34)
        out[j, col["P_in"]] = (uj[L.U_TE] - f) * we
        out[j, col["P_out"]] = (P.J_e * dx[RL.OMEGA_E] * we + P.J_c * dx[RL.OMEGA_C] * wc
                                + (tl + P.B_p * wc) * wc)
        out[j, col["P_th"]] = tc * (we - wc) if cl == L.CLUTCH_SLIP else 0.0
        out[j, col["E_kinetic"]] = RH.kinetic_energy(xj, P)
        g = int(mj[L.M_GEAR])
        out[j, col["E_elastic"]] = 0.5 * P.k[g + 1] * xj[RL.ALPHA_T] ** 2 if g != 0 else 0.0
    return out, tload


def to_detailed_layout(xr: np.ndarray) -> np.ndarray:
    """Map H_m's state trace onto H_M's columns (see the module docstring)."""
    n = xr.shape[0]
    x = np.full((n, L.NX), np.nan)
    x[:, L.OMEGA_E] = xr[:, RL.OMEGA_E]
    x[:, L.OMEGA_CLUTCH] = xr[:, RL.OMEGA_C]
    x[:, L.OMEGA_P] = xr[:, RL.OMEGA_C]
    x[:, L.OMEGA_DIFF] = xr[:, RL.OMEGA_V]
    x[:, L.OMEGA_W] = xr[:, RL.OMEGA_V]
    x[:, L.OMEGA_V] = xr[:, RL.OMEGA_V]
    x[:, L.ALPHA_B] = 0.0
    x[:, L.OMEGA_B] = 0.0
    x[:, L.W_IN] = xr[:, RL.W_IN]
    x[:, L.W_DISS] = xr[:, RL.W_DISS]
    x[:, L.W_TIRE] = 0.0
    x[:, L.W_SLOPE] = xr[:, RL.W_SLOPE]
    return x


def finish(run, method, wall):
    """The :class:`ReducedSimulationResult` of a finished H_m run (H_M's columns, see the module docstring);
    ``method`` "fast" or "reference", ``wall`` the run's wall time [s]."""
    n_out = int(run.cnt[K.C_OUT])
    xr = run.out_x[:n_out].copy()
    modes = run.out_mode[:n_out].copy()
    mem = run.out_mem[:n_out].copy()
    u = run.out_u[:n_out].copy()
    t = np.arange(n_out) * run.out_dt
    der, tload = _derived(run.P, xr, modes, mem, u)
    x = to_detailed_layout(xr)
    nev = int(run.cnt[K.C_NEV])
    counters = run_counters(run, n_out, repairs=False)
    counters["driver"] = "solve_ivp DOP853 (sim.reference.run_events)"
    counters["includes_compilation"] = False
    energy = energy_check(x, der, mem)
    cp = clutch_power_check(t, der, modes)
    sc = run.scen.scenario
    cls = ReducedSimulationResult
    return cls(
        model="H_m", method=method, scenario=sc.name, vehicle=run.veh.meta.name,
        vehicle_hash=run.veh.spec_hash, t=t, x=x, modes=modes, mem=mem, u=u, derived=der,
        events=run.ev[:nev].copy(), counters=counters, energy=energy, clutch_power=cp,
        u_command=run.u_cmd, wall_time_s=wall, n_gears=run.veh.n_gears,
        extra={"alpha_t": ("rad", xr[:, RL.ALPHA_T].copy()), "T_load": ("N m", tload)})
