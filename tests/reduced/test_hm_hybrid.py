"""H_m as a hybrid model, simulated through drivesynth.reduction.simulate(model="Hm")."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.models.reduced import layout as RL
from drivesynth.reduction import simulate
from drivesynth.sim.context import input_schedule
from drivesynth.sim.derived import DERIVED
from drivesynth.sim.result import SimulationResult
from drivesynth.spec import Scenario, load_scenario, scenario_path

SCEN = ("launch_1st", "shift_2_3", "tip_out_tip_in_2nd", "slope_start")


@pytest.fixture(scope="module")
def runs(veh):
    out = {}
    for name in SCEN:
        sc = load_scenario(scenario_path(name))
        v = sc.apply_to(veh)
        out[name] = (simulate(v, sc), simulate(v, sc, model="Hm"))
    return out


def _scenario(**kw):
    d = {"scenario": {"name": kw.get("name", "t"), "description": "test", "duration": kw.get("duration", 2.0),
                      "dt": 0.01, "output_dt": 0.001},
         "initial": {"gear": kw.get("gear", 3), "speed_kmh": kw.get("speed_kmh", 50.0), "clutch": "close"},
         "inputs": {"T_e": kw.get("T_e", 30.0), "P_clutch": 165822.0, "gear": kw.get("gear", 3), "slope": 0.0,
                    "T_brake": 0.0, "t_engine": kw.get("t_engine", 110.0)}}
    return Scenario.from_dict(d)


@pytest.mark.parametrize("name", SCEN)
def test_runs_cleanly_and_conserves_energy(runs, name):
    _, hm = runs[name]
    assert isinstance(hm, SimulationResult) and hm.model == "H_m"
    assert hm.ok and hm.counters["chatter_samples"] == 0
    assert hm.energy.relative < 1e-9
    assert hm.clutch_power.residual_rel < 1e-9
    assert hm["P_th"].min() >= -1e-9          # slip power is dissipated, never gained


def test_result_has_H_M_columns(runs):
    hM, hm = runs["launch_1st"]
    names_M = [c[0] for c in hM.columns()]
    names_m = [c[0] for c in hm.columns()]
    assert names_m[:len(names_M)] == names_M
    assert names_m[len(names_M):] == ["alpha_t", "T_load"]
    assert hm.t.shape == hM.t.shape and hm.x.shape == hM.x.shape
    for s in ("alpha_springs", "alpha_p", "alpha_dw", "alpha_tire"):
        assert np.isnan(hm[s]).all()
    for s in ("T_springs", "T_p", "T_tire"):
        assert np.isnan(hm[s]).all()
    np.testing.assert_array_equal(hm["omega_w"], hm["omega_vehicle"])
    np.testing.assert_array_equal(hm["omega_p"], hm["omega_clutch"])
    for f in ("clutch_springs", "suspension", "backlash", "tire"):
        assert (hm[f] == RL.ABSENT).all()
    assert {d[0] for d in DERIVED} <= set(names_m)


def test_launch_slip_time_and_event_sequence(runs):
    hM, hm = runs["launch_1st"]
    seq = lambda r: [(e["fsm"], e["from"], e["to"]) for e in r.events_table() if e["fsm"] in ("clutch", "gearbox")]
    assert seq(hm) == seq(hM) == [("clutch", "Open", "Slip"), ("clutch", "Slip", "Close")]
    slip = lambda r: np.sum(r["clutch"] == L.CLUTCH_SLIP) * (r.t[1] - r.t[0])
    assert abs(slip(hm) / slip(hM) - 1) <= 0.10          # the slip-time target (Sec. 4.6)
    # lock-up: engine and plate at one speed from then on
    i = np.argmax(hm["clutch"] == L.CLUTCH_CLOSE)
    np.testing.assert_array_equal(hm["omega_e"][i:], hm["omega_clutch"][i:])


def test_shift_follows_the_gearbox_fsm_and_holds_neutral(runs, rm):
    hM, hm = runs["shift_2_3"]
    ev = lambda r: [(e["fsm"], e["from"], e["to"], round(e["time"], 6)) for e in r.events_table()
                    if e["fsm"] == "gearbox" or e["to"] == "Open"]
    assert ev(hm) == ev(hM)
    n = hm["gearbox"] == 0
    assert n.any()
    assert (hm["alpha_t"][n] == 0).all() and (hm["T_sma"][n] == 0).all()
    # engaging 3rd: the ideal synchroniser brings omega_clutch onto r_3 omega_v (the first output
    # after it is 1 ms later, in which the free plate only coasts on B_p)
    k = int(np.argmax(hm["gearbox"] == 3))
    r = rm.gears[3].ratio
    mis = hm["omega_clutch"] - r * hm["omega_vehicle"]
    assert abs(mis[k - 1]) > 20.0 and abs(mis[k]) < 0.01 * abs(mis[k - 1])
    # the clutch re-engages, slips and locks once, like H_M's
    lock = lambda res: [e["time"] for e in res.events_table() if e["fsm"] == "clutch" and e["to"] == "Close"]
    assert len(lock(hm)) == len(lock(hM)) == 1


def test_synchroniser_conserves_momentum_and_books_the_loss(veh, rm):
    from drivesynth.models.reduced import hybrid as RH

    P = RH.HmParams(rm)
    x = np.zeros(RL.NX)
    x[RL.OMEGA_E], x[RL.OMEGA_C], x[RL.OMEGA_V] = 150.0, 120.0, 20.0
    mode = np.full(L.NM, RL.ABSENT, dtype=np.int64)
    mode[L.M_CLUTCH], mode[L.M_GEAR] = L.CLUTCH_OPEN, 0
    mem = np.zeros(L.NMEM)
    ev, cnt = np.zeros((4, 5)), np.zeros(10, dtype=np.int64)
    r = rm.gears[2].ratio
    p0 = P.J_c * x[RL.OMEGA_C] + P.J_v * x[RL.OMEGA_V] / r
    e0 = RH.kinetic_energy(x, P)
    RH.shift_gear(0.0, x, mode, mem, P, 2, ev, cnt)
    assert x[RL.OMEGA_C] == pytest.approx(r * x[RL.OMEGA_V], rel=1e-12)
    assert P.J_c * x[RL.OMEGA_C] + P.J_v * x[RL.OMEGA_V] / r == pytest.approx(p0, rel=1e-12)
    assert x[RL.OMEGA_E] == 150.0                      # the open clutch leaves the engine alone
    assert mem[L.MEM_W_RESET] == pytest.approx(e0 - RH.kinetic_energy(x, P), rel=1e-12)
    assert mem[L.MEM_W_RESET] > 0


def test_closed_clutch_run_equals_the_linear_system(veh, rm):
    """tip-in in 2nd, road loads that eq. 42 takes as inputs removed: the hybrid run is eq. 42's response."""
    sc = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh)     # its inputs in this car's SI numbers
    lin = dataclasses.replace(rm, air_coef=0.0, T_roll=0.0)
    hm = simulate(veh, sc, model=lin)
    assert (hm["clutch"] == L.CLUTCH_CLOSE).all()
    sys = lin.statespace(2)
    x0 = [hm["alpha_t"][0], hm["omega_e"][0], hm["omega_vehicle"][0]]
    # inputs are held over each 10 ms sample: simulate the LTI with the same zero-order hold
    te = input_schedule(sc)[:, L.U_TE]
    u = np.vstack([te - lin.T_offset, np.zeros_like(te)])
    sysd = control.c2d(sys, sc.dt, "zoh")
    k = np.arange(0, hm.t.size - 1, 10)
    resp = control.forced_response(sysd, hm.t[k], u, X0=x0)
    np.testing.assert_allclose(resp.outputs[0], hm["omega_e"][k], rtol=1e-5)
    np.testing.assert_allclose(resp.outputs[1], hm["omega_vehicle"][k], rtol=1e-5)


def test_steady_state_cruise_is_the_force_balance_of_H_m_and_H_M(veh, rm):
    """Remark 4.6.1: the merged inertias and frictions give H_M's steady state.  At the torque of the
    force balance both models hold their speed; with H_M's friction table H_m's balance is H_M's."""
    from drivesynth.models.detailed.crankshaft import t_fric
    from drivesynth.models.detailed.params import build_params

    gear, v_kmh, temp = 3, 60.0, 110.0
    r = rm.gears[gear].ratio
    wv = v_kmh / 3.6 / rm.R_eff
    we = r * wv
    road = rm.air_coef * wv * wv + rm.T_roll
    te_HM = float(t_fric(build_params(veh), we, temp)) + rm.B_p * we + (rm.b_v_eq * wv + road) / r
    te_Hm = rm.b_e * we + rm.T_offset + rm.B_p * we + (rm.b_v_eq * wv + road) / r
    hM = simulate(veh, _scenario(gear=gear, speed_kmh=v_kmh, T_e=te_HM, t_engine=temp))
    hm = simulate(veh, _scenario(gear=gear, speed_kmh=v_kmh, T_e=te_Hm, t_engine=temp), model="Hm")
    ht = simulate(veh, _scenario(gear=gear, speed_kmh=v_kmh, T_e=te_HM, t_engine=temp),
                  model=rm.with_table_friction())
    for res in (hM, hm, ht):
        v = res["v_vehicle_kmh"]
        assert np.max(np.abs(v - v_kmh)) < 1e-4 * v_kmh, res.model
    # the spring carries the road load at the wheel
    assert hm["alpha_t"][-1] * rm.gears[gear].k == pytest.approx(rm.b_v_eq * wv + road, rel=1e-6)
    # the torque difference is the friction line's error alone
    assert te_Hm - te_HM == pytest.approx(rm.b_e * we + rm.T_offset - float(t_fric(build_params(veh), we, temp)))


def test_controllers_run_on_H_m(veh):
    from drivesynth.sim.controllers import LinearController

    sc = load_scenario(scenario_path("tip_in_2nd"))
    ctl = LinearController(A=np.zeros((0, 0)), B=np.zeros((0, 3)), C=np.zeros((1, 0)),
                           D=np.array([[0.0, 0.0, 1.0]]), dt=sc.dt)     # passes the driver's demand through
    open_loop = simulate(veh, sc, model="Hm")
    closed = simulate(veh, sc, model="Hm", controller=ctl)
    np.testing.assert_allclose(closed["omega_e"], open_loop["omega_e"], rtol=1e-12)
    assert closed.u_command is not None and closed.u_command.shape == (sc.n_samples,)


def test_bad_model_and_mismatched_vehicle(veh, rm):
    sc = load_scenario(scenario_path("tip_in_2nd"))
    with pytest.raises(InputError, match="model"):
        simulate(veh, sc, model="Hx")
    other = veh.model_copy_with({"body.M_v": 1300.0})
    with pytest.raises(InputError, match="reduced model was built"):
        simulate(other, sc, model=rm)
    with pytest.raises(InputError, match="method"):
        simulate(veh, sc, model="Hm", method="turbo")
