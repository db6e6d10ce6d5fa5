"""Inputs stated relative to the vehicle ({ of_P_max = f }, { of_idle = f }, { of_full_load = f }) and the
initial state checked against the vehicle's envelope: resolution on the default car (the numbers the shipped
files held in SI units, to the bit) and on modified cars, and the one-line errors through the CLI."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from drivesynth.base.errors import InputError, SpecError
from drivesynth.spec import default_vehicle_path, load_campaign, load_scenario, load_vehicle, scenario_path
from drivesynth.spec.relative import OfFullLoad, OfIdle, OfPMax, reference_value, scaled

REPO = Path(__file__).resolve().parents[2]
VEHICLE_TEXT = default_vehicle_path().read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def car(tmp_path: Path, name: str, **subs: str) -> Path:
    """A vehicle spec: the default one with whole lines ``key = ...`` replaced (``key=new line``)."""
    text = VEHICLE_TEXT
    for key, line in subs.items():
        text, n = re.subn(rf"^{key} = .*$", line, text, count=1, flags=re.M)
        assert n == 1, key
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def scenario_file(tmp_path: Path, base: str, name: str, *edits: tuple[str, str]) -> Path:
    """A shipped scenario with regex edits (each must match once)."""
    text = scenario_path(base).read_text(encoding="utf-8")
    for pat, repl in edits:
        text, n = re.subn(pat, repl, text, count=1, flags=re.M)
        assert n == 1, pat
    p = tmp_path / f"{name}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def cli(*args, timeout: float = 300):
    return subprocess.run([sys.executable, "-m", "drivesynth.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def one_line_error(p, *needles: str) -> str:
    """Exit 2, nothing on stdout, one line on stderr naming every needle, no traceback."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


# ------------------------------------------------------------ resolution


def test_scaled_is_the_hand_product() -> None:
    assert scaled(0.45, 165822.0) == 74619.9          # the float product is 74619.90000000001
    assert scaled(0.3, 165822.0) == 49746.6
    for x in (73.41, 165822.0, 145.0, 0.1, 628.3, 1e-7):
        assert scaled(1.0, x) == x
        assert scaled(0.0, x) == 0.0


def test_references_of_the_default_car(veh) -> None:
    assert reference_value("of_P_max", veh) == veh.clutch.P_max == 165822.0
    assert reference_value("of_idle", veh) == veh.engine.idle_speed == 73.41
    assert reference_value("of_full_load", veh) == max(veh.engine.full_load_torque) == 145.0


def test_shipped_scenarios_give_the_default_car_its_former_numbers(veh) -> None:
    """The fractions reproduce the SI numbers the files held before, exactly."""
    launch = load_scenario(scenario_path("launch_1st"))
    assert isinstance(launch.initial.omega_e, OfIdle) and launch.relative_inputs
    r = launch.for_vehicle(veh)
    assert not r.relative_inputs and r.source == launch.source
    assert r.initial.omega_e == 73.41
    assert r.inputs.P_clutch.value == (0.0, 0.0, 49746.6, 66328.8, 165822.0, 165822.0)
    hill = load_scenario(scenario_path("slope_start")).for_vehicle(veh)
    assert hill.initial.omega_e == 73.41
    assert hill.inputs.P_clutch.value == (0.0, 0.0, 58037.7, 74619.9, 165822.0, 165822.0)
    for name in ("tip_in_2nd", "tip_out_2nd", "tip_out_tip_in_2nd", "bench_tip_in_tip_out"):
        s = load_scenario(scenario_path(name))
        assert isinstance(s.inputs.P_clutch, OfPMax)
        assert s.for_vehicle(veh).inputs.P_clutch == 165822.0
    for name in ("shift_1_2", "shift_2_3"):
        r = load_scenario(scenario_path(name)).for_vehicle(veh)
        assert r.inputs.P_clutch.value == (165822.0, 165822.0, 0.0, 0.0, 165822.0, 165822.0)


def test_resolved_scenario_equals_the_si_scenario(tmp_path: Path, veh) -> None:
    """The same scenario written in Pa and rad/s has the same content and spec hash as the resolved one."""
    rel = load_scenario(scenario_path("launch_1st"))
    si = load_scenario(scenario_file(
        tmp_path, "launch_1st", "si",
        (r"^omega_e = .*$", "omega_e = 73.41"),
        (r"of_P_max = \[0.0, 0.0, 0.3, 0.4, 1.0, 1.0\]", "value = [0.0, 0.0, 49746.6, 66328.8, 165822.0, 165822.0]")))
    assert rel.spec_hash != si.spec_hash          # the files differ
    assert rel.for_vehicle(veh) == si and rel.for_vehicle(veh).spec_hash == si.spec_hash


def test_the_scenario_follows_the_car(tmp_path: Path, veh) -> None:
    """Doubled P_max and another idle: the same scenario file gives that car's numbers."""
    other = load_vehicle(car(tmp_path, "other", P_max="P_max = 331644.0", idle_speed="idle_speed = 80.0"))
    r = load_scenario(scenario_path("launch_1st")).for_vehicle(other)
    assert r.initial.omega_e == 80.0
    assert r.inputs.P_clutch.value == (0.0, 0.0, 99493.2, 132657.6, 331644.0, 331644.0)
    assert load_scenario(scenario_path("tip_in_2nd")).for_vehicle(other).inputs.P_clutch == 331644.0
    # the inputs the simulator samples follow the car too
    u = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(other).sample_inputs(3)
    assert list(u["P_clutch"]) == [331644.0] * 3
    # a [plant] override of P_max is the car the scenario runs
    plant = 't_engine = 90.0\n\n[plant]\noverrides = { "clutch.P_max" = 2e5 }'
    ov = scenario_file(tmp_path, "tip_in_2nd", "ov", (r"^t_engine = .*$", plant))
    assert load_scenario(ov).for_vehicle(veh).inputs.P_clutch == 2e5


def test_relative_torque_in_a_table(tmp_path: Path, veh) -> None:
    p = scenario_file(tmp_path, "tip_in_2nd", "te", (r"value = \[5.0, 5.0, 80.0, 80.0\]",
                                                     "of_full_load = [0.1, 0.1, 0.5, 0.5]"))
    r = load_scenario(p).for_vehicle(veh)
    assert r.inputs.T_e.value == (14.5, 14.5, 72.5, 72.5)


def test_unresolved_inputs_are_not_sampled() -> None:
    with pytest.raises(InputError, match=r"of_P_max.*fix: resolve the scenario"):
        load_scenario(scenario_path("tip_in_2nd")).sample_inputs(3)


def test_launch_settings_resolve_and_gain_files_stay_fresh(tmp_path: Path, veh) -> None:
    """The gain file records the resolved settings: rewriting 73.41 as { of_idle = 1.0 } keeps it fresh,
    another fraction makes it stale."""
    from drivesynth.synth.registry import stale_reason
    from drivesynth.synth.trajopt.settings import load_launch_settings, load_shift_settings, settings_for_vehicle

    st = load_launch_settings(REPO / "controllers" / "settings" / "launch.toml")
    assert isinstance(st.condition.omega_e_start, OfIdle)
    r = settings_for_vehicle(st, veh)
    assert r.condition.omega_e_start == 73.41
    gain = REPO / "controllers" / "gains" / "launch_default.json"
    assert r.model_dump(mode="json") == json.loads(gain.read_text(encoding="utf-8"))["settings"]
    settings = REPO / "controllers" / "settings" / "launch.toml"
    assert stale_reason(gain, veh, settings) is None
    text = settings.read_text(encoding="utf-8")
    changed = tmp_path / "launch.toml"
    changed.write_text(text.replace("omega_e_start = { of_idle = 1.0 }", "omega_e_start = { of_idle = 1.1 }"),
                       encoding="utf-8")
    assert "settings changed" in stale_reason(gain, veh, changed)
    other = load_vehicle(car(tmp_path, "idle80", idle_speed="idle_speed = 80.0"))
    assert settings_for_vehicle(st, other).condition.omega_e_start == 80.0
    # a torque relative to the full-load peak
    sh = load_shift_settings(REPO / "controllers" / "settings" / "shift.toml")
    data = sh.model_dump(mode="json")
    data["condition"]["T_e_after"] = {"of_full_load": 0.5}
    sh2 = type(sh).from_dict(data)
    assert isinstance(sh2.condition.T_e_after, OfFullLoad)
    assert settings_for_vehicle(sh2, veh).condition.T_e_after == 72.5


def test_launch_below_idle_is_refused_by_the_design(tmp_path: Path) -> None:
    text = (REPO / "controllers" / "settings" / "launch.toml").read_text(encoding="utf-8")
    p = tmp_path / "low.toml"
    p.write_text(text.replace("omega_e_start = { of_idle = 1.0 }", "omega_e_start = { of_idle = 0.95 }"),
                 encoding="utf-8")
    one_line_error(cli("design", "launch", "--settings", p, "--out", tmp_path / "x.json"),
                   "condition.omega_e_start", "below the idle speed", "fix: ")
    assert not (tmp_path / "x.json").exists()


def campaign_file(tmp_path: Path, vehicle: Path | str, damper: str, scenario: str = 'file = "tip_in_2nd"') -> Path:
    p = tmp_path / "camp.toml"
    p.write_text(f"""
[campaign]
name = "rel"
description = "relative inputs"
seed = 1
vehicle = "{vehicle}"

[controllers]
damper = {damper}

[scenarios.tip_in]
{scenario}
class = "tip_in"

[[sweep]]
name = "s"
controllers = ["damper"]
scenarios = ["tip_in"]
""", encoding="utf-8")
    return p


def test_damper_limit_follows_the_engine(tmp_path: Path, veh) -> None:
    """The damper's u_max defaults to the full-load peak: 145 N m on the default car, 320 on a 320 N m engine."""
    camp = load_campaign(campaign_file(tmp_path, default_vehicle_path(), '{ kind = "damper", gain = 4.0 }'))
    d = camp.controllers["damper"]
    assert (d.u_min, d.u_max) == (-60.0, 145.0)
    # every consumer of the campaign sees SI numbers: the scenario too
    assert camp.scenario_specs["tip_in"].inputs.P_clutch == 165822.0
    big = car(tmp_path, "big", full_load_torque="full_load_torque = [250.0, 300.0, 315.0, 320.0, 320.0, 320.0, "
              "318.0, 310.0, 290.0, 270.0, 250.0]", P_max="P_max = 300000.0")
    damper = '{ kind = "damper", gain = 4.0, u_min = { of_full_load = -0.25 } }'
    camp = load_campaign(campaign_file(tmp_path, big, damper))
    d = camp.controllers["damper"]
    assert (d.u_min, d.u_max) == (-80.0, 320.0)
    assert camp.scenario_specs["tip_in"].inputs.P_clutch == 300000.0


# ------------------------------------------------------------ one-line errors through the CLI


def test_unknown_relative_key(tmp_path: Path) -> None:
    p = scenario_file(tmp_path, "tip_in_2nd", "bad", (r"^P_clutch = .*$", "P_clutch = { of_pmax = 1.0 }"))
    one_line_error(cli("simulate", "--scenario", p), "inputs.P_clutch.of_pmax", "unknown relative key",
                   "of_P_max", "fix: ")


def test_wrong_reference_for_the_quantity(tmp_path: Path) -> None:
    p = scenario_file(tmp_path, "tip_in_2nd", "bad", (r"^P_clutch = .*$", "P_clutch = { of_idle = 1.0 }"))
    one_line_error(cli("simulate", "--scenario", p), "inputs.P_clutch.of_idle", "of_P_max", "fix: ")


@pytest.mark.parametrize("pattern, repl, key", [
    (r"^slope = .*$", "slope = { of_idle = 1.0 }", "inputs.slope.of_idle"),
    (r"^t_engine = .*$", "t_engine = { t = [0.0], of_full_load = [0.5] }", "inputs.t_engine.of_full_load"),
    (r"^speed_kmh = .*$", "speed_kmh = { of_idle = 0.5 }", "initial.speed_kmh.of_idle"),
])
def test_relative_form_without_a_reference(tmp_path: Path, pattern: str, repl: str, key: str) -> None:
    p = scenario_file(tmp_path, "tip_in_2nd", "bad", (pattern, repl))
    one_line_error(cli("simulate", "--scenario", p), key, "has no vehicle reference", "fix: ")


def test_damper_relative_form_without_a_reference(tmp_path: Path) -> None:
    p = campaign_file(tmp_path, "default", '{ kind = "damper", gain = { of_idle = 1.0 } }')
    one_line_error(cli("check", p), "controllers.damper.gain.of_idle", "has no vehicle reference", "fix: ")


def test_launch_below_idle(tmp_path: Path) -> None:
    p = scenario_file(tmp_path, "launch_1st", "low", (r"^omega_e = .*$", "omega_e = 60.0"))
    one_line_error(cli("simulate", "--scenario", p), "initial.omega_e", "below the vehicle's idle speed",
                   "of_idle = 1.0", "fix: ")
    # a fraction below 1 of the idle speed: the same
    p = scenario_file(tmp_path, "launch_1st", "low2", (r"^omega_e = .*$", "omega_e = { of_idle = 0.9 }"))
    one_line_error(cli("simulate", "--scenario", p), "initial.omega_e", "below the vehicle's idle speed")
    # an engine switched off (T_e = 0 at t = 0) may start at rest
    off = load_scenario(scenario_file(tmp_path, "launch_1st", "off", (r"^omega_e = .*$", "omega_e = 0.0"),
                                      (r"value = \[17.0, 17.0,", "value = [0.0, 17.0,")))
    off.for_vehicle(load_vehicle(default_vehicle_path()))


def test_launch_below_the_idle_of_another_car(tmp_path: Path) -> None:
    """The default car's idle written in rad/s is below idle on a car that idles at 85 rad/s; the relative form
    follows that car."""
    high = car(tmp_path, "high_idle", idle_speed="idle_speed = 85.0")
    si = scenario_file(tmp_path, "launch_1st", "si", (r"^omega_e = .*$", "omega_e = 73.41"))
    one_line_error(cli("check", "--vehicle", high, si), "initial.omega_e", "85 rad/s")
    p = cli("check", "--vehicle", high, scenario_path("launch_1st"))
    assert p.returncode == 0, p.stderr
    assert load_scenario(scenario_path("launch_1st")).for_vehicle(load_vehicle(high)).initial.omega_e == 85.0


def test_speed_above_top_gear_reach(tmp_path: Path) -> None:
    p = scenario_file(tmp_path, "launch_1st", "fast", (r"^speed_kmh = .*$", "speed_kmh = 300.0"))
    one_line_error(cli("simulate", "--scenario", p), "initial.speed_kmh", "top gear", "fix: ")


def test_engine_above_max_speed(tmp_path: Path) -> None:
    p = scenario_file(tmp_path, "tip_out_2nd", "over", (r"^speed_kmh = .*$", "speed_kmh = 120.0"))
    one_line_error(cli("simulate", "--scenario", p), "initial.speed_kmh", "above engine.max_speed", "fix: ")
    p = scenario_file(tmp_path, "launch_1st", "omax", (r"^omega_e = .*$", "omega_e = 700.0"))
    one_line_error(cli("simulate", "--scenario", p), "initial.omega_e", "above engine.max_speed", "fix: ")


def test_campaign_scenario_below_idle(tmp_path: Path) -> None:
    """The same check where a scenario meets a campaign's vehicle."""
    p = campaign_file(tmp_path, "default", '{ kind = "damper", gain = 4.0 }')
    low = scenario_file(tmp_path, "tip_in_2nd", "slow", (r"^speed_kmh = .*$", "speed_kmh = 5.0"))
    p.write_text(p.read_text(encoding="utf-8").replace('file = "tip_in_2nd"', f'file = "{low}"'), encoding="utf-8")
    with pytest.raises(SpecError, match=r"initial\.speed_kmh: in gear 2 with the clutch closed puts the engine at "
                                        r".* below the vehicle's idle speed"):
        load_campaign(p)


def test_shipped_campaigns_load() -> None:
    """Nothing the shipped campaigns use is refused."""
    for name in ("ci", "default", "shift_clutch"):
        camp = load_campaign(REPO / "verification" / "campaigns" / f"{name}.toml")
        assert all(not s.relative_inputs for s in camp.scenario_specs.values())
