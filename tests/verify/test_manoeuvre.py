"""Shifts and launches on H_M: the manoeuvre indices, plan scenarios in campaigns, and their requirements.

The shift / launch plans (drivesynth design shift | launch) are verified like the anti-shuffle laws:
their gain file is both a controller and, with ``plan =``, a scenario (the plan's own schedule).
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from verify_helpers import write

from drivesynth.base.errors import SpecError
from drivesynth.cli import main
from drivesynth.models.detailed import layout as L
from drivesynth.sim.simulate import simulate
from drivesynth.spec import (
    campaign_path,
    default_vehicle_path,
    load_campaign,
    load_scenario,
    load_vehicle,
    scenario_path,
)
from drivesynth.spec.project import defaults_root
from drivesynth.synth import gains
from drivesynth.synth import trajopt as T
from drivesynth.verify.cases import expand
from drivesynth.verify.indices import prepare_trace
from drivesynth.verify.manoeuvre import MANOEUVRE_KEYS, is_manoeuvre, manoeuvre_indices, manoeuvre_start

GAINS = defaults_root() / "controllers" / "gains"
IDLE = 73.41
FLOOR = 62.4          # engine_speed_floor in specs/requirements/default.toml


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def _plan(name):
    return gains.read_gain_file(GAINS / f"{name}.json")


def _run(veh, data, controller=True, **vp):
    v = veh.model_copy_with(vp, label="test", key_prefix="") if vp else veh
    scen = T.scenario_from_gains(data)
    res = simulate(v, scen, controller=T.controller_from_gains(data) if controller else None)
    return res, scen, manoeuvre_indices(res, scen, data["plan"]["t_start"], idle=v.engine.idle_speed)


# --------------------------------------------------------------------------
# the indices
# --------------------------------------------------------------------------


def test_shift_plan_indices_follow_the_event_log(veh):
    data = _plan("shift_default")
    res, scen, m = _run(veh, data)
    gear_t = [e["time"] for e in res.events_table() if e["fsm"] == "gearbox"]
    sched = data["schedule"]["gear"]
    # the gear lever moves at the plan's sample instants; the manoeuvre ends with the last engagement
    assert gear_t == pytest.approx(sched["t"][1:], abs=1e-9)
    assert m["man_t0"] == data["plan"]["t_start"]
    assert m["man_t1"] == pytest.approx(gear_t[-1], abs=1e-12)
    assert m["manoeuvre_time"] == pytest.approx(gear_t[-1] - data["plan"]["t_start"], abs=1e-12)
    assert m["lockup"] == 1.0
    # no clutch in this shift: nothing slips, nothing is dissipated by the clutch
    assert not np.any(res["clutch"] == L.CLUTCH_SLIP)
    assert m["clutch_energy"] == 0.0
    # the engine stays far from a stall in 2nd / 3rd at 30 km/h; the stall requirement judges it against idle
    assert m["omega_e_min"] > 1.5 * IDLE
    assert m["omega_e_min_idle"] == pytest.approx(m["omega_e_min"] / veh.engine.idle_speed, rel=1e-12)
    # with the inputs and the low-passed trace the case row shares: the same values to the last bit
    shared = manoeuvre_indices(res, scen, data["plan"]["t_start"], idle=veh.engine.idle_speed,
                               inputs=scen.sample_inputs(), prepared=prepare_trace(res.t, res["a_vehicle"]))
    assert all(shared[k] == m[k] or (math.isnan(shared[k]) and math.isnan(m[k])) for k in MANOEUVRE_KEYS)


def test_feedback_makes_the_shift_plan_hold_on_H_M(veh):
    """Without its tracking law (the feedforward alone) the plan syncs the engine speed open loop, and on
    H_M the engagement shunts and clonks; the tracking law keeps both within the requirements."""
    data = _plan("shift_default")
    _, _, closed = _run(veh, data, **{"body.M_v": 1450.0})
    _, _, open_ = _run(veh, data, controller=False, **{"body.M_v": 1450.0})
    assert closed["manoeuvre_peak_jerk"] <= 30.0 and closed["manoeuvre_impact_speed"] <= 3.0
    assert open_["manoeuvre_peak_jerk"] > 1.5 * closed["manoeuvre_peak_jerk"]


def test_launch_clutch_energy_is_about_the_kinetic_energy_given_to_the_car(veh):
    """A clutch engaging against a roughly constant engine speed dissipates about what it gives the vehicle
    (the classic half-and-half of a slipping start); eq. 28's P_th integrated by the simulator."""
    data = _plan("launch_default")
    res, scen, m = _run(veh, data)
    assert m["lockup"] == 1.0 and 0.5 <= m["manoeuvre_time"] <= 1.0
    i1 = np.searchsorted(res.t, m["man_t1"])
    e_kin = 0.5 * veh.body.M_v * res["v_vehicle"][i1] ** 2
    assert 0.5 * e_kin < m["clutch_energy"] < 2.0 * e_kin
    # the launch starts when the pressure leaves zero, which the plan's t_start is
    assert manoeuvre_start(scen) == pytest.approx(data["plan"]["t_start"], abs=scen.dt + 1e-12)


def test_a_clutch_that_never_locks_fails_lockup(veh, tmp_path):
    """15 % of the launch pressure: the clutch slips to the end of the run; lockup 0, time NaN."""
    data = _plan("launch_default")
    d = T.scenario_dict(data)
    d["inputs"]["P_clutch"]["value"] = [0.15 * v for v in d["inputs"]["P_clutch"]["value"]]
    from drivesynth.spec.scenario import Scenario

    scen = Scenario.from_dict(d, source="weak clutch")
    res = simulate(veh, scen)
    m = manoeuvre_indices(res, scen)
    assert res["clutch"][-1] != L.CLUTCH_CLOSE
    assert m["lockup"] == 0.0
    assert math.isnan(m["manoeuvre_time"]) and math.isnan(m["post_shift_pp"])
    assert m["clutch_energy"] > 0.0


def test_pedal_steps_are_not_manoeuvres(veh):
    scen = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh)  # inputs relative to the vehicle: its SI numbers
    assert not is_manoeuvre(scen)
    res = simulate(veh, scen)
    m = manoeuvre_indices(res, scen)
    assert set(m) == set(MANOEUVRE_KEYS) and all(math.isnan(v) for v in m.values())
    # a driver's 1 -> 2 shift (specs/scenarios/shift_1_2.toml) starts when the driver lifts: T_e ramps down
    # from 1.0 s, the first 10 ms sample off its value is 1.01 s (the clutch opens from 1.0 s too, the lever
    # moves at 1.15 s)
    sh = load_scenario(scenario_path("shift_1_2")).for_vehicle(veh)
    assert is_manoeuvre(sh) and manoeuvre_start(sh) == pytest.approx(1.01, abs=1e-12)


def test_a_clutch_estimate_without_its_temperature_reference_is_refused():
    data = _plan("launch_default")
    assert data["tracking"]["clutch_adapt_tau"] > 0
    bad = json.loads(json.dumps(data))
    bad["tracking"]["ref_names"] = ["T_e_demand"]
    from drivesynth.base.errors import InputError

    with pytest.raises(InputError, match="clutch_adapt_tau > 0 needs .* t_engine .*fix: re-run drivesynth design"):
        T.controller_from_gains(bad)


def test_a_launch_planned_at_the_kerb_mass_stalls_toward_the_floor_when_laden(veh):
    """Why controllers/settings/launch.toml designs at 1450 kg: the plan designed at the spec's 1191 kg
    locks up later and lower in a laden car, under the engine_speed_floor requirement; the laden design
    keeps the floor from the light to the laden car."""
    st = T.load_launch_settings()
    assert st.design.M_v == 1450.0
    kerb = json.loads(gains.dumps(T.design_launch(veh, T.settings_with(st, {"design.M_v": None}))))
    assert kerb["vehicle"]["spec_hash"] == veh.spec_hash
    _, _, m_kerb = _run(veh, kerb, **{"body.M_v": 1450.0})
    assert m_kerb["omega_e_min"] < FLOOR
    laden = _plan("launch_default")
    for M in (1100.0, 1450.0):
        _, _, m = _run(veh, laden, **{"body.M_v": M})
        assert m["omega_e_min"] > FLOOR + 1.0, M
        assert m["lockup"] == 1.0 and m["manoeuvre_time"] <= 1.0


# --------------------------------------------------------------------------
# plan scenarios in campaigns
# --------------------------------------------------------------------------

PLAN = """\
[campaign]
name = "plans"
description = "a shift plan against its feedforward"
seed = 3

[controllers]
open_loop = "open_loop"
shift = "SHIFT"
damper = { kind = "damper", gain = 4.0 }

[scenarios.plan_shift]
plan = "SHIFT"
class = "upshift"

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "plan"
controllers = ["open_loop", "shift"]
scenarios = ["plan_shift"]

[sweep.grid]
"inputs.t_engine" = [20.0, 90.0]      # degC: a cold engine's friction undoes an open-loop speed sync
"""


def _plan_campaign(tmp_path, text=PLAN, gain=None):
    g = tmp_path / "shift.json"
    if gain is None:
        shutil.copy(GAINS / "shift_default.json", g)
    else:
        g.write_text(gains.dumps(gain))
    return write(tmp_path, text.replace("SHIFT", str(g)), "plans.toml")


def test_a_malformed_plan_file_is_one_line_and_the_same_file_spelled_twice_is_one_plan(tmp_path, capsys):
    data = _plan("shift_default")
    del data["schedule"]
    p = _plan_campaign(tmp_path, gain=data)
    with pytest.raises(SpecError, match=r"shift\.json: schedule is missing \(controllers\.shift of .*plans\.toml\); "
                                        r"fix: re-run the design \(drivesynth design shift\)"):
        load_campaign(p)
    # the controller names the file as given, the plan scenario through another spelling of the same path
    (tmp_path / "sub").mkdir()
    text = PLAN.replace('plan = "SHIFT"', 'plan = "SUB/../shift.json"').replace("SUB", str(tmp_path / "sub"))
    camp = load_campaign(_plan_campaign(tmp_path, text.replace("SHIFT", str(tmp_path / "shift.json"))))
    assert sorted(c.controller for c in expand(camp)) == ["open_loop", "open_loop", "shift", "shift"]


def test_plan_scenario_is_the_gain_files_schedule(tmp_path):
    camp = load_campaign(_plan_campaign(tmp_path))
    scen = camp.scenario_specs["plan_shift"]
    ref = T.scenario_from_gains(_plan("shift_default"))
    assert scen.duration == ref.duration and scen.initial == ref.initial
    for k, v in ref.sample_inputs().items():
        np.testing.assert_array_equal(scen.sample_inputs()[k], v)
    assert camp.plans["plan_shift"]["kind"] == "shift"
    assert sorted(c.controller for c in expand(camp)) == ["open_loop", "open_loop", "shift", "shift"]


BAD_PLANS = [
    ('controllers = ["open_loop", "shift"]\nscenarios = ["plan_shift"]',
     'controllers = ["open_loop", "shift"]\nscenarios = ["plan_shift", "tip_in"]',
     "sweep[0].controllers[1]: is the shift plan shift.json, which plays its own schedule and cannot run "
     "scenario tip_in"),
    ('scenarios = ["plan_shift"]\n', 'scenarios = ["plan_shift"]\nspeeds_kmh = [40.0]\n',
     "sweep[0].speeds_kmh: moves scenario plan_shift off its plan's condition"),
    ('plan = "SHIFT"', 'plan = "SHIFT"\nfile = "tip_in_2nd"', "scenarios.plan_shift.plan: needs exactly one of file, "
     "spec and plan"),
    ('plan = "SHIFT"', f'plan = "{GAINS / "lqr_default.json"}"', "scenarios.plan_shift.plan: is a lqr gain file, "
     "not a plan"),
    ('plan = "SHIFT"', 'plan = "nope.json"', "scenarios.plan_shift.plan: gain file not found"),
]


@pytest.mark.parametrize("old,new,needle", BAD_PLANS, ids=["other-scenario", "speeds", "file-and-plan", "not-a-plan",
                                                         "missing"])
def test_plan_campaign_errors(tmp_path, capsys, old, new, needle):
    text = PLAN.replace(old, new, 1)
    assert text != PLAN
    p = _plan_campaign(tmp_path, text)
    with pytest.raises(SpecError) as exc:
        load_campaign(p)
    msg = str(exc.value)
    assert "\n" not in msg and needle in msg and "fix:" in msg, msg
    rc = main(["verify", str(p), "--out", str(tmp_path / "rep"), "--workers", "1"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and needle in err
    assert not (tmp_path / "rep").exists()


def test_a_shift_law_without_feedback_fails_the_shift_requirements(tmp_path, capsys):
    """The shipped plan passes; the same plan with its tracking gains zeroed (feedforward only) fails the
    shunt / clonk requirements of a controlled shift, and verify exits 1."""
    (tmp_path / "good").mkdir()
    good = _plan_campaign(tmp_path / "good")
    assert main(["verify", str(good), "--out", str(tmp_path / "rg"), "--workers", "1", "--json", "--no-report"]) == 0
    ok = json.loads(capsys.readouterr().out)
    judged = {r["id"]: r for r in ok["requirements"]}
    for rid in ("lockup", "manoeuvre_time", "engine_speed_floor", "manoeuvre_jerk", "manoeuvre_clonk"):
        assert judged[rid]["verdict"] == "pass" and judged[rid]["n_cases"] >= 2, rid
    bad = _plan("shift_default")
    bad["tracking"] = dict(bad["tracking"], K_twist=0.0, K_speed_neutral=0.0)
    (tmp_path / "bad").mkdir()
    p = _plan_campaign(tmp_path / "bad", gain=bad)
    assert main(["verify", str(p), "--out", str(tmp_path / "rb"), "--workers", "1", "--json", "--no-report"]) == 1
    s = json.loads(capsys.readouterr().out)
    failed = {r["id"] for r in s["requirements"] if r["verdict"] == "fail"}
    assert failed & {"manoeuvre_jerk", "manoeuvre_clonk"}, failed
    # the failures are the shift law's (the open loop is not judged on them)
    assert {r for r in failed if s["by_controller"]["shift"][r]["verdict"] == "fail"} == failed


def test_default_campaign_verifies_the_shift_and_launch_plans():
    camp = load_campaign(campaign_path(None))
    cases = expand(camp)
    by = {(c.controller, c.scenario) for c in cases}
    assert ("shift", "plan_shift") in by and ("open_loop", "plan_shift") in by
    assert ("launch", "plan_launch") in by and ("open_loop", "plan_launch") in by
    # each plan runs on its own gain file's scenario only
    assert {s for c, s in by if c == "shift"} == {"plan_shift"}
    assert {s for c, s in by if c == "launch"} == {"plan_launch"}
    assert camp.plans["plan_launch"]["path"] == str(Path(camp.gains["launch"]["_path"]).resolve())
    # a plan for every upshift and one downshift, each against its own feedforward
    pairs = {(camp.gains[c]["settings"]["condition"]["from_gear"], camp.gains[c]["settings"]["condition"]["to_gear"])
             for c in camp.gains if camp.gains[c].get("kind") == "shift"}
    assert {(1, 2), (2, 3), (3, 4), (4, 5), (3, 2)} <= pairs
    for name, plan in camp.plans.items():
        ctrl = next(c for c in camp.gains if str(Path(camp.gains[c]["_path"]).resolve()) == plan["path"])
        assert {("open_loop", name), (ctrl, name)} <= by


@pytest.mark.parametrize("gain", ["launch_default", "launch_slope_6"])
def test_clutch_adaptation_holds_the_launch_at_the_laden_grabby_clutch_corner(veh, gain):
    """A 1450 kg car with 10 % more clutch friction than planned and a cold engine: the plan's pressure alone
    pulls the engine under the floor; the clutch-friction estimate (with the engine's friction map at the
    measured temperature) eases the clutch and keeps it above."""
    from drivesynth.spec.scenario import Scenario

    data = _plan(gain)
    v = veh.model_copy_with({"body.M_v": 1450.0, "clutch.mu_d": [1.1 * m for m in veh.clutch.mu_d]},
                            label="corner", key_prefix="")
    sd = T.scenario_dict(data)
    sd["inputs"]["t_engine"] = 20.0
    scen = Scenario.from_dict(sd, source="corner")

    def run(tau):
        d = json.loads(json.dumps(data))
        d["tracking"]["clutch_adapt_tau"] = tau
        ctrl = T.controller_from_gains(d)
        res = simulate(v, scen, controller=ctrl)
        return manoeuvre_indices(res, scen, data["plan"]["t_start"]), ctrl, res

    m_off, _, _ = run(0.0)
    m_on, ctrl, res = run(data["tracking"]["clutch_adapt_tau"])
    assert m_off["omega_e_min"] < FLOOR
    assert m_on["omega_e_min"] > FLOOR and m_on["lockup"] == 1.0
    assert ctrl._s > 1.03                                  # it saw the grabbier clutch
    # and the pressure it applied is the plan's divided by that estimate, within [0, P_max]
    n = scen.n_samples
    p = res["P_clutch"][::scen.output_per_sample][:n]
    p_ff = np.asarray(scen.sample_inputs(n)["P_clutch"], float)
    assert np.all(p >= 0.0) and np.all(p <= veh.clutch.P_max + 1e-6)
    assert np.min(p - p_ff) < -0.05 * p_ff.max()           # eased by more than 5 % of the plan's peak
    # a pressure commanded sample by sample still closes the energy and clutch power balances (eq. 28)
    assert res.energy.relative < 1e-6
    assert res.clutch_power.residual_rel < 1e-6 and res.clutch_power.min_slip_power_W >= -1e-9
