"""Requirement verdicts and margins; the seeded bad controllers are caught, the good ones pass; verify's outputs."""

from __future__ import annotations

import json
import math

import pytest
from verify_helpers import CONTROLLERS, SMALL, write

from drivesynth.base.errors import SpecError
from drivesynth.cli import main
from drivesynth.spec.requirements import Requirements
from drivesynth.verify.run import verify_campaign
from drivesynth.verify.verdicts import case_verdicts, evaluate, index_statistics


def reqs(*entries):
    return Requirements.from_dict({"requirements": {"name": "t", "description": "t"}, "requirement": list(entries)},
                                  source="t.toml")


def row(i, value, cls="tip_in", ctrl="damper", kind="damper", **kw):
    r = {"case": i, "case_id": f"s.{i:04d}.{ctrl}", "sweep": "s", "sample": i, "controller": ctrl,
         "controller_kind": kind, "scenario": "x", "class": cls, "gear": 2, "speed_kmh": 30.0, "seed": 1000 + i,
         "noise_omega_e": 0.0, "noise_omega_vehicle": 0.0, "quant_omega_e": 0.0, "quant_omega_vehicle": 0.0,
         "delay": 0, "peak_jerk": value, "param.body.M_v": 1200.0 + i}
    r.update(kw)
    return r


def test_max_requirement_margin_and_worst_case():
    rq = reqs({"id": "j", "description": "d", "index": "peak_jerk", "max": 30.0}).requirement[0]
    rows = [row(0, 10.0), row(1, 25.0), row(2, 12.0)]
    v = evaluate(rq, rows, "camp")
    assert v["verdict"] == "pass" and v["n_cases"] == 3 and v["n_failed"] == 0
    assert v["margin"] == pytest.approx(5.0) and v["relative_margin"] == pytest.approx(5.0 / 30.0)
    wc = v["worst_case"]
    assert wc["case_id"] == "s.0001.damper" and wc["seed"] == 1001 and wc["parameters"] == {"body.M_v": 1201.0}
    assert wc["replay"] == "drivesynth verify camp --case s.0001.damper"
    rows.append(row(3, 41.0))
    v = evaluate(rq, rows)
    assert v["verdict"] == "fail" and v["n_failed"] == 1 and v["margin"] == pytest.approx(-11.0)
    assert v["worst_value"] == 41.0 and v["worst_case"]["case"] == 3


def test_min_requirement_and_nan_policies():
    base = {"id": "z", "description": "d", "index": "peak_jerk", "min": 0.1}
    rows = [row(0, 0.3), row(1, math.nan), row(2, 0.15)]
    v = evaluate(reqs({**base, "nan": "pass"}).requirement[0], rows)
    assert v["verdict"] == "pass" and v["margin"] == pytest.approx(0.05) and v["n_nan"] == 1
    assert v["worst_case"]["case"] == 2
    v = evaluate(reqs(base).requirement[0], rows)          # nan = "fail" is the default
    assert v["verdict"] == "fail" and v["n_failed"] == 1
    assert v["worst_case"]["case"] == 1 and v["margin"] is None and v["worst_value"] is None
    v = evaluate(reqs({**base, "nan": "pass"}).requirement[0], [row(0, math.nan)])
    assert v["verdict"] == "pass" and v["worst_case"] is None


def test_scoping_by_class_and_controller():
    rs = reqs({"id": "a", "description": "d", "index": "peak_jerk", "max": 30.0, "classes": ["tip_out"]},
              {"id": "b", "description": "d", "index": "peak_jerk", "max": 30.0, "controllers": "closed_loop"},
              {"id": "c", "description": "d", "index": "peak_jerk", "max": 30.0, "controllers": "open_loop"},
              {"id": "e", "description": "d", "index": "peak_jerk", "max": 30.0, "controllers": ["lqr"]})
    rows = [row(0, 50.0, ctrl="open_loop", kind="open_loop"), row(1, 20.0), row(2, 99.0, cls="launch",
                                                                                ctrl="lqr", kind="gain_file")]
    a, b, c, e = (evaluate(r, rows) for r in rs.requirement)
    assert a["verdict"] == "no_cases" and a["n_cases"] == 0
    assert b["n_cases"] == 2 and b["verdict"] == "fail" and b["worst_case"]["controller"] == "lqr"
    assert c["n_cases"] == 1 and c["verdict"] == "fail"
    assert e["n_cases"] == 1 and e["worst_value"] == 99.0
    cv = case_verdicts([rs], rows[1])
    assert [(x["id"], x["verdict"]) for x in cv] == [("b", "pass")]


def test_statistics():
    st = index_statistics([row(0, 1.0), row(1, 3.0, ctrl="o"), row(2, math.nan)], ["peak_jerk"])["peak_jerk"]
    assert st["n"] == 3 and st["n_nan"] == 1 and st["min"] == 1.0 and st["max"] == 3.0 and st["mean"] == 2.0
    assert st["by_controller"]["o"]["max"] == 3.0


# --------------------------------------------------------------------------
# the seeded bad controllers against the default requirements
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def judged(tmp_path_factory):
    d = tmp_path_factory.mktemp("ctrl")
    return verify_campaign(write(d, CONTROLLERS), write=False, workers=1, progress=False)


def _verdicts_for(v, controller):
    from drivesynth.verify.verdicts import evaluate_all

    return {x["id"]: x for x in evaluate_all(v.requirements, [r for r in v.rows if r["controller"] == controller])}


def test_good_damper_and_open_loop_pass_their_requirements(judged):
    for ctrl in ("good", "open_loop"):
        vs = _verdicts_for(judged, ctrl)
        failed = {k: (x["worst_value"], x["threshold"]) for k, x in vs.items() if x["verdict"] == "fail"}
        assert not failed, (ctrl, failed)
    good = _verdicts_for(judged, "good")
    assert {k for k, x in good.items() if x["verdict"] == "pass"} >= {
        "backlash_once", "shuffle_first_pp", "peak_jerk", "rise_time", "impact_speed", "actuator_saturation"}
    ol = _verdicts_for(judged, "open_loop")
    assert ol["backlash_once"]["verdict"] == "no_cases"           # a closed-loop requirement
    assert ol["baseline_damping"]["verdict"] == "pass"


def test_destabilising_damper_is_caught(judged):
    vs = _verdicts_for(judged, "negative")
    failed = {k for k, x in vs.items() if x["verdict"] == "fail"}
    assert {"backlash_once", "shuffle_first_pp", "shuffle_damping", "peak_jerk", "impact_speed"} <= failed
    wc = vs["shuffle_first_pp"]["worst_case"]
    assert wc["controller"] == "negative" and wc["seed"] > 0 and "body.M_v" in wc["parameters"]


def test_each_controller_is_judged_on_its_own_cases(judged):
    """summary["by_controller"]: the requirements re-judged per controller, the same figures as judging
    that controller's rows alone; the campaign fails because of the bad gains, the good damper passes."""
    byc = judged.summary["by_controller"]
    assert set(byc) == {r["controller"] for r in judged.rows}
    for c in byc:
        alone = _verdicts_for(judged, c)
        for rid, x in byc[c].items():
            assert x["verdict"] == alone[rid]["verdict"] and x["n_failed"] == alone[rid]["n_failed"], (c, rid)
    assert all(x["verdict"] in ("pass", "no_cases") for x in byc["good"].values())
    assert byc["negative"]["shuffle_first_pp"]["verdict"] == "fail"
    assert byc["negative"]["shuffle_first_pp"]["worst_case_id"].endswith(".negative")
    assert byc["open_loop"]["backlash_once"]["verdict"] == "no_cases"      # closed-loop only
    # the campaign-level failures are exactly the union of the controllers' failures
    failed = {v["id"] for v in judged.verdicts if v["verdict"] == "fail"}
    assert failed == {rid for vs in byc.values() for rid, x in vs.items() if x["verdict"] == "fail"}


def test_too_aggressive_damper_is_caught(judged):
    failed = {k for k, x in _verdicts_for(judged, "aggressive").items() if x["verdict"] == "fail"}
    assert {"actuator_saturation", "rise_time"} <= failed
    assert not judged.passed and judged.exit_code == 1


# --------------------------------------------------------------------------
# the verify verb
# --------------------------------------------------------------------------


def test_verify_cli_writes_reports_and_exit_codes(tmp_path, capsys):
    camp = write(tmp_path, SMALL)
    out = tmp_path / "rep"
    rc = main(["verify", str(camp), "--out", str(out), "--workers", "1"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "PASS" in text and "wrote" in text
    # no temporary files left
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "indices.csv", "summary.json"]
    s = json.loads((out / "summary.json").read_text())
    assert s["verdict"] == "pass" and s["campaign"]["n_cases"] == 10
    assert {r["id"] for r in s["requirements"]} >= {"sim_ok", "backlash_once", "shuffle_first_pp"}
    assert s["indices"]["peak_jerk"]["n"] == 10 and s["indices"]["peak_jerk"]["max"] > 0
    lines = (out / "indices.csv").read_text().splitlines()
    assert len(lines) == 11 and lines[0].startswith("case,case_id,sweep,sample,controller")
    # replay one case alone from the command line
    rc = main(["verify", str(camp), "--case", "mc.0001.damper", "--json", "--trace", str(tmp_path / "t.csv")])
    d = json.loads(capsys.readouterr().out)
    assert rc == 0 and d["case"]["case_id"] == "mc.0001.damper" and d["backlash"]["holds"]
    import csv

    with open(out / "indices.csv") as f:
        stored = next(r for r in csv.DictReader(f) if r["case_id"] == "mc.0001.damper")
    assert float(stored["first_shuffle_pp"]) == d["row"]["first_shuffle_pp"]
    assert (tmp_path / "t.csv").stat().st_size > 0


def test_verify_cli_exit_1_on_a_failing_requirement(tmp_path, capsys):
    text = SMALL.replace("gain = 4.0", "gain = -1.5").replace("draws = 2", "draws = 1") \
        .replace("points = [[2, 30.0], [3, 50.0]]", "points = [[2, 30.0]]")
    rc = main(["verify", str(write(tmp_path, text)), "--out", str(tmp_path / "r"), "--workers", "1", "--json"])
    s = json.loads(capsys.readouterr().out)
    assert rc == 1 and s["verdict"] == "fail"
    bad = next(r for r in s["requirements"] if r["id"] == "backlash_once")
    assert bad["verdict"] == "fail" and bad["margin"] < 0
    assert bad["worst_case"]["replay"].endswith("--case " + bad["worst_case"]["case_id"])


def test_saturation_is_judged_against_a_speed_dependent_limit(tmp_path):
    """A law asking 1.5 x the demand (120 N m after the tip-in's 80) under an upper limit that is a curve of
    the engine speed (92-95 N m where the run is): the command sits on the curve while the demand is below
    it, which the saturation index counts (the law ran out of authority); under a scalar 150 N m, none.
    A demand above the curve (full throttle) would be the driver's choice and is not counted."""
    from drivesynth.verify.run import as_campaign

    base = {"A": [], "B": [], "C": [], "D": [[0.0, 0.0, 1.5]], "dt": 0.01, "u_min": 0.0, "u_max": 150.0}
    curve = dict(base, u_max_curve=[[100.0, 200.0, 300.0, 400.0], [85.0, 90.0, 95.0, 100.0]])
    for name, g in (("plain", base), ("curve", curve)):
        (tmp_path / f"{name}.json").write_text(json.dumps(g))
    bad = dict(base, u_max_curve=[[2.0, 1.0], [1.0, 2.0]])
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    text = """
[campaign]
name = "sat"
description = "saturation against a curve"
seed = 3
[controllers]
plain = "{p}"
curve = "{c}"
[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"
[[sweep]]
name = "s"
controllers = ["plain", "curve"]
scenarios = ["tip_in"]
"""
    camp = write(tmp_path, text.format(p=tmp_path / "plain.json", c=tmp_path / "curve.json"))
    v = verify_campaign(camp, write=False, workers=1, progress=False)
    sat = {r["controller"]: r["u_saturation"] for r in v.rows}
    assert sat["plain"] == 0.0
    assert 0.5 < sat["curve"] < 0.85          # pinned from about 1.0 s to the end of the 5 s run
    with pytest.raises(SpecError, match="u_max_curve"):
        as_campaign(write(tmp_path, text.format(p=tmp_path / "plain.json", c=tmp_path / "bad.json"), "bad.toml"))
