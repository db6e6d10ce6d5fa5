"""ISO 2631-1 / ISO 8041 weightings and derived quantities."""

import math

import numpy as np
import pytest
from scipy import signal

from drivesynth.verify import iso2631 as iso

# ISO 2631-1 Table 3 (x 1000), from the reference file
WD_TABLE = {0.5: 853, 1: 1011, 2: 890, 4: 512, 8: 253, 10: 202, 80: 21.1}
WK_TABLE = {1: 482, 2: 531, 4: 967, 5: 1039, 6.3: 1054, 8: 1036, 10: 988, 16: 768, 80: 132}
TABLES = {"Wd": WD_TABLE, "Wk": WK_TABLE}


def iso8041_band(f):
    """(lower, upper) relative tolerance of ISO 8041 on the weighting at f."""
    if 0.63 <= f <= 63:
        return -0.11, 0.12
    if 0.25 <= f <= 158:
        return -0.21, 0.26
    raise ValueError(f)


def assert_in_band(gain, f, table_value):
    lo, hi = iso8041_band(f)
    ref = table_value / 1000.0
    assert ref * (1 + lo) <= gain <= ref * (1 + hi), (f, gain, ref)


def steady_sine_gain(fs, f, name):
    """Ratio of weighted to input rms of a sine, over whole periods after the transient."""
    settle = 10.0  # s, >> slowest pole (1/1.78 s)
    n_per = max(5, int(math.ceil(2.0 * f)))
    n_meas = int(round(n_per / f * fs))
    n = int(settle * fs) + n_meas
    t = np.arange(n) / fs
    x = np.sin(2 * np.pi * f * t + 0.3)
    y = iso.weight(x, fs, name, initial="rest")
    xs, ys = x[-n_meas:], y[-n_meas:]
    return math.sqrt(np.mean(ys**2) / np.mean(xs**2))


@pytest.mark.parametrize("name", ["Wd", "Wk"])
def test_analog_gain_matches_table3(name):
    for f, v in TABLES[name].items():
        g = iso.weighting_gain(f, name)
        assert_in_band(g, f, v)
        # the analog definition reproduces the (rounded) table closely
        assert g == pytest.approx(v / 1000.0, rel=0.01)


@pytest.mark.parametrize("name", ["Wd", "Wk"])
def test_discrete_weight_on_sines_fs1000(name):
    for f, v in TABLES[name].items():
        g = steady_sine_gain(1000.0, f, name)
        assert_in_band(g, f, v)
        assert g == pytest.approx(iso.weighting_gain(f, name), rel=0.005)


@pytest.mark.parametrize("fs", [50.0, 64.0, 200.0])
def test_discrete_weight_low_fs_no_warping(fs):
    # 100 Hz band limit above (or near) Nyquist: still the analog gain in-band
    for f in [0.5, 2.0, 8.0, 0.4 * fs]:
        for name in ("Wd", "Wk"):
            g = steady_sine_gain(fs, f, name)
            assert g == pytest.approx(iso.weighting_gain(f, name), rel=0.01), (fs, f, name)


def test_analog_polynomials_consistent():
    b, a = iso.wd_analog()
    assert len(b) == 4 and len(a) == 7  # s^2 (s + w3) w2^2 ... / three quadratics
    f = np.array([0.5, 1.0, 4.0, 80.0])
    _, h = signal.freqs(b, a, worN=2 * np.pi * f)
    np.testing.assert_allclose(np.abs(h), iso.weighting_gain(f, "Wd"), rtol=1e-9)
    bk, ak = iso.wk_analog()
    _, hk = signal.freqs(bk, ak, worN=2 * np.pi * f)
    np.testing.assert_allclose(np.abs(hk), iso.weighting_gain(f, "wk"), rtol=1e-9)
    b2, a2 = iso.weighting_analog(0.4, 100.0, 2.0, 2.0, 0.63)
    np.testing.assert_allclose(b2, b)
    np.testing.assert_allclose(a2, a)
    # zero DC gain (high-pass), roll-off above 100 Hz
    assert iso.weighting_gain(1e-3, "Wd") < 1e-4
    assert iso.weighting_gain(1000.0, "Wd") < iso.weighting_gain(100.0, "Wd") / 10


def test_vdv_of_sine():
    fs, A, T = 1000.0, 1.3, 20.0
    t = np.arange(int(T * fs)) / fs
    for name, f in [("Wd", 1.0), ("Wd", 4.0), ("Wk", 8.0)]:
        a = A * np.sin(2 * np.pi * f * t)
        expected = iso.weighting_gain(f, name) * A * (3 * T / 8) ** 0.25
        assert iso.vdv(a, fs, name) == pytest.approx(expected, rel=0.02)
    # name=None: the input is already weighted
    a = A * np.sin(2 * np.pi * 4.0 * t)
    assert iso.vdv(a, fs, None) == pytest.approx(A * (3 * T / 8) ** 0.25, rel=1e-3)


def test_rms_mtvv_crest_of_sine():
    fs, A, f = 500.0, 2.0, 4.0
    t = np.arange(int(10 * fs)) / fs
    aw = A * np.sin(2 * np.pi * f * t)
    assert iso.rms(aw) == pytest.approx(A / math.sqrt(2), rel=1e-3)
    assert iso.running_rms_mtvv(aw, fs) == pytest.approx(A / math.sqrt(2), rel=1e-3)
    assert iso.crest_factor(aw) == pytest.approx(math.sqrt(2), rel=1e-3)
    # a 0.5 s burst: MTVV (1 s linear) sees half its mean square, rms over 10 s much less
    burst = np.where((t > 3) & (t < 3.5), aw, 0.0)
    assert iso.running_rms_mtvv(burst, fs) == pytest.approx(A / 2, rel=0.02)
    assert iso.rms(burst) < iso.running_rms_mtvv(burst, fs) / 3
    assert iso.running_rms(aw, fs).shape == (aw.size - int(fs) + 1,)


def test_weight_edge_cases():
    fs = 100.0
    # constant (DC) input: nothing with the steady initial condition
    y = iso.weight(np.full(500, 3.0), fs)
    assert np.max(np.abs(y)) < 1e-12
    # ... while starting "at rest" shows the high-pass transient of the jump
    assert np.max(np.abs(iso.weight(np.full(500, 3.0), fs, initial="rest"))) > 0.5
    # batches along the last axis
    x = np.random.default_rng(1).normal(size=(3, 400))
    yb = iso.weight(x, fs)
    assert yb.shape == x.shape
    np.testing.assert_allclose(yb[1], iso.weight(x[1], fs), atol=1e-12)
    # empty and degenerate records
    assert iso.weight(np.array([]), fs).size == 0
    assert math.isnan(iso.vdv(np.array([]), fs))
    assert math.isnan(iso.rms([]))
    assert math.isnan(iso.crest_factor(np.zeros(10)))
    assert iso.running_rms_mtvv(np.ones(10), fs) == pytest.approx(1.0)  # shorter than tau
    with pytest.raises(ValueError):
        iso.weight(np.ones(10), 0.0)
    with pytest.raises(ValueError):
        iso.weighting_gain(1.0, "Wx")


@pytest.mark.parametrize("n, fs", [(5000, 1000.0), (20001, 1000.0), (999, 1000.0), (1, 100.0), (40, 100.0)])
def test_comfort_figures_are_the_four_functions_bit_for_bit(n, fs):
    """One pass over a_w^2 gives exactly what vdv, rms, running_rms_mtvv and crest_factor give."""
    rng = np.random.default_rng(n)
    aw = iso.weight(np.cumsum(rng.normal(size=n)) * 0.01 + rng.normal(size=n) * 0.3, fs)
    got = iso.comfort_figures(aw, fs, 1.0)
    want = (iso.vdv(aw, fs, None), iso.rms(aw), iso.running_rms_mtvv(aw, fs, 1.0), iso.crest_factor(aw))
    assert all(g == w or (math.isnan(g) and math.isnan(w)) for g, w in zip(got, want)), (got, want)
    v, r, m, cf = iso.comfort_figures(np.zeros(n), fs)
    assert (v, r, m) == (0.0, 0.0, 0.0) and math.isnan(cf)
    assert all(math.isnan(x) for x in iso.comfort_figures(np.array([]), fs))
