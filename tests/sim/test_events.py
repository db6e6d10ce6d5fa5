"""Event handling of H_M: grazing contacts, chatter, the event log and its values."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drivesynth.models.detailed import layout as L
from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path

REPO = Path(__file__).resolve().parents[2]
ALL_SCENARIOS = sorted(p.stem for p in (REPO / "specs" / "scenarios").glob("*.toml"))
EVENT_COLUMNS = ["time[s]", "fsm", "from", "to", "from_id", "to_id", "value"]


def _table(v):
    if isinstance(v, dict):
        t = ", ".join(repr(float(x)) for x in v["t"])
        val = ", ".join(repr(float(x)) for x in v["value"])
        return f"{{ t = [{t}], value = [{val}] }}"
    return repr(float(v))


def write_scenario(path, *, name, duration, gear, speed_kmh, T_e, P_clutch, t_engine=90.0,
                   dt=0.01, output_dt=0.001, overrides=None):
    text = f"""
[scenario]
name = "{name}"
description = "test scenario {name}"
duration = {duration!r}
dt = {dt!r}
output_dt = {output_dt!r}

[initial]
gear = {gear}
speed_kmh = {float(speed_kmh)!r}
clutch = "close"

[inputs]
T_e = {_table(T_e)}
P_clutch = {_table(P_clutch)}
gear = {gear}
slope = 0.0
T_brake = 0.0
t_engine = {float(t_engine)!r}
"""
    if overrides:
        text += "\n[plant]\noverrides = { " + ", ".join(f'"{k}" = {v!r}' for k, v in overrides.items()) + " }\n"
    Path(path).write_text(text)
    return load_scenario(path)


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module")
def std(veh):
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = simulate(veh, load_scenario(scenario_path(name)))
        return cache[name]

    return get


# ---------------------------------------------------------------------------
# grazing contacts
# ---------------------------------------------------------------------------


def _tip_out(tmp, T_low, duration=1.6):
    """2nd gear at 40 km/h, T_e 80 -> T_low N m at 1 s: the smaller the drop, the less the
    driveline swings back through the backlash gap toward Coupled-Down."""
    return write_scenario(tmp / f"tipout_{T_low:.9f}.toml", name="tip_out_graze", duration=duration, gear=2,
                          speed_kmh=40.0, T_e={"t": [0.0, 1.0, 1.02, duration], "value": [80.0, 80.0, T_low, T_low]},
                          P_clutch=165822.0)


def _down_contacts(res):
    return [c for c in res.backlash_contacts() if c[1] == 0]


@pytest.fixture(scope="module")
def grazing(veh, tmp_path_factory):
    """Bisect (on the fast path) the tip-out torque at which the swing-back just reaches the
    far side of the gap; return torques slightly inside and outside that threshold."""
    tmp = tmp_path_factory.mktemp("graze")
    lo, hi = 30.0, 50.0
    assert _down_contacts(simulate(veh, _tip_out(tmp, lo)))
    assert not _down_contacts(simulate(veh, _tip_out(tmp, hi)))
    while hi - lo > 2e-4:
        mid = 0.5 * (lo + hi)
        if _down_contacts(simulate(veh, _tip_out(tmp, mid))):
            lo = mid
        else:
            hi = mid
    return tmp, lo, hi


def test_grazing_contact_is_not_missed(veh, grazing):
    tmp, lo, _ = grazing
    s = _tip_out(tmp, lo - 2e-3)          # just reaches the far side of the gap
    fast, ref = simulate(veh, s), simulate(veh, s, method="reference")
    df, dr = _down_contacts(fast), _down_contacts(ref)
    assert len(df) == len(dr) == 1
    assert len(fast.backlash_contacts()) == len(ref.backlash_contacts())
    (tf, _, vf), (tr, _, vr) = df[0], dr[0]
    # it really grazes: the impact speed is a few percent of the ordinary ones (~1 rad/s)
    assert 0.0 < -vr < 0.05 and 0.0 < -vf < 0.05
    assert abs(tf - tr) < 1e-3
    # at the contact the gap is closed exactly
    a = veh.semi_axle.alpha_backlash
    assert ref["alpha_dw"].min() <= -a + 1e-9


def test_near_miss_is_not_a_contact(veh, grazing):
    tmp, _, hi = grazing
    s = _tip_out(tmp, hi + 2e-2)          # stops just short of the far side
    fast, ref = simulate(veh, s), simulate(veh, s, method="reference")
    assert not _down_contacts(fast) and not _down_contacts(ref)
    a = veh.semi_axle.alpha_backlash
    assert -a < ref["alpha_dw"].min() < -a + 0.05 * a    # but it came close
    assert len(fast.backlash_contacts()) == len(ref.backlash_contacts())


@pytest.mark.parametrize("T_low", [25.0, 35.0, 40.0, 45.0])
def test_tip_out_sweep_contact_counts(veh, tmp_path, T_low):
    s = _tip_out(tmp_path, T_low, duration=3.0)
    fast, ref = simulate(veh, s), simulate(veh, s, method="reference")
    cf, cr = fast.backlash_contacts(), ref.backlash_contacts()
    assert [c[1] for c in cf] == [c[1] for c in cr]
    for (tf, _, vf), (tr, _, vr) in zip(cf, cr):
        assert abs(tf - tr) < 1e-4
        assert vf == pytest.approx(vr, rel=0.02, abs=2e-3)


# ---------------------------------------------------------------------------
# chatter at the edge of the clutch capacity
# ---------------------------------------------------------------------------


def _edge_scenario(veh, path, *, duration, amplitude, overrides=None):
    """2nd at 40 km/h, closed clutch whose capacity T_max (eq. 3) equals the torque the locked
    clutch carries, T_e oscillating slightly around T_fric + T_max."""
    v = veh.model_copy_with(overrides or {})
    c = v.clutch
    cap = c.n_s * (2 * math.pi / 3) * (c.R_ext ** 3 - c.R_int ** 3)
    t_max = 40.0
    p = t_max / (c.mu_s * cap)
    r = v.gearbox.ratios[1] * v.gearbox.tau_diff
    w_e = r * 40.0 / 3.6 / v.tire.R_eff
    e = v.engine
    rows = [np.interp(w_e, e.friction_speed, row) for row in e.friction_torque]
    t_fric = float(np.interp(90.0, e.friction_temperature, rows))
    t = np.round(np.arange(0.0, duration + 1e-9, 0.01), 6)
    te = np.round(t_fric + t_max + amplitude * np.sin(2 * np.pi * 5.0 * t), 6)
    return write_scenario(path, name="clutch_edge", duration=duration, gear=2, speed_kmh=40.0,
                          T_e={"t": t, "value": te}, P_clutch=p, overrides=overrides)


# mu_s = mu_d(0) (allowed by the spec) makes the lock-up stick band a dead zone: the clutch
# can hold the torque but the lock-up test refuses it, which drives the FSM into chatter.
DEAD_ZONE = {"clutch.mu_s": 0.35, "clutch.stick_band": 0.01}


@pytest.mark.parametrize("overrides,amplitude", [(None, 0.5), (None, 2.0), (DEAD_ZONE, 1.0)],
                         ids=["default-small", "default-slip", "dead-zone"])
def test_chatter_never_hangs_fast(veh, tmp_path, overrides, amplitude):
    s = _edge_scenario(veh, tmp_path / "edge.toml", duration=1.0, amplitude=amplitude, overrides=overrides)
    v = s.apply_to(veh)
    res = simulate(v, s)
    c = res.counters
    # bounded work instead of a wall clock: a healthy 1 s run takes ~7 300 rhs evaluations
    assert c["rhs_evaluations"] < 50_000
    assert c["status"] == "ok" or c["chatter_samples"] > 0
    assert c["status"] not in ("non-finite state", "step size underflow")
    assert res.t.size == round(1.0 / 0.001) + 1
    assert np.all(np.isfinite(res.x))
    if c["chatter_samples"] > 0:
        assert c["first_chatter"]["fsm"] == "clutch"
        assert 0.0 < c["first_chatter"]["time"] <= 1.0
    assert res.energy.relative < 1e-6


def test_chatter_never_hangs_cli(veh, tmp_path):
    """Same dead-zone case through the CLI in a subprocess with a hard time limit."""
    path = tmp_path / "edge.toml"
    _edge_scenario(veh, path, duration=1.0, amplitude=1.0, overrides=DEAD_ZONE)
    p = subprocess.run([sys.executable, "-m", "drivesynth.cli", "simulate", "--scenario", str(path), "--json"],
                       cwd=REPO, capture_output=True, text=True, timeout=120)
    assert p.returncode in (0, 1), p.stderr
    summary = json.loads(p.stdout)
    c = summary["counters"]
    assert c["status"] == "ok" or c["chatter_samples"] > 0
    assert (p.returncode == 0) == (c["status"] == "ok")


def test_chatter_friction_never_generates_power(veh, tmp_path):
    s = _edge_scenario(veh, tmp_path / "edge.toml", duration=1.0, amplitude=1.0, overrides=DEAD_ZONE)
    res = simulate(s.apply_to(veh), s)
    assert res.counters["chatter_samples"] > 0 or res.counters["status"] == "ok"
    assert res["P_th"].min() >= 0.0
    assert np.all(np.diff(res.x[:, L.W_DISS]) >= -1e-9)


def test_chatter_reference_completes_the_run(veh, tmp_path):
    s = _edge_scenario(veh, tmp_path / "edge.toml", duration=0.4, amplitude=1.0, overrides=DEAD_ZONE)
    v = s.apply_to(veh)
    ref = simulate(v, s, method="reference")
    c = ref.counters
    assert c["rhs_evaluations"] < 60_000              # ~8 100 for 0.4 s when healthy
    assert c["status"] == "ok" or c["chatter_samples"] > 0
    assert ref.t.size == round(0.4 / 0.001) + 1
    if c["chatter_samples"] > 0:
        assert c["first_chatter"]["time"] > 0.0


# ---------------------------------------------------------------------------
# the event log
# ---------------------------------------------------------------------------


def test_events_table_and_csv_columns(std, tmp_path):
    res = std("tip_out_tip_in_2nd")
    rows = res.events_table()
    assert rows
    assert set(rows[0]) == {"time", "fsm", "from", "to", "from_id", "to_id", "value"}
    assert len(rows) == res.events.shape[0] == res.counters["events"]
    out = tmp_path / "events.csv"
    res.events_to_csv(out)
    df = pd.read_csv(out)
    assert list(df.columns) == EVENT_COLUMNS
    assert len(df) == len(rows)
    np.testing.assert_allclose(df["time[s]"], [r["time"] for r in rows], rtol=1e-11)
    assert list(df["fsm"]) == [r["fsm"] for r in rows]
    assert df["from_id"].dtype.kind == "i" and df["to_id"].dtype.kind == "i"
    # an empty log still has the header
    empty = tmp_path / "none.csv"
    dataclasses.replace(res, events=res.events[:0]).events_to_csv(empty)
    assert list(pd.read_csv(empty).columns) == EVENT_COLUMNS


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_event_log_is_a_consistent_history(std, name):
    """Times ordered within the run; every FSM's transitions chain from its initial to its final state."""
    res = std(name)
    rows = res.events_table()
    times = [r["time"] for r in rows]
    assert times == sorted(times)
    assert all(0.0 <= t <= res.t[-1] + 1e-9 for t in times)
    for f, fsm in enumerate(L.FSM_NAMES):
        mine = [r for r in rows if r["fsm"] == fsm]
        state = int(res.modes[0, f])
        for r in mine:
            assert r["from_id"] == state, (fsm, r)
            assert r["from"] == L.state_name(fsm, r["from_id"])
            assert r["to"] == L.state_name(fsm, r["to_id"])
            state = r["to_id"]
        assert state == int(res.modes[-1, f]), fsm
    for r in rows:
        if r["fsm"] in ("backlash", "clutch_springs", "suspension"):
            assert abs(r["to_id"] - r["from_id"]) == 1      # segments are crossed one at a time


@pytest.mark.parametrize("name", ALL_SCENARIOS)
def test_backlash_impact_speed_sign(std, name):
    """Free -> Coupled-Up is hit with ω_diff > ω_w, Free -> Coupled-Down with ω_diff < ω_w,
    and the gap is entered moving away from the side left."""
    res = std(name)
    for r in res.events_table():
        if r["fsm"] != "backlash":
            continue
        if (r["from"], r["to"]) == ("Free", "Coupled-Up"):
            assert r["value"] > 0.0, r
        elif (r["from"], r["to"]) == ("Free", "Coupled-Down"):
            assert r["value"] < 0.0, r
        elif (r["from"], r["to"]) == ("Coupled-Up", "Free"):
            assert r["value"] < 0.0, r
        elif (r["from"], r["to"]) == ("Coupled-Down", "Free"):
            assert r["value"] > 0.0, r
    for t, side, v in res.backlash_contacts():
        assert side in (0, 2)
        assert np.sign(v) == (1.0 if side == 2 else -1.0)
        # the logged value is the relative speed ω_diff - ω_w of the trace at that instant
        wd = np.interp(t, res.t, res["omega_diff"] - res["omega_w"])
        assert v == pytest.approx(wd, abs=0.05 + 0.1 * abs(v))
