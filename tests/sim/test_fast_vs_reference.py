"""The compiled fast path against the independent reference path (scipy DOP853 at 1e-10
with scipy's own event location) on every standard scenario."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drivesynth.sim.simulate import simulate
from drivesynth.spec import default_vehicle_path, load_scenario, load_vehicle, scenario_path

REPO = Path(__file__).resolve().parents[2]
STANDARD = sorted(p.stem for p in (REPO / "specs" / "scenarios").glob("*.toml")
                  if not p.stem.startswith("bench_"))
FSMS = ("clutch", "gearbox", "backlash")


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="module", params=STANDARD)
def pair(request, veh, reference_runs):
    """(fast, reference) results of one scenario; each reference run happens once per session."""
    scen = load_scenario(scenario_path(request.param))
    v = scen.apply_to(veh)
    key = (request.param, "open")
    if key not in reference_runs:
        reference_runs[key] = simulate(v, scen, method="reference")
    return simulate(v, scen), reference_runs[key]


def _events(res):
    return [e for e in res.events_table() if e["fsm"] in FSMS]


def test_both_paths_finish_cleanly(pair):
    fast, ref = pair
    for r in (fast, ref):
        assert r.counters["status"] == "ok"
        assert r.counters["mode_repairs"] == 0
        assert r.counters["chatter_samples"] == 0
    assert fast.method == "fast" and ref.method == "reference"
    assert fast.t.shape == ref.t.shape
    np.testing.assert_array_equal(fast.t, ref.t)
    # the reference's energy balance is the tighter one (tolerance 1e-10)
    assert ref.energy.relative < 1e-9


def test_same_event_sequence(pair):
    fast, ref = pair
    sf = [(e["fsm"], e["from"], e["to"]) for e in _events(fast)]
    sr = [(e["fsm"], e["from"], e["to"]) for e in _events(ref)]
    assert sf == sr


def test_event_times_agree(pair):
    fast, ref = pair
    ef, er = _events(fast), _events(ref)
    assert len(ef) == len(er)
    for a, b in zip(ef, er):
        # sample-driven transitions happen at the same sample instant; located ones within 0.1 ms
        assert a["time"] == pytest.approx(b["time"], abs=1e-4), (a, b)


def test_backlash_contacts_agree(pair):
    fast, ref = pair
    cf, cr = fast.backlash_contacts(), ref.backlash_contacts()
    assert len(cf) == len(cr)
    for (tf, sf, vf), (tr, sr, vr) in zip(cf, cr):
        assert sf == sr
        assert abs(tf - tr) <= 2e-5                 # 0.02 ms
        if abs(vr) > 0.01:
            assert abs(vf - vr) <= 5e-3 * abs(vr)   # 0.5 %
        else:
            assert abs(vf - vr) <= 5e-5


def test_traces_agree(pair):
    fast, ref = pair
    for name in ("omega_e", "omega_vehicle"):
        f, r = fast[name], ref[name]
        assert np.max(np.abs(f - r)) <= 1e-3 * np.max(np.abs(r)), name
    a_f, a_r = fast["a_vehicle"], ref["a_vehicle"]
    assert np.max(np.abs(a_f - a_r)) <= 0.02 * np.ptp(a_r)
    # the discrete state agrees almost everywhere (a row may differ only right at an event)
    for fsm in FSMS:
        assert np.mean(fast[fsm] != ref[fsm]) < 0.01, fsm


def test_energy_terms_agree(pair):
    fast, ref = pair
    ef, er = fast.energy, ref.energy
    scale = max(abs(er.w_in), 1.0)
    for k in ("w_in", "d_kinetic", "w_diss", "w_slope", "w_reset"):
        assert getattr(ef, k) == pytest.approx(getattr(er, k), abs=1e-4 * scale), k
