"""Identification of H_m's driveline damping b_i from H_M's time response (Sec. 4.3).

The paper: "The damping coefficients b_i, instead, have not been identified
analytically but obtained from the time response."  Method, per gear:

1. **Experiment on H_M.**  Clutch closed at full pressure, t_engine = 110 C
   (the temperature of H_m's friction line), engine at
   ω_op = idle + 0.25 (max − idle) (2026 rpm for the default car), engine
   torque T_e0 = T_fric(ω_op) + 0.1 T^max(P_max) (a net drive torque of 10 % of
   the clutch capacity, which keeps the backlash in contact on the drive side
   and the clutch springs inside one segment), then at t_s = 0.3 s a step
   ΔT_e = 0.025 T^max(P_max).  H_M is run twice, with and without the step;
   the difference Δω_e(t), Δω_vehicle(t) over the 2 s after the step is the
   small-signal step response of H_M at that operating point (the difference
   cancels the slow drift of the operating point).  Any FSM transition of H_M
   after the step is recorded (``hm_events_after_step``); for the default car
   only the tire's hysteresis branch changes, in 1st gear.
2. **H_M's shuffle.**  A damped sinusoid c + A e^(−σt) cos(ω_d t + φ) is
   fitted (scipy.optimize.least_squares) to the twist rate
   Δ(ω_e / r − ω_vehicle), in which the rigid-body motion cancels: ω_d / 2π is
   the frequency of H_M's response, ζ = σ / √(σ² + ω_d²) its damping ratio.
3. **b_i.**  method "lsq" (default): b_i minimises the least-squares distance
   between H_m's linear step response (A_i, B_i of eqs. 42-45 with k_i from
   eq. 38) and H_M's, both outputs Δω_e and Δω_v, each scaled by the rms of
   H_M's response (scipy.optimize.least_squares on log b_i).  method
   "decay": b_i such that H_m's shuffle has H_M's damping ratio ζ.

The fit residual reported is ||r|| / ||y_HM|| over the stacked scaled outputs.
With "lsq" a frequency mismatch between H_m and H_M (k_i is fixed by eq. 38)
is partly absorbed as extra damping: compare ``zeta`` of H_m with ``zeta_HM``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq, least_squares

from drivesynth.base.errors import InputError
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.params import build_params, overall_ratios
from drivesynth.models.reduced.reduction import DampingFit
from drivesynth.sim.simulate import simulate
from drivesynth.spec import Scenario

T_STEP = 0.3          # s: time of the torque step
WINDOW = 2.0          # s: response window after the step
OUT_DT = 1e-3         # s
SPEED_FRACTION = 0.25  # ω_op = idle + 0.25 (max - idle)
PRELOAD = 0.10        # net drive torque as a fraction of the clutch capacity at P_max
STEP = 0.025          # torque step as a fraction of the clutch capacity at P_max
T_ENGINE = 110.0


def operating_point(veh, gear: int) -> dict:
    P = build_params(veh)
    r = float(overall_ratios(veh)[gear + 1])
    e = veh.engine
    w_op = e.idle_speed + SPEED_FRACTION * (e.max_speed - e.idle_speed)
    cap = veh.clutch.capacity(veh.clutch.P_max)
    te0 = float(t_fric(P, w_op, T_ENGINE)) + PRELOAD * cap
    return {"gear": gear, "ratio": r, "omega_e": w_op, "speed_kmh": w_op / r * veh.tire.R_eff * 3.6,
            "T_e0": te0, "dT_e": STEP * cap, "t_step": T_STEP, "window_s": WINDOW, "t_engine_C": T_ENGINE}


def step_scenario(veh, op: dict, with_step: bool):
    te1 = op["T_e0"] + (op["dT_e"] if with_step else 0.0)
    d = {"scenario": {"name": f"Hm_ident_gear_{op['gear']}", "description": "torque step for the b_i fit",
                      "duration": T_STEP + WINDOW, "dt": 0.01, "output_dt": OUT_DT},
         "initial": {"gear": op["gear"], "speed_kmh": op["speed_kmh"], "clutch": "close"},
         "inputs": {"T_e": {"t": [0.0, T_STEP], "value": [op["T_e0"], te1], "interp": "step"},
                    "P_clutch": veh.clutch.P_max, "gear": op["gear"], "slope": 0.0, "T_brake": 0.0,
                    "t_engine": T_ENGINE}}
    return Scenario.from_dict(d, source="<H_m identification>")


def hm_step_response(veh, gear: int) -> dict:
    """H_M's small-signal step response in ``gear`` (difference of two runs), see the module docstring."""
    op = operating_point(veh, gear)
    base = simulate(veh, step_scenario(veh, op, False))
    step = simulate(veh, step_scenario(veh, op, True))
    for res in (base, step):
        if not res.ok:
            raise InputError(f"vehicle {veh.meta.name}: the H_M run that identifies b_{gear} failed "
                             f"({res.counters['status']}); fix: check the vehicle spec, or give b explicitly "
                             "to reduce(veh, b=...)")
    m = (step.t >= T_STEP - 1e-9) & (step.t <= T_STEP + WINDOW + 1e-9)
    ev = [(e["fsm"], e["from"], e["to"]) for e in step.events_table() if e["time"] >= T_STEP]
    return {"op": op, "t": step.t[m] - T_STEP,
            "d_omega_e": (step["omega_e"] - base["omega_e"])[m],
            "d_omega_v": (step["omega_vehicle"] - base["omega_vehicle"])[m],
            "events": ev}


def fit_damped_sine(t, y) -> dict:
    """Least-squares fit of c + A e^(−σt) cos(ω_d t + φ) to y(t); start from the FFT peak in 0.3-30 Hz."""
    yc = y - y.mean()
    nfft = 16 * len(y)
    spec = np.abs(np.fft.rfft(yc * np.hanning(len(y)), nfft))
    f = np.fft.rfftfreq(nfft, t[1] - t[0])
    band = (f > 0.3) & (f < 30.0)
    f0 = f[band][np.argmax(spec[band])]
    a0 = float(np.max(np.abs(yc)))

    def res(p):
        c, A, sig, wd, ph = p
        return c + A * np.exp(-sig * t) * np.cos(wd * t + ph) - y

    best = None
    for ph0 in (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi):
        s = least_squares(res, [0.0, a0, 1.0, 2 * math.pi * f0, ph0], method="lm")
        if best is None or s.cost < best.cost:
            best = s
    c, A, sig, wd, ph = best.x
    wd = abs(wd)
    return {"f_d_hz": wd / (2 * math.pi), "sigma": float(sig), "zeta": float(sig / math.hypot(sig, wd)),
            "f_n_hz": math.hypot(sig, wd) / (2 * math.pi),
            "residual": float(np.linalg.norm(best.fun) / max(np.linalg.norm(y), 1e-300))}


def linear_step_response(A, B, t, du) -> np.ndarray:
    """x(t) of ẋ = A x + B du (constant du), x(0) = 0, for every t: V diag((e^{λt}−1)/λ) V⁻¹ B du."""
    lam, V = np.linalg.eig(A)
    c = np.linalg.solve(V, B @ du)
    lt = np.outer(t, lam)
    phi = np.where(np.abs(lam) > 1e-12, np.expm1(lt) / np.where(np.abs(lam) > 1e-12, lam, 1.0), t[:, None])
    return np.real((phi * c) @ V.T)


def identify_damping(veh, rm, gear: int, method: str = "lsq"):
    """(DampingFit, b_i) for ``gear`` of the reduced model ``rm`` (k_i already set)."""
    hm = hm_step_response(veh, gear)
    t, ye, yv = hm["t"], hm["d_omega_e"], hm["d_omega_v"]
    op = hm["op"]
    r = op["ratio"]
    sine = fit_damped_sine(t, ye / r - yv)
    B = rm.B(gear)
    du = np.array([op["dT_e"], 0.0])
    se = float(np.sqrt(np.mean(ye ** 2)))
    sv = float(np.sqrt(np.mean(yv ** 2)))
    y_all = np.concatenate([ye / se, yv / sv])

    def residual(b):
        x = linear_step_response(rm.a_with(gear, b), B, t, du)
        return np.concatenate([(x[:, 1] - ye) / se, (x[:, 2] - yv) / sv])

    gm = rm.gears[gear]
    j1 = rm.J_1 * gm.ratio ** 2
    j_red = j1 * rm.J_v_eq / (j1 + rm.J_v_eq)
    b_crit = 2.0 * math.sqrt(gm.k * j_red)         # critical damping of the two-mass shuffle
    if method == "lsq":
        b0 = max(sine["zeta"], 0.01) * b_crit
        sol = least_squares(lambda p: residual(math.exp(p[0])), [math.log(b0)],
                            bounds=([math.log(1e-6 * b_crit)], [math.log(10.0 * b_crit)]))
        b = math.exp(sol.x[0])
    else:
        target = sine["zeta"]
        lo, hi = 1e-6 * b_crit, 0.99 * b_crit

        def dz(bb):
            return rm.shuffle(gear, bb)["zeta"] - target

        if dz(lo) > 0 or dz(hi) < 0:
            raise InputError(f"gear {gear}: H_M's damping ratio {target:.3g} is out of H_m's range; "
                             "fix: use b_method='lsq' or give b explicitly")
        b = brentq(dz, lo, hi, xtol=1e-10 * b_crit)
    res = residual(b)
    x = linear_step_response(rm.a_with(gear, b), B, t, du)
    fit = DampingFit(
        method=method,
        residual=float(np.linalg.norm(res) / np.linalg.norm(y_all)),
        residual_omega_e=float(np.linalg.norm(x[:, 1] - ye) / np.linalg.norm(ye)),
        residual_omega_v=float(np.linalg.norm(x[:, 2] - yv) / np.linalg.norm(yv)),
        f_HM_hz=sine["f_d_hz"], zeta_HM=sine["zeta"], f_n_HM_hz=sine["f_n_hz"],
        sine_fit_residual=sine["residual"], operating_point=op,
        hm_events_after_step=[list(e) for e in hm["events"]],
    )
    return fit, float(b)
