"""H_M, H_m and the controllers on gearboxes of 4, 6 and 8 forward gears, and the six-speed second car.

Expected values come from the spec (the ratios given) and from physics (a locked driveline turns at the
ratio of its gear; an anti-shuffle law damps the shuffle), never from the implementation.
"""

from __future__ import annotations

import numpy as np
import pytest
from gear_variants import DEFAULT, RATIOS, variant

from drivesynth.base.errors import InputError, SpecError
from drivesynth.base.signal import lowpass_zero_phase
from drivesynth.models.detailed import layout as L
from drivesynth.reduction import reduce
from drivesynth.sim.controllers import LinearController, speed_difference_damper
from drivesynth.sim.simulate import simulate
from drivesynth.spec import Scenario, default_vehicle_path, load_vehicle

DIESEL_PATH = default_vehicle_path().parent / "c_segment_diesel.toml"


@pytest.fixture(scope="module")
def diesel():
    return load_vehicle(DIESEL_PATH)


def scenario(veh, gear, speed_kmh, T_e, duration=1.0, lever=None, name="gears"):
    """A closed-clutch run in ``gear`` at ``speed_kmh`` with engine torque ``T_e`` (a number or (t, value))."""
    te = T_e if not isinstance(T_e, tuple) else {"t": list(T_e[0]), "value": list(T_e[1])}
    d = {"scenario": {"name": name, "description": "a run on a gearbox of any size", "duration": duration,
                      "dt": 0.01, "output_dt": 0.001},
         "initial": {"gear": gear, "speed_kmh": speed_kmh, "clutch": "close"},
         "inputs": {"T_e": te, "P_clutch": float(veh.clutch.P_max), "gear": gear if lever is None else lever,
                    "slope": 0.0, "T_brake": 0.0, "t_engine": 90.0}}
    return Scenario.from_dict(d, source=f"<{name}>")


def speed_for(veh, gear, omega_e=240.0):
    """The vehicle speed [km/h] that puts the engine at ``omega_e`` [rad/s] in ``gear``."""
    return omega_e / (veh.gear_ratio(gear) * veh.gearbox.tau_diff) * veh.tire.R_eff * 3.6


@pytest.mark.parametrize("n", [4, 6, 8])
def test_every_gear_turns_the_engine_at_its_ratio(n):
    """In each gear, clutch closed, the engine and the wheels turn at omega_e / omega_w = tau_i tau_diff."""
    veh = variant(n)
    for g in veh.forward_gears:
        res = simulate(veh, scenario(veh, g, speed_for(veh, g), 40.0, duration=0.5))
        assert res.ok and (res["gearbox"] == g).all()
        tail = slice(-100, None)                                      # the last 0.1 s
        ratio = np.mean(res["omega_e"][tail]) / np.mean(res["omega_w"][tail])
        assert ratio == pytest.approx(RATIOS[n][g - 1] * veh.gearbox.tau_diff, rel=2e-4), (n, g)
        assert res.energy.relative < 1e-6


def test_the_lever_walks_the_gearbox_fsm_through_every_gear_of_an_8_speed():
    """A request for 8th from 1st passes 2nd .. 7th, one state per sample (Fig. 13), and 8th is named."""
    veh = variant(8)
    res = simulate(veh, scenario(veh, 1, 15.0, 30.0, duration=0.3, lever={"t": [0.0, 0.1], "value": [1, 8],
                                                                         "interp": "step"}))
    shifts = [(r["from_id"], r["to_id"]) for r in res.events_table() if r["fsm"] == "gearbox"]
    assert shifts == [(g, g + 1) for g in range(1, 8)]
    assert [r["to"] for r in res.events_table() if r["fsm"] == "gearbox"][-1] == "8th"
    assert res["gearbox"][-1] == 8 and res.n_gears == 8
    assert res.energy.relative < 1e-6                                 # the synchroniser resets are booked


def test_the_report_draws_every_gear_of_the_gearbox():
    """A replayed shift through the 8-speed gearbox: the trace's gear panel has R, N and 1..8."""
    from types import SimpleNamespace

    from drivesynth.report.figures import trace_figure
    from drivesynth.verify.evidence import CASE_CHANNELS, Trace

    veh = variant(8)
    res = simulate(veh, scenario(veh, 1, 15.0, 30.0, duration=0.3, lever={"t": [0.0, 0.1], "value": [1, 8],
                                                                         "interp": "step"}))
    fig = trace_figure(SimpleNamespace(trace=Trace.of(res, CASE_CHANNELS), row={}, crossings=()), "8-speed")
    panel = next(p for p in fig["panels"] if p["ylabel"] == "gear")
    assert [t[1] for t in panel["yticks"]] == ["R", "N", "1", "2", "3", "4", "5", "6", "7", "8"]
    assert panel["ylim"][0] < -1 and 8 < panel["ylim"][1] < 9


def test_a_run_beyond_the_top_gear_is_refused_before_it_starts():
    with pytest.raises(SpecError) as ei:
        simulate(DEFAULT, scenario(variant(6), 6, 90.0, 40.0))
    msg = str(ei.value)
    assert "\n" not in msg and "initial.gear: gear 6 is beyond the top gear of vehicle default (5 forward" in msg


def test_hm_runs_in_the_top_gear_of_the_six_speed_car(diesel):
    """H_m of the second car: one closed-clutch system per gear; in 6th the engine turns at 6th's ratio."""
    rm = reduce(diesel)
    assert rm.forward_gears == (1, 2, 3, 4, 5, 6)
    res = simulate(diesel, scenario(diesel, 6, speed_for(diesel, 6, 180.0), 60.0, duration=0.5), model=rm)
    tail = slice(-100, None)
    assert np.mean(res["omega_e"][tail]) / np.mean(res["omega_w"][tail]) == pytest.approx(
        diesel.gear_ratio(6) * diesel.gearbox.tau_diff, rel=2e-4)
    # the shuffle rises with the gear (H_m's eigenvalues, eq. 44)
    f = [rm.shuffle(g)["f_n_hz"] for g in rm.forward_gears]
    assert all(b > a for a, b in zip(f, f[1:]))


def _shuffle_rms(res, t0=1.05, t1=2.5):
    """RMS [m/s^2] of the vehicle acceleration's oscillation (above 2 Hz) after the tip-in at 1 s."""
    fs = 1.0 / (res.t[1] - res.t[0])
    a = res["a_vehicle"]
    osc = a - lowpass_zero_phase(a, fs, 2.0)
    w = (res.t >= t0) & (res.t <= t1)
    return float(np.sqrt(np.mean(osc[w] ** 2)))


def test_lqr_in_sixth_gear_of_the_six_speed_car_damps_a_tip_in(diesel):
    """The LQR designed for 6th of the second car, run on H_M: a 20 -> 150 N m tip-in in 6th at 80 km/h
    shuffles far less than in open loop, and the car still accelerates as the driver asked."""
    from drivesynth.synth import lqr

    st = lqr.load_settings().model_dump(mode="json")
    st["design"]["gears"] = [6]
    st["lqr"].update(twist_rate_max=0.10, error_max=15.0)         # one value for every gear
    content = lqr.design(diesel, st)
    assert sorted(content["gears"]) == ["6"] and content["passthrough"]["gears"] == [-1, 0, 1, 2, 3, 4, 5]
    assert len(content["tip_out_reserve"]["reserve_by_gear"]) == 8        # gear slots -1, 0, 1..6
    ctrl = lqr.controller_from_gains(content)
    assert ctrl.A.shape == (8, 5, 5)
    sc = scenario(diesel, 6, 80.0, ([0.0, 1.0, 1.02, 3.0], [20.0, 20.0, 150.0, 150.0]), duration=3.0)
    lqr.prime(ctrl, diesel, sc)
    closed = simulate(diesel, sc, controller=ctrl)
    open_ = simulate(diesel, sc)
    assert closed.ok and (closed["gearbox"] == 6).all()
    assert _shuffle_rms(closed) < 0.6 * _shuffle_rms(open_)                  # the swing of the step itself
    assert _shuffle_rms(closed, 1.2) < 0.35 * _shuffle_rms(open_, 1.2)       # what is left 0.2 s after it
    tail = closed.t > 2.5
    assert np.mean(closed["a_vehicle"][tail]) == pytest.approx(np.mean(open_["a_vehicle"][tail]), rel=0.1)


def test_damper_per_gear_and_a_law_for_another_gearbox(diesel):
    """Six damper gains schedule the damper on the six gears; five are refused; a law stacked over the
    default car's 7 gear slots is refused on the six-speed car (it has 8)."""
    K = [2.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    c = speed_difference_damper(diesel, None, K)
    assert c.D.shape == (8, 1, 3)
    r6 = diesel.gear_ratio(6) * diesel.gearbox.tau_diff
    np.testing.assert_allclose(c.D[6 + 1, 0], [-6.0, 6.0 * r6, 1.0])
    with pytest.raises(InputError) as ei:
        speed_difference_damper(diesel, None, K[:5])
    assert "\n" not in str(ei.value) and "6 forward gears" in str(ei.value)
    sc = scenario(diesel, 6, 80.0, ([0.0, 0.3, 0.32, 1.5], [20.0, 20.0, 150.0, 150.0]), duration=1.5)
    damped = simulate(diesel, sc, controller=c)
    assert _shuffle_rms(damped, 0.35, 1.5) < 0.8 * _shuffle_rms(simulate(diesel, sc), 0.35, 1.5)
    five = speed_difference_damper(DEFAULT, None, 4.0)
    for method in ("fast", "exact", "reference"):
        with pytest.raises(InputError) as ei:
            simulate(diesel, sc, controller=five, method=method)
        assert "\n" not in str(ei.value) and "the vehicle has 6" in str(ei.value)
    with pytest.raises(InputError, match="the vehicle has 6"):
        simulate(diesel, sc, controller=five, model=reduce(diesel))
    # a law for every gear (no stack) runs on any gearbox, on every path
    passthrough = LinearController.static_gain([[0.0, 0.0, 1.0]])
    a = simulate(diesel, sc, controller=passthrough)
    np.testing.assert_allclose(a["omega_e"], simulate(diesel, sc)["omega_e"], rtol=1e-12)
    ex = simulate(diesel, sc, controller=passthrough, method="exact")
    assert ex.ok and np.max(np.abs(ex["omega_e"] - a["omega_e"])) < 1e-3 * np.max(a["omega_e"])


def test_mode_keys_are_one_to_one_on_an_8_speed_gearbox():
    """The exponential path caches one propagator per mode: the key of every (gear, clutch, springs,
    suspension, backlash, tire) of a 10-slot gearbox is distinct."""
    from drivesynth.models.detailed.linear import mode_key

    keys = set()
    mode = np.zeros(L.NM, dtype=np.int64)
    for g in range(-1, 9):
        for cl in range(3):
            for sp in range(8):
                for su in range(3):
                    for bl in range(3):
                        for ti in range(5):
                            mode[:] = 0
                            mode[L.M_GEAR], mode[L.M_CLUTCH], mode[L.M_SPRINGS] = g, cl, sp
                            mode[L.M_SUSP], mode[L.M_BACKLASH], mode[L.M_TIRE] = su, bl, ti
                            keys.add(int(mode_key.py_func(mode) if hasattr(mode_key, "py_func") else mode_key(mode)))
    assert len(keys) == 10 * 3 * 8 * 3 * 3 * 5
