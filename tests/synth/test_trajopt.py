"""Trajectory optimisation on H_m: shift without / with the clutch, launch.

Every check is made on a simulation of the plan (H_m replay, then H_M), with quantities computed here
from the simulator's traces and the vehicle spec, not read off the optimiser's own output:

* jerk: d a_vehicle/dt of the replay, raw (1 ms output) and as the verification measures it
  (10 Hz zero-phase low-pass, ``verify.indices.lowpass_zero_phase``).  Tolerance JERK_TOL = 5 %:
  the plan bounds the model's exact jerk, widened by the effect of the ECU's 10 ms hold of T_e and
  P_clutch, at every node and mid-interval; the replay's jerk can still peak between those points
  (e.g. where H_m's regularised rolling torque kinks at 0.05 rad/s in the launch) and the 10 Hz
  filter can overshoot on a bang-bang jerk (measured on the default designs: at most 0.6 % under
  the limit raw, 4-6 % under it filtered);
* torque bounds: the commanded T_e against T_e_min and the spec's full-load curve at the replayed
  engine speed; no stall: omega_e against 0.9 x idle (OMEGA_TOL = 0.5 rad/s for the ZOH);
* the discrete events (gear lever, clutch) from the event log, in order.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from drivesynth import cli
from drivesynth.base.errors import InputError, SpecError
from drivesynth.models.detailed import layout as L
from drivesynth.reduction import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle
from drivesynth.synth import gains, registry
from drivesynth.synth import trajopt as T
from drivesynth.verify.indices import lowpass_zero_phase

JERK_TOL = 0.05
OMEGA_TOL = 0.5


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def _design(veh, kind, changes=None):
    if kind == "launch":
        s = T.settings_with(T.load_launch_settings(), changes or {})
        opt = T.LaunchOptimizer(veh, s)
    else:
        s = T.settings_with(T.load_shift_settings(), changes or {})
        opt = T.ShiftOptimizer(veh, s)
    sol = opt.solve(warm=False)
    return opt, sol, T._content(opt, sol, "launch" if kind == "launch" else "shift")


@pytest.fixture(scope="module")
def shift(veh):
    return _design(veh, "shift")


@pytest.fixture(scope="module")
def shift_clutch(veh):
    return _design(veh, "shift", {"design.variant": "clutch"})


@pytest.fixture(scope="module")
def launch(veh):
    return _design(veh, "launch")


# ---------------------------------------------------------------------------
# independent measurements on a simulation result
# ---------------------------------------------------------------------------


def _window(data, res, after=0.3):
    plan = data["plan"]
    return (res.t >= plan["t_start"]) & (res.t <= plan["t_end"] + after)


def _jerks(res, m):
    a = res["a_vehicle"]
    fs = 1.0 / (res.t[1] - res.t[0])
    raw = np.gradient(a, res.t)
    filt = np.gradient(lowpass_zero_phase(a, fs, 10.0), res.t)
    return float(np.max(np.abs(raw[m]))), float(np.max(np.abs(filt[m])))


def _events(res, fsm):
    return [(e["time"], e["from"], e["to"]) for e in res.events_table() if e["fsm"] == fsm]


def _commanded(res, scen):
    te = res.u_command if res.u_command is not None else res["T_e"][:: scen.output_per_sample]
    we = res["omega_e"][:: scen.output_per_sample][: te.size]
    return te[: we.size], we


def _check_bounds(veh, data, res, scen):
    lim = data["settings"]["limits"]
    te, we = _commanded(res, scen)
    full = np.interp(we, veh.engine.full_load_speed, veh.engine.full_load_torque)
    assert np.all(te >= lim["T_e_min"] - 1e-9)
    assert np.all(te <= full + 1e-9)
    t0 = data["plan"]["t_start"]
    assert res["omega_e"][res.t >= t0].min() >= lim["omega_e_min_factor"] * veh.engine.idle_speed - OMEGA_TOL


def _check_jerk(data, res):
    jmax = data["settings"]["limits"]["jerk_max"]
    raw, filt = _jerks(res, _window(data, res))
    assert raw <= (1 + JERK_TOL) * jmax, raw
    assert filt <= (1 + JERK_TOL) * jmax, filt
    return raw, filt


# ---------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------


def _one_line(e):
    msg = str(e.value)
    assert "\n" not in msg and "fix:" in msg
    return msg


def test_default_settings_load():
    s = T.load_shift_settings()
    assert s.design.variant == "no_clutch" and s.condition.from_gear == 2 and s.condition.to_gear == 3
    lt = T.load_launch_settings()
    assert lt.condition.gear == 1


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["limits"].update(jerk_maxx=3.0), "jerk_maxx"),                 # unknown key
    (lambda d: d["limits"].update(jerk_max=-1.0), "limits.jerk_max"),          # must be > 0
    (lambda d: d["limits"].update(jerk_max="10"), "limits.jerk_max"),          # not a number
    (lambda d: d["condition"].update(to_gear=2), "condition.to_gear"),         # same gear
    (lambda d: d["condition"].update(t_before=0.305), "condition.t_before"),   # not a multiple of dt
    (lambda d: d["design"].update(variant="double"), "design.variant"),
    (lambda d: d["grid"].update(intervals=2), "grid.intervals"),
    (lambda d: d["limits"].update(phase_min_s=5.0), "limits.phase_max_s"),
    (lambda d: d.pop("tracking"), "tracking"),
])
def test_settings_errors_are_one_line(edit, key):
    data = T.load_shift_settings().model_dump(mode="json")
    edit(data)
    with pytest.raises(SpecError) as e:
        T.ShiftSettings.from_dict(data, source="x.toml")
    msg = _one_line(e)
    assert msg.startswith("x.toml: ") and key in msg


def test_settings_file_errors(tmp_path):
    with pytest.raises(SpecError) as e:
        T.load_launch_settings(tmp_path / "missing.toml")
    _one_line(e)
    bad = tmp_path / "bad.toml"
    bad.write_text("[design]\nname = 'x'\ndt = 0.01\n[limits\n")
    with pytest.raises(SpecError) as e:
        T.load_launch_settings(bad)
    assert "line 4" in _one_line(e)


# ---------------------------------------------------------------------------
# shift without the clutch
# ---------------------------------------------------------------------------


def test_shift_plan_structure(veh, shift):
    _, sol, data = shift
    assert all(s["success"] for s in sol.stats)
    ph = data["plan"]["phases"]
    assert [p["name"] for p in ph] == ["torque_down", "synchronise", "torque_up"]
    dt = data["dt"]
    for p in ph:     # the commanded events (neutral, engagement) fall on ECU samples
        assert abs(p["t_next"] / dt - round(p["t_next"] / dt)) < 1e-6
        assert p["t1"] <= p["t_next"] + 1e-9 and p["t_next"] - p["t1"] < dt
    # the lever schedule: 2nd, neutral at the end of the torque-down, 3rd at the end of the sync
    lever = data["schedule"]["gear"]
    assert lever["value"] == [2, 0, 3]
    assert lever["t"][1:] == pytest.approx([ph[0]["t_next"], ph[1]["t_next"]])


def test_shift_replay_on_Hm_satisfies_the_constraints(veh, shift):
    _, _, data = shift
    scen = T.scenario_from_gains(data)
    res = simulate(veh, scen, model="Hm")
    assert res.ok and not res.chatter
    ph = data["plan"]["phases"]
    gear = _events(res, "gearbox")
    assert [(g[1], g[2]) for g in gear] == [("2nd", "Neutral"), ("Neutral", "3rd")]
    assert gear[0][0] == pytest.approx(ph[0]["t_next"]) and gear[1][0] == pytest.approx(ph[1]["t_next"])
    assert _events(res, "clutch") == []                      # the clutch stays Close throughout
    _check_bounds(veh, data, res, scen)
    _check_jerk(data, res)
    # the transmitted torque is zero when neutral is engaged (against the torque carried before)
    k_n = np.searchsorted(res.t, ph[0]["t_next"]) - 1
    t_sma0 = abs(res["T_sma"][np.searchsorted(res.t, data["plan"]["t_start"])])
    assert abs(res["T_sma"][k_n]) < 0.02 * t_sma0
    # the engine is synchronised when 3rd is engaged: omega_e = r_3 omega_v just before
    k_e = np.searchsorted(res.t, ph[1]["t_next"]) - 1
    r3 = veh.gear_ratio(3) * veh.gearbox.tau_diff
    assert abs(res["omega_e"][k_e] - r3 * res["omega_vehicle"][k_e]) < 0.3
    # no shuffle left: after the plan the acceleration is smooth and T_e is the demand
    m_after = res.t > data["plan"]["t_end"] + 0.2
    a = res["a_vehicle"][m_after]
    assert np.ptp(a - np.polyval(np.polyfit(res.t[m_after], a, 1), res.t[m_after])) < 0.02
    assert res["T_e"][-1] == pytest.approx(data["settings"]["condition"]["T_e_after"])


def test_shift_replay_follows_the_plan_on_Hm(veh, shift):
    """The H_m replay and the plan's node trajectory agree (the plan is H_m's own motion)."""
    _, _, data = shift
    res = simulate(veh, T.scenario_from_gains(data), controller=T.controller_from_gains(data), model="Hm")
    nd = data["plan"]["nodes"]
    tn = np.asarray(nd["t"])
    we = np.interp(tn, res.t, res["omega_e"])
    wv = np.interp(tn, res.t, res["omega_vehicle"])
    assert np.max(np.abs(we - np.asarray(nd["omega_e"]))) < 0.5
    assert np.max(np.abs(wv - np.asarray(nd["omega_v"]))) < 0.02


def test_shift_runs_on_HM(veh, shift):
    _, _, data = shift
    scen = T.scenario_from_gains(data)
    ctrl = registry.load_controller(data, veh)
    res = simulate(veh, scen, controller=ctrl)               # H_M
    ol = simulate(veh, scen)                                 # H_M, feedforward alone
    for r in (res, ol):
        assert r.ok
        assert [(g[1], g[2]) for g in _events(r, "gearbox")] == [("2nd", "Neutral"), ("Neutral", "3rd")]
    _check_bounds(veh, data, res, scen)
    # H_M's friction differs from H_m's line: the engine-speed feedback in neutral shrinks the
    # mismatch the synchroniser has to absorb at engagement
    k_e = np.searchsorted(res.t, data["plan"]["phases"][1]["t_next"]) - 1
    r3 = veh.gear_ratio(3) * veh.gearbox.tau_diff
    mis = lambda r: abs(r["omega_e"][k_e] - r3 * r["omega_vehicle"][k_e])
    assert mis(res) < 0.5 * mis(ol)
    rep = T.replay_check(veh, data, model="HM", res=res)
    assert rep["backlash_crossings"] >= 1                   # H_M has the semi-axle backlash H_m has not
    assert rep["shift_time_s"] == pytest.approx(data["plan"]["phases"][1]["t_next"] - data["plan"]["t_start"])


# ---------------------------------------------------------------------------
# shift with the clutch, launch
# ---------------------------------------------------------------------------


def test_clutch_shift_replay_on_Hm_and_HM(veh, shift_clutch):
    _, sol, data = shift_clutch
    ph = data["plan"]["phases"]
    assert [p["name"] for p in ph] == ["torque_down", "neutral", "couple", "torque_up"]
    scen = T.scenario_from_gains(data)
    res = simulate(veh, scen, model="Hm")
    assert res.ok
    cl = _events(res, "clutch")
    assert [(c[1], c[2]) for c in cl] == [("Close", "Open"), ("Open", "Slip"), ("Slip", "Close")]
    assert cl[0][0] == pytest.approx(ph[0]["t_next"]) and cl[1][0] == pytest.approx(ph[1]["t_next"])
    assert cl[2][0] == pytest.approx(ph[2]["t1"], abs=0.01)            # lock-up where the plan puts it
    assert [(g[1], g[2]) for g in _events(res, "gearbox")] == [("2nd", "Neutral"), ("Neutral", "3rd")]
    _check_bounds(veh, data, res, scen)
    _check_jerk(data, res)
    assert res["clutch"][-1] == L.CLUTCH_CLOSE
    hm_ = simulate(veh, scen, controller=T.controller_from_gains(data))       # H_M
    assert hm_.ok and hm_["clutch"][-1] == L.CLUTCH_CLOSE
    assert [(c[1], c[2]) for c in _events(hm_, "clutch")][-1] == ("Slip", "Close")


def _design_vehicle(veh, data):
    """The car the plan was designed on ([design] M_v: the spec vehicle at another mass)."""
    return T.design_vehicle(veh, T.settings_with(T.load_launch_settings(), {"design.M_v": data["settings"]["design"]
                                                                                .get("M_v")}))


def test_launch_replay_on_Hm_and_HM(veh, launch):
    _, sol, data = launch
    assert data["settings"]["design"]["M_v"] == 1450.0           # designed laden (launch.toml)
    veh = _design_vehicle(veh, data)                               # replayed at its design point
    scen = T.scenario_from_gains(data)
    res = simulate(veh, scen, model="Hm")
    assert res.ok
    cl = _events(res, "clutch")
    assert [(c[1], c[2]) for c in cl] == [("Open", "Slip"), ("Slip", "Close")]
    t0 = data["plan"]["t_start"]
    assert cl[0][0] == pytest.approx(t0)
    assert cl[1][0] == pytest.approx(data["plan"]["phases"][0]["t1"], abs=0.01)
    _check_bounds(veh, data, res, scen)
    _check_jerk(data, res)
    assert res["clutch"][-1] == L.CLUTCH_CLOSE and res["omega_vehicle"][-1] > 1.0
    w_min = data["limits"]["omega_e_min"]
    dip = lambda r: w_min - r["omega_e"][r.t >= t0].min()  # noqa: E731

    def on_HM(**tracking):
        d = json.loads(json.dumps(data))
        d["tracking"].update(tracking)
        r = simulate(veh, scen, controller=T.controller_from_gains(d))
        assert r.ok and r["clutch"][-1] == L.CLUTCH_CLOSE
        return r

    # no stall on H_M either, within the ZOH tolerance of the H_m replay: without the clutch adaptation, the
    # integral on the engine-speed error in Slip takes up H_M's other friction and clutch (without it too:
    # 0.65 rad/s under the bound)
    assert data["tracking"]["clutch_adapt_tau"] > 0
    hm_i = on_HM(clutch_adapt_tau=0.0)
    assert dip(hm_i) < OMEGA_TOL
    assert dip(on_HM(clutch_adapt_tau=0.0, K_speed_slip_i=0.0)) > dip(hm_i) + 0.3
    # the shipped law adapts the pressure to the clutch's friction: it follows H_M's slip-speed-dependent
    # mu_d (the estimate runs 0.97-1.05 at the design point), which costs 0.6 rad/s there and holds the
    # corners of the tolerance box (tests/verify/test_manoeuvre.py)
    assert dip(on_HM()) < 1.0


# ---------------------------------------------------------------------------
# warm re-solve, infeasible requests
# ---------------------------------------------------------------------------


def test_warm_resolve_takes_fewer_iterations_and_is_feasible(veh, shift):
    opt, sol, _ = shift
    base = sol
    new = T.settings_with(opt.settings, {"condition.speed_kmh": 36.0}).condition
    cold = opt.solve(new, warm=False)
    opt.last = base
    w = opt.solve(new, warm=True)
    assert cold.stats[0]["success"] and w.stats[0]["success"]
    # iterations, not wall time: timing is benchmarks/bench_synthesis.py's (trajopt_warm_s vs trajopt_cold_s)
    assert w.stats[0]["iterations"] < cold.stats[0]["iterations"]
    assert sum(w.T) == pytest.approx(sum(cold.T), rel=1e-4)            # the same optimum
    # the new trajectory is the new condition's, and it replays within the constraints on H_m
    data = T._content(opt, w, "shift")
    data["schedule"]["initial"]["speed_kmh"] = 36.0
    assert data["condition"]["x0"]["omega_v"] * veh.tire.R_eff * 3.6 == pytest.approx(36.0, rel=0.02)
    scen = T.scenario_from_gains(data)
    res = simulate(veh, scen, model="Hm")
    assert [(g[1], g[2]) for g in _events(res, "gearbox")] == [("2nd", "Neutral"), ("Neutral", "3rd")]
    _check_bounds(veh, data, res, scen)
    _check_jerk(data, res)


def test_infeasible_jerk_limit_is_a_one_line_input_error(veh):
    s = T.settings_with(T.load_shift_settings(), {"limits.jerk_max": 0.01})
    with pytest.raises(InputError) as e:
        T.design_shift(veh, s)
    assert "limits.jerk_max" in _one_line(e) and "total_max_s" in str(e.value)
    s = T.settings_with(T.load_launch_settings(), {"limits.jerk_max": 0.01})
    with pytest.raises(InputError) as e:
        T.design_launch(veh, s)
    assert "limits.jerk_max" in _one_line(e)


def test_infeasible_nlp_is_a_one_line_input_error(veh):
    """Past the quick necessary conditions, the NLP itself is infeasible: still one line."""
    s = T.settings_with(T.load_shift_settings(), {"limits.jerk_max": 1.5, "limits.total_max_s": 1.5})
    with pytest.raises(InputError) as e:
        T.design_shift(veh, s)
    assert _one_line(e).startswith("limits: the shift cannot be planned")


def test_bad_condition_is_a_one_line_input_error(veh):
    s = T.settings_with(T.load_shift_settings(), {"condition.speed_kmh": 5.0})
    with pytest.raises(InputError) as e:
        T.design_shift(veh, s)
    assert "condition.speed_kmh" in _one_line(e)


# ---------------------------------------------------------------------------
# gain file, controller, scenario, CLI
# ---------------------------------------------------------------------------


def test_gain_file_roundtrip_and_determinism(veh, shift, tmp_path):
    _, _, data = shift
    p = gains.write_gain_file(tmp_path / "s.json", data)
    back = gains.read_gain_file(p)
    assert back["kind"] == "shift" and back["vehicle"]["spec_hash"] == veh.spec_hash
    ctrl = registry.load_controller(p, veh)
    assert isinstance(ctrl, T.TrajectoryController) and ctrl.dt == data["dt"]
    other = veh.model_copy_with({"body.M_v": 1300.0})
    with pytest.raises(InputError, match="designed for vehicle"):
        registry.load_controller(p, other)
    again = T.design_shift(veh, T.load_shift_settings())
    assert gains.dumps(again) == p.read_text()                  # byte-identical for the same inputs


def test_feedforward_controller_equals_the_scenario_table(veh, launch):
    """The controller with zero gains plays exactly the scenario's T_e column (the same ZOH samples)."""
    _, _, data = launch
    scen = T.scenario_from_gains(data)
    res = simulate(veh, scen, controller=T.FeedforwardOnly(data), model="Hm")
    np.testing.assert_allclose(res.u_command, scen.sample_inputs()["T_e"], rtol=0, atol=1e-9)


def test_design_script_writes_gain_file_and_scenario(tmp_path, capsys):
    out, sc = tmp_path / "l.json", tmp_path / "trajopt_launch.toml"
    assert cli.main(["design", "launch", "--out", str(out), "--scenario", str(sc)]) == 0
    data = gains.read_gain_file(out)
    scen = load_scenario(sc)
    assert scen.name == "trajopt_launch"
    np.testing.assert_allclose(scen.sample_inputs()["P_clutch"],
                               T.scenario_from_gains(data).sample_inputs()["P_clutch"])
    bad = tmp_path / "bad.toml"
    bad.write_text("[design]\nname = 1\n")
    out2 = tmp_path / "x.json"
    assert cli.main(["design", "launch", "--settings", str(bad), "--out", str(out2)]) == 2
    assert not out2.exists()
    assert "design.name" in capsys.readouterr().err


def test_benchmark_times_keys(veh):
    b = T.benchmark_times(veh, repeats=1)
    assert b["all_succeeded"]
    assert 0 < b["trajopt_warm_s"] and 0 < b["trajopt_cold_s"]
    assert math.isfinite(b["trajopt_build_s"])
    json.dumps(b)


@pytest.mark.parametrize("gain, scen", [("shift_default", "trajopt_shift_2_3"), ("launch_default", "trajopt_launch")])
def test_committed_replay_scenarios_match_their_gain_files(gain, scen):
    """specs/scenarios/trajopt_*.toml are the replay scenarios of controllers/gains/*.json (regenerate both
    with controllers/design_<kind>.py --scenario ... when the design changes)."""
    from drivesynth.spec import scenario_path
    from drivesynth.spec.project import defaults_root

    data = gains.read_gain_file(defaults_root() / "controllers" / "gains" / f"{gain}.json")
    a = T.scenario_from_gains(data)
    b = load_scenario(scenario_path(scen))
    assert a.duration == b.duration and a.initial == b.initial
    sa, sb = a.sample_inputs(), b.sample_inputs()
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k])


def test_slip_integral_holds_while_the_command_saturates(launch):
    """The Slip-phase integral of the engine-speed error grows by error x dt per sample while the command is
    the law's own, and not at all while it is clipped (anti-windup), whatever the actuator does after."""
    _, _, data = launch
    ctrl = T.controller_from_gains(data)
    ph = next(p for p in data["plan"]["phases"] if p["mode"] == "slip")
    t = 0.5 * (ph["t0"] + ph["t1"])
    w_ref = float(np.interp(t, ctrl.tn, ctrl.we))
    ctrl.reset()
    u = ctrl.output(t, [w_ref - 0.5, 1.0], [0.0])          # a small error: inside the limits
    assert ctrl.u_min < u < float(np.interp(w_ref, ctrl.fl_w, ctrl.fl_T))
    ctrl.update(u - 3.0)                                    # the actuator may apply something else
    assert ctrl._i_err == pytest.approx(0.5 * ctrl.dt)
    u = ctrl.output(t, [w_ref - 500.0, 1.0], [0.0])        # a huge error: clipped at the full-load curve
    ctrl.update(u)
    assert ctrl._i_err == pytest.approx(0.5 * ctrl.dt)      # held


def test_hill_start_is_planned_and_its_initial_guess_stays_finite(veh):
    """A launch on an uphill slope rolls back before the clutch bites and slips for long: the initial-guess
    rollout used one RK4 step per interval there (60 ms on the 9 Hz plate mode) and filled the guess with NaN,
    which IPOPT reported as limits that cannot be met. Now 6 % is planned and locks up on H_m; 8 % gets a
    finite guess (IPOPT still finds no plan within the limits there: a one-line error, not a NaN)."""
    s6 = T.settings_with(T.load_launch_settings(), {"condition.slope": 6.0, "condition.T_e_after": 70.0})
    opt = T.LaunchOptimizer(veh, s6)
    sol = opt.solve(warm=False)
    assert sol.stats[0]["success"]
    data = json.loads(gains.dumps(T._content(opt, sol, "launch")))
    assert data["condition"]["T_slope_N_m"] > 0
    res = simulate(_design_vehicle(veh, data), T.scenario_from_gains(data), model="Hm")
    assert res.ok and res["clutch"][-1] == L.CLUTCH_CLOSE and res["omega_vehicle"][-1] > 1.0
    s8 = T.settings_with(T.load_launch_settings(), {"condition.slope": 8.0, "condition.T_e_after": 80.0})
    opt8 = T.LaunchOptimizer(veh, s8)
    x0, t_slope = opt8.initial_state(opt8.settings.condition)      # the settings in this car's SI numbers
    _, X, _ = opt8.guess(opt8.settings.condition, x0, t_slope)
    assert all(np.all(np.isfinite(x)) for x in X)
