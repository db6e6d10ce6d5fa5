"""Trajectory optimisation on H_m with CasADi Opti: gear shifts and the launch (issue 4, item 4).

Sec. 1.3 of the paper names the two gear-shift strategies of a robotised
gearbox and the launch:

* **shift without the clutch** (``variant = "no_clutch"``): bring the
  transmitted torque to zero, engage neutral, carry the engine speed to the
  new gear's speed (engine torque control; in neutral the engine, the closed
  clutch and the primary axle run free), engage, re-apply the torque;
* **shift with the clutch** (``variant = "clutch"``): torque to zero,
  decouple (open) the clutch, neutral, engage the new gear, couple the clutch
  (Slip with H_m's constant-μ̆_d torque, eq. 33) to lock-up, torque up;
* **launch** from standstill: clutch pressure and engine torque from Open
  through Slip to lock-up without stalling the engine, then torque up.

Each is a multi-phase optimal control problem on H_m (``drivesynth.models.reduced``),
one phase per discrete state of H_m it passes through, in a fixed sequence.
Direct multiple shooting: per phase a free duration T_i (minimum time),
``grid.intervals`` intervals of length T_i / N, RK4 with ``grid.substeps`` steps
per interval.  T_e and P_clutch are states whose rates are the controls
(piecewise-constant rates: T_e and P_clutch are continuous and piecewise linear,
the torque- and pressure-rate limits are bounds on the controls).  Constraints
at every node and mid-interval: the jerk, i.e. the exact derivative of H_m's
vehicle acceleration along the flow, widened by what the ECU's 10 ms hold of
T_e / P_clutch adds to it (the held value is the plan's mean over the sample,
off the plan by at most |rate| dt/2; H_m's jerk is linear in T_e with the clutch
Close and in P_clutch in Slip), stays within ±jerk_max; at every node
T_e_min <= T_e <= T_max(omega_e) (the spec's full-load curve, linear between its
points, constant beyond its ends), omega_e >= omega_e_min_factor x idle, a closed
clutch's capacity >= capacity_margin x the torque it carries (eq. 31), the slip
keeps its sign while slipping.  Phase ends:

* torque down (old gear, Close): alpha_t = 0, d alpha_t/dt = 0 and d² alpha_t/dt² = 0:
  neutral releases no twist (nothing for the ½ k α_t² reset, no shuffle) and T_e held
  keeps it so until the next ECU sample, where neutral is commanded;
* synchronise (neutral, Close): omega_e = r_new omega_v and d omega_e/dt = r_new d omega_v/dt,
  so the synchroniser (docs/model.md deviation 21) has nothing to do at the next sample;
* neutral with the clutch Open: d omega_e/dt = 0 (held to the next sample); the plate is
  then synchronised by H_m's ideal synchroniser (an impulse on J_clutch + J_p, the one
  event the jerk bound cannot cover);
* couple / launch slip (Slip): omega_e = omega_clutch with the slip speed falling at
  >= lock_slip_rate (no tangential approach) and the static capacity covering the
  locked torque; lock-up is physical, so the next phase starts when it happens;
* torque up (new gear, Close): T_e = T_e_after, d alpha_t/dt = 0 and d² alpha_t/dt² = 0,
  the quasi-static state of the new torque (no shuffle left).

Objective: the total time plus ``grid.smoothing`` x the integral of the squared
scaled input rates.  One ipopt solve; the phases that end in a commanded event
(neutral, engagement, the end) then wait, T_e and P_clutch held, for the next
ECU sample, so that every lever / clutch command falls on a sample (a wait is
shorter than dt; the end states above make it a hold).  The warm re-solve for
new conditions (speed, torques, slope: the initial state and the parameters of
the NLP) calls the same NLP as a Function (``Opti.to_function``) with ipopt's
warm start from the previous primal-dual solution (:class:`ShiftOptimizer` /
:class:`LaunchOptimizer` keep it; ``solve(condition)``).

Tracking law (stored in the gain file and played by :class:`TrajectoryController`)::

    T_e = sat( T_ff(t) + K_speed (omega_e_ref(t) - omega_e) - K_twist ((omega_e - r omega_v) - d_ref(t)) )

with T_ff the feedforward (the plan's T_e, its mean over the sample), r the
overall ratio of the phase's gear (0 in neutral), d_ref = omega_e - r omega_v
along the plan, K_twist active with the clutch Close and a gear engaged
(anti-shuffle: r (d alpha_t/dt) is the twist rate seen at the engine),
K_speed in neutral / Open (engine-speed synchronisation, idle hold) and in Slip
(engine speed while coupling; in Slip also + K_speed_slip_i times the integral of
omega_e_ref - omega_e over the phase, held while the command saturates: it takes up
the difference between H_m's friction line and clutch and H_M's); sat to
[T_e_min, T_max(omega_e)].  Before the
plan the driver's demand T_e_before is fed forward, after it the scenario's
demand (reference ``T_e_demand``) with the K_twist damping.

Public API (the shared synthesis conventions, /tmp/issue4_common.md)::

    load_shift_settings(path=None) -> ShiftSettings     design_shift(veh, settings) -> dict
    load_launch_settings(path=None) -> LaunchSettings   design_launch(veh, settings) -> dict
    controller_from_gains(data) -> TrajectoryController
    scenario_from_gains(data) -> Scenario               replay_check(veh, data, ...) -> dict
    ShiftOptimizer(veh, settings).solve(condition) (warm re-solves)
    benchmark_times(veh) -> {"trajopt_cold_s": ..., "trajopt_warm_s": ...}
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from drivesynth.base.errors import InputError
from drivesynth.spec.plan import GAINS_FORMAT, scenario_dict, scenario_from_gains, scenario_toml  # noqa: F401 - re-exported
from drivesynth.spec.common import Int, Num, Pos, SpecDocument, SpecModel, Str, problem, read_toml, repo_root

SETTINGS_REL = Path("controllers") / "settings"
DT_TOL = 1e-9
SNAP_TOL = 1e-3     # samples: a phase of 5.00001 samples (the solver's tolerance) is 5 samples

# =====================================================================================
# Settings
# =====================================================================================


class DesignSection(SpecModel):
    """[design]"""

    name: Str = Field(description="the gain file's name")
    dt: Pos = Field(description="the ECU sample time in s (the feedforward is played at this rate)")
    M_v: Pos | None = Field(
        default=None, description="the vehicle mass in kg the plan is designed on (default: the vehicle spec's "
                                  "body.M_v); the plan is timed for it, so a launch designed at the kerb mass locks "
                                  "up at a lower engine speed in a laden car")


class ShiftDesign(DesignSection):
    variant: Literal["no_clutch", "clutch"] = Field(
        description='the shift strategy of Sec. 1.3: "no_clutch" (engine-speed sync in neutral) or "clutch"')


class ShiftCondition(SpecModel):
    """[condition] of a shift"""

    from_gear: Annotated[Int, Field(ge=1, le=5)] = Field(description="the gear engaged before the shift (1..5)")
    to_gear: Annotated[Int, Field(ge=1, le=5)] = Field(description="the gear engaged after the shift (1..5)")
    speed_kmh: Pos = Field(description="the vehicle speed in km/h when the shift starts")
    T_e_before: Num = Field(description="the steady engine torque in N m before the shift")
    T_e_after: Num = Field(description="the engine torque in N m demanded after the shift")
    slope: Annotated[Num, Field(ge=-30, le=30)] = Field(description="the road slope in percent")
    t_engine: Annotated[Num, Field(ge=-40, le=150)] = Field(description="the engine temperature in degC of the replay scenario")
    t_before: Annotated[Num, Field(ge=0)] = Field(description="the time in s before the shift starts (a multiple of dt)")
    t_after: Pos = Field(description="the time in s after the shift ends (a multiple of dt)")

    @model_validator(mode="after")
    def _cross(self):
        if self.to_gear == self.from_gear:
            raise problem("must differ from from_gear", "give the gear to shift to (1..5), not the current one",
                          got=self.to_gear, key="to_gear")
        return self


class LaunchCondition(SpecModel):
    """[condition] of a launch"""

    gear: Annotated[Int, Field(ge=1, le=5)] = Field(description="the launch gear (1..5)")
    omega_e_start: Pos = Field(description="the engine speed in rad/s before the launch (idle)")
    T_e_after: Num = Field(description="the engine torque in N m demanded after lock-up")
    slope: Annotated[Num, Field(ge=-30, le=30)] = Field(description="the road slope in percent")
    t_engine: Annotated[Num, Field(ge=-40, le=150)] = Field(description="the engine temperature in degC of the replay scenario")
    t_before: Annotated[Num, Field(ge=0)] = Field(description="the time in s at rest before the launch (a multiple of dt)")
    t_after: Pos = Field(description="the time in s after the launch ends (a multiple of dt)")


class Limits(SpecModel):
    """[limits]"""

    jerk_max: Pos = Field(description="the jerk limit |d a_vehicle/dt| in m/s^3")
    T_e_min: Num = Field(description="the smallest engine torque in N m (closed throttle: 0)")
    T_e_rate_max: Pos = Field(description="the engine-torque rate limit in N m/s")
    P_rate_max: Pos = Field(description="the clutch-pressure rate limit in Pa/s")
    omega_e_min_factor: Annotated[Num, Field(gt=0, lt=1)] = Field(
        description="the no-stall bound: omega_e >= factor x idle speed (0 < factor < 1)")
    neutral_min_s: Annotated[Num, Field(ge=0)] = Field(default=0.0, description="the shortest time in neutral in s")
    phase_min_s: Pos = Field(description="the shortest duration of a phase in s")
    phase_max_s: Pos = Field(description="the longest duration of a phase in s")
    total_max_s: Pos = Field(description="the longest total duration of the manoeuvre in s")
    capacity_margin: Annotated[Num, Field(ge=1)] = Field(
        description="the closed clutch's capacity over the torque it carries (>= 1)")
    lock_slip_rate: Annotated[Num, Field(ge=0)] = Field(
        description="the slip deceleration at lock-up in rad/s^2 (>= 0)")

    @model_validator(mode="after")
    def _cross(self):
        if not self.phase_min_s < self.phase_max_s:
            raise problem(f"must be > phase_min_s = {self.phase_min_s}", "give the longest phase duration in s",
                          got=self.phase_max_s, key="phase_max_s")
        if not self.neutral_min_s <= self.phase_max_s:
            raise problem(f"must be <= phase_max_s = {self.phase_max_s}", "give the shortest neutral time in s",
                          got=self.neutral_min_s, key="neutral_min_s")
        return self


class Grid(SpecModel):
    """[grid]"""

    intervals: Annotated[Int, Field(ge=4, le=200)] = Field(description="the shooting intervals per phase (4..200)")
    substeps: Annotated[Int, Field(ge=1, le=20)] = Field(description="the RK4 steps per interval (1..20)")
    smoothing: Annotated[Num, Field(ge=0)] = Field(description="the weight of the squared input rates (>= 0)")


class SolverSection(SpecModel):
    """[solver]"""

    name: Literal["ipopt"] = Field(description='the NLP solver: "ipopt" (bundled with CasADi)')
    hessian: Literal["exact", "limited-memory"] = Field(description='"exact" or "limited-memory"')
    tol: Pos = Field(description="the solver tolerance")
    max_iter: Annotated[Int, Field(ge=1)] = Field(description="the iteration limit")


class Tracking(SpecModel):
    """[tracking]"""

    K_twist: Annotated[Num, Field(ge=0)] = Field(description="the twist-rate gain in N m s/rad (clutch Close, in gear)")
    K_speed_neutral: Annotated[Num, Field(ge=0)] = Field(description="the engine-speed gain in N m s/rad in neutral / Open")
    K_speed_slip: Annotated[Num, Field(ge=0)] = Field(description="the engine-speed gain in N m s/rad in Slip")
    K_speed_slip_i: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the integral gain on the engine-speed error in N m/rad in Slip")
    clutch_adapt_tau: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the time constant in s of the clutch-friction estimate that scales the plan's "
                                 "clutch pressure in Slip (0: the plan's pressure as is)")


def _require_multiple(model, key, dt, what):
    v = getattr(model.condition, key)
    n = v / dt
    if abs(n - round(n)) > 1e-6:
        raise problem(f"must be a multiple of design.dt = {dt} s", f"give {what} as a whole number of samples",
                      got=v, key=("condition", key))


class ShiftSettings(SpecDocument):
    """controllers/settings/shift.toml, validated."""

    design: ShiftDesign = Field(description="the [design] table (name, dt, variant)")
    condition: ShiftCondition = Field(description="the [condition] table")
    limits: Limits = Field(description="the [limits] table")
    grid: Grid = Field(description="the [grid] table")
    solver: SolverSection = Field(description="the [solver] table")
    tracking: Tracking = Field(description="the [tracking] table")

    @model_validator(mode="after")
    def _cross(self):
        _require_multiple(self, "t_before", self.design.dt, "the time before the shift")
        _require_multiple(self, "t_after", self.design.dt, "the time after the shift")
        return self


class LaunchSettings(SpecDocument):
    """controllers/settings/launch.toml, validated."""

    design: DesignSection = Field(description="the [design] table (name, dt)")
    condition: LaunchCondition = Field(description="the [condition] table")
    limits: Limits = Field(description="the [limits] table")
    grid: Grid = Field(description="the [grid] table")
    solver: SolverSection = Field(description="the [solver] table")
    tracking: Tracking = Field(description="the [tracking] table")

    @model_validator(mode="after")
    def _cross(self):
        _require_multiple(self, "t_before", self.design.dt, "the time before the launch")
        _require_multiple(self, "t_after", self.design.dt, "the time after the launch")
        return self


def _settings_path(kind: str, path) -> Path:
    if path is not None:
        p = Path(path)
        if not p.is_file():
            from drivesynth.base.errors import SpecError

            raise SpecError(f"{p}: (file): settings file not found; fix: check the path or use the default "
                            f"controllers/settings/{kind}.toml")
        return p
    root = repo_root()
    if root is None:
        raise InputError(f"settings: cannot locate controllers/settings/{kind}.toml; fix: pass --settings "
                         "or set DRIVESYNTH_ROOT to the repository")
    return root / SETTINGS_REL / f"{kind}.toml"


def load_shift_settings(path=None) -> ShiftSettings:
    """Load and validate shift settings (default controllers/settings/shift.toml); one-line SpecError."""
    p = _settings_path("shift", path)
    return ShiftSettings.from_dict(read_toml(p), source=p)


def load_launch_settings(path=None) -> LaunchSettings:
    """Load and validate launch settings (default controllers/settings/launch.toml); one-line SpecError."""
    p = _settings_path("launch", path)
    return LaunchSettings.from_dict(read_toml(p), source=p)


def settings_with(settings, changes: dict, source: str = "<memory>"):
    """A re-validated copy of ``settings`` with dotted keys replaced, e.g. ``{"condition.speed_kmh": 40.0}``."""
    data = settings.model_dump(mode="json")
    for k, v in changes.items():
        node = data
        parts = k.split(".")
        for q in parts[:-1]:
            node = node[q]
        node[parts[-1]] = v
    return type(settings).from_dict(data, source=source)


# =====================================================================================
# H_m numbers
# =====================================================================================


@dataclass(frozen=True)
class HmNumbers:
    """The parameters of H_m the optimisation uses (plain floats)."""

    J_e: float
    J_c: float            # J_clutch + J_p (eq. 32)
    J_v: float            # eq. 40
    b_e: float
    T_off: float
    B_p: float
    b_v: float
    cap_s: float          # mu_s n_s (2 pi/3)(R_ext^3 - R_int^3) [N m / Pa]
    cap_d: float          # mu_d-constant version (eq. 33)
    band: float
    R: float
    air: float
    roll: float
    v_eps: float
    slope_coef: float     # g M_v R_eff
    P_max: float
    idle: float
    ratio: dict
    k: dict
    b: dict
    fl_w: tuple
    fl_T: tuple

    @property
    def J_1(self):
        return self.J_e + self.J_c

    def friction(self, w):
        return self.b_e * w + self.T_off

    def t_slope(self, slope_pct):
        return self.slope_coef * math.sin(math.atan(slope_pct * 0.01))

    def full_load(self, w):
        return float(np.interp(w, self.fl_w, self.fl_T))


def design_vehicle(veh, settings):
    """The car a plan is designed on: ``veh``, at ``[design] M_v`` when that is set."""
    m = settings.design.M_v
    if m is None or float(m) == float(veh.body.M_v):
        return veh
    return veh.model_copy_with({"body.M_v": float(m)}, label=f"{settings.source}: design.M_v", key_prefix="")


def hm_numbers(veh, rm=None) -> HmNumbers:
    from drivesynth.reduction import reduce

    rm = reduce(veh) if rm is None else rm
    return HmNumbers(
        J_e=rm.J_e, J_c=rm.J_clutch_eq, J_v=rm.J_v_eq, b_e=rm.b_e, T_off=rm.T_offset, B_p=rm.B_p,
        b_v=rm.b_v_eq, cap_s=rm.mu_s * rm.clutch_cap, cap_d=rm.mu_d * rm.clutch_cap, band=rm.stick_band,
        R=rm.R_eff, air=rm.air_coef, roll=rm.T_roll, v_eps=rm.v_eps, slope_coef=rm.g * rm.M_v * rm.R_eff,
        P_max=float(veh.clutch.P_max), idle=float(veh.engine.idle_speed),
        ratio={g: gm.ratio for g, gm in rm.gears.items()}, k={g: gm.k for g, gm in rm.gears.items()},
        b={g: gm.b for g, gm in rm.gears.items()},
        fl_w=tuple(float(v) for v in veh.engine.full_load_speed),
        fl_T=tuple(float(v) for v in veh.engine.full_load_torque))


# =====================================================================================
# Phases and the flow of H_m in each discrete state
# =====================================================================================

#: Longest RK4 step of the initial-guess rollout [s]: |h lambda| = 2.3 on the 9 Hz plate mode of 1st gear
#: while slipping, inside RK4's 2.8 (the shipped plans' intervals are all shorter: one step each).
GUESS_H_MAX = 0.04

MODES = ("close", "neutral", "open", "slip")   # gear+Close, neutral+Close, neutral+Open, gear+Slip


@dataclass
class Phase:
    name: str
    mode: str              # one of MODES
    gear: int              # engaged gear (0 in neutral)
    end: str               # terminal condition: zero_torque | synchronised | free | lock | quasi_static
    sign: float = 1.0      # slip direction (mode "slip")
    min_s: float = 0.0     # shortest duration besides limits.phase_min_s
    released: bool = False  # clutch variant: P_clutch must end within one sample of 0 (the clutch opens next)


def _layout(has_clutch):
    if has_clutch:
        return {"alpha_t": 0, "omega_e": 1, "omega_c": 2, "omega_v": 3, "T_e": 4, "P": 5}, 6, 2
    return {"alpha_t": 0, "omega_e": 1, "omega_v": 2, "T_e": 3}, 4, 1


def _sat(v):
    import casadi as ca

    return ca.fmin(ca.fmax(v, -1.0), 1.0)


def _full_load_expr(hm: HmNumbers, w):
    """T_max(omega_e): the spec's full-load curve, linear between its points, constant beyond (as np.interp)."""
    import casadi as ca

    ws, Ts = hm.fl_w, hm.fl_T
    expr = Ts[0]
    prev = 0.0
    for i in range(len(ws)):
        s = (Ts[i + 1] - Ts[i]) / (ws[i + 1] - ws[i]) if i + 1 < len(ws) else 0.0
        expr = expr + (s - prev) * ca.fmax(w - ws[i], 0.0)
        prev = s
    return expr


def _flow_function(hm: HmNumbers, ph: Phase, has_clutch: bool):
    """f(x, u, T_slope) -> (dx, a_vehicle, jerk, T_clutch_locked, d slip/dt, T_sma) for H_m in one discrete state.

    Equations of drivesynth.models.reduced.hybrid (eqs. 29-39 as implemented), with
    omega_v >= 0 assumed only in |omega_v| (the drag) and the rolling torque's sat.
    """
    import casadi as ca

    idx, nx, nu = _layout(has_clutch)
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    tsl = ca.SX.sym("tsl")
    a = x[idx["alpha_t"]]
    we = x[idx["omega_e"]]
    wv = x[idx["omega_v"]]
    te = x[idx["T_e"]]
    if has_clutch:
        wc = x[idx["omega_c"]]
        P = x[idx["P"]]
    else:
        wc = we
        P = hm.P_max
    if ph.mode in ("close", "neutral"):
        wc = we                                     # Close: one speed (the plate state follows the engine)
    F = hm.b_e * we + hm.T_off
    load = tsl + hm.air * wv * ca.fabs(wv) + hm.roll * _sat(wv / hm.v_eps)
    zero = 0.0 * we
    if ph.mode in ("close", "slip"):
        r, k, b = hm.ratio[ph.gear], hm.k[ph.gear], hm.b[ph.gear]
        dat = wc / r - wv
        tsma = k * a + b * dat
        tload = tsma / r
    else:
        dat = zero
        tsma = zero
        tload = zero
    if ph.mode in ("close", "neutral"):
        acc = (te - F - hm.B_p * we - tload) / hm.J_1
        dwe = acc
        dwc = acc
        tcl = ((te - F) * hm.J_c + (tload + hm.B_p * we) * hm.J_e) / hm.J_1
    elif ph.mode == "slip":
        tc = ph.sign * hm.cap_d * P
        dwe = (te - F - tc) / hm.J_e
        dwc = (tc - tload - hm.B_p * wc) / hm.J_c
        tcl = ((te - F) * hm.J_c + (tload + hm.B_p * wc) * hm.J_e) / hm.J_1
    else:  # open
        dwe = (te - F) / hm.J_e
        dwc = -hm.B_p * wc / hm.J_c
        tcl = zero
    dwv = (tsma - hm.b_v * wv - load) / hm.J_v
    dx = [None] * nx
    dx[idx["alpha_t"]] = dat
    dx[idx["omega_e"]] = dwe
    dx[idx["omega_v"]] = dwv
    dx[idx["T_e"]] = u[0]
    if has_clutch:
        dx[idx["omega_c"]] = dwc
        dx[idx["P"]] = u[1]
    dx = ca.vertcat(*dx)
    jerk = hm.R * ca.jtimes(dwv, x, dx)
    return ca.Function(f"flow_{ph.name}", [x, u, tsl], [dx, hm.R * dwv, jerk, tcl, dwe - dwc, tsma])


def _rk4_function(f, nx, nu, M):
    """(x, u, T_slope, h) -> (x(h), x(h/2)): M RK4 steps over h, and the state at mid-interval
    (after M/2 steps for even M, else one extra RK4 step of h/2 from x) for the mid-interval path constraints."""
    import casadi as ca

    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", nu)
    tsl = ca.SX.sym("tsl")
    h = ca.SX.sym("h")

    def step(xx, hh):
        k1 = f(xx, u, tsl)[0]
        k2 = f(xx + 0.5 * hh * k1, u, tsl)[0]
        k3 = f(xx + 0.5 * hh * k2, u, tsl)[0]
        k4 = f(xx + hh * k3, u, tsl)[0]
        return xx + hh / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    hh = h / M
    xx = x
    xm = step(x, 0.5 * h) if M % 2 else None
    for q in range(M):
        xx = step(xx, hh)
        if xm is None and q + 1 == M // 2:
            xm = xx
    return ca.Function("rk4", [x, u, tsl, h], [xx, xm])


def _phases_shift(settings: ShiftSettings, hm: HmNumbers):
    c, lim = settings.condition, settings.limits
    up = hm.ratio[c.to_gear] < hm.ratio[c.from_gear]
    if settings.design.variant == "no_clutch":
        return [Phase("torque_down", "close", c.from_gear, "zero_torque"),
                Phase("synchronise", "neutral", 0, "synchronised", min_s=lim.neutral_min_s),
                Phase("torque_up", "close", c.to_gear, "quasi_static")], False
    return [Phase("torque_down", "close", c.from_gear, "zero_torque", released=True),
            Phase("neutral", "open", 0, "free", min_s=lim.neutral_min_s),
            Phase("couple", "slip", c.to_gear, "lock", sign=1.0 if up else -1.0),
            Phase("torque_up", "close", c.to_gear, "quasi_static")], True


def _phases_launch(settings: LaunchSettings):
    g = settings.condition.gear
    return [Phase("slip", "slip", g, "lock", sign=1.0), Phase("torque_up", "close", g, "quasi_static")], True


# =====================================================================================
# The multi-phase problem
# =====================================================================================


class MultiPhaseProblem:
    """The Opti multiple-shooting NLP over a fixed phase sequence, built once and solved many times.

    Parameters (one vector p): the initial state x0 (physical units), T_slope [N m],
    T_e_after [N m], per-phase lower / upper duration bounds, the total-time bound.
    Decision variables per phase: T_i, X_i (scaled states at the N+1 nodes),
    U_i (scaled input rates on the N intervals).
    """

    def __init__(self, hm: HmNumbers, phases, has_clutch, limits: Limits, grid: Grid, solver: SolverSection, dt):
        import casadi as ca

        self.hm, self.phases, self.has_clutch = hm, phases, has_clutch
        self.lim, self.grid, self.solver_cfg, self.dt = limits, grid, solver, float(dt)
        self.idx, self.nx, self.nu = _layout(has_clutch)
        self.N = int(grid.intervals)
        nph = len(phases)
        idx = self.idx
        sx = np.zeros(self.nx)
        sx[idx["alpha_t"]] = 0.01
        sx[idx["omega_e"]] = 100.0
        sx[idx["omega_v"]] = 10.0
        sx[idx["T_e"]] = 100.0
        su = np.array([limits.T_e_rate_max] + ([limits.P_rate_max] if has_clutch else []))
        if has_clutch:
            sx[idx["omega_c"]] = 100.0
            sx[idx["P"]] = hm.P_max
        self.sx, self.su = sx, su
        self.np_ = self.nx + 2 + 2 * nph + 1
        self.flows = [_flow_function(hm, ph, has_clutch) for ph in phases]
        wsym = ca.SX.sym("w")
        t_max = ca.Function("T_max", [wsym], [_full_load_expr(hm, wsym)])
        rk = [_rk4_function(f, self.nx, self.nu, grid.substeps) for f in self.flows]

        opti = ca.Opti()
        self.opti = opti
        p = opti.parameter(self.np_)
        self.p = p
        x0 = p[0:self.nx]
        tsl = p[self.nx]
        t_after = p[self.nx + 1]
        t_lo = p[self.nx + 2: self.nx + 2 + nph]
        t_hi = p[self.nx + 2 + nph: self.nx + 2 + 2 * nph]
        total_hi = p[self.nx + 2 + 2 * nph]
        Sx = ca.DM(sx)
        w_min = limits.omega_e_min_factor * hm.idle
        self.T, self.X, self.U = [], [], []
        self.offsets = []         # (offset, size) of T_i, X_i, U_i in opti.x
        off = 0
        cost = 0
        prev_end = None
        N = self.N
        for i, ph in enumerate(phases):
            T = opti.variable()
            X = opti.variable(self.nx, N + 1)
            U = opti.variable(self.nu, N)
            self.offsets.append((off, off + 1, off + 1 + self.nx * (N + 1), off + 1 + self.nx * (N + 1) + self.nu * N))
            off = self.offsets[-1][3]
            self.T.append(T)
            self.X.append(X)
            self.U.append(U)
            Xp = ca.diag(Sx) @ X
            h = T / N
            f, F = self.flows[i], rk[i]
            opti.subject_to(opti.bounded(t_lo[i], T, t_hi[i]))
            # start of the phase: the initial state, or the previous phase's end through H_m's reset
            if prev_end is None:
                start = x0
            else:
                start = self._reset(phases[i - 1], ph, prev_end)
            opti.subject_to((Xp[:, 0] - start) / Sx == 0)
            # the jerk bound, widened by what the ECU's 10 ms hold of T_e and P_clutch adds: the held value
            # is the plan's at mid-sample, off the plan by at most |rate| dt / 2, and H_m's jerk depends
            # on T_e (Close, through the engine acceleration) and on P_clutch (Slip, through the plate's)
            # linearly with the constant sensitivities c_T, c_P:  |jerk| + (c_T|dT_e| + c_P|dP|) dt/2 <= J
            c_t, c_p = self._jerk_sensitivity(f)

            def jerk_constraints(xx, uu, ph=ph, c_t=c_t, c_p=c_p):
                jk = f(xx, uu, tsl)[2]
                m1 = 0.5 * self.dt * c_t * uu[0]
                m2 = 0.5 * self.dt * c_p * uu[1] if has_clutch else 0.0
                combos = [m1 + m2, m1 - m2] if (c_t > 0 and c_p > 0) else [m1 + m2]
                for m in combos:
                    opti.subject_to(opti.bounded(-1, (jk + m) / limits.jerk_max, 1))
                    if c_t > 0 or c_p > 0:
                        opti.subject_to(opti.bounded(-1, (jk - m) / limits.jerk_max, 1))

            # dynamics (multiple shooting); the jerk also at mid-interval (the plate / shuffle modes can
            # peak between nodes)
            for j in range(N):
                uj = ca.diag(ca.DM(su)) @ U[:, j]
                xn, xm = F(Xp[:, j], uj, tsl, h)
                opti.subject_to((xn - Xp[:, j + 1]) / Sx == 0)
                if ph.mode in ("close", "slip"):
                    jerk_constraints(xm, uj)
            opti.subject_to(opti.bounded(-1, ca.vec(U[0, :]), 1))
            if has_clutch:
                if ph.mode == "open":
                    opti.subject_to(ca.vec(U[1, :]) == 0)
                else:
                    opti.subject_to(opti.bounded(-1, ca.vec(U[1, :]), 1))
            # path constraints at the nodes
            for j in range(N + 1):
                xj = Xp[:, j]
                uj = ca.diag(ca.DM(su)) @ U[:, min(j, N - 1)]
                _, acc, jerk, tcl, dslip, _ = f(xj, uj, tsl)
                te = xj[idx["T_e"]]
                we = xj[idx["omega_e"]]
                opti.subject_to(te / 100.0 >= limits.T_e_min / 100.0)
                opti.subject_to((t_max(we) - te) / 100.0 >= 0)
                opti.subject_to(we / 100.0 >= w_min / 100.0)
                if ph.mode in ("close", "slip"):
                    jerk_constraints(xj, uj)
                if has_clutch:
                    P = xj[idx["P"]]
                    # P >= 0 is not imposed where P is pinned at 0 by the equalities (Open, the first
                    # node after it, the initial node): an active bound on a fixed value breaks the
                    # constraint qualification the interior-point method relies on
                    pinned = ph.mode == "open" or (j == 0 and (i == 0 or phases[i - 1].mode == "open"))
                    if not pinned:
                        opti.subject_to(opti.bounded(0, P / hm.P_max, 1))
                    if ph.mode in ("close", "neutral"):
                        cap = hm.cap_s * P * (1.0 + hm.band) / limits.capacity_margin
                        opti.subject_to((cap - tcl) / 100.0 >= 0)
                        opti.subject_to((cap + tcl) / 100.0 >= 0)
                    if ph.mode == "slip" and j > 0:
                        opti.subject_to(ph.sign * (we - xj[idx["omega_c"]]) / 100.0 >= 0)
            # end of the phase
            xe = Xp[:, N]
            dxe, _, _, tcle, dslipe, _ = f(xe, ca.DM.zeros(self.nu), tsl)
            # the phases ending in a commanded event (neutral, engagement) also end in a state that
            # T_e held constant keeps (d² alpha_t/dt² = 0, or the engine accelerating with the new gear's
            # speed): the plan waits there for the next ECU sample, where the event is commanded
            if ph.end == "zero_torque":
                r = hm.ratio[ph.gear]
                opti.subject_to(xe[idx["alpha_t"]] / 0.01 == 0)
                opti.subject_to(dxe[idx["alpha_t"]] == 0)
                opti.subject_to((dxe[idx["omega_e"]] / r - dxe[idx["omega_v"]]) == 0)
                if ph.released:
                    opti.subject_to(xe[idx["P"]] / hm.P_max <= limits.P_rate_max * self.dt / hm.P_max)
            elif ph.end == "synchronised":
                r1 = hm.ratio[phases[i + 1].gear]
                opti.subject_to((xe[idx["omega_e"]] - r1 * xe[idx["omega_v"]]) / 100.0 == 0)
                opti.subject_to((dxe[idx["omega_e"]] - r1 * dxe[idx["omega_v"]]) / 100.0 == 0)
            elif ph.end == "free":
                opti.subject_to(dxe[idx["omega_e"]] / 100.0 == 0)
            elif ph.end == "lock":
                opti.subject_to((xe[idx["omega_e"]] - xe[idx["omega_c"]]) / 100.0 == 0)
                opti.subject_to(ph.sign * dslipe / 100.0 <= -limits.lock_slip_rate / 100.0)
                cap = hm.cap_s * xe[idx["P"]] * (1.0 + hm.band) / limits.capacity_margin
                opti.subject_to((cap - tcle) / 100.0 >= 0)
                opti.subject_to((cap + tcle) / 100.0 >= 0)
            elif ph.end == "quasi_static":
                r = hm.ratio[ph.gear]
                opti.subject_to((xe[idx["T_e"]] - t_after) / 100.0 == 0)
                opti.subject_to(dxe[idx["alpha_t"]] == 0)
                # d² alpha_t / dt² = d omega_e/dt / r - d omega_v/dt = 0 (T_e constant from here on)
                opti.subject_to((dxe[idx["omega_e"]] / r - dxe[idx["omega_v"]]) == 0)
            cost = cost + T + grid.smoothing * h * ca.sumsqr(U)
            prev_end = xe
        opti.subject_to(sum(self.T) <= total_hi)
        opti.minimize(cost)
        self.n_var = off
        self._solvers = {}

    def _jerk_sensitivity(self, f):
        """(|d jerk / d T_e|, |d jerk / d P_clutch|) of a flow (constant: H_m is linear in both)."""
        idx = self.idx
        x = np.zeros(self.nx)
        x[idx["omega_e"]], x[idx["omega_v"]], x[idx["T_e"]] = 150.0, 20.0, 50.0
        if self.has_clutch:
            x[idx["omega_c"]], x[idx["P"]] = 120.0, 5e4
        u = np.zeros(self.nu)
        j0 = float(f(x, u, 0.0)[2])
        out = []
        for key, dv in (("T_e", 1.0), ("P", 1000.0)):
            if key not in idx:
                out.append(0.0)
                continue
            x1 = x.copy()
            x1[idx[key]] += dv
            out.append(abs(float(f(x1, u, 0.0)[2]) - j0) / dv)
        return out[0], out[1]

    # -- resets between phases (H_m's transitions) ----------------------------------------
    def _reset(self, prev: Phase, nxt: Phase, xe):
        import casadi as ca

        idx, hm = self.idx, self.hm
        x = [xe[i] for i in range(self.nx)]
        if prev.gear != 0 and nxt.gear == 0:
            x[idx["alpha_t"]] = 0.0 * x[0]                  # leaving a gear releases alpha_t (it is 0 here)
            if self.has_clutch and nxt.mode == "open":
                x[idx["P"]] = 0.0 * x[0]                    # the clutch opens
        if prev.gear == 0 and nxt.gear != 0:
            r = hm.ratio[nxt.gear]
            closed = prev.mode == "neutral"
            j_in = hm.J_1 if closed else hm.J_c
            ic = idx["omega_e"] if (closed or not self.has_clutch) else idx["omega_c"]
            mis = x[ic] - r * x[idx["omega_v"]]
            imp = mis / (1.0 / j_in + r * r / hm.J_v)        # ideal synchroniser (deviation 21)
            x[ic] = x[ic] - imp / j_in
            if closed and self.has_clutch:
                x[idx["omega_c"]] = x[ic]
                x[idx["omega_e"]] = x[ic]
            x[idx["omega_v"]] = x[idx["omega_v"]] + r * imp / hm.J_v
        if self.has_clutch and prev.mode == "slip" and nxt.mode == "close":
            x[idx["omega_c"]] = x[idx["omega_e"]]
        return ca.vertcat(*x)

    # -- solver ------------------------------------------------------------------------------
    WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
                    "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
                    "ipopt.warm_start_slack_bound_push": 1e-6}

    def _options(self, warm):
        cfg = self.solver_cfg
        o = {"expand": True, "print_time": False, "error_on_fail": False,
             "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": cfg.tol,
             "ipopt.max_iter": cfg.max_iter, "ipopt.hessian_approximation": cfg.hessian}
        if warm:
            o.update(self.WARM_OPTIONS)
        return o

    def solver(self, kind="cold"):
        """The solver Function (p, x_guess, lam_g_guess) -> (x, lam_g, f) (``Opti.to_function``), built on
        first use.  "cold": ipopt's defaults; "warm": the previous primal-dual solution is the starting
        point (warm_start_init_point, mu_init 1e-3: measured 29 -> 14 iterations on a +5 km/h re-solve)."""
        if kind not in self._solvers:
            self.opti.solver(self.solver_cfg.name, self._options(kind == "warm"))
            self._solvers[kind] = self.opti.to_function(
                f"trajopt_{kind}", [self.p, self.opti.x, self.opti.lam_g], [self.opti.x, self.opti.lam_g, self.opti.f])
        return self._solvers[kind]

    def run(self, p, x_guess, lam_guess=None, kind="cold"):
        fn = self.solver(kind)
        lam = 0.0 if lam_guess is None else lam_guess
        t0 = time.perf_counter()
        xs, lam_g, fval = fn(p, x_guess, lam)
        wall = time.perf_counter() - t0
        st = fn.stats()
        status = str(st.get("return_status", "unknown"))
        return np.asarray(xs).ravel(), np.asarray(lam_g).ravel(), float(fval), {
            "status": status, "success": bool(st.get("success", False)),
            "iterations": int(st.get("iter_count", -1)), "wall_s": wall}

    # -- packing -----------------------------------------------------------------------------
    def pack(self, T, X, U):
        """The opti.x vector from per-phase durations, physical states (nx, N+1), physical rates (nu, N)."""
        v = np.zeros(self.n_var)
        for i, (o0, o1, o2, o3) in enumerate(self.offsets):
            v[o0] = T[i]
            v[o1:o2] = (np.asarray(X[i]) / self.sx[:, None]).ravel(order="F")
            v[o2:o3] = (np.asarray(U[i]) / self.su[:, None]).ravel(order="F")
        return v

    def unpack(self, v):
        T, X, U = [], [], []
        N = self.N
        for (o0, o1, o2, o3) in self.offsets:
            T.append(float(v[o0]))
            X.append(v[o1:o2].reshape((self.nx, N + 1), order="F") * self.sx[:, None])
            U.append(v[o2:o3].reshape((self.nu, N), order="F") * self.su[:, None])
        return T, X, U

    def params(self, x0, t_slope, t_after, t_lo, t_hi, total_hi):
        return np.concatenate([np.asarray(x0, float), [t_slope, t_after], t_lo, t_hi, [total_hi]])

    # -- an independent look at a solution -----------------------------------------------------
    def evaluate(self, T, X, U, t_slope):
        """Per-node signals and the constraint residuals of a solution, from the flow functions
        (each shooting interval re-integrated with 8x finer RK4 steps than the NLP's)."""
        hm, lim, idx = self.hm, self.lim, self.idx
        out = {"defect_max": 0.0, "jerk_max": 0.0, "T_e_over_max": -np.inf, "T_e_under_min": -np.inf,
               "omega_e_min": np.inf, "phases": []}
        fine = {}
        for i, ph in enumerate(self.phases):
            f = self.flows[i]
            if i not in fine:
                fine[i] = _rk4_function(f, self.nx, self.nu, 8 * self.grid.substeps)
            h = T[i] / self.N
            jerks, accs, tcls, tsmas = [], [], [], []
            for j in range(self.N + 1):
                uj = U[i][:, min(j, self.N - 1)]
                dx, acc, jerk, tcl, dslip, tsma = (np.asarray(v).ravel() for v in f(X[i][:, j], uj, t_slope))
                jerks.append(float(jerk[0]))
                accs.append(float(acc[0]))
                tcls.append(float(tcl[0]))
                tsmas.append(float(tsma[0]))
                te, we = X[i][idx["T_e"], j], X[i][idx["omega_e"], j]
                out["T_e_over_max"] = max(out["T_e_over_max"], te - hm.full_load(we))
                out["T_e_under_min"] = max(out["T_e_under_min"], lim.T_e_min - te)
                out["omega_e_min"] = min(out["omega_e_min"], we)
                if j < self.N:
                    xn = np.asarray(fine[i](X[i][:, j], U[i][:, j], t_slope, h)[0]).ravel()
                    d = np.max(np.abs(xn - X[i][:, j + 1]) / self.sx)
                    out["defect_max"] = max(out["defect_max"], float(d))
            if ph.mode in ("close", "slip"):
                out["jerk_max"] = max(out["jerk_max"], float(np.max(np.abs(jerks))))
            out["phases"].append({"a_vehicle": accs, "jerk": jerks, "T_clutch_locked": tcls, "T_sma": tsmas})
        return out


# =====================================================================================
# Initial states and guesses
# =====================================================================================


def quasi_static_state(hm: HmNumbers, gear, omega_v, T_e, t_slope):
    """(alpha_t, omega_e) of the closed driveline moving as one body under T_e (H_m's initial state)."""
    r = hm.ratio[gear]
    we = r * omega_v
    tres = hm.air * omega_v * abs(omega_v) + hm.roll * max(-1.0, min(1.0, omega_v / hm.v_eps))
    t_v = -hm.b_v * omega_v - t_slope - tres
    t_c = T_e - hm.friction(we) - hm.B_p * we
    a_v = (r * t_c + t_v) / (hm.J_1 * r * r + hm.J_v)
    tsma = hm.J_v * a_v - t_v
    return tsma / hm.k[gear], we


def _hold(hm, ph: Phase, has_clutch, x0, t_slope, duration, dt):
    """Integrate H_m's flow in one discrete state with T_e (and P) held, from x0 over ``duration``.

    Returns (times, states) at the ECU samples: the reference trajectory of the hold before the manoeuvre.
    """
    idx, nx, nu = _layout(has_clutch)
    f = _flow_function(hm, ph, has_clutch)
    F = _rk4_function(f, nx, nu, 10)
    n = int(round(duration / dt))
    xs = [np.asarray(x0, float)]
    for _ in range(n):
        xs.append(np.asarray(F(xs[-1], np.zeros(nu), t_slope, dt)[0]).ravel())
    return np.arange(n + 1) * dt, np.array(xs).T


def _DMList(x):
    import casadi as ca

    return ca.DM(np.asarray(x, float))


def _lin(a, b, n):
    return np.linspace(a, b, n)


# =====================================================================================
# The shift / launch optimisers (build once, solve many)
# =====================================================================================


@dataclass
class Solution:
    T: list
    X: list
    U: list
    x_vec: np.ndarray
    lam_g: np.ndarray
    stats: list = field(default_factory=list)      # the solver's status, iterations, wall time
    x0: np.ndarray | None = None
    t_slope: float = 0.0
    t_after: float = 0.0
    check: dict = field(default_factory=dict)

    @property
    def wall_s(self):
        return float(sum(s["wall_s"] for s in self.stats))


class _Optimizer:
    """Common machinery of ShiftOptimizer / LaunchOptimizer."""

    kind = ""

    def __init__(self, veh, settings, rm=None):
        self.veh = veh                      # the spec vehicle (its hash goes into the gain file)
        self.settings = settings
        dv = design_vehicle(veh, settings)
        # at another design mass H_m is reduced for that car (a given rm, reduced for veh, does not apply)
        self.hm = hm_numbers(dv, rm if dv is veh else None)
        self.dt = float(settings.design.dt)
        self.phases, self.has_clutch = self._phases()
        self.idx, self.nx, self.nu = _layout(self.has_clutch)
        self._problem = None
        self.build_s = float("nan")
        self.last: Solution | None = None

    @property
    def problem(self) -> MultiPhaseProblem:
        """The NLP and its cold solver, built on first use (after the request passed :meth:`precheck`)."""
        if self._problem is None:
            t0 = time.perf_counter()
            s = self.settings
            self._problem = MultiPhaseProblem(self.hm, self.phases, self.has_clutch, s.limits, s.grid,
                                              s.solver, self.dt)
            self._problem.solver("cold")
            self.build_s = time.perf_counter() - t0
        return self._problem

    # subclasses: _phases(), initial_state(cond), guess(cond, x0), precheck(cond, x0)

    def _bounds_free(self):
        """Duration bounds: per phase [max(phase_min_s, the phase's own minimum), phase_max_s]; the total
        is kept within total_max_s less one sample per wait (so the sample-aligned plan fits too)."""
        lim = self.settings.limits
        lo = [max(lim.phase_min_s, ph.min_s) for ph in self.phases]
        hi = [lim.phase_max_s] * len(self.phases)
        n_wait = sum(1 for ph in self.phases if ph.end in WAIT_ENDS)
        return lo, hi, lim.total_max_s - n_wait * self.dt

    def solve(self, condition=None, *, warm: bool | None = None) -> Solution:
        """Solve for ``condition`` (a [condition] table, a dict of changed keys, default the settings'),
        warm-started from the previous solution when there is one (``warm=None``) or as asked."""
        cond = self.settings.condition if condition is None else condition
        if isinstance(cond, dict):          # changed keys of the settings' [condition]
            from drivesynth.spec.common import validate_model

            data = self.settings.condition.model_dump(mode="json")
            data.update(cond)
            cond = validate_model(type(self.settings.condition), data, "condition")
        x0, t_slope = self.initial_state(cond)
        self.precheck(cond, x0, t_slope)
        use_warm = (self.last is not None) if warm is None else bool(warm)
        if use_warm and self.last is None:
            raise InputError("warm: no previous solution to start from; fix: solve once cold first")
        pb = self.problem
        lo, hi, tot = self._bounds_free()
        p1 = pb.params(x0, t_slope, cond.T_e_after, lo, hi, tot)
        if use_warm:
            xs, lam, _, st = pb.run(p1, self.last.x_vec, self.last.lam_g, "warm")
        else:
            xs, lam, _, st = pb.run(p1, pb.pack(*self.guess(cond, x0, t_slope)), None, "cold")
        self._fail_if_bad(st, xs, cond, t_slope)
        T, X, U = pb.unpack(xs)
        sol = Solution(T=T, X=X, U=U, x_vec=xs, lam_g=lam, stats=[st], x0=np.asarray(x0),
                       t_slope=t_slope, t_after=cond.T_e_after)
        sol.check = pb.evaluate(T, X, U, t_slope)
        self.last = sol
        return sol

    def _rollout(self, x0, t_slope, profiles):
        """A dynamically consistent initial guess: simulate H_m's flows phase by phase (with the resets
        between phases) under simple input profiles.

        profiles: per phase (duration or None, T_e target(tau), P target(tau)); duration None ends the
        phase at lock-up (slip speed through zero), searched on a fine grid.
        """
        pb = self.problem
        idx, N, nx, nu = pb.idx, pb.N, pb.nx, pb.nu
        lim = self.settings.limits
        T, X, U = [], [], []
        x = np.asarray(x0, float).copy()
        rk = {}
        for i, (ph, (dur, te_f, p_f)) in enumerate(zip(self.phases, profiles)):
            if i > 0:
                x = np.asarray(pb._reset(self.phases[i - 1], ph, _DMList(x))).ravel()
            if i not in rk:
                rk[i] = _rk4_function(pb.flows[i], nx, nu, 1)
            F = rk[i]

            def rates(tau, h):
                u = np.zeros(nu)
                u[0] = (te_f(tau + h) - te_f(tau)) / h
                if self.has_clutch:
                    u[1] = (p_f(tau + h) - p_f(tau)) / h
                return u

            if dur is None:      # find lock-up on a fine grid
                h = self.dt / 4.0
                xx, tau, dur = x.copy(), 0.0, lim.phase_max_s
                s0 = ph.sign
                while tau < lim.phase_max_s:
                    xx = np.asarray(F(xx, rates(tau, h), t_slope, h)[0]).ravel()
                    tau += h
                    if s0 * (xx[idx["omega_e"]] - xx[idx["omega_c"]]) <= 0.0:
                        dur = tau
                        break
            dur = min(max(dur, lim.phase_min_s, ph.min_s), lim.phase_max_s)
            h = dur / N
            # RK4 substeps of at most GUESS_H_MAX: one step over a long phase's interval (a hill start rolls
            # back first and slips for 1.8 s: 60 ms intervals) is unstable on the 9 Hz plate mode of 1st gear
            # and filled the guess with NaN
            m = max(1, math.ceil(h / GUESS_H_MAX - 1e-9))
            if (i, m) not in rk:
                rk[(i, m)] = _rk4_function(pb.flows[i], nx, nu, m)
            Fm = rk[(i, m)]
            xs = [x.copy()]
            us = []
            for j in range(N):
                u = rates(j * h, h)
                if ph.mode == "open" and self.has_clutch:
                    u[1] = 0.0
                us.append(u)
                xs.append(np.asarray(Fm(xs[-1], u, t_slope, h)[0]).ravel())
            X.append(np.array(xs).T)
            U.append(np.array(us).T)
            T.append(dur)
            x = xs[-1]
        return T, X, U

    def _fail_if_bad(self, st, xs, cond, t_slope):
        if st["success"]:
            return
        lim = self.settings.limits
        raise InputError(
            f"limits: the {self.kind} cannot be planned within the limits (ipopt: {st['status']} after "
            f"{st['iterations']} iterations; jerk_max = {lim.jerk_max} m/s^3, T_e_rate_max = {lim.T_e_rate_max} N m/s, "
            f"phase_max_s = {lim.phase_max_s} s, total_max_s = {lim.total_max_s} s); fix: raise jerk_max, "
            f"the rate limits or phase_max_s / total_max_s, or change the [condition]")


class ShiftOptimizer(_Optimizer):
    """The gear shift of Sec. 1.3 on H_m (``settings.design.variant``: "no_clutch" or "clutch")."""

    kind = "shift"

    def _phases(self):
        return _phases_shift(self.settings, self.hm)

    def initial_state(self, cond):
        """H_m's state when the shift starts: quasi-static at speed_kmh with T_e_before, then t_before of
        steady driving integrated on H_m's closed-gear flow."""
        hm = self.hm
        t_slope = hm.t_slope(cond.slope)
        wv = cond.speed_kmh / 3.6 / hm.R
        a, we = quasi_static_state(hm, cond.from_gear, wv, cond.T_e_before, t_slope)
        idx, nx, _ = _layout(self.has_clutch)
        x = np.zeros(nx)
        x[idx["alpha_t"]], x[idx["omega_e"]], x[idx["omega_v"]], x[idx["T_e"]] = a, we, wv, cond.T_e_before
        if self.has_clutch:
            x[idx["omega_c"]] = we
            x[idx["P"]] = hm.P_max
        self.hold = _hold(hm, self.phases[0], self.has_clutch, x, t_slope, cond.t_before, self.dt)
        return self.hold[1][:, -1].copy(), t_slope

    def precheck(self, cond, x0, t_slope):
        hm, lim = self.hm, self.settings.limits
        idx = self.idx
        for g in (cond.from_gear, cond.to_gear):
            w = hm.ratio[g] * x0[idx["omega_v"]]
            if w < lim.omega_e_min_factor * hm.idle or w > hm.fl_w[-1]:
                raise InputError(
                    f"condition.speed_kmh: {cond.speed_kmh} km/h puts the engine at {w:.4g} rad/s in gear {g}, "
                    f"outside {lim.omega_e_min_factor * hm.idle:.4g} ... {hm.fl_w[-1]:.4g} rad/s; "
                    "fix: choose a speed at which both gears keep the engine in its range")
        for key in ("T_e_before", "T_e_after"):
            v = getattr(cond, key)
            w = hm.ratio[cond.from_gear if key == "T_e_before" else cond.to_gear] * x0[idx["omega_v"]]
            if not lim.T_e_min <= v <= hm.full_load(w):
                raise InputError(f"condition.{key}: {v} N m is outside the engine's range "
                                 f"{lim.T_e_min} ... {hm.full_load(w):.4g} N m at {w:.4g} rad/s; fix: give a torque in that range")
        self._time_bounds(cond, x0, t_slope)

    def _time_bounds(self, cond, x0, t_slope):
        """Necessary conditions on the limits, checked before the NLP so that an impossible request fails
        at once with the limit that makes it impossible: with |jerk| <= J the acceleration needs
        |Δa| / J to go from its start value to the zero-torque value and from there to the quasi-static
        value after the shift; with |dT_e/dt| <= rate likewise for the torque; in neutral (no clutch)
        the engine speed needs |Δω| / (largest engine acceleration or deceleration)."""
        hm, lim = self.hm, self.settings.limits
        idx = self.idx
        wv = x0[idx["omega_v"]]
        r0, r1 = hm.ratio[cond.from_gear], hm.ratio[cond.to_gear]
        load = t_slope + hm.air * wv * wv + hm.roll
        f0 = _flow_function(hm, self.phases[0], self.has_clutch)
        a0 = float(np.asarray(f0(x0, np.zeros(self.nu), t_slope)[1]).ravel()[0])
        a_zero = hm.R * (-hm.b_v * wv - load) / hm.J_v
        a1, _ = quasi_static_state(hm, cond.to_gear, wv, cond.T_e_after, t_slope)
        a_end = hm.R * (hm.k[cond.to_gear] * a1 - hm.b_v * wv - load) / hm.J_v
        t_zero = hm.friction(r0 * wv) + hm.B_p * r0 * wv + hm.J_1 * r0 * (a_zero / hm.R)
        t_jerk = (abs(a0 - a_zero) + abs(a_end - a_zero)) / lim.jerk_max
        t_rate = (abs(cond.T_e_before - t_zero) + abs(cond.T_e_after - t_zero)) / lim.T_e_rate_max
        w0, w1 = r0 * wv, r1 * wv
        t_sync = 0.0
        if self.settings.design.variant == "no_clutch":
            if w1 < w0:
                rate = (hm.friction(w0) + hm.B_p * w0 - lim.T_e_min) / hm.J_1
            else:
                rate = (max(hm.fl_T) - hm.friction(w0) - hm.B_p * w0) / hm.J_1
            t_sync = abs(w0 - w1) / max(rate, 1e-9)
        t_sync = max(t_sync, lim.neutral_min_s)
        n_ph = len(self.phases)
        t_min_phases = (n_ph - 1) * lim.phase_min_s + t_sync
        need = max(t_jerk, t_rate) + t_sync
        if t_jerk + t_sync > lim.total_max_s:
            j_need = (abs(a0 - a_zero) + abs(a_end - a_zero)) / max(lim.total_max_s - t_sync, 1e-9)
            raise InputError(
                f"limits.jerk_max: {lim.jerk_max} m/s^3 is too small for this shift: the acceleration must go "
                f"{a0:.3g} -> {a_zero:.3g} -> {a_end:.3g} m/s^2, at least {t_jerk + t_sync:.3g} s with neutral, more than "
                f"limits.total_max_s = {lim.total_max_s} s; fix: raise jerk_max to more than {j_need:.3g} m/s^3 "
                f"or total_max_s above {t_jerk + t_sync:.3g} s")
        if t_rate + t_sync > lim.total_max_s:
            raise InputError(
                f"limits.T_e_rate_max: {lim.T_e_rate_max} N m/s is too small for this shift: T_e must go "
                f"{cond.T_e_before:.4g} -> {t_zero:.4g} -> {cond.T_e_after:.4g} N m, at least {t_rate + t_sync:.3g} s "
                f"with neutral, more than limits.total_max_s = {lim.total_max_s} s; fix: raise T_e_rate_max or total_max_s")
        if t_sync > lim.phase_max_s:
            raise InputError(
                f"limits.phase_max_s: {lim.phase_max_s} s is too short to synchronise the engine in neutral "
                f"({w0:.4g} -> {w1:.4g} rad/s takes at least {t_sync:.3g} s within the engine-torque bounds); "
                "fix: raise phase_max_s or use variant = \"clutch\"")
        if max(need, t_min_phases) > lim.total_max_s:
            raise InputError(
                f"limits.total_max_s: {lim.total_max_s} s is too short for this shift (at least {need:.3g} s); "
                "fix: raise total_max_s or the jerk / torque-rate limits")

    def guess(self, cond, x0, t_slope):
        hm, N, idx = self.hm, self.problem.N, self.problem.idx
        lim = self.settings.limits
        nx, nu = self.problem.nx, self.problem.nu
        wv = x0[idx["omega_v"]]
        g0, g1 = cond.from_gear, cond.to_gear
        w0, w1 = hm.ratio[g0] * wv, hm.ratio[g1] * wv
        a1, _ = quasi_static_state(hm, g1, wv, cond.T_e_after, t_slope)
        up = w1 < w0
        wm = 0.5 * (w0 + w1)
        decel = (hm.friction(wm) - lim.T_e_min) / hm.J_1
        accel = (hm.full_load(wm) - hm.friction(wm)) / hm.J_1
        t_sync = abs(w1 - w0) / max(decel if up else accel, 1.0)
        te_sync = lim.T_e_min if up else 0.5 * (hm.full_load(wm) + hm.friction(wm))
        T, X, U = [], [], []

        def block(d, xa, xb):
            X.append(np.array([_lin(xa[k], xb[k], N + 1) for k in range(nx)]))
            U.append(np.zeros((nu, N)))
            U[-1][0, :] = (xb[idx["T_e"]] - xa[idx["T_e"]]) / d
            if self.has_clutch:
                U[-1][1, :] = (xb[idx["P"]] - xa[idx["P"]]) / d
            T.append(d)

        def st(a, we, wc, te, P):
            x = np.zeros(nx)
            x[idx["alpha_t"]], x[idx["omega_e"]], x[idx["omega_v"]], x[idx["T_e"]] = a, we, wv, te
            if self.has_clutch:
                x[idx["omega_c"]], x[idx["P"]] = wc, P
            return x

        f0 = hm.friction(w0)
        if not self.has_clutch:
            block(0.15, x0, st(0.0, w0, w0, f0, 0))
            block(max(t_sync, lim.neutral_min_s, lim.phase_min_s) + 0.02, st(0.0, w0, w0, te_sync, 0),
                  st(0.0, w1, w1, hm.friction(w1), 0))
            block(0.15, st(0.0, w1, w1, hm.friction(w1), 0), st(a1, w1, w1, cond.T_e_after, 0))
            return T, X, U
        # clutch variant: simulate torque down (T_e to the friction torque, P to one sample's release),
        # neutral (engine at te_sync), couple (P up to the demanded torque, T_e at te_sync) to lock-up,
        # torque up
        p_low = 0.5 * lim.P_rate_max * self.dt
        te0 = cond.T_e_before
        p_c = min(abs(cond.T_e_after) + 20.0, 0.8 * hm.cap_d * hm.P_max) / hm.cap_d
        t_p = max(p_c / lim.P_rate_max * 2.0, 0.05)
        prof = [
            (0.15, lambda tau: te0 + (f0 - te0) * min(tau / 0.15, 1.0),
             lambda tau: hm.P_max + (p_low - hm.P_max) * min(tau / 0.15, 1.0)),
            (max(lim.neutral_min_s, lim.phase_min_s), lambda tau: te_sync, lambda tau: 0.0),
            (None, lambda tau: te_sync, lambda tau: p_c * min(tau / t_p, 1.0)),
            (0.15, lambda tau: te_sync + (cond.T_e_after - te_sync) * min(tau / 0.15, 1.0), lambda tau: p_c),
        ]
        return self._rollout(x0, t_slope, prof)


class LaunchOptimizer(_Optimizer):
    """The launch from standstill on H_m: Slip to lock-up without stalling, then torque up."""

    kind = "launch"

    def _phases(self):
        return _phases_launch(self.settings)

    def initial_state(self, cond):
        hm = self.hm
        t_slope = hm.t_slope(cond.slope)
        idx, nx, _ = _layout(True)
        x = np.zeros(nx)
        x[idx["omega_e"]] = cond.omega_e_start
        x[idx["T_e"]] = hm.friction(cond.omega_e_start)    # the torque that holds omega_e on H_m (clutch Open)
        # at rest with the gear engaged and the clutch Open (H_m's Slip flow at P = 0); on a slope the
        # scenario's brake holds the car until the launch starts, so the hold sees no slope torque
        hold_phase = Phase("hold", "slip", cond.gear, "free")
        self.hold = _hold(hm, hold_phase, True, x, 0.0, cond.t_before, self.dt)
        return self.hold[1][:, -1].copy(), t_slope

    def precheck(self, cond, x0, t_slope):
        hm, lim = self.hm, self.settings.limits
        w_min = lim.omega_e_min_factor * hm.idle
        if cond.omega_e_start < w_min:
            raise InputError(f"condition.omega_e_start: {cond.omega_e_start} rad/s is below the no-stall bound "
                             f"{w_min:.4g} rad/s (limits.omega_e_min_factor x idle); fix: start at idle or above")
        r = hm.ratio[cond.gear]
        # the clutch must at least hold the car on the slope: capacity at P_max against the load at the clutch
        need = (t_slope + hm.roll) / r
        if hm.cap_d * hm.P_max <= need:
            raise InputError(f"condition.slope: {cond.slope} % needs {need:.4g} N m at the clutch, more than its "
                             f"kinetic capacity {hm.cap_d * hm.P_max:.4g} N m; fix: a smaller slope or a lower gear")
        if hm.full_load(w_min) <= need + hm.friction(w_min):
            raise InputError(f"condition.slope: {cond.slope} % needs more engine torque than the full-load curve "
                             f"gives at {w_min:.4g} rad/s; fix: a smaller slope or a lower gear")
        # lock-up needs at least the speed omega_e_min / r at the wheel; from rest (a = 0) with |jerk| <= J
        # the speed after t is at most J t^2 / 2
        v_lock = hm.R * w_min / r
        t_need = math.sqrt(2.0 * v_lock / lim.jerk_max)
        t_have = min(lim.phase_max_s, lim.total_max_s)
        if t_need > t_have:
            raise InputError(
                f"limits.jerk_max: {lim.jerk_max} m/s^3 is too small for the launch: reaching the lock-up speed "
                f"{v_lock:.3g} m/s from rest takes at least {t_need:.3g} s, more than {t_have} s "
                f"(limits.phase_max_s / total_max_s); fix: raise jerk_max to more than "
                f"{2.0 * v_lock / t_have ** 2:.3g} m/s^3 or the time limits")

    def guess(self, cond, x0, t_slope):
        """Simulated: T_e and P ramp in 0.3 s to a clutch torque that holds the engine speed, to lock-up;
        then T_e ramps to T_e_after."""
        hm = self.hm
        w = cond.omega_e_start
        te0 = hm.friction(w)
        te = min(0.8 * hm.full_load(w), te0 + 60.0)
        p_c = (te - te0) / hm.cap_d
        tr = 0.3
        prof = [(None, lambda tau: te0 + (te - te0) * min(tau / tr, 1.0), lambda tau: p_c * min(tau / tr, 1.0)),
                (0.2, lambda tau: te + (cond.T_e_after - te) * min(tau / 0.2, 1.0), lambda tau: p_c)]
        return self._rollout(x0, t_slope, prof)


# =====================================================================================
# Gain-file content
# =====================================================================================


def _f(v):
    return float(v)


def _fl(a):
    return [float(v) for v in np.asarray(a, float).ravel()]


WAIT_ENDS = ("zero_torque", "synchronised", "free", "quasi_static")   # phase ends that wait for a sample


def _plan_content(opt: _Optimizer, sol: Solution, cond) -> dict:
    """The plan in scenario time: phases (each followed, if it ends in a commanded event, by a wait to the
    next ECU sample with T_e and P_clutch held) and the node trajectories (the NLP's nodes plus the end of
    each wait)."""
    hm, dt, idx = opt.hm, opt.dt, opt.problem.idx
    t_start = float(cond.t_before)
    phases, t = [], t_start
    keys = ("t", "phase", "T_e", "P_clutch", "omega_e", "omega_clutch", "omega_v", "alpha_t", "a_vehicle",
            "jerk", "d_ref")
    nodes = {k: [] for k in keys}
    N = opt.problem.N
    for i, ph in enumerate(opt.phases):
        T = sol.T[i]
        t0, t1 = t, t + T
        if ph.end in WAIT_ENDS:
            t_next = t_start + dt * math.ceil((t1 - t_start) / dt - SNAP_TOL)
        else:
            t_next = t1            # lock-up is physical: the next phase starts when it happens
        X = sol.X[i]
        ev = sol.check["phases"][i]
        r = hm.ratio[ph.gear] if ph.gear != 0 else 0.0
        for j in range(N + 2 if t_next > t1 else N + 1):
            jj = min(j, N)
            nodes["t"].append(t0 + T * j / N if j <= N else t_next)
            nodes["phase"].append(i)
            nodes["T_e"].append(X[idx["T_e"], jj])
            nodes["P_clutch"].append(X[idx["P"], jj] if opt.has_clutch else hm.P_max)
            we = X[idx["omega_e"], jj]
            nodes["omega_e"].append(we)
            nodes["omega_clutch"].append(X[idx["omega_c"], jj] if opt.has_clutch and ph.mode in ("slip", "open") else we)
            nodes["omega_v"].append(X[idx["omega_v"], jj])
            nodes["alpha_t"].append(X[idx["alpha_t"], jj])
            nodes["a_vehicle"].append(ev["a_vehicle"][jj])
            nodes["jerk"].append(ev["jerk"][jj])
            nodes["d_ref"].append(we - r * X[idx["omega_v"], jj])
        phases.append({"name": ph.name, "mode": ph.mode, "gear": ph.gear, "end": ph.end,
                       "t0": _f(t0), "t1": _f(t1), "t_next": _f(t_next), "duration_s": _f(T),
                       "wait_s": _f(max(t_next - t1, 0.0)), "slip_sign": _f(ph.sign)})
        t = t_next
    nodes = {k: (_fl(v) if k != "phase" else [int(q) for q in v]) for k, v in nodes.items()}
    return {"t_start": _f(t_start), "t_end": _f(t), "phases": phases, "nodes": nodes}


def _phase_index(phases, t):
    """The phase (with its wait) that holds time t, or -1 before / len after the plan."""
    if t < phases[0]["t0"] - DT_TOL:
        return -1
    for i, p in enumerate(phases):
        if t < p["t_next"] - DT_TOL:
            return i
    return len(phases)


def _sample_plan(plan: dict, dt: float, t_total: float, before: dict, after: dict):
    """Per-sample ZOH schedules: T_e (the plan's mean over each sample: its value at mid-sample, the plan
    being linear), P_clutch (likewise), gear lever (the gear of the phase the sample starts in)."""
    n = int(round(t_total / dt))
    tk = np.arange(n) * dt
    nodes = plan["nodes"]
    tn = np.asarray(nodes["t"])
    te_n = np.asarray(nodes["T_e"])
    p_n = np.asarray(nodes["P_clutch"])
    te_s, p_s, g_s = np.empty(n), np.empty(n), np.empty(n, dtype=int)
    phases = plan["phases"]
    for k in range(n):
        tm = tk[k] + 0.5 * dt
        i = _phase_index(phases, tk[k])
        if i < 0:
            te_s[k], p_s[k], g_s[k] = before["T_e"], before["P_clutch"], before["gear"]
        elif i >= len(phases):
            te_s[k] = after["T_e"]
            p_s[k] = min(after["P_clutch_end"], after["P_clutch"] + after["P_rate"] * (tm - plan["t_end"]))
            g_s[k] = after["gear"]
        else:
            te_s[k] = np.interp(tm, tn, te_n)
            p_s[k] = 0.0 if phases[i]["mode"] == "open" else np.interp(tm, tn, p_n)
            g_s[k] = phases[i]["gear"]
    p_s = np.maximum(p_s, 0.0)
    return tk, te_s, p_s, g_s


def _compress_steps(tk, v, integer=False):
    """(t, value) breakpoints of a per-sample step signal (only where it changes)."""
    ts, vs = [float(tk[0])], [int(v[0]) if integer else float(v[0])]
    for k in range(1, len(tk)):
        if v[k] != v[k - 1]:
            ts.append(float(tk[k]))
            vs.append(int(v[k]) if integer else float(v[k]))
    return {"t": ts, "value": vs, "interp": "step"}


def _content(opt: _Optimizer, sol: Solution, kind: str) -> dict:
    s = opt.settings
    cond = s.condition
    hm, dt = opt.hm, opt.dt
    plan = _plan_content(opt, sol, cond)
    t_total = plan["t_end"] + cond.t_after
    lim = s.limits
    last = opt.phases[-1]
    if kind == "shift":
        before = {"T_e": cond.T_e_before, "P_clutch": hm.P_max, "gear": cond.from_gear}
        initial = {"gear": cond.from_gear, "speed_kmh": cond.speed_kmh, "clutch": "close"}
    else:
        before = {"T_e": float(opt.hold[1][opt.problem.idx["T_e"], 0]), "P_clutch": 0.0, "gear": cond.gear}
        initial = {"gear": cond.gear, "speed_kmh": 0.0, "clutch": "open", "omega_e": cond.omega_e_start}
    p_end_plan = plan["nodes"]["P_clutch"][-1]
    after = {"T_e": cond.T_e_after, "P_clutch": p_end_plan, "P_clutch_end": hm.P_max, "P_rate": lim.P_rate_max,
             "gear": last.gear}
    tk, te_s, p_s, g_s = _sample_plan(plan, dt, t_total, before, after)
    hold_t, hold_x = opt.hold
    idx = opt.problem.idx
    tk = np.round(tk, 12)          # k dt without the binary noise (the scenario samples at k dt, tol 1e-9 dt)
    sched = {
        "duration": _f(round(t_total, 12)),
        "T_e": {"t": _fl(tk), "value": _fl(te_s), "interp": "step"},
        "P_clutch": _compress_steps(tk, p_s),
        "gear": _compress_steps(tk, g_s, integer=True),
        "slope": _f(cond.slope), "t_engine": _f(cond.t_engine),
        "T_brake": 0.0,
        "initial": initial,
    }
    if kind == "launch" and cond.slope != 0.0 and plan["t_start"] > 0.0:
        # the brake holds the car on the slope until the launch starts (released at once)
        sched["T_brake"] = {"t": [0.0, plan["t_start"]], "value": [_f(2.0 * abs(sol.t_slope) + 100.0), 0.0],
                            "interp": "step"}
    ch = sol.check
    law = ("T_e = sat(T_ff(t) + K_speed (omega_e_ref(t) - omega_e) - K_twist ((omega_e - r omega_v) - d_ref(t))), "
           "r the plan phase's overall gear ratio (0 in neutral), d_ref = omega_e - r omega_v along the plan; "
           "K_twist with the clutch Close and a gear engaged (also before and after the plan), K_speed in neutral "
           "or Open (K_speed_neutral) and in Slip (K_speed_slip, plus K_speed_slip_i times the integral of the "
           "engine-speed error over the Slip phase, held while the command saturates); T_ff = the plan's T_e "
           "averaged over the sample, "
           "before the plan T_e_before, after it the reference T_e_demand; sat to [T_e_min, full-load(omega_e)]. "
           "In Slip, with clutch_adapt_tau > 0, P_clutch = P_ff(t) / s: s estimates the clutch's friction against "
           "H_m's, the clutch torque the engine feels (T_e - T_fric(omega_e, t_engine) - J_e domega_e/dt, with "
           "the engine's friction map and measured temperature) over cap_d P, low-passed with clutch_adapt_tau")
    content = {
        "format": GAINS_FORMAT, "kind": kind, "name": s.design.name,
        "vehicle": {"name": opt.veh.meta.name, "spec_hash": opt.veh.spec_hash},
        "settings": s.model_dump(mode="json"),
        "dt": _f(dt),
        "model": "H_m",
        "variant": getattr(s.design, "variant", "launch"),
        "condition": {"x0": {k: _f(sol.x0[i]) for k, i in idx.items()}, "T_slope_N_m": _f(sol.t_slope)},
        "plan": plan,
        "hold": {"t": _fl(hold_t), "omega_e": _fl(hold_x[idx["omega_e"]]), "omega_v": _fl(hold_x[idx["omega_v"]])},
        "schedule": sched,
        "tracking": {"law": law, "K_twist": _f(s.tracking.K_twist), "K_speed_neutral": _f(s.tracking.K_speed_neutral),
                     "K_speed_slip": _f(s.tracking.K_speed_slip),
                     "K_speed_slip_i": _f(s.tracking.K_speed_slip_i),
                     "clutch_adapt_tau": _f(s.tracking.clutch_adapt_tau),
                     "clutch_model": {"J_e": _f(hm.J_e), "cap_d": _f(hm.cap_d), "P_max": _f(hm.P_max),
                                      "friction": {"omega": _fl(opt.veh.engine.friction_speed),
                                                   "t_engine": _fl(opt.veh.engine.friction_temperature),
                                                   "T": [_fl(r) for r in opt.veh.engine.friction_torque]}},
                     "ratios": {str(g): _f(r) for g, r in hm.ratio.items()},
                     "T_e_min": _f(lim.T_e_min), "full_load": {"omega": _fl(hm.fl_w), "T": _fl(hm.fl_T)},
                     "ref_names": ["T_e_demand", "t_engine"] if s.tracking.clutch_adapt_tau > 0 else ["T_e_demand"]},
        "limits": {"jerk_max": _f(lim.jerk_max), "T_e_min": _f(lim.T_e_min), "T_e_rate_max": _f(lim.T_e_rate_max),
                   "P_rate_max": _f(lim.P_rate_max), "omega_e_min": _f(lim.omega_e_min_factor * hm.idle)},
        "result": {"duration_s": _f(plan["t_end"] - plan["t_start"]), "duration_min_time_s": _f(sum(sol.T)),
                   "plan_peak_jerk": _f(ch["jerk_max"]), "plan_min_omega_e": _f(ch["omega_e_min"]),
                   "plan_max_defect_scaled": _f(ch["defect_max"]),
                   "solver": [{"status": st["status"], "iterations": st["iterations"]} for st in sol.stats]},
    }
    return content


def design_summary(content: dict) -> dict:
    """What ``drivesynth design shift|launch --json`` prints: the plan's phases, the result, the schedule
    of discrete events and the tracking law (the full node trajectories are in the gain file)."""
    plan = content["plan"]
    return {"kind": content["kind"], "name": content["name"], "variant": content["variant"],
            "vehicle": content["vehicle"], "dt": content["dt"], "model": content["model"],
            "phases": plan["phases"], "t_start": plan["t_start"], "t_end": plan["t_end"],
            "result": content["result"], "limits": content["limits"],
            "gear_lever": content["schedule"]["gear"], "tracking": content["tracking"]["law"],
            "condition": content["condition"]}


def design_shift(veh, settings: ShiftSettings | None = None) -> dict:
    """Plan the gear shift of ``settings`` on H_m; returns the gain-file content (kind "shift")."""
    settings = load_shift_settings() if settings is None else settings
    opt = ShiftOptimizer(veh, settings)
    sol = opt.solve(warm=False)
    return _content(opt, sol, "shift")


def design_launch(veh, settings: LaunchSettings | None = None) -> dict:
    """Plan the launch of ``settings`` on H_m; returns the gain-file content (kind "launch")."""
    settings = load_launch_settings() if settings is None else settings
    opt = LaunchOptimizer(veh, settings)
    sol = opt.solve(warm=False)
    return _content(opt, sol, "launch")


# =====================================================================================
# The controller and the scenario
# =====================================================================================


class TrajectoryController:
    """Plays a shift / launch plan (feedforward + tracking law, see the module docstring) through the protocol."""

    def __init__(self, data: dict):
        if data.get("kind") not in ("shift", "launch"):
            raise InputError(f"gain file: kind '{data.get('kind')}' is not a trajectory; fix: load a shift or launch gain file")
        self.data = data
        self.name = data.get("name", data["kind"])
        self.dt = float(data["dt"])
        tr = data["tracking"]
        self.ref_names = tuple(tr.get("ref_names", ["T_e_demand"]))
        self.inputs = ("omega_e", "omega_vehicle") + self.ref_names
        self.outputs = ("T_e",)
        self.K_twist = float(tr["K_twist"])
        self.K_neutral = float(tr["K_speed_neutral"])
        self.K_slip = float(tr["K_speed_slip"])
        self.K_slip_i = float(tr.get("K_speed_slip_i", 0.0))
        self.adapt_tau = float(tr.get("clutch_adapt_tau", 0.0))
        self.cm = tr.get("clutch_model")
        if self.adapt_tau > 0.0 and (not self.cm or "t_engine" not in self.ref_names):
            raise InputError("gain file: tracking.clutch_adapt_tau > 0 needs tracking.clutch_model and the reference "
                             "t_engine in tracking.ref_names; fix: re-run drivesynth design launch")
        self._i_teng = self.ref_names.index("t_engine") if "t_engine" in self.ref_names else -1
        self.ratios = {int(g): float(r) for g, r in tr["ratios"].items()}
        self.ratios[0] = 0.0
        self.fl_w = np.asarray(tr["full_load"]["omega"], float)
        self.fl_T = np.asarray(tr["full_load"]["T"], float)
        self.u_min = float(tr["T_e_min"])
        self.u_max = float(np.max(self.fl_T))
        plan = data["plan"]
        self.t_start, self.t_end = float(plan["t_start"]), float(plan["t_end"])
        self.phases = plan["phases"]
        nd = plan["nodes"]
        self.tn = np.asarray(nd["t"], float)
        self.te = np.asarray(nd["T_e"], float)
        self.we = np.asarray(nd["omega_e"], float)
        self.dref = np.asarray(nd["d_ref"], float)
        sched = data["schedule"]
        self.te_before = float(sched["T_e"]["value"][0])
        hold = data["hold"]
        self.hold_t = np.asarray(hold["t"], float) + 0.0
        self.hold_we = np.asarray(hold["omega_e"], float)
        self.first = self.phases[0]
        self.last = self.phases[-1]
        self.before_gear = int(sched["gear"]["value"][0])
        self.before_mode = "open" if data["kind"] == "launch" else "close"
        self.reset()

    def reset(self):
        self._s = 1.0           # the clutch's friction against H_m's, estimated in Slip (the pressure divisor)
        self._prev = None       # (omega_e, T_e applied, P applied) of the previous Slip sample
        self._u = None
        self._i_err = 0.0       # integral of (omega_e_ref - omega_e) over the Slip phase [rad]
        self._i_pending = 0.0   # this sample's increment (0 when the command saturated), added by update()

    def output(self, t, y, ref, gear=None):
        we, wv = float(y[0]), float(y[1])
        ref = np.atleast_1d(np.asarray(ref, float))
        i = _phase_index(self.phases, t)
        if i < 0:
            mode, g = self.before_mode, self.before_gear
            tff = self.te_before
            w_ref = float(np.interp(t, self.hold_t, self.hold_we))
            d_ref = 0.0
        elif i >= len(self.phases):
            mode, g = "close", int(self.last["gear"])
            tff = float(ref[0]) if ref.size else float(self.te[-1])
            w_ref, d_ref = we, 0.0
        else:
            p = self.phases[i]
            mode, g = p["mode"], int(p["gear"])
            tff = float(np.interp(t + 0.5 * self.dt, self.tn, self.te))
            w_ref = float(np.interp(t, self.tn, self.we))
            d_ref = float(np.interp(t, self.tn, self.dref))
        r = self.ratios.get(g, 0.0) if g != 0 else 0.0
        u = tff
        if mode == "close":
            u -= self.K_twist * ((we - r * wv) - d_ref)
        elif mode in ("neutral", "open"):
            u += self.K_neutral * (w_ref - we)
        elif mode == "slip":
            u += self.K_slip * (w_ref - we) + self.K_slip_i * self._i_err
        if mode != "slip":
            self._i_err = 0.0
        hi = float(np.interp(we, self.fl_w, self.fl_T))
        u_free = u
        u = min(max(u, self.u_min), hi)
        # anti-windup: this sample's error is integrated (by update) only when the command is not clipped
        self._i_pending = (w_ref - we) * self.dt if mode == "slip" and u == u_free else 0.0
        self._u = u
        return u

    def _friction(self, w, t_engine):
        fr = self.cm["friction"]
        rows = [np.interp(abs(w), fr["omega"], r) for r in fr["T"]]
        return float(np.interp(t_engine, fr["t_engine"], rows)) if len(rows) > 1 else float(rows[0])

    def clutch_pressure(self, t, y, ref, p_ff, gear=None):
        """The clutch pressure of sample t: the plan's ``p_ff`` (the scenario's P_clutch), in Slip divided by
        the estimated friction ratio s when clutch_adapt_tau > 0 (a grabby clutch gets less pressure, a weak
        one more).

        s is the clutch torque the engine felt over the last sample, from the engine's own equation in Slip,
        T_c = T_e - T_fric(omega_e, t_engine) - J_e domega_e/dt (the engine's friction map at the measured
        temperature, the reference ``t_engine``), over the cap_d P that H_m predicts for the pressure applied; clipped to
        [0.5, 2] and low-passed with clutch_adapt_tau."""
        if self.adapt_tau <= 0.0:
            return p_ff
        cm = self.cm
        i = _phase_index(self.phases, t)
        slip = 0 <= i < len(self.phases) and self.phases[i]["mode"] == "slip"
        we = float(y[0])
        ref = np.atleast_1d(np.asarray(ref, float))
        t_eng = float(ref[self._i_teng])
        if slip and self._prev is not None:
            we0, te0, p0 = self._prev
            if p0 > 0.05 * cm["P_max"]:
                tc = te0 - self._friction(0.5 * (we + we0), t_eng) - cm["J_e"] * (we - we0) / self.dt
                s_meas = min(max(tc / (cm["cap_d"] * p0), 0.5), 2.0)
                self._s += (1.0 - math.exp(-self.dt / self.adapt_tau)) * (s_meas - self._s)
        p = min(max(p_ff / self._s, 0.0), cm["P_max"]) if slip else p_ff
        self._prev = (we, float(self._u if self._u is not None else 0.0), p) if slip else None
        return p

    def update(self, u_applied):
        self._i_err += self._i_pending
        self._i_pending = 0.0
        self._u = float(u_applied)

    def step(self, t, y, ref, gear=None):
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u


def controller_from_gains(data: dict) -> TrajectoryController:
    """The controller of a shift / launch gain file (feedforward + tracking law)."""
    return TrajectoryController(data)


class FeedforwardOnly(TrajectoryController):
    """The plan's feedforward alone (tracking gains zero): the open-loop replay through the protocol."""

    def __init__(self, data):
        super().__init__(data)
        self.K_twist = self.K_neutral = self.K_slip = self.K_slip_i = 0.0
        self.adapt_tau = 0.0


# =====================================================================================
# Replay checks (item 6)
# =====================================================================================


def _filtered_jerk(t, a):
    from drivesynth.base.signal import lowpass_zero_phase

    fs = 1.0 / (t[1] - t[0])
    af = lowpass_zero_phase(a, fs, 10.0)
    return np.gradient(af, 1.0 / fs)


def replay_check(veh, data: dict, *, model="Hm", controller: str = "tracking", res=None) -> dict:
    """Replay a plan on H_m or H_M and measure what its constraints promise.

    controller: "tracking" (the gain file's controller), "feedforward" (the feedforward through the
    protocol, no feedback) or "none" (the scenario's T_e table, open loop).  Returns the measured
    figures: the gear and clutch events in order, the time the manoeuvre takes (from its start to the
    last gear / lock-up event), the peak filtered jerk (verify.indices: |d a_f/dt|, a_f low-passed at
    10 Hz, zero phase) and the raw peak jerk over the manoeuvre, the torque range used against the
    bounds, the lowest engine speed, lock-up, the backlash crossings (H_M).
    """
    from drivesynth.models.detailed import layout as L
    from drivesynth.reduction import simulate

    scen = scenario_from_gains(data)
    ctrl = None
    if controller == "tracking":
        ctrl = controller_from_gains(data)
    elif controller == "feedforward":
        ctrl = FeedforwardOnly(data)
    elif controller != "none":
        raise InputError(f"controller: unknown '{controller}'; fix: use tracking, feedforward or none")
    if res is None:
        res = simulate(veh, scen, controller=ctrl, model=model)
    plan = data["plan"]
    t = res.t
    a = res["a_vehicle"]
    t0, t1 = plan["t_start"], plan["t_end"]
    m = (t >= t0) & (t <= t1 + 0.3)
    jf = _filtered_jerk(t, a)
    jr = np.gradient(a, t)
    ev = res.events_table()
    gear_ev = [(e["time"], e["from"], e["to"]) for e in ev if e["fsm"] == "gearbox"]
    clutch_ev = [(e["time"], e["from"], e["to"]) for e in ev if e["fsm"] == "clutch"]
    backlash = [e for e in ev if e["fsm"] == "backlash"]
    te_cmd = res.u_command if res.u_command is not None else res["T_e"][::scen.output_per_sample]
    we = res["omega_e"]
    fl_w = np.asarray(data["tracking"]["full_load"]["omega"])
    fl_T = np.asarray(data["tracking"]["full_load"]["T"])
    we_s = we[::scen.output_per_sample][: len(te_cmd)]
    over = te_cmd[: len(we_s)] - np.interp(we_s, fl_w, fl_T)
    lock = [e for e in clutch_ev if e[2] == "Close" and e[0] >= t0 - 1e-9]
    last_event = max([e[0] for e in gear_ev] + [e[0] for e in lock] + [t0])
    cl = res["clutch"]
    out = {
        "model": res.model, "controller": controller, "status": res.counters["status"],
        "gear_events": gear_ev, "clutch_events": clutch_ev,
        "shift_time_s": float(last_event - t0),
        "plan_time_s": float(t1 - t0),
        "peak_jerk_filtered": float(np.max(np.abs(jf[m]))),
        "peak_jerk_raw": float(np.max(np.abs(jr[m]))),
        "jerk_max": float(data["limits"]["jerk_max"]),
        "T_e_max_over_full_load": float(np.max(over)),
        "T_e_min_command": float(np.min(te_cmd)),
        "T_e_min_bound": float(data["limits"]["T_e_min"]),
        "omega_e_min": float(np.min(we[t >= t0])),
        "omega_e_min_bound": float(data["limits"]["omega_e_min"]),
        "locked_at_end": bool(cl[-1] == L.CLUTCH_CLOSE),
        "lockup_time_s": float(lock[0][0] - t0) if lock else float("nan"),
        "backlash_crossings": len([e for e in backlash if e["time"] >= t0 - 1e-9]),
        "backlash_impact_speeds": [float(e.get("value", float("nan"))) for e in backlash if e["time"] >= t0 - 1e-9],
        "engine_speed_at_end": float(we[-1]),
        "chatter": bool(res.chatter),
    }
    return out


# =====================================================================================
# Benchmark
# =====================================================================================


def benchmark_times(veh, settings: ShiftSettings | None = None, *, repeats: int = 5) -> dict:
    """Cold and warm solve times of the gear shift without the clutch (default: controllers/settings/shift.toml).

    trajopt_cold_s: one solve from the interpolated initial guess with the solver Function already built
    (``Opti.to_function``; the median of ``repeats``); trajopt_warm_s: one solve for a new condition (the
    initial speed + 5 km/h) started from the previous solution's primal and dual values with ipopt's warm
    start (the median of ``repeats``, each from the same previous solution).  Also: the one-off build time,
    iteration counts, whether every solve succeeded and the new condition's trajectory's residuals.
    """
    settings = load_shift_settings() if settings is None else settings
    if settings.design.variant != "no_clutch":
        settings = settings_with(settings, {"design.variant": "no_clutch"})
    t0 = time.perf_counter()
    opt = ShiftOptimizer(veh, settings)
    opt.problem.solver("warm")
    build = time.perf_counter() - t0
    opt.solve(warm=False)                       # first call: one-off allocations
    cold = [opt.solve(warm=False) for _ in range(repeats)]
    base = cold[-1]
    new = settings_with(settings, {"condition.speed_kmh": settings.condition.speed_kmh + 5.0}).condition
    warm = []
    for _ in range(repeats):
        opt.last = base
        warm.append(opt.solve(new, warm=True))
    med = lambda sols: float(np.median([s.wall_s for s in sols]))
    w = warm[-1]
    return {"trajopt_cold_s": med(cold), "trajopt_warm_s": med(warm), "trajopt_build_s": build,
            "trajopt_cold_min_s": float(min(s.wall_s for s in cold)),
            "trajopt_warm_min_s": float(min(s.wall_s for s in warm)),
            "cold_iterations": cold[-1].stats[0]["iterations"], "warm_iterations": w.stats[0]["iterations"],
            "all_succeeded": all(s.stats[0]["success"] for s in cold + warm),
            "warm_condition": {"speed_kmh": new.speed_kmh},
            "warm_solution": {"duration_s": float(sum(w.T)), "max_defect_scaled": w.check["defect_max"],
                              "peak_jerk": w.check["jerk_max"]},
            "solver": settings.solver.name, "hessian": settings.solver.hessian,
            "intervals_per_phase": settings.grid.intervals, "substeps": settings.grid.substeps,
            "phases": len(opt.phases)}
