"""Backlash crossings and the once-per-reversal property: synthetic event logs and real H_M runs."""

from __future__ import annotations

import numpy as np
import pytest

from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.params import build_params
from drivesynth.sim.controllers import speed_difference_damper
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.verify.backlash import (
    DOWN,
    FREE,
    UP,
    analyse,
    backlash_episodes,
    backlash_report,
    torque_reversals,
)

BL = L.M_BACKLASH


def ev(*rows):
    """Event rows (t, from, to, value) of the backlash FSM, with a clutch event mixed in."""
    out = [(0.0001, L.M_CLUTCH, 2, 1, 0.0)]
    out += [(t, BL, a, b, v) for t, a, b, v in rows]
    return np.array(out, float)


def test_crossing_rebound_and_closure():
    log = ev((1.00, UP, FREE, -0.9),    # leave Up
             (1.03, FREE, DOWN, -2.5),  # contact Down: a crossing, direction -1
             (1.20, DOWN, FREE, 0.5),   # leave Down
             (1.30, FREE, DOWN, -1.2),  # back on Down: a rebound
             (3.00, DOWN, FREE, 0.6),
             (3.04, FREE, UP, 2.8))     # a crossing up
    cr, rb, cl = backlash_episodes(log, UP)
    assert [(c.direction, c.t_leave, c.t_contact, c.impact_speed) for c in cr] == [(-1, 1.00, 1.03, -2.5),
                                                                                  (1, 3.00, 3.04, 2.8)]
    assert cr[0].time_in_gap == pytest.approx(0.03)
    assert [(r.side, r.impact_speed) for r in rb] == [(DOWN, -1.2)]
    assert cl == []
    rep = analyse(cr, rb, cl, +1, [(0.99, -1), (2.99, +1)])
    assert rep.holds
    f = rep.figures()
    assert f["bl_crossings"] == 2 and f["bl_rebounds"] == 1 and f["bl_contacts"] == 3
    assert f["bl_max_impact_speed"] == 2.8 and f["bl_max_time_in_gap"] == pytest.approx(0.04)
    assert f["bl_once_per_reversal"] == 1.0 and f["bl_back_crossings"] == 0


def test_start_in_the_gap_is_a_closure():
    cr, rb, cl = backlash_episodes(ev((0.37, FREE, UP, 1.2), (1.47, UP, FREE, -0.7), (1.60, FREE, UP, 1.1)), FREE)
    assert cr == [] and len(rb) == 1 and [(c.side, c.impact_speed) for c in cl] == [(UP, 1.2)]


def test_crossed_back_violates_the_property():
    # a tip-in (reversal up at 1.0) crossing up, then back down, then up again
    log = ev((1.04, DOWN, FREE, 0.5), (1.07, FREE, UP, 3.0), (1.22, UP, FREE, -1.4), (1.24, FREE, DOWN, -3.0),
             (1.31, DOWN, FREE, 0.9), (1.33, FREE, UP, 3.5))
    rep = analyse(*backlash_episodes(log, DOWN), -1, [(1.01, +1)])
    assert not rep.holds
    r = rep.reversals[0]
    assert (r.crossings, r.back_crossings, r.ok) == (2, 1, False)
    f = rep.figures()
    assert f["bl_max_crossings_per_reversal"] == 3 and f["bl_back_crossings"] == 1
    assert f["bl_once_per_reversal"] == 0.0
    assert [c.against for c in rep.crossings] == [False, True, False]


def test_crossing_without_a_reversal_is_against_the_initial_torque():
    rep = analyse(*backlash_episodes(ev((0.3, UP, FREE, -0.5), (0.33, FREE, DOWN, -1.0)), UP), +1, [])
    assert not rep.holds and rep.initial_back_crossings == 1


def test_zero_gap_crossing():
    cr, _, _ = backlash_episodes(ev((1.0, DOWN, UP, 0.8)), DOWN)
    assert len(cr) == 1 and cr[0].direction == 1 and cr[0].time_in_gap == 0.0


def test_reversals_with_hysteresis():
    t = np.arange(0, 4, 0.001)
    T = np.where(t < 1, -50.0, 50.0)
    T[(t > 2) & (t < 2.5)] = -3.0          # inside the band: not a reversal
    T[t >= 3] = -40.0
    init, revs = torque_reversals(t, T, band=5.0)
    assert init == -1
    assert [(round(a, 3), d) for a, d in revs] == [(1.0, 1), (3.0, -1)]
    init, revs = torque_reversals(t, np.where(t < 0.5, 0.0, 20.0), band=5.0)
    assert init == 0 and revs == [(0.5, 1)]
    assert torque_reversals(t, np.zeros_like(t)) == (0, [])


# --------------------------------------------------------------------------
# real runs
# --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def test_real_tip_out_tip_in(veh):
    scen = load_scenario(scenario_path("tip_out_tip_in_2nd")).for_vehicle(veh)
    res = simulate(veh, scen)
    rep = backlash_report(res, build_params(veh), scen)
    # the demand reverses twice: to coast at the tip-out (1 s), to drive at the tip-in (3 s)
    assert [d for _, d in ((r.time, r.direction) for r in rep.reversals)] == [-1, 1]
    assert rep.reversals[0].time == pytest.approx(1.0, abs=0.03)
    assert rep.reversals[1].time == pytest.approx(3.0, abs=0.03)
    assert rep.initial_direction == 1
    # one crossing each way, in the reversal's direction; the shuffle's rebounds stay on one flank
    assert [c.direction for c in rep.crossings] == [-1, 1]
    assert [c.reversal for c in rep.crossings] == [0, 1]
    assert rep.holds
    contacts = {round(t, 9): v for t, f, a, b, v in res.events if int(f) == BL and int(a) == FREE}
    for c in rep.crossings:
        assert c.t_leave > rep.reversals[c.reversal].time
        assert 0.0 < c.time_in_gap < 0.1
        assert c.impact_speed == contacts[round(c.t_contact, 9)]   # the logged omega_diff - omega_w
        assert np.sign(c.impact_speed) == c.direction
    assert len(rep.crossings) + len(rep.rebounds) == len(res.backlash_contacts())
    # the scenario's inputs sampled once by the caller give the same report
    assert backlash_report(res, build_params(veh), scen, inputs=scen.sample_inputs()).as_dict() == rep.as_dict()


def test_destabilising_damper_crosses_back(veh):
    scen = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh)  # inputs relative to the vehicle: its SI numbers
    res = simulate(veh, scen, controller=speed_difference_damper(veh, 2, -1.5))
    rep = backlash_report(res, build_params(veh), scen)
    assert not rep.holds
    assert rep.figures()["bl_back_crossings"] >= 5
    good = simulate(veh, scen, controller=speed_difference_damper(veh, 2, 4.0))
    rep_good = backlash_report(good, build_params(veh), scen)
    assert rep_good.holds and len(rep_good.crossings) == 1
    assert rep_good.figures()["bl_max_impact_speed"] < rep.figures()["bl_max_impact_speed"]
