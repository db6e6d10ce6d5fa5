"""The anti-shuffle MPC on OSQP (drivesynth.synth.mpc): independent checks and closed-loop behaviour.

* the first move equals that of the same QP written independently in cvxpy (sparse form: states as
  variables, physical units, the reference written out from the model constants) and solved by Clarabel;
* the discrete model and the Kalman gain equal python-control's c2d and scipy's DARE in physical units;
* in closed loop on H_M the applied command respects the engine-torque bounds (recomputed from the
  vehicle's full-load curve at the measured speed) and the rate limit, and the constraints do bind;
* a failed solve (max_iter too small) is counted and the rate-limited demand is applied;
* bad settings give one-line SpecErrors naming the key; the design script writes nothing then;
* the tip-in target on H_M: first shuffle peak-to-peak cut by at least half, delay at most +50 ms.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drivesynth.base.errors import InputError, SpecError
from drivesynth.reduction import simulate
from drivesynth.spec import Scenario, default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.spec.common import read_toml
from drivesynth.synth import mpc
from drivesynth.verify.indices import event_indices

ROOT = Path(__file__).resolve().parents[2]
SETTINGS = ROOT / "controllers" / "settings" / "mpc.toml"


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module")
def settings():
    return mpc.load_settings()


@pytest.fixture(scope="module")
def content(veh, settings):
    return mpc.design(veh, settings)


def _with(settings, **changes):
    """The settings with changes {"table.key": value}."""
    d = settings.model_dump(mode="json")
    for key, v in changes.items():
        t, k = key.split(".")
        d[t][k] = v
    return mpc.settings_from_dict(d, "<test>")


def _full_load(veh, w):
    return np.interp(np.abs(w), veh.engine.full_load_speed, veh.engine.full_load_torque)


def _sample_speeds(res, dt):
    """omega_e at the controller samples k dt (what the controller measured, no noise)."""
    n = len(res.u_command)
    idx = np.rint(np.arange(n) * dt / (res.t[1] - res.t[0])).astype(int)
    return res["omega_e"][idx]


# ---------------------------------------------------------------------------
# Independent references
# ---------------------------------------------------------------------------


def cvxpy_first_move(content, settings, gear, xhat, T_d, u_prev, lo, hi):
    """The MPC's QP in sparse form (states are variables), physical units, solved by Clarabel."""
    import cvxpy as cp

    s = settings
    gd = content["gears"][str(gear)]
    m = content["model"]
    N, dt = s.horizon.N, s.horizon.dt
    r, k, b = gd["ratio"], gd["k"], gd["b"]
    Ad, Bd = np.array(gd["Ad"]), np.array(gd["Bd"])
    T_off = m["T_offset"]
    J1, Jv, bv, ce = m["J_1"], m["J_v_eq"], m["b_v_eq"], m["b_e"] + m["B_p"]
    d = xhat[3]
    # rigid-driveline shaft torque of the demand at the current speeds (written out, not read from the file)
    T_ref = (Jv * r * (T_d - T_off - ce * xhat[1]) + r * r * J1 * (bv * xhat[2] + d)) / (Jv + r * r * J1)
    sT, ss = s.scaling.torque, s.scaling.twist_rate
    w = s.weights
    du = s.limits.torque_rate_max * dt
    up = min(max(u_prev, lo), hi)
    x = cp.Variable((3, N + 1))
    T = cp.Variable(N)
    cons = [x[:, 0] == xhat[:3], T >= lo, T <= hi, cp.abs(T[0] - up) <= du, cp.abs(cp.diff(T)) <= du]
    cost = 0
    for kk in range(N):
        cons.append(x[:, kk + 1] == Ad @ x[:, kk] + Bd[:, 0] * (T[kk] - T_off) + Bd[:, 1] * d)
        f = w.terminal if kk == N - 1 else 1.0
        tsma = k * x[0, kk + 1] + b * (x[1, kk + 1] / r - x[2, kk + 1])
        tw = x[1, kk + 1] - r * x[2, kk + 1]
        cost += f * (w.shaft_torque * cp.square((tsma - T_ref) / (r * sT))
                     + w.twist_rate_of(gear) * cp.square(tw / ss))
    cost += w.demand * cp.sum_squares((T - T_d) / sT)
    cost += w.move * (cp.square((T[0] - up) / sT) + cp.sum_squares(cp.diff(T) / sT))
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == cp.OPTIMAL
    return float(T.value[0]), np.asarray(T.value)


CASES = [
    # gear, (omega_e, omega_v), T_d, u_prev, twist perturbation [rad], road load [N m]
    (2, (217.0, 29.5), 80.0, 5.0, 0.0, 37.0),       # tip-in: the rate limit binds
    (2, (217.0, 29.5), 0.0, 80.0, 0.0, 37.0),       # tip-out to closed throttle: the floor binds
    (2, (250.0, 34.0), 40.0, 40.0, 0.02, 40.0),     # cruising with a shuffle swing: unconstrained
    (4, (420.0, 120.0), 150.0, 135.0, 0.0, 90.0),   # above the full-load curve: the upper bound binds
    (1, (150.0, 11.5), 60.0, 55.0, -0.01, 30.0),    # 1st gear, twist on the coast side
]


@pytest.mark.parametrize("case", CASES)
def test_first_move_equals_cvxpy_clarabel(veh, settings, content, case):
    gear, (we, wv), T_d, u_prev, dalpha, d = case
    ctrl = mpc.controller_from_gains(content)
    xhat = ctrl.quasi_static_estimate(gear, (we, wv), u_prev, d)
    xhat[0] += dalpha
    lo, hi = 0.0, float(_full_load(veh, we))
    assert ctrl.bounds(we) == pytest.approx((lo, hi), abs=1e-12)
    u0, st, name, it, us, U = ctrl.solve_qp(gear, xhat, T_d, u_prev, we)
    assert st == mpc.OSQP_SOLVED, name
    ref0, refU = cvxpy_first_move(content, settings, gear, xhat, T_d, u_prev, lo, hi)
    assert abs(u0 - ref0) < 0.01, (u0, ref0)
    assert np.max(np.abs(U - refU)) < 0.2


def test_discrete_model_and_kalman_gain_are_independent_answers(veh, content, settings):
    import control
    import scipy.linalg as sla

    from drivesynth.reduction import reduce

    rm = reduce(veh)
    for key, gd in content["gears"].items():
        g = int(key)
        sysd = control.c2d(rm.statespace(g), settings.horizon.dt, method="zoh")
        np.testing.assert_allclose(gd["Ad"], sysd.A, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(gd["Bd"], sysd.B, rtol=1e-9, atol=1e-15)
        # steady-state Kalman gain from the DARE in physical units (the design solves it scaled)
        A, B = sysd.A, sysd.B
        F = np.block([[A, B[:, 1:2]], [np.zeros((1, 3)), np.ones((1, 1))]])
        G = np.r_[B[:, 0], 0.0]
        H = np.array([[0, 1.0, 0, 0], [0, 0, 1.0, 0]])
        e = settings.estimator
        Q = e.torque_noise ** 2 * np.outer(G, G) + np.diag([0, 0, 0, e.load_noise ** 2])
        R = np.diag([e.omega_e_noise ** 2, e.omega_v_noise ** 2])
        P = sla.solve_discrete_are(F.T, H.T, Q, R)
        M = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        np.testing.assert_allclose(gd["kalman_gain"], M, rtol=1e-5, atol=1e-9)
        assert max(abs(np.linalg.eigvals((np.eye(4) - M @ H) @ F))) < 1.0


def test_gain_file_round_trip_is_byte_identical(tmp_path, veh, settings, content):
    from drivesynth.synth.gains import read_gain_file, write_gain_file
    from drivesynth.synth.registry import load_controller

    p1 = write_gain_file(tmp_path / "a.json", content)
    p2 = write_gain_file(tmp_path / "b.json", mpc.design(veh, settings))
    assert p1.read_bytes() == p2.read_bytes()
    data = read_gain_file(p1)
    assert data["kind"] == "mpc" and data["vehicle"]["spec_hash"] == veh.spec_hash
    a, b = load_controller(p1, veh), mpc.controller_from_gains(content)
    x = a.quasi_static_estimate(2, (217.0, 29.5), 5.0, 37.0)
    assert a.solve_qp(2, x, 80.0, 5.0, 217.0)[0] == b.solve_qp(2, x, 80.0, 5.0, 217.0)[0]


# ---------------------------------------------------------------------------
# Closed loop on H_M
# ---------------------------------------------------------------------------


def _check_limits(veh, settings, res, ctrl):
    """The applied command against the bounds recomputed from the vehicle spec; returns binding counts."""
    u = np.asarray(res.u_command)
    we = _sample_speeds(res, settings.horizon.dt)
    hi = _full_load(veh, we)
    du = settings.limits.torque_rate_max * settings.horizon.dt
    assert np.all(u >= -1e-9), u.min()
    assert np.all(u <= hi + 1e-9), np.max(u - hi)
    assert np.all(np.abs(np.diff(u)[ctrl.history()["mpc"][1:]]) <= du + 1e-9)
    return {"floor": int(np.sum(u <= 1e-6)), "full_load": int(np.sum(u >= hi - 1e-6)),
            "rate": int(np.sum(np.abs(np.diff(u)) >= du - 1e-6))}


def test_closed_loop_respects_torque_limits(veh, settings, content):
    ctrl = mpc.controller_from_gains(content)
    res = simulate(veh, load_scenario(scenario_path("bench_tip_in_tip_out")), controller=ctrl)
    assert res.counters["status"] == "ok"
    bind = _check_limits(veh, settings, res, ctrl)
    assert bind["rate"] >= 1, bind     # the rate limit did bind
    assert ctrl.n_fallbacks == 0 and ctrl.solve_status_counts == {"solved": ctrl.n_solves}
    # the same controller object, run again, gives the same commands (reset restores the solvers)
    res2 = simulate(veh, load_scenario(scenario_path("bench_tip_in_tip_out")), controller=ctrl)
    np.testing.assert_array_equal(res.u_command, res2.u_command)
    # the tip-out reserve keeps the command off the closed-throttle floor over the 3 s at zero demand (its
    # 1.0 s fade leaves R exp(-3) at the next tip-in); without the reserve the floor binds
    s0 = _with(settings, **{"limits.tip_out_reserve": 0.0})
    ctrl0 = mpc.controller_from_gains(mpc.design(veh, s0))
    res0 = simulate(veh, load_scenario(scenario_path("bench_tip_in_tip_out")), controller=ctrl0)
    bind0 = _check_limits(veh, s0, res0, ctrl0)
    assert bind0["floor"] > 10 and bind0["rate"] >= 1, bind0
    h = ctrl.history()
    at_floor = (h["t"] > 4.1) & (h["t"] < 7.0)
    R = settings.limits.tip_out_reserve / content["gears"]["2"]["ratio"]
    expected = R * np.exp(-(h["t"][at_floor] - 4.02) / settings.limits.tip_out_reserve_time)
    np.testing.assert_allclose(h["demand"][at_floor], expected, rtol=0.05)


def test_closed_loop_caps_at_the_full_load_curve(veh, settings, content):
    data = read_toml(scenario_path("tip_in_2nd"))
    data["scenario"]["name"] = "tip_in_2nd_200"
    data["scenario"]["duration"] = 3.0
    data["inputs"]["T_e"] = {"t": [0.0, 1.0, 1.02, 3.0], "value": [5.0, 5.0, 200.0, 200.0]}
    scen = Scenario.from_dict(data)
    ctrl = mpc.controller_from_gains(content)
    res = simulate(veh, scen, controller=ctrl)
    bind = _check_limits(veh, settings, res, ctrl)
    assert bind["full_load"] > 50, bind
    h = ctrl.history()
    np.testing.assert_allclose(h["hi"], _full_load(veh, _sample_speeds(res, settings.horizon.dt)), atol=1e-9)


def test_failed_solves_are_counted_and_fall_back_to_the_rate_limited_demand(veh, settings):
    st = _with(settings, **{"osqp.max_iter": 1})
    ctrl = mpc.controller_from_gains(mpc.design(veh, st))
    res = simulate(veh, load_scenario(scenario_path("tip_in_2nd")), controller=ctrl)
    h = ctrl.history()
    assert ctrl.n_solves == int(h["mpc"].sum()) > 400
    # OSQP stops at max_iter with "maximum iterations reached" or "solved inaccurate": neither is accepted.
    # One iteration from the warm start can still be a solution (a step whose optimum did not move).
    n_ok = ctrl.solve_status_counts.get("solved", 0)
    assert ctrl.n_fallbacks == ctrl.n_solves - n_ok == int(h["fallback"].sum())
    assert ctrl.n_fallbacks > 0.95 * ctrl.n_solves
    assert sum(ctrl.solve_status_counts.values()) == ctrl.n_solves
    assert ctrl.solve_status_counts.get("maximum iterations reached", 0) > 0
    assert not np.any(h["fallback"][~h["mpc"]])
    # the safe torque: the demand, rate-limited from the previously applied torque, within the bounds
    du = st.limits.torque_rate_max * st.horizon.dt
    u, T_d = np.asarray(res.u_command), h["demand"]
    for k in np.flatnonzero(h["fallback"])[1:]:
        want = min(max(T_d[k], u[k - 1] - du), u[k - 1] + du)
        assert u[k] == pytest.approx(min(max(want, h["lo"][k]), h["hi"][k]), abs=1e-12)
    assert np.isclose(np.abs(np.diff(u)), du).sum() >= 3   # the tip-in was rate limited (5 -> 80 N m)


def test_some_failed_solves_are_counted_among_good_ones(veh, settings):
    st = _with(settings, **{"osqp.max_iter": 6})
    ctrl = mpc.controller_from_gains(mpc.design(veh, st))
    simulate(veh, load_scenario(scenario_path("tip_in_2nd")), controller=ctrl)
    h = ctrl.history()
    assert 0 < ctrl.n_fallbacks < ctrl.n_solves
    assert ctrl.n_fallbacks == int(h["fallback"].sum()) == ctrl.n_solves - ctrl.solve_status_counts["solved"]
    assert sum(ctrl.solve_status_counts.values()) == ctrl.n_solves


def test_neutral_and_slipping_clutch_pass_the_demand_through(veh, content):
    ctrl = mpc.controller_from_gains(content)
    res = simulate(veh, load_scenario(scenario_path("shift_1_2")), controller=ctrl)
    h = ctrl.history()
    neutral = h["gear"] == 0
    assert neutral.any() and not h["mpc"][neutral].any()
    passed = np.array([s.startswith("pass-through") for s in h["status"]])
    assert not (passed & (h["mpc"] | h["gap"])).any()
    np.testing.assert_allclose(np.asarray(res.u_command)[passed],
                               np.clip(h["demand"], h["lo"], h["hi"])[passed], atol=1e-12)
    assert any(s == "pass-through (clutch slipping)" for s in h["status"])
    assert h["mpc"][h["t"] > 3.0].all()      # back in control with the clutch closed in 2nd


def test_estimator_follows_h_m(veh, settings, content):
    """On H_m itself the Kalman filter's road-load estimate converges to H_m's flat-road load; with the
    friction table the controller's engine has friction_offset more friction than H_m's line, so the filter
    explains the same motion with r times that less load."""
    m = content["model"]
    for c in (mpc.design(veh, _with(settings, **{"friction.model": "line"})), content):
        ctrl = mpc.controller_from_gains(c)
        res = simulate(veh, load_scenario(scenario_path("tip_in_2nd")), controller=ctrl, model="Hm")
        xi = ctrl.estimate()
        wv = res["omega_vehicle"][-1]
        dT = ctrl.history()["friction_offset"][-1]
        assert (dT == 0.0) == (c["settings"]["friction"]["model"] == "line")
        r = c["gears"]["2"]["ratio"]
        assert xi[3] == pytest.approx(m["T_roll"] + m["air_coef"] * wv * wv - r * dT, abs=1.0)
        if dT == 0.0:      # the controller's model is the plant: the twist too
            assert xi[0] == pytest.approx(res["alpha_t"][-1], abs=2e-4)


def test_tip_in_target_on_h_m_detailed(veh, settings, content):
    """The tip-in target on H_M: tip_in_2nd, first shuffle p-p at most half the open loop's, delay <= +50 ms."""
    scen = load_scenario(scenario_path("tip_in_2nd"))
    ol = simulate(veh, scen)
    ctrl = mpc.controller_from_gains(content)
    cl = simulate(veh, scen, controller=ctrl)
    e_ol = event_indices(ol.t, ol["a_vehicle"], 1.0)
    e_cl = event_indices(cl.t, cl["a_vehicle"], 1.0)
    assert e_cl["first_shuffle_pp"] <= 0.5 * e_ol["first_shuffle_pp"], (e_cl["first_shuffle_pp"], e_ol)
    assert e_cl["response_delay"] <= e_ol["response_delay"] + 0.050
    assert e_cl["a_ss"] == pytest.approx(e_ol["a_ss"], rel=0.05)      # follows the demand
    _check_limits(veh, settings, cl, ctrl)
    assert ctrl.n_fallbacks == 0


# ---------------------------------------------------------------------------
# Settings
# ---------------------------------------------------------------------------


def _toml_with(tmp_path, old, new, count=1):
    text = SETTINGS.read_text()
    assert old in text, old
    p = tmp_path / "mpc.toml"
    p.write_text(text.replace(old, new, count))
    return p


BAD = [
    ("twist_rate = [", "twist = [", "weights.twist", "unknown key"),
    ("twist_rate = [0.05, 0.05, 0.05, 0.6, 1.0]", "twist_rate = [0.05, 0.05, 0.05, 0.6, -1.0]",
     "weights.twist_rate[4]", ">= 0"),
    ("N = 30 ", "N = 0 ", "horizon.N", ">= 1"),
    ("eps_abs = 1e-5", "eps_abs = 0.0", "osqp.eps_abs", "> 0"),
    ('lower_bound = "closed_throttle"', 'lower_bound = "zero"', "limits.lower_bound", "closed_throttle"),
    ("gears = [1, 2, 3, 4, 5]", "gears = [0, 2]", "limits.gears", "gear 0"),
    ("torque_rate_max = 2000.0", "torque_rate_max = -5.0", "limits.torque_rate_max", "> 0"),
    ("check_termination = 3 ", 'check_termination = "3" ', "osqp.check_termination", "integer"),
    ("[osqp]", "[solver]", "solver", "unknown key"),
    ("release_speed = 30.0", "release_speed = 5.0", "limits.release_speed", "slip_speed"),
    ("traverse_speed = 1.0", "traverse_speed = -1.0", "backlash.traverse_speed", "> 0"),
    ("delay = 0 ", "delay = -1 ", "horizon.delay", ">= 0"),
]


@pytest.mark.parametrize("old,new,key,what", BAD)
def test_bad_settings_name_the_key(tmp_path, old, new, key, what):
    p = _toml_with(tmp_path, old, new)
    with pytest.raises(SpecError) as ei:
        mpc.load_settings(p)
    msg = str(ei.value)
    assert "\n" not in msg and f": {key}: " in msg and what in msg and "fix:" in msg, msg


def test_no_output_weight_is_refused(tmp_path):
    p = tmp_path / "mpc.toml"
    p.write_text(SETTINGS.read_text().replace("shaft_torque = 1.0", "shaft_torque = 0.0")
                 .replace("twist_rate = [0.05, 0.05, 0.05, 0.6, 1.0]", "twist_rate = 0.0"))
    with pytest.raises(SpecError, match=r"weights\.twist_rate: .*fix:"):
        mpc.load_settings(p)


def test_missing_settings_file_and_wrong_kind(tmp_path, content):
    with pytest.raises(SpecError, match="file not found"):
        mpc.load_settings(tmp_path / "nope.toml")
    with pytest.raises(InputError, match="kind"):
        mpc.controller_from_gains({**content, "kind": "lqr"})


def test_design_script_writes_nothing_on_bad_settings(tmp_path):
    bad = _toml_with(tmp_path, "N = 30 ", "N = -3 ")
    out = tmp_path / "g.json"
    r = subprocess.run([sys.executable, str(ROOT / "controllers" / "design_mpc.py"), "--settings", str(bad),
                        "--out", str(out)], capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 2 and not out.exists()
    assert "horizon.N" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_default_gain_file_is_current(veh, content):
    """controllers/gains/mpc_default.json is what the design script writes for the default inputs."""
    from drivesynth.synth.gains import dumps
    from drivesynth.synth.registry import design_record, settings_path

    p = ROOT / "controllers" / "gains" / "mpc_default.json"
    assert p.read_text() == dumps({**content, "design": design_record("mpc", settings_path("mpc"))})
    assert json.loads(p.read_text())["settings"]["horizon"]["N"] == 30 and math.isfinite(content["dt"])


def test_minus_friction_floor_is_the_friction_table(veh, settings):
    from drivesynth.models.detailed.crankshaft import t_fric_py
    from drivesynth.models.detailed.params import build_params

    st = _with(settings, **{"limits.lower_bound": "minus_friction", "limits.t_engine": 90.0})
    ctrl = mpc.controller_from_gains(mpc.design(veh, st))
    P = build_params(veh)
    for w in (80.0, 217.0, 333.3, 600.0):
        lo, hi = ctrl.bounds(w)
        assert lo == pytest.approx(-t_fric_py(P, w, 90.0), abs=1e-9)
        assert hi == pytest.approx(float(_full_load(veh, w)), abs=1e-12)


def test_gap_model_is_h_m_with_the_shaft_free(veh, content):
    """The estimator's gap model: H_m's A with k = b = 0 (nothing depends on the position in the gap), and
    the filter never corrects that position (no measurement sees it)."""
    from drivesynth.models.reduced.reduction import a_matrix
    from drivesynth.reduction import reduce

    rm = reduce(veh)
    assert content["model"]["alpha_backlash"] == veh.semi_axle.alpha_backlash > 0
    for _key, gd in content["gears"].items():
        r = gd["ratio"]
        A, A_gap = np.asarray(gd["A"]), np.asarray(gd["A_gap"])
        np.testing.assert_allclose(A_gap, a_matrix(r, 0.0, 0.0, rm.J_1, rm.J_v_eq, rm.b_e, rm.B_p, rm.b_v_eq))
        assert np.all(A_gap[:, 0] == 0.0)
        # what the shaft adds: -T_sma / (r J_1) on omega_e, +T_sma / J_v on omega_v, T_sma = k a + b (w_e / r - w_v)
        shaft = np.array([gd["k"], gd["b"] / r, -gd["b"]])
        np.testing.assert_allclose(A[1] - A_gap[1], -shaft / (r * rm.J_1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(A[2] - A_gap[2], shaft / rm.J_v_eq, rtol=1e-12, atol=1e-12)
        M = np.asarray(gd["kalman_gain_gap"])
        assert M.shape == (4, 2) and np.all(M[0] == 0.0) and np.all(np.isfinite(M))


def _tip_out_1st(veh, settings, traverse):
    """tip_out_2nd moved to 1st gear at 15 km/h on H_M: (event indices, backlash figures, controller)."""
    from drivesynth.models.detailed.params import build_params
    from drivesynth.verify.backlash import backlash_report
    from drivesynth.verify.cases import modified_scenario

    scen = modified_scenario(load_scenario(scenario_path("tip_out_2nd")).for_vehicle(veh), 1, 15.0, {})
    ctrl = mpc.controller_from_gains(mpc.design(veh, _with(settings, **{"backlash.traverse": traverse})))
    res = simulate(veh, scen, controller=ctrl)
    return (event_indices(res.t, res["a_vehicle"], 1.0), backlash_report(res, build_params(veh), scen).figures(),
            ctrl)


def test_backlash_traverse_crosses_the_gap_instead_of_floating_in_it(veh, settings):
    """Without the gap mode the estimator reads the gap as H_m's shaft twist (k x gap: hundreds of N m) and
    the MPC holds the engine at its friction torque in the gap; with it, the traverse law crosses at about
    traverse_speed and the QP takes the contact: the rise time meets the 0.35 s requirement, the impact
    stays below the 3 rad/s one."""
    e_on, bl_on, c_on = _tip_out_1st(veh, settings, True)
    e_off, bl_off, c_off = _tip_out_1st(veh, settings, False)
    assert c_off.history()["gap"].sum() == 0 and c_on.history()["gap"].sum() >= 3
    assert bl_on["bl_crossings"] == bl_off["bl_crossings"] == 1.0
    t_gap = 2 * veh.semi_axle.alpha_backlash / settings.backlash.traverse_speed
    assert bl_on["bl_max_time_in_gap"] < 2.5 * t_gap < bl_off["bl_max_time_in_gap"], (bl_on, bl_off)
    # nominal car: 0.22 s against 0.33 s (0.36-0.41 s, failing, over the campaign's spread of parts)
    assert e_on["rise_time"] <= min(0.35, e_off["rise_time"] - 0.05), (e_on["rise_time"], e_off["rise_time"])
    assert bl_on["bl_max_impact_speed"] < 3.0
    assert e_on["first_shuffle_pp"] <= 0.6 * abs(e_on["delta"])


DELAY_CAMPAIGN = """
[campaign]
name = "mpc_delay"
description = "The MPC with and without delay compensation on an ECU with one sample of actuator delay"
seed = 20260501
vehicle = "{veh}"
requirements = ["default"]

[controllers]
design0 = "{g0}"
design1 = "{g1}"

[scenarios.tip_out_tip_in]
file = "tip_out_tip_in_2nd"
class = "tip_out_tip_in"

[[sweep]]
name = "delay"
controllers = ["design0", "design1"]
scenarios = ["tip_out_tip_in"]
points = [[2, 40.0], [3, 50.0]]
draws = 8

[sweep.random]
"body.M_v" = {{ uniform = [1100.0, 1450.0] }}

[sweep.sensors]
noise_omega_e = 0.5
noise_omega_vehicle = 0.02
quant_omega_e = 0.1
delay = 1
"""


def test_delay_compensation_on_an_ecu_with_one_sample_of_delay(tmp_path, veh, settings):
    """The default campaign's delay sweep (one sample of actuator delay, noisy sensors) with the MPC
    designed without (horizon.delay = 0) and with (= 1) the delay in its prediction: unmodelled, the
    delay leaves noisy tails under-damped (zeta 0.045 measured); compensated, every case passes."""
    from drivesynth.spec import default_vehicle_path
    from drivesynth.synth.gains import write_gain_file
    from drivesynth.verify.run import verify_campaign
    from drivesynth.verify.verdicts import evaluate_all

    paths = {}
    for d in (0, 1):
        paths[d] = write_gain_file(tmp_path / f"mpc_d{d}.json",
                                   mpc.design(veh, _with(settings, **{"horizon.delay": d})))
    camp = tmp_path / "delay.toml"
    camp.write_text(DELAY_CAMPAIGN.format(veh=default_vehicle_path(), g0=paths[0], g1=paths[1]))
    v = verify_campaign(camp, write=False, workers=1, progress=False)
    zeta = {}
    for name in ("design0", "design1"):
        rows = [r for r in v.rows if r["controller"] == name]
        verdicts = {x["id"]: x for x in evaluate_all(v.requirements, rows)}
        zeta[name] = verdicts["shuffle_damping"]
        assert all(x["verdict"] in ("pass", "no_cases") for k, x in verdicts.items() if k != "shuffle_damping"), name
    assert zeta["design1"]["verdict"] == "pass", zeta["design1"]
    assert zeta["design0"]["worst_value"] < 0.08 < zeta["design1"]["worst_value"]


def test_gain_file_of_another_version_asks_for_a_redesign(content):
    """A gain file whose stored settings lack a key this version needs (here horizon.delay, added after
    the first MPC files were written): one line that says to design it again, not how to edit settings."""
    import copy

    old = copy.deepcopy(content)
    del old["settings"]["horizon"]["delay"]
    with pytest.raises(InputError) as ei:
        mpc.controller_from_gains(old)
    msg = str(ei.value)
    assert "\n" not in msg and "horizon.delay" in msg and msg.endswith("fix: re-run drivesynth design mpc for it")


def test_scalar_table_lookup_is_np_interp(content):
    """The per-sample bound lookup equals np.interp, clamped ends included, on the gain file's tables."""
    rng = np.random.default_rng(3)
    lim = content["limits"]
    for w_key, T_key in (("full_load_speed", "full_load_torque"), ("floor_speed", "floor_torque")):
        xp, fp = lim[w_key], lim[T_key]
        xs = np.concatenate([rng.uniform(0.5 * xp[0], 1.5 * xp[-1], 500), xp, [0.0, 1e4]])
        np.testing.assert_allclose([mpc.interp1(float(x), xp, fp) for x in xs], np.interp(xs, xp, fp), rtol=1e-14)


def test_bounds_and_friction_offset_are_interp1_of_the_tables(content):
    """The controller's per-sample lookups are interp1 on the gain file's tables, to the last bit: the bounds
    at |omega_e|, and the friction table bilinear (interp1 in speed on every row, then in temperature),
    between the knots, at them, at the clamped ends, and with the temperature changing from call to call."""
    ctrl = mpc.controller_from_gains(content)
    lim, m = content["limits"], content["model"]
    ws_f, ts_f, rows = m["friction_speed"], m["friction_temperature"], m["friction_torque"]
    knots = sorted(set(lim["floor_speed"]) | set(lim["full_load_speed"]) | set(ws_f))
    rng = np.random.default_rng(5)
    ws = np.concatenate([rng.uniform(-1.2 * knots[-1], 1.2 * knots[-1], 300), knots, np.negative(knots), [0.0]])
    ts = np.concatenate([rng.uniform(ts_f[0] - 20.0, ts_f[-1] + 20.0, 30), ts_f])
    for w in ws:
        a = abs(float(w))
        assert ctrl.bounds(w) == (mpc.interp1(a, lim["floor_speed"], lim["floor_torque"]),
                                  mpc.interp1(a, lim["full_load_speed"], lim["full_load_torque"]))
    for w, t in zip(rng.choice(ws, 2000), rng.choice(ts, 2000)):
        a = abs(float(w))
        tf = mpc.interp1(float(t), ts_f, [mpc.interp1(a, ws_f, row) for row in rows])
        assert ctrl.friction_offset(w, t) == tf - (m["b_e"] * a + m["T_offset"])


def test_tip_out_reserve_reaches_the_demand_reference(content, settings, veh):
    """The MPC's demand reference carries the tip-out reserve (the LQR's, per gear: wheel torque / ratio),
    through the same reference signals as every controller."""
    from drivesynth.sim.context import input_schedule
    from drivesynth.sim.controllers import reference_signals

    ctrl = mpc.controller_from_gains(content)
    R = settings.limits.tip_out_reserve
    assert R > 0
    for g, gd in content["gears"].items():
        assert ctrl.demand_shaping["reserve_by_gear"][int(g) + 1] == pytest.approx(R / gd["ratio"])
    scen = load_scenario(scenario_path("tip_out_2nd")).for_vehicle(veh)
    u = input_schedule(scen)
    from drivesynth.models.detailed.layout import U_TE
    ref = reference_signals(ctrl, u, U_TE)[:, 0]
    k = int(round(1.02 / scen.dt))
    assert np.all(ref >= u[:, U_TE]) and ref[k] == pytest.approx(R / content["gears"]["2"]["ratio"], rel=0.05)


def test_friction_offset_is_the_friction_table_against_h_m_line(veh, content):
    """friction.model = "table": the model's engine torque is T_e minus what H_m's friction line (fitted at
    110 degC) leaves out of the vehicle's table at the measured temperature, read with the simulator's own
    friction function; "line" leaves it at 0 and asks for no temperature."""
    from drivesynth.models.detailed.crankshaft import t_fric_py
    from drivesynth.models.detailed.params import build_params

    P = build_params(veh)
    ctrl = mpc.controller_from_gains(content)
    assert content["settings"]["friction"]["model"] == "table"
    assert ctrl.ref_names == ("T_e_demand", "t_engine")
    m = content["model"]
    for w in (80.0, 217.0, 300.0, 455.5):
        for T in (-5.0, 20.0, 35.0, 90.0, 110.0, 130.0):
            line = m["b_e"] * w + m["T_offset"]
            assert ctrl.friction_offset(w, T) == pytest.approx(t_fric_py(P, w, T) - line, abs=1e-9)
    assert ctrl.friction_offset(300.0, 20.0) > 15.0 > 3.0 > abs(ctrl.friction_offset(300.0, 110.0))
    d = json.loads(json.dumps(content, default=lambda a: a.tolist()))
    d["settings"]["friction"]["model"] = "line"
    line_ctrl = mpc.controller_from_gains(d)
    assert line_ctrl.ref_names == ("T_e_demand",) and line_ctrl.friction_offset(300.0, 20.0) == 0.0


def _fifth_gear_cold(duration):
    data = read_toml(scenario_path("tip_out_2nd"))
    data["scenario"]["name"] = "tip_out_5th_cold"
    data["scenario"]["duration"] = duration
    data["initial"]["gear"] = data["inputs"]["gear"] = 5
    data["initial"]["speed_kmh"] = 120.0
    data["inputs"]["t_engine"] = 20.0
    return Scenario.from_dict(data)


def test_cold_engine_friction_is_not_read_as_road_load(veh, settings, content):
    """At 20 degC the engine has 19 N m more friction at 300 rad/s than H_m's line: with the line the
    estimator takes it for road load (+33 % in a 120 km/h cruise in 5th, measured), with the table at the
    measured temperature it finds H_m's road load; and the traverse law, which drives the free engine in the
    backlash gap, then meets the coast side softer after the tip-out (2.13 against 2.48 rad/s, measured)."""
    from drivesynth.models.detailed.params import build_params
    from drivesynth.verify.backlash import backlash_report

    line = mpc.design(veh, _with(settings, **{"friction.model": "line"}))
    err, impact = {}, {}
    for name, c in (("line", line), ("table", content)):
        ctrl = mpc.controller_from_gains(c)
        res = simulate(veh, _fifth_gear_cold(0.99), controller=ctrl)
        load = ctrl.road_load(float(res["omega_vehicle"][-1]))
        err[name] = abs(ctrl.estimate()[3] - load) / load
        scen = _fifth_gear_cold(2.5).for_vehicle(veh)
        res = simulate(veh, scen, controller=ctrl)
        impact[name] = backlash_report(res, build_params(veh), scen).figures()["bl_max_impact_speed"]
    assert err["table"] < 0.02 < 0.2 < err["line"], err
    assert impact["table"] < impact["line"] - 0.2, impact
