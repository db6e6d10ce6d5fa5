"""A plan's replay scenario (drivesynth.spec.plan): scenario_dict, scenario_from_gains, scenario_toml.

Real shipped gain files, read as plain JSON (the spec layer does not import the synthesis).
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from drivesynth.spec import Scenario, load_scenario, scenario_path
from drivesynth.spec.plan import GAINS_FORMAT, scenario_dict, scenario_from_gains, scenario_toml
from drivesynth.spec.project import defaults_root

GAINS = defaults_root() / "controllers" / "gains"
PLANS = sorted(p.stem for p in GAINS.glob("*.json")
               if json.loads(p.read_text(encoding="utf-8")).get("kind") in ("shift", "launch"))


def _gains(name: str) -> dict:
    return json.loads((GAINS / f"{name}.json").read_text(encoding="utf-8"))


def test_the_shipped_plans_are_found():
    assert "shift_default" in PLANS and "launch_default" in PLANS


@pytest.mark.parametrize("name", PLANS)
def test_the_shipped_gain_files_carry_the_format_tag(name):
    assert _gains(name)["format"] == GAINS_FORMAT == "drivesynth-gains/1"


@pytest.mark.parametrize("name", PLANS)
def test_scenario_toml_loaded_back_equals_scenario_from_gains(name, tmp_path):
    """The TOML text, written and loaded with load_scenario, is the same scenario (content and spec hash)."""
    data = _gains(name)
    path = tmp_path / "replay.toml"
    path.write_text(scenario_toml(data), encoding="utf-8")
    loaded = load_scenario(path)
    direct = scenario_from_gains(data)
    assert loaded == direct
    assert loaded.spec_hash == direct.spec_hash
    sa, sb = loaded.sample_inputs(), direct.sample_inputs()
    assert sa.keys() == sb.keys()
    for k in sa:
        np.testing.assert_array_equal(sa[k], sb[k])


def test_scenario_toml_with_a_name_round_trips_under_that_name(tmp_path):
    data = _gains("shift_default")
    path = tmp_path / "named.toml"
    path.write_text(scenario_toml(data, name="my_replay"), encoding="utf-8")
    loaded = load_scenario(path)
    assert loaded.name == "my_replay"
    assert loaded == scenario_from_gains(data, name="my_replay")
    assert loaded != scenario_from_gains(data)


@pytest.mark.parametrize("gain, scen", [("shift_default", "trajopt_shift_2_3"), ("launch_default", "trajopt_launch")])
def test_the_committed_replay_scenarios_are_the_text_of_scenario_toml(gain, scen):
    """specs/scenarios/trajopt_*.toml are byte for byte what ``drivesynth design ... --scenario`` writes."""
    assert scenario_toml(_gains(gain), name=scen) == scenario_path(scen).read_text(encoding="utf-8")


def test_scenario_dict_is_the_plan_held_per_sample():
    data = _gains("shift_default")
    d = scenario_dict(data)
    sc = data["schedule"]
    assert set(d) == {"scenario", "initial", "inputs"}
    meta = d["scenario"]
    assert meta["name"] == f"trajopt_{data['name']}"
    assert meta["dt"] == data["dt"] and meta["output_dt"] == data["dt"] / 10.0
    assert meta["duration"] == sc["duration"]
    assert meta["description"].startswith(f"replay of the {data['kind']} plan '{data['name']}' ({data['variant']}): ")
    for ph in data["plan"]["phases"]:
        assert f"{ph['name']} {ph['t0']:.2f}-{ph['t1']:.2f} s" in meta["description"]
    assert d["initial"] == sc["initial"]
    for key in ("T_e", "P_clutch", "gear"):
        table = d["inputs"][key]
        assert table == {"t": sc[key]["t"], "value": sc[key]["value"], "interp": "step"}
    for key in ("slope", "T_brake", "t_engine"):
        assert d["inputs"][key] == sc[key]


def test_scenario_dict_names_and_describes_as_asked():
    d = scenario_dict(_gains("launch_default"), name="x", description="a launch")
    assert d["scenario"]["name"] == "x" and d["scenario"]["description"] == "a launch"


def test_scenario_dict_without_a_brake_schedule_brakes_with_zero():
    data = _gains("launch_default")
    del data["schedule"]["T_brake"]
    assert scenario_dict(data)["inputs"]["T_brake"] == 0.0
    assert isinstance(scenario_from_gains(data), Scenario)


def test_scenario_dict_does_not_alias_the_gain_file():
    """Changing the returned dict (as tests of weakened plans do) leaves the gain-file content as it was."""
    data = _gains("shift_default")
    before = copy.deepcopy(data)
    d = scenario_dict(data)
    d["initial"]["gear"] = -99
    for key in ("T_e", "P_clutch", "gear"):
        d["inputs"][key]["t"].append(99.0)
        d["inputs"][key]["value"].append(0.0)
    assert data == before


def test_scenario_dict_of_a_file_without_a_plan_raises_key_error():
    """What a campaign's ``plan =`` reports as "has no usable plan"."""
    data = _gains("shift_default")
    del data["schedule"]
    with pytest.raises(KeyError):
        scenario_dict(data)
