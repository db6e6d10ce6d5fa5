"""Scenario spec loading, validation and input sampling (real TOML files, no mocks)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from pydantic import ValidationError

from drivesynth.base.errors import SpecError
from drivesynth.spec import (
    Scenario,
    default_vehicle_path,
    load_any,
    load_scenario,
    load_vehicle,
    scenario_path,
)

SCENARIO_DIR = default_vehicle_path().parents[1] / "scenarios"
SCENARIO_FILES = sorted(SCENARIO_DIR.glob("*.toml"))
EXPECTED = {
    "launch_1st", "tip_in_2nd", "tip_out_2nd", "tip_out_tip_in_2nd",
    "shift_1_2", "slope_start", "bench_tip_in_tip_out",
}
INPUT_KEYS = {"T_e", "t_engine", "T_brake", "slope", "P_clutch", "gear"}

BASE = """\
[scenario]
name = "test"
description = "unit test scenario"
duration = 2.0
dt = 0.1
output_dt = 0.01

[initial]
gear = 2
speed_kmh = 30.0
clutch = "close"

[inputs]
T_e = { t = [0.5, 1.0, 1.5], value = [10.0, 30.0, 20.0] }
P_clutch = { t = [0.0, 1.0], value = [0.0, 1000.0], interp = "step" }
gear = { t = [0.0, 0.3, 0.7], value = [1, 0, 2] }
slope = 5
T_brake = 0.0
t_engine = 90.0
"""


def write(tmp_path: Path, text: str, name: str = "sc.toml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def edit(pattern: str, repl: str, text: str = BASE) -> str:
    new, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, f"pattern {pattern!r} not found"
    return new


def spec_error(path: Path) -> str:
    with pytest.raises(SpecError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert "\n" not in msg, msg
    assert msg.startswith(f"{path}: ") and "; fix: " in msg, msg
    return msg


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle(default_vehicle_path())


# ------------------------------------------------------------ shipped files


def test_all_scenarios_present() -> None:
    assert {p.stem for p in SCENARIO_FILES} >= EXPECTED


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=[p.stem for p in SCENARIO_FILES])
def test_every_scenario_loads(path: Path, vehicle) -> None:
    sc = load_scenario(path)
    assert isinstance(load_any(path), Scenario)
    assert sc.name == path.stem
    assert sc.source == str(path)
    assert scenario_path(path.stem) == path
    veh = sc.apply_to(vehicle)
    sc = sc.for_vehicle(vehicle)        # inputs stated relative to the vehicle: its SI numbers
    assert sc.source == str(path) and not sc.relative_inputs
    assert sc.initial_omega_e(veh) >= 0
    inputs = sc.sample_inputs(sc.n_samples)
    assert set(inputs) == INPUT_KEYS
    for key, arr in inputs.items():
        assert arr.shape == (sc.n_samples,), key
        assert np.all(np.isfinite(arr)), key
    assert inputs["gear"].dtype == np.int64
    # the clutch ends fully engaged: the vehicle's P_max
    assert inputs["P_clutch"].max() == pytest.approx(vehicle.clutch.P_max)


def test_launch_numbers(vehicle) -> None:
    sc = load_scenario(scenario_path("launch_1st")).for_vehicle(vehicle)
    assert sc.n_samples == 400 and sc.output_per_sample == 10
    assert sc.initial.clutch == "open" and sc.initial.omega_e == vehicle.engine.idle_speed
    u = sc.sample_inputs()
    pm = vehicle.clutch.P_max
    # 0 up to 0.3 s, 30 % of P_max at 0.8 s, 40 % at 1.2 s, P_max from 1.6 s; linear in between
    assert u["P_clutch"][30] == 0.0
    assert u["P_clutch"][80] == pytest.approx(0.30 * pm, rel=1e-5)
    assert u["P_clutch"][120] == pytest.approx(0.40 * pm, rel=1e-5)
    assert u["P_clutch"][140] == pytest.approx(0.5 * (0.40 * pm + pm), rel=1e-5)
    assert u["P_clutch"][160] == pytest.approx(pm, rel=1e-5)
    assert u["T_e"][10] == 17.0 and u["T_e"][50] == 85.0 and u["T_e"][300] == 60.0


def test_shift_gear_sequence(vehicle) -> None:
    u = load_scenario(scenario_path("shift_1_2")).for_vehicle(vehicle).sample_inputs()
    g = u["gear"]
    assert g[114] == 1 and g[115] == 0 and g[129] == 0 and g[130] == 2 and g[-1] == 2


def test_scenario_path(tmp_path: Path) -> None:
    p = write(tmp_path, BASE)
    assert scenario_path(p) == p
    assert scenario_path("tip_in_2nd") == SCENARIO_DIR / "tip_in_2nd.toml"
    with pytest.raises(SpecError, match="no such scenario") as exc:
        scenario_path("no_such_scenario")
    assert "tip_in_2nd" in str(exc.value) and "\n" not in str(exc.value)


# ------------------------------------------------------------------ sampling


def test_sample_linear_and_step(tmp_path: Path) -> None:
    sc = load_scenario(write(tmp_path, BASE))
    assert sc.n_samples == 20
    u = sc.sample_inputs(sc.n_samples)
    t = np.arange(20) * 0.1
    # T_e linear: constant before the first point and after the last one
    assert u["T_e"][0] == 10.0 and u["T_e"][5] == 10.0  # t = 0, 0.5
    assert u["T_e"][7] == pytest.approx(10.0 + 20.0 * 0.2 / 0.5)  # between points
    assert u["T_e"][10] == pytest.approx(30.0)  # at a breakpoint
    assert u["T_e"][13] == pytest.approx(30.0 - 10.0 * 0.3 / 0.5)
    assert u["T_e"][15] == pytest.approx(20.0) and u["T_e"][19] == 20.0
    np.testing.assert_allclose(u["T_e"], np.interp(t, [0.5, 1.0, 1.5], [10.0, 30.0, 20.0]))
    # P_clutch step: previous value held, new value from the breakpoint on
    assert u["P_clutch"][9] == 0.0 and u["P_clutch"][10] == 1000.0 and u["P_clutch"][19] == 1000.0
    # gear: step is the default, ints
    assert u["gear"].dtype == np.int64
    assert list(u["gear"][:9]) == [1, 1, 1, 0, 0, 0, 0, 2, 2]
    # constants
    assert np.all(u["slope"] == 5.0) and np.all(u["t_engine"] == 90.0) and np.all(u["T_brake"] == 0.0)
    # a different number of samples
    assert len(sc.sample_inputs(5)["T_e"]) == 5


def test_step_at_breakpoint_despite_rounding(tmp_path: Path) -> None:
    # 3 * 0.009 = 0.026999999999999996 < 0.027: the step must still happen at k = 3
    assert 3 * 0.009 < 0.027
    text = edit(r"^duration = 2.0", "duration = 0.09")
    text = edit(r"^dt = 0.1", "dt = 0.009", text)
    text = edit(r"^output_dt = 0.01", "output_dt = 0.003", text)
    text = edit(r"^T_brake = 0.0", 'T_brake = { t = [0.0, 0.027], value = [0.0, 100.0], interp = "step" }', text)
    sc = load_scenario(write(tmp_path, text))
    assert sc.n_samples == 10
    assert list(sc.sample_inputs()["T_brake"][:5]) == [0.0, 0.0, 0.0, 100.0, 100.0]


def test_sample_times_from_integer_counter(tmp_path: Path) -> None:
    text = edit(r"^duration = 2.0", "duration = 100.0")
    text = edit(r"^dt = 0.1", "dt = 0.01", text)
    text = edit(r"^output_dt = 0.01", "output_dt = 0.001", text)
    text = edit(r"^T_e = .*$", "T_e = { t = [0.0, 200.0], value = [0.0, 200.0] }", text)
    sc = load_scenario(write(tmp_path, text))
    assert sc.n_samples == 10000
    te = sc.sample_inputs()["T_e"]  # identity ramp: T_e(t_k) == t_k
    k = np.arange(10000)
    np.testing.assert_allclose(te, k * 0.01, rtol=0, atol=1e-12)
    assert te[-1] == pytest.approx(99.99, abs=1e-12)  # t += dt would be off by ~1e-11


# ------------------------------------------------------------------ errors

CASES = [
    ("unknown_top", r"^\[scenario\]", "foo = 1\n[scenario]", "foo", "unknown key"),
    ("unknown_nested", r"^slope = 5", "slope = 5\nwind = 3", "inputs.wind", "unknown key"),
    ("unknown_in_table", r"^T_e = \{ t =", "T_e = { tt =", "inputs.T_e.tt", "unknown key"),
    ("dt_not_dividing", r"^dt = 0.1", "dt = 0.3", "scenario.dt", "whole number"),
    ("output_dt_not_dividing", r"^output_dt = 0.01", "output_dt = 0.03", "scenario.output_dt", "whole number"),
    ("output_dt_gt_dt", r"^output_dt = 0.01", "output_dt = 0.2", "scenario.output_dt", "<= dt"),
    ("negative_duration", r"^duration = 2.0", "duration = -2.0", "scenario.duration", "must be > 0"),
    ("initial_gear_low", r"^gear = 2", "gear = -2", "initial.gear", "must be >= -1"),
    ("gear_float", r"value = \[1, 0, 2\]", "value = [1, 0, 2.0]", "inputs.gear.value[2]", "must be an integer"),
    ("gear_linear", r"value = \[1, 0, 2\] \}", 'value = [1, 0, 2], interp = "linear" }',
     "inputs.gear.interp", "must be 'step'"),
    ("missing_input", r"^slope = 5\n", "", "inputs.slope", "missing key"),
    ("missing_table", r"^\[initial\][\s\S]*?(?=^\[inputs\])", "", "initial", "missing key"),
    ("string_input", r"^slope = 5", 'slope = "flat"', "inputs.slope", "must be a number"),
    ("bool_input", r"^T_brake = 0.0", "T_brake = false", "inputs.T_brake", "must be a number"),
    ("slope_range", r"^slope = 5", "slope = 31", "inputs.slope", "must be <= 30"),
    ("negative_pressure", r"value = \[0.0, 1000.0\]", "value = [0.0, -1000.0]",
     "inputs.P_clutch.value[1]", "must be >= 0"),
    ("nan_input", r"^t_engine = 90.0", "t_engine = nan", "inputs.t_engine", "finite"),
    ("t_not_increasing", r"t = \[0.5, 1.0, 1.5\]", "t = [0.5, 1.5, 1.0]", "inputs.T_e.t", "strictly increasing"),
    ("t_negative", r"t = \[0.5, 1.0, 1.5\]", "t = [-0.5, 1.0, 1.5]", "inputs.T_e.t[0]", "must be >= 0"),
    ("table_length", r"value = \[10.0, 30.0, 20.0\]", "value = [10.0, 30.0]", "inputs.T_e.value", "same length"),
    ("bad_interp", r'interp = "step" \}', 'interp = "cubic" }', "inputs.P_clutch.interp", "must be"),
    ("clutch_literal", r'^clutch = "close"', 'clutch = "closed"', "initial.clutch", "must be"),
    ("omega_e_required", r'^clutch = "close"', 'clutch = "open"', "initial.omega_e", "missing key"),
    ("omega_e_neutral", r'^\[initial\]\ngear = 2', "[initial]\ngear = 0", "initial.omega_e", "missing key"),
    ("override_string", r"^t_engine = 90.0", 't_engine = 90.0\n[plant]\noverrides = { "body.M_v" = "heavy" }',
     'plant.overrides."body.M_v"', "must be a number"),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_validation_errors(tmp_path: Path, case: tuple[str, str, str, str, str]) -> None:
    _, pattern, repl, key, phrase = case
    msg = spec_error(write(tmp_path, edit(pattern, repl)))
    assert f": {key}: " in msg, msg
    assert phrase in msg, msg


# a gear beyond the vehicle's top gear: valid on its own, refused on the vehicle (its gearbox sets the range)
GEAR_CASES = [
    ("initial_gear_range", r"^gear = 2", "gear = 6", "initial.gear", "gear 6 is beyond the top gear"),
    ("gear_table_range", r"value = \[1, 0, 2\]", "value = [1, 0, 7]", "inputs.gear.value[2]",
     "gear 7 is beyond the top gear"),
    ("gear_constant_range", r"^gear = \{.*$", "gear = 9", "inputs.gear", "gear 9 is beyond the top gear"),
]


@pytest.mark.parametrize("case", GEAR_CASES, ids=[c[0] for c in GEAR_CASES])
def test_gears_beyond_the_top_gear_of_the_vehicle(tmp_path: Path, vehicle, case) -> None:
    _, pattern, repl, key, phrase = case
    p = write(tmp_path, edit(pattern, repl))
    sc = load_scenario(p)
    with pytest.raises(SpecError) as exc:
        sc.apply_to(vehicle)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(f"{p}: {key}: {phrase} of vehicle default (5 forward gears)"), msg
    assert "; fix: give -1 (reverse), 0 (neutral) or 1..5" in msg, msg


def test_missing_file_and_syntax(tmp_path: Path) -> None:
    assert "file not found" in spec_error(tmp_path / "missing.toml")
    msg = spec_error(write(tmp_path, edit(r"^slope = 5", "slope = [5")))
    assert "TOML syntax error" in msg and "line " in msg


def test_not_a_scenario(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="not a scenario spec"):
        load_scenario(default_vehicle_path())


# ------------------------------------------------------------ with a vehicle


def test_apply_to_overrides(tmp_path: Path, vehicle) -> None:
    text = BASE + '\n[plant]\noverrides = { "semi_axle.alpha_backlash" = 0.03, "body.M_v" = 1300 }\n'
    sc = load_scenario(write(tmp_path, text))
    veh = sc.apply_to(vehicle)
    assert veh.semi_axle.alpha_backlash == 0.03 and veh.body.M_v == 1300.0
    assert vehicle.semi_axle.alpha_backlash == 0.025
    assert veh.spec_hash != vehicle.spec_hash
    # no [plant] table: the vehicle is unchanged
    assert load_scenario(write(tmp_path, BASE, "plain.toml")).apply_to(vehicle).spec_hash == vehicle.spec_hash


@pytest.mark.parametrize(
    "overrides, key, phrase",
    [
        ('{ "semi_axle.alpha_backlas" = 0.03 }', 'plant.overrides."semi_axle.alpha_backlas"', "unknown key"),
        ('{ "semi_axle.alpha_backlash" = -0.03 }', "semi_axle.alpha_backlash", "must be >= 0"),
    ],
)
def test_apply_to_bad_overrides(tmp_path: Path, vehicle, overrides: str, key: str, phrase: str) -> None:
    sc = load_scenario(write(tmp_path, BASE + f"\n[plant]\noverrides = {overrides}\n"))
    with pytest.raises(SpecError) as exc:
        sc.apply_to(vehicle)
    msg = str(exc.value)
    assert "\n" not in msg and f": {key}: " in msg and phrase in msg, msg
    assert msg.startswith(str(sc.source)), msg


def test_initial_omega_e_kinematic(tmp_path: Path, vehicle) -> None:
    sc = load_scenario(write(tmp_path, BASE))
    w = 30.0 / 3.6 / vehicle.tire.R_eff * 1.81 * 4.06
    assert sc.initial_omega_e(vehicle) == pytest.approx(w)
    ok = load_scenario(write(tmp_path, edit(r'^clutch = "close"', f'clutch = "close"\nomega_e = {w * 1.005}'),
                             "ok.toml"))
    ok.apply_to(vehicle)
    bad = load_scenario(write(tmp_path, edit(r'^clutch = "close"', f'clutch = "close"\nomega_e = {w * 1.02}'),
                              "bad.toml"))
    with pytest.raises(SpecError, match=r"initial\.omega_e: differs by more than 1 %"):
        bad.apply_to(vehicle)


def test_scenario_is_frozen_and_hashed(tmp_path: Path) -> None:
    a = load_scenario(write(tmp_path, BASE, "a.toml"))
    b = load_scenario(write(tmp_path, BASE, "b.toml"))
    assert a.spec_hash == b.spec_hash
    c = load_scenario(write(tmp_path, edit(r"^slope = 5", "slope = 6"), "c.toml"))
    assert c.spec_hash != a.spec_hash
    with pytest.raises(ValidationError):
        a.scenario.dt = 0.2  # type: ignore[misc]
