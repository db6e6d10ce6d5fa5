"""The worst-case search: boxes, objective, a seeded fault the campaign's sampling misses, counterexamples.

Runs are counted, never timed; the whole file simulates about 120 cases.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from verify_helpers import write

from drivesynth.cli import main
from drivesynth.spec import campaign_path, load_campaign
from drivesynth.spec.requirements import Requirement
from drivesynth.verify.case_run import replay_case
from drivesynth.verify.cases import Context, expand, sample_seed
from drivesynth.verify.falsify import (
    NAN_FAIL,
    NAN_PASS,
    de_settings,
    falsify,
    governing,
    normalised_margin,
    objective,
    search_concurrency,
    search_target,
    search_targets,
)
from drivesynth.verify.falsify_files import counterexample_toml
from drivesynth.verify.falsify_space import SPEED_KEY, find_targets
from drivesynth.verify.run import load_campaign_requirements, verify_campaign
from drivesynth.verify.sweep import CaseRunner

# A peak-jerk limit that only a corner of the box violates: low speed, light car, small backlash
# (about 1 % of the box). The campaign's own 6 samples sit at 30 and 50 km/h and miss it.
FAULT_REQ = """\
[requirements]
name = "fault"
description = "a peak-jerk limit that only a corner of the box violates"

[[requirement]]
id = "peak_jerk_tight"
description = "peak jerk at most 22.5 m/s^3"
index = "event_peak_jerk"
max = 22.5
classes = ["tip_in"]
controllers = "closed_loop"
"""

FAULT = """\
[campaign]
name = "fault"
description = "the damper against a corner-only peak-jerk limit"
seed = 5
requirements = ["{req}"]

[controllers]
open_loop = "open_loop"
damper = {{ kind = "damper", gain = 4.0 }}

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "tips"
controllers = ["open_loop", "damper"]
scenarios = ["tip_in"]
points = [[2, 30.0], [2, 50.0]]
draws = 3

[sweep.random]
"body.M_v" = {{ uniform = [1100.0, 1450.0] }}
"semi_axle.alpha_backlash" = {{ uniform = [0.6, 1.4], relative = true }}
"""

# Every kind of range, for the box (nothing of it is simulated).
BOXES = """\
[campaign]
name = "boxes"
description = "every kind of searched range"
seed = 3

[controllers]
open_loop = "open_loop"
damper = { kind = "damper", gain = 4.0 }

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[scenarios.shift]
file = "shift_1_2"
class = "upshift"

[[sweep]]
name = "all"
controllers = ["open_loop", "damper"]
scenarios = ["tip_in"]
points = [[2, 30.0], [2, 45.0], [3, 50.0]]

[sweep.grid]
"semi_axle.alpha_backlash" = [0.01, 0.04]
"tire.k_lin" = { factor = [0.8, 1.0, 1.25] }

[sweep.random]
"body.M_v" = { normal = [1250.0, 40.0] }
"semi_axle.k_l" = { normal = [1.0, 0.1], clip = [0.9, 1.05], relative = true }
"inputs.t_engine" = { choice = [90.0, 20.0, 50.0] }
"clutch.mu_d" = { uniform = [0.9, 1.1], relative = true }

[sweep.sensors]
noise_omega_e = 0.5
delay = 1

[[sweep]]
name = "shifts"
controllers = ["damper"]
scenarios = ["shift"]
"""

BUDGET = 60          # runs of the DE search of the fault
SEED = 1


@pytest.fixture(scope="module")
def fault(tmp_path_factory):
    d = tmp_path_factory.mktemp("fault")
    req = write(d, FAULT_REQ, "req.toml")
    return write(d, FAULT.format(req=req), "fault.toml")


@pytest.fixture(scope="module")
def found(fault, tmp_path_factory):
    """The DE search of the fault (BUDGET runs), written to a folder."""
    out = tmp_path_factory.mktemp("falsify")
    return falsify(fault, budget=BUDGET, method="de", seed=SEED, out=out, workers=1)


# --------------------------------------------------------------------------
# the box and the objective (nothing simulated)
# --------------------------------------------------------------------------


def _targets(tmp_path, text, **kw):
    camp = load_campaign(write(tmp_path, text))
    ctx = Context.of(camp)
    return camp, ctx, find_targets(camp, ctx, load_campaign_requirements(camp), 11, **kw)


def test_box_is_the_campaigns_own(tmp_path):
    camp, _, targets = _targets(tmp_path, BOXES)
    ids = [t.id for t in targets]
    # the open loop is no target; one per (controller, scenario, gear); a gear table keeps its own gear
    assert ids == ["all/damper/tip_in/g2", "all/damper/tip_in/g3", "shifts/damper/shift/g-"]
    g2, g3, sh = targets
    box = {d.key: d for d in g2.dims}
    assert list(box) == [SPEED_KEY, "semi_axle.alpha_backlash", "tire.k_lin", "body.M_v", "semi_axle.k_l",
                         "inputs.t_engine", "clutch.mu_d"]
    assert (box[SPEED_KEY].low, box[SPEED_KEY].high) == (30.0, 45.0)
    assert (box["semi_axle.alpha_backlash"].low, box["semi_axle.alpha_backlash"].high) == (0.01, 0.04)
    assert (box["tire.k_lin"].low, box["tire.k_lin"].high, box["tire.k_lin"].relative) == (0.8, 1.25, True)
    assert (box["body.M_v"].low, box["body.M_v"].high) == (1250.0 - 120.0, 1250.0 + 120.0)   # mean +- 3 sigma
    assert (box["semi_axle.k_l"].low, box["semi_axle.k_l"].high) == (0.9, 1.05)              # the clip range
    te = box["inputs.t_engine"]
    assert (te.low, te.high, te.choices) == (20.0, 90.0, (20.0, 50.0, 90.0))
    assert [te.coordinate(u) for u in (0.0, 0.2, 0.3, 0.6, 1.0)] == [20.0, 20.0, 50.0, 50.0, 90.0]
    # one operating point in 3rd: the speed is fixed there; the shift has neither gear nor speed
    assert [d.key for d in g3.dims if d.fixed] == [SPEED_KEY] and g3.dims[0].low == 50.0
    assert sh.gear is None and not sh.dims
    # every run of a target sees the noise of sample 0 of its sweep under the search seed
    assert g2.seed == sample_seed(11, "all", 0)
    assert g2.sensors["noise_omega_e"] == 0.5 and g2.sensors["delay"] == 1
    # a point becomes a case as the expansion builds one: absolute values, lists scaled entrywise
    c = g2.case(g2.coordinates(np.full(len(g2.free), 0.5)))
    assert c.speed_kmh == 37.5 and c.gear == 2 and c.params["inputs.t_engine"] == 50.0
    nom = camp.vehicle.model_dump(mode="json")["clutch"]["mu_d"]
    assert isinstance(c.params["clutch.mu_d"], list) and len(c.params["clutch.mu_d"]) == len(nom)
    assert c.events == (1.0,)


def test_counterexample_campaign_states_the_point_exactly(tmp_path):
    """The counterexample campaign expands to one case with the searched values bit for bit (lists as a factor)."""
    camp, _, targets = _targets(tmp_path, BOXES)
    t = targets[0]
    rng = np.random.default_rng(4)
    coords = t.coordinates(rng.random(len(t.free)))
    want = t.case(coords)
    cx = write(tmp_path, counterexample_toml(camp, t, coords, 11, "peak_jerk"), "cx.toml")
    (got,) = expand(load_campaign(cx))
    assert got.case_id == want.case_id == "all.0000.damper"
    assert (got.seed, got.gear, got.speed_kmh, got.sensors, got.events) == \
        (want.seed, want.gear, want.speed_kmh, want.sensors, want.events)
    assert list(got.params) == list(want.params) and got.params == want.params
    assert "factor" in cx.read_text(encoding="utf-8")     # clutch.mu_d is a list: stated as its factor


def test_normalised_margin_and_nan_rules():
    mx = Requirement(id="a", description="d", index="x", max=2.0)
    mn = Requirement(id="b", description="d", index="y", min=-0.5, nan="pass")
    zero = Requirement(id="c", description="d", index="z", min=0.0)
    assert normalised_margin(mx, {"x": 1.5}) == 0.25
    assert normalised_margin(mx, {"x": 3.0}) == -0.5
    assert normalised_margin(mn, {"y": -1.0}) == -1.0
    assert normalised_margin(zero, {"z": -0.25}) == -0.25        # a zero limit: the margin itself
    assert normalised_margin(mx, {"x": math.nan}) == NAN_FAIL    # a failing NaN, below any margin
    assert normalised_margin(mn, {"y": math.nan}) is None        # a passing NaN does not count
    assert objective([mx, mn], {"x": 1.5, "y": math.nan}) == 0.25
    assert objective([mn], {"y": math.nan}) == NAN_PASS
    assert objective([mx, mn], {"x": math.nan, "y": 0.0}) == NAN_FAIL
    # a flag passing at its limit (margin 0) gives way to the graded requirements; failing, it governs
    flag = Requirement(id="f", description="d", index="ok", min=1.0)
    assert objective([flag, mx], {"ok": 1.0, "x": 1.5}) == 0.25
    assert objective([flag, mx], {"ok": 0.0, "x": 1.5}) == -1.0
    assert objective([flag], {"ok": 1.0}) == 0.0
    assert governing({"f": 0.0, "a": 0.25, "b": None}) == ("a", 0.25) and governing({"b": None}) is None


def test_de_settings_fill_the_budget():
    for budget, n in ((60, 3), (10, 1), (500, 6), (1, 2)):
        popsize, maxiter = de_settings(budget, n)
        pop = max(5, popsize * n)
        assert 2 <= popsize <= 15 and pop * (maxiter + 1) >= budget


# --------------------------------------------------------------------------
# the seeded fault
# --------------------------------------------------------------------------


def test_campaign_sampling_misses_the_fault(fault):
    v = verify_campaign(fault, write=False, workers=1)
    (verdict,) = v.verdicts
    assert verdict["id"] == "peak_jerk_tight" and verdict["verdict"] == "pass" and verdict["n_cases"] == 6


def test_de_finds_the_fault_within_budget(found):
    assert found.exit_code == 1
    (r,) = found.targets
    assert r.target.id == "tips/damper/tip_in/g2"
    assert r.runs == BUDGET and len(r.history) == BUDGET
    assert r.first_violation_run is not None and r.first_violation_run <= BUDGET
    w = r.worst["peak_jerk_tight"]
    assert w.violated and w.value > 22.5 and w.margin == (22.5 - w.value) / 22.5
    # inside the box the campaign states
    p = w.values
    assert 30.0 <= p[SPEED_KEY] <= 50.0 and 1100.0 <= p["body.M_v"] <= 1450.0
    nom = load_campaign(found.campaign.source).vehicle.semi_axle.alpha_backlash
    assert 0.6 * nom <= p["semi_axle.alpha_backlash"] <= 1.4 * nom
    js = json.loads((found.out / "falsification.json").read_text(encoding="utf-8"))
    assert js["verdict"] == "fail" and js["method"] == "de" and js["runs"] == BUDGET
    (t,) = js["targets"]
    (res,) = t["results"]
    assert t["runs"] == BUDGET and res["worst_value"] == w.value and res["parameters"] == p
    assert res["counterexample"] == str(w.counterexample) and w.counterexample.exists()


def test_counterexample_replays_bit_for_bit(found, tmp_path, capsys):
    (r,) = found.targets
    w = r.worst["peak_jerk_tight"]
    cx = w.counterexample
    assert main(["verify", str(cx), "--out", str(tmp_path / "v"), "--workers", "1", "--no-report", "--json"]) == 1
    s = json.loads(capsys.readouterr().out)
    (v,) = s["requirements"]
    assert v["verdict"] == "fail" and v["n_cases"] == 1 and v["worst_value"] == w.value
    again = replay_case(str(cx), "tips.0000.damper", keep=False).row
    keys = [k for k in w.row if k != "case"]         # the search numbers its runs; everything else is the same
    assert set(again) == set(w.row)
    diff = [k for k in keys if not (again[k] == w.row[k] or (isinstance(again[k], float) and
                                                            math.isnan(again[k]) and math.isnan(w.row[k])))]
    assert not diff, diff


def test_search_is_deterministic_and_spends_its_budget(fault):
    camp = load_campaign(fault)
    ctx = Context.of(camp)
    (t,) = find_targets(camp, ctx, load_campaign_requirements(camp), SEED)
    a = search_target(t, ctx, 10, "de", SEED, workers=1)
    b = search_target(t, ctx, 10, "de", SEED, workers=1)
    assert a.runs == b.runs == 10 and a.history == b.history
    c = search_target(t, ctx, 8, "random", SEED, workers=1)
    d = search_target(t, ctx, 8, "random", SEED, workers=2)       # the local pool gives the same runs
    assert c.history == d.history and len(c.history) == 8
    e = search_target(t, ctx, 7, "cma", SEED, workers=1)
    assert e.runs == 7 and len(e.history) == 7


BUDGET_AT_ONCE = 20   # a few CMA-ES generations per target (populations of 6 in two dimensions): ask and tell
                      # interleave across the threads


def test_targets_searched_at_once_give_the_runs_of_one_after_the_other():
    """Four targets of the CI campaign, CMA-ES: searched together on two workers (threads sharing one pool),
    the runs, worst cases and histories are those of a serial search, and numpy's global generator is
    left as it was (each search draws from its own)."""
    camp = load_campaign(campaign_path("ci"))
    ctx = Context.of(camp)
    targets = [t for t in find_targets(camp, ctx, load_campaign_requirements(camp), SEED) if len(t.free) >= 2][:4]
    assert len(targets) == 4
    state = np.random.get_state()[1].copy()
    with CaseRunner(ctx, workers=1) as one:
        assert search_concurrency(one, len(targets)) == 1
        serial = search_targets(targets, ctx, BUDGET_AT_ONCE, "cma", SEED, one)
    assert np.array_equal(np.random.get_state()[1], state)
    with CaseRunner(ctx, workers=2) as two:
        assert search_concurrency(two, len(targets)) == 4
        order = []
        together = search_targets(targets, ctx, BUDGET_AT_ONCE, "cma", SEED, two,
                                  on_target=lambda r: order.append(r.target.id))
    assert order == [t.id for t in targets]
    for a, b in zip(serial, together):
        assert a.target.id == b.target.id and a.runs == b.runs == BUDGET_AT_ONCE
        assert a.history == b.history
        assert {k: (w.margin, w.run, w.coords) for k, w in a.worst.items()} == \
            {k: (w.margin, w.run, w.coords) for k, w in b.worst.items()}


# --------------------------------------------------------------------------
# the verb
# --------------------------------------------------------------------------


def test_cli_one_line_per_target(fault, tmp_path, capsys):
    out = tmp_path / "f"
    rc = main(["falsify", str(fault), "--budget", "2", "--method", "random", "--seed", "3", "--out", str(out),
               "--workers", "1"])
    lines = capsys.readouterr().out.splitlines()
    js = json.loads((out / "falsification.json").read_text(encoding="utf-8"))
    assert rc == (1 if js["verdict"] == "fail" else 0)
    assert len(lines) == 2 and lines[0].split()[0] == "tips/damper/tip_in/g2" and "2 runs" in lines[0]
    assert js["runs"] == 2 and js["seed"] == 3 and js["targets"][0]["runs"] == 2


@pytest.mark.parametrize("args", [
    ["--budget", "0"],
    ["--method", "anneal"],
    ["--controller", "nope"],
    ["--controller", "open_loop"],
    ["--requirement", "nope"],
    ["--workers", "0"],
    ["--seed", "-1"],
])
def test_bad_options_exit_2_with_one_line(fault, tmp_path, capsys, args):
    assert main(["falsify", str(fault), "--out", str(tmp_path / "f"), *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drivesynth: error: ") and "fix:" in err[0]
    assert not (tmp_path / "f" / "falsification.json").exists()


class _FailingRunner(CaseRunner):
    """A runner whose batches of one target fail (a worker that cannot run its cases)."""

    def __init__(self, ctx, bad: str, **kw):
        super().__init__(ctx, **kw)
        self.bad, self.runs = bad, 0

    def run(self, cases, on_progress=None, on_rows=None):
        cases = list(cases)
        if cases and f"{cases[0].controller}/{cases[0].scenario}/g{cases[0].gear}" in self.bad:
            raise ValueError(f"cannot run {self.bad}")
        self.runs += len(cases)
        return super().run(cases, on_progress, on_rows)


def test_a_failing_search_stops_the_others_and_is_the_error():
    """One of four targets searched at once fails at its first batch: search_targets raises that failure,
    and the other searches stop at their next batch instead of spending their budgets first."""
    camp = load_campaign(campaign_path("ci"))
    ctx = Context.of(camp)
    targets = [t for t in find_targets(camp, ctx, load_campaign_requirements(camp), SEED) if len(t.free) >= 2][:4]
    bad = targets[-1]
    with _FailingRunner(ctx, f"{bad.controller}/{bad.scenario}/g{bad.gear}", workers=2) as runner:
        with pytest.raises(ValueError, match="cannot run"):
            search_targets(targets, ctx, 200, "cma", SEED, runner)
    assert runner.runs < 3 * 200 / 4
