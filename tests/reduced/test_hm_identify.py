"""Identification of b_i on H_M (Sec. 4.3: "obtained from the time response")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivesynth.reduction import reduce
from drivesynth.reduction.identify import hm_step_response, linear_step_response

GEARS = (1, 2, 3, 4, 5)


def _cost(rm, gear, hm, b):
    op = hm["op"]
    x = linear_step_response(rm.a_with(gear, b), rm.B(gear), hm["t"], np.array([op["dT_e"], 0.0]))
    ye, yv = hm["d_omega_e"], hm["d_omega_v"]
    se, sv = np.sqrt(np.mean(ye ** 2)), np.sqrt(np.mean(yv ** 2))
    return np.sum(((x[:, 1] - ye) / se) ** 2) + np.sum(((x[:, 2] - yv) / sv) ** 2)


@pytest.mark.parametrize("gear", (1, 5))
def test_lsq_b_is_a_minimum_of_the_response_misfit(veh, rm, gear):
    hm = hm_step_response(veh, gear)
    b = rm.gears[gear].b
    c0 = _cost(rm, gear, hm, b)
    for f in (0.9, 1.1):
        assert c0 < _cost(rm, gear, hm, b * f)
    assert rm.gears[gear].fit.method == "lsq"
    assert math.isfinite(rm.gears[gear].fit.residual)


def test_experiment_keeps_clutch_closed_and_backlash_in_contact(rm):
    """Only the tire's hysteresis branch may change after the step: the dead zone is never crossed."""
    for g in GEARS + (-1,):
        fit = rm.gears[g].fit
        assert all(fsm == "tire" for fsm, _, _ in fit.hm_events_after_step), (g, fit.hm_events_after_step)
        assert fit.operating_point["dT_e"] > 0


def test_H_M_response_frequency_rises_with_gear(rm):
    f = [rm.gears[g].fit.f_HM_hz for g in GEARS]
    assert all(b > a for a, b in zip(f, f[1:])), f
    assert all(0.0 < rm.gears[g].fit.zeta_HM < 0.5 for g in GEARS)


def test_decay_method_matches_H_M_damping_ratio(veh):
    rd = reduce(veh, b_method="decay")
    for g in GEARS:
        assert rd.shuffle(g)["zeta"] == pytest.approx(rd.gears[g].fit.zeta_HM, rel=1e-6)
        assert rd.gears[g].k == reduce(veh).gears[g].k
