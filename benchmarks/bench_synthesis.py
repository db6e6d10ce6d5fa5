"""Benchmark: MPC step time on OSQP against cvxpy and do-mpc, and trajectory-optimisation times, in one run.

MPC (N = 30, the default design controllers/settings/mpc.toml): the closed-loop 10 s tip-in /
tip-out in 2nd on H_M (specs/scenarios/bench_tip_in_tip_out.toml) with the MPC; the time of each
sample's QP update + solve only (``MPCController.history()["solve_us"]``, the samples where the
MPC solved, i.e. not the pass-through ones), pooled over ``--repeat`` runs; the same with the
public osqp wrapper API (``osqp.interface = "wrapper"``).  The QPs of one closed-loop run (their
parameters: estimated state, load, demand, previous torque, bounds) are then solved again

* through cvxpy: the same condensed QP written with cvxpy Parameters, re-solved each step
  (``Problem.solve``; solver OSQP with the same tolerances, warm-started; also Clarabel);
* through do-mpc (if it imports): the same model, cost, bounds and rate limits (the previous
  torque as an extra state) in a do-mpc MPC (its default IPOPT), ``make_step`` per step;

and their first moves are compared with OSQP's.  Trajectory optimisation:
``drivesynth.synth.trajopt.benchmark_times(veh)`` (the gear shift without the clutch, cold and
warm), null if that is not importable.

    python benchmarks/bench_synthesis.py [--json] [--repeat N] [--dompc-steps M]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings

import numpy as np

from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.synth import mpc

SCENARIO = "bench_tip_in_tip_out"


def _settings_with(settings, **changes):
    d = settings.model_dump(mode="json")
    for key, v in changes.items():
        t, k = key.split(".")
        d[t][k] = v
    return mpc.settings_from_dict(d, "<bench>")


def closed_loop_times(veh, scen, settings, repeat, record=False):
    """Pooled update+solve times [us] of the MPC samples over ``repeat`` closed-loop runs (+ one run's QPs)."""
    ctrl = mpc.controller_from_gains(mpc.design(veh, settings))
    simulate(veh, scen, controller=ctrl)          # warm-up (numba cache, first factorisations)
    times, iters, recs = [], [], []
    for i in range(repeat):
        rec = []
        if record and i == 0:
            for g, q in ctrl.qps.items():
                orig = q.solve

                def spy(qv, q=q, g=g, orig=orig, rec=rec):
                    out = orig(qv)
                    rec.append((g, q.theta.copy(), q.l.copy(), q.u.copy(), float(out[0][0]) * q.s_u, out[1]))
                    return out
                q.solve = spy
        simulate(veh, scen, controller=ctrl)
        h = ctrl.history()
        m = h["mpc"]
        times.append(h["solve_us"][m])
        iters.append(h["iter"][m])
        if record and i == 0:
            for q in ctrl.qps.values():
                del q.solve      # back to the class method
            recs = rec
    t = np.concatenate(times)
    it = np.concatenate(iters)
    return ctrl, t, it, recs


def _stats(us):
    us = np.asarray(us, float)
    if us.size == 0:
        return None, None
    return float(np.median(us)), float(np.percentile(us, 95))


def cvxpy_times(ctrl, recs, solver):
    """Re-solve the recorded QPs as a cvxpy Parameter problem (one per gear); (us per step, first moves)."""
    import cvxpy as cp

    probs = {}
    for g, q in ctrl.qps.items():
        N = q.N
        U = cp.Variable(N)
        th = cp.Parameter(7)
        lo = cp.Parameter(N)
        hi = cp.Parameter(N)
        r0lo = cp.Parameter()
        r0hi = cp.Parameter()
        obj = 0.5 * cp.quad_form(U, cp.psd_wrap(q.H)) + (q.Gq @ th) @ U
        cons = [U >= lo, U <= hi, U[0] >= r0lo, U[0] <= r0hi, cp.diff(U) >= -q.du, cp.diff(U) <= q.du]
        probs[g] = (cp.Problem(cp.Minimize(obj), cons), U, th, lo, hi, r0lo, r0hi)
    o = ctrl.settings.osqp
    opts = ({"eps_abs": o.eps_abs, "eps_rel": o.eps_rel, "warm_start": True, "polish": False,
             "max_iter": o.max_iter} if solver == "OSQP" else {})
    us, u0 = [], []
    for g, th_v, l_v, u, _, _ in recs:
        prob, U, th, lo, hi, r0lo, r0hi = probs[g]
        N = U.shape[0]
        t0 = time.perf_counter()
        th.value = th_v
        lo.value = l_v[:N]
        hi.value = u[:N]
        r0lo.value = l_v[N]
        r0hi.value = u[N]
        prob.solve(solver=solver, **opts)
        us.append((time.perf_counter() - t0) * 1e6)
        u0.append(float(U.value[0]) * ctrl.qps[g].s_u)
    return np.array(us), np.array(u0)


def dompc_times(ctrl, recs, max_steps):
    """The recorded steps through do-mpc (discrete model, IPOPT); (us per step, first moves, indices)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import do_mpc  # noqa: F401
        from do_mpc.controller import MPC
        from do_mpc.model import Model
    import casadi as ca

    if hasattr(ca, "GlobalOptions") and hasattr(ca.GlobalOptions, "setNumpyMode"):
        ca.GlobalOptions.setNumpyMode(-1)   # casadi 3.8: keep the legacy numpy interplay, silently
    s = ctrl.settings
    w = s.weights
    built = {}

    def build(g):
        q = ctrl.qps[g]
        gd = ctrl.data["gears"][str(g)]
        Ad, Bd = np.asarray(gd["Ad"]), np.asarray(gd["Bd"])
        Si = 1.0 / q.Sx
        As = Si[:, None] * Ad * q.Sx[None, :]
        bu = Si * Bd[:, 0] * q.s_u
        bd = Si * Bd[:, 1] * q.s_d
        cc = Si * (-Bd[:, 0] * ctrl.T_offset)
        model = Model("discrete")
        x = model.set_variable("_x", "x", shape=(3, 1))
        dd = model.set_variable("_x", "d", shape=(1, 1))
        up = model.set_variable("_x", "up", shape=(1, 1))     # the previous torque (for the rate limits)
        u = model.set_variable("_u", "u", shape=(1, 1))
        zref = model.set_variable("_tvp", "zref")
        ud = model.set_variable("_tvp", "ud")
        hi = model.set_variable("_tvp", "hi")
        lo = model.set_variable("_tvp", "lo")
        model.set_rhs("x", ca.DM(As) @ x + ca.DM(bu) * u + ca.DM(bd) * dd + ca.DM(cc))
        model.set_rhs("d", dd)
        model.set_rhs("up", u)
        model.setup()
        x, u = model.x["x"], model.u["u"]              # the model's symbols after setup
        zref, ud, hi, lo, up = model.tvp["zref"], model.tvp["ud"], model.tvp["hi"], model.tvp["lo"], model.x["up"]
        zT = ca.DM(q.Cz[0:1]) @ x
        zs = ca.DM(q.Cz[1:2]) @ x
        m = MPC(model)
        m.set_param(n_horizon=q.N, t_step=s.horizon.dt, store_full_solution=False,
                    nlpsol_opts={"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes"})
        stage = w.shaft_torque * (zT - zref) ** 2 + w.twist_rate_of(g) * zs ** 2
        # do-mpc: lterm(x_k, u_k), k = 0..N-1, + mterm(x_N); x_0 is fixed, so this is the QP's
        # sum over outputs k = 1..N-1 plus the terminal step; the demand term enters lterm via u
        m.set_objective(lterm=stage + w.demand * (u - ud) ** 2, mterm=w.terminal * stage)
        m.set_rterm(u=w.move)
        m.set_nl_cons("u_hi", u - hi, ub=0.0)
        m.set_nl_cons("u_lo", lo - u, ub=0.0)
        m.set_nl_cons("rate_up", u - up, ub=q.du)
        m.set_nl_cons("rate_dn", up - u, ub=q.du)
        cur = {"zref": 0.0, "ud": 0.0, "hi": 1.0, "lo": 0.0}
        tmpl = m.get_tvp_template()

        def tvp_fun(t_now):
            for k in range(q.N + 1):
                for key in ("zref", "ud", "hi", "lo"):
                    tmpl["_tvp", k, key] = cur[key]
            return tmpl
        m.set_tvp_fun(tvp_fun)
        m.setup()
        return m, q, cur

    idx = np.unique(np.linspace(0, len(recs) - 1, min(max_steps, len(recs))).astype(int))
    us, u0 = [], []
    for i in idx:
        g, th, l_v, u, _, _ = recs[i]
        if g not in built:
            built[g] = build(g)
        m, q, cur = built[g]
        # the torque rows' reference T_ref / (r s_T), from the gain file's coefficients at theta
        a = np.asarray(ctrl.data["gears"][str(g)]["shaft_reference"], float)
        sc = ctrl.settings.scaling
        zref = float(a[0] * th[4] * q.s_u + a[1] * th[1] * sc.omega_e + a[2] * th[2] * sc.omega_v
                     + a[3] * th[3] * q.s_d + a[4]) / (q.r * sc.torque)
        cur.update(zref=zref, ud=float(th[4]), hi=float(u[0]), lo=float(l_v[0]))
        # the road load enters the model as a state in the scaled units of GearQP
        x0 = np.r_[th[0:3], th[3], th[5]].reshape(-1, 1)
        m.u0 = np.array([[th[5]]])
        if i == idx[0] or not hasattr(m, "_bench_init"):
            m.x0 = x0
            m.set_initial_guess()
            m._bench_init = True
        t0 = time.perf_counter()
        uu = m.make_step(x0)
        us.append((time.perf_counter() - t0) * 1e6)
        u0.append(float(uu[0, 0]) * q.s_u)
    return np.array(us), np.array(u0), idx


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeat", type=int, default=5, help="closed-loop runs pooled for the OSQP figures")
    ap.add_argument("--dompc-steps", type=int, default=300, help="recorded steps solved through do-mpc")
    a = ap.parse_args(argv)
    veh = load_vehicle(default_vehicle_path())
    scen = load_scenario(scenario_path(SCENARIO))
    settings = mpc.load_settings()
    out = {"baseline": "", "scenario": SCENARIO, "model": "H_M", "N": settings.horizon.N,
           "machine": f"{platform.machine()} {os.cpu_count()} cpu, python {platform.python_version()}"}

    ctrl, t_d, it_d, recs = closed_loop_times(veh, scen, settings, a.repeat, record=True)
    out["mpc_osqp_us_median"], out["mpc_osqp_us_p95"] = _stats(t_d)
    out["mpc_osqp_us_max"] = float(np.max(t_d))
    out["mpc_osqp_iterations_median"] = float(np.median(it_d))
    out["mpc_osqp_iterations_max"] = int(np.max(it_d))
    out["mpc_osqp_steps"] = int(t_d.size)
    out["mpc_osqp_fallbacks"] = int(ctrl.n_fallbacks)
    _, t_w, _, _ = closed_loop_times(veh, scen, _settings_with(settings, **{"osqp.interface": "wrapper"}), a.repeat)
    out["mpc_osqp_wrapper_us_median"], out["mpc_osqp_wrapper_us_p95"] = _stats(t_w)

    u0_osqp = np.array([r[4] for r in recs])
    try:
        us, u0 = cvxpy_times(ctrl, recs, "OSQP")
        out["mpc_cvxpy_us_median"], out["mpc_cvxpy_us_p95"] = _stats(us)
        out["mpc_cvxpy_first_move_max_diff_Nm"] = float(np.max(np.abs(u0 - u0_osqp)))
        us, u0 = cvxpy_times(ctrl, recs, "CLARABEL")
        out["mpc_cvxpy_clarabel_us_median"], _ = _stats(us)
        out["mpc_cvxpy_clarabel_first_move_max_diff_Nm"] = float(np.max(np.abs(u0 - u0_osqp)))
    except Exception as exc:  # noqa: BLE001 - a benchmark reports what failed
        out["mpc_cvxpy_us_median"] = None
        out["mpc_cvxpy_error"] = f"{type(exc).__name__}: {exc}"
    try:
        us, u0, idx = dompc_times(ctrl, recs, a.dompc_steps)
        out["mpc_dompc_us_median"], out["mpc_dompc_us_p95"] = _stats(us)
        out["mpc_dompc_steps"] = int(len(idx))
        out["mpc_dompc_first_move_max_diff_Nm"] = float(np.max(np.abs(u0 - u0_osqp[idx])))
        import do_mpc

        out["dompc_version"] = do_mpc.__version__
    except ImportError as exc:
        out["mpc_dompc_us_median"] = None
        out["mpc_dompc_error"] = f"do-mpc not importable: {exc}"
    except Exception as exc:  # noqa: BLE001
        out["mpc_dompc_us_median"] = None
        out["mpc_dompc_error"] = f"{type(exc).__name__}: {exc}"

    try:
        from drivesynth.synth.trajopt import benchmark_times
    except ImportError as exc:
        out["trajopt_cold_s"] = out["trajopt_warm_s"] = None
        out["trajopt_error"] = f"drivesynth.synth.trajopt.benchmark_times not importable: {exc}"
    else:
        tr = benchmark_times(veh)
        out["trajopt_cold_s"] = tr.get("trajopt_cold_s")
        out["trajopt_warm_s"] = tr.get("trajopt_warm_s")
        out["trajopt_details"] = {k: v for k, v in tr.items() if k not in ("trajopt_cold_s", "trajopt_warm_s")}

    out["baseline"] = (
        "mpc_osqp_*: update+solve wall time per closed-loop sample (H_M, bench_tip_in_tip_out, "
        f"{a.repeat} runs pooled), osqp interface 'direct'; targets: <= 30 us median at N = 30 (prototype: "
        "27 us condensed+scaled, eps 1e-5); mpc_osqp_wrapper_*: the same through the public "
        "OSQP.update()/solve(); mpc_cvxpy_us_*: the same QPs (one closed-loop run, replayed) as a cvxpy "
        "Parameter problem re-solved with OSQP at the same eps (prototype: 1.5 ms), _clarabel_ with "
        "Clarabel; mpc_dompc_*: the same QPs through do-mpc / IPOPT (prototype: 4-7 ms), null if do-mpc "
        "does not import; *_first_move_max_diff_Nm: first move against OSQP's; trajopt_*: "
        "trajopt.benchmark_times (targets <= 0.5 s cold, <= 0.1 s warm)")
    if a.json:
        print(json.dumps(out, indent=2, sort_keys=True))
    else:
        for k, v in out.items():
            print(f"{k:45s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
