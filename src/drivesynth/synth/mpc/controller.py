"""The MPC controller of a gain file: gear scheduling and the clutch hand-over, the Kalman filter with
the backlash gap, the engine friction at the measured temperature, the per-sample QP solve with its
fallback, and the log (the formulation: :mod:`drivesynth.synth.mpc`)."""

from __future__ import annotations

import bisect
import math
import time

import numpy as np

from drivesynth.base.errors import InputError, SpecError
from drivesynth.synth.common.kalman import estimator_model
from drivesynth.synth.mpc.layout import GAP_STATUS, KIND, REF_NAMES
from drivesynth.synth.mpc.qp import OSQP_SOLVED, GearQP
from drivesynth.synth.mpc.settings import MPCSettings, settings_from_dict

__all__ = ["MPCController", "controller_from_gains", "interp1"]

#: The fields of the per-sample log, in the order of its tuples (:meth:`MPCController.history`).
LOG_FIELDS = ("t", "gear", "u", "lo", "hi", "demand", "status", "iter", "solve_us", "fallback", "friction_offset")


def interp1(x: float, xp: list, fp: list) -> float:
    """np.interp for one scalar on plain lists (same clamping at the ends), without numpy's call overhead.

    Parameters
    ----------
    x : float
        Where to interpolate (the units of ``xp``, e.g. rad/s).
    xp : list of float
        The increasing abscissae.
    fp : list of float
        The values at ``xp`` (e.g. N m).

    Returns
    -------
    float
        The linear interpolation, ``fp[0]`` / ``fp[-1]`` outside the table.
    """
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x)
    x0, x1 = xp[j - 1], xp[j]
    return fp[j - 1] + (fp[j] - fp[j - 1]) * (x - x0) / (x1 - x0)


def _clip(x, lo, hi):
    """min(max(x, lo), hi): the builtins' comparisons (the same result, NaN and ties included), without
    their argument handling."""
    x = lo if lo > x else x
    return hi if hi < x else x


def _steps(v: list) -> list:
    """The differences v[j] - v[j-1] of a table's column, j >= 1 (a 0 first, for the index of the knot above)."""
    return [0.0] + [b - a for a, b in zip(v[:-1], v[1:])]


def _prediction(F, G, c) -> tuple:
    """The estimator step xi+ = F xi + G u + c of :func:`_predict`, as one tuple of its 24 floats."""
    return (*np.asarray(F, float).ravel().tolist(), *np.asarray(G, float).tolist(), *np.asarray(c, float).tolist())


def _predict(P: tuple, x, u: float) -> list:
    """F x + G u + c for the 4-state estimator on plain floats (``P`` from :func:`_prediction`).

    Each row of F x is summed as (F_i0 x_0 + F_i2 x_2) + (F_i1 x_1 + F_i3 x_3), the order of the BLAS
    product behind numpy's ``F @ x`` for a 4 x 4 matrix, so the estimate is the one of ``F @ x + G * u + c``.

    Parameters
    ----------
    P : tuple of float
        F row by row, G, c.
    x : sequence of float
        The estimate (alpha_t, omega_e, omega_v, T_load).
    u : float
        The model's engine torque [N m].

    Returns
    -------
    list of float
        The predicted estimate.
    """
    (f00, f01, f02, f03, f10, f11, f12, f13, f20, f21, f22, f23, f30, f31, f32, f33,
     g0, g1, g2, g3, c0, c1, c2, c3) = P
    x0, x1, x2, x3 = x
    return [(f00 * x0 + f02 * x2) + (f01 * x1 + f03 * x3) + g0 * u + c0,
            (f10 * x0 + f12 * x2) + (f11 * x1 + f13 * x3) + g1 * u + c1,
            (f20 * x0 + f22 * x2) + (f21 * x1 + f23 * x3) + g2 * u + c2,
            (f30 * x0 + f32 * x2) + (f31 * x1 + f33 * x3) + g3 * u + c3]


class MPCController:
    """Gear-scheduled MPC with a Kalman filter; the simulator's split protocol (output + update).

    With friction.model = "table" it also reads the measured engine temperature (reference ``t_engine``) and
    works on the model's torque T_e - :meth:`friction_offset`.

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
        m = data["model"]
        # friction.model = "table": the engine friction of the vehicle's table at the measured oil temperature
        # (the reference t_engine) instead of H_m's line; the model works on T_e - friction_offset()
        self.friction_table = s.friction.model == "table"
        if self.friction_table:
            missing = [k for k in ("friction_speed", "friction_temperature", "friction_torque") if k not in m]
            if missing:
                raise InputError(f"model.{missing[0]}: missing key in MPC gain file (friction.model = \"table\"); "
                                 "fix: re-run drivesynth design mpc")
            self._fw = [float(w) for w in m["friction_speed"]]
            self._ft = [float(t) for t in m["friction_temperature"]]
            self._fT = [[float(v) for v in row] for row in m["friction_torque"]]
            self._dfw, self._dfT = _steps(self._fw), [_steps(row) for row in self._fT]
            self._t_key, self._t_rows = None, None   # the temperature of the last lookup, and its rows
        self.ref_names = REF_NAMES + (("t_engine",) if self.friction_table else ())
        self.inputs = ("omega_e", "omega_vehicle") + self.ref_names
        self.outputs = ("T_e",)
        lim = data["limits"]
        self._fl_w = np.asarray(lim["full_load_speed"], float)
        self._fl_T = np.asarray(lim["full_load_torque"], float)
        self._fr_w = np.asarray(lim["floor_speed"], float)
        self._fr_T = np.asarray(lim["floor_torque"], float)
        # plain lists for the per-sample scalar lookups (np.interp costs ~4 us a call on a scalar)
        self._fl_wl, self._fl_Tl = self._fl_w.tolist(), self._fl_T.tolist()
        self._fr_wl, self._fr_Tl = self._fr_w.tolist(), self._fr_T.tolist()
        self._floor = (self._fr_wl, self._fr_Tl, _steps(self._fr_Tl), _steps(self._fr_wl))
        self._full = (self._fl_wl, self._fl_Tl, _steps(self._fl_Tl), _steps(self._fl_wl))
        self.u_min = float(self._fr_T.min())      # the widest bounds (the per-step ones are tighter)
        self.u_max = float(self._fl_T.max())
        self.du_max = float(lim["torque_rate_max"]) * self.dt
        self.slip_speed = float(lim["slip_speed"])
        self.release_speed = float(lim.get("release_speed", self.slip_speed))
        self.engage_samples = int(lim["engage_samples"])
        self.model = m
        self.T_offset = float(m["T_offset"])
        self.b_e = float(m["b_e"])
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
        # per gear, what each sample reads: ratio, Kalman gains, the estimator steps (_predict), the QP
        self._gears = {g: (e["r"], e["M"], e.get("M_gap"), _prediction(e["F"], e["G"], e["c"]),
                           _prediction(e["F_gap"], e["G_gap"], e["c_gap"]) if "F_gap" in e else None, self.qps[g])
                       for g, e in self.est.items()}
        bl = s.backlash
        self.alpha_b = float(m.get("alpha_backlash", 0.0))
        self.gap_mode = bool(bl.traverse) and self.alpha_b > 0.0 and all("F_gap" in e for e in self.est.values())
        self.traverse_speed = float(bl.traverse_speed)
        self.traverse_time = float(bl.traverse_time)
        self.delay = int(s.horizon.delay)
        # the tip-out reserve (drivesynth.sim.controllers.tip_out_reserve), applied to the demand reference;
        # its floor is the highest of the torque floor table (0 for "closed_throttle"; with "minus_friction"
        # a closed-throttle demand of 0 sits above the floor, the law has authority both ways and none applies)
        self.demand_shaping = s.limits.reserve_shaping(
            float(self._fr_T.max()), {int(k): float(gd["ratio"]) for k, gd in data["gears"].items()})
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
        self._xi = None            # corrected estimate x(k|k) = (alpha_t, omega_e, omega_v, T_load), floats
        self._xi_pred = None       # predicted estimate x(k|k-1), floats
        self._u_prev = None        # the torque applied at the previous sample
        self._cmds = []            # the last horizon.delay commands, oldest first (still in the actuator path)
        self._dT = 0.0             # friction_offset() of the current sample, N m
        self._side = 1             # backlash: +1 drive contact, -1 coast contact, 0 in the gap
        self.n_gap_samples = 0     # samples run by the traverse law
        self._gap_run = 0          # consecutive samples in the gap
        self._locked = 0           # consecutive samples with the clutch judged closed
        self._locked_gear = None
        self._log = []             # per sample: one tuple of the LOG_FIELDS
        self._innovation = np.zeros(2)   # y - (omega_e, omega_v)(k|k-1) of the current sample
        self._innovation_w = memoryview(self._innovation)
        self._correction = np.zeros(4)   # M times the innovation
        for q in self.qps.values():
            q.setup(self.settings.osqp)

    def bounds(self, omega_e):
        """(T_min, T_max) of the engine torque at engine speed omega_e [rad/s] (tables clamped at their ends)."""
        lo, hi, _ = self._at_speed(abs(float(omega_e)), None)
        return lo, hi

    def friction_offset(self, omega_e, t_engine=None):
        """The engine friction H_m's line leaves out at engine speed ``omega_e`` [rad/s] and oil temperature
        ``t_engine`` [degC]: T_fric(|omega_e|, t_engine) of the vehicle's table (bilinear, clamped at its ends)
        minus b_e |omega_e| + T_offset [N m]; 0 with friction.model = "line" (or no temperature).

        The model's engine torque is T_e - friction_offset: H_M's crankshaft feels T_e - T_fric (eq. 2) and
        H_m's T_e - (b_e omega_e + T_offset), the line fitted to the table at 110 degC (eq. 29)."""
        if not self.friction_table or t_engine is None:
            return 0.0
        return self._at_speed(abs(float(omega_e)), float(t_engine))[2]

    def _at_speed(self, w, t):
        """(T_min, T_max, friction_offset) [N m] at |omega_e| = ``w`` [rad/s] and t_engine = ``t`` [degC]
        (floats; ``t`` None: no offset): :func:`interp1` on the bound tables, and on the (at most two) rows of
        the friction table its interpolation in temperature reads, then in temperature.  The steps between
        knots come from :func:`_steps`, the differences interp1 forms, so the values are interp1's."""
        xp, fp, dfp, dxp = self._floor
        if w <= xp[0]:
            lo = fp[0]
        elif w >= xp[-1]:
            lo = fp[-1]
        else:
            j = bisect.bisect_right(xp, w)
            lo = fp[j - 1] + dfp[j] * (w - xp[j - 1]) / dxp[j]
        xp, fp, dfp, dxp = self._full
        if w <= xp[0]:
            hi = fp[0]
        elif w >= xp[-1]:
            hi = fp[-1]
        else:
            j = bisect.bisect_right(xp, w)
            hi = fp[j - 1] + dfp[j] * (w - xp[j - 1]) / dxp[j]
        if t is None or not self.friction_table:
            return lo, hi, 0.0
        if t != self._t_key or t == 0.0:     # (a temperature equal to the last one and non-zero is the same)
            self._t_key, self._t_rows = t, self._temperature_rows(t)
        r0, d0, r1, d1, a_t, b_t = self._t_rows
        fw = self._fw
        if w <= fw[0]:
            v0 = r0[0]
            v1 = None if r1 is None else r1[0]
        elif w >= fw[-1]:
            v0 = r0[-1]
            v1 = None if r1 is None else r1[-1]
        else:
            j = bisect.bisect_right(fw, w)
            a, b = w - fw[j - 1], self._dfw[j]
            v0 = r0[j - 1] + d0[j] * a / b
            v1 = None if r1 is None else r1[j - 1] + d1[j] * a / b
        tf = v0 if r1 is None else v0 + (v1 - v0) * a_t / b_t
        return lo, hi, tf - (self.b_e * w + self.T_offset)

    def _temperature_rows(self, t):
        """What the friction lookup at t_engine = ``t`` reads of the table: (row, its steps, next row or None,
        its steps, t - t_i, t_i+1 - t_i) of the rows its interpolation in temperature (:func:`interp1`)
        weighs, the next row None at the clamped ends."""
        ft, fT, dfT = self._ft, self._fT, self._dfT
        if len(fT) == 1 or t <= ft[0]:
            return fT[0], dfT[0], None, None, 0.0, 1.0
        if t >= ft[-1]:
            return fT[-1], dfT[-1], None, None, 0.0, 1.0
        i = bisect.bisect_right(ft, t)
        return fT[i - 1], dfT[i - 1], fT[i], dfT[i], t - ft[i - 1], ft[i] - ft[i - 1]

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
        traverse_time, from H_m with the shaft free (the gap model, its engine torque T_e - friction_offset);
        clipped to the bounds and rate window.  ``T_d`` is the demand in the model's torque (T_d - offset)."""
        e = self.est[g]
        xi = self._xi
        Tref = float(e["ref"] @ np.array([T_d, xi[1], xi[2], xi[3], 1.0]))
        target = self.traverse_speed if Tref >= 0.0 else -self.traverse_speed
        r = e["r"]
        v_rel = float(xi[1]) / r - float(xi[2])      # the filtered speeds (raw crank-speed jitter x r J_1 / tau)
        A, x = e["A_gap"], np.array(xi[:3])
        dwv = float(A[2] @ x) - xi[3] / float(self.model["J_v_eq"])
        dwe_want = r * ((target - v_rel) / self.traverse_time + dwv)
        T = self.T_offset + (dwe_want - float(A[1] @ x)) * float(self.model["J_1"]) + self._dT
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

    def _sent(self, u):
        """Keep the command ``u`` among the last horizon.delay ones (still in the actuator path); returns it."""
        self._cmds.append(u)
        del self._cmds[:-self.delay]
        return u

    def _delayed_start(self, pred, xi):
        """The estimate propagated over the commands still in the actuator path (horizon.delay samples of
        H_m in contact, ``pred`` its step for :func:`_predict`, with this sample's friction offset), and the
        last of them: where the QP's first move will act, and the torque before it."""
        x = xi
        for u in self._cmds:
            x = _predict(pred, x, u - self._dT)
        return x, self._cmds[-1]

    def output(self, t, y, ref, gear=1):
        """The engine-torque command [N m] at time ``t`` [s] from the measured (omega_e, omega_v) [rad/s] ``y``,
        the demand ``ref[0]`` [N m] and the engaged ``gear`` (QP, traverse law or pass-through)."""
        # (the signals as floats: a sample's vectors are read element by element)
        if type(ref) is np.ndarray and ref.ndim == 1:
            ref = ref.tolist()
            n_ref = len(ref)
        else:
            ref = np.atleast_1d(ref)
            n_ref = ref.size
        T_d = float(ref[0])
        if type(y) is np.ndarray:
            y = y.tolist()
        y0 = float(y[0])
        # bounds() and friction_offset(); the model's torque is T_e - dT: the QP, the estimator and the
        # traverse law work on it
        if self.friction_table:
            if n_ref < 2:
                raise InputError("ref: the MPC with friction.model = \"table\" reads (T_e_demand, t_engine); fix: "
                                 "pass the references its ref_names list "
                                 "(drivesynth.sim.controllers.reference_signals)")
            lo, hi, dT = self._at_speed(abs(y0), float(ref[1]))
        else:
            lo, hi, dT = self._at_speed(abs(y0), None)
        self._dT = dT
        g = None if gear is None else int(gear)
        hot = self._gears.get(g)
        why = None
        if hot is None:
            why = "pass-through (no MPC in this gear)"
            self._locked = 0
        elif (abs(y0 - hot[0] * (y1 := float(y[1])))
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
            u = _clip(T_d, lo, hi)
            self._log.append((float(t), -99 if g is None else g, u, lo, hi, T_d, why, 0, 0.0, False, dT))
            return self._sent(u) if self.delay else u
        _, M, M_gap, pred, _, q = hot
        up = _clip(T_d if self._u_prev is None else self._u_prev, lo, hi)
        if self._gear != g:   # (re)start the estimator in this gear
            self._xi_pred = self.quasi_static_estimate(g, y, up - dT, self.road_load(y1)).tolist()
            self._gear = g
        # the correction x(k|k) = x(k|k-1) + M (y - (omega_e, omega_v)(k|k-1))
        xp = self._xi_pred
        v = self._innovation_w
        v[0] = y0 - xp[1]
        v[1] = y1 - xp[2]
        mv = (M_gap if self._side == 0 else M).dot(self._innovation, self._correction).tolist()
        self._xi = xi = [xp[0] + mv[0], xp[1] + mv[1], xp[2] + mv[2], xp[3] + mv[3]]
        if self.gap_mode:
            self._backlash_transitions()
            self._gap_run = self._gap_run + 1 if self._side == 0 else 0
            if self._side == 0:
                self.n_gap_samples += 1
                u = self._traverse(g, y, T_d - dT, lo, hi, up)
                self._log.append((float(t), g, u, lo, hi, T_d, GAP_STATUS, 0, 0.0, False, dT))
                return self._sent(u) if self.delay else u
        xq = xi
        if self.delay > 0 and len(self._cmds) == self.delay:
            xq, up = self._delayed_start(pred, xi)
            up = _clip(up, lo, hi)
        lo_m, hi_m = lo - dT, hi - dT
        u0, st, name, it, us = q.first_move(xq, T_d - dT, _clip(up - dT, lo_m, hi_m), lo_m, hi_m)
        u0 += dT
        self.n_solves += 1
        counts = self.solve_status_counts
        counts[name] = counts.get(name, 0) + 1
        fb = not (st == OSQP_SOLVED and math.isfinite(u0))
        if fb:
            self.n_fallbacks += 1
            u0 = T_d   # the safe torque: the rate-limited demand (clipped just below)
        # the bounds and the rate window: min(max(u0, max(lo, up - du)), min(hi, up + du))
        a, b = up - self.du_max, up + self.du_max
        u = _clip(u0, a if a > lo else lo, b if b < hi else hi)
        self._log.append((float(t), g, u, lo, hi, T_d, name, it, us, fb, dT))
        return self._sent(u) if self.delay else u

    def update(self, u_applied):
        """Feed the torque actually applied over the sample (after saturation / delay) to the estimator (as
        the model's torque, minus this sample's friction offset)."""
        ua = float(u_applied)
        self._u_prev = ua
        ua -= self._dT
        if self._gear is not None and self._xi is not None:
            hot = self._gears[self._gear]
            self._xi_pred = _predict(hot[4] if self._side == 0 else hot[3], self._xi, ua)

    def step(self, t, y, ref, gear=1):
        """:meth:`output` then :meth:`update` with the command itself; returns the command [N m]."""
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u

    # -- diagnostics ---------------------------------------------------------
    def history(self) -> dict:
        """Per sample since :meth:`reset`: t, gear, command u, bounds lo / hi, demand, solver status (strings;
        "pass-through (...)" or "gap traverse" where no QP was solved), iterations, time of update + solve [us],
        fallback flag and friction offset [N m], as numpy arrays (status as a list); ``mpc`` flags the samples
        with a QP solve, ``gap`` those of the backlash traverse law."""
        cols = dict(zip(LOG_FIELDS, zip(*self._log))) if self._log else dict.fromkeys(LOG_FIELDS, ())
        out = {k: np.asarray(v) for k, v in cols.items() if k != "status"}
        status = list(cols["status"])
        out["status"] = status
        out["gap"] = np.array([st == GAP_STATUS for st in status], bool)
        out["mpc"] = np.array([not (st.startswith("pass-through") or st == GAP_STATUS) for st in status], bool)
        return out

    def estimate(self):
        """The current corrected estimate (alpha_t, omega_e, omega_v, T_load), or None."""
        return None if self._xi is None else np.array(self._xi)


def controller_from_gains(data: dict) -> MPCController:
    """The MPC controller of a gain file (the QPs rebuilt deterministically from its model, weights, limits).

    Parameters
    ----------
    data : dict
        The MPC gain-file content.

    Returns
    -------
    MPCController
        The controller, sample time ``dt`` [s], torque bounds [N m].

    Raises
    ------
    InputError
        When the file is of another kind, lacks a key, or its settings do not validate.
    """
    if data.get("kind") != KIND:
        raise InputError(f"kind: gain file is a {data.get('kind')!r} file, not 'mpc'; fix: load it with its own kind")
    for key in ("model", "limits", "gears"):
        if key not in data:
            raise InputError(f"{key}: missing key in MPC gain file; fix: re-run drivesynth design mpc")
    return MPCController(data)
