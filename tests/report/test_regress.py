"""drivesynth regress: directions, tolerances, exit codes; a worsened controller gain fails it."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest

from drivesynth.cli import main
from drivesynth.report.regress import compare_summaries, directions, load_summary
from drivesynth.verify.run import verify_campaign

ROOT = Path(__file__).resolve().parents[2]

CAMPAIGN = """
[campaign]
name = "tiny"
description = "two cases: open loop and the damper on a tip-out -> tip-in"
seed = 7
vehicle = "default"
requirements = ["default"]

[controllers]
open_loop = "open_loop"
damper = {{ kind = "damper", gain = {gain} }}

[scenarios.tip_out_tip_in]
file = "tip_out_tip_in_2nd"
class = "tip_out_tip_in"

[[sweep]]
name = "tips"
controllers = ["open_loop", "damper"]
scenarios = ["tip_out_tip_in"]
points = [[2, 40.0]]
"""


def run_tiny(d: Path, gain: float) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    camp = d / "tiny.toml"
    camp.write_text(CAMPAIGN.format(gain=gain))
    verify_campaign(camp, out=d / "out", workers=1, progress=False)
    return d / "out" / "summary.json"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("regress")
    return {"good": run_tiny(base / "good", 4.0), "again": run_tiny(base / "again", 4.0),
            "worse": run_tiny(base / "worse", 2.0)}


def test_worsened_gain_fails(runs, capsys):
    rc = main(["regress", str(runs["good"]), str(runs["worse"])])
    out = capsys.readouterr().out
    assert rc == 1
    assert "FAIL" in out
    # the table names the worsened indices (lower is better for all of them)
    for name in ("first_shuffle_pp", "event_peak_jerk", "bl_max_impact_speed"):
        assert any(name in line and "REGRESSED" in line for line in out.splitlines()), name


def test_identical_rerun_passes(runs, capsys):
    rc = main(["regress", str(runs["good"]), str(runs["again"])])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "PASS: 0 regressed" in out


def test_better_gain_is_an_improvement_not_a_regression(runs, capsys):
    # going from the weak damper (2.0) to the good one (4.0): lower jerk and shuffle are improvements
    rc = main(["regress", str(runs["worse"]), str(runs["good"]), "--rtol", "0.02"])
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert any("first_shuffle_pp" in ln and ln.strip().startswith("improved") for ln in lines)
    assert not any("first_shuffle_pp" in ln and "REGRESSED" in ln for ln in lines)
    assert rc in (0, 1)          # rise time gets slower with more damping: may legitimately regress


def _synthetic(tmp_path, **idx):
    s = load_summary(ROOT / "verification" / "baselines" / "ci.json")
    c = copy.deepcopy(s)
    for k, (stat, factor) in idx.items():
        c["indices"][k]["by_controller"]["damper"][stat] *= factor
    c["run"] = {"wall_s": 999.0, "scenarios_per_s": 0.001, "workers": 64, "scheduler": "tcp://elsewhere"}
    b, cur = tmp_path / "b.json", tmp_path / "c.json"
    b.write_text(json.dumps(s))
    cur.write_text(json.dumps(c))
    return b, cur


@pytest.mark.parametrize("key,stat,factor,rc", [
    ("peak_jerk", "max", 0.8, 0),          # lower peak jerk: an improvement
    ("peak_jerk", "max", 1.2, 1),          # higher: a regression
    ("first_shuffle_pp", "p95", 1.2, 1),
    ("damping_ratio", "min", 1.2, 0),      # higher damping: an improvement
    ("damping_ratio", "min", 0.8, 1),      # lower: a regression
    ("bl_max_impact_speed", "max", 1.01, 0),   # within the 2 % tolerance
    ("shuffle_frequency_hz", "mean", 1.5, 0),  # no direction: reported, never a failure
])
def test_directions_and_tolerance(tmp_path, capsys, key, stat, factor, rc):
    b, c = _synthetic(tmp_path, **{key: (stat, factor)})
    assert main(["regress", str(b), str(c)]) == rc
    out = capsys.readouterr().out
    if factor != 1.01:
        assert key in out


def test_atol_and_rtol_options(tmp_path):
    b, c = _synthetic(tmp_path, peak_jerk=("max", 1.2))
    assert main(["regress", str(b), str(c), "--rtol", "0.5"]) == 0
    assert main(["regress", str(b), str(c), "--atol", "100"]) == 0


def test_direction_from_requirement_sense():
    s = load_summary(ROOT / "verification" / "baselines" / "ci.json")
    d = directions(s, s)
    assert d["peak_jerk"] == -1 and d["first_shuffle_pp"] == -1 and d["bl_max_impact_speed"] == -1
    assert d["response_delay"] == -1 and d["energy_residual"] == -1 and d["damping_ratio"] == +1
    # a new requirement gives its index a direction automatically
    t = copy.deepcopy(s)
    t["requirements"].append({"id": "new", "index": "bl_max_time_in_gap", "sense": "max", "threshold": 0.1})
    assert directions(t, t)["bl_max_time_in_gap"] == -1
    t["requirements"][-1].update(index="shuffle_frequency_hz", sense="min")
    assert directions(t, t)["shuffle_frequency_hz"] == +1


def test_run_section_is_ignored(tmp_path):
    b, c = _synthetic(tmp_path)
    ch = compare_summaries(json.loads(b.read_text()), json.loads(c.read_text()))
    assert all(x.status == "within tolerance" for x in ch)
    assert main(["regress", str(b), str(c)]) == 0


def test_verdict_pass_to_fail_is_a_regression(tmp_path):
    b, c = _synthetic(tmp_path)
    s = json.loads(c.read_text())
    s["requirements"][3]["verdict"] = "fail"
    c.write_text(json.dumps(s))
    assert main(["regress", str(b), str(c)]) == 1


def test_bad_input(tmp_path, capsys):
    b, c = _synthetic(tmp_path)
    assert main(["regress", str(tmp_path / "missing.json"), str(c)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.json: file not found" in err[0] and "fix:" in err[0]
    bad = tmp_path / "bad.json"
    bad.write_text('{"not": "a summary"}')
    assert main(["regress", str(b), str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a summary.json" in err[0]
    bad.write_text("name,x\n1,2\n")
    assert main(["regress", str(b), str(bad)]) == 2
    capsys.readouterr()
    other = json.loads(c.read_text())
    other["campaign"]["name"] = "default"
    c.write_text(json.dumps(other))
    assert main(["regress", str(b), str(c)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "campaign 'default'" in err[-1] and "'ci'" in err[-1] and "fix:" in err[-1]
    assert main(["regress", str(b), str(b), "--rtol", "-1"]) == 2


def test_committed_baseline_is_the_ci_campaign():
    s = load_summary(ROOT / "verification" / "baselines" / "ci.json")
    assert s["campaign"]["name"] == "ci"
    assert s["verdict"] == "pass"


def _edited(tmp_path, edit, text=None):
    """The CI baseline and a copy changed by ``edit`` (a function of the summary dict), as two files."""
    b, c = _synthetic(tmp_path)
    s = json.loads(c.read_text())
    edit(s)
    c.write_text(text(s) if text else json.dumps(s))
    return b, c


def _one_error_line(capsys):
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1, cap.err
    assert "fix:" in err[0]
    return err[0]


def test_empty_summary_is_refused(tmp_path, capsys):
    b, c = _edited(tmp_path, lambda s: s.update(requirements=[], indices={}))
    assert main(["regress", str(b), str(c)]) == 2
    line = _one_error_line(capsys)
    assert "lacks 60 figure(s)" in line and "requirement sim_ok" in line and "--allow-removed" in line


def test_dropped_requirement_is_refused(tmp_path, capsys):
    b, c = _edited(tmp_path, lambda s: s["requirements"].pop(3))
    assert main(["regress", str(b), str(c)]) == 2
    line = _one_error_line(capsys)
    assert "lacks 1 figure(s)" in line and "requirement shuffle_first_pp" in line


def test_dropped_index_and_controller_are_refused(tmp_path, capsys):
    b, c = _edited(tmp_path, lambda s: s["indices"].pop("peak_jerk"))
    assert main(["regress", str(b), str(c)]) == 2
    assert "index peak_jerk" in _one_error_line(capsys)
    b, c = _edited(tmp_path, lambda s: s["indices"]["rise_time"]["by_controller"].pop("mpc"))
    assert main(["regress", str(b), str(c)]) == 2
    assert "index rise_time of controller mpc" in _one_error_line(capsys)


def test_allow_removed_lists_them(tmp_path, capsys):
    b, c = _edited(tmp_path, lambda s: s.update(requirements=[], indices={}))
    assert main(["regress", str(b), str(c), "--allow-removed"]) == 0
    out = capsys.readouterr().out
    assert "60 removed" in out and "PASS" in out
    b, c = _edited(tmp_path, lambda s: s["requirements"].pop(3))
    assert main(["regress", str(b), str(c), "--allow-removed"]) == 0
    out = capsys.readouterr().out
    assert any("shuffle_first_pp" in ln and ln.strip().startswith("removed") for ln in out.splitlines())


def test_missing_worst_values_are_regressions(tmp_path, capsys):
    b, c = _edited(tmp_path, lambda s: [r.pop("worst_value") for r in s["requirements"]])
    assert main(["regress", str(b), str(c)]) == 1
    out = capsys.readouterr().out
    assert "FAIL: 18 regressed" in out and "shuffle_first_pp" in out.splitlines()[-1]


def test_null_and_non_finite_current_values_are_regressions(tmp_path, capsys):
    def null(s):
        s["requirements"][5]["worst_value"] = None
    b, c = _edited(tmp_path, null)
    assert main(["regress", str(b), str(c)]) == 1
    assert "regressed: peak_jerk" in capsys.readouterr().out
    for value in (float("nan"), float("inf")):
        def bad(s, value=value):
            s["indices"]["first_shuffle_pp"]["by_controller"]["damper"]["p95"] = value
        b, c = _edited(tmp_path, bad)
        assert main(["regress", str(b), str(c)]) == 1
        out = capsys.readouterr().out
        assert out.splitlines()[-1].startswith("FAIL: 1 regressed") and "first_shuffle_pp" in out.splitlines()[-1]
    # an index with no direction too: a vanished figure is never within tolerance
    b, c = _edited(tmp_path, lambda s: s["indices"]["shuffle_frequency_hz"].update(mean=None))
    assert main(["regress", str(b), str(c)]) == 1
    assert "shuffle_frequency_hz" in capsys.readouterr().out.splitlines()[-1]


def test_non_finite_baseline_is_bad_input(tmp_path, capsys):
    b, c = _synthetic(tmp_path)
    b.write_text(b.read_text().replace("null", "NaN"))
    assert main(["regress", str(b), str(c)]) == 2
    line = _one_error_line(capsys)
    assert str(b) in line and "indices.response_delay.by_controller.launch.min is nan in the baseline" in line
    b, c = _synthetic(tmp_path)
    s = json.loads(b.read_text())
    s["requirements"][2]["worst_value"] = float("inf")
    b.write_text(json.dumps(s))
    assert main(["regress", str(b), str(c)]) == 2
    assert "requirements[2].worst_value is inf in the baseline" in _one_error_line(capsys)


@pytest.mark.parametrize("edit,path", [
    (lambda s: s.update(requirements="sim_ok"), "requirements is str, expected a list"),
    (lambda s: s["requirements"].__setitem__(2, 5), "requirements[2] is int, expected an object"),
    (lambda s: s["requirements"][4].pop("id"), "requirements[4].id is null"),
    (lambda s: s["requirements"][4].update(worst_value="0.2"), "requirements[4].worst_value is str"),
    (lambda s: s.update(indices=[]), "indices is list, expected an object"),
    (lambda s: s["indices"].update(peak_jerk=3), "indices.peak_jerk is int"),
    (lambda s: s["indices"]["peak_jerk"].update(max="big"), 'indices.peak_jerk.max is str "big"'),
    (lambda s: s["indices"]["peak_jerk"]["by_controller"]["lqr"].update(p95="x"),
     "indices.peak_jerk.by_controller.lqr.p95 is str"),
    (lambda s: s["indices"]["peak_jerk"].update(by_controller="lqr"), "indices.peak_jerk.by_controller is str"),
    (lambda s: s["simulation"]["status"].update(ok="78"), "simulation.status.ok is"),
])
def test_malformed_summary_names_the_json_path(tmp_path, capsys, edit, path):
    b, c = _edited(tmp_path, edit)
    assert main(["regress", str(b), str(c)]) == 2
    line = _one_error_line(capsys)
    assert str(c) in line and path in line
    # the baseline is checked the same way
    assert main(["regress", str(c), str(b)]) == 2
    assert path in _one_error_line(capsys)


def test_fresh_ci_shape_still_passes(tmp_path, capsys):
    # a current summary with the baseline's own nulls (no value measured, e.g. response delay of a launch)
    b, c = _synthetic(tmp_path)
    assert "null" in c.read_text()
    assert main(["regress", str(b), str(c)]) == 0
    assert "PASS: 0 regressed" in capsys.readouterr().out


def test_a_change_of_integrator_is_noted(tmp_path, capsys):
    """A baseline written on the fast path (no simulation.method: the only path then) against cases on the
    exponential path: the comparison runs as usual and says so in one note."""
    b, c = _synthetic(tmp_path)
    s = json.loads(b.read_text())
    s.setdefault("simulation", {}).pop("method", None)
    b.write_text(json.dumps(s))
    s = json.loads(c.read_text())
    s.setdefault("simulation", {})["method"] = "exact"
    c.write_text(json.dumps(s))
    assert main(["regress", str(b), str(c)]) == 0
    out = capsys.readouterr().out
    assert "note: the baseline's cases ran on the fast path, these on the exact path" in out
    s["simulation"]["method"] = "fast"
    c.write_text(json.dumps(s))
    assert main(["regress", str(b), str(c)]) == 0
    assert "ran on the" not in capsys.readouterr().out
