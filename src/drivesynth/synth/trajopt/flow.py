"""H_m's flow in each discrete state a plan passes through, as CasADi functions, and the phase sequences.

A plan is a fixed sequence of :class:`Phase` s, one per discrete state of H_m (``MODES``: gear and
clutch Close, neutral and Close, neutral and Open, gear and Slip).  ``_flow_function`` is H_m's flow
in one of them (drivesynth.models.reduced.hybrid, eqs. 29-39) with the vehicle acceleration, its exact
jerk and the torques the constraints need; ``_rk4_function`` integrates it; ``_phases_shift`` /
``_phases_launch`` are the sequences of Sec. 1.3; ``_hold`` integrates the steady hold before a plan.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from drivesynth.synth.trajopt.hm import HmNumbers
from drivesynth.synth.trajopt.settings import LaunchSettings, ShiftSettings

__all__ = ["MODES", "WAIT_ENDS", "Phase"]

MODES = ("close", "neutral", "open", "slip")   # gear+Close, neutral+Close, neutral+Open, gear+Slip

WAIT_ENDS = ("zero_torque", "synchronised", "free", "quasi_static")   # phase ends that wait for a sample


@dataclass
class Phase:
    """One phase of a plan: H_m in one discrete state (``mode``, ``gear``) until its end condition."""

    name: str
    mode: str              # one of MODES
    gear: int              # engaged gear (0 in neutral)
    end: str               # terminal condition: zero_torque | synchronised | free | lock | quasi_static
    sign: float = 1.0      # slip direction (mode "slip")
    min_s: float = 0.0     # shortest duration besides limits.phase_min_s
    released: bool = False  # clutch variant: P_clutch must end within one sample of 0 (the clutch opens next)


def _layout(has_clutch):
    """(index of each state, nx, nu) of the NLP's state (T_e and P_clutch are states, their rates the inputs)."""
    if has_clutch:
        return {"alpha_t": 0, "omega_e": 1, "omega_c": 2, "omega_v": 3, "T_e": 4, "P": 5}, 6, 2
    return {"alpha_t": 0, "omega_e": 1, "omega_v": 2, "T_e": 3}, 4, 1


def _sat(v):
    """sat(v) to [-1, 1] as a CasADi expression."""
    return ca.fmin(ca.fmax(v, -1.0), 1.0)


def _full_load_expr(hm: HmNumbers, w):
    """T_max(omega_e): the spec's full-load curve, linear between its points, constant beyond (as np.interp)."""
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


def _phases_shift(settings: ShiftSettings, hm: HmNumbers):
    """The phases of a shift without / with the clutch (Sec. 1.3) and whether the plan has the clutch states."""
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
    """The phases of a launch: Slip to lock-up, then torque up (with the clutch states)."""
    g = settings.condition.gear
    return [Phase("slip", "slip", g, "lock", sign=1.0), Phase("torque_up", "close", g, "quasi_static")], True
