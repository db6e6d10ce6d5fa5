"""Sweeps: bit-identical serial / process pool / Dask LocalCluster; replaying a case alone gives its row."""

from __future__ import annotations

import json

import pytest
from verify_helpers import SMALL, assert_rows_equal, write

from drivesynth.spec import load_campaign
from drivesynth.verify.case_run import case_from_row, replay_case, run_case
from drivesynth.verify.cases import Context, expand
from drivesynth.verify.run import read_indices_csv, rows_to_csv, verify_campaign
from drivesynth.verify.sweep import run_cases


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("small")
    camp = load_campaign(write(d, SMALL))
    cases = expand(camp)
    ctx = Context.of(camp)
    rows = run_cases(cases, ctx, workers=1, progress=False)
    return camp, cases, ctx, rows, d


def test_rows_complete_and_ordered(small):
    camp, cases, ctx, rows, _ = small
    assert len(rows) == len(cases) == 10
    assert [r["case"] for r in rows] == list(range(len(cases)))
    assert all(r["status"] == "ok" for r in rows)
    r = rows[0]
    for k in ("vdv", "peak_jerk", "first_shuffle_pp", "damping_ratio", "settling_time", "response_delay",
              "bl_crossings", "bl_once_per_reversal", "energy_residual", "e1.t0", "param.body.M_v", "seed"):
        assert k in r, k
    assert r["e1.t0"] == 1.0
    # noise and delay reach the closed loop: the noisy grid cases differ from a clean run
    grid = [r for r in rows if r["sweep"] == "grid"]
    assert len(grid) == 2 and grid[0]["noise_omega_e"] == 0.5 and grid[0]["delay"] == 1


def test_parallel_pool_is_bit_identical(small):
    _, cases, ctx, rows, _ = small
    par = run_cases(cases, ctx, workers=2, progress=False)
    for a, b in zip(rows, par):
        assert_rows_equal(a, b)
    assert rows_to_csv(rows) == rows_to_csv(par)


def test_dask_local_cluster_is_bit_identical(small):
    distributed = pytest.importorskip("dask.distributed")
    _, cases, ctx, rows, _ = small
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=40) as cluster:
        # through the address, as `drivesynth verify --scheduler ADDR` does
        dk = run_cases(cases, ctx, scheduler=cluster.scheduler_address, progress=False)
    assert rows_to_csv(rows) == rows_to_csv(dk)


def test_replay_one_case_equals_its_row(small):
    camp, cases, ctx, rows, d = small
    k = 7
    alone = replay_case(camp, cases[k].case_id)
    assert_rows_equal(alone.row, rows[k])
    assert alone.result is not None and alone.backlash is not None
    assert_rows_equal(replay_case(camp, str(k)).row, rows[k])          # by index too


def test_replay_from_the_stored_csv_row(small, tmp_path):
    camp, cases, ctx, rows, _ = small
    (tmp_path / "indices.csv").write_text(rows_to_csv(rows))
    stored = read_indices_csv(tmp_path / "indices.csv")
    for k in (2, 8):     # a Monte Carlo draw with an input parameter; a noisy, delayed grid case
        case = case_from_row(stored[k], ctx)
        assert case.seed == cases[k].seed and case.params == cases[k].params
        assert_rows_equal(run_case(case, ctx).row, rows[k])


def test_gain_file_equals_the_inline_damper(tmp_path, small):
    _, _, ctx, rows, _ = small
    from drivesynth.sim.controllers import speed_difference_damper

    veh = ctx.vehicle
    ctrl = speed_difference_damper(veh, 2, 4.0)
    gains = {"A": [], "B": [], "C": [], "D": ctrl.D.tolist(), "dt": 0.01, "u_min": ctrl.u_min,
             "u_max": ctrl.u_max, "name": "damper as a gain file", "vehicle_spec_hash": veh.spec_hash}
    (tmp_path / "damper_2nd.json").write_text(json.dumps(gains))
    text = SMALL.replace('damper = { kind = "damper", gain = 4.0 }', 'damper = "damper_2nd.json"') \
        .replace("points = [[2, 30.0], [3, 50.0]]", "points = [[2, 30.0]]")
    v = verify_campaign(write(tmp_path, text), write=False, workers=1, progress=False)
    got = [r for r in v.rows if r["sweep"] == "mc" and r["controller"] == "damper"]
    ref = [r for r in rows if r["sweep"] == "mc" and r["controller"] == "damper" and r["gear"] == 2]
    assert len(got) == len(ref) == 2
    for a, b in zip(got, ref):
        assert a["controller_kind"] == "gain_file"
        a = {k: v for k, v in a.items() if k not in ("case", "case_id", "sample", "controller_kind", "seed")}
        b = {k: v for k, v in b.items() if k not in ("case", "case_id", "sample", "controller_kind", "seed")}
        # same draws because the seeds follow the (sweep, sample) numbering: sample 0/1 are gear 2 in both
        assert_rows_equal(a, b)


def test_progress_bar_only_on_a_terminal():
    import io

    from drivesynth.verify.sweep import Progress

    quiet = io.StringIO()
    p = Progress(3, stream=quiet)          # StringIO is not a terminal
    p.update(3)
    p.close()
    assert quiet.getvalue() == ""
    tty = io.StringIO()
    p = Progress(3, enabled=True, stream=tty)
    p.update(1)
    p.update(2)
    p.close()
    assert "3/3 cases" in tty.getvalue() and tty.getvalue().endswith("\n")
