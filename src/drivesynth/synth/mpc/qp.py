"""The condensed, scaled QP of one gear and its OSQP solve (the formulation: :mod:`drivesynth.synth.mpc`)."""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from drivesynth.synth.mpc.settings import MPCSettings, OSQPSettings

__all__ = ["OSQP_SOLVED", "GearQP", "condensed_prediction"]

# OSQP status values (osqp 1.x SolverStatus): only "solved" is accepted.
OSQP_SOLVED = 1


def condensed_prediction(As, bu, bd, cc, Cz, N: int):
    """The outputs of the N steps as functions of the initial state, the inputs, the load and the constant.

    With x+ = As x + bu u + bd d + cc (d and the constant held over the horizon) and z = Cz x, the
    stacked outputs z_1..z_N are Phi x_0 + Gam U + Gd d + Gc.

    Parameters
    ----------
    As : ndarray, (3, 3)
        The scaled discrete state matrix.
    bu, bd, cc : ndarray, (3,)
        The scaled input vectors of the engine torque and the road load, and the constant term.
    Cz : ndarray, (n_z, 3)
        The scaled outputs.
    N : int
        The horizon [samples].

    Returns
    -------
    Phi : ndarray, (n_z N, 3)
    Gam : ndarray, (n_z N, N)
        Lower block-triangular: the impulse responses Cz As^j bu.
    Gd, Gc : ndarray, (n_z N,)
    """
    n_z = Cz.shape[0]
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
    return Phi, Gam, Gd, Gc


class GearQP:
    """The condensed, scaled QP of one gear (package docstring), built deterministically from the gain file.

    Decision U = T_e,0..N-1 / s_T.  :meth:`set_params` maps the estimate and the signals to the parameter
    vector theta, ``q = Gq @ theta``; P and A are constant.  :meth:`first_move` is the controller's sample:
    set_params, q and :meth:`solve` in one call.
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
        self._Sx = tuple(self.Sx.tolist())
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
        Phi, Gam, Gd, Gc = condensed_prediction(As, bu, bd, cc, Cz, N)
        wz = np.tile([w.shaft_torque, w.twist_rate_of(int(gd["gear"]))], N)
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
        self._l_T, self._u_T = self.l[:N], self.u[:N]   # the rows of the torque bounds
        self.theta = np.zeros(7)
        self.theta[6] = 1.0
        self._theta_w, self._l_w, self._u_w = memoryview(self.theta), memoryview(self.l), memoryview(self.u)
        self._q = np.empty(N)   # q of the last first_move
        self.prob = None

    def setup(self, o: OSQPSettings):
        """A fresh OSQP problem for this QP (factorised once), with the [osqp] settings ``o``; returns it."""
        # osqp loads on first use: designing the MPC and printing its summary need no solver
        import osqp

        N = self.N
        prob = osqp.OSQP()
        lower = np.r_[np.zeros(N), -self.du * np.ones(N)]
        upper = np.r_[np.ones(N), self.du * np.ones(N)]
        prob.setup(self.P, np.zeros(N), self.A, lower, upper, verbose=False, eps_abs=o.eps_abs, eps_rel=o.eps_rel,
                   check_termination=o.check_termination, polishing=o.polishing, max_iter=o.max_iter, rho=o.rho,
                   alpha=o.alpha, sigma=o.sigma, adaptive_rho=o.adaptive_rho_interval > 0,
                   adaptive_rho_interval=o.adaptive_rho_interval, warm_starting=o.warm_start != "none")
        self.prob = prob
        self.warm = o.warm_start
        self.x_prev = None
        self._status_names = {}   # OSQP status value -> its status (one to one)
        # interface "direct": the solver object behind OSQP.update / OSQP.solve (package docstring).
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
            S.update_data_vec(qv, self.l, self.u)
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
        """Fill theta and the bounds (scaled) for the estimate xhat = (alpha_t, omega_e, omega_v, d), the
        demand T_d, the previous torque u_prev and the bounds lo, hi [N m]; returns theta."""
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

    def first_move(self, xhat, T_d, u_prev, lo, hi):
        """One sample of the controller: :meth:`set_params`, q = Gq theta and :meth:`solve`, element by
        element on plain floats (the same values as theirs).

        Parameters
        ----------
        xhat : sequence of float
            The estimate (alpha_t [rad], omega_e [rad/s], omega_v [rad/s], d [N m]).
        T_d, u_prev : float
            The demand and the previous torque [N m] (u_prev within [lo, hi]).
        lo, hi : float
            The torque bounds [N m].

        Returns
        -------
        u0 : float
            The first move [N m] as OSQP gives it.
        status_val : int
            The OSQP status value (:data:`OSQP_SOLVED` when solved).
        status : str
            The OSQP status.
        iterations : int
        us : float
            The time of update + solve [us].
        """
        th = self._theta_w           # (scalar writes through the buffers: the same doubles as numpy's)
        s_a, s_e, s_v = self._Sx
        s_u = self.s_u
        th[0] = xhat[0] / s_a
        th[1] = xhat[1] / s_e
        th[2] = xhat[2] / s_v
        th[3] = xhat[3] / self.s_d
        th[4] = T_d / s_u
        up = u_prev / s_u
        th[5] = up
        N = self.N
        self._l_T.fill(lo / s_u)
        self._u_T.fill(hi / s_u)
        self._l_w[N] = up - self.du
        self._u_w[N] = up + self.du
        qv = self.Gq.dot(self.theta, self._q)      # (the BLAS product of Gq @ theta, into the q buffer)
        S = self._direct
        t0 = time.perf_counter()
        if S is None or self.warm == "shift":
            x, st, name, it = self.solve(qv)
            return float(x[0]) * s_u, st, name, it, (time.perf_counter() - t0) * 1e6
        S.update_data_vec(qv, self.l, self.u)
        S.solve()
        info = self._info
        st = info.status_val
        u0 = float(self._solution.x[0]) * s_u
        it = info.iter
        name = self._status_names.get(st)
        if name is None:
            name = self._status_names[st] = info.status
        return u0, st, name, it, (time.perf_counter() - t0) * 1e6
