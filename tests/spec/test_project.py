"""A project is a folder: names resolve in it first, then in the shipped defaults; commands write under it.

Every test works in a temporary folder (the checkout is never written) and changes into it, as a user
would: ``drivesynth`` finds the project by walking up from the working directory.
"""

from __future__ import annotations

import dataclasses
import json
import tomllib
from pathlib import Path

import pytest

from drivesynth.base.errors import InputError, SpecError
from drivesynth.cli import main
from drivesynth.spec import campaign_path, default_vehicle_path, load_vehicle, scenario_path
from drivesynth.spec.project import MARKER, defaults_root, find_project, portable, search_roots, write_root
from drivesynth.spec.scaffold import campaign_for, init_project

SHIPPED = defaults_root()


def _project(tmp_path: Path, vehicle: str = "default") -> Path:
    root = tmp_path / "proj"
    root.mkdir()
    (root / MARKER).write_text(f'[project]\nname = "proj"\nvehicle = "{vehicle}"\n')
    return root


def _one_line_error(capsys, argv) -> str:
    assert main([str(a) for a in argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drivesynth: error: ") and "; fix: " in err[0], err
    return err[0]


# --------------------------------------------------------------------------
# Finding the project and the names
# --------------------------------------------------------------------------


def test_the_project_is_found_walking_up_and_outside_one_the_working_folder_plays_its_part(tmp_path, monkeypatch):
    root = _project(tmp_path)
    deep = root / "a" / "b"
    deep.mkdir(parents=True)
    monkeypatch.chdir(deep)
    assert find_project() == root and write_root() == root
    assert search_roots()[0] == root and search_roots()[-1] == SHIPPED
    monkeypatch.chdir(tmp_path)
    assert find_project() is None and write_root() == tmp_path


def test_the_shipped_defaults_are_package_data_with_the_default_car_and_its_designs():
    for rel in ("specs/vehicles/default.toml", "specs/scenarios/tip_in_2nd.toml", "specs/requirements/default.toml",
                "controllers/settings/lqr.toml", "controllers/gains/lqr_default.json",
                "verification/campaigns/ci.toml", "verification/campaigns/default.toml"):
        assert (SHIPPED / rel).is_file(), rel


def test_names_resolve_in_the_project_first_then_in_the_defaults(tmp_path, monkeypatch):
    root = _project(tmp_path)
    monkeypatch.chdir(root)
    assert scenario_path("tip_in_2nd").resolve() == (SHIPPED / "specs/scenarios/tip_in_2nd.toml").resolve()
    assert campaign_path("ci").resolve() == (SHIPPED / "verification/campaigns/ci.toml").resolve()
    own = root / "specs" / "scenarios" / "tip_in_2nd.toml"
    own.parent.mkdir(parents=True)
    own.write_text((SHIPPED / "specs/scenarios/tip_in_2nd.toml").read_text())
    assert scenario_path("tip_in_2nd") == own                       # the project's own shadows the shipped one
    with pytest.raises(SpecError) as e:
        scenario_path("tip_in_2n")
    msg = str(e.value)
    assert f"{root / 'specs/scenarios/tip_in_2n.toml'} and {SHIPPED / 'specs/scenarios/tip_in_2n.toml'}" in msg
    assert "did you mean tip_in_2nd?" in msg and "(shipped with drivesynth)" in msg


def test_the_projects_vehicle_is_the_default_of_every_command(tmp_path, monkeypatch, capsys):
    root = _project(tmp_path, vehicle="mine")
    monkeypatch.chdir(root)
    text = (SHIPPED / "specs/vehicles/default.toml").read_text().replace('name = "default"', 'name = "mine"', 1)
    text = text.replace("M_v = 1191.0", "M_v = 1400.0", 1)
    assert "M_v = 1400.0" in text
    (root / "specs/vehicles").mkdir(parents=True)
    (root / "specs/vehicles/mine.toml").write_text(text)
    assert default_vehicle_path() == root / "specs/vehicles/mine.toml"
    assert load_vehicle("mine").body.M_v == 1400.0                 # a bare name finds the project's spec
    assert main(["info"]) == 0
    assert "vehicle mine" in capsys.readouterr().out
    (root / MARKER).write_text('[project]\nvehicle = "nosuch"\n')
    line = _one_line_error(capsys, ["info"])
    assert f"{root / MARKER}: project.vehicle: no such vehicle file or name" in line


def test_paths_in_outputs_are_relative_to_the_project_or_to_the_defaults(tmp_path, monkeypatch):
    root = _project(tmp_path)
    monkeypatch.chdir(root)
    assert portable(root / "specs" / "x.toml") == "specs/x.toml"
    assert portable(SHIPPED / "specs/vehicles/default.toml") == "specs/vehicles/default.toml"
    assert portable(tmp_path / "elsewhere.toml") == str(tmp_path / "elsewhere.toml")


# --------------------------------------------------------------------------
# drivesynth init
# --------------------------------------------------------------------------


def test_init_scaffolds_a_project_named_after_the_car(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["init", "my_car"]) == 0
    root = tmp_path / "my_car"
    marker = tomllib.loads((root / MARKER).read_text())
    assert marker["project"]["vehicle"] == "my_car"
    veh = load_vehicle(root / "specs/vehicles/my_car.toml")
    assert veh.meta.name == "my_car"
    assert veh.body.M_v == load_vehicle(SHIPPED / "specs/vehicles/default.toml").body.M_v
    for rel in ("specs/requirements/default.toml", "controllers/settings/lqr.toml", "controllers/settings/mpc.toml",
                "controllers/settings/shift.toml", "controllers/settings/launch.toml",
                "verification/campaigns/ci.toml", "verification/campaigns/default.toml", "README.md"):
        assert (root / rel).is_file(), rel
    ci = tomllib.loads((root / "verification/campaigns/ci.toml").read_text())
    assert ci["campaign"]["vehicle"] == "my_car"
    assert ci["controllers"]["lqr"] == "controllers/gains/lqr_my_car.json"
    assert all("_default" not in str(v) for v in ci["controllers"].values())
    monkeypatch.chdir(root)
    assert find_project() == root and default_vehicle_path() == root / "specs/vehicles/my_car.toml"
    assert main(["check", "verification/campaigns/ci.toml"]) == 2     # its gain files are not designed yet
    assert "lqr_my_car.json" in capsys.readouterr().err


def test_init_refuses_a_project_and_writes_nothing_on_bad_input(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["init", "p"]) == 0
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    line = _one_line_error(capsys, ["init", "p"])
    assert "is a drivesynth project already" in line
    line = _one_line_error(capsys, ["init", "q", "--name", "my car"])
    assert "--name" in line and "plain name" in line
    line = _one_line_error(capsys, ["init", "q", "--vehicle", "nosuch"])
    assert "no such vehicle file or vehicle name" in line
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


def test_a_campaign_for_another_car_states_the_mass_ranges_as_fractions_of_its_own_mass():
    veh = load_vehicle(SHIPPED / "specs/vehicles/default.toml")
    text = (SHIPPED / "verification/campaigns/ci.toml").read_text()
    out = tomllib.loads(campaign_for(text, "other", veh, veh.body.M_v))
    tips = next(s for s in out["sweep"] if s["name"] == "tips")
    lo, hi = tips["random"]["body.M_v"]["uniform"]
    assert tips["random"]["body.M_v"]["relative"] is True
    assert lo == pytest.approx(1100.0 / veh.body.M_v, rel=1e-3) and hi == pytest.approx(1450.0 / veh.body.M_v, rel=1e-3)
    plans = next(s for s in out["sweep"] if s["name"] == "plans_shift")
    assert plans["grid"]["body.M_v"]["factor"] == pytest.approx([1191.0 / veh.body.M_v, 1450.0 / veh.body.M_v],
                                                                 rel=1e-3)
    assert out["scenarios"]["plan_shift"]["plan"] == "controllers/gains/shift_other.json"


def test_init_project_lists_what_it_wrote(tmp_path):
    lines = []
    written = init_project(tmp_path / "x", log=lines.append)
    assert len(written) == len(lines) and all(p.is_file() for p in written)
    assert all(str(p).startswith(str(tmp_path / "x")) for p in written)


# --------------------------------------------------------------------------
# Designs follow the car, staleness covers the whole design
# --------------------------------------------------------------------------


def test_a_design_without_out_writes_under_the_project_named_after_the_car(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    init_project(tmp_path / "car7", log=lambda _: None)
    monkeypatch.chdir(tmp_path / "car7")
    assert main(["design", "lqr"]) == 0
    capsys.readouterr()
    out = tmp_path / "car7" / "controllers" / "gains" / "lqr_car7.json"
    assert out.is_file() and out.with_suffix(".h").is_file()
    data = json.loads(out.read_text())
    assert data["vehicle"]["name"] == "car7"
    assert data["design"] == {"settings_file": "controllers/settings/lqr.toml", "version": 1}

    from drivesynth.synth import registry

    veh = load_vehicle("car7")
    assert registry.stale_reason(out, veh) is None
    st = tmp_path / "car7" / "controllers" / "settings" / "lqr.toml"
    st.write_text(st.read_text().replace('name = "lqr_car7"', 'name = "lqr_car7_b"', 1))
    assert "settings changed" in registry.stale_reason(out, veh)
    line = _one_line_error(capsys, ["verify", "ci", "--no-design"])
    assert line.startswith("drivesynth: error: controllers/gains/lqr_car7.json: gain file is out of date: its "
                           "design settings changed (controllers/settings/lqr.toml holds other values")
    command = line.split("; fix: ", 1)[1].split(", or run verify without --no-design")[0]
    assert command == "drivesynth design lqr --vehicle car7 --settings lqr"
    (tmp_path / "car7" / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "car7" / "sub")                     # the command works from below the root too
    assert main(command.split()[1:]) == 0
    capsys.readouterr()
    assert registry.stale_reason(out, veh) is None


def test_a_new_design_code_version_makes_every_gain_file_of_that_kind_stale(tmp_path, monkeypatch):
    from drivesynth.synth import registry

    path = SHIPPED / "controllers/gains/lqr_default.json"
    veh = load_vehicle(SHIPPED / "specs/vehicles/default.toml")
    monkeypatch.chdir(tmp_path)
    assert registry.stale_reason(path, veh) is None
    monkeypatch.setitem(registry.KINDS, "lqr", dataclasses.replace(registry.KINDS["lqr"], version=2))
    assert "version 1 of the lqr design code (this drivesynth has version 2)" in registry.stale_reason(path, veh)


def test_a_stale_shipped_gain_file_is_redesigned_into_the_project_never_into_the_package(tmp_path, monkeypatch):
    from drivesynth.synth import registry

    root = _project(tmp_path)
    monkeypatch.chdir(root)
    (root / "verification/campaigns").mkdir(parents=True)
    camp = root / "verification/campaigns/c.toml"
    camp.write_text('[campaign]\nname = "c"\nseed = 1\nvehicle = "default"\nrequirements = ["default"]\n'
                    '[controllers]\nlqr = "controllers/gains/lqr_default.json"\n'
                    '[scenarios.tip_in]\nfile = "tip_in_2nd"\nclass = "tip_in"\n'
                    '[[sweep]]\nname = "s"\ncontrollers = ["lqr"]\nscenarios = ["tip_in"]\n')
    shipped = SHIPPED / "controllers/gains/lqr_default.json"
    before = shipped.read_bytes()
    assert registry.ensure_designs(camp, log=lambda _: None) == []        # up to date: read from the package
    monkeypatch.setitem(registry.KINDS, "lqr", dataclasses.replace(registry.KINDS["lqr"], version=2))
    with pytest.raises(InputError) as e:
        registry.ensure_designs(camp, design=False)
    assert "controllers/gains/lqr_default.json: gain file is out of date: designed by version 1" in str(e.value)
    assert "drivesynth design lqr" in str(e.value)
    written = registry.ensure_designs(camp, log=lambda _: None)
    assert root / "controllers/gains/lqr_default.json" in written
    assert shipped.read_bytes() == before
    assert json.loads((root / "controllers/gains/lqr_default.json").read_text())["design"]["version"] == 2


def test_settings_for_another_gearbox_follow_its_gear_count_and_its_mass():
    from drivesynth.spec.scaffold import settings_for

    lqr = (SHIPPED / "controllers/settings/lqr.toml").read_text()
    assert settings_for(lqr, 5) == lqr                                  # the five-speed car's own settings
    six = tomllib.loads(settings_for(lqr, 6))
    assert six["design"]["gears"] == [1, 2, 3, 4, 5, 6]
    base = tomllib.loads(lqr)
    assert six["lqr"]["error_max"] == base["lqr"]["error_max"] + base["lqr"]["error_max"][-1:]
    four = tomllib.loads(settings_for(lqr, 4))
    assert four["design"]["gears"] == [1, 2, 3, 4] and four["lqr"]["error_max"] == base["lqr"]["error_max"][:4]
    launch = (SHIPPED / "controllers/settings/launch.toml").read_text()
    m = tomllib.loads(settings_for(launch, 6, 1191.0))["design"]["M_v"]
    assert m == {"of_M_v": pytest.approx(tomllib.loads(launch)["design"]["M_v"] / 1191.0, rel=1e-3)}


def test_a_campaign_for_a_four_speed_car_drops_the_points_beyond_its_top_gear():
    from drivesynth.spec.scaffold import _drop_empty_sweeps

    veh = load_vehicle(SHIPPED / "specs/vehicles/default.toml")
    four = veh.model_copy_with({"gearbox.ratios": list(veh.gearbox.ratios[:4])})
    text = (SHIPPED / "verification/campaigns/default.toml").read_text()
    out = tomllib.loads(_drop_empty_sweeps(campaign_for(text, "four", four, veh.body.M_v)))
    points = [p for s in out["sweep"] for p in s.get("points", [])]
    assert points and max(g for g, _ in points) == 4
    assert "high_gears" in {s["name"] for s in out["sweep"]}           # its 4th-gear points stay
    assert len(out["controllers"]["damper"]["gain"]) == 4


def test_init_for_the_six_speed_car_takes_the_settings_and_campaign_tuned_for_it(tmp_path):
    init_project(tmp_path / "d", vehicle="c_segment_diesel", log=lambda _: None)
    root = tmp_path / "d"
    assert tomllib.loads((root / MARKER).read_text())["project"]["vehicle"] == "c_segment_diesel"
    lqr = tomllib.loads((root / "controllers/settings/lqr.toml").read_text())
    assert lqr == tomllib.loads((SHIPPED / "controllers/settings/lqr_c_segment_diesel.toml").read_text())
    ci = tomllib.loads((root / "verification/campaigns/ci.toml").read_text())
    assert ci["campaign"]["name"] == "ci" and ci["falsify"]["replay"] == ["../counterexamples"]
    assert any(p[0] == 6 for s in ci["sweep"] for p in s.get("points", []))


def test_init_for_a_four_speed_car_leaves_out_the_plans_it_cannot_make(tmp_path):
    import re

    text = (SHIPPED / "specs/vehicles/default.toml").read_text()
    text = re.sub(r"(?m)^ratios = \[[^\]]*\]", "ratios = [3.455, 1.944, 1.286, 0.969]", text, count=1)
    (tmp_path / "four.toml").write_text(text.replace('name = "default"', 'name = "four"', 1))
    init_project(tmp_path / "p", vehicle=tmp_path / "four.toml", log=lambda _: None)
    root = tmp_path / "p"
    assert not (root / "controllers/settings/shift_4_5.toml").exists()
    assert (root / "controllers/settings/shift_3_4.toml").exists()
    for camp in ("ci", "default"):
        doc = tomllib.loads((root / f"verification/campaigns/{camp}.toml").read_text())
        assert all("shift_4_5" not in str(v) for v in doc["controllers"].values())
        for sw in doc["sweep"]:                           # every sweep runs what the campaign defines
            assert set(sw["controllers"]) <= set(doc["controllers"]), sw["name"]
            assert set(sw["scenarios"]) <= set(doc["scenarios"]), sw["name"]
            assert all(g <= 4 for g, _ in sw.get("points", [])), sw["name"]
        assert all(len(c["gain"]) == 4 for c in doc["controllers"].values()
                   if isinstance(c, dict) and isinstance(c.get("gain"), list))


def test_init_with_another_name_keeps_the_settings_tuned_for_the_car(tmp_path):
    init_project(tmp_path / "g", vehicle="c_segment_diesel", name="golf", log=lambda _: None)
    root = tmp_path / "g"
    lqr = tomllib.loads((root / "controllers/settings/lqr.toml").read_text())
    tuned = tomllib.loads((SHIPPED / "controllers/settings/lqr_c_segment_diesel.toml").read_text())
    assert lqr["lqr"] == tuned["lqr"] and lqr["design"]["name"] == "lqr_golf"
    ci = tomllib.loads((root / "verification/campaigns/ci.toml").read_text())
    assert ci["campaign"]["vehicle"] == "golf" and ci["controllers"]["lqr"] == "controllers/gains/lqr_golf.json"
    assert ci["controllers"]["damper"]["gain"] == 6.0                       # the damper tuned for this car


def _lqr_campaign(root: Path, gain: str) -> Path:
    (root / "verification/campaigns").mkdir(parents=True, exist_ok=True)
    camp = root / "verification/campaigns/c.toml"
    camp.write_text('[campaign]\nname = "c"\nseed = 1\nvehicle = "default"\nrequirements = ["default"]\n'
                    f'[controllers]\nlqr = "{gain}"\n'
                    '[scenarios.tip_in]\nfile = "tip_in_2nd"\nclass = "tip_in"\n'
                    '[[sweep]]\nname = "s"\ncontrollers = ["lqr"]\nscenarios = ["tip_in"]\n')
    return camp


def test_a_broken_settings_file_of_the_project_stops_verify_instead_of_being_skipped(tmp_path, monkeypatch):
    from drivesynth.synth import registry

    root = _project(tmp_path)
    monkeypatch.chdir(root)
    camp = _lqr_campaign(root, "controllers/gains/lqr_default.json")
    st = root / "controllers/settings/lqr.toml"
    st.parent.mkdir(parents=True)
    st.write_text((SHIPPED / "controllers/settings/lqr.toml").read_text().replace("[lqr]", "[lqr]\ntypo = 1", 1))
    with pytest.raises(SpecError) as e:                  # the project's settings come before the shipped ones
        registry.ensure_designs(camp, log=lambda _: None)
    assert "lqr.typo" in str(e.value) and str(st) in str(e.value)


def test_a_design_that_would_land_outside_the_project_is_refused(tmp_path, monkeypatch):
    from drivesynth.synth import registry

    root = _project(tmp_path)
    monkeypatch.chdir(root)
    camp = _lqr_campaign(root, "../../../elsewhere/lqr_x.json")        # relative to the campaign file
    with pytest.raises(InputError) as e:
        registry.ensure_designs(camp, log=lambda _: None)
    assert "lies outside the project" in str(e.value) and "drivesynth design lqr" in str(e.value)
    assert not (tmp_path / "elsewhere").exists()


def test_a_verification_in_a_project_names_no_path_of_this_machine(tmp_path, monkeypatch, capsys):
    root = _project(tmp_path)
    monkeypatch.chdir(root)
    (root / "verification/campaigns").mkdir(parents=True)
    (root / "verification/campaigns/one.toml").write_text(
        '[campaign]\nname = "one"\ndescription = "two controllers on a tip-in"\nseed = 3\nvehicle = "default"\n'
        'requirements = ["default"]\n'
        '[controllers]\ndamper = { kind = "damper", gain = 4.0 }\nlqr = "controllers/gains/lqr_default.json"\n'
        '[scenarios.tip_in]\nfile = "tip_in_2nd"\nclass = "tip_in"\n'
        '[[sweep]]\nname = "s"\ncontrollers = ["damper", "lqr"]\nscenarios = ["tip_in"]\n')
    assert main(["verify", "one"]) in (0, 1)
    capsys.readouterr()
    out = root / "reports" / "one"
    for name in ("summary.json", "index.html"):
        text = (out / name).read_text()
        assert str(tmp_path) not in text and str(SHIPPED) not in text, name
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"]["source"] == "verification/campaigns/one.toml"
    assert summary["campaign"]["vehicle"]["source"] == "specs/vehicles/default.toml"
    assert "drivesynth verify one --case " in (out / "index.html").read_text()


def test_check_reads_a_project_marker_and_the_car_it_names(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    init_project(tmp_path / "m", log=lambda _: None)
    assert main(["check", str(tmp_path / "m" / MARKER)]) == 0
    assert "project marker of m, vehicle m" in capsys.readouterr().out
    (tmp_path / "m" / MARKER).write_text('[project]\nvehicle = "nosuch"\n')
    line = _one_line_error(capsys, ["check", tmp_path / "m" / MARKER])
    assert "project.vehicle: no such vehicle file or name" in line
