"""The drivesynth command line, run as a subprocess from the repository root."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivesynth.models.detailed import layout as L

REPO = Path(__file__).resolve().parents[1]
DEFAULT_VEHICLE = REPO / "specs" / "vehicles" / "default.toml"
FSM_COLUMNS = ["clutch", "clutch_springs", "suspension", "gearbox", "backlash", "tire"]


def cli(*args, timeout=180):
    return subprocess.run([sys.executable, "-m", "drivesynth.cli", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def assert_input_error(p, *needles):
    """Exit 2, nothing on stdout, exactly one line on stderr mentioning every needle."""
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert "Traceback" not in p.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _vehicle_text():
    return DEFAULT_VEHICLE.read_text()


# ---------------------------------------------------------------------------
# info / check
# ---------------------------------------------------------------------------


def test_info_json_counts():
    p = cli("info", "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    assert d["H_M"]["continuous_states"] == 12
    assert d["H_M"]["discrete_states"] == 6048
    assert [s["name"] for s in d["H_M"]["states"]] == list(L.STATE_NAMES)
    assert [f["name"] for f in d["H_M"]["fsms"]] == FSM_COLUMNS
    assert d["vehicle"]["name"] == "default"


def test_info_text():
    p = cli("info")
    assert p.returncode == 0, p.stderr
    assert "12 continuous states" in p.stdout and "6048 discrete states" in p.stdout


def test_check_default_vehicle_and_scenario():
    p = cli("check", DEFAULT_VEHICLE, REPO / "specs" / "scenarios" / "tip_in_2nd.toml")
    assert p.returncode == 0, p.stderr
    assert p.stderr == ""
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 2 and all(": ok (" in ln for ln in lines)


def test_check_negative_inertia(tmp_path):
    bad = tmp_path / "neg.toml"
    text = _vehicle_text()
    new = re.sub(r"(?m)^J_e = [0-9.]+", "J_e = -0.15", text)
    assert new != text
    bad.write_text(new)
    assert_input_error(cli("check", bad), "engine.J_e", str(bad))


def test_check_unknown_key(tmp_path):
    bad = tmp_path / "unknown.toml"
    bad.write_text(_vehicle_text().replace("[engine]\n", "[engine]\nJ_flywheel = 0.1\n", 1))
    assert_input_error(cli("check", bad), "engine.J_flywheel", "unknown key")


def test_check_missing_file(tmp_path):
    missing = tmp_path / "nope.toml"
    assert_input_error(cli("check", missing), str(missing))
    assert not missing.exists()


def test_check_bad_scenario_key(tmp_path):
    bad = tmp_path / "scen.toml"
    text = (REPO / "specs" / "scenarios" / "tip_in_2nd.toml").read_text()
    bad.write_text(re.sub(r"(?m)^duration = [0-9.]+", "duration = -5.0", text))
    assert_input_error(cli("check", bad), "scenario.duration")


# ---------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def sim_outputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_sim")
    out, ev, plot = d / "x.csv", d / "e.csv", d / "p.png"
    p = cli("simulate", "--scenario", "tip_in_2nd", "--out", out, "--events", ev, "--plot", plot)
    return d, p, out, ev, plot


def test_simulate_writes_files(sim_outputs):
    d, p, out, ev, plot = sim_outputs
    assert p.returncode == 0, p.stderr
    for f in (out, ev, plot):
        assert f.is_file() and f.stat().st_size > 0, f
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # no temporary files left behind
    assert sorted(x.name for x in d.iterdir()) == sorted(["x.csv", "e.csv", "p.png"])
    assert "tip_in_2nd" in p.stdout


def test_simulate_csv_columns(sim_outputs):
    _, _, out, ev, _ = sim_outputs
    df = pd.read_csv(out)
    for col in ("time[s]", "omega_e[rad/s]", "a_vehicle[m/s^2]", "omega_vehicle[rad/s]", "v_vehicle_kmh[km/h]"):
        assert col in df.columns, col
    for col in FSM_COLUMNS:
        assert col in df.columns
        assert df[col].dtype.kind == "i", (col, df[col].dtype)
        assert set(df[col].unique()) <= set(L.fsm_states(5)[col]), col      # the default car: five gears
    # 5 s at 1 ms, from 0 to 5 inclusive
    assert len(df) == 5001
    np.testing.assert_allclose(df["time[s]"], np.arange(5001) * 1e-3, atol=1e-9)
    assert (df["gearbox"] == 2).all() and (df["clutch"] == L.CLUTCH_CLOSE).all()
    # tip-in: the car accelerates harder after 1 s than before
    a = df["a_vehicle[m/s^2]"].to_numpy()
    t = df["time[s]"].to_numpy()
    assert a[(t > 2) & (t < 5)].mean() > a[t < 1].mean() + 0.5
    evd = pd.read_csv(ev)
    assert list(evd.columns) == ["time[s]", "fsm", "from", "to", "from_id", "to_id", "value"]
    assert (evd["fsm"] == "backlash").any()


def test_simulate_csv_matches_library(sim_outputs):
    from drivesynth.sim.simulate import simulate
    from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path

    _, _, out, _, _ = sim_outputs
    df = pd.read_csv(out)
    res = simulate(load_vehicle(default_vehicle_path()), load_scenario(scenario_path("tip_in_2nd")))
    np.testing.assert_allclose(df["omega_e[rad/s]"], res["omega_e"], rtol=1e-9)
    np.testing.assert_array_equal(df["backlash"], res["backlash"])


def test_simulate_mat_output(tmp_path):
    import scipy.io

    out = tmp_path / "x.mat"
    p = cli("simulate", "--scenario", "tip_in_2nd", "--out", out)
    assert p.returncode == 0, p.stderr
    m = scipy.io.loadmat(out)
    for k in ("time", "omega_e", "a_vehicle", "clutch", "backlash", "events"):
        assert k in m, k
    n = np.ravel(m["time"]).size
    assert n == 5001
    assert np.ravel(m["omega_e"]).size == n
    assert m["events"].shape[1] == 5
    assert sorted(x.name for x in tmp_path.iterdir()) == ["x.mat"]


def test_simulate_json_summary():
    p = cli("simulate", "--scenario", "launch_1st", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    assert s["scenario"] == "launch_1st" and s["counters"]["status"] == "ok"
    assert s["energy"]["relative"] < 1e-6
    assert s["clutch_power"]["slip_loss_J"] > 0


@pytest.mark.parametrize("args,needle", [
    (["--out", "{d}/x.txt"], "--out"),
    (["--out", "{d}/x.csv", "--events", "{d}/e.mat"], "--events"),
    (["--out", "{d}/x.csv", "--plot", "{d}/p.jpg"], "--plot"),
    (["--out", "{d}/missing_dir/x.csv", "--events", "{d}/e.csv"], "missing_dir"),
])
def test_simulate_bad_output_paths_create_nothing(tmp_path, args, needle):
    args = [a.format(d=tmp_path) for a in args]
    p = cli("simulate", "--scenario", "tip_in_2nd", *args)
    assert_input_error(p, needle)
    assert list(tmp_path.iterdir()) == []


def test_invalid_scenario_leaves_existing_output_untouched(tmp_path):
    out = tmp_path / "x.csv"
    ev = tmp_path / "e.csv"
    out.write_text("previous results\n")
    bad = tmp_path / "bad.toml"
    text = (REPO / "specs" / "scenarios" / "tip_in_2nd.toml").read_text()
    bad.write_text(text.replace("[inputs]\n", "[inputs]\nT_engine = 90.0\n", 1))
    p = cli("simulate", "--scenario", bad, "--out", out, "--events", ev)
    assert_input_error(p, "inputs.T_engine")
    assert out.read_text() == "previous results\n"
    assert not ev.exists()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.toml", "x.csv"]


def test_unknown_scenario_name(tmp_path):
    out = tmp_path / "x.csv"
    p = cli("simulate", "--scenario", "no_such_scenario", "--out", out)
    assert_input_error(p, "no_such_scenario")
    assert not out.exists()


def test_bad_vehicle_for_simulate(tmp_path):
    bad = tmp_path / "veh.toml"
    bad.write_text(re.sub(r"(?m)^J_e = [0-9.]+", "J_e = -0.15", _vehicle_text()))
    out = tmp_path / "x.csv"
    p = cli("simulate", "--vehicle", bad, "--scenario", "tip_in_2nd", "--out", out)
    assert_input_error(p, "engine.J_e")
    assert not out.exists()


def test_output_file_permissions_follow_umask(sim_outputs):
    import os

    _, p, out, ev, _ = sim_outputs
    assert p.returncode == 0
    mask = os.umask(0)
    os.umask(mask)
    expected = 0o666 & ~mask
    assert out.stat().st_mode & 0o777 == expected
    assert ev.stat().st_mode & 0o777 == expected
