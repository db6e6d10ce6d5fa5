"""Bad input through the real command line: one line naming the field and the fix, exit 2, nothing written.

Every case runs ``drivesynth.cli.main`` on files edited from the repository's own specs: a byte order
mark is accepted everywhere, pydantic's wording never reaches the user, every "not found" says where it
looked and what is there, and ``check`` refuses what ``verify`` refuses.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from drivesynth.cli import main
from drivesynth.spec.project import defaults_root

REPO = Path(__file__).resolve().parents[2]
SHIPPED = defaults_root()        # the defaults inside the package: what a name finds outside any project
VEHICLE = REPO / "specs" / "vehicles" / "default.toml"
SCENARIO = REPO / "specs" / "scenarios" / "tip_in_2nd.toml"
CAMPAIGN = REPO / "verification" / "campaigns" / "ci.toml"
REQUIREMENTS = REPO / "specs" / "requirements" / "default.toml"
SETTINGS = REPO / "controllers" / "settings"
GAINS = REPO / "controllers" / "gains"

#: pydantic's own phrases: none may reach the user.
PYDANTIC = ("Input should", "should have", "after validation", "Tuple", "Field required", "Extra inputs",
            "valid boolean", "unable to", "Value error")


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` with its size and modification time (to show nothing was written);
    symbolic links (to the repository's folders) are not followed."""
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            q = Path(root) / f
            if not q.is_symlink():
                out[str(q)] = (q.stat().st_size, q.stat().st_mtime_ns)
    return out


def run(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, tmp_path: Path, args, *needles: str) -> str:
    """Exit 2, one line on stderr holding every needle and no pydantic wording, nothing written in tmp_path."""
    before = snapshot(tmp_path)
    code, out, err = run(capsys, *args)
    lines = err.strip().splitlines()
    assert code == 2, (code, out, err)
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("drivesynth: error: ") and "; fix: " in line, line
    assert "Traceback" not in err
    for n in needles:
        assert n in line, (n, line)
    for phrase in PYDANTIC:
        assert phrase not in line, (phrase, line)
    assert snapshot(tmp_path) == before
    return line


def edited(tmp_path: Path, src: Path, *edits: tuple[str, str], name: str | None = None, bom: bool = False) -> Path:
    """A copy of ``src`` in tmp_path with each (old, new) replaced once.

    A campaign is copied to tmp_path/verification/campaigns/, beside links to the repository's other
    verification folders, so that what it names relative to its own folder is found as from the original.
    """
    text = src.read_text(encoding="utf-8")
    for old, new in edits:
        assert text.count(old) >= 1, (old, src)
        text = text.replace(old, new, 1)
    folder = tmp_path
    if src.parent == CAMPAIGN.parent:
        folder = tmp_path / "verification" / "campaigns"
        folder.mkdir(parents=True, exist_ok=True)
        for q in CAMPAIGN.parent.parent.iterdir():
            link = tmp_path / "verification" / q.name
            if q.is_dir() and q.name != "campaigns" and not link.exists():
                link.symlink_to(q, target_is_directory=True)
    p = folder / (name or src.name)
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8"))
    return p


# --------------------------------------------------------------------------
# 1. a UTF-8 byte order mark is accepted in every kind of input file
# --------------------------------------------------------------------------

BOM_FILES = [
    ("vehicle", VEHICLE, "vehicle"),
    ("scenario", SCENARIO, "scenario"),
    ("campaign", CAMPAIGN, "campaign"),
    ("requirements", REQUIREMENTS, "requirements"),
    ("lqr settings", SETTINGS / "lqr.toml", "lqr design settings"),
    ("mpc settings", SETTINGS / "mpc.toml", "mpc design settings"),
    ("shift settings", SETTINGS / "shift.toml", "shift design settings"),
    ("gain file", GAINS / "lqr_default.json", "lqr gain file"),
]


@pytest.mark.parametrize("src, kind", [b[1:] for b in BOM_FILES], ids=[b[0] for b in BOM_FILES])
def test_a_byte_order_mark_is_accepted(tmp_path, capsys, src, kind):
    p = edited(tmp_path, src, bom=True)
    assert p.read_bytes()[:3] == b"\xef\xbb\xbf"
    code, out, err = run(capsys, "check", p)
    assert code == 0, err
    assert out.startswith(f"{p}: ok ({kind}") and out.count("\n") == 1, out
    assert "error" not in err


def test_a_byte_order_mark_in_a_file_a_campaign_names(tmp_path, capsys):
    reqs = edited(tmp_path, REQUIREMENTS, bom=True, name="reqs.toml")
    scen = edited(tmp_path, SCENARIO, bom=True, name="scen.toml")
    camp = edited(tmp_path, CAMPAIGN, ('requirements = ["default"]', f'requirements = ["{reqs}"]'),
                  ('file = "tip_in_2nd"', f'file = "{scen}"'), bom=True)
    code, out, err = run(capsys, "check", camp)
    assert code == 0, err
    assert "ok (campaign" in out and "78 cases" in out


def test_a_byte_order_mark_does_not_hide_a_syntax_error(tmp_path, capsys):
    p = edited(tmp_path, VEHICLE, ("J_e = 0.15", "J_e = = 0.15"), bom=True)
    line_no = next(i for i, ln in enumerate(p.read_text(encoding="utf-8-sig").splitlines(), 1) if "J_e = =" in ln)
    refused(capsys, tmp_path, ["check", p], f"line {line_no}: TOML syntax error")


# --------------------------------------------------------------------------
# 2. pydantic's wording never reaches the user: every kind of field, every kind of mistake
# --------------------------------------------------------------------------

GRID = '"semi_axle.alpha_backlash" = [0.01, 0.04]'
WORDING = [
    # campaign: lists too short / too long / of fixed length, enums, aliases, dates, bools, extra keys
    ("grid_empty", CAMPAIGN, (GRID, '"semi_axle.alpha_backlash" = []'),
     'sweep[1].grid."semi_axle.alpha_backlash"', "must have at least one value, has none"),
    ("factor_empty", CAMPAIGN, (GRID, '"semi_axle.alpha_backlash" = { factor = [] }'),
     'sweep[1].grid."semi_axle.alpha_backlash".factor', "must have at least one value"),
    ("sweep_controllers_empty", CAMPAIGN, ('controllers = ["damper"]', "controllers = []"),
     "sweep[2].controllers", "must have at least one value, has none"),
    ("uniform_one", CAMPAIGN, ("uniform = [1100.0, 1450.0]", "uniform = [1100.0]"),
     'sweep[0].random."body.M_v".uniform', "must have exactly 2 values, has 1"),
    ("uniform_three", CAMPAIGN, ("uniform = [1100.0, 1450.0]", "uniform = [1100.0, 1300.0, 1450.0]"),
     'sweep[0].random."body.M_v".uniform', "must have exactly 2 values, has 3"),
    ("point_three", CAMPAIGN, ("points = [[2, 40.0]]", "points = [[2, 40.0, 1.0]]"),
     "sweep[1].points[0]", "must have exactly 2 values, has 3"),
    ("class_enum", CAMPAIGN, ('class = "tip_in"', 'class = "tipin"'),
     "scenarios.tip_in.class", "did you mean 'tip_in'?"),
    ("class_missing", CAMPAIGN, ('class = "tip_in"\n', ""),
     "scenarios.tip_in.class", "missing key"),
    ("seed_date", CAMPAIGN, ("seed = 20261213", "seed = 2026-12-13"),
     "campaign.seed", "must be an integer (got 2026-12-13)"),
    ("seed_bool", CAMPAIGN, ("seed = 20261213", "seed = true"), "campaign.seed", "must be an integer, not a boolean"),
    ("seed_negative", CAMPAIGN, ("seed = 20261213", "seed = -1"), "campaign.seed", "must be >= 0"),
    ("draws_range", CAMPAIGN, ("draws = 2", "draws = 0"), "sweep[0].draws", "must be >= 1"),
    ("delay_float", CAMPAIGN, ("delay = 1 ", "delay = 1.5 "), "sweep[2].sensors.delay", "must be an integer"),
    ("sensors_extra", CAMPAIGN, ("delay = 1 ", "delay = 1\nlag = 2 "), "sweep[2].sensors.lag", "unknown key"),
    ("relative_string", CAMPAIGN, ("relative = true", 'relative = "x"'),
     'sweep[0].random."semi_axle.alpha_backlash".relative', "must be true or false"),
    ("damper_gain_bool", CAMPAIGN, ("gain = 4.0", "gain = true"), "controllers.damper.gain", "must be a number"),
    ("damper_missing_gain", CAMPAIGN, ('{ kind = "damper", gain = 4.0 }', '{ kind = "damper" }'),
     "controllers.damper.gain", "missing key"),
    # requirements
    ("classes_empty", REQUIREMENTS, ('classes = ["tip_in", "tip_out", "tip_out_tip_in", "brake"]', "classes = []"),
     "requirement[2].classes", "must have at least one value"),
    ("nan_enum", REQUIREMENTS, ('min = 1.0\nrationale = "a case', 'min = 1.0\nnan = "skip"\nrationale = "a case'),
     "requirement[0].nan", "must be 'fail' or 'pass'"),
    ("max_string", REQUIREMENTS, ("max = 1e-6", 'max = "1e-6"'), "requirement[1].max", "must be a number"),
    # vehicle
    ("vehicle_extra", VEHICLE, ("J_e = 0.15", "J_e = 0.15\nJ_x = 1.0"), "engine.J_x", "unknown key"),
    ("vehicle_bool", VEHICLE, ("J_e = 0.15", "J_e = true"), "engine.J_e", "must be a number, not a boolean"),
    ("vehicle_string", VEHICLE, ("J_e = 0.15", 'J_e = "0.15"'), "engine.J_e", "must be a number"),
    ("vehicle_range", VEHICLE, ("stick_band = 1e-3", "stick_band = 0.5"), "clutch.stick_band", "must be < 0.1"),
    ("vehicle_int", VEHICLE, ("n_s = 2", "n_s = 2.5"), "clutch.n_s", "must be an integer"),
    ("vehicle_short", VEHICLE, ("friction_temperature = [20.0, 50.0, 80.0, 110.0]", "friction_temperature = []"),
     "engine.friction_temperature", "must have at least one value, has none"),
    # scenario
    ("clutch_enum", SCENARIO, ('clutch = "close"', 'clutch = "closed"'), "initial.clutch", "did you mean 'close'?"),
    ("input_list", SCENARIO, ("slope = 0.0", "slope = []"), "inputs.slope", "must be a number (a constant) or a table"),
    ("plant_number", SCENARIO, ("[scenario]", "plant = 3\n[scenario]"), "plant", "must be a table"),
    ("name_number", SCENARIO, ('name = "tip_in_2nd"', "name = 5"), "scenario.name", "must be a string"),
    # design settings
    ("lqr_gears_empty", SETTINGS / "lqr.toml", ("gears = [1, 2, 3, 4, 5]", "gears = []"),
     "design.gears", "must have at least one value, has none"),
    ("lqr_method_enum", SETTINGS / "lqr.toml", ('b_method = "lsq"', 'b_method = "lsqq"'),
     "design.b_method", "did you mean 'lsq'?"),
    ("mpc_bool_string", SETTINGS / "mpc.toml", ("polishing = false", 'polishing = "x"'),
     "osqp.polishing", "must be true or false"),
    ("mpc_bool_number", SETTINGS / "mpc.toml", ("\ntraverse = true", "\ntraverse = 1"),
     "backlash.traverse", "must be true or false"),
    ("mpc_horizon_range", SETTINGS / "mpc.toml", ("delay = 0 ", "delay = -1 "), "horizon.delay", "must be >= 0"),
    ("shift_gear_range", SETTINGS / "shift.toml", ("to_gear = 3", "to_gear = 9"), "condition.to_gear",
     "gear 9 is beyond the top gear of vehicle default (5 forward gears)"),
]


@pytest.mark.parametrize("msg, plain", [
    ("Tuple should have at least 1 item after validation, not 0", "must have at least one value, has 0"),
    ("List should have at most 3 items after validation, not 5", "must have at most 3 values, has 5"),
    ("Input should be a valid boolean, unable to interpret input", "must be a boolean, unable to interpret input"),
    ("Value error, the table is empty", "the table is empty"),
    ("Field required", "missing key"),
])
def test_pydantic_messages_without_a_description_are_reworded(msg, plain):
    from drivesynth.spec.messages import plain_wording

    assert plain_wording(msg) == plain


def test_a_requirements_file_without_requirements(tmp_path, capsys):
    p = tmp_path / "reqs.toml"
    p.write_text('requirement = []\n\n[requirements]\nname = "none"\ndescription = "no requirement"\n')
    refused(capsys, tmp_path, ["check", p], f"{p}: requirement: must have at least one value, has none",
            "fix: give the [[requirement]] entries as a list of at least one value")


@pytest.mark.parametrize("src, edit, key, phrase", [w[1:] for w in WORDING], ids=[w[0] for w in WORDING])
def test_every_mistake_is_told_in_the_products_words(tmp_path, capsys, src, edit, key, phrase):
    p = edited(tmp_path, src, edit)
    line = refused(capsys, tmp_path, ["check", p], f"{p}: {key}: ", phrase)
    assert line.count(": ") >= 3     # file: key: what (got ...); fix: ...


# --------------------------------------------------------------------------
# 3. every "not found" says where it looked and what is there
# --------------------------------------------------------------------------

SCENARIO_NAMES = sorted(p.stem for p in (REPO / "specs" / "scenarios").glob("*.toml"))


def test_scenario_folder_lists_its_files_and_the_scenario_names(tmp_path, capsys):
    folder = tmp_path / "runs"
    folder.mkdir()
    (folder / "a.toml").write_text("")
    out = tmp_path / "x.csv"
    line = refused(capsys, tmp_path, ["simulate", "--scenario", folder, "--out", out],
                   "is a folder, not a scenario file", f"folder {folder} holds a.toml",
                   ", ".join(SCENARIO_NAMES))
    assert "(none found)" not in line
    assert not out.exists()


def test_scenario_in_a_missing_folder(tmp_path, capsys):
    line = refused(capsys, tmp_path, ["simulate", "--scenario", tmp_path / "nope" / "tip_in_2nd.toml"],
                   f"folder {tmp_path / 'nope'} does not exist", "specs/scenarios holds", "tip_in_2nd")
    assert "(none found)" not in line


def test_misspelt_scenario_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(capsys, tmp_path, ["simulate", "--scenario", "tip_in_2n"],
            f"looked for {tmp_path / 'tip_in_2n'} and {tmp_path / 'specs' / 'scenarios' / 'tip_in_2n.toml'} and "
            f"{SHIPPED / 'specs' / 'scenarios' / 'tip_in_2n.toml'}",
            "did you mean tip_in_2nd?", ", ".join(SCENARIO_NAMES))


def test_misspelt_campaign_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    refused(capsys, tmp_path, ["verify", "cii", "--out", tmp_path / "out"],
            "no such campaign file or campaign name", "did you mean ci?",
            f"folder {SHIPPED / 'verification' / 'campaigns'} holds c_segment_diesel_ci, ci, default, shift_clutch "
            "(shipped with drivesynth)")


def test_missing_spec_file_lists_its_folder(tmp_path, capsys):
    (tmp_path / "vehicle.toml").write_text("")
    (tmp_path / "notes.txt").write_text("")
    refused(capsys, tmp_path, ["check", tmp_path / "vehicle.tom1"], "file not found",
            f"folder {tmp_path} holds no .tom1 file")
    line = refused(capsys, tmp_path, ["check", tmp_path / "vehicel.toml"], "file not found",
                   "did you mean vehicle.toml?", f"folder {tmp_path} holds vehicle.toml")
    assert "notes.txt" not in line


def test_empty_folder_is_said_to_be_empty(tmp_path, capsys):
    refused(capsys, tmp_path, ["check", tmp_path / "a.toml"], f"folder {tmp_path} holds no .toml file")


def test_missing_gain_file_lists_the_gain_files(tmp_path, capsys):
    camp = edited(tmp_path, CAMPAIGN, ("controllers/gains/lqr_default.json", "controllers/gains/lqr_defualt.json"))
    refused(capsys, tmp_path, ["check", camp], "controllers.lqr: gain file not found",
            f"looked for {camp.parent / 'controllers/gains/lqr_defualt.json'} and "
            f"{REPO / 'controllers/gains/lqr_defualt.json'}",
            "did you mean lqr_default.json?", "lqr_default.json, mpc_c_segment_diesel.json, mpc_default.json")


def test_not_found_of_a_file_a_campaign_names(tmp_path):
    from drivesynth.spec.names import not_found

    rel = Path("specs") / "scenarios"
    where, fix = not_found("tip_in_2n", tmp_path, [REPO], "scenario", rel)
    assert where == (f"looked for {tmp_path / 'tip_in_2n'} and {REPO / 'tip_in_2n'} and "
                     f"{REPO / rel / 'tip_in_2n.toml'}")
    assert fix.startswith("did you mean tip_in_2nd? give a scenario name (folder ")
    assert ", ".join(SCENARIO_NAMES) in fix
    where, fix = not_found("specs/vehicles/defualt.toml", tmp_path, [REPO], "vehicle")
    assert f"and {REPO / 'specs/vehicles/defualt.toml'}" in where
    assert f"did you mean default.toml? check the path (folder {REPO / 'specs/vehicles'} holds " in fix
    assert "default.toml" in fix.split(" holds ")[1]
    (tmp_path / "empty").mkdir()
    _, fix = not_found("empty/x.toml", tmp_path, [], "vehicle")
    assert f"folder {tmp_path / 'empty'} holds no .toml file" in fix


# --------------------------------------------------------------------------
# 4. check refuses what verify refuses
# --------------------------------------------------------------------------


def _reqs_with_unknown_index(tmp_path: Path) -> Path:
    return edited(tmp_path, REQUIREMENTS, ('index = "energy_residual"', 'index = "energy_residul"'), name="reqs.toml")


def test_check_refuses_an_unknown_index_like_verify(tmp_path, capsys):
    reqs = _reqs_with_unknown_index(tmp_path)
    line = refused(capsys, tmp_path, ["check", reqs], "requirement[1].index: unknown index",
                   "did you mean energy_residual?")
    camp = edited(tmp_path, CAMPAIGN, ('requirements = ["default"]', f'requirements = ["{reqs}"]'))
    assert refused(capsys, tmp_path, ["check", camp]) == line
    assert refused(capsys, tmp_path, ["verify", camp, "--out", tmp_path / "out"]) == line


def test_check_refuses_a_campaign_over_the_cap_like_verify(tmp_path, capsys):
    camp = edited(tmp_path, CAMPAIGN, ('points = [[2, 40.0]]\n\n[sweep.grid]', 'points = [[2, 40.0]]\ndraws = 60000\n\n'
                                       '[sweep.grid]'))
    # sweep backlash: 4 controllers x 1 scenario x 1 point x 2 grid points x 60000 draws
    line = refused(capsys, tmp_path, ["check", camp], "480,0", "more than the cap of 200,000", "--max-cases")
    assert refused(capsys, tmp_path, ["verify", camp, "--out", tmp_path / "out"]) == line
    ci = refused(capsys, tmp_path, ["check", CAMPAIGN, "--max-cases", "50"], "expands to 78 cases",
                 "more than the cap of 50")
    assert refused(capsys, tmp_path, ["verify", CAMPAIGN, "--max-cases", "50", "--out", tmp_path / "out"]) == ci


def _gain(tmp_path: Path, change, name: str = "lqr_x.json") -> Path:
    d = json.loads((GAINS / "lqr_default.json").read_text())
    change(d)
    p = tmp_path / name
    p.write_text(json.dumps(d))
    return p


BAD_GAINS = [
    ("u_min_above_u_max", lambda d: d.update(u_min=200.0), "u_min 200.0 is not below u_max 145.0"),
    ("nan_gain", lambda d: d["gears"]["2"]["controller"]["A"][0].__setitem__(0, math.nan),
     "gear 2 A holds a non-finite number"),
    ("short_row", lambda d: d["gears"]["3"]["controller"]["B"].pop(),
     "gear 3 B has shape [4, 4], expected [5, 4]"),
    ("curve_decreasing", lambda d: d["u_max_curve"][0].reverse(), "u_max_curve must be"),
    ("dt_zero", lambda d: d.update(dt=0.0), "has dt = 0.0"),
]


@pytest.mark.parametrize("change, needle", [b[1:] for b in BAD_GAINS], ids=[b[0] for b in BAD_GAINS])
def test_check_refuses_a_bad_gain_file_like_a_campaign(tmp_path, capsys, change, needle):
    gain = _gain(tmp_path, change)
    line = refused(capsys, tmp_path, ["check", gain], needle)
    assert line.startswith(f"drivesynth: error: {gain}: ")
    camp = edited(tmp_path, CAMPAIGN, ('"controllers/gains/lqr_default.json"', f'"{gain}"'))
    via_campaign = refused(capsys, tmp_path, ["check", camp], needle, "controllers.lqr")
    assert refused(capsys, tmp_path, ["verify", camp, "--out", tmp_path / "out"]) == via_campaign


def test_check_refuses_a_plain_gain_file_with_inconsistent_matrices(tmp_path, capsys):
    p = tmp_path / "plain.json"
    p.write_text(json.dumps({"A": [[0.0, 0.0]], "B": [[0.0, 0.0, 0.0]], "C": [[0.0]], "D": [[0.0, 0.0, 0.0]],
                             "dt": 0.01}))
    refused(capsys, tmp_path, ["check", p], "inconsistent matrices", "A is n x n")


def test_check_builds_a_plan_controller(tmp_path, capsys):
    gain = tmp_path / "shift_x.json"
    d = json.loads((GAINS / "shift_default.json").read_text())
    code, out, err = run(capsys, "check", GAINS / "shift_default.json")
    assert code == 0 and "ok (shift gain file" in out, err
    del d["hold"]
    gain.write_text(json.dumps(d))
    refused(capsys, tmp_path, ["check", gain], f"{gain}: (file): gain file {gain} lacks hold")
    camp = edited(tmp_path, CAMPAIGN, ('shift = "controllers/gains/shift_default.json"', f'shift = "{gain}"'))
    assert refused(capsys, tmp_path, ["verify", camp, "--out", tmp_path / "out"], "controllers.shift: gain file",
                   "lacks hold")
    del d["tracking"]["K_twist"]
    d["hold"] = {}
    gain.write_text(json.dumps(d))
    refused(capsys, tmp_path, ["check", gain], f"{gain}: tracking.K_twist is missing",
            "re-run the design (drivesynth design shift)")
    d["tracking"]["K_twist"] = json.loads((GAINS / "shift_default.json").read_text())["tracking"]["K_twist"]
    del d["schedule"]
    gain.write_text(json.dumps(d))
    refused(capsys, tmp_path, ["check", gain], f"{gain}: schedule is missing",
            "re-run the design (drivesynth design shift)")


def test_check_of_a_gain_file_for_another_vehicle(tmp_path, capsys):
    gain = _gain(tmp_path, lambda d: d["vehicle"].update(spec_hash="0" * 64))
    code, out, err = run(capsys, "check", gain)
    assert code == 0 and "ok (lqr gain file" in out
    assert err.startswith("drivesynth: warning: vehicle.spec_hash: ") and "not the default vehicle" in err
    refused(capsys, tmp_path, ["check", gain, "--vehicle", VEHICLE], "was designed for another vehicle")


def test_check_of_a_broken_settings_file(tmp_path, capsys):
    p = edited(tmp_path, SETTINGS / "shift_1_2.toml", ("speed_kmh = 15.0", "speed_kmh = -15.0"))
    refused(capsys, tmp_path, ["check", p], f"{p}: condition.speed_kmh: ")


def test_check_of_a_scenario_applies_it_to_the_vehicle(tmp_path, capsys):
    p = edited(tmp_path, SCENARIO, ("t_engine = 90.0         # degC", 't_engine = 90.0\n[plant]\n'
                                    'overrides = { "body.M_vv" = 1300.0 }'))
    refused(capsys, tmp_path, ["check", p], 'plant.overrides."body.M_vv": unknown key')
