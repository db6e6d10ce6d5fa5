"""Anti-shuffle LQR + Kalman filter: independent checks of the design and its closed loop.

Every reference value here is computed independently of drivesynth.synth.lqr (scipy's
DARE solver, scipy.linalg.expm, H_m's parameters by the formulas of docs/model.md) or is a
physical requirement (the tip-in target, steady state, no windup).
"""

from __future__ import annotations

import copy
import json
import shutil
import subprocess
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from drivesynth.base.errors import InputError, SpecError
from drivesynth.models.detailed.params import build_params
from drivesynth.reduction import reduce, simulate
from drivesynth.sim.context import input_schedule
from drivesynth.sim.controllers import LinearController
from drivesynth.spec import Scenario, default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.spec.project import defaults_root
from drivesynth.synth import gains, lqr, registry
from drivesynth.synth.export import lqr_header
from drivesynth.verify.backlash import backlash_report
from drivesynth.verify.cases import modified_scenario
from drivesynth.verify.indices import event_indices

ROOT = defaults_root()
SETTINGS = ROOT / "controllers" / "settings" / "lqr.toml"
GEARS = ("1", "2", "3", "4", "5")
DT = 0.01


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module")
def rm(veh):
    return reduce(veh)


@pytest.fixture(scope="module")
def content(veh, rm):
    """The design with the default settings, as read back from its gain file (JSON types)."""
    return json.loads(gains.dumps(lqr.design(veh, lqr.load_settings(), rm=rm)))


@pytest.fixture(scope="module")
def ctrl(content, veh):
    return registry.load_controller(content, veh)


def _zoh(A, B, dt):
    """Zero-order hold by the matrix exponential of the block matrix [[A, B], [0, 0]]."""
    n, m = A.shape[0], B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def _raw_settings():
    return tomllib.loads(SETTINGS.read_text())


def _tip_in(duration=None, **inputs):
    raw = tomllib.loads(Path(scenario_path("tip_in_2nd")).read_text())
    raw["inputs"].update(inputs)
    if duration is not None:
        raw["scenario"]["duration"] = duration
        raw["inputs"]["T_e"]["t"][-1] = duration
    return Scenario.from_dict(raw)


# --------------------------------------------------------------------------
# the gains equal the Riccati solutions
# --------------------------------------------------------------------------


@pytest.mark.parametrize("g", GEARS)
def test_lqr_gain_is_the_dare_solution(content, g):
    d = content["gears"][g]["lqr"]
    A, B, Q, R, K = (np.array(d[k], float) for k in ("A", "B", "Q", "R", "K"))
    P = sla.solve_discrete_are(A, B, Q, R)
    K_ref = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(K, K_ref, rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(np.array(d["P"]), P, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("g", GEARS)
def test_kalman_gain_is_the_dual_dare_solution(content, g):
    d = content["gears"][g]["kalman"]
    Phi, C, G, Qn, Rn, M, L = (np.array(d[k], float) for k in ("Phi", "C", "G", "Qn", "Rn", "M", "L"))
    P = sla.solve_discrete_are(Phi.T, C.T, G @ Qn @ G.T, Rn)        # prior covariance
    M_ref = P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)
    np.testing.assert_allclose(M, M_ref, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(L, Phi @ M_ref, rtol=1e-6, atol=1e-9)
    assert np.max(np.abs(np.linalg.eigvals(Phi - L @ C))) < 1.0
    # the stated noise levels are the ones in the settings file
    kf = _raw_settings()["kalman"]
    np.testing.assert_allclose(np.sqrt(np.diag(Rn)), [kf["sigma_omega_e"], kf["sigma_omega_v"]])


@pytest.mark.parametrize("g", GEARS)
def test_design_model_is_the_zoh_of_hm_shuffle(content, rm, g):
    """A, B printed for the LQR: ZOH of the twist oscillator written from H_m's parameters, plus the integrator."""
    gm = rm.gears[int(g)]
    r, k, b = gm.ratio, gm.k, gm.b
    c = 1.0 / (r * r * (rm.J_e + rm.J_clutch_eq)) + 1.0 / rm.J_v_eq
    Ac = np.array([[0.0, 1.0], [-k * c, -b * c]])
    Bc = np.array([[0.0], [1.0 / (r * (rm.J_e + rm.J_clutch_eq))]])
    Ad, Bd = _zoh(Ac, Bc, DT)
    d = content["gears"][g]["lqr"]
    A, B = np.array(d["A"]), np.array(d["B"])
    np.testing.assert_allclose(A[:2, :2], Ad, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(B[:2], Bd, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(A[2], [-DT * k, -DT * b, 1.0], rtol=1e-12)
    # and the estimator model is the ZOH of H_m's (A_i, B_i) of eq. 44-45 with the load as a state
    Ae = np.zeros((4, 4))
    Ae[:3, :3] = rm.A(int(g))
    Ae[:3, 3] = rm.B(int(g))[:, 1]
    Be = np.zeros((4, 1))
    Be[:3, 0] = rm.B(int(g))[:, 0]
    Phi, Gam = _zoh(Ae, Be, DT)
    np.testing.assert_allclose(np.array(content["gears"][g]["kalman"]["Phi"]), Phi, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.array(content["gears"][g]["kalman"]["Gamma"]), Gam, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize("g", [1, 2, 3, 4, 5])
def test_closed_loop_on_hm_is_stable_and_damps_the_shuffle(ctrl, rm, g):
    """H_m (ZOH, gear g) in feedback with the LinearController as the simulator runs it."""
    Phi, Gam = _zoh(rm.A(g), rm.B(g)[:, :1], DT)
    Cp = rm.C()
    i = g + 1
    Ac, Bc, Cc, Dc, Ec = ctrl.A[i], ctrl.B[i], ctrl.C[i], ctrl.D[i], ctrl.E[i].reshape(-1, 1)
    Dy = Dc[:, :2]
    top = np.hstack([Phi + Gam @ Dy @ Cp, Gam @ Cc])
    bot = np.hstack([Bc[:, :2] @ Cp + Ec @ Dy @ Cp, Ac + Ec @ Cc])
    lam = np.linalg.eigvals(np.vstack([top, bot]))
    assert np.max(np.abs(lam)) < 1.0
    s = np.log(lam) / DT
    osc = s[s.imag > 2 * np.pi * 0.5]
    zeta_open = rm.shuffle(g)["zeta"]
    assert osc.size > 0
    assert np.min(-osc.real / np.abs(osc)) > max(0.3, 3 * zeta_open)


def test_neutral_and_reverse_pass_the_demand_through(ctrl, content):
    for g in (-1, 0):
        np.testing.assert_array_equal(ctrl.D[g + 1, 0], [0.0, 0.0, 1.0, 0.0])
        np.testing.assert_array_equal(ctrl.C[g + 1, 0], np.zeros(5))
    assert content["passthrough"]["gears"] == [-1, 0]


# --------------------------------------------------------------------------
# the tip-in target, on H_M (and on H_m)
# --------------------------------------------------------------------------


@pytest.mark.parametrize("model", ["HM", "Hm"])
def test_tip_in_2nd_halves_the_first_shuffle_without_slowing_the_response(veh, model):
    scen = load_scenario(scenario_path("tip_in_2nd"))
    c = registry.load_controller(ROOT / "controllers" / "gains" / "lqr_default.json", veh)
    lqr.prime(c, veh, scen)
    open_ = simulate(veh, scen, model=model)
    closed = simulate(veh, scen, controller=c, model=model)
    assert open_.ok and closed.ok
    t0 = 1.0                                     # the pedal step
    io = event_indices(open_.t, open_["a_vehicle"], t0)
    ic = event_indices(closed.t, closed["a_vehicle"], t0)
    assert io["first_shuffle_pp"] > 1.0          # there is a shuffle to damp
    assert ic["first_shuffle_pp"] <= 0.5 * io["first_shuffle_pp"]
    assert ic["response_delay"] <= io["response_delay"] + 0.050
    assert np.all(closed.u_command >= c.u_min) and np.all(closed.u_command <= c.u_max)


def test_no_steady_state_error_on_a_slope(veh, ctrl):
    """H_m, 5 % slope: after the tip-in the engine torque returns to the demand and the car accelerates
    exactly as the open-loop car with the demanded torque (the rigid-driveline reference)."""
    scen = _tip_in(duration=12.0, slope=5.0)
    lqr.prime(ctrl, veh, scen)
    o = simulate(veh, scen, model="Hm")
    c = simulate(veh, scen, controller=ctrl, model="Hm")
    assert abs(c.u_command[-1] - 80.0) < 0.1
    assert abs(c["a_vehicle"][-1] - o["a_vehicle"][-1]) < 0.005 * abs(o["a_vehicle"][-1]) + 1e-3
    assert abs(c.u_command[90] - 5.0) < 0.2          # before the step too


def test_saturation_does_not_wind_up(veh, rm):
    """Demand above u_max for 1.5 s, then well below: the command returns to the demand at once."""
    raw = _raw_settings()
    raw["limits"]["u_max"] = 70.0
    c = registry.load_controller(json.loads(gains.dumps(lqr.design(veh, raw, rm=rm))), veh)
    scen = _tip_in(T_e={"t": [0.0, 1.0, 1.02, 2.5, 2.52, 5.0], "value": [20.0, 20.0, 100.0, 100.0, 40.0, 40.0]})
    lqr.prime(c, veh, scen)
    r = simulate(veh, scen, controller=c, model="Hm")
    u = r.u_command
    assert np.max(u) <= 70.0 and np.sum(u >= 70.0 - 1e-9) > 100          # it was saturated
    assert np.all(np.abs(u[280:] - 40.0) < 2.0)                           # 0.3 s after the drop
    raw["lqr"]["anti_windup"] = 0.0                                        # without: it winds up
    c0 = registry.load_controller(json.loads(gains.dumps(lqr.design(veh, raw, rm=rm))), veh)
    lqr.prime(c0, veh, scen)
    u0 = simulate(veh, scen, controller=c0, model="Hm").u_command
    assert np.max(np.abs(u0[280:] - 40.0)) > 5.0


def test_gear_change_passes_neutral_through_and_stays_bounded(veh, ctrl):
    scen = load_scenario(scenario_path("shift_2_3")).for_vehicle(veh)  # inputs relative to the vehicle: its SI numbers
    lqr.prime(ctrl, veh, scen)
    r = simulate(veh, scen, controller=ctrl, model="Hm")
    assert r.ok
    dem = input_schedule(scen)[:, 0]
    gear = r["gear"][::10][: dem.size]
    k = np.arange(1, dem.size - 1)
    neutral = k[(gear[k - 1] == 0) & (gear[k] == 0) & (gear[k + 1] == 0)]
    assert neutral.size > 5
    np.testing.assert_allclose(r.u_command[neutral], dem[neutral], atol=1e-9)
    assert np.all(np.isfinite(r.u_command))


def test_initial_state_starts_without_a_transient(veh, ctrl):
    scen = load_scenario(scenario_path("tip_in_2nd"))
    lqr.prime(ctrl, veh, scen)
    r = simulate(veh, scen, controller=ctrl, model="Hm")
    assert np.max(np.abs(r.u_command[:90] - 5.0)) < 0.2
    # the controller's reset(y0, ...) gives the same state as prime()
    x_prime = ctrl.x0.copy()
    ctrl.reset(y0=[r["omega_e"][0], r["omega_vehicle"][0]], ref0=[5.0, 1.0], gear=2)
    np.testing.assert_allclose(ctrl._x, x_prime, rtol=1e-9)
    ctrl.reset()


# --------------------------------------------------------------------------
# settings and inputs
# --------------------------------------------------------------------------


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["lqr"].update(twist_rate_mx=0.1), "lqr.twist_rate_mx"),
    (lambda d: d["lqr"].pop("torque_max"), "lqr.torque_max"),
    (lambda d: d["lqr"].update(torque_max=-1.0), "lqr.torque_max"),
    (lambda d: d["lqr"].update(error_max=[75.0, 75.0, 75.0, 25.0, -15.0]), "lqr.error_max[4]"),
    (lambda d: d["lqr"].update(torque_max=[6.0, 6.0, 6.0, 6.0, "6"]), "lqr.torque_max[4]"),
    (lambda d: d["kalman"].update(sigma_omega_e="0.05"), "kalman.sigma_omega_e"),
    (lambda d: d["design"].update(gears=[1, 2, 2]), "design.gears"),
    (lambda d: d["design"].update(gears=[0]), "design.gears[0]"),
    (lambda d: d["design"].update(b_method="fit"), "design.b_method"),
    (lambda d: d["limits"].update(u_max="full_load_avg"), "limits.u_max"),
    (lambda d: d["lqr"].update(anti_windup=1.5), "lqr.anti_windup"),
    (lambda d: d.update(extra={}), "extra"),
])
def test_settings_errors_name_the_key(tmp_path, edit, key):
    d = _raw_settings()
    edit(d)
    p = tmp_path / "s.toml"
    p.write_text(_to_toml(d))
    with pytest.raises(SpecError) as ei:
        lqr.load_settings(p)
    msg = str(ei.value)
    assert "\n" not in msg and f": {key}:" in msg and "fix:" in msg


@pytest.mark.parametrize("limits, fragment", [
    ({"u_max": 500.0}, "exceeds the engine's full-load maximum"),
    ({"u_min": -10.0}, "cannot be negative"),
    ({"u_min": 50.0, "u_max": 40.0}, "must be > limits.u_min"),
])
def test_infeasible_limits_are_input_errors(veh, rm, limits, fragment):
    d = _raw_settings()
    d["limits"].update(limits)
    with pytest.raises(InputError, match=fragment):
        lqr.design(veh, d, rm=rm)


def test_limits_follow_the_vehicle_spec(content, veh, ctrl):
    assert content["u_min"] == 0.0
    assert content["u_max"] == max(veh.engine.full_load_torque)
    w, T = content["u_max_curve"]
    assert w == list(veh.engine.full_load_speed) and T == list(veh.engine.full_load_torque)
    for we in (60.0, 104.7, 300.0, 450.0, 700.0):   # clamped below and above the table
        assert ctrl.upper_limit(we) == pytest.approx(np.interp(we, w, T), abs=1e-12)


def test_full_throttle_tip_in_gets_the_full_load_curve(veh, content):
    """A full-throttle tip-in (demand 145 N m at 2nd gear, 40 km/h): the LQR's command may use the whole
    full-load curve at the engine's speed (138-145 N m there), not the curve's minimum (109 N m at
    5500 rpm) that a constant limit would have to be; it never exceeds the curve."""
    scen = _tip_in(T_e={"t": [0.0, 1.0, 1.02, 5.0], "value": [5.0, 5.0, 145.0, 145.0]})
    res = simulate(veh, scen, controller=lqr.controller_from_gains(content))
    k = np.arange(res.u_command.size)
    lim = np.interp(np.interp(k * scen.dt, res.t, res["omega_e"]), *content["u_max_curve"])
    assert np.all(res.u_command <= lim + 1e-6)
    assert res.u_command.max() > 130.0 > min(veh.engine.full_load_torque) + 20.0


def test_malformed_gain_file_is_an_input_error(content):
    bad = copy.deepcopy(content)
    bad["gears"]["2"]["controller"]["A"] = [[1.0]]
    with pytest.raises(InputError, match="malformed"):
        lqr.controller_from_gains(bad)
    bad = copy.deepcopy(content)
    del bad["passthrough"]
    with pytest.raises(InputError, match="re-run"):
        lqr.controller_from_gains(bad)


def test_controller_is_a_linear_controller_for_the_compiled_loop(ctrl):
    assert isinstance(ctrl, LinearController)
    assert ctrl.ref_names == ("T_e_demand", "one")
    assert ctrl.A.shape == (7, 5, 5) and ctrl.B.shape == (7, 5, 4) and ctrl.E.shape == (7, 5)


# --------------------------------------------------------------------------
# determinism, the committed files, the C header
# --------------------------------------------------------------------------


def test_design_twice_gives_byte_identical_files(tmp_path, veh):
    st = lqr.load_settings()
    a = lqr.design(veh, st, rm=reduce(veh, cache=False))      # H_m identified afresh
    b = lqr.design(veh, st)
    pa = gains.write_gain_file(tmp_path / "a.json", a)
    pb = gains.write_gain_file(tmp_path / "b.json", b)
    assert pa.read_bytes() == pb.read_bytes()
    ha = lqr_header(json.loads(pa.read_text()))
    assert ha == lqr_header(json.loads(pb.read_text())) == lqr_header(json.loads(gains.dumps(a)))


def test_committed_gain_file_and_header_are_current(content):
    committed = json.loads((ROOT / "controllers" / "gains" / "lqr_default.json").read_text())
    assert committed["vehicle"] == content["vehicle"] and committed["settings"] == content["settings"]
    for g in GEARS:
        np.testing.assert_allclose(committed["gears"][g]["lqr"]["K"], content["gears"][g]["lqr"]["K"], rtol=1e-9)
        np.testing.assert_allclose(committed["gears"][g]["kalman"]["M"], content["gears"][g]["kalman"]["M"],
                                   rtol=1e-9, atol=1e-12)
        for key in "ABCDE":
            np.testing.assert_allclose(committed["gears"][g]["controller"][key],
                                       content["gears"][g]["controller"][key], rtol=1e-9, atol=1e-12)
    header = (ROOT / "controllers" / "gains" / "lqr_default.h").read_text()
    assert header == lqr_header(committed)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no C compiler")
def test_header_compiles_and_holds_the_gains(tmp_path, content):
    (tmp_path / "lqr_default.h").write_text(lqr_header(content))
    src = tmp_path / "main.c"
    src.write_text(
        '#include <stdio.h>\n#include "lqr_default.h"\n'
        "int main(void) {\n"
        "  for (int g = 0; g < LQR_DEFAULT_N_GEARS; g++)\n"
        '    printf("%d %.17g %.17g %.17g %.17g %.17g\\n", lqr_default_gears[g], lqr_default_lqr_K[g][0][0],\n'
        "           lqr_default_lqr_K[g][0][1], lqr_default_lqr_K[g][0][2], lqr_default_kf_M[g][3][1],\n"
        "           lqr_default_ctrl_D[lqr_default_gears[g] + 1][0][2]);\n"
        '  printf("%d %d %.17g\\n", LQR_DEFAULT_NC, LQR_DEFAULT_NV, LQR_DEFAULT_U_MAX);\n'
        "  return 0;\n}\n")
    exe = tmp_path / "main"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-Wno-unused-const-variable", "-o", str(exe), str(src)],
                   check=True, capture_output=True)
    lines = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split("\n")
    for line, g in zip(lines, GEARS):
        f = line.split()
        d = content["gears"][g]
        assert f[0] == g
        assert [float(x) for x in f[1:4]] == d["lqr"]["K"][0]          # exact: repr round-trips
        assert float(f[4]) == d["kalman"]["M"][3][1]
        assert float(f[5]) == d["controller"]["D"][0][2]
    f = lines[5].split()
    assert f[:2] == ["5", "4"] and float(f[2]) == content["u_max"]


def _to_toml(d: dict) -> str:
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    out = []
    for sec, body in d.items():
        out.append(f"[{sec}]")
        for k, v in body.items():
            out.append(f"{k} = {val(v)}")
        out.append("")
    return "\n".join(out)


def test_weights_that_damp_past_critical_still_design(veh, rm):
    """A stronger shuffle weight (twist_rate_max 0.1 in every gear) makes the 5th-gear design loop
    overdamped (all poles real): the design still writes, with no shuffle frequency for that gear."""
    d = _raw_settings()
    d["lqr"]["twist_rate_max"] = 0.1
    content = lqr.design(veh, d, rm=rm)
    json.loads(gains.dumps(content))                      # storable: finite numbers or null only
    sh = {g: content["gears"][g]["loop"]["shuffle_closed_loop"] for g in content["gears"]}
    assert sh["5"]["overdamped"] and sh["5"]["f_n_hz"] is None and sh["5"]["zeta"] == 1.0
    assert not sh["1"].get("overdamped") and 0.3 < sh["1"]["zeta"] < 1.0



def test_tip_out_reserve_damps_the_5th_gear_tip_out(veh, rm):
    """5th gear, 120 km/h, tip-out to the closed throttle (the default campaign's failing corner without the
    reserve): at the floor the law can only add torque and the shuffle keeps ringing; the reserve keeps the
    tracked demand above the floor and the residual shuffle is damped. The command stays at the floor or
    above, and returns to the demand as the reserve fades."""
    from drivesynth.verify.cases import modified_scenario

    scen = modified_scenario(load_scenario(scenario_path("tip_out_2nd")), 5, 120.0, {})
    out = {}
    for R in (0.0, 40.0):
        d = _raw_settings()
        d["limits"]["tip_out_reserve"] = R
        c = lqr.design(veh, d, rm=rm)
        res = simulate(veh, scen, controller=lqr.controller_from_gains(c))
        out[R] = (event_indices(res.t, res["a_vehicle"], 1.0), res)
    e0, e1 = out[0.0][0], out[40.0][0]
    u1 = out[40.0][1].u_command
    assert np.all(u1 >= -1e-9) and u1[-1] < 5.0          # back near the closed throttle at the end
    pp = lambda e: e["first_shuffle_pp"]
    assert pp(e1) < pp(e0), (pp(e1), pp(e0))
    z0, z1 = e0["damping_ratio"], e1["damping_ratio"]
    assert np.isnan(z1) or z1 > max(0.08, z0), (z0, z1)


# --------------------------------------------------------------------------
# per-gear weights and the 5th-gear backlash impact
# --------------------------------------------------------------------------


def _uniform(raw):
    """The settings with the 1st-gear maxima in every gear (the design before the per-gear weights)."""
    d = copy.deepcopy(raw)
    for key in ("twist_rate_max", "error_max", "integral_max", "torque_max"):
        v = d["lqr"][key]
        d["lqr"][key] = v[0] if isinstance(v, list) else v
    return d


@pytest.mark.parametrize("g", GEARS)
def test_each_gear_is_weighted_with_its_own_maxima(content, g):
    """Q and R of gear g are Bryson's weights of gear g's entries of the settings (a number: every gear)."""
    raw = _raw_settings()["lqr"]
    mx = {k: (raw[k][int(g) - 1] if isinstance(raw[k], list) else raw[k])
          for k in ("twist_rate_max", "error_max", "integral_max", "torque_max")}
    d = content["gears"][g]
    k, b = d["k"], d["b"]
    c_e = np.array([-k, -b, 0.0])
    Q = np.diag([0.0, 1.0 / mx["twist_rate_max"] ** 2, 1.0 / mx["integral_max"] ** 2])
    Q += np.outer(c_e, c_e) / mx["error_max"] ** 2
    np.testing.assert_allclose(np.array(d["lqr"]["Q"]), Q, rtol=1e-12)
    np.testing.assert_allclose(np.array(d["lqr"]["R"]), [[1.0 / mx["torque_max"] ** 2]], rtol=1e-12)


def test_a_gears_maximum_changes_only_that_gears_law(veh, rm):
    """Five equal values are the one value; changing the 5th entry changes gear 5's law and no other."""
    one = _uniform(_raw_settings())
    five = copy.deepcopy(one)
    five["lqr"]["error_max"] = [one["lqr"]["error_max"]] * 5
    a, b = (json.loads(gains.dumps(lqr.design(veh, d, rm=rm)))["gears"] for d in (one, five))
    assert a == b
    five["lqr"]["error_max"][4] = 15.0
    c = json.loads(gains.dumps(lqr.design(veh, five, rm=rm)))["gears"]
    assert all(c[g] == a[g] for g in ("1", "2", "3", "4")) and c["5"]["controller"] != a["5"]["controller"]


#: the worst case the search found in 5th gear at 80 km/h: a small gap, a soft shaft, a hot engine
CX_TIP_IN = {"body.M_v": 1379.13, "semi_axle.alpha_backlash": 0.016239, "semi_axle.k_l": 5012.18,
             "semi_axle.k_r": 4800.0, "semi_axle.b_sma": 78.0, "tire.k_lin": 42857.5}


def _tip_in_5th(veh, settings, rm, plant, t_engine):
    """A 5 -> 80 N m tip-in in 5th at 80 km/h on H_M with ``plant`` applied: (backlash figures, event
    indices at the step, command [N m])."""
    scen = modified_scenario(load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh), 5, 80.0,
                             {"inputs.t_engine": t_engine})
    v = scen.apply_to(veh).model_copy_with(plant, label="test", key_prefix="")
    P = build_params(v)
    res = simulate(v, scen, controller=lqr.controller_from_gains(json.loads(gains.dumps(
        lqr.design(veh, settings, rm=rm)))))
    assert res.ok
    return backlash_report(res, P, scen).figures(), event_indices(res.t, res["a_vehicle"], 1.0), res.u_command


def test_fifth_gear_crosses_the_gap_below_the_impact_limit(veh, rm):
    """The 5th-gear weights (controllers/settings/lqr.toml): at the search's worst tip-in the backlash
    impact stays 10 % below the 3 rad/s limit, where the 1st-gear weights in every gear clunk harder
    (their law pushes torque into the gap it reads as shaft twist)."""
    raw = _raw_settings()
    new, _, _ = _tip_in_5th(veh, raw, rm, CX_TIP_IN, 109.1)
    old, _, _ = _tip_in_5th(veh, _uniform(raw), rm, CX_TIP_IN, 109.1)
    assert new["bl_max_impact_speed"] <= 2.7 < old["bl_max_impact_speed"] - 0.3, (new, old)
    assert new["bl_crossings"] == old["bl_crossings"] == 1


def test_fifth_gear_does_not_overshoot_the_demand_after_a_large_gap(veh, rm):
    """After a large gap (half gap 0.032 rad) the filter's twist estimate runs ahead of the shaft and the
    law overshoots the 80 N m demand; with the 5th-gear weights it overshoots less than with the 1st-gear
    weights in every gear, and the first shuffle swing stays within the requirement's 0.6 of the step."""
    plant = {"semi_axle.alpha_backlash": 0.0323, "semi_axle.k_l": 6371.7, "semi_axle.k_r": 7075.7,
             "semi_axle.b_sma": 45.8, "tire.k_lin": 34988.3, "body.M_v": 1384.4}
    raw = _raw_settings()
    _, e_new, u_new = _tip_in_5th(veh, raw, rm, plant, 83.8)
    _, e_old, u_old = _tip_in_5th(veh, _uniform(raw), rm, plant, 83.8)
    pp = lambda e: e["first_shuffle_pp"] / abs(e["delta"])
    assert pp(e_new) < 0.6 and pp(e_new) < pp(e_old), (pp(e_new), pp(e_old))
    assert u_new.max() < u_old.max()
