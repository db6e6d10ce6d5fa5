"""The worst-case search inside ``drivesynth verify``: the [falsify] table, [sweep.search] inputs, the warm
start from the sampling's worst case, counterexample replays, and one runner for many batches.

Runs are counted, never timed; the file simulates about 150 short cases.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_falsify import FAULT, FAULT_REQ
from verify_helpers import same, write

from drivesynth.cli import main
from drivesynth.spec import load_campaign
from drivesynth.spec.scenario import Scenario
from drivesynth.spec.sweep import apply_inputs
from drivesynth.verify.case_run import run_case
from drivesynth.verify.cases import Context, case_events, expand, modified_scenario
from drivesynth.verify.falsify import objective, search_target
from drivesynth.verify.falsify_space import find_targets
from drivesynth.verify.inputs import load_campaign_requirements
from drivesynth.verify.run import read_indices_csv, verify_campaign
from drivesynth.verify.searched import sampled_starts
from drivesynth.verify.sweep import CaseRunner

SEARCHED = FAULT + """
[falsify]
budget = {budget}
method = "cma"
"""


@pytest.fixture(scope="module")
def fault_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("vfault")
    write(d, FAULT_REQ, "req.toml")
    return d


def _campaign(d, budget=24, extra="", name="searched.toml"):
    return write(d, SEARCHED.format(req=d / "req.toml", budget=budget) + extra, name)


@pytest.fixture(scope="module")
def verified(fault_dir, tmp_path_factory):
    """The fault campaign verified with its [falsify] search (24 runs), written to a folder."""
    out = tmp_path_factory.mktemp("vout") / "out"
    v = verify_campaign(_campaign(fault_dir), out=out, workers=1)
    return v, out


# --------------------------------------------------------------------------
# the verdict counts the search
# --------------------------------------------------------------------------


def test_sampling_passes_but_the_search_fails_the_requirement(verified):
    v, out = verified
    r = next(x for x in v.verdicts if x["id"] == "peak_jerk_tight")
    assert r["sampling_verdict"] == "pass" and r["n_failed"] == 0           # the campaign's 6 samples miss it
    assert r["search"]["violated"] and r["search"]["worst_margin"] < 0 < r["sampling_margin"]
    assert r["verdict"] == "fail" and v.exit_code == 1
    s = json.loads((out / "summary.json").read_text())
    fz = s["falsification"]
    assert fz["method"] == "cma" and fz["budget"] == 24 and fz["n_violated"] == 1 and fz["runs"] == 24
    assert s["verdict"] == "fail" and s["by_controller"]["damper"]["peak_jerk_tight"]["verdict"] == "fail"
    assert (out / "falsification.json").is_file()


def test_search_starts_at_the_sampled_worst_case(verified):
    v, _ = verified
    camp = v.campaign
    ctx = Context.of(camp)
    [t] = find_targets(camp, ctx, v.requirements, camp.seed)
    mine = [r for r in v.rows if t.owns(r)]
    worst = min(mine, key=lambda r: objective(t.requirements, r))
    u = sampled_starts([t], v.rows)[t.id]
    vals = t.values(t.coordinates(u))
    assert vals["speed_kmh"] == pytest.approx(worst["speed_kmh"])
    assert vals["body.M_v"] == pytest.approx(worst["param.body.M_v"], rel=1e-12)
    assert vals["semi_axle.alpha_backlash"] == pytest.approx(worst["param.semi_axle.alpha_backlash"], rel=1e-12)
    assert not [r for r in v.rows if r["controller"] == "open_loop" and t.owns(r)]


def test_counterexample_in_the_output_replays_bit_for_bit(verified, tmp_path, capsys):
    v, out = verified
    r = next(x for x in v.verdicts if x["id"] == "peak_jerk_tight")
    cx = out / r["search"]["counterexamples"][0]
    assert cx.is_file() and cx.parent.name == "counterexamples"
    rc = main(["verify", str(cx), "--out", str(tmp_path / "cx"), "--workers", "1", "--no-report"])
    assert rc == 1
    row = read_indices_csv(tmp_path / "cx" / "indices.csv")[0]
    assert float(row["event_peak_jerk"]) == r["search"]["worst_value"]


def test_replayed_counterexamples_fail_the_requirement_without_a_search(verified, fault_dir, tmp_path):
    v, out = verified
    keep = tmp_path / "kept"
    keep.mkdir()
    for p in (out / "counterexamples").iterdir():
        (keep / p.name).write_text(p.read_text())
    camp = _campaign(fault_dir, extra=f'replay = ["{keep}"]\n', name="replaying.toml")
    v2 = verify_campaign(camp, out=tmp_path / "o2", workers=1, search_budget=0)
    r = next(x for x in v2.verdicts if x["id"] == "peak_jerk_tight")
    assert r["sampling_verdict"] == "pass" and "search" not in r
    assert r["replay"]["files"] == 1 and r["replay"]["failed"] and r["verdict"] == "fail"
    assert v2.summary["falsification"]["replayed"][0]["failed"] == {"peak_jerk_tight": "tips.0000.damper"}


def test_console_gives_both_margins_and_the_runs(fault_dir, tmp_path, capsys):
    rc = main(["verify", str(_campaign(fault_dir, budget=3, name="small.toml")), "--out", str(tmp_path / "o"),
               "--workers", "1", "--no-report"])
    out = capsys.readouterr().out
    assert rc in (0, 1)
    head = next(ln for ln in out.splitlines() if ln.strip().startswith("requirement"))
    assert "sampled" in head and "searched" in head and "runs" in head
    assert "search: 3 runs over 1 closed-loop targets (cma, 3 each" in out


# --------------------------------------------------------------------------
# one runner for many batches
# --------------------------------------------------------------------------


def test_one_runner_gives_the_rows_of_serial_runs(fault_dir):
    camp = load_campaign(_campaign(fault_dir))
    ctx = Context.of(camp)
    cases = [c for c in expand(camp) if c.controller == "damper"]
    serial = [run_case(c, ctx).row for c in cases]
    with CaseRunner(ctx, workers=2) as runner:
        rows = runner.run(cases[:1]) + runner.run(cases[1:4]) + runner.run(cases[4:])
        pool = runner._pool
        assert pool is not None                      # the batches after the first ran on one pool
    assert [r["case"] for r in rows] == [c.index for c in cases]
    for a, b in zip(serial, rows):
        assert a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)


# --------------------------------------------------------------------------
# [sweep.search] inputs
# --------------------------------------------------------------------------


def test_pedal_step_and_time_reshape_the_torque_demand():
    d = {"scenario": {"duration": 6.0},
         "inputs": {"T_e": {"t": [0.0, 1.0, 1.02, 3.0, 3.02, 6.0], "value": [80.0, 80.0, 0.0, 0.0, 80.0, 80.0]}}}
    apply_inputs(d, {"inputs.pedal_step": 0.5, "inputs.pedal_time": 0.25, "body.M_v": 1200.0})
    assert d["inputs"]["T_e"]["value"] == [80.0, 80.0, 40.0, 40.0, 80.0, 80.0]
    assert d["inputs"]["T_e"]["t"] == [0.0, 1.25, 1.27, 3.25, 3.27, 6.0]


def test_pedal_time_moves_the_events(fault_dir):
    camp = load_campaign(_campaign(fault_dir))
    scen = camp.scenario_specs["tip_in"]
    moved = modified_scenario(scen, None, None, {"inputs.pedal_time": 0.3})
    e0, e1 = case_events(None, scen, {}), case_events(None, moved, {"inputs.pedal_time": 0.3})
    assert len(e0) == len(e1) >= 1 and e1[0] == pytest.approx(e0[0] + 0.3)
    assert case_events((1.0, 2.5), moved, {"inputs.pedal_time": 0.3}) == pytest.approx((1.3, 2.8))
    assert isinstance(moved, Scenario)


def test_search_only_inputs_are_searched_not_sampled(fault_dir, tmp_path):
    extra = '\n[sweep.search]\n"inputs.pedal_step" = [0.8, 1.1]\n"sensors.noise_seed" = [0, 500]\n'
    text = SEARCHED.format(req=fault_dir / "req.toml", budget=6).replace("\n[falsify]", extra + "\n[falsify]")
    text = text.replace('[sweep.random]', '[sweep.sensors]\nnoise_omega_e = 0.4\n\n[sweep.random]')
    camp = load_campaign(write(tmp_path, text))
    assert all("inputs.pedal_step" not in c.params for c in expand(camp))
    ctx = Context.of(camp)
    [t] = find_targets(camp, ctx, load_campaign_requirements(camp), camp.seed)
    keys = {d.key: d for d in t.free}
    assert keys["inputs.pedal_step"].source == "search" and keys["sensors.noise_seed"].integer
    c = t.coordinates(np.full(len(t.free), 0.37))
    assert c["sensors.noise_seed"] == round(0.37 * 500)
    # the noise seed picks the noise: two seeds, two rows; the same seed, the same row
    base = t.coordinates(np.full(len(t.free), 0.5))
    r1 = run_case(t.case(base), ctx).row
    r2 = run_case(t.case(dict(base, **{"sensors.noise_seed": base["sensors.noise_seed"] + 1.0})), ctx).row
    r3 = run_case(t.case(base), ctx).row
    assert r1["vdv"] != r2["vdv"] and same(r1["vdv"], r3["vdv"])


# --------------------------------------------------------------------------
# bad tables: one line, exit 2, nothing written
# --------------------------------------------------------------------------


BAD_FALSIFY = [
    ("budget = 0\nmethod = \"cma\"", "falsify.budget"),
    ("budget = 10\nmethod = \"anneal\"", "falsify.method"),
    ("budget = 10\nseed = -1", "falsify.seed"),
    ("budget = 10\nrounds = 3", "falsify"),
    ("method = \"cma\"", "falsify.budget"),
    ("budget = 10\nreplay = [\"no/such/folder\"]", "falsify.replay[0]"),
]


@pytest.mark.parametrize("table,key", BAD_FALSIFY)
def test_bad_falsify_table_exit_2_with_one_line(fault_dir, tmp_path, capsys, table, key):
    text = FAULT.format(req=fault_dir / "req.toml") + "\n[falsify]\n" + table + "\n"
    p = write(tmp_path, text)
    out = tmp_path / "out"
    for argv in (["check", str(p)], ["verify", str(p), "--out", str(out), "--workers", "1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and key in err[0] and "fix:" in err[0], err
    assert not out.exists()


BAD_SEARCH = [
    ('"inputs.pedal_speed" = [0.8, 1.2]', "unknown case parameter"),
    ('"body.M_v" = [1000.0, 1200.0]', "is in search and also in grid or random"),
    ('"inputs.pedal_time" = [-2.0, 0.0]', "makes scenario tip_in invalid"),
    ('"inputs.pedal_step" = [0.5, 4.0]', "outside 0 to 3"),
    ('"sensors.noise_seed" = [0.5, 10.0]', "whole numbers"),
    ('"inputs.slope" = { factor = [0.9, 1.1] }', "cannot be relative"),
]


@pytest.mark.parametrize("line,what", BAD_SEARCH)
def test_bad_sweep_search_exit_2_with_one_line(fault_dir, tmp_path, capsys, line, what):
    text = FAULT.format(req=fault_dir / "req.toml") + "\n[sweep.search]\n" + line + "\n"
    p = write(tmp_path, text)
    assert main(["check", str(p)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "sweep[0].search" in err[0] and what in err[0] and "fix:" in err[0], err


def test_negative_search_budget_is_bad_input(fault_dir, tmp_path, capsys):
    assert main(["verify", str(_campaign(fault_dir, name="neg.toml")), "--search-budget", "-1",
                 "--out", str(tmp_path / "o")]) == 2
    assert "--search-budget" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_cma_on_a_one_dimensional_box_spends_its_budget(fault_dir, tmp_path):
    text = FAULT.format(req=fault_dir / "req.toml").replace("points = [[2, 30.0], [2, 50.0]]", "points = [[2, 30.0]]")
    text = text.replace('"semi_axle.alpha_backlash" = { uniform = [0.6, 1.4], relative = true }\n', "")
    camp = load_campaign(write(tmp_path, text))
    ctx = Context.of(camp)
    [t] = find_targets(camp, ctx, load_campaign_requirements(camp), camp.seed)
    assert len(t.free) == 1
    r = search_target(t, ctx, 7, "cma", 3, workers=1)
    assert r.runs == 7 and len(r.history) == 7
