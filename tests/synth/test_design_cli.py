"""``drivesynth design ...`` and controllers/design_lqr.py: files, --json, exit codes, nothing written on errors."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from drivesynth import cli
from drivesynth.base.errors import InputError
from drivesynth.spec import default_vehicle_path, load_campaign, load_scenario, load_vehicle, scenario_path
from drivesynth.spec.project import MARKER, defaults_root
from drivesynth.synth import gains
from drivesynth.synth import registry as scli

ROOT = defaults_root()
REPO = Path(__file__).resolve().parents[2]     # the design scripts live in the repository
SETTINGS = ROOT / "controllers" / "settings" / "lqr.toml"


def _run(argv, capsys):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_design_lqr_writes_gain_file_and_header_and_json_has_the_matrices(tmp_path, capsys):
    out = tmp_path / "g.json"
    code, stdout, err = _run(["design", "lqr", "--out", str(out), "--json"], capsys)
    assert code == 0, err
    assert out.is_file() and out.with_suffix(".h").is_file()
    d = json.loads(stdout)
    assert sorted(d["gears"]) == ["1", "2", "3", "4", "5"]
    for _g, m in d["gears"].items():
        A, B, Q, R, K = (np.array(m[k], float) for k in ("A", "B", "Q", "R", "K"))
        assert A.shape == (3, 3) and B.shape == (3, 1) and Q.shape == (3, 3) and R.shape == (1, 1)
        P = sla.solve_discrete_are(A, B, Q, R)        # anyone can check K from what is printed
        np.testing.assert_allclose(K, np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), rtol=1e-7)
    data = gains.read_gain_file(out)
    assert data["kind"] == "lqr" and data["vehicle"]["spec_hash"] == load_vehicle(default_vehicle_path()).spec_hash


def test_cli_twice_and_script_give_byte_identical_files(tmp_path, capsys):
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    assert _run(["design", "lqr", "--out", str(a)], capsys)[0] == 0
    assert _run(["design", "lqr", "--out", str(b), "--settings", str(SETTINGS)], capsys)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    assert a.with_suffix(".h").read_bytes() == b.with_suffix(".h").read_bytes()
    # the design script, in another process
    r = subprocess.run([sys.executable, str(REPO / "controllers" / "design_lqr.py"), "--out", str(c)],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert c.read_bytes() == a.read_bytes()
    assert c.with_suffix(".h").read_bytes() == a.with_suffix(".h").read_bytes()


@pytest.mark.parametrize("case", ["unknown_key", "bad_value", "missing_settings", "missing_vehicle",
                                  "bad_out_suffix", "missing_out_folder", "infeasible_limit"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, case):
    out = tmp_path / "g.json"
    argv = ["design", "lqr", "--out", str(out)]
    text = SETTINGS.read_text()
    s = tmp_path / "s.toml"
    if case == "unknown_key":
        s.write_text(text.replace("torque_max =", "torque_mx ="))
        argv += ["--settings", str(s)]
        expect = "lqr.torque_mx: unknown key"
    elif case == "bad_value":
        s.write_text(text.replace("sigma_omega_e = 0.05", "sigma_omega_e = -0.05"))
        argv += ["--settings", str(s)]
        expect = "kalman.sigma_omega_e: must be > 0"
    elif case == "missing_settings":
        argv += ["--settings", str(tmp_path / "nope.toml")]
        expect = "file not found"
    elif case == "missing_vehicle":
        argv += ["--vehicle", str(tmp_path / "nope.toml")]
        expect = "file not found"
    elif case == "bad_out_suffix":
        out = tmp_path / "g.txt"
        argv[3] = str(out)
        expect = "unknown file type"
    elif case == "missing_out_folder":
        out = tmp_path / "no" / "g.json"
        argv[3] = str(out)
        expect = "does not exist"
    else:
        s.write_text(text.replace('u_max = "full_load_curve"', "u_max = 400.0"))
        argv += ["--settings", str(s)]
        expect = "limits.u_max"
    code, stdout, err = _run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("drivesynth: error:") and expect in lines[0] and "fix:" in lines[0]
    assert not out.exists() and not out.with_suffix(".h").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) in ([], ["s.toml"])


def test_script_exit_code_on_bad_settings(tmp_path):
    s = tmp_path / "s.toml"
    s.write_text(SETTINGS.read_text().replace("[kalman]", "[kalman]\nsigma_typo = 1.0"))
    out = tmp_path / "g.json"
    r = subprocess.run([sys.executable, str(REPO / "controllers" / "design_lqr.py"), "--settings", str(s),
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2
    assert "kalman.sigma_typo: unknown key" in r.stderr and not out.exists()


def test_usage_errors_exit_2(capsys):
    for argv in (["design"], ["design", "pid"], ["design", "lqr", "--bogus"]):
        with pytest.raises(SystemExit) as ei:
            cli.main(argv)
        assert ei.value.code == 2
    capsys.readouterr()


def test_mpc_design_through_the_cli_matches_the_committed_gain_file(tmp_path, capsys):
    """The real MPC design, through the design verb: the same bytes as controllers/gains (no mocks)."""
    out = tmp_path / "mpc.json"
    code, stdout, err = _run(["design", "mpc", "--out", str(out), "--json"], capsys)
    assert code == 0, err
    assert json.loads(stdout)["kind"] == "mpc"
    assert out.read_bytes() == (ROOT / "controllers" / "gains" / "mpc_default.json").read_bytes()
    with pytest.raises(InputError, match="only the lqr design writes a C header"):
        scli.run_design("mpc", out=tmp_path / "m.json", header=tmp_path / "m.h")


def test_controller_for_run(tmp_path, capsys):
    veh = load_vehicle(default_vehicle_path())
    out = tmp_path / "g.json"
    assert _run(["design", "lqr", "--out", str(out)], capsys)[0] == 0
    scen = load_scenario(scenario_path("tip_in_2nd"))
    c = scli.controller_for_run(out, veh, scen)
    assert c.x0[1] > 100.0 and c.x0[2] > 10.0          # the filter starts at the measured speeds
    data = json.loads(out.read_text())
    data["vehicle"]["spec_hash"] = "f" * 64
    other = tmp_path / "other.json"
    gains.write_gain_file(other, data)
    with pytest.raises(InputError, match="designed for vehicle"):
        scli.controller_for_run(other, veh, scen)


def test_top_level_cli_has_the_design_verb_when_wired(tmp_path, capsys):
    from drivesynth import cli as top

    try:
        top.build_parser().parse_args(["design", "lqr", "--out", "x.json"])
    except SystemExit:
        pytest.skip("drivesynth.cli does not wire the design verbs yet")
    out = tmp_path / "g.json"
    assert top.main(["design", "lqr", "--out", str(out)]) == 0
    assert top.main(["design", "lqr", "--out", str(tmp_path / "x.txt")]) == 2
    capsys.readouterr()
    assert out.is_file()


def _project(tmp_path: Path, campaign: str, gain_files=(), settings_files=()) -> Path:
    """A project of the default car in ``tmp_path/proj``: copies of the shipped gain files (with their C headers)
    and settings files named, and ``campaign`` (the body after ``[campaign]``) as its main job."""
    root = tmp_path / "proj"
    for sub in ("controllers/gains", "controllers/settings", "verification/campaigns"):
        (root / sub).mkdir(parents=True)
    (root / MARKER).write_text('[project]\nname = "proj"\nvehicle = "default"\n')
    for name in gain_files:
        for src in (ROOT / "controllers" / "gains" / name, (ROOT / "controllers" / "gains" / name).with_suffix(".h")):
            if src.is_file():
                shutil.copyfile(src, root / "controllers" / "gains" / src.name)
    for name in settings_files:
        shutil.copyfile(ROOT / "controllers" / "settings" / name, root / "controllers" / "settings" / name)
    (root / "verification" / "campaigns" / "default.toml").write_text(
        '[campaign]\nname = "default"\ndescription = "the main job"\nseed = 1\nvehicle = "default"\n'
        'requirements = ["default"]\n' + campaign)
    return root


def _shipped_bytes(*rel) -> dict:
    return {r: (ROOT / r).read_bytes() for r in rel if (ROOT / r).is_file()}


def test_main_job_redesigns_a_stale_default_gain_file_and_loads_an_up_to_date_one(tmp_path, monkeypatch):
    """drivesynth verify (no campaign) designs the default controllers, or loads them when up to date."""
    from drivesynth.spec import campaign_path
    from drivesynth.synth.registry import default_out, ensure_designs, stale_reason

    root = _project(tmp_path, '[controllers]\nlqr = "controllers/gains/lqr_default.json"\n'
                              '[scenarios.tip_in]\nfile = "tip_in_2nd"\nclass = "tip_in"\n'
                              '[[sweep]]\nname = "s"\ncontrollers = ["lqr"]\nscenarios = ["tip_in"]\n',
                    gain_files=["lqr_default.json"])
    monkeypatch.chdir(root)
    shipped = _shipped_bytes("controllers/gains/lqr_default.json", "controllers/gains/lqr_default.h")
    main_job = campaign_path(None)
    assert main_job.resolve() == (root / "verification/campaigns/default.toml").resolve()
    load_campaign(main_job)                                                # a campaign that runs as it is
    path = root / "controllers" / "gains" / "lqr_default.json"
    assert default_out("lqr").resolve() == path.resolve()                  # the project's default gain file
    original = path.read_bytes()
    logs = []
    assert stale_reason(path) is None
    assert ensure_designs(main_job, log=logs.append) == []                # up to date: loaded as is
    data = json.loads(original)
    data["vehicle"]["spec_hash"] = "0" * 64                                # as if the vehicle spec changed
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    assert "another vehicle" in stale_reason(path)
    written = ensure_designs(main_job, log=logs.append)
    assert path.resolve() in [Path(p).resolve() for p in written] and any("designing it again" in m for m in logs)
    assert path.read_bytes() == original == shipped["controllers/gains/lqr_default.json"]   # deterministic
    assert path.with_suffix(".h").read_bytes() == shipped["controllers/gains/lqr_default.h"]
    assert stale_reason(path) is None
    assert _shipped_bytes(*shipped) == shipped                             # the shipped files are untouched


def test_main_job_redesigns_a_stale_gain_file_from_its_same_name_settings(tmp_path, monkeypatch):
    """controllers/gains/shift_3_4.json is designed from controllers/settings/shift_3_4.toml: when that file
    no longer matches the gain file (here: the gain file's recorded settings edited), the main job designs
    it again from it, deterministically."""
    from drivesynth.spec import campaign_path
    from drivesynth.synth.registry import ensure_designs, stale_reason

    root = _project(tmp_path, '[controllers]\nopen_loop = "open_loop"\nshift_3_4 = "controllers/gains/shift_3_4.json"\n'
                              '[scenarios.plan_shift_3_4]\nplan = "controllers/gains/shift_3_4.json"\n'
                              'class = "upshift"\n[[sweep]]\nname = "s"\ncontrollers = ["open_loop", "shift_3_4"]\n'
                              'scenarios = ["plan_shift_3_4"]\n',
                    gain_files=["shift_3_4.json"], settings_files=["shift_3_4.toml"])
    monkeypatch.chdir(root)
    shipped = _shipped_bytes("controllers/gains/shift_3_4.json", "controllers/settings/shift_3_4.toml")
    main_job = campaign_path(None)
    load_campaign(main_job)
    path = root / "controllers" / "gains" / "shift_3_4.json"
    settings = root / "controllers" / "settings" / "shift_3_4.toml"
    original = path.read_bytes()
    assert stale_reason(path, settings=settings) is None
    data = json.loads(original)
    assert data["settings"]["condition"]["from_gear"] == 3 and data["settings"]["condition"]["to_gear"] == 4
    data["settings"]["condition"]["speed_kmh"] = 55.0                       # as if the settings file changed
    logs = []
    path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
    assert "settings changed" in stale_reason(path, settings=settings)
    written = ensure_designs(main_job, log=logs.append)
    assert [Path(p).resolve() for p in written] == [path.resolve()] and any("shift_3_4.json" in m for m in logs), \
        (written, logs)
    assert path.read_bytes() == original == shipped["controllers/gains/shift_3_4.json"]
    assert stale_reason(path, settings=settings) is None
    assert _shipped_bytes(*shipped) == shipped                             # the shipped files are untouched


def test_settings_kind_names_the_design_a_settings_file_is_for():
    """A missing controllers/gains/NAME.json is designed from controllers/settings/NAME.toml: the kind comes
    from which settings model accepts the file."""
    from drivesynth.synth.registry import settings_kind

    st = ROOT / "controllers" / "settings"
    assert settings_kind(st / "shift_3_4.toml") == "shift"
    assert settings_kind(st / "launch_slope_6.toml") == "launch"
    assert settings_kind(st / "lqr.toml") == "lqr"
    assert settings_kind(ROOT / "specs" / "vehicles" / "default.toml") is None
