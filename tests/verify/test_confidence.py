"""How sure a verdict is: the Clopper-Pearson bound against published values, and where it is reported."""

from __future__ import annotations

import json
import math

import pytest
from verify_helpers import SMALL, write

from drivesynth.cli import main
from drivesynth.spec.requirements import Requirements
from drivesynth.verify.confidence import MIN_DRAWS, clopper_pearson_upper, draws_for_bound, thin_operating_points
from drivesynth.verify.verdicts import evaluate

# one-sided 95 % exact (Clopper-Pearson) upper limits as tabulated, e.g. in Clopper & Pearson (1934) and
# the binomial confidence-limit tables of statistics handbooks: (failures, trials) -> upper limit
PUBLISHED_95 = {(0, 100): 0.0295, (0, 10): 0.2589, (0, 30): 0.0950, (1, 10): 0.3942, (1, 20): 0.2161,
                (2, 20): 0.2826}


@pytest.mark.parametrize(("k", "n"), sorted(PUBLISHED_95))
def test_clopper_pearson_matches_the_published_tables(k, n):
    assert clopper_pearson_upper(k, n) == pytest.approx(PUBLISHED_95[(k, n)], abs=5e-5)


@pytest.mark.parametrize("n", [1, 3, 17, 100, 3000])
def test_no_failure_bound_is_the_closed_form(n):
    # with k = 0 the bound solves (1 - p)^n = 1 - confidence
    assert clopper_pearson_upper(0, n) == pytest.approx(1.0 - 0.05 ** (1.0 / n), rel=1e-10)


def test_bound_edges_and_order():
    assert clopper_pearson_upper(0, 0) is None
    assert clopper_pearson_upper(5, 5) == 1.0
    assert clopper_pearson_upper(0, 100, 0.99) > clopper_pearson_upper(0, 100, 0.95)
    ks = [clopper_pearson_upper(k, 50) for k in range(51)]
    assert all(a < b for a, b in zip(ks, ks[1:]))            # more failures, a higher bound
    ns = [clopper_pearson_upper(2, n) for n in range(3, 200)]
    assert all(a > b for a, b in zip(ns, ns[1:]))            # more draws, a lower bound
    for bad in ((-1, 10), (11, 10), (0, -1)):
        with pytest.raises(ValueError):
            clopper_pearson_upper(*bad)
    with pytest.raises(ValueError):
        clopper_pearson_upper(0, 10, 1.0)


def test_fewest_draws_for_a_bound():
    assert draws_for_bound(0.05) == MIN_DRAWS == 59
    assert clopper_pearson_upper(0, 58) > 0.05 >= clopper_pearson_upper(0, 59)
    assert draws_for_bound(0.001) == 2995      # "P(violation) <= 0.1 %" needs about 3 000 clean cases


def _row(i, ctrl="damper", gear=2, speed=30.0, value=10.0):
    return {"case": i, "case_id": f"s.{i:04d}.{ctrl}", "controller": ctrl, "controller_kind": "damper",
            "scenario": "x", "class": "tip_in", "gear": gear, "speed_kmh": speed, "peak_jerk": value}


def test_thin_operating_points_are_counted_per_controller_scenario_gear_and_speed():
    rows = [_row(i) for i in range(60)] + [_row(100 + i, gear=3) for i in range(4)] \
        + [_row(200 + i, ctrl="lqr", speed=math.nan) for i in range(2)]
    ops = thin_operating_points(rows)
    assert ops["n_points"] == 3 and ops["n_thin"] == 2 and ops["min_draws"] == 59
    assert [(p["controller"], p["gear"], p["speed_kmh"], p["draws"]) for p in ops["points"]] == \
        [("lqr", 2, None, 2), ("damper", 3, 30.0, 4)]
    assert thin_operating_points(rows, min_draws=3)["n_thin"] == 1


def test_every_verdict_states_its_bound():
    rq = Requirements.from_dict({"requirements": {"name": "t", "description": "t"}, "requirement": [
        {"id": "j", "description": "d", "index": "peak_jerk", "max": 30.0}]}, source="t.toml").requirement[0]
    clean = evaluate(rq, [_row(i) for i in range(100)])
    assert clean["verdict"] == "pass" and clean["p_violation_upper"] == pytest.approx(0.0295, abs=5e-5)
    one_bad = evaluate(rq, [_row(i) for i in range(19)] + [_row(19, value=31.0)])
    assert one_bad["verdict"] == "fail" and one_bad["p_violation_upper"] == pytest.approx(0.2161, abs=5e-5)
    none = evaluate(rq, [])
    assert none["verdict"] == "no_cases" and none["p_violation_upper"] is None


def test_console_and_summary_state_the_evidence(tmp_path, capsys):
    camp = write(tmp_path, SMALL)
    rc = main(["verify", str(camp), "--out", str(tmp_path / "rep"), "--workers", "1", "--no-report"])
    text = capsys.readouterr().out
    assert rc == 0, text
    s = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert s["evidence"]["confidence"] == 0.95
    for r in s["requirements"]:
        want = clopper_pearson_upper(r["n_failed"], r["n_cases"])
        assert r["p_violation_upper"] == pytest.approx(want) if want is not None else r["p_violation_upper"] is None
    ops = s["evidence"]["operating_points"]
    assert ops["n_points"] >= 1 and ops["n_thin"] == ops["n_points"]     # a 10-case campaign is thin everywhere
    assert "P(viol) <=" in text and f"{ops['n_thin']} of {ops['n_points']} operating points" in text
