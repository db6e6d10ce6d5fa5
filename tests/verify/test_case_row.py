"""A case's row from its parts: the plant, its simulation alone, the row; design controllers reused."""

from __future__ import annotations

import dataclasses

import pytest
from verify_helpers import assert_rows_equal

from drivesynth.spec import campaign_path, load_campaign
from drivesynth.verify.case_run import build_controller, case_plant, case_row, run_case
from drivesynth.verify.cases import Context, expand


@pytest.fixture(scope="module")
def ci():
    camp = load_campaign(campaign_path("ci"))
    return expand(camp), Context.of(camp)


def _pick(cases, controllers, per=2):
    out = []
    for name in controllers:
        out += [c for c in cases if c.controller == name][:per]
    return out


def test_reused_design_controllers_give_the_rows_of_fresh_ones(ci):
    """The MPC, the LQR and the shift / launch plans are built once per thread and reused: every case,
    run after others on the same controller object, has the row of a run on a freshly built one."""
    cases, ctx = ci
    picks = _pick(cases, ["mpc", "lqr", "shift", "launch"])
    picks = picks + picks[::-1]          # each controller runs again after the others
    spec = ctx.controllers["mpc"]
    assert build_controller(spec, None, 2, 0.01, reuse=True) is build_controller(spec, None, 2, 0.01, reuse=True)
    assert build_controller(spec, None, 2, 0.01) is not build_controller(spec, None, 2, 0.01)
    for c in picks:
        reused = run_case(c, ctx).row
        plant = case_plant(c, ctx)
        fresh = build_controller(ctx.controllers[c.controller], plant.vehicle, plant.scenario.initial.gear,
                                 plant.scenario.dt)
        assert fresh is not plant.controller
        plant = dataclasses.replace(plant, controller=fresh)
        assert_rows_equal(reused, case_row(c, ctx, plant, plant.simulate()).row)


def test_a_row_from_the_plant_and_its_simulation_is_the_cases_row(ci):
    """run_case is case_plant, CasePlant.simulate and case_row (what the sweep benchmark times apart)."""
    cases, ctx = ci
    for c in _pick(cases, ["open_loop", "damper"], per=1) + [c for c in cases if c.sweep == "noisy"][:1]:
        plant = case_plant(c, ctx)
        res = plant.simulate()
        kept = case_row(c, ctx, plant, res, keep=True)
        assert kept.result is res and kept.scenario is plant.scenario and kept.vehicle is plant.vehicle
        assert_rows_equal(kept.row, run_case(c, ctx).row)


def test_cases_run_on_the_campaigns_method_and_both_methods_agree(ci, tmp_path):
    """[campaign] method picks the integrator of every case (exact by default); the same case on the
    exponential path and on the Dormand-Prince kernel gives the same driveability within the two paths'
    accuracy, and a campaign that states the fast path runs on it."""
    cases, ctx = ci
    assert ctx.method == "exact"
    fast_ctx = dataclasses.replace(ctx, method="fast")
    for c in _pick(cases, ["open_loop", "damper", "mpc"], per=1):
        exact = run_case(c, ctx, keep=True)
        fast = run_case(c, fast_ctx, keep=True)
        assert exact.result.method == "exact" and fast.result.method == "fast"
        assert exact.result.counters["exact_steps"] > 0 and "exact_steps" not in fast.result.counters
        for k in ("peak_jerk", "vdv", "first_shuffle_pp", "bl_max_impact_speed"):
            a, b = exact.row[k], fast.row[k]
            assert a == pytest.approx(b, rel=5e-3, abs=1e-6), (c.case_id, k, a, b)
    text = campaign_path("ci").read_text(encoding="utf-8").replace("[campaign]\n", '[campaign]\nmethod = "fast"\n', 1)
    f = tmp_path / "ci_fast.toml"
    f.write_text(text.replace('"../', '"' + str(campaign_path("ci").parent.parent) + "/"), encoding="utf-8")
    assert Context.of(load_campaign(f)).method == "fast"
