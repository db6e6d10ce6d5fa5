"""Anti-shuffle LQR with a steady-state Kalman filter, per gear, on H_m (issue 4, item 2).

Plant (H_m, clutch closed, gear g; docs/model.md "H_m"): x = (alpha_t, omega_e, omega_v),
inputs T_e - T_offset and the road-load torque T_load, measured y = (omega_e, omega_v)
(``ReducedModel.statespace(g)``).  r = tau_g tau_diff, k = k_g, b = b_g, J_1 = J_e + J_clutch_eq,
J_v = J_v_eq; the wheel (semi-axle) torque is T_sma = k alpha_t + b s with the twist rate
s = omega_e / r - omega_v.

**The driver's demand in the wheel-torque domain.**  With the net engine torque
n = T_e - T_offset - (b_e + B_p) omega_e and the wheel-side load w = b_v omega_v + T_load, H_m's
twist obeys exactly (no approximation: the rigid-body speed only enters through n and w)

    d alpha_t/dt = s,   ds/dt = n / (r J_1) - c T_sma + w / J_v,   c = 1/(r^2 J_1) + 1/J_v.

A rigid, shuffle-free driveline with the same inertias (ds/dt = s = 0) would carry

    T_ref = (J_v r n_dem + r^2 J_1 w) / (J_v + r^2 J_1),   n_dem = T_e_demand - T_offset - (b_e + B_p) omega_e,

which is the reference: the vehicle is to accelerate as the open-loop car would with the
demanded engine torque, without the shuffle.  (At constant speed T_ref = r n_dem, all of
the net demanded torque at the wheel.)

**LQR (design model).**  With T_e = T_e_demand + dT and eps = alpha_t - T_ref / k, the twist
dynamics are ds/dt = dT / (r J_1) - c (k eps + b s), eps' = s (T_ref held), a 2-state
oscillator that is H_m's shuffle: it is obtained from ``rm.statespace(g)`` by the change of
variables (alpha_t, omega_e, omega_v) -> (alpha_t, s, omega_v) after moving the friction
terms into n and w (:func:`shuffle_model`, which checks that the rigid-body speed decouples),
then discretised by zero-order hold at dt (``control.c2d``) and augmented with the discrete
integral of the tracking error e = T_ref - T_sma = -(k eps + b s):

    z = (eps, s, x_i),  z+ = A z + B dT,  A = [[Ad, 0], [-dt k, -dt b, 1]],  B = [Bd; 0].

Q = q_s s^2 + q_e e^2 + q_i x_i^2, R = 1 / torque_max^2 (Bryson's rule, settings [lqr]);
K = (R + B'PB)^-1 B'PA from the discrete Riccati equation (``control.dlqr``).

**Kalman filter.**  x_e = (alpha_t, omega_e, omega_v, T_load): H_m with its load input made a
random-walk state (so that the estimate is unbiased on slopes and with rolling resistance),
discretised by ZOH; process noise on the engine torque (sigma_engine_torque, held over the
sample) and on T_load (sigma_load_torque^2 dt per sample), measurement noise sigma_omega_e,
sigma_omega_v (settings [kalman]).  Steady-state gain from the DARE of the dual problem
(``control.dlqe``), used in the current-estimate form:

    x_f = x_p + M (y - C x_p),   x_p+ = Phi x_f + Gamma (u_applied - T_offset),   L = Phi M.

**One linear controller.**  The whole law (filter, reference, LQR, integrator, offsets) is
one gear-scheduled :class:`~drivesynth.sim.controllers.LinearController` (runs inside the
compiled loop), inputs v = (omega_e, omega_v, T_e_demand, one), state
x_c = (x_p (4), x_u), where x_u = -K_i x_i is the integrator held as a torque [N m] so that
it keeps its meaning when K_i changes with the gear.  E feeds the applied (clipped, delayed)
torque to the filter, so saturation does not wind the estimate up; the integrator is
conditioned (Hanus): it integrates the error of the realisable demand
T_dem + anti_windup (u_applied - u_command) / D_dem, the demand that would have produced the
applied torque (linear in x_c, v and u_applied, so it fits the A, B, E form).

Gear changes: the estimate and the integrator are carried from gear to gear (bumpless:
the same physical state in every gear, the new gear's filter corrects alpha_t and omega_e
after the synchroniser); in neutral and reverse (and gears without a design) the demand is
passed through (D = [0, 0, 1, 0]), the filter follows the measured speeds with alpha_t = 0
(H_m's neutral) and holds the load estimate, and the integrator is reset to zero.  The
filter assumes a closed clutch: the law is meant for driving with the clutch engaged
(tip-in / tip-out), not for launches or shifts with the clutch open or slipping (the
compiled loop schedules on the gear only).

Start: x_c = 0 would start the filter at zero speeds.  :meth:`LqrController.initial_state`
gives the state consistent with the first measurement (H_m's quasi-static state: the
driveline accelerating as one body under the demand and H_m's flat-road load);
:func:`prime` sets ``x0`` to it for a scenario, ``reset(y0, ref0, gear)`` sets it from a
measurement.

Torque limits (settings [limits]): u_min "closed_throttle" is T_e = 0 (T_e is the combustion
torque; the models subtract T_fric, so a closed throttle brakes with the full friction),
u_max "full_load_curve" the vehicle's full-load curve at the measured engine speed (the
compiled loop interpolates it every sample; clamped at the table's ends), "full_load_min" the
smallest torque of the curve (deliverable at every speed), "full_load_max" its peak, or a number.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, Field, model_validator

from drivesynth.base.errors import InputError
from drivesynth.sim.controllers import LinearController, tip_out_reserve_shaping
from drivesynth.spec.common import Num, Pos, SpecModel, Str, problem, read_toml, repo_root, validate_model
from drivesynth.synth.common.settings import TipOutReserveSettings

KIND = "lqr"
SETTINGS_REL = Path("controllers") / "settings" / "lqr.toml"
GAINS_REL = Path("controllers") / "gains" / "lqr_default.json"
REF_NAMES = ("T_e_demand", "one")
INPUT_NAMES = ("omega_e", "omega_vehicle", "T_e_demand", "one")
ESTIMATOR_STATES = ("alpha_t", "omega_e", "omega_v", "T_load")
CONTROLLER_STATES = ESTIMATOR_STATES + ("x_u",)
DESIGN_STATES = ("eps", "s", "x_i")
ALL_GEARS = (-1, 0, 1, 2, 3, 4, 5)


# ---------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------

GearNum = Annotated[int, Field(ge=1, le=5, strict=True)]


class DesignSection(SpecModel):
    """[design]"""

    name: Str = Field(description="the design name written to the gain file")
    dt: Annotated[Pos, Field(le=1.0)] = Field(description="the controller sample time in s")
    gears: Annotated[tuple[GearNum, ...], Field(min_length=1)] = Field(
        description="the forward gears (1..5) to design an LQR for")
    b_method: Literal["lsq", "decay"] = Field(description="the identification method of H_m's b_i")

    @model_validator(mode="after")
    def _unique(self):
        if len(set(self.gears)) != len(self.gears):
            raise problem("lists a gear twice", "list each gear of {desc} once", got=self.gears, key="gears")
        return self


class LqrSection(SpecModel):
    """[lqr]: Bryson maxima (weight = 1 / max^2)."""

    twist_rate_max: Pos = Field(description="the acceptable twist rate omega_e/r - omega_v in rad/s")
    error_max: Pos = Field(description="the acceptable wheel-torque tracking error in N m")
    integral_max: Pos = Field(description="the acceptable integral of the tracking error in N m s")
    torque_max: Pos = Field(description="the acceptable engine-torque correction in N m")
    anti_windup: Annotated[Num, Field(ge=0.0, le=1.0)] = Field(
        description="the anti-windup conditioning gain of the integrator (0 to 1)")


class KalmanSection(SpecModel):
    """[kalman]: noise levels of the steady-state Kalman filter."""

    sigma_omega_e: Pos = Field(description="the engine speed measurement noise (standard deviation) in rad/s")
    sigma_omega_v: Pos = Field(description="the vehicle speed measurement noise (standard deviation) in rad/s")
    sigma_engine_torque: Pos = Field(description="the engine torque process noise (standard deviation) in N m")
    sigma_load_torque: Pos = Field(description="the road-load random-walk intensity in N m/sqrt(s)")


def _limit(names: tuple[str, ...]):
    """A torque limit: one of ``names`` or a finite number (N m)."""
    choices = " or ".join(f'"{n}"' for n in names)

    def check(v):
        if isinstance(v, str):
            if v in names:
                return v
            raise problem(f"unknown limit rule \"{v}\"", f"use {choices} or a number in N m", got=v)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise problem(f"must be {choices} or a finite number", f"give {{desc}} as {choices} or a number in N m",
                          got=v)
        return float(v)

    return Annotated[Any, AfterValidator(check)]


class LimitsSection(TipOutReserveSettings):
    """[limits]: the engine-torque command limits and the tip-out reserve."""

    u_min: _limit(("closed_throttle",)) = Field(description="the lower engine-torque limit")
    u_max: _limit(("full_load_curve", "full_load_min", "full_load_max")) = Field(
        description="the upper engine-torque limit")


class LqrSettings(SpecModel):
    """The whole controllers/settings/lqr.toml."""

    design: DesignSection = Field(description="the [design] table")
    lqr: LqrSection = Field(description="the [lqr] table")
    kalman: KalmanSection = Field(description="the [kalman] table")
    limits: LimitsSection = Field(description="the [limits] table")


def default_settings_path() -> Path:
    root = repo_root()
    return (root / SETTINGS_REL) if root is not None else SETTINGS_REL


def load_settings(path: str | os.PathLike[str] | None = None) -> LqrSettings:
    """Read and validate LQR design settings (default controllers/settings/lqr.toml); SpecError on problems."""
    p = default_settings_path() if path is None else Path(path)
    data = read_toml(p)
    return validate_model(LqrSettings, data, str(p))


# alias with the kind in its name (the CLI's naming)
load_settings_lqr = load_settings


def _as_settings(settings: Any) -> LqrSettings:
    if settings is None:
        return load_settings()
    if isinstance(settings, LqrSettings):
        return settings
    if isinstance(settings, dict):
        return validate_model(LqrSettings, settings, "settings")
    if isinstance(settings, (str, os.PathLike)):
        return load_settings(settings)
    raise InputError(f"settings: cannot use a {type(settings).__name__}; fix: give a settings file path, "
                     "a dict or the result of load_settings()")


# ---------------------------------------------------------------------------
# Models
# ---------------------------------------------------------------------------


def shuffle_model(rm, gear: int) -> tuple[np.ndarray, np.ndarray, dict]:
    """The continuous shuffle subsystem (alpha_t, s) of H_m in gear ``gear``, input dT = T_e - T_e_demand.

    Derived from ``rm.statespace(gear)``: move the engine friction (b_e + B_p) omega_e into the
    input and b_v omega_v into the load, change variables to (alpha_t, s, omega_v); the first two
    rows then no longer depend on omega_v (checked) and are the subsystem.
    """
    ss = rm.statespace(gear)
    A, B = np.asarray(ss.A, float), np.asarray(ss.B, float)
    gm = rm.gear_model(gear)
    r = gm.ratio
    Af = A + np.outer(B[:, 0], [0.0, rm.b_e + rm.B_p, 0.0]) + np.outer(B[:, 1], [0.0, 0.0, -rm.b_v_eq])
    T = np.array([[1.0, 0.0, 0.0], [0.0, 1.0 / r, -1.0], [0.0, 0.0, 1.0]])
    Ti = np.linalg.inv(T)
    At = T @ Af @ Ti
    Bt = T @ B
    scale = np.max(np.abs(At[:2, :2]))
    coupling = float(np.max(np.abs(At[:2, 2])) / scale)
    if coupling > 1e-12:  # a bug in H_m or here, not a user error
        raise RuntimeError(f"gear {gear}: the rigid-body speed does not decouple from the twist ({coupling:.2e})")
    info = {"ratio": r, "k": gm.k, "b": gm.b,
            "c": 1.0 / (r * r * rm.J_1) + 1.0 / rm.J_v_eq, "coupling_residual": coupling}
    return At[:2, :2].copy(), Bt[:2, :1].copy(), info


def _c2d(A, B, dt):
    import control

    C = np.eye(A.shape[0])
    D = np.zeros((A.shape[0], B.shape[1]))
    sd = control.c2d(control.ss(A, B, C, D), dt, method="zoh")
    return np.asarray(sd.A, float), np.asarray(sd.B, float)


def lqr_design_model(rm, gear: int, dt: float):
    """Discrete augmented design model z = (eps, s, x_i): (A, B, info)."""
    A2, B2, info = shuffle_model(rm, gear)
    Ad, Bd = _c2d(A2, B2, dt)
    k, b = info["k"], info["b"]
    A = np.zeros((3, 3))
    A[:2, :2] = Ad
    A[2] = [-dt * k, -dt * b, 1.0]
    B = np.zeros((3, 1))
    B[:2] = Bd
    return A, B, {**info, "A_continuous": A2, "B_continuous": B2}


def lqr_weights(st: LqrSettings, k: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """Q on z = (eps, s, x_i) and R on dT from the Bryson maxima."""
    q_s = 1.0 / st.lqr.twist_rate_max ** 2
    q_e = 1.0 / st.lqr.error_max ** 2
    q_i = 1.0 / st.lqr.integral_max ** 2
    c_s = np.array([0.0, 1.0, 0.0])
    c_e = np.array([-k, -b, 0.0])        # e = T_ref - T_sma = -(k eps + b s)
    c_i = np.array([0.0, 0.0, 1.0])
    Q = q_s * np.outer(c_s, c_s) + q_e * np.outer(c_e, c_e) + q_i * np.outer(c_i, c_i)
    R = np.array([[1.0 / st.lqr.torque_max ** 2]])
    return Q, R


def estimator_model(rm, gear: int, dt: float):
    """Discrete (ZOH) H_m with the load as a random-walk state: Phi (4x4), Gamma (4x1), C (2x4)."""
    ss = rm.statespace(gear)
    A, B = np.asarray(ss.A, float), np.asarray(ss.B, float)
    Ae = np.zeros((4, 4))
    Ae[:3, :3] = A
    Ae[:3, 3] = B[:, 1]
    Be = np.zeros((4, 1))
    Be[:3, 0] = B[:, 0]
    Phi, Gamma = _c2d(Ae, Be, dt)
    C = np.zeros((2, 4))
    C[0, 1] = C[1, 2] = 1.0
    return Phi, Gamma, C


def kalman_design(rm, gear: int, st: LqrSettings):
    """Steady-state Kalman filter: dict with Phi, Gamma, C, G, Qn, Rn, P (prior covariance), M, L."""
    import control

    dt = st.design.dt
    Phi, Gamma, C = estimator_model(rm, gear, dt)
    G = np.zeros((4, 2))
    G[:, 0] = Gamma[:, 0]
    G[3, 1] = 1.0
    kf = st.kalman
    Qn = np.diag([kf.sigma_engine_torque ** 2, kf.sigma_load_torque ** 2 * dt])
    Rn = np.diag([kf.sigma_omega_e ** 2, kf.sigma_omega_v ** 2])
    L, P, _ = control.dlqe(Phi, G, C, Qn, Rn)
    L = np.asarray(L, float)
    P = np.asarray(P, float)
    P = 0.5 * (P + P.T)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)   # current-estimate (filter) gain
    return {"Phi": Phi, "Gamma": Gamma, "C": C, "G": G, "Qn": Qn, "Rn": Rn, "P": P, "M": M, "L": Phi @ M,
            "L_dlqe": L}


# ---------------------------------------------------------------------------
# The controller matrices
# ---------------------------------------------------------------------------


def controller_matrices(rm, gear: int, K: np.ndarray, kf: dict, st: LqrSettings) -> dict:
    """A, B, C, D, E of the whole law in gear ``gear`` (x_c = (x_p, x_u), v = (omega_e, omega_v, T_dem, one))."""
    gm = rm.gear_model(gear)
    r, k, b = gm.ratio, gm.k, gm.b
    J1, Jv = rm.J_1, rm.J_v_eq
    dt = st.design.dt
    gamma = st.lqr.anti_windup
    Phi, Gam, Ce, M = kf["Phi"], kf["Gamma"], kf["C"], kf["M"]
    F = np.eye(4) - M @ Ce
    a_n = Jv / (Jv + r * r * J1)
    a_w = r * r * J1 / (Jv + r * r * J1)
    # T_ref = t_x x_f + t_d T_dem + t_1 one
    t_x = np.array([0.0, -a_n * r * (rm.b_e + rm.B_p), a_w * rm.b_v_eq, a_w])
    t_d = a_n * r
    t_1 = -a_n * r * rm.T_offset
    a_x = np.array([1.0, 0.0, 0.0, 0.0])
    s_x = np.array([0.0, 1.0 / r, -1.0, 0.0])
    h_x = np.array([k, b / r, -b, 0.0])     # T_sma
    K_eps, K_s, K_i = (float(v) for v in np.ravel(K))
    # dT_fb = -K_eps (alpha - T_ref / k) - K_s s  =  G_x x_f + G_d T_dem + G_1
    G_x = -K_eps * (a_x - t_x / k) - K_s * s_x
    G_d = K_eps * t_d / k
    G_1 = K_eps * t_1 / k
    n = 5
    C = np.zeros((1, n))
    C[0, :4] = G_x @ F
    C[0, 4] = 1.0
    D = np.zeros((1, 4))
    D[0, :2] = G_x @ M
    D[0, 2] = 1.0 + G_d
    D[0, 3] = G_1
    # e = T_ref - T_sma = (t_x - h_x) x_f + t_d T_dem + t_1
    e_x = t_x - h_x
    A = np.zeros((n, n))
    B = np.zeros((n, 4))
    E = np.zeros(n)
    A[:4, :4] = Phi @ F
    B[:4, :2] = Phi @ M
    B[:4, 3] = -Gam[:, 0] * rm.T_offset
    E[:4] = Gam[:, 0]
    # x_u+ = x_u - K_i dt e(T_dem_r): the integrator sees the realisable demand (Hanus conditioning)
    # T_dem_r = T_dem + gamma (u_applied - u_command) / D_dem, u_command = C x_c + D v, which is the
    # demand that would have given the applied torque; linear in (x_c, v, u_applied).
    c_aw = -K_i * dt * t_d * gamma / D[0, 2]
    A[4, :4] = -K_i * dt * (e_x @ F) - c_aw * C[0, :4]
    A[4, 4] = 1.0 - c_aw * C[0, 4]
    B[4, :2] = -K_i * dt * (e_x @ M) - c_aw * D[0, :2]
    B[4, 2] = -K_i * dt * t_d - c_aw * D[0, 2]
    B[4, 3] = -K_i * dt * t_1 - c_aw * D[0, 3]
    E[4] = c_aw
    return {"A": A, "B": B, "C": C, "D": D, "E": E,
            "reference": {"a_n": a_n, "a_w": a_w, "t_x": t_x, "t_d": t_d, "t_1": t_1}}


def passthrough_matrices() -> dict:
    """Neutral / reverse / undesigned gears: T_e = T_e_demand; the filter follows the speeds, alpha_t = 0,
    the load estimate is held, the integrator is reset."""
    n = 5
    A = np.zeros((n, n))
    A[3, 3] = 1.0
    B = np.zeros((n, 4))
    B[1, 0] = 1.0
    B[2, 1] = 1.0
    C = np.zeros((1, n))
    D = np.array([[0.0, 0.0, 1.0, 0.0]])
    return {"A": A, "B": B, "C": C, "D": D, "E": np.zeros(n)}


def closed_loop_matrix(rm, gear: int, ctrl: dict, dt: float) -> np.ndarray:
    """The discrete closed loop of H_m (ZOH, gear ``gear``) and the controller: x = (alpha_t, omega_e, omega_v, x_c)."""
    ss = rm.statespace(gear)
    Phi, Gam = _c2d(np.asarray(ss.A, float), np.asarray(ss.B, float)[:, :1], dt)
    Cp = np.asarray(ss.C, float)
    Ac, Bc, Cc, Dc, Ec = (np.asarray(ctrl[k], float) for k in "ABCDE")
    Dy = Dc[:, :2]
    Ec = Ec.reshape(-1, 1)
    top = np.hstack([Phi + Gam @ Dy @ Cp, Gam @ Cc])
    bot = np.hstack([Bc[:, :2] @ Cp + Ec @ Dy @ Cp, Ac + Ec @ Cc])
    return np.vstack([top, bot])


# ---------------------------------------------------------------------------
# Limits
# ---------------------------------------------------------------------------


def _reserve_block(st: LqrSettings, floor: float, ratios: dict):
    """The tip-out reserve of the gain file (engine side per gear -1..5), or None when off."""
    block = tip_out_reserve_shaping(floor, st.limits.tip_out_reserve, st.limits.tip_out_reserve_time, ratios)
    return None if block is None else {**block, "reserve_wheel": float(st.limits.tip_out_reserve)}


def full_load_curve(veh, st: LqrSettings):
    """(speeds rad/s, torques N m) of the upper limit when it is the full-load curve, else None."""
    if st.limits.u_max != "full_load_curve":
        return None
    return ([float(w) for w in veh.engine.full_load_speed], [float(T) for T in veh.engine.full_load_torque])


def torque_limits(veh, st: LqrSettings, source: str = "settings") -> tuple[float, float, dict]:
    fl = np.asarray(veh.engine.full_load_torque, float)
    lim = st.limits
    if lim.u_min == "closed_throttle":
        lo, how_lo = 0.0, "closed throttle: T_e = 0 (the model subtracts T_fric)"
    else:
        lo, how_lo = float(lim.u_min), "given"
        if lo < 0.0:
            raise InputError(f"{source}: limits.u_min: a combustion torque cannot be negative (got {lo!r}); "
                             'fix: use "closed_throttle" (T_e = 0: the friction brakes) or a number >= 0')
    if lim.u_max == "full_load_curve":
        hi, how_hi = float(fl.max()), "engine.full_load_torque over engine.full_load_speed at the measured speed"
    elif lim.u_max == "full_load_min":
        hi, how_hi = float(fl.min()), "smallest torque of engine.full_load_torque"
    elif lim.u_max == "full_load_max":
        hi, how_hi = float(fl.max()), "largest torque of engine.full_load_torque"
    else:
        hi, how_hi = float(lim.u_max), "given"
        if hi > fl.max():
            raise InputError(f"{source}: limits.u_max: {hi!r} N m exceeds the engine's full-load maximum "
                             f"{float(fl.max())!r} N m; fix: give at most {float(fl.max())!r} or use "
                             '"full_load_min" / "full_load_max"')
    if not hi > lo:
        raise InputError(f"{source}: limits.u_max: must be > limits.u_min = {lo!r} N m (got {hi!r}); "
                         "fix: raise u_max or lower u_min")
    return lo, hi, {"u_min": how_lo, "u_max": how_hi}


# ---------------------------------------------------------------------------
# design()
# ---------------------------------------------------------------------------


def design(veh, settings=None, rm=None) -> dict:
    """Design the gear-scheduled LQR + Kalman filter for vehicle ``veh``; returns the gain-file content."""
    import control

    from drivesynth.reduction import reduce
    from drivesynth.synth.gains import FORMAT, vehicle_block

    st = _as_settings(settings)
    dt = st.design.dt
    u_min, u_max, how = torque_limits(veh, st)
    if rm is None:
        rm = reduce(veh, b_method=st.design.b_method)
    elif rm.vehicle_hash != veh.spec_hash:
        raise InputError("rm: the reduced model was built for another vehicle; fix: pass reduce(veh)")
    gears = {}
    for g in sorted(st.design.gears):
        A, B, info = lqr_design_model(rm, g, dt)
        Q, R = lqr_weights(st, info["k"], info["b"])
        K, P, cl = control.dlqr(A, B, Q, R)
        K = np.asarray(K, float)
        P = np.asarray(P, float)
        P = 0.5 * (P + P.T)
        kf = kalman_design(rm, g, st)
        ctrl = controller_matrices(rm, g, K, kf, st)
        lam_design = np.linalg.eigvals(A - B @ K)
        lam_est = np.linalg.eigvals(kf["Phi"] - kf["L"] @ kf["C"])
        lam_loop = np.linalg.eigvals(closed_loop_matrix(rm, g, ctrl, dt))
        rho = float(np.max(np.abs(lam_loop)))
        if not rho < 1.0:
            raise InputError(f"gear {g}: the closed loop on H_m is unstable (spectral radius {rho:.4f}); "
                             "fix: change the [lqr] / [kalman] settings")
        sh_open = rm.shuffle(g)
        gears[str(g)] = {
            "gear": g, "ratio": info["ratio"], "k": info["k"], "b": info["b"],
            "lqr": {"states": list(DESIGN_STATES), "input": "dT = T_e - T_e_demand",
                    "A_continuous": info["A_continuous"], "B_continuous": info["B_continuous"],
                    "A": A, "B": B, "Q": Q, "R": R, "K": K, "P": P,
                    "closed_loop_eigenvalues": _eig_list(lam_design)},
            "kalman": {"states": list(ESTIMATOR_STATES), "outputs": ["omega_e", "omega_v"],
                       "Phi": kf["Phi"], "Gamma": kf["Gamma"], "C": kf["C"], "G": kf["G"],
                       "Qn": kf["Qn"], "Rn": kf["Rn"], "P": kf["P"], "M": kf["M"], "L": kf["L"],
                       "error_eigenvalues": _eig_list(lam_est)},
            "controller": {k: ctrl[k] for k in "ABCDE"},
            "reference": ctrl["reference"],
            "loop": {"spectral_radius": rho, "eigenvalues": _eig_list(lam_loop),
                     "shuffle_open_loop": {"f_d_hz": sh_open["f_d_hz"], "zeta": sh_open["zeta"]},
                     "shuffle_closed_loop": _shuffle_of(lam_design, dt)},
        }
    pt = passthrough_matrices()
    return {
        "format": FORMAT, "kind": KIND, "name": st.design.name, "vehicle": vehicle_block(veh),
        "settings": st.model_dump(mode="json"), "dt": dt,
        "u_min": u_min, "u_max": u_max, "limits": how, "u_max_curve": full_load_curve(veh, st),
        "tip_out_reserve": _reserve_block(st, u_min, {g: gm["ratio"] for g, gm in gears.items()}),
        "ref_names": list(REF_NAMES), "inputs": list(INPUT_NAMES), "outputs": ["T_e"],
        "controller_states": list(CONTROLLER_STATES),
        "plant": {"model": "H_m", "b_method": st.design.b_method, "J_1": rm.J_1, "J_v_eq": rm.J_v_eq,
                  "b_e": rm.b_e, "B_p": rm.B_p, "b_v_eq": rm.b_v_eq, "T_offset": rm.T_offset,
                  "T_roll": rm.T_roll, "air_coef": rm.air_coef, "v_eps": rm.v_eps},
        "gears": gears,
        "passthrough": {"gears": [g for g in ALL_GEARS if str(g) not in gears], **pt},
    }


def _eig_list(lam) -> list:
    lam = np.asarray(lam, complex)
    order = np.lexsort((lam.imag, -np.abs(lam)))
    return [[float(v.real), float(v.imag)] for v in lam[order]]


def _shuffle_of(lam_d, dt):
    """The shuffle of the LQR design loop (eig(A - B K)): its complex pair as f_n, f_d [Hz] and zeta.
    A loop whose poles are all real (the weights damp the shuffle past critical) has no shuffle
    frequency: f_n null, f_d 0, zeta 1 and ``overdamped`` true."""
    lam = np.asarray(lam_d, complex)
    s = np.log(lam[np.abs(lam) > 0]) / dt
    cand = s[s.imag > 1e-9]
    if cand.size == 0:
        return {"f_n_hz": None, "f_d_hz": 0.0, "zeta": 1.0, "overdamped": True}
    c = cand[np.argmax(cand.imag)]
    wn = abs(c)
    return {"f_n_hz": float(wn / (2 * np.pi)), "f_d_hz": float(c.imag / (2 * np.pi)), "zeta": float(-c.real / wn)}


# ---------------------------------------------------------------------------
# From a gain file
# ---------------------------------------------------------------------------


class LqrController(LinearController):
    """The LQR + Kalman law as a gear-scheduled LinearController (runs in the compiled loop),
    with :meth:`initial_state` to start the filter at the measured state instead of at zero."""

    def __init__(self, *a, init=None, **kw):
        self._init = init or {}
        super().__init__(*a, **kw)

    def initial_state(self, y0, ref0, gear):
        """x_c at t = 0 consistent with the measured speeds ``y0`` = (omega_e, omega_v) and the demand
        ``ref0[0]`` in gear ``gear``: the quasi-static state of H_m (the driveline accelerating as one
        body, H_m's road load on a flat road), the integrator at zero."""
        return initial_controller_state(self._init, y0, ref0, gear)

    def reset(self, y0=None, ref0=None, gear=None):
        """Back to ``x0``; with the first measurement ``y0`` (and ``ref0``, ``gear``) to :meth:`initial_state`."""
        if y0 is None:
            super().reset()
        else:
            self._x = self.initial_state(y0, ref0, 1 if gear is None else gear)


def initial_controller_state(init: dict, y0, ref0, gear) -> np.ndarray:
    """See ``LqrController.initial_state``."""
    y_e, y_v = (float(v) for v in np.ravel(y0)[:2])
    t_dem = float(np.ravel(ref0)[0])
    pl = init["plant"]
    d0 = pl["T_roll"] * float(np.clip(y_v / pl["v_eps"], -1.0, 1.0)) + pl["air_coef"] * y_v * abs(y_v)
    alpha0 = 0.0
    gd = init["gears"].get(str(int(gear)))
    if gd is not None:
        r, k, a_n, a_w = gd["ratio"], gd["k"], gd["a_n"], gd["a_w"]
        n_dem = t_dem - pl["T_offset"] - (pl["b_e"] + pl["B_p"]) * y_e
        alpha0 = (a_n * r * n_dem + a_w * (pl["b_v_eq"] * y_v + d0)) / k
    return np.array([alpha0, y_e, y_v, d0, 0.0])


def prime(ctrl, veh, scen):
    """Set ``ctrl.x0`` to its :meth:`initial_state` at the scenario's initial state (measured speeds,
    demand and gear at t = 0), for simulators that start a LinearController at ``x0``; returns ``ctrl``."""
    from drivesynth.models.detailed import layout as L
    from drivesynth.models.detailed.params import build_params
    from drivesynth.sim.initial import initial_state
    from drivesynth.sim.context import input_schedule

    u = input_schedule(scen)
    x, _, _ = initial_state(veh, build_params(veh), scen, u[0])
    y0 = np.array([x[L.OMEGA_E], x[L.OMEGA_V]])
    ctrl.x0 = np.asarray(ctrl.initial_state(y0, [u[0, L.U_TE], 1.0], int(scen.initial.gear)), float)
    ctrl.reset()
    return ctrl


def controller_from_gains(data: dict):
    """The gear-scheduled LinearController of an LQR gain file."""
    from drivesynth.sim.controllers import N_GEARS

    src = data.get("_path", "gain file")
    try:
        gears = data["gears"]
        pt = data["passthrough"]
        n = len(CONTROLLER_STATES)
        stacks = {"A": np.zeros((N_GEARS, n, n)), "B": np.zeros((N_GEARS, n, 4)),
                  "C": np.zeros((N_GEARS, 1, n)), "D": np.zeros((N_GEARS, 1, 4)), "E": np.zeros((N_GEARS, n))}
        shapes = {"A": (n, n), "B": (n, 4), "C": (1, n), "D": (1, 4), "E": (n,)}
        for g in ALL_GEARS:
            src_m = gears[str(g)]["controller"] if str(g) in gears else pt
            for key, shp in shapes.items():
                M = np.asarray(src_m[key], float)
                if M.shape != shp or not np.all(np.isfinite(M)):
                    raise ValueError(f"gear {g} {key} has shape {M.shape}, expected {shp}")
                stacks[key][g + 1] = M
        dt = float(data["dt"])
        u_min, u_max = float(data["u_min"]), float(data["u_max"])
        curve = data.get("u_max_curve")
        if curve is not None:
            curve = (np.asarray(curve[0], float), np.asarray(curve[1], float))
        ref_names = tuple(data.get("ref_names", REF_NAMES))
        pl = data["plant"]
        init = {"plant": {k: float(pl[k]) for k in ("T_roll", "air_coef", "v_eps", "T_offset", "b_e", "B_p",
                                                    "b_v_eq")},
                "gears": {g: {"ratio": float(d["ratio"]), "k": float(d["k"]),
                              "a_n": float(d["reference"]["a_n"]), "a_w": float(d["reference"]["a_w"])}
                          for g, d in gears.items()}}
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{src}: LQR gain file is malformed ({type(exc).__name__}: {exc}); "
                         "fix: re-run drivesynth design lqr") from None
    if ref_names != REF_NAMES:
        raise InputError(f"{src}: ref_names: expected {list(REF_NAMES)} (got {list(ref_names)}); "
                         "fix: re-run drivesynth design lqr")
    ctrl = LqrController(stacks["A"], stacks["B"], stacks["C"], stacks["D"], stacks["E"], dt=dt, init=init,
                            u_min=u_min, u_max=u_max, u_max_curve=curve, ref_names=REF_NAMES,
                            name=f"LQR+Kalman {data.get('name', '')}".strip(),
                            meta={"kind": KIND, "name": data.get("name"), "vehicle": data.get("vehicle")})
    res = data.get("tip_out_reserve")
    ctrl.demand_shaping = None if not res else {"floor": float(res["floor"]), "tau": float(res["tau"]),
                                                "reserve_by_gear": [float(v) for v in res["reserve_by_gear"]]}
    return ctrl


# ---------------------------------------------------------------------------
# --json summary
# ---------------------------------------------------------------------------


def design_summary(content: dict) -> dict:
    """What ``drivesynth design lqr --json`` prints: per gear the discrete A, B, Q, R and K (and L, M)."""
    out = {"kind": KIND, "name": content["name"], "vehicle": content["vehicle"], "dt": content["dt"],
           "u_min": content["u_min"], "u_max": content["u_max"], "design_states": list(DESIGN_STATES),
           "gears": {}}
    for g, d in content["gears"].items():
        lq, kf = d["lqr"], d["kalman"]
        out["gears"][g] = {"A": lq["A"], "B": lq["B"], "Q": lq["Q"], "R": lq["R"], "K": lq["K"],
                           "kalman_M": kf["M"], "kalman_L": kf["L"],
                           "spectral_radius": d["loop"]["spectral_radius"],
                           "shuffle_open_loop": d["loop"]["shuffle_open_loop"],
                           "shuffle_closed_loop": d["loop"]["shuffle_closed_loop"]}
    return out


__all__ = [
    "LqrController",
    "LqrSettings",
    "controller_from_gains",
    "design",
    "design_summary",
    "kalman_design",
    "load_settings",
    "lqr_design_model",
    "shuffle_model",
]
