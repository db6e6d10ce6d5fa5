"""The controller protocol: one law, the same on the compiled, Python and reference paths."""

import numpy as np
import pytest

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.sim.controllers import LinearController, speed_difference_damper, tip_out_reserve
from drivesynth.sim.protocol import ClutchPressureController, Controller, MatrixController, SplitController, StartsAtRun
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path
from drivesynth.spec.gears import n_slots


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def _observer_like(veh, dt=0.01):
    """A 2-state LTI with E feedback and gear-dependent gains (exercises every matrix)."""
    k = n_slots(veh.n_gears)                # gear slots -1, 0, 1..N
    A, B, C = np.zeros((k, 2, 2)), np.zeros((k, 2, 3)), np.zeros((k, 1, 2))
    D, E = np.zeros((k, 1, 3)), np.zeros((k, 2))
    for gi in range(k):
        A[gi] = [[0.6, 0.1], [0.0, 0.5]]
        B[gi] = [[0.01, -0.02 * (gi + 1), 0.0], [0.0, 0.0, 0.1]]
        C[gi] = [[-0.5, 0.3]]
        D[gi] = [[-0.8, 0.8 * (gi + 2), 1.0]]
        E[gi] = [0.002, -0.001]
    return LinearController(A, B, C, D, E, dt=dt, u_min=-40.0, u_max=120.0, name="test lti")


class _PythonOnly:
    """The same law through the generic protocol (forces the per-sample Python path)."""

    def __init__(self, lin):
        self.lin = lin
        self.dt = lin.dt
        self.u_min, self.u_max = lin.u_min, lin.u_max
        self.ref_names = lin.ref_names

    def reset(self):
        self.lin.reset()

    def output(self, t, y, ref, gear):
        return self.lin.output(t, y, ref, gear)

    def update(self, u):
        self.lin.update(u)


@pytest.mark.parametrize("delay", [0, 2])
def test_compiled_python_and_reference_run_the_same_law(veh, delay):
    scen = load_scenario(scenario_path("tip_out_tip_in_2nd"))
    lin = _observer_like(veh)
    a = simulate(veh, scen, controller=lin, delay=delay)
    b = simulate(veh, scen, controller=_PythonOnly(_observer_like(veh)), delay=delay)
    c = simulate(veh, scen, controller=_PythonOnly(_observer_like(veh)), delay=delay, method="reference")
    # the compiled and the per-sample paths integrate the same way; only the summation order of
    # the controller's matrix products differs (numpy vs the compiled loop), a few ulps that the
    # plant carries on: the commands agree to well below the 1e-6 integration tolerance of N m
    np.testing.assert_allclose(a.u_command, b.u_command, rtol=0, atol=1e-4)
    # the reference path integrates differently, the commands agree to the integration accuracy
    np.testing.assert_allclose(a.u_command, c.u_command, rtol=0, atol=2e-3 * np.ptp(a.u_command))
    assert a.u_command.max() <= lin.u_max and a.u_command.min() >= lin.u_min


def test_speed_dependent_upper_limit_is_the_same_on_every_path(veh):
    """A full-load-like curve as the upper limit: the compiled loop interpolates it at the measured engine
    speed every sample, exactly as the Python law does; where it binds the command sits on the curve."""
    scen = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh)  # inputs relative to the vehicle: its SI numbers
    w = np.array([100.0, 200.0, 300.0, 400.0])
    T = np.array([30.0, 50.0, 40.0, 60.0])   # binding: the tip-in asks for 80 N m at ~240-300 rad/s
    ff = lambda: LinearController.static_gain([[0.0, 0.0, 1.0]], u_min=0.0, u_max=120.0,
                                              u_max_curve=(w, T))   # T_e = demand, clipped
    a = simulate(veh, scen, controller=ff())
    b = simulate(veh, scen, controller=_PythonOnly(ff()))
    np.testing.assert_array_equal(a.u_command, b.u_command)
    # the limit at the sampled engine speed (no sensor noise: the measured speed is the state)
    k = np.arange(a.u_command.size)
    we = np.interp(k * scen.dt, a.t, a["omega_e"])
    lim = np.interp(we, w, T)
    dem = np.asarray(scen.sample_inputs(k.size)["T_e"], float)
    bound = dem > lim + 1.0
    assert bound.sum() > 100
    np.testing.assert_allclose(a.u_command[bound], lim[bound], atol=1e-6)
    np.testing.assert_allclose(a.u_command[~bound], np.minimum(dem, lim)[~bound], atol=1e-6)
    with pytest.raises(ValueError, match="u_max_curve"):
        LinearController.static_gain([[0.0, 0.0, 1.0]], u_max_curve=([2.0, 1.0], [1.0, 2.0]))


def test_delay_shifts_the_command(veh):
    scen = load_scenario(scenario_path("tip_in_2nd"))
    ctrl = speed_difference_damper(veh, None, 0.0)   # pure feed-through of the demand
    a = simulate(veh, scen, controller=ctrl, delay=0)
    b = simulate(veh, scen, controller=ctrl, delay=3)
    np.testing.assert_array_equal(b.u_command[3:], a.u_command[:-3])


def test_damper_damps_shuffle(veh):
    scen = load_scenario(scenario_path("tip_in_2nd"))
    ol = simulate(veh, scen)
    cl = simulate(veh, scen, controller=speed_difference_damper(veh, None, 2.0))
    t = ol.t
    m = t > 2.0   # after the first shuffle periods
    osc = lambda r: np.ptp(r["a_vehicle"][m])
    assert osc(cl) < 0.5 * osc(ol)


def test_scheduled_damper_is_off_in_neutral(veh):
    ctrl = speed_difference_damper(veh, None, 2.0)
    assert np.allclose(ctrl.D[0 + 1, 0], [0.0, 0.0, 1.0])
    r2 = veh.gear_ratio(2) * veh.gearbox.tau_diff
    assert np.allclose(ctrl.D[2 + 1, 0], [-2.0, 2.0 * r2, 1.0])


def test_tip_out_reserve_is_causal_and_fades():
    """The reserve starts at the sample the demand reaches the floor, decays with tau, follows the gear of
    each sample, never lowers the demand, and ends when the demand leaves the floor."""
    dt, tau = 0.01, 0.5
    d = np.r_[np.full(100, 80.0), np.zeros(300), np.full(50, 30.0), np.zeros(50)]
    gear = np.r_[np.full(250, 2), np.full(250, 5)]
    R = [0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]                    # engine side, gears -1..5
    out = tip_out_reserve(d, gear, dt, 0.0, R, tau)
    assert np.all(out >= d)
    np.testing.assert_array_equal(out[:100], d[:100])          # nothing before the tip-out
    k = np.arange(150)
    np.testing.assert_allclose(out[100:250], 2.0 * np.exp(-k * dt / tau))    # 2nd gear's reserve
    np.testing.assert_allclose(out[250:400], 5.0 * np.exp(-(k + 150) * dt / tau))   # the lever moved to 5th
    np.testing.assert_array_equal(out[400:450], d[400:450])    # off the floor: the demand itself
    np.testing.assert_allclose(out[450:], 5.0 * np.exp(-np.arange(50) * dt / tau))   # a new tip-out restarts it
    # a run that starts at the floor has had no tip-out: nothing until the demand has been above it
    start = np.r_[np.zeros(50), np.full(50, 30.0), np.zeros(50)]
    shaped = tip_out_reserve(start, np.full(150, 2), dt, 0.0, R, tau)
    np.testing.assert_array_equal(shaped[:100], start[:100])
    assert shaped[100] == pytest.approx(2.0)
    # causal: the shaped value at k depends on the demand up to k only
    d2 = d.copy()
    d2[300:] = 55.0
    np.testing.assert_array_equal(tip_out_reserve(d2, gear, dt, 0.0, R, tau)[:300], out[:300])


def test_damper_gain_per_gear(veh):
    """Five gains schedule the damper on the engaged gear: T_e = T_d - K_g (omega_e - r_g omega_v)."""
    K = [1.0, 2.0, 3.0, 12.0, 16.0]
    c = speed_difference_damper(veh, None, K)
    for g in range(1, 6):
        r = float(veh.gear_ratio(g)) * float(veh.gearbox.tau_diff)
        np.testing.assert_allclose(c.D[g + 1, 0], [-K[g - 1], K[g - 1] * r, 1.0])
    np.testing.assert_allclose(c.D[1, 0], [0.0, 0.0, 1.0])       # neutral: the demand
    np.testing.assert_allclose(c.D[0, 0, 0], -K[0])              # reverse: 1st gear's gain
    one = speed_difference_damper(veh, None, 4.0)
    np.testing.assert_array_equal(one.D, speed_difference_damper(veh, None, [4.0] * 5).D)
    with pytest.raises(InputError, match="gain: 2 values, and vehicle default has 5 forward gears"):
        speed_difference_damper(veh, None, [1.0, 2.0])


class _StepOnly:
    """Only what the protocol asks: dt, reset(), step(t, y, ref, gear) (the demand fed through)."""

    def __init__(self, dt=0.01):
        self.dt = dt
        self.resets = 0
        self.gears = set()

    def reset(self):
        self.resets += 1

    def step(self, t, y, ref, gear=None):
        self.gears.add(gear)
        return float(ref[0])


def test_controller_with_only_dt_reset_step_runs(veh):
    """A bare Controller runs once per sample from Python with the engaged gear; it gives the same
    commands as the compiled feed-through of the demand."""
    scen = load_scenario(scenario_path("tip_in_2nd"))
    bare = _StepOnly()
    assert isinstance(bare, Controller) and not isinstance(bare, SplitController)
    a = simulate(veh, scen, controller=bare)
    assert a.ok and bare.resets == 1 and bare.gears == {2}
    b = simulate(veh, scen, controller=LinearController.static_gain([[0.0, 0.0, 1.0]]))
    np.testing.assert_array_equal(a.u_command, b.u_command)

    class ThreeArgs(_StepOnly):          # the protocol's earlier step(t, y, ref): run without the gear
        def step(self, t, y, ref):
            return float(ref[0])

    c = simulate(veh, scen, controller=ThreeArgs())
    np.testing.assert_array_equal(c.u_command, a.u_command)


class _PressureCommanding(_StepOnly):
    """Feeds the demand through and opens the clutch from t = 1 s (clutch_pressure)."""

    def __init__(self):
        super().__init__()
        self.p_seen = []

    def clutch_pressure(self, t, y, ref, p_scheduled, gear=None):
        self.p_seen.append(p_scheduled)
        return p_scheduled if t < 1.0 - 1e-9 else 0.0


def test_controller_commanding_the_clutch_pressure_gets_it_applied(veh):
    scen = load_scenario(scenario_path("tip_in_2nd")).for_vehicle(veh)  # inputs relative to the vehicle: its SI numbers
    ctrl = _PressureCommanding()
    assert isinstance(ctrl, ClutchPressureController)
    r = simulate(veh, scen, controller=ctrl)
    p_sched = float(scen.sample_inputs(1)["P_clutch"][0])
    assert ctrl.p_seen and set(ctrl.p_seen) == {p_sched}     # the scenario's pressure is offered
    before, after = r.t < 1.0 - 1e-9, r.t > 1.0 + 1e-9
    np.testing.assert_array_equal(r["P_clutch"][before], p_sched)
    np.testing.assert_array_equal(r["P_clutch"][after], 0.0)
    assert np.all(r["clutch"][after] == L.CLUTCH_OPEN) and np.all(r["clutch"][before] == L.CLUTCH_CLOSE)
    # without clutch_pressure the scenario's pressure stays
    np.testing.assert_array_equal(simulate(veh, scen, controller=_StepOnly())["P_clutch"], p_sched)


def test_controller_without_step_is_refused_in_one_line(veh):
    scen = load_scenario(scenario_path("tip_in_2nd"))

    class NoStep:
        dt = 0.01

        def reset(self):
            pass

    with pytest.raises(InputError, match=r"controller NoStep: lacks step\(t, y, ref, gear=None\); fix:") as exc:
        simulate(veh, scen, controller=NoStep())
    assert "\n" not in str(exc.value)

    class Bare:
        def step(self, t, y, ref, gear=None):
            return 0.0

    with pytest.raises(InputError, match=r"controller Bare: lacks dt, reset\(\); fix:"):
        simulate(veh, scen, controller=Bare(), method="reference")


def test_linear_controller_is_every_kind_of_the_protocol():
    lin = LinearController.static_gain([[0.0, 0.0, 1.0]])
    for proto in (Controller, SplitController, StartsAtRun, MatrixController):
        assert isinstance(lin, proto)
    assert not isinstance(lin, ClutchPressureController)
