"""Gearboxes of any number of forward gears: the spec, the gearbox FSM's size, H_m per gear, and the
one-line errors of a gear or a per-gear list that does not fit the vehicle."""

from __future__ import annotations

import json
import math
import re
import tomllib

import numpy as np
import pytest
from gear_variants import DEFAULT, RATIOS, variant

from drivesynth.base.errors import SpecError
from drivesynth.models.detailed import describe
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.describe import discrete_state_count
from drivesynth.models.reduced.reduction import analytic, parallel
from drivesynth.spec import (
    Scenario,
    default_vehicle_path,
    load_campaign,
    load_scenario,
    load_vehicle,
    scenario_path,
)
from drivesynth.spec.gears import gear_name
from drivesynth.spec.project import defaults_root

DIESEL_PATH = defaults_root() / "specs" / "vehicles" / "c_segment_diesel.toml"
if not DIESEL_PATH.is_file():        # the repository's own copy
    DIESEL_PATH = default_vehicle_path().parent / "c_segment_diesel.toml"


def one_line(exc_info) -> str:
    msg = str(exc_info.value)
    assert "\n" not in msg and "; fix: " in msg, msg
    return msg


# --------------------------------------------------------------------------
# the spec
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [4, 6, 8])
def test_a_gearbox_of_n_forward_gears_is_a_valid_spec(n):
    veh = variant(n)
    assert veh.n_gears == n and veh.forward_gears == tuple(range(1, n + 1))
    assert [veh.gear_ratio(g) for g in veh.forward_gears] == RATIOS[n]
    assert veh.gear_ratio(0) == 0.0 and veh.gear_ratio(-1) == -veh.gearbox.reverse_ratio
    with pytest.raises(SpecError) as ei:
        veh.gear_ratio(n + 1)
    assert f"gear {n + 1} is beyond the top gear of vehicle default_{n}speed ({n} forward gears)" in one_line(ei)


def test_the_second_car_has_six_gears_and_a_clutch_that_holds_its_peak_torque():
    veh = load_vehicle(DIESEL_PATH)
    assert veh.n_gears == 6
    assert 1450.0 <= veh.body.M_v <= 1600.0
    peak = max(veh.engine.full_load_torque)
    assert 300.0 <= peak <= 340.0
    assert veh.clutch.capacity(veh.clutch.P_max) >= 1.2 * peak
    # every number of the file carries its label (S, D or E) on its line or in the comment above it
    text = DIESEL_PATH.read_text(encoding="utf-8")
    data = tomllib.loads(text)
    assert set(data) == set(tomllib.loads(default_vehicle_path().read_text(encoding="utf-8")))
    for line in text.splitlines():
        code, _, comment = line.partition("#")
        if "=" in code and not code.strip().startswith("[") and not code.strip().endswith("["):
            key = code.split("=")[0].strip()
            if key in ("name", "description"):
                continue
            assert re.match(r"\s*[SDE](:|/|\s|$)", comment), line


# --------------------------------------------------------------------------
# the gearbox FSM of H_M: N + 2 states, 864 (N + 2) discrete states
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 4, 5, 6, 8])
def test_discrete_state_count_follows_the_gear_count(n):
    d = describe(n)["H_M"]
    sizes = {f["name"]: f["n_states"] - len(f["transient_states"]) for f in d["fsms"]}
    assert sizes == {"clutch": 3, "clutch_springs": 8, "suspension": 3, "gearbox": n + 2, "backlash": 3, "tire": 4}
    assert d["discrete_states"] == math.prod(sizes.values()) == 864 * (n + 2) == discrete_state_count(n)
    assert d["discrete_states_including_transient"] == 1080 * (n + 2) == discrete_state_count(n, transient=True)
    gearbox = next(f for f in d["fsms"] if f["name"] == "gearbox")
    assert list(gearbox["states"]) == [str(g) for g in range(-1, n + 1)]
    assert gearbox["states"][str(n)] == gear_name(n)
    assert describe(5)["H_M"]["discrete_states"] == 6048          # the paper's count, five gears


def test_gear_names_and_state_names():
    assert [gear_name(g) for g in (-1, 0, 1, 2, 3, 4, 6, 8, 11, 12, 13, 21)] == [
        "Reverse", "Neutral", "1st", "2nd", "3rd", "4th", "6th", "8th", "11th", "12th", "13th", "21st"]
    assert L.state_name("gearbox", 7) == "7th" and L.state_name("clutch", 2) == "Close"
    assert L.fsm_states(6)["gearbox"] == L.gearbox_states(6) and len(L.gearbox_states(6)) == 8


# --------------------------------------------------------------------------
# H_m: one closed-clutch system per forward gear (and reverse), eqs. 37-44
# --------------------------------------------------------------------------


@pytest.mark.parametrize("n", [4, 6, 8])
def test_hm_has_one_shuffle_mode_per_gear_at_the_hand_formula(n):
    veh = variant(n)
    rm = analytic(veh)
    assert sorted(rm.gears) == [-1, *range(1, n + 1)] and rm.forward_gears == tuple(range(1, n + 1))
    gb, sa, ti = veh.gearbox, veh.semi_axle, veh.tire
    k_sma = 4.0 * sa.k_l * sa.k_r / (sa.k_l + sa.k_r)                                          # eq. 13
    J_1 = veh.engine.J_e + veh.clutch.J_clutch + gb.J_p                                        # eq. 32
    J_v = veh.body.M_v * ti.R_eff ** 2 + veh.wheel.J_w + gb.J_d + gb.J_s * gb.tau_diff ** 2   # eq. 40
    f_prev = 0.0
    for g in rm.forward_gears:
        r = RATIOS[n][g - 1] * gb.tau_diff
        k = parallel(parallel(ti.k_lin, k_sma), r * r * parallel(gb.k_p, rm.K_clutch))         # eqs. 37-39
        assert rm.gears[g].ratio == pytest.approx(r, rel=1e-12)
        assert rm.gears[g].k == pytest.approx(k, rel=1e-12)
        f_hand = math.sqrt(k * (1.0 / (r * r * J_1) + 1.0 / J_v)) / (2.0 * math.pi)
        f_n = rm.shuffle(g, 0.0)["f_n_hz"]                     # eigenvalues of A_i (eq. 44), b_i = 0
        assert f_n == pytest.approx(f_hand, rel=2e-3)
        assert f_n > f_prev                                     # the shuffle rises with the gear
        f_prev = f_n


# --------------------------------------------------------------------------
# gears that do not fit the vehicle: one line naming the key and the gear count
# --------------------------------------------------------------------------


def test_a_scenario_gear_beyond_the_top_gear_is_a_one_line_error():
    sc = load_scenario(scenario_path("tip_in_2nd"))
    d = sc.model_dump(mode="json")
    d["initial"]["gear"] = d["inputs"]["gear"] = 6
    with pytest.raises(SpecError) as ei:
        Scenario.from_dict(d, source="sixth.toml").apply_to(DEFAULT)
    msg = one_line(ei)
    assert msg.startswith("sixth.toml: initial.gear: gear 6 is beyond the top gear of vehicle default "
                          "(5 forward gears)") and "fix: give -1 (reverse), 0 (neutral) or 1..5" in msg
    Scenario.from_dict(d, source="sixth.toml").apply_to(variant(6))            # fine on a 6-speed car
    d["initial"]["gear"] = 5
    d["inputs"]["gear"] = {"t": [0.0, 2.0], "value": [5, 6], "interp": "step"}
    with pytest.raises(SpecError) as ei:
        Scenario.from_dict(d, source="up.toml").apply_to(DEFAULT)
    assert "up.toml: inputs.gear.value[1]: gear 6 is beyond the top gear" in one_line(ei)


CAMPAIGN = """\
[campaign]
name = "gears"
description = "gear points against the vehicle's gearbox"
seed = 3
vehicle = "{vehicle}"

[controllers]
open_loop = "open_loop"
damper = {{ kind = "damper", gain = {gain} }}

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "pts"
controllers = ["open_loop", "damper"]
scenarios = ["tip_in"]
points = {points}
"""


def _campaign(tmp_path, vehicle=None, gain="4.0", points="[[2, 30.0], [5, 80.0]]"):
    p = tmp_path / "gears.toml"
    vehicle = default_vehicle_path() if vehicle is None else vehicle
    p.write_text(CAMPAIGN.format(vehicle=str(vehicle), gain=gain, points=points), encoding="utf-8")
    return p


def test_campaign_gear_points_and_damper_gains_follow_the_vehicle(tmp_path):
    camp = load_campaign(_campaign(tmp_path))
    assert camp.vehicle.n_gears == 5
    with pytest.raises(SpecError) as ei:
        load_campaign(_campaign(tmp_path, points="[[2, 30.0], [6, 90.0]]"))
    msg = one_line(ei)
    assert ": sweep[0].points[1]: gear 6 is beyond the top gear of vehicle default (5 forward gears)" in msg
    with pytest.raises(SpecError) as ei:
        load_campaign(_campaign(tmp_path, gain="[4.0, 4.0, 4.0, 4.0, 4.0, 4.0]"))
    msg = one_line(ei)
    assert (": controllers.damper.gain: lists 6 gains, and vehicle default has 5 forward gears" in msg
            and "fix: give one gain for every gear, or 5: one per forward gear 1..5" in msg)
    # the six-speed car takes six gains and a point in 6th
    camp = load_campaign(_campaign(tmp_path, vehicle=DIESEL_PATH, gain="[4.0, 4.0, 4.0, 5.0, 6.0, 7.0]",
                                   points="[[2, 30.0], [6, 90.0]]"))
    assert camp.vehicle.n_gears == 6


# --------------------------------------------------------------------------
# design settings: one value for every gear, or one per forward gear
# --------------------------------------------------------------------------


def test_per_gear_design_settings_of_the_wrong_length_are_one_line_errors():
    from drivesynth.synth import lqr, mpc
    from drivesynth.synth.trajopt.settings import (
        load_launch_settings,
        load_shift_settings,
        settings_for_vehicle,
        settings_with,
    )

    six = load_vehicle(DIESEL_PATH)
    st = lqr.load_settings()                     # lists of five: the default car's
    st.check_vehicle(DEFAULT, "lqr.toml")
    with pytest.raises(SpecError) as ei:
        st.check_vehicle(six, "lqr.toml")
    msg = one_line(ei)
    assert msg.startswith("lqr.toml: lqr.twist_rate_max: lists 5 values, and vehicle c_segment_diesel has 6 "
                          "forward gears") and "fix: give one value for every gear, or 6: one per forward gear" in msg
    with pytest.raises(SpecError) as ei:
        lqr.design(six, st.model_dump(mode="json"))        # before any model is reduced
    assert "lqr.twist_rate_max: lists 5 values" in one_line(ei)
    d = st.model_dump(mode="json")
    d["lqr"].update(twist_rate_max=0.15, error_max=[75.0, 75.0, 75.0, 25.0, 15.0, 15.0])
    d["design"]["gears"] = [1, 2, 3, 4, 5, 6, 7]
    s6 = lqr.coerce_settings(d)
    with pytest.raises(SpecError) as ei:
        s6.check_vehicle(six, "x.toml")
    assert "x.toml: design.gears[6]: gear 7 is beyond the top gear of vehicle c_segment_diesel" in one_line(ei)
    d["design"]["gears"] = [1, 2, 3, 4, 5, 6]
    lqr.coerce_settings(d).check_vehicle(six, "x.toml")
    with pytest.raises(SpecError) as ei:
        lqr.coerce_settings(d).check_vehicle(DEFAULT, "x.toml")
    assert "x.toml: design.gears[5]: gear 6 is beyond the top gear of vehicle default" in one_line(ei)

    ms = mpc.load_settings()
    ms.check_vehicle(DEFAULT, "mpc.toml")
    with pytest.raises(SpecError) as ei:
        ms.check_vehicle(six, "mpc.toml")
    assert "mpc.toml: weights.twist_rate: lists 5 weights, and vehicle c_segment_diesel has 6 forward" in one_line(ei)

    sh = load_shift_settings()
    with pytest.raises(SpecError) as ei:
        settings_for_vehicle(settings_with(sh, {"condition.to_gear": 6}), DEFAULT)
    assert "condition.to_gear: gear 6 is beyond the top gear of vehicle default (5 forward gears)" in one_line(ei)
    assert settings_for_vehicle(settings_with(sh, {"condition.to_gear": 6}), six).condition.to_gear == 6
    la = load_launch_settings()
    with pytest.raises(SpecError) as ei:
        settings_for_vehicle(settings_with(la, {"condition.gear": 9}), six)
    assert "condition.gear: gear 9 is beyond the top gear of vehicle c_segment_diesel (6 forward gears)" in one_line(ei)


def test_a_gain_file_law_stacked_for_another_gearbox_is_refused(tmp_path):
    from drivesynth.spec.controllers import check_gain_file

    D = np.zeros((8, 1, 3))
    D[:, 0, 2] = 1.0                                    # the demand passed through in every gear slot
    p = tmp_path / "law.json"
    p.write_text(json.dumps({"A": [], "B": [], "C": [], "D": D.tolist(), "dt": 0.01}), encoding="utf-8")
    check_gain_file(p, load_vehicle(DIESEL_PATH))      # 8 slots: -1, 0, 1..6
    with pytest.raises(SpecError) as ei:
        check_gain_file(p, DEFAULT)
    assert "expected [1, 3] or [7, 1, 3]" in one_line(ei)


# --------------------------------------------------------------------------
# the command line
# --------------------------------------------------------------------------


def test_info_reports_the_discrete_states_of_the_vehicles_gearbox(capsys):
    from drivesynth.cli import main

    assert main(["info", "--vehicle", str(DIESEL_PATH), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["H_M"]["discrete_states"] == 6912 and d["vehicle"]["forward_gears"] == 6
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "6048 discrete states" in out and "N = 5 forward gears" in out


def test_designs_with_five_per_gear_values_refuse_the_six_speed_car_in_one_line(capsys, tmp_path):
    from drivesynth.cli import main

    for kind, key in (("lqr", "lqr.twist_rate_max"), ("mpc", "weights.twist_rate")):
        out = tmp_path / f"{kind}.json"
        assert main(["design", kind, "--vehicle", str(DIESEL_PATH), "--out", str(out)]) == 2
        _, err = capsys.readouterr()
        lines = err.strip().splitlines()
        assert len(lines) == 1 and f": {key}: lists 5 " in lines[0], err
        assert "vehicle c_segment_diesel has 6 forward gears" in lines[0] and "fix: give one " in lines[0]
        assert not out.exists()
