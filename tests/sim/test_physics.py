"""Physics of the detailed model H_M (paper Sec. 2) on the fast compiled path.

Every expected value is derived here from the vehicle spec and first-principles
formulas (energy, power, quasi-static equilibrium, two-mass shuffle estimate),
never read off the implementation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from drivesynth.models.detailed import describe
from drivesynth.models.detailed import layout as L
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path

REPO = Path(__file__).resolve().parents[2]
ALL_SCENARIOS = sorted(p.stem for p in (REPO / "specs" / "scenarios").glob("*.toml"))

# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def _toml_value(v):
    if isinstance(v, dict):
        parts = []
        for k, x in v.items():
            if isinstance(x, (list, tuple, np.ndarray)):
                parts.append(f"{k} = [{', '.join(repr(float(e)) for e in x)}]")
            elif isinstance(x, str):
                parts.append(f'{k} = "{x}"')
            else:
                parts.append(f"{k} = {x!r}")
        return "{ " + ", ".join(parts) + " }"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def write_scenario(path: Path, *, name, duration, gear, speed_kmh, T_e, P_clutch, gear_lever=None,
                   slope=0.0, T_brake=0.0, t_engine=90.0, dt=0.01, output_dt=0.001,
                   clutch="close", omega_e=None, overrides=None):
    lines = [
        "[scenario]", f'name = "{name}"', f'description = "test scenario {name}"',
        f"duration = {duration!r}", f"dt = {dt!r}", f"output_dt = {output_dt!r}", "",
        "[initial]", f"gear = {gear}", f"speed_kmh = {float(speed_kmh)!r}", f'clutch = "{clutch}"',
    ]
    if omega_e is not None:
        lines.append(f"omega_e = {float(omega_e)!r}")
    lines += [
        "", "[inputs]", f"T_e = {_toml_value(T_e)}", f"P_clutch = {_toml_value(P_clutch)}",
        f"gear = {gear if gear_lever is None else gear_lever}", f"slope = {_toml_value(slope)}",
        f"T_brake = {_toml_value(T_brake)}", f"t_engine = {_toml_value(t_engine)}",
    ]
    if overrides:
        lines += ["", "[plant]", "overrides = " + _toml_value(overrides)]
    path.write_text("\n".join(lines) + "\n")
    return load_scenario(path)


def fsm_events(res, fsms=("clutch", "gearbox", "backlash")):
    return [e for e in res.events_table() if e["fsm"] in fsms]


def free_intervals(res):
    """(t_enter, t_leave) of every stay in the backlash Free state, from the event log."""
    out = []
    t_in = None
    if res["backlash"][0] == 1:
        t_in = 0.0
    for e in fsm_events(res, ("backlash",)):
        if e["to_id"] == 1:
            t_in = e["time"]
        elif e["from_id"] == 1 and t_in is not None:
            out.append((t_in, e["time"]))
            t_in = None
    if t_in is not None:
        out.append((t_in, float(res.t[-1])))
    return out


def upward_zero_crossings(t, y):
    """Times of the upward zero crossings of y(t), linearly interpolated."""
    i = np.where((y[:-1] < 0.0) & (y[1:] >= 0.0))[0]
    return t[i] - y[i] * (t[i + 1] - t[i]) / (y[i + 1] - y[i])


def local_maxima(t, y):
    i = np.where((y[1:-1] > y[:-2]) & (y[1:-1] >= y[2:]))[0] + 1
    return t[i], y[i]


# ---------------------------------------------------------------------------
# first-principles ingredients from the spec
# ---------------------------------------------------------------------------


class Hand:
    """Hand formulas of Sec. 2 evaluated on the spec values (independent of params.py)."""

    def __init__(self, veh):
        self.veh = veh
        gb, e, bo, ti, c = veh.gearbox, veh.engine, veh.body, veh.tire, veh.clutch
        self.R = ti.R_eff
        self.tau_diff = gb.tau_diff
        self.B_hat = gb.B_s * gb.tau_diff ** 2 + gb.B_d          # eq. 11
        self.J_hat = gb.J_s * gb.tau_diff ** 2 + gb.J_d          # eq. 11
        self.J_v = bo.M_v * ti.R_eff ** 2                        # eq. 25
        self.T_roll = bo.c_roll * bo.M_v * bo.g * ti.R_eff       # eq. 23 "Constant"
        self.air = 0.5 * bo.rho * bo.C_x * bo.A * ti.R_eff ** 3  # eq. 27
        self.cap = c.n_s * (2.0 * math.pi / 3.0) * (c.R_ext ** 3 - c.R_int ** 3)   # eq. 3 / 5
        self.fr_speed = np.asarray(e.friction_speed, float)
        self.fr_temp = np.asarray(e.friction_temperature, float)
        self.fr_torque = np.asarray(e.friction_torque, float)

    def r(self, gear):
        return self.veh.gearbox.ratios[gear - 1] * self.tau_diff

    def t_slope(self, slope_pct):
        bo = self.veh.body
        return bo.M_v * bo.g * self.R * math.sin(math.atan(slope_pct / 100.0))  # eq. 26

    def t_fric(self, omega_e, t_engine):
        """Fig. 6 table: linear in speed on each row, linear between the temperature rows."""
        rows = np.array([np.interp(abs(omega_e), self.fr_speed, row) for row in self.fr_torque])
        return float(np.interp(t_engine, self.fr_temp, rows))

    def road_net_torque(self, w, gear, T_e, slope, t_engine):
        """Net wheel-side torque of the rigid driveline at wheel speed w (all links locked)."""
        gb, r = self.veh.gearbox, self.r(gear)
        return (r * (T_e - self.t_fric(r * w, t_engine) - gb.B_p * r * w) - self.B_hat * w
                - self.veh.wheel.b_w * w - self.T_roll - self.t_slope(slope) - self.air * w * w)

    def rigid_inertia(self, gear):
        """Inertia of the locked driveline referred to the wheel (block at rest)."""
        v, r = self.veh, self.r(gear)
        return (self.J_v + v.wheel.J_w + self.J_hat
                + r * r * (v.engine.J_e + v.clutch.J_clutch + v.gearbox.J_p))

    def mu_d(self, slip):
        c = self.veh.clutch
        return np.interp(np.abs(slip), c.mu_d_slip_speed, c.mu_d)

    def springs_stiffness_at(self, torque):
        """Stiffness of the clutch-spring segment whose static characteristic carries ``torque``."""
        cs = self.veh.clutch_springs
        bp = np.asarray(cs.breakpoints)
        k = np.asarray(cs.stiffness)
        # characteristic through (0, 0): integrate the slopes from 0 to each breakpoint
        edges = np.concatenate([[-np.inf], bp, [np.inf]])

        def char(a):
            lo, hi, sg = (0.0, a, 1.0) if a >= 0 else (a, 0.0, -1.0)
            tot = sum(k[s] * max(0.0, min(hi, edges[s + 1]) - max(lo, edges[s])) for s in range(8))
            return sg * tot

        tb = np.array([char(a) for a in bp])
        return float(k[int(np.searchsorted(tb, torque))])


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module")
def hand(veh):
    return Hand(veh)


@pytest.fixture(scope="module")
def std(veh):
    """Fast-path results of every scenario in specs/scenarios, computed once."""
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = simulate(veh, load_scenario(scenario_path(name)))
        return cache[name]

    return get


# ---------------------------------------------------------------------------
# counts
# ---------------------------------------------------------------------------


def test_state_counts_match_the_paper():
    d = describe(5)["H_M"]                   # the paper's car: five forward gears
    assert d["continuous_states"] == 12
    assert len(d["states"]) == 12
    assert d["discrete_states"] == 6048
    # 6048 = clutch 3 x springs 8 x suspension 3 x gearbox 7 x backlash 3 x tire 4 (recurring)
    sizes = {f["name"]: f["n_states"] - len(f["transient_states"]) for f in d["fsms"]}
    assert sizes == {"clutch": 3, "clutch_springs": 8, "suspension": 3, "gearbox": 7, "backlash": 3, "tire": 4}
    assert math.prod(sizes.values()) == d["discrete_states"]


# ---------------------------------------------------------------------------
# energy balance
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_energy_balance_closes(std, name):
    e = std(name).energy
    assert e.relative < 5e-3
    assert e.relative < 1e-6  # regression guard (about 1e-9 today)
    assert abs(e.w_in - (e.d_kinetic + e.d_elastic + e.w_tire + e.w_slope + e.w_diss + e.w_reset)) \
        <= 1e-6 * max(abs(e.w_in), 1.0)


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_energy_terms_are_physically_signed(std, hand, name):
    res = std(name)
    e = res.energy
    assert e.w_diss >= 0.0
    assert e.w_reset >= 0.0          # impulsive lock-up / synchroniser resets only lose energy
    wd = res.x[:, L.W_DISS]
    assert np.all(np.diff(wd) >= -1e-9 * max(1.0, abs(wd[-1])))   # dissipated power is never negative
    # engine work W_in = ∫ T_e ω_e dt, recomputed by quadrature of the trace
    w_in = np.trapezoid(res["T_e"] * res["omega_e"], res.t)
    assert w_in == pytest.approx(e.w_in, rel=2e-3, abs=5.0)
    # potential energy W_slope = ∫ T_slope(P%) ω_vehicle dt (eq. 26)
    t_slope = np.array([hand.t_slope(float(p)) for p in res["slope"]])
    w_slope = np.trapezoid(t_slope * res["omega_vehicle"], res.t)
    assert e.w_slope == pytest.approx(w_slope, rel=1e-3, abs=1e-6)
    # kinetic energy of the 7 inertias with Ĵ (eq. 11) and J_v (eq. 25) from the spec
    v = hand.veh
    ek = 0.5 * (v.engine.J_e * res["omega_e"] ** 2 + v.clutch.J_clutch * res["omega_clutch"] ** 2
                + v.gearbox.J_p * res["omega_p"] ** 2 + hand.J_hat * res["omega_diff"] ** 2
                + v.suspension.J_b * res.x[:, L.OMEGA_B] ** 2 + v.wheel.J_w * res["omega_w"] ** 2
                + hand.J_v * res["omega_vehicle"] ** 2)
    np.testing.assert_allclose(res["E_kinetic"], ek, rtol=1e-12, atol=1e-9)
    assert e.d_kinetic == pytest.approx(ek[-1] - ek[0], rel=1e-9, abs=1e-6)


def test_slope_start_climbs_and_stores_potential_energy(std):
    e = std("slope_start").energy
    assert e.w_slope > 0.0   # 8 % uphill, the car moves forward


# ---------------------------------------------------------------------------
# clutch power balance, eq. 28 / Fig. 19
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_clutch_power_balance_eq28(std, hand, name):
    res = std(name)
    pin, pout, pth = res["P_in"], res["P_out"], res["P_th"]
    tol = 1e-9 * np.max(np.abs(pin)) + 1e-6
    assert np.max(np.abs(pin - pout - pth)) <= tol
    cl = res["clutch"]
    slip = res["omega_e"] - res["omega_clutch"]
    assert np.all(pth[cl != L.CLUTCH_SLIP] == 0.0)
    assert np.all(pth[cl == L.CLUTCH_SLIP] >= 0.0)
    # P_th is the friction torque times the slip speed
    m = cl == L.CLUTCH_SLIP
    np.testing.assert_allclose(pth[m], res["T_clutch"][m] * slip[m], rtol=1e-12, atol=1e-9)
    # eq. 5: |T_clutch| = mu_d(|slip|) n_s (2 pi / 3)(R_ext^3 - R_int^3) P_clutch in Slip
    np.testing.assert_allclose(np.abs(res["T_clutch"][m]),
                               hand.mu_d(slip[m]) * hand.cap * res["P_clutch"][m], rtol=1e-9, atol=1e-9)
    # eq. 3: a closed clutch never carries more than mu_s n_s (2 pi / 3)(R_ext^3 - R_int^3) P_clutch
    c = cl == L.CLUTCH_CLOSE
    t_max = hand.veh.clutch.mu_s * hand.cap * res["P_clutch"][c]
    assert np.all(np.abs(res["T_clutch"][c]) <= t_max * (1 + 1e-9) + 1e-9)
    assert np.all(slip[c] == 0.0)


def test_launch_has_positive_slip_loss(std):
    res = std("launch_1st")
    cp = res.clutch_power
    assert cp.slip_loss_J > 0.0
    assert cp.slip_loss_J == pytest.approx(np.trapezoid(res["P_th"], res.t), rel=1e-9)
    assert cp.slip_loss_J < res.energy.w_in
    assert cp.min_slip_power_W >= 0.0
    assert cp.by_state["Slip"]["mean_P_th_W"] > 0.0
    # the slip loss is part of the dissipated energy
    assert cp.slip_loss_J < res.energy.w_diss


# ---------------------------------------------------------------------------
# steady state on a constant slope in 3rd gear
# ---------------------------------------------------------------------------

STEADY = [(40.0, 0.0), (70.0, 4.0)]   # (T_e [N m], slope [%])
T_HOT = 110.0                          # the hot row of the friction table


def _equilibrium(hand, T_e, slope):
    return brentq(lambda w: hand.road_net_torque(w, 3, T_e, slope, T_HOT), 1.0, 600.0 / hand.r(3))


def _steady_run(veh, tmp_path, T_e, slope, v_kmh, tag):
    s = write_scenario(tmp_path / f"steady_{tag}.toml", name=f"steady_{tag}", duration=40.0, gear=3,
                       speed_kmh=round(v_kmh, 2), T_e=T_e, P_clutch=veh.clutch.P_max, slope=slope,
                       t_engine=T_HOT, output_dt=0.01)
    return simulate(veh, s)


@pytest.mark.parametrize("T_e,slope", STEADY)
def test_steady_state_speed(veh, hand, tmp_path, T_e, slope):
    w_star = _equilibrium(hand, T_e, slope)
    v_star = w_star * hand.R * 3.6
    assert 20.0 < v_star < 150.0   # a sensible operating point in 3rd
    res = _steady_run(veh, tmp_path, T_e, slope, v_star, "eq")
    assert res.ok
    assert res["gearbox"][-1] == 3 and res["clutch"][-1] == L.CLUTCH_CLOSE
    w_end = res["omega_vehicle"][-1]
    assert w_end == pytest.approx(w_star, rel=2e-3)
    assert res["omega_e"][-1] == pytest.approx(hand.r(3) * w_star, rel=2e-3)
    a_tail = res["a_vehicle"][res.t > res.t[-1] - 2.0]
    assert abs(a_tail.mean()) < 2e-4          # m/s^2: settled
    assert np.max(np.abs(a_tail)) < 1e-3


@pytest.mark.parametrize("T_e,slope", STEADY)
@pytest.mark.parametrize("offset", [+0.01, -0.01])
def test_steady_state_is_attractive_from_both_sides(veh, hand, tmp_path, T_e, slope, offset):
    """Started 1 % off the hand equilibrium, the car heads back to it (sign of a at the end)."""
    w_star = _equilibrium(hand, T_e, slope)
    res = _steady_run(veh, tmp_path, T_e, slope, w_star * hand.R * 3.6 * (1 + offset), f"off{offset}")
    assert res.ok
    w = res["omega_vehicle"]
    assert abs(w[-1] - w_star) < abs(w[0] - w_star)
    a_tail = res["a_vehicle"][res.t > res.t[-1] - 2.0].mean()
    assert np.sign(a_tail) == -np.sign(offset)


# ---------------------------------------------------------------------------
# shuffle (Fig. 18): tip-in in 2nd and 4th
# ---------------------------------------------------------------------------


def _shuffle_frequency(res, t_from):
    t, a = res.t, res["a_vehicle"]
    mean_end = a[t > t[-1] - 1.0].mean()
    m = t > t_from
    tz = upward_zero_crossings(t[m], a[m] - mean_end)
    assert tz.size >= 4, "not enough shuffle cycles"
    return 1.0 / np.median(np.diff(tz[:6]))


def _shuffle_estimate(hand, gear, T_e, w):
    """Undamped two-mass estimate: engine side r^2 (J_e + J_clutch + J_p) + Ĵ against the car,
    through the clutch springs, primary axle, semi-axle and (soft) tire in series."""
    v, r = hand.veh, hand.r(gear)
    t_springs = T_e - hand.t_fric(r * w, 90.0)
    k_spr = hand.springs_stiffness_at(t_springs)
    k_sma = 4 * v.semi_axle.k_l * v.semi_axle.k_r / (v.semi_axle.k_l + v.semi_axle.k_r)   # eq. 13
    k = 1.0 / (1 / (k_spr * r * r) + 1 / (v.gearbox.k_p * r * r) + 1 / k_sma + 1 / v.tire.k_lin)
    j1 = r * r * (v.engine.J_e + v.clutch.J_clutch + v.gearbox.J_p) + hand.J_hat
    j2 = hand.J_v + v.wheel.J_w
    return math.sqrt(k * (1 / j1 + 1 / j2)) / (2 * math.pi)


@pytest.fixture(scope="module")
def tip_in_4th(veh, tmp_path_factory):
    s = write_scenario(tmp_path_factory.mktemp("tip4") / "tip_in_4th.toml", name="tip_in_4th",
                       duration=5.0, gear=4, speed_kmh=70.0,
                       T_e={"t": [0.0, 1.0, 1.02, 5.0], "value": [5.0, 5.0, 80.0, 80.0]},
                       P_clutch=veh.clutch.P_max)
    return simulate(veh, s)


def test_shuffle_frequency_2nd_and_4th(std, hand, tip_in_4th):
    r2 = std("tip_in_2nd")
    assert r2.ok and tip_in_4th.ok
    f2 = _shuffle_frequency(r2, 1.05)
    f4 = _shuffle_frequency(tip_in_4th, 1.05)
    assert 2.0 < f2 < 8.0
    assert f4 > f2          # smaller reflected engine inertia in the higher gear
    # and both close to the two-mass estimate from the spec (damping and the tire branch shift it)
    e2 = _shuffle_estimate(hand, 2, 80.0, r2["omega_vehicle"][-1])
    e4 = _shuffle_estimate(hand, 4, 80.0, tip_in_4th["omega_vehicle"][-1])
    assert f2 == pytest.approx(e2, rel=0.15)
    assert f4 == pytest.approx(e4, rel=0.15)


def test_tip_in_shunt_then_decaying_shuffle(std):
    """Fig. 18 C: the acceleration jumps (shunt), overshoots and oscillates with decaying peaks."""
    res = std("tip_in_2nd")
    t, a = res.t, res["a_vehicle"]
    a_before = a[(t > 0.5) & (t < 1.0)].mean()
    a_end = a[t > t[-1] - 1.0].mean()
    assert a_end > a_before + 0.5           # 75 N m more at the engine: clearly faster
    tp, ap = local_maxima(t[t > 1.02], a[t > 1.02] - a_end)
    keep = ap > 0.0
    tp, ap = tp[keep], ap[keep]
    assert tp.size >= 3
    assert a.max() > a_end + 0.5            # shunt overshoot
    assert np.all(np.diff(ap[:4]) < 0.0)    # decaying shuffle
    assert tp[0] < 1.5                      # the first peak follows the tip-in promptly


def test_quasi_static_acceleration_after_tip_in(std, hand):
    """Once the shuffle has died out the car accelerates as a rigid driveline would."""
    res = std("tip_in_2nd")
    t = res.t
    m = t > t[-1] - 1.0
    w = res["omega_vehicle"][m].mean()
    a_hand = hand.road_net_torque(w, 2, 80.0, 0.0, 90.0) / hand.rigid_inertia(2) * hand.R
    assert res["a_vehicle"][m].mean() == pytest.approx(a_hand, rel=0.01)


# ---------------------------------------------------------------------------
# Fig. 18: launch and gear shift
# ---------------------------------------------------------------------------


def test_launch_clutch_sequence(std, hand):
    res = std("launch_1st")
    assert res.ok
    ev = fsm_events(res, ("clutch",))
    seq = [(e["from"], e["to"]) for e in ev]
    assert seq[0] == ("Open", "Slip")
    assert ("Slip", "Close") in seq
    i_close = seq.index(("Slip", "Close"))
    assert all(s == ("Open", "Slip") or s[0] == "Slip" for s in seq[:i_close + 1])
    t_engage = ev[0]["time"]
    t_lock = ev[i_close]["time"]
    assert 0.3 <= t_lock - t_engage <= 1.5
    # once locked, it stays locked
    assert np.all(res["clutch"][res.t > t_lock + 1e-9] == L.CLUTCH_CLOSE)
    assert res["clutch"][0] == L.CLUTCH_OPEN
    # the engine never stalls, and after lock-up the car moves at ω_e / r
    assert np.all(res["omega_e"] > 0.0)
    assert res["omega_vehicle"][-1] > 0.0
    tail = res.t > res.t[-1] - 1.0
    assert res["omega_e"][tail].mean() / res["omega_vehicle"][tail].mean() == pytest.approx(hand.r(1), rel=2e-3)


def test_shift_1_2_sequence(std):
    res = std("shift_1_2")
    assert res.ok
    ev = fsm_events(res, ("clutch", "gearbox"))
    wanted = [("clutch", "Open"), ("gearbox", "Neutral"), ("gearbox", "2nd"), ("clutch", "Slip"),
              ("clutch", "Close")]
    pos = 0
    times = []
    for e in ev:
        if pos < len(wanted) and (e["fsm"], e["to"]) == wanted[pos]:
            times.append(e["time"])
            pos += 1
    assert pos == len(wanted), f"sequence incomplete: {[(e['fsm'], e['to']) for e in ev]}"
    assert times == sorted(times)
    assert res["gearbox"][-1] == 2 and res["clutch"][-1] == L.CLUTCH_CLOSE
    # the lever drives the gearbox at sample instants: neutral at 1.15 s, 2nd at 1.3 s
    g = [e for e in ev if e["fsm"] == "gearbox"]
    assert [e["to"] for e in g] == ["Neutral", "2nd"]
    assert g[0]["time"] == pytest.approx(1.15, abs=1e-9)
    assert g[1]["time"] == pytest.approx(1.30, abs=1e-9)


# ---------------------------------------------------------------------------
# backlash
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def backlash_runs(veh):
    scen = load_scenario(scenario_path("tip_out_tip_in_2nd"))
    out = {}
    for a in (0.0, 0.0125, 0.025, 0.05):
        v = veh.model_copy_with({"semi_axle.alpha_backlash": a})
        out[a] = simulate(v, scen)
    return out


def test_no_backlash_no_free_intervals(backlash_runs):
    res = backlash_runs[0.0]
    assert res.ok
    assert not np.any(res["backlash"][1:] == 1)
    assert all(b - a < 1e-6 for a, b in free_intervals(res))


def test_backlash_contacts_and_time_in_gap_grow_with_gap(backlash_runs):
    gaps = sorted(k for k in backlash_runs if k > 0)
    tig = []
    for a in gaps:
        res = backlash_runs[a]
        assert res.ok
        assert len(res.backlash_contacts()) >= 2   # tip-out and tip-in both cross the gap
        iv = free_intervals(res)
        tig.append(sum(b - x for x, b in iv))
        # the recorded Free samples agree with the event log
        n_free = int(np.sum(res["backlash"] == 1))
        assert n_free * 1e-3 == pytest.approx(tig[-1], abs=1e-3 * (len(iv) + 1))
    assert all(x < y for x, y in zip(tig, tig[1:])), tig


def test_free_state_matches_the_gap(backlash_runs):
    """While Free, |α_diff - α_w| <= α; while coupled, beyond it on the right side (eqs. 14-16)."""
    for a, res in backlash_runs.items():
        ad = res["alpha_dw"]
        bl = res["backlash"]
        tol = 1e-9
        assert np.all(np.abs(ad[bl == 1]) <= a + tol)
        assert np.all(ad[bl == 2] >= a - tol)
        assert np.all(ad[bl == 0] <= -a + tol)
        # no torque through the gap
        assert np.all(res["T_sma"][bl == 1] == 0.0)


# ---------------------------------------------------------------------------
# mode consistency
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_mode_consistency(std, veh, name):
    res = std(name)
    assert res.counters["status"] == "ok"
    assert res.counters["mode_repairs"] == 0
    assert res.counters["chatter_samples"] == 0
    assert not res.counters["event_log_overflow"]
    tol = 1e-9
    # the memoryless FSMs agree with the states they are segments of
    a = veh.semi_axle.alpha_backlash
    ad, bl = res["alpha_dw"], res["backlash"]
    assert np.all(np.abs(ad[bl == 1]) <= a + tol)
    assert np.all(ad[bl == 2] >= a - tol) and np.all(ad[bl == 0] <= -a + tol)
    a1 = veh.suspension.alpha_1
    ab, su = res.x[:, L.ALPHA_B], res["suspension"]
    assert np.all(np.abs(ab[su == 1]) <= a1 + tol)
    assert np.all(ab[su == 2] >= a1 - tol) and np.all(ab[su == 0] <= -a1 + tol)
    bp = np.concatenate([[-np.inf], veh.clutch_springs.breakpoints, [np.inf]])
    seg = res["clutch_springs"]
    asp = res["alpha_springs"]
    assert np.all(asp >= bp[seg] - tol) and np.all(asp <= bp[seg + 1] + tol)
    # α_p is not a state in neutral (held at 0, eq. 12)
    assert np.all(res["alpha_p"][res["gearbox"] == 0] == 0.0)
