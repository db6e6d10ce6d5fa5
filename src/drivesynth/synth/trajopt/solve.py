"""The shift and launch optimisers on H_m: build the NLP once, solve it for one condition after another.

:class:`ShiftOptimizer` (the gear shift of Sec. 1.3, without or with the clutch) and
:class:`LaunchOptimizer` (the launch from standstill) set up the phase sequence and H_m's state when
the manoeuvre starts, check the request against necessary conditions on the limits, and solve the
:class:`~drivesynth.synth.trajopt.nlp.MultiPhaseProblem` from a simulated initial guess (cold).  The
warm re-solve for new conditions (speed, torques, slope: the initial state and the parameters of the
NLP) calls the same NLP as a Function (``Opti.to_function``) with ipopt's warm start from the previous
primal-dual solution (the optimiser keeps it; ``solve(condition)``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.spec.common import validate_model
from drivesynth.spec.relative import resolve
from drivesynth.synth.trajopt.flow import (
    WAIT_ENDS,
    Phase,
    _flow_function,
    _hold,
    _layout,
    _phases_launch,
    _phases_shift,
    _rk4_function,
)
from drivesynth.synth.trajopt.hm import design_vehicle, hm_numbers, quasi_static_state
from drivesynth.synth.trajopt.nlp import MultiPhaseProblem
from drivesynth.synth.trajopt.settings import settings_for_vehicle

__all__ = ["GUESS_H_MAX", "LaunchOptimizer", "ShiftOptimizer", "Solution"]

#: Longest RK4 step of the initial-guess rollout [s]: |h lambda| = 2.3 on the 9 Hz plate mode of 1st gear
#: while slipping, inside RK4's 2.8 (the shipped plans' intervals are all shorter: one step each).
GUESS_H_MAX = 0.04


def _DMList(x):
    """``x`` as a CasADi DM column (for the NLP's reset functions)."""
    return ca.DM(np.asarray(x, float))


def _lin(a, b, n):
    """n values from a to b, evenly spaced."""
    return np.linspace(a, b, n)


@dataclass
class Solution:
    """One solve: per-phase durations T [s], states X and rates U (physical units), the raw primal and dual
    vectors (the warm start of the next solve), the solver's statistics and :meth:`MultiPhaseProblem.evaluate`'s
    check."""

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
        self.settings = settings = settings_for_vehicle(settings, veh)   # SI numbers of this vehicle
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
        """Solve the NLP for one condition.

        Parameters
        ----------
        condition : ShiftCondition or LaunchCondition or dict, optional
            The [condition] table, or a dict of its changed keys (speeds in km/h or rad/s, torques in
            N m, slope in %, times in s); default the settings'.
        warm : bool, optional
            Start from the previous solution's primal and dual values (ipopt's warm start); default:
            when there is a previous solution.

        Returns
        -------
        Solution
            The plan (durations in s, states and rates in SI units) and its check; also kept as ``last``.

        Raises
        ------
        InputError
            When the request fails a necessary condition on the limits, ipopt finds no plan, or ``warm``
            is asked without a previous solution.
        """
        cond = self.settings.condition if condition is None else condition
        if isinstance(cond, dict):          # changed keys of the settings' [condition]
            data = self.settings.condition.model_dump(mode="json")
            data.update(cond)
            cond = resolve(validate_model(type(self.settings.condition), data, "condition"), self.veh, "condition")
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

            def rates(tau, h, te_f=te_f, p_f=p_f):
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
    """The gear shift of Sec. 1.3 on H_m (``settings.design.variant``: "no_clutch" or "clutch").

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec (its hash goes into the gain file).
    settings : ShiftSettings
        The plan's settings (``[design] M_v`` [kg]: the mass H_m is reduced at).
    rm : ReducedModel, optional
        H_m of ``veh`` (default: reduced on construction); not used at another design mass.
    """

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
                                 f"{lim.T_e_min} ... {hm.full_load(w):.4g} N m at {w:.4g} rad/s; "
                                 f"fix: give a torque in that range")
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
                f"{a0:.3g} -> {a_zero:.3g} -> {a_end:.3g} m/s^2, at least {t_jerk + t_sync:.3g} s with neutral, "
                f"more than "
                f"limits.total_max_s = {lim.total_max_s} s; fix: raise jerk_max to more than {j_need:.3g} m/s^3 "
                f"or total_max_s above {t_jerk + t_sync:.3g} s")
        if t_rate + t_sync > lim.total_max_s:
            raise InputError(
                f"limits.T_e_rate_max: {lim.T_e_rate_max} N m/s is too small for this shift: T_e must go "
                f"{cond.T_e_before:.4g} -> {t_zero:.4g} -> {cond.T_e_after:.4g} N m, at least {t_rate + t_sync:.3g} s "
                f"with neutral, more than limits.total_max_s = {lim.total_max_s} s; "
                f"fix: raise T_e_rate_max or total_max_s")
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
    """The launch from standstill on H_m: Slip to lock-up without stalling, then torque up.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec (its hash goes into the gain file).
    settings : LaunchSettings
        The plan's settings (``[design] M_v`` [kg]: the mass H_m is reduced at).
    rm : ReducedModel, optional
        H_m of ``veh`` (default: reduced on construction); not used at another design mass.
    """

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
