"""The multi-phase optimal control problem on H_m: direct multiple shooting with CasADi Opti.

One phase per discrete state of H_m the plan passes through, in a fixed sequence
(drivesynth.synth.trajopt.flow).  Per phase a free duration T_i (minimum time),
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
scaled input rates.  The NLP is built once, in a fixed order of variables and
constraints (the order decides ipopt's path, so the same inputs give the same plan),
and called as a Function (``Opti.to_function``) cold or warm-started from a previous
primal-dual solution.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from drivesynth.synth.trajopt.flow import Phase, _flow_function, _full_load_expr, _layout, _rk4_function
from drivesynth.synth.trajopt.hm import HmNumbers
from drivesynth.synth.trajopt.settings import Grid, Limits, SolverSection

__all__ = ["MultiPhaseProblem"]


class MultiPhaseProblem:
    """The Opti multiple-shooting NLP over a fixed phase sequence, built once and solved many times.

    Parameters (one vector p): the initial state x0 (physical units), T_slope [N m],
    T_e_after [N m], per-phase lower / upper duration bounds, the total-time bound.
    Decision variables per phase: T_i, X_i (scaled states at the N+1 nodes),
    U_i (scaled input rates on the N intervals).

    The NLP is built by ``__init__`` in this order, phase by phase: the phase's variables, its duration
    bounds and start, the shooting constraints (with the jerk at mid-interval) and the input-rate bounds,
    the path constraints at the nodes, the end conditions; then the total-time bound and the objective.
    """

    def __init__(self, hm: HmNumbers, phases, has_clutch, limits: Limits, grid: Grid, solver: SolverSection, dt):
        self.hm, self.phases, self.has_clutch = hm, phases, has_clutch
        self.lim, self.grid, self.solver_cfg, self.dt = limits, grid, solver, float(dt)
        self.idx, self.nx, self.nu = _layout(has_clutch)
        self.N = int(grid.intervals)
        self.sx, self.su = self._scales()
        self.np_ = self.nx + 2 + 2 * len(phases) + 1
        self.flows = [_flow_function(hm, ph, has_clutch) for ph in phases]
        wsym = ca.SX.sym("w")
        self._t_max = ca.Function("T_max", [wsym], [_full_load_expr(hm, wsym)])
        self._rk = [_rk4_function(f, self.nx, self.nu, grid.substeps) for f in self.flows]
        self.opti = ca.Opti()
        self._parameters()
        self._Sx = ca.DM(self.sx)
        self._w_min = limits.omega_e_min_factor * hm.idle
        self.T, self.X, self.U = [], [], []
        self.offsets = []         # (offset, size) of T_i, X_i, U_i in opti.x
        cost = 0
        prev_end = None
        for i, ph in enumerate(phases):
            T, U, h, xe = self._add_phase(i, ph, prev_end)
            cost = cost + T + grid.smoothing * h * ca.sumsqr(U)
            prev_end = xe
        self.opti.subject_to(sum(self.T) <= self._total_hi)
        self.opti.minimize(cost)
        self.n_var = self.offsets[-1][3]
        self._solvers = {}

    # -- building the NLP ----------------------------------------------------------------------
    def _scales(self):
        """The scales of the states (sx) and of the input rates (su): the NLP's variables are x / sx, u / su."""
        idx, hm, limits = self.idx, self.hm, self.lim
        sx = np.zeros(self.nx)
        sx[idx["alpha_t"]] = 0.01
        sx[idx["omega_e"]] = 100.0
        sx[idx["omega_v"]] = 10.0
        sx[idx["T_e"]] = 100.0
        su = np.array([limits.T_e_rate_max] + ([limits.P_rate_max] if self.has_clutch else []))
        if self.has_clutch:
            sx[idx["omega_c"]] = 100.0
            sx[idx["P"]] = hm.P_max
        return sx, su

    def _parameters(self):
        """The parameter vector p and its parts: x0, T_slope, T_e_after, the duration bounds, the total bound."""
        nx, nph = self.nx, len(self.phases)
        p = self.opti.parameter(self.np_)
        self.p = p
        self._x0 = p[0:nx]
        self._tsl = p[nx]
        self._t_after = p[nx + 1]
        self._t_lo = p[nx + 2: nx + 2 + nph]
        self._t_hi = p[nx + 2 + nph: nx + 2 + 2 * nph]
        self._total_hi = p[nx + 2 + 2 * nph]

    def _phase_variables(self):
        """T_i, X_i, U_i of the next phase, with their offsets in opti.x."""
        opti, N = self.opti, self.N
        off = self.offsets[-1][3] if self.offsets else 0
        T = opti.variable()
        X = opti.variable(self.nx, N + 1)
        U = opti.variable(self.nu, N)
        self.offsets.append((off, off + 1, off + 1 + self.nx * (N + 1), off + 1 + self.nx * (N + 1) + self.nu * N))
        self.T.append(T)
        self.X.append(X)
        self.U.append(U)
        return T, X, U

    def _add_phase(self, i, ph: Phase, prev_end):
        """Phase i: its variables and constraints; returns (T_i, U_i, h_i, the state at its end)."""
        opti, N = self.opti, self.N
        T, X, U = self._phase_variables()
        Xp = ca.diag(self._Sx) @ X
        h = T / N
        f, F = self.flows[i], self._rk[i]
        opti.subject_to(opti.bounded(self._t_lo[i], T, self._t_hi[i]))
        # start of the phase: the initial state, or the previous phase's end through H_m's reset
        if prev_end is None:
            start = self._x0
        else:
            start = self._reset(self.phases[i - 1], ph, prev_end)
        opti.subject_to((Xp[:, 0] - start) / self._Sx == 0)
        c_t, c_p = self._jerk_sensitivity(f)
        self._add_dynamics(ph, f, F, Xp, U, h, c_t, c_p)
        self._add_path(i, ph, f, Xp, U, c_t, c_p)
        xe = Xp[:, N]
        self._add_end(i, ph, f, xe)
        return T, U, h, xe

    def _bound_jerk(self, f, xx, uu, c_t, c_p):
        """|jerk| within jerk_max at (xx, uu), widened by the ECU's hold.

        The jerk bound is widened by what the ECU's 10 ms hold of T_e and P_clutch adds: the held value
        is the plan's at mid-sample, off the plan by at most |rate| dt / 2, and H_m's jerk depends
        on T_e (Close, through the engine acceleration) and on P_clutch (Slip, through the plate's)
        linearly with the constant sensitivities c_T, c_P:  |jerk| + (c_T|dT_e| + c_P|dP|) dt/2 <= J
        """
        opti, limits = self.opti, self.lim
        jk = f(xx, uu, self._tsl)[2]
        m1 = 0.5 * self.dt * c_t * uu[0]
        m2 = 0.5 * self.dt * c_p * uu[1] if self.has_clutch else 0.0
        combos = [m1 + m2, m1 - m2] if (c_t > 0 and c_p > 0) else [m1 + m2]
        for m in combos:
            opti.subject_to(opti.bounded(-1, (jk + m) / limits.jerk_max, 1))
            if c_t > 0 or c_p > 0:
                opti.subject_to(opti.bounded(-1, (jk - m) / limits.jerk_max, 1))

    def _add_dynamics(self, ph: Phase, f, F, Xp, U, h, c_t, c_p):
        """The shooting constraints of a phase, the jerk at mid-interval and the bounds of the input rates."""
        opti, su, tsl = self.opti, self.su, self._tsl
        # dynamics (multiple shooting); the jerk also at mid-interval (the plate / shuffle modes can
        # peak between nodes)
        for j in range(self.N):
            uj = ca.diag(ca.DM(su)) @ U[:, j]
            xn, xm = F(Xp[:, j], uj, tsl, h)
            opti.subject_to((xn - Xp[:, j + 1]) / self._Sx == 0)
            if ph.mode in ("close", "slip"):
                self._bound_jerk(f, xm, uj, c_t, c_p)
        opti.subject_to(opti.bounded(-1, ca.vec(U[0, :]), 1))
        if self.has_clutch:
            if ph.mode == "open":
                opti.subject_to(ca.vec(U[1, :]) == 0)
            else:
                opti.subject_to(opti.bounded(-1, ca.vec(U[1, :]), 1))

    def _add_path(self, i, ph: Phase, f, Xp, U, c_t, c_p):
        """The path constraints at the nodes of phase i: torque and speed bounds, jerk, clutch (eq. 31)."""
        opti, hm, limits, idx, N = self.opti, self.hm, self.lim, self.idx, self.N
        su, tsl, w_min, phases = self.su, self._tsl, self._w_min, self.phases
        for j in range(N + 1):
            xj = Xp[:, j]
            uj = ca.diag(ca.DM(su)) @ U[:, min(j, N - 1)]
            _, acc, jerk, tcl, dslip, _ = f(xj, uj, tsl)
            te = xj[idx["T_e"]]
            we = xj[idx["omega_e"]]
            opti.subject_to(te / 100.0 >= limits.T_e_min / 100.0)
            opti.subject_to((self._t_max(we) - te) / 100.0 >= 0)
            opti.subject_to(we / 100.0 >= w_min / 100.0)
            if ph.mode in ("close", "slip"):
                self._bound_jerk(f, xj, uj, c_t, c_p)
            if self.has_clutch:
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

    def _add_end(self, i, ph: Phase, f, xe):
        """The end conditions of phase i at its last node ``xe`` (see the module docstring)."""
        opti, hm, limits, idx, phases = self.opti, self.hm, self.lim, self.idx, self.phases
        dxe, _, _, tcle, dslipe, _ = f(xe, ca.DM.zeros(self.nu), self._tsl)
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
            opti.subject_to((xe[idx["T_e"]] - self._t_after) / 100.0 == 0)
            opti.subject_to(dxe[idx["alpha_t"]] == 0)
            # d² alpha_t / dt² = d omega_e/dt / r - d omega_v/dt = 0 (T_e constant from here on)
            opti.subject_to((dxe[idx["omega_e"]] / r - dxe[idx["omega_v"]]) == 0)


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
