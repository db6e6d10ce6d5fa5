"""Anti-shuffle MPC on OSQP, gear-scheduled, designed on H_m (issue 4, item 3).

    settings = load_settings()                      # controllers/settings/mpc.toml (validated)
    content = design(veh, settings)                 # the gain-file content (dict)
    ctrl = controller_from_gains(content)           # an MPCController for simulate()
    res = simulate(veh, scen, controller=ctrl)      # ctrl.n_fallbacks, ctrl.solve_status_counts

Formulation (stated here because the issue leaves it open)
---------------------------------------------------------
Plant model per gear: H_m's closed-clutch system (eqs. 42-45, ``reduce(veh).A(g)``,
``B(g)``), x = (alpha_t, omega_e, omega_v), inputs T_e (the model adds -T_offset)
and the road-load torque d at the wheel, discretised with a zero-order hold at
``dt``.  Outputs of the cost, both referred to the engine side so that one set of
weights serves every gear:

    shaft torque / r:  T_sma / r = (k alpha_t + b (omega_e / r - omega_v)) / r
    twist rate:        omega_e - r omega_v          (the shuffle, 0 for a rigid driveline)

Tracked quantity: the wheel (shaft) torque that the driver's demand T_d would give
on a rigid driveline at the current speeds (the quasi-static solution of H_m with
omega_e = r omega_v),

    T_ref = [J_v r (T_d - T_offset - c_e omega_e) + r^2 J_1 (b_v omega_v + d)] / (J_v + r^2 J_1),

c_e = b_e + B_p; so the MPC follows the demand without steady-state error
(T_e = T_d makes every tracking term zero at steady state) while the twist-rate
term damps the shuffle.  Cost, summed over k = 1..N (output terms) and over the N
inputs, everything in the scaled units of the settings' [scaling] table:

    w_T ((T_sma,k - T_ref) / (r s_T))^2 + w_s ((omega_e,k - r omega_v,k) / s_s)^2      (x w_N at k = N)
  + w_d ((T_e,k - T_d) / s_T)^2 + w_m ((T_e,k - T_e,k-1) / s_T)^2,  T_e,-1 = the applied torque.

QP (condensed): the decision is the scaled engine torque of the N steps,
U = T_e / s_T (the moves are the rows of a difference matrix, so the rate
limits are simple rows: the QP has N variables and 2N constraint rows); the
predictions are eliminated, the states scaled by the [scaling] table, so P
(N x N, dense, upper triangle) and A = [I; D] are fixed per gear and built once
(one OSQP object per gear, factorised once); each step only q = G theta (theta =
scaled estimated state, road load, demand, previous torque, 1) and the bounds
change (OSQP ``update(q=, l=, u=)``).  Solver settings ([osqp]): eps_abs =
eps_rel = 1e-5, warm start from the previous solution (OSQP keeps x and y;
``warm_start(x=shifted x)`` resets y and measured 2.5x the time), termination checked
every 3 iterations (most warm-started steps converge in 2-3), alpha = 1.0 (the
default over-relaxation 1.6 doubled the iterations of the unconstrained steps
on this QP), rho adapted at a fixed iteration interval (deterministic, not
time-based).  Measured first-move error against the exact QP solution over a
tip-in / tip-out run: below 0.01 N m (0.3 N m at eps 1e-4).

Constraints per step of the horizon:

* engine torque: T_min(omega_e) <= T_e,k <= T_full(omega_e), evaluated at the
  current measured engine speed (held over the horizon): T_full is the
  vehicle's full-load curve; T_min is the closed-throttle floor.  H_M's input
  T_e is the combustion torque and the model subtracts T_fric itself (eq. 2), so
  with the throttle closed T_e = 0 and the crankshaft's net torque is
  -T_fric(omega_e): ``lower_bound = "closed_throttle"`` is T_e >= 0, i.e. net
  torque >= -T_fric(omega_e).  ``lower_bound = "minus_friction"`` uses
  T_e >= -T_fric(omega_e, t_engine) instead, for a plant whose T_e input is the
  net engine torque.
* torque rate: |T_e,k - T_e,k-1| <= torque_rate_max dt, T_e,-1 the applied torque
  (clipped into the current bounds first, so the QP is always feasible).

Every solve's status is checked: anything but OSQP "solved" is counted
(``solve_status_counts`` by status, ``n_fallbacks``) and the command falls back to
the rate-limited demand, clip(T_d, T_prev - dT, T_prev + dT) within the bounds.
The command actually returned is always clipped into the bounds and the rate
window, and logged (``history()``) with the bounds, status, iterations and the
time of ``update + solve``.

Estimator: a steady-state Kalman filter (scipy ``solve_discrete_are``) on the
discrete model augmented with the road load d as a random walk, measurements
omega_e and omega_v, fed with the applied torque through ``update(u_applied)``
(current-estimator form: the QP starts from the corrected estimate x(k|k)).
Entering a gear initialises it from the measured speeds, the quasi-static twist
and the road load T_roll + c_air omega_v^2 of H_m.

Gear scheduling and the clutch: one QP (one OSQP object) per gear of
``limits.gears``, built at construction from the gain file; any other gear
(neutral, reverse) passes the demand through, clipped to the engine-torque
bounds.  H_m is the closed-clutch model and the controller sees only the two
speeds: it acts only after |omega_e - r omega_v| <= ``slip_speed`` has held for
``engage_samples`` samples; while the clutch slips (launch, shift) the demand
passes through (an MPC on a slipping clutch's speeds drove the engine to full
load).  The estimator restarts on every take-over.  Once running, the MPC hands
back only above ``release_speed`` (hysteresis: after a backlash impact in 1st gear
r times the wheel-side twist rate reaches 10-15 rad/s at the engine; a slipping
clutch gives 50-200 rad/s).

The backlash (``[backlash]``, ``traverse = true``): H_m has none, so an estimator
on H_m alone reads the gap traverse as shaft twist (k times the gap: hundreds of
N m) and the MPC, believing the shaft already loaded, held the engine at its
friction torque with the driveline floating in the gap (0.2 s in a 1st-gear
tip-out: rise times 0.36-0.41 s over the campaign, against 0.35 s).  The estimator
therefore carries the FSM of eqs. 13-17 with the design vehicle's half gap
alpha_b: in contact (side +-1) its first state is H_m's twist alpha_t; a twist of
the other sign opens the gap, the first state becomes the position in the gap
(side alpha_b + alpha_t) and the prediction uses H_m with the shaft free (k = b = 0;
its filter is the 3-state one of omega_e, omega_v, load, since no measurement sees
the position); leaving [-alpha_b, alpha_b] is the contact on that side, the
overshoot the new twist.  In the gap no QP is solved: the traverse law sets the
engine torque that brings omega_e / r - omega_v to +-``traverse_speed`` (towards
the contact the demand's shaft torque asks for) with time constant
``traverse_time`` on the free engine side of H_m, in the bounds and the rate
window; at the contact the QP sees the relative speed as twist rate and brakes it.
Actuator delay (``horizon.delay`` = d samples, the ECU's torque path): the QP's
first move acts d samples late, so the QP starts from the estimate propagated
over the d commands still in the path (H_m in contact) and rate-limits against
the last of them.  It must match the ECU: on the default campaign's delay sweep
(d = 1, noisy sensors) the d = 0 design leaves tails at zeta 0.045 and the d = 1
design passes; the d = 1 design on an ECU without delay overshoots (first
peak-to-peak up to 0.72 of the step against 0.6).

The gap belongs to the vehicle, not to H_m: closed around H_m itself (``simulate(...,
model="Hm")``) the gap mode is a model mismatch by design (H_m's shaft is loaded
where the estimator sees a gap); ``traverse = false`` gives the MPC of H_m alone.

Timing: ``history()["solve_us"]`` is the wall time of update + solve.  The osqp
1.x Python wrapper's ``OSQP.update()`` and ``OSQP.solve()`` add about 35 us of
Python per step (np.maximum against OSQP_INFTY looked up per call, a
SimpleNamespace copy of every info field); with ``osqp.interface = "direct"``
the controller calls the wrapped solver object that those methods call (the
same C routines and status; bounds are finite so the clamp is not needed),
``"wrapper"`` uses the public API.
"""

from __future__ import annotations

import bisect
import math
import os
import time
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from pydantic import Field, model_validator

from drivesynth.base.errors import InputError, SpecError
from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.sim.controllers import tip_out_reserve_shaping
from drivesynth.spec.common import Int, NonNeg, Num, Pos, SpecModel, problem, read_toml, repo_root, validate_model
from drivesynth.synth.common.settings import TipOutReserveSettings

KIND = "mpc"
DEFAULT_SETTINGS_REL = Path("controllers") / "settings" / "mpc.toml"
DEFAULT_OUT_REL = Path("controllers") / "gains" / "mpc_default.json"
REF_NAMES = ("T_e_demand",)
GAP_STATUS = "gap traverse"   # history() status of a sample run by the backlash traverse law (no QP)

# OSQP status values (osqp 1.x SolverStatus): only "solved" is accepted.
OSQP_SOLVED = 1


# ---------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------


class Horizon(SpecModel):
    N: Annotated[Int, Field(ge=1, le=200)] = Field(description="the horizon length in samples (1..200)")
    dt: Pos = Field(description="the sample time in s")
    delay: Annotated[Int, Field(ge=0, le=10)] = Field(
        description="the actuator delay in samples that the prediction compensates (0..10)")


class Weights(SpecModel):
    shaft_torque: NonNeg = Field(description="the weight of the shaft-torque tracking term")
    twist_rate: NonNeg = Field(description="the weight of the twist-rate (shuffle) term")
    demand: NonNeg = Field(description="the weight of the engine torque against the demand")
    move: NonNeg = Field(description="the weight of the torque moves")
    terminal: NonNeg = Field(description="the factor on the output terms of the last step")

    @model_validator(mode="after")
    def _some_output(self):
        if self.shaft_torque + self.twist_rate <= 0.0:
            raise problem("shaft_torque and twist_rate are both 0: the MPC would not act on the driveline",
                          "give shaft_torque or twist_rate a positive weight", got=self.twist_rate,
                          key="twist_rate")
        return self


class Limits(TipOutReserveSettings):
    gears: tuple[Int, ...] = Field(description="the gears with an MPC, a list of distinct gears 1..5")
    lower_bound: Literal["closed_throttle", "minus_friction"] = Field(
        description='the lower engine-torque bound, "closed_throttle" or "minus_friction"')
    t_engine: Num = Field(description="the engine temperature in degC of the friction floor")
    torque_rate_max: Pos = Field(description="the engine-torque rate limit in N m/s")
    slip_speed: Pos = Field(description="the clutch-closed threshold on |omega_e - r omega_v| in rad/s (take-over)")
    release_speed: Pos = Field(description="the clutch-slip threshold on |omega_e - r omega_v| in rad/s while the "
                                           "MPC runs (>= slip_speed)")
    engage_samples: Annotated[Int, Field(ge=1)] = Field(
        description="the number of samples below slip_speed before the MPC takes over")

    @model_validator(mode="after")
    def _gears(self):
        if not self.gears:
            raise problem("is empty", "list at least one gear, e.g. gears = [1, 2, 3, 4, 5]", got=self.gears,
                          key="gears")
        for g in self.gears:
            if g not in (1, 2, 3, 4, 5):
                raise problem(f"gear {g} has no MPC (forward gears 1..5 only)",
                              "list forward gears 1..5 only; neutral and reverse pass the demand through",
                              got=self.gears, key="gears")
        if self.release_speed < self.slip_speed:
            raise problem("is below slip_speed (the hysteresis would run backwards)",
                          "set release_speed >= slip_speed", got=self.release_speed, key="release_speed")
        if len(set(self.gears)) != len(self.gears):
            raise problem("lists a gear twice", "list each gear once", got=self.gears, key="gears")
        return self


class Scaling(SpecModel):
    alpha_t: Pos = Field(description="the twist scale in rad")
    omega_e: Pos = Field(description="the engine-speed scale in rad/s")
    omega_v: Pos = Field(description="the wheel-speed scale in rad/s")
    torque: Pos = Field(description="the torque scale in N m (engine side)")
    twist_rate: Pos = Field(description="the twist-rate scale in rad/s (engine side)")


class Estimator(SpecModel):
    torque_noise: Pos = Field(description="the std of the engine-torque process noise in N m")
    load_noise: Pos = Field(description="the std of the road-load random walk per sample in N m")
    omega_e_noise: Pos = Field(description="the std of the omega_e measurement noise in rad/s")
    omega_v_noise: Pos = Field(description="the std of the omega_v measurement noise in rad/s")


class Backlash(SpecModel):
    traverse: bool = Field(description="the backlash-gap mode of the estimator and the traverse law, true or false")
    traverse_speed: Pos = Field(description="the target relative speed across the gap in rad/s at the wheel")
    traverse_time: Pos = Field(description="the time constant of the traverse law in s")


class OSQPSettings(SpecModel):
    eps_abs: Annotated[Num, Field(gt=0, le=1e-2)] = Field(description="OSQP's absolute tolerance (0 < eps <= 1e-2)")
    eps_rel: Annotated[Num, Field(ge=0, le=1e-2)] = Field(description="OSQP's relative tolerance (0 <= eps <= 1e-2)")
    check_termination: Annotated[Int, Field(ge=1)] = Field(
        description="the iteration interval of OSQP's termination check")
    polishing: bool = Field(description="OSQP's solution polishing, true or false")
    max_iter: Annotated[Int, Field(ge=1)] = Field(description="OSQP's iteration limit")
    rho: Pos = Field(description="OSQP's initial ADMM step rho")
    alpha: Annotated[Num, Field(gt=0, lt=2)] = Field(description="OSQP's relaxation parameter alpha (0 < alpha < 2)")
    sigma: Pos = Field(description="OSQP's primal regularisation sigma")
    adaptive_rho_interval: Annotated[Int, Field(ge=0)] = Field(
        description="the iteration interval of OSQP's rho adaptation (0: none)")
    warm_start: Literal["shift", "previous", "none"] = Field(
        description='the warm start, "shift", "previous" or "none"')
    interface: Literal["direct", "wrapper"] = Field(
        description='the call path into OSQP, "direct" (the solver object) or "wrapper" (the public API)')


class MPCSettings(SpecModel):
    horizon: Horizon = Field(description="the [horizon] table")
    weights: Weights = Field(description="the [weights] table")
    limits: Limits = Field(description="the [limits] table")
    scaling: Scaling = Field(description="the [scaling] table")
    estimator: Estimator = Field(description="the [estimator] table")
    backlash: Backlash = Field(description="the [backlash] table")
    osqp: OSQPSettings = Field(description="the [osqp] table")


def default_settings_path() -> Path:
    root = repo_root()
    return (root if root is not None else Path.cwd()) / DEFAULT_SETTINGS_REL


def load_settings(path: str | os.PathLike[str] | None = None) -> MPCSettings:
    """The validated MPC design settings (default controllers/settings/mpc.toml); one-line SpecError if bad."""
    p = default_settings_path() if path is None else Path(path)
    return settings_from_dict(read_toml(p), str(path if path is not None else p))


def settings_from_dict(data, source: str = "<settings>") -> MPCSettings:
    return validate_model(MPCSettings, data, source)


# ---------------------------------------------------------------------------
# Design: the gain-file content
# ---------------------------------------------------------------------------


def discretise(A, B, dt):
    """Zero-order-hold discretisation (matrix exponential of the block matrix)."""
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def estimator_model(Ad, Bd, T_offset):
    """Augmented discrete model (alpha_t, omega_e, omega_v, d): xi+ = F xi + G T_e + c, y = H xi."""
    F = np.zeros((4, 4))
    F[:3, :3] = Ad
    F[:3, 3] = Bd[:, 1]
    F[3, 3] = 1.0
    G = np.zeros(4)
    G[:3] = Bd[:, 0]
    c = np.zeros(4)
    c[:3] = -Bd[:, 0] * T_offset
    H = np.zeros((2, 4))
    H[0, 1] = 1.0
    H[1, 2] = 1.0
    return F, G, c, H


def kalman_gain(F, G, H, est: Estimator, scale_xi, where="estimator"):
    """Steady-state Kalman filter gain M (current-estimator form) of an augmented model, in physical units.

    States: the driveline states then the road load (last); H selects the measured states (omega_e,
    omega_v).  Process noise: torque_noise on the engine-torque input, load_noise on the road-load random
    walk; measurement noise omega_e_noise, omega_v_noise.  Solved in scaled coordinates.
    """
    n = F.shape[0]
    scale_xi = np.asarray(scale_xi, float)
    S = np.diag(scale_xi)
    Si = np.diag(1.0 / scale_xi)
    Sy = np.diag(H @ scale_xi)
    Fs = Si @ F @ S
    Hs = np.linalg.inv(Sy) @ H @ S
    gs = Si @ G
    dn = np.zeros(n)
    dn[-1] = 1.0 / scale_xi[-1]
    Q = est.torque_noise ** 2 * np.outer(gs, gs) + est.load_noise ** 2 * np.outer(dn, dn)
    R = np.diag([(est.omega_e_noise / Sy[0, 0]) ** 2, (est.omega_v_noise / Sy[1, 1]) ** 2])
    try:
        P = sla.solve_discrete_are(Fs.T, Hs.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise InputError(f"{where}: the Kalman filter's Riccati equation has no solution ({exc}); "
                         "fix: change the estimator noise levels") from None
    Ms = P @ Hs.T @ np.linalg.inv(Hs @ P @ Hs.T + R)
    rho = max(abs(np.linalg.eigvals((np.eye(n) - Ms @ Hs) @ Fs)))
    if not rho < 1.0:
        raise InputError(f"{where}: the Kalman filter is not stable (spectral radius {rho:.4f}); "
                         "fix: change the estimator noise levels")
    return S @ Ms @ np.linalg.inv(Sy)


def shaft_reference_coefficients(r, J1, Jv, c_e, b_v, T_offset):
    """T_ref = a . (T_d, omega_e, omega_v, d, 1): the quasi-static shaft torque (module docstring)."""
    den = Jv + r * r * J1
    return np.array([Jv * r, -Jv * r * c_e, r * r * J1 * b_v, r * r * J1, -Jv * r * T_offset]) / den


def design(veh, settings: MPCSettings, name: str = "mpc_default") -> dict:
    """The MPC gain-file content for vehicle ``veh``: per-gear discrete H_m, Kalman gain, limits, settings."""
    from drivesynth.models.detailed.crankshaft import t_fric_py
    from drivesynth.models.detailed.params import build_params
    from drivesynth.reduction import reduce
    from drivesynth.models.reduced.reduction import a_matrix

    if not isinstance(settings, MPCSettings):
        settings = settings_from_dict(settings)
    rm = reduce(veh)
    s = settings
    dt = s.horizon.dt
    c_e = rm.b_e + rm.B_p
    e = veh.engine
    fl_w = [float(v) for v in e.full_load_speed]
    fl_T = [float(v) for v in e.full_load_torque]
    fr_w = [float(v) for v in e.friction_speed]
    if s.limits.lower_bound == "closed_throttle":
        floor_T = [0.0 for _ in fr_w]
    else:
        P = build_params(veh)
        floor_T = [-float(t_fric_py(P, w, s.limits.t_engine)) for w in fr_w]
    if max(floor_T) >= min(fl_T):
        raise InputError("limits.lower_bound: the torque floor reaches the full-load curve, so no engine torque "
                         "is feasible; fix: check engine.full_load_torque or use lower_bound = \"closed_throttle\"")
    gears = {}
    for g in s.limits.gears:
        gm = rm.gear_model(g)
        A = rm.A(g)
        B = rm.B(g)
        Ad, Bd = discretise(A, B, dt)
        F, G, c, H = estimator_model(Ad, Bd, rm.T_offset)
        sc = s.scaling
        scale_xi = [sc.alpha_t, sc.omega_e, sc.omega_v, sc.torque * gm.ratio]
        M = kalman_gain(F, G, H, s.estimator, scale_xi, where=f"estimator (gear {g})")
        # the backlash gap: the same driveline with the shaft free (k = b = 0); its first state is then the
        # position in the gap, which no measurement sees, so its filter is the 3-state one of (omega_e, omega_v, d)
        A_gap = a_matrix(gm.ratio, 0.0, 0.0, rm.J_1, rm.J_v_eq, rm.b_e, rm.B_p, rm.b_v_eq)
        Ad_gap, Bd_gap = discretise(A_gap, B, dt)
        Fg, Gg, cg, Hg = estimator_model(Ad_gap, Bd_gap, rm.T_offset)
        M_gap = np.zeros((4, 2))
        M_gap[1:] = kalman_gain(Fg[1:, 1:], Gg[1:], Hg[:, 1:], s.estimator, scale_xi[1:],
                                where=f"estimator in the gap (gear {g})")
        gears[str(g)] = {
            "gear": g, "ratio": gm.ratio, "k": gm.k, "b": gm.b,
            "A": A, "B": B, "Ad": Ad, "Bd": Bd,
            "A_gap": A_gap, "Ad_gap": Ad_gap, "Bd_gap": Bd_gap, "kalman_gain_gap": M_gap,
            "shaft_reference": shaft_reference_coefficients(gm.ratio, rm.J_1, rm.J_v_eq, c_e, rm.b_v_eq,
                                                            rm.T_offset),
            "kalman_gain": M,
            "shuffle_hz": rm.shuffle(g)["f_d_hz"],
        }
    from drivesynth.synth.gains import vehicle_block

    return {
        "format": GAINS_FORMAT, "kind": KIND, "name": name,
        "vehicle": vehicle_block(veh), "settings": s.model_dump(mode="json"), "dt": dt,
        "model": {"source": "H_m (drivesynth.models.reduced.reduce)", "T_offset": rm.T_offset, "b_e": rm.b_e,
                  "B_p": rm.B_p, "J_1": rm.J_1, "J_v_eq": rm.J_v_eq, "b_v_eq": rm.b_v_eq, "T_roll": rm.T_roll,
                  "air_coef": rm.air_coef, "alpha_backlash": float(veh.semi_axle.alpha_backlash),
                  "states": ["alpha_t", "omega_e", "omega_v"], "inputs": ["T_e", "T_load"],
                  "estimator_states": ["alpha_t", "omega_e", "omega_v", "T_load"],
                  "measurements": ["omega_e", "omega_vehicle"]},
        "limits": {"full_load_speed": fl_w, "full_load_torque": fl_T, "floor_speed": fr_w, "floor_torque": floor_T,
                   "lower_bound": s.limits.lower_bound, "torque_rate_max": s.limits.torque_rate_max,
                   "torque_step_max": s.limits.torque_rate_max * dt, "slip_speed": s.limits.slip_speed,
                   "release_speed": s.limits.release_speed,
                   "engage_samples": s.limits.engage_samples},
        "gears": gears,
    }


# ---------------------------------------------------------------------------
# The condensed QP of one gear
# ---------------------------------------------------------------------------


def _interp1(x: float, xp: list, fp: list) -> float:
    """np.interp for one scalar on plain lists (same clamping at the ends), without numpy's call overhead."""
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x)
    x0, x1 = xp[j - 1], xp[j]
    return fp[j - 1] + (fp[j] - fp[j - 1]) * (x - x0) / (x1 - x0)


class GearQP:
    """The condensed, scaled QP of one gear (module docstring), built deterministically from the gain file.

    Decision U = T_e,0..N-1 / s_T.  ``theta(...)`` maps the estimate and the signals to the parameter
    vector, ``q = G @ theta``; P and A are constant.
    """

    def __init__(self, gd: dict, settings: MPCSettings, model: dict):
        s = settings
        N = s.horizon.N
        sc = s.scaling
        w = s.weights
        self.N = N
        self.r = r = float(gd["ratio"])
        k, b = float(gd["k"]), float(gd["b"])
        Ad = np.asarray(gd["Ad"], float)
        Bd = np.asarray(gd["Bd"], float)
        self.s_u = sc.torque
        self.Sx = np.array([sc.alpha_t, sc.omega_e, sc.omega_v])
        self.s_d = sc.torque * r
        T_off = float(model["T_offset"])
        Si = 1.0 / self.Sx
        As = Si[:, None] * Ad * self.Sx[None, :]
        bu = Si * Bd[:, 0] * self.s_u
        bd = Si * Bd[:, 1] * self.s_d
        cc = Si * (-Bd[:, 0] * T_off)
        # outputs z = (T_sma / (r s_T), (omega_e - r omega_v) / s_s) of the scaled state
        Cz = np.array([[k, b / r, -b], [0.0, 1.0, -r]]) * self.Sx[None, :]
        Cz[0] /= r * sc.torque
        Cz[1] /= sc.twist_rate
        self.Cz = Cz
        n_z = 2
        Phi = np.zeros((n_z * N, 3))
        Gam = np.zeros((n_z * N, N))
        Gd = np.zeros(n_z * N)
        Gc = np.zeros(n_z * N)
        Ak = np.eye(3)
        sd = np.zeros(3)   # sum_j A^j b_d
        scc = np.zeros(3)
        imp = [None] * N   # C A^j b_u
        for kk in range(N):
            sd = sd + Ak @ bd
            scc = scc + Ak @ cc
            imp[kk] = Cz @ (Ak @ bu)
            Ak = As @ Ak
            rows = slice(n_z * kk, n_z * kk + n_z)
            Phi[rows] = Cz @ Ak
            Gd[rows] = Cz @ sd
            Gc[rows] = Cz @ scc
        for kk in range(N):
            for j in range(kk + 1):
                Gam[n_z * kk:n_z * kk + n_z, j] = imp[kk - j]
        wz = np.tile([w.shaft_torque, w.twist_rate], N)
        wz[-n_z:] *= w.terminal
        # reference of z: T_ref / (r s_T) on the torque rows, 0 on the twist-rate rows
        a = np.asarray(gd["shaft_reference"], float)
        # theta = (x~ (3), d~, u~_d, u~_prev, 1)
        ref_theta = np.array([0.0, a[1] * sc.omega_e, a[2] * sc.omega_v, a[3] * self.s_d, a[0] * self.s_u, 0.0,
                              a[4]]) / (r * sc.torque)
        E = np.zeros((n_z * N, 7))
        E[:, 0:3] = Phi
        E[:, 3] = Gd
        E[:, 6] = Gc
        E[0::2] -= ref_theta[None, :]
        D = np.eye(N) - np.eye(N, k=-1)
        H = Gam.T @ (wz[:, None] * Gam) + w.demand * np.eye(N) + w.move * (D.T @ D)
        Gq = Gam.T @ (wz[:, None] * E)
        Gq[:, 4] -= w.demand
        Gq[0, 5] -= w.move
        self.H = 0.5 * (H + H.T)
        self.Gq = Gq
        self.E = E
        self.Gam = Gam
        self.wz = wz
        self.P = sp.csc_matrix(sp.triu(sp.csc_matrix(self.H)))
        self.A = sp.csc_matrix(sp.vstack([sp.eye(N), sp.csc_matrix(D)]))
        self.du = float(s.limits.torque_rate_max * s.horizon.dt) / self.s_u
        self.l = np.empty(2 * N)
        self.u = np.empty(2 * N)
        self.l[N + 1:] = -self.du
        self.u[N + 1:] = self.du
        self.theta = np.zeros(7)
        self.theta[6] = 1.0
        self.prob = None

    def setup(self, o: OSQPSettings):
        import osqp

        N = self.N
        prob = osqp.OSQP()
        l = np.r_[np.zeros(N), -self.du * np.ones(N)]
        u = np.r_[np.ones(N), self.du * np.ones(N)]
        prob.setup(self.P, np.zeros(N), self.A, l, u, verbose=False, eps_abs=o.eps_abs, eps_rel=o.eps_rel,
                   check_termination=o.check_termination, polishing=o.polishing, max_iter=o.max_iter, rho=o.rho,
                   alpha=o.alpha, sigma=o.sigma, adaptive_rho=o.adaptive_rho_interval > 0,
                   adaptive_rho_interval=o.adaptive_rho_interval, warm_starting=o.warm_start != "none")
        self.prob = prob
        self.warm = o.warm_start
        self.x_prev = None
        # interface "direct": the solver object behind OSQP.update / OSQP.solve (module docstring).
        self._direct = getattr(prob, "_solver", None) if o.interface == "direct" else None
        if self._direct is not None:
            # The binding's info / solution objects are views of the solver's C structs: fetch them once
            # (re-fetching copies the info struct, ~2 us).  Checked here: a solve must show in the view.
            info = self._direct.info
            it0 = int(info.iter)
            prob.warm_start(x=np.zeros(N), y=np.zeros(2 * N))
            self._direct.solve()
            live = int(info.iter) != it0 and int(info.iter) == int(self._direct.info.iter)
            prob.warm_start(x=np.zeros(N), y=np.zeros(2 * N))
            if live:
                self._info = info
                self._solution = self._direct.solution
            else:
                self._direct = None   # not a live view: use the public API
        return prob

    def solve(self, qv):
        """OSQP update(q, l, u) + warm start + solve: (x, status_val, status, iterations)."""
        prob = self.prob
        S = self._direct
        if S is not None:
            S.update_data_vec(q=qv, l=self.l, u=self.u)
            if self.warm == "shift" and self.x_prev is not None:
                xs = self.x_prev
                S.warm_start(np.r_[xs[1:], xs[-1]], None)
            S.solve()
            info = self._info
            st = info.status_val
            x = self._solution.x
            name, it = info.status, info.iter
        else:
            prob.update(q=qv, l=self.l, u=self.u)
            if self.warm == "shift" and self.x_prev is not None:
                xs = self.x_prev
                prob.warm_start(x=np.r_[xs[1:], xs[-1]])
            res = prob.solve(raise_error=False)
            st = int(res.info.status_val)
            x = res.x
            name, it = res.info.status, int(res.info.iter)
        if self.warm == "shift":
            self.x_prev = x if st == OSQP_SOLVED else None
        return x, int(st), name, int(it)

    def set_params(self, xhat, T_d, u_prev, lo, hi):
        """Fill theta and the bounds (scaled) for the estimate xhat = (alpha_t, omega_e, omega_v, d)."""
        th = self.theta
        th[0:3] = np.asarray(xhat[:3]) / self.Sx
        th[3] = xhat[3] / self.s_d
        th[4] = T_d / self.s_u
        up = u_prev / self.s_u
        th[5] = up
        N = self.N
        self.l[:N] = lo / self.s_u
        self.u[:N] = hi / self.s_u
        self.l[N] = up - self.du
        self.u[N] = up + self.du
        return th


# ---------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------


class MPCController:
    """Gear-scheduled MPC with a Kalman filter; the simulator's split protocol (output + update).

    Counters (reset by :meth:`reset`): ``n_solves``, ``n_fallbacks`` (solves whose status was not
    "solved": the rate-limited demand was applied instead), ``solve_status_counts`` (status -> count).
    :meth:`history` gives the per-sample log (command, bounds, status, iterations, solve time).
    """

    def __init__(self, data: dict, settings: MPCSettings | None = None):
        self.data = data
        if settings is None:
            try:
                settings = settings_from_dict(data["settings"], "gain file: settings")
            except SpecError as exc:
                raise InputError(f"gain file: its design settings do not validate ({str(exc).split('; fix:')[0]}); "
                                 "it was designed by another drivesynth version; fix: re-run drivesynth design "
                                 "mpc for it") from None
        self.settings = settings
        s = self.settings
        self.dt = float(data["dt"])
        self.name = data.get("name", "mpc")
        self.ref_names = REF_NAMES
        self.inputs = ("omega_e", "omega_vehicle") + REF_NAMES
        self.outputs = ("T_e",)
        lim = data["limits"]
        self._fl_w = np.asarray(lim["full_load_speed"], float)
        self._fl_T = np.asarray(lim["full_load_torque"], float)
        self._fr_w = np.asarray(lim["floor_speed"], float)
        self._fr_T = np.asarray(lim["floor_torque"], float)
        # plain lists for the per-sample scalar lookups (np.interp costs ~4 us a call on a scalar)
        self._fl_wl, self._fl_Tl = self._fl_w.tolist(), self._fl_T.tolist()
        self._fr_wl, self._fr_Tl = self._fr_w.tolist(), self._fr_T.tolist()
        self.u_min = float(self._fr_T.min())      # the widest bounds (the per-step ones are tighter)
        self.u_max = float(self._fl_T.max())
        self.du_max = float(lim["torque_rate_max"]) * self.dt
        self.slip_speed = float(lim["slip_speed"])
        self.release_speed = float(lim.get("release_speed", self.slip_speed))
        self.engage_samples = int(lim["engage_samples"])
        m = data["model"]
        self.model = m
        self.T_offset = float(m["T_offset"])
        self.qps = {}
        self.est = {}
        for key, gd in sorted(data["gears"].items(), key=lambda kv: int(kv[0])):
            g = int(key)
            self.qps[g] = GearQP(gd, s, m)
            F, G, c, H = estimator_model(np.asarray(gd["Ad"], float), np.asarray(gd["Bd"], float), self.T_offset)
            self.est[g] = {"F": F, "G": G, "c": c, "H": H, "M": np.asarray(gd["kalman_gain"], float),
                           "ref": np.asarray(gd["shaft_reference"], float), "r": float(gd["ratio"]),
                           "k": float(gd["k"]), "b": float(gd["b"])}
            if "Ad_gap" in gd:
                Fg, Gg, cg, _ = estimator_model(np.asarray(gd["Ad_gap"], float), np.asarray(gd["Bd_gap"], float),
                                                self.T_offset)
                self.est[g].update({"F_gap": Fg, "G_gap": Gg, "c_gap": cg,
                                    "M_gap": np.asarray(gd["kalman_gain_gap"], float),
                                    "A_gap": np.asarray(gd["A_gap"], float)})
        bl = s.backlash
        self.alpha_b = float(m.get("alpha_backlash", 0.0))
        self.gap_mode = bool(bl.traverse) and self.alpha_b > 0.0 and all("F_gap" in e for e in self.est.values())
        self.traverse_speed = float(bl.traverse_speed)
        self.traverse_time = float(bl.traverse_time)
        self.delay = int(s.horizon.delay)
        # the tip-out reserve (drivesynth.sim.controllers.tip_out_reserve), applied to the demand reference;
        # its floor is the highest of the torque floor table (0 for "closed_throttle"; with "minus_friction"
        # a closed-throttle demand of 0 sits above the floor, the law has authority both ways and none applies)
        self.demand_shaping = tip_out_reserve_shaping(
            float(self._fr_T.max()), s.limits.tip_out_reserve, s.limits.tip_out_reserve_time,
            {int(k): float(gd["ratio"]) for k, gd in data["gears"].items()})
        # the longest plausible traverse: 5 x the gap crossed at traverse_speed
        self.gap_samples_max = int(math.ceil(5.0 * 2.0 * self.alpha_b / self.traverse_speed / self.dt))
        self.reset()

    # -- protocol ------------------------------------------------------------
    def reset(self):
        """Back to the initial state: counters, log, estimator, and fresh OSQP solvers (no warm start left
        over from a previous run, so a run is reproducible)."""
        self.n_fallbacks = 0
        self.n_solves = 0
        self.solve_status_counts = {}
        self._gear = None          # gear of the running estimator (None: not running)
        self._xi = None            # corrected estimate x(k|k) = (alpha_t, omega_e, omega_v, T_load)
        self._xi_pred = None       # predicted estimate x(k|k-1)
        self._u_prev = None        # the torque applied at the previous sample
        self._cmds = []            # the last horizon.delay commands, oldest first (still in the actuator path)
        self._side = 1             # backlash: +1 drive contact, -1 coast contact, 0 in the gap
        self.n_gap_samples = 0     # samples run by the traverse law
        self._gap_run = 0          # consecutive samples in the gap
        self._locked = 0           # consecutive samples with the clutch judged closed
        self._locked_gear = None
        self._log = {k: [] for k in ("t", "gear", "u", "lo", "hi", "demand", "status", "iter", "solve_us",
                                     "fallback")}
        for q in self.qps.values():
            q.setup(self.settings.osqp)

    def bounds(self, omega_e):
        """(T_min, T_max) of the engine torque at engine speed omega_e [rad/s] (tables clamped at their ends)."""
        w = abs(float(omega_e))
        return _interp1(w, self._fr_wl, self._fr_Tl), _interp1(w, self._fl_wl, self._fl_Tl)

    def quasi_static_estimate(self, g, y, T, d):
        """An initial estimate in gear g: the measured speeds, the quasi-static twist under torque T, load d."""
        e = self.est[g]
        we, wv = float(y[0]), float(y[1])
        Tref = float(e["ref"] @ np.array([T, we, wv, d, 1.0]))
        alpha = (Tref - e["b"] * (we / e["r"] - wv)) / e["k"]
        self._side = 1 if alpha >= 0.0 else -1
        return np.array([alpha, we, wv, d])

    def _backlash_transitions(self):
        """The estimator's backlash FSM, after each correction.  In contact (side s = +-1) the first state is
        H_m's shaft twist alpha_t; a twist of the other sign means the shaft unloaded and the gap opened:
        the first state becomes the position in the gap, s alpha_b + alpha_t (the gap runs over
        [-alpha_b, alpha_b], alpha_b the vehicle's half gap at the wheel).  In the gap, leaving
        [-alpha_b, alpha_b] is the contact on that side, with the overshoot as the new twist."""
        xi, ab = self._xi, self.alpha_b
        if self._side != 0 and self._side * xi[0] < 0.0:
            xi[0] = self._side * ab + xi[0]
            self._side = 0
        if self._side == 0 and abs(xi[0]) > ab:
            self._side = 1 if xi[0] > 0.0 else -1
            xi[0] -= self._side * ab

    def _traverse(self, g, y, T_d, lo, hi, up):
        """The gap-traverse law: the engine torque that brings the relative speed omega_e / r - omega_v to
        +-traverse_speed (towards the contact the demand's shaft torque asks for) with time constant
        traverse_time, from H_m with the shaft free (the gap model); clipped to the bounds and rate window."""
        e = self.est[g]
        xi = self._xi
        Tref = float(e["ref"] @ np.array([T_d, xi[1], xi[2], xi[3], 1.0]))
        target = self.traverse_speed if Tref >= 0.0 else -self.traverse_speed
        r = e["r"]
        v_rel = float(xi[1]) / r - float(xi[2])      # the filtered speeds (raw crank-speed jitter x r J_1 / tau)
        A, x = e["A_gap"], xi[:3]
        dwv = float(A[2] @ x) - xi[3] / float(self.model["J_v_eq"])
        dwe_want = r * ((target - v_rel) / self.traverse_time + dwv)
        T = self.T_offset + (dwe_want - float(A[1] @ x)) * float(self.model["J_1"])
        return min(max(T, max(lo, up - self.du_max)), min(hi, up + self.du_max))

    def road_load(self, omega_v):
        """H_m's flat-road load at wheel speed omega_v: (T_roll + c_air omega_v^2) sign(omega_v)."""
        m = self.model
        if abs(omega_v) <= 1e-3:
            return 0.0
        return math.copysign(float(m["T_roll"]) + float(m["air_coef"]) * omega_v * omega_v, omega_v)

    def solve_qp(self, gear, xhat, T_d, u_prev, omega_e, bounds=None):
        """One MPC solve in ``gear`` from the estimate ``xhat`` = (alpha_t, omega_e, omega_v, T_load):
        (first move [N m], OSQP status value, status, iterations, time of update + solve [us], all N torques).

        This is what :meth:`output` does each sample (the solver keeps its warm start); the first move is
        returned as OSQP gives it (no clipping, no fallback).  ``bounds``: (T_min, T_max) if already known."""
        lo, hi = self.bounds(omega_e) if bounds is None else bounds
        q = self.qps[int(gear)]
        th = q.set_params(xhat, T_d, min(max(u_prev, lo), hi), lo, hi)
        qv = q.Gq @ th
        t0 = time.perf_counter()
        x, st, name, it = q.solve(qv)
        us = (time.perf_counter() - t0) * 1e6
        return float(x[0]) * q.s_u, st, name, it, us, np.asarray(x) * q.s_u

    def output(self, t, y, ref, gear=1):
        u = self._output(t, y, ref, gear)
        if self.delay > 0:
            self._cmds.append(u)
            del self._cmds[:-self.delay]
        return u

    def _delayed_start(self, e, xi):
        """The estimate propagated over the commands still in the actuator path (horizon.delay samples of
        H_m in contact), and the last of them: where the QP's first move will act, and the torque before it."""
        x = xi
        for u in self._cmds:
            x = e["F"] @ x + e["G"] * u + e["c"]
        return x, self._cmds[-1]

    def _output(self, t, y, ref, gear=1):
        T_d = float(np.atleast_1d(ref)[0])
        lo, hi = self.bounds(y[0])
        g = None if gear is None else int(gear)
        why = None
        if g not in self.qps:
            why = "pass-through (no MPC in this gear)"
            self._locked = 0
        elif (abs(float(y[0]) - self.est[g]["r"] * float(y[1]))
              > (self.release_speed if self._gear == g else self.slip_speed)
              and not (self._gear == g and self._side == 0 and self._gap_run < self.gap_samples_max)):
            # (in the gap the engine runs ahead of the wheels by design, r * traverse_speed at the engine:
            # that is a slip only when the traverse takes far longer than the gap should)
            why = "pass-through (clutch slipping)"
            self._locked = 0
        else:
            self._locked = self._locked + 1 if self._locked_gear == g else 1
            self._locked_gear = g
            if self._locked < self.engage_samples:
                why = "pass-through (clutch engaging)"
        if why is not None:
            self._gear = None
            self._xi = None
            u = min(max(T_d, lo), hi)
            self._record(t, g, u, lo, hi, T_d, why, 0, 0.0, False)
            return u
        up = min(max(T_d if self._u_prev is None else self._u_prev, lo), hi)
        if self._gear != g:   # (re)start the estimator in this gear
            self._xi_pred = self.quasi_static_estimate(g, y, up, self.road_load(float(y[1])))
            self._gear = g
        e = self.est[g]
        xp = self._xi_pred
        M = e["M_gap"] if self._side == 0 else e["M"]
        self._xi = xi = xp + M @ (np.asarray(y, float)[:2] - xp[1:3])
        if self.gap_mode:
            self._backlash_transitions()
            self._gap_run = self._gap_run + 1 if self._side == 0 else 0
            if self._side == 0:
                self.n_gap_samples += 1
                u = self._traverse(g, y, T_d, lo, hi, up)
                self._record(t, g, u, lo, hi, T_d, GAP_STATUS, 0, 0.0, False)
                return u
        xq = xi
        if self.delay > 0 and len(self._cmds) == self.delay:
            xq, up = self._delayed_start(e, xi)
            up = min(max(up, lo), hi)
        u0, st, name, it, us, _ = self.solve_qp(g, xq, T_d, up, y[0], (lo, hi))
        self.n_solves += 1
        self.solve_status_counts[name] = self.solve_status_counts.get(name, 0) + 1
        fb = not (st == OSQP_SOLVED and math.isfinite(u0))
        if fb:
            self.n_fallbacks += 1
            u0 = T_d   # the safe torque: the rate-limited demand (clipped just below)
        u = min(max(u0, max(lo, up - self.du_max)), min(hi, up + self.du_max))
        self._record(t, g, u, lo, hi, T_d, name, it, us, fb)
        return u

    def update(self, u_applied):
        """Feed the torque actually applied over the sample (after saturation / delay) to the estimator."""
        ua = float(u_applied)
        self._u_prev = ua
        if self._gear is not None and self._xi is not None:
            e = self.est[self._gear]
            if self._side == 0:
                self._xi_pred = e["F_gap"] @ self._xi + e["G_gap"] * ua + e["c_gap"]
            else:
                self._xi_pred = e["F"] @ self._xi + e["G"] * ua + e["c"]

    def step(self, t, y, ref, gear=1):
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u

    # -- diagnostics ---------------------------------------------------------
    def _record(self, t, g, u, lo, hi, T_d, status, it, us, fb):
        L = self._log
        L["t"].append(float(t))
        L["gear"].append(-99 if g is None else g)
        L["u"].append(u)
        L["lo"].append(lo)
        L["hi"].append(hi)
        L["demand"].append(T_d)
        L["status"].append(status)
        L["iter"].append(it)
        L["solve_us"].append(us)
        L["fallback"].append(fb)

    def history(self) -> dict:
        """Per sample since :meth:`reset`: t, gear, command u, bounds lo / hi, demand, solver status (strings;
        "pass-through (...)" or "gap traverse" where no QP was solved), iterations, time of update + solve [us]
        and fallback flag, as numpy arrays (status as a list); ``mpc`` flags the samples with a QP solve,
        ``gap`` those of the backlash traverse law."""
        out = {k: np.asarray(v) for k, v in self._log.items() if k != "status"}
        out["status"] = list(self._log["status"])
        out["gap"] = np.array([st == GAP_STATUS for st in self._log["status"]], bool)
        out["mpc"] = np.array([not (st.startswith("pass-through") or st == GAP_STATUS) for st in self._log["status"]],
                              bool)
        return out

    def estimate(self):
        """The current corrected estimate (alpha_t, omega_e, omega_v, T_load), or None."""
        return None if self._xi is None else self._xi.copy()


def design_summary(content: dict) -> dict:
    """What ``drivesynth design mpc --json`` prints: per gear the discrete model, the Kalman gain, the
    shaft-torque reference and the QP's size and conditioning (rebuilt from the content)."""
    settings = settings_from_dict(content["settings"], "gain file: settings")
    gears = {}
    for key, gd in sorted(content["gears"].items(), key=lambda kv: int(kv[0])):
        q = GearQP(gd, settings, content["model"])
        ev = np.linalg.eigvalsh(q.H)
        gears[key] = {"Ad": gd["Ad"], "Bd": gd["Bd"], "kalman_gain": gd["kalman_gain"],
                      "shaft_reference": gd["shaft_reference"], "shuffle_hz": gd["shuffle_hz"],
                      "qp": {"variables": q.N, "constraints": 2 * q.N, "nnz_P": int(q.P.nnz), "nnz_A": int(q.A.nnz),
                             "P_eigenvalues": [float(ev.min()), float(ev.max())]}}
    return {"kind": KIND, "name": content["name"], "vehicle": content["vehicle"], "dt": content["dt"],
            "horizon": content["settings"]["horizon"], "weights": content["settings"]["weights"],
            "limits": content["limits"], "osqp": content["settings"]["osqp"], "gears": gears}


def controller_from_gains(data: dict) -> MPCController:
    """The MPC controller of a gain file (the QPs rebuilt deterministically from its model, weights, limits)."""
    if data.get("kind") != KIND:
        raise InputError(f"kind: gain file is a {data.get('kind')!r} file, not 'mpc'; fix: load it with its own kind")
    for key in ("model", "limits", "gears"):
        if key not in data:
            raise InputError(f"{key}: missing key in MPC gain file; fix: re-run drivesynth design mpc")
    return MPCController(data)


__all__ = ["GearQP", "MPCController", "MPCSettings", "controller_from_gains", "design", "design_summary",
           "load_settings", "settings_from_dict"]
