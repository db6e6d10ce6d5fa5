"""Driveability event and trace indices on synthetic signals with known answers."""

import math

import numpy as np
import pytest
from scipy import signal

from drivesynth.base.signal import detrend_linear
from drivesynth.verify import indices as I
from drivesynth.verify import iso2631
from drivesynth.verify.indices import (
    EVENT_KEYS,
    clear_caches,
    detect_events,
    event_indices,
    lowpass_zero_phase,
    prepare_trace,
    trace_indices,
)

FS = 1000.0
T0 = 1.0
A_INIT = 0.5
ZETA = 0.1
FD = 5.0  # damped shuffle frequency, Hz
T_END = 6.0


def shuffle_step(t, delta, zeta=ZETA, fd=FD, t0=T0, a_init=A_INIT):
    """a = a_init + delta (1 - exp(-zeta wn tau) cos(wd tau)) for tau = t - t0 >= 0."""
    wd = 2 * np.pi * fd
    sigma = zeta * wd / math.sqrt(1 - zeta**2)  # = zeta * wn
    tau = t - t0
    on = tau >= 0
    taup = np.where(on, tau, 0.0)
    return a_init + np.where(on, delta * (1 - np.exp(-sigma * taup) * np.cos(wd * taup)), 0.0)


def grid(fs, t_end=T_END):
    return np.arange(int(round(t_end * fs))) / fs


def reference_indices(delta, fs_ref=100_000.0):
    """The index definitions applied independently on a 100 kHz version.

    Same low-pass (2nd-order Butterworth at 10 Hz, run forward and backward),
    exact levels a0 = A_INIT and a_ss = A_INIT + delta, crossings and extrema
    read off the fine grid (10 us resolution).
    """
    t = grid(fs_ref)
    a = shuffle_step(t, delta)
    sos = signal.butter(2, 10.0, fs=fs_ref, output="sos")
    af = signal.sosfiltfilt(sos, a)
    a0, ass = A_INIT, A_INIT + delta
    after = t >= T0
    ta, y = t[after], (af[after] - a0) / delta
    t10 = ta[np.argmax(y >= 0.1)]
    i90 = int(np.argmax(y >= 0.9))
    t90 = ta[i90]
    x = (af[after] - ass) * np.sign(delta)
    outside = np.nonzero(np.abs(x) > 0.05 * abs(delta))[0]
    # first local max after t90 and the next local min
    dx = np.diff(x[i90:])
    imax = i90 + int(np.argmax((dx[:-1] > 0) & (dx[1:] <= 0))) + 1
    dx2 = np.diff(x[imax:])
    imin = imax + int(np.argmax((dx2[:-1] < 0) & (dx2[1:] >= 0))) + 1
    jerk = np.gradient(af, 1 / fs_ref)
    return {
        "response_delay": t10 - T0,
        "rise_time": t90 - t10,
        "overshoot": x.max() / abs(delta),
        "settling_time": ta[outside[-1]] - T0,
        "first_shuffle_pp": x[imax] - x[imin],
        "peak_jerk": np.max(np.abs(jerk[after])),
    }


@pytest.fixture(scope="module")
def ref_up():
    return reference_indices(2.0)


def envelope_settling(zeta=ZETA, fd=FD):
    sigma = zeta * 2 * np.pi * fd / math.sqrt(1 - zeta**2)
    return math.log(1 / 0.05) / sigma


@pytest.mark.parametrize("delta", [2.0, -1.5])
def test_damped_shuffle_step(delta, ref_up):
    t = grid(FS)
    r = event_indices(t, shuffle_step(t, delta), T0)
    assert set(EVENT_KEYS) <= set(r)
    assert r["a0"] == pytest.approx(A_INIT, abs=1e-9)
    assert r["a_ss"] == pytest.approx(A_INIT + delta, abs=1e-4)
    assert r["delta"] == pytest.approx(delta, abs=1e-4)
    # frequency and damping against the analytic signal
    assert r["shuffle_frequency_hz"] == pytest.approx(FD, rel=0.02)
    assert r["damping_ratio"] == pytest.approx(ZETA, rel=0.10)
    # normalised indices are sign-free: the reference of the +2 step serves both
    ref = ref_up
    assert r["response_delay"] == pytest.approx(ref["response_delay"], abs=1.5e-3)
    assert r["rise_time"] == pytest.approx(ref["rise_time"], abs=1.5e-3)
    assert r["overshoot"] == pytest.approx(ref["overshoot"], abs=0.01)
    assert r["settling_time"] == pytest.approx(ref["settling_time"], abs=5e-3)
    scale = abs(delta) / 2.0
    assert r["first_shuffle_pp"] == pytest.approx(ref["first_shuffle_pp"] * scale, rel=0.01)
    assert r["peak_jerk"] == pytest.approx(ref["peak_jerk"] * scale, rel=0.01)
    # positive magnitudes for a tip-out too
    for k in ("rise_time", "first_shuffle_pp", "overshoot", "peak_jerk", "vdv"):
        assert r[k] > 0, k
    # overshoot: below the unfiltered exp(-pi zeta / sqrt(1 - zeta^2)), the
    # 10 Hz low-pass passes ~94 % at 5 Hz
    os_raw = math.exp(-math.pi * ZETA / math.sqrt(1 - ZETA**2))
    assert 0.9 * os_raw < r["overshoot"] < os_raw
    # settling: the last 5 % exit lies within half a period before the envelope time
    t_env = envelope_settling()
    assert t_env - 0.5 / FD - 0.02 <= r["settling_time"] <= t_env + 0.02


def test_sampling_rate_independence():
    # the same event sampled at 200 Hz gives the same indices
    r1 = event_indices(grid(FS), shuffle_step(grid(FS), 2.0), T0)
    t2 = grid(200.0)
    r2 = event_indices(t2, shuffle_step(t2, 2.0), T0)
    for k in ("shuffle_frequency_hz", "damping_ratio", "overshoot"):
        assert r2[k] == pytest.approx(r1[k], rel=0.02), k
    for k in ("response_delay", "rise_time", "settling_time"):
        assert r2[k] == pytest.approx(r1[k], abs=5e-3), k


def test_pure_step():
    t = grid(FS)
    r = event_indices(t, A_INIT + 2.0 * (t >= T0), T0)
    assert math.isnan(r["shuffle_frequency_hz"])
    assert math.isnan(r["damping_ratio"])
    assert abs(r["first_shuffle_pp"]) < 0.05 * 2.0
    assert r["overshoot"] < 0.05  # only the zero-phase filter's own overshoot
    # the zero-phase filter is half-way at the step: 10 % is already passed at t0
    assert r["response_delay"] == 0.0
    # rise time of the 10 Hz zero-phase Butterworth step response, fine grid
    tf = grid(100_000.0)
    af = signal.sosfiltfilt(signal.butter(2, 10.0, fs=1e5, output="sos"), (tf >= T0) * 1.0)
    rise = tf[np.argmax(af >= 0.9)] - max(T0, tf[np.argmax(af >= 0.1)])
    assert r["rise_time"] == pytest.approx(rise, abs=1.5e-3)


def test_flat_top_ripple_is_not_a_shuffle():
    """An overshoot with a flat top and a ripple far below 5 % of the step, then a slow drift (a tip-out on
    the engine-braking line, found in the MPC's campaign): one peak, no damping ratio.  Two maxima of that
    top can round to the same height; each must not borrow the other's prominence."""
    t = grid(FS)
    delta = -2.26
    tau = np.clip(t - T0, 0.0, None)
    window = 0.5 * (np.tanh((tau - 0.3) / 0.03) - np.tanh((tau - 0.9) / 0.03))
    top = 0.11 * window                                            # the overshoot: a flat top, 5 % of the step
    ripple = 3e-3 * np.cos(2 * np.pi * 16.0 * tau) * window        # 16 Hz; after the 10 Hz low-pass ~0.02 %
    drift = 0.06 * tau / (T_END - T0)                              # the braking line drifting
    a = A_INIT + np.where(t >= T0, delta * (1 - np.exp(-tau / 0.08)) - top + ripple + drift, 0.0)
    r = event_indices(t, a, T0)
    assert math.isnan(r["damping_ratio"]) and math.isnan(r["shuffle_frequency_hz"]), r
    assert 0.11 <= r["first_shuffle_pp"] < 0.2    # the top (0.11) over the drifting line is still the first swing


def test_damping_of_a_noisy_shuffle_is_not_biased_by_noise_peaks(monkeypatch):
    """A zeta = 0.1 shuffle under white noise whose low-passed level is 3 % of the step (the noisy-sensor
    closed loops of the campaigns): the noise peaks above 5 % of the step would enter the decrement and read
    zeta about half the truth; with the pre-event noise floor the median over 40 draws is within 10 %."""
    import drivesynth.verify.indices as I

    t = grid(FS)

    def median_zeta():
        rng = np.random.default_rng(7)
        z = [event_indices(t, shuffle_step(t, 1.0, zeta=0.1) + 0.2 * rng.standard_normal(t.size), T0)["damping_ratio"]
             for _ in range(40)]
        return float(np.nanmedian(z))

    assert 0.08 <= median_zeta() <= 0.11     # 0.09-0.097 over seeds 0-5: peaks near the floor still lean low
    monkeypatch.setattr(I, "NOISE_SIGMAS", 0.0)
    assert median_zeta() < 0.07              # 0.045-0.063: the bias the noise floor removes
    # and a noise-free trace is untouched (its pre-event window is flat)
    r = event_indices(t, shuffle_step(t, 1.0, zeta=0.1), T0)
    assert r["damping_ratio"] == pytest.approx(0.1, rel=0.02)


def test_slow_wander_has_no_shuffle_damping():
    """Peaks 1.4 s apart (0.7 Hz, below the 1-10 Hz shuffle band) give their frequency but no damping ratio:
    there is no decrement per shuffle period to measure."""
    t = grid(FS)
    r = event_indices(t, shuffle_step(t, 1.0, zeta=0.05, fd=0.7), T0)
    assert r["shuffle_frequency_hz"] == pytest.approx(0.7, rel=0.05)
    assert math.isnan(r["damping_ratio"])
    r = event_indices(t, shuffle_step(t, 1.0, zeta=0.05, fd=0.7), T0, band=None)   # no band: measured
    assert 0.03 < r["damping_ratio"] < 0.08


def test_peak_jerk_of_ramp():
    t = grid(FS)
    slope, t_ramp, t_blend = 1.5, 2.0, 0.2  # m/s^3, s, s
    # ramp whose jerk rises and falls as raised cosines over t_blend
    u = t - T0
    rise = 0.5 * (1 - np.cos(np.pi * np.clip(u / t_blend, 0, 1)))
    fall = 0.5 * (1 - np.cos(np.pi * np.clip((t_ramp - u) / t_blend, 0, 1)))
    jerk = slope * np.minimum(rise, fall) * (u > 0) * (u < t_ramp)
    a = A_INIT + np.concatenate([[0.0], np.cumsum(0.5 * (jerk[1:] + jerk[:-1])) / FS])
    r = event_indices(t, a, T0)
    assert r["peak_jerk"] == pytest.approx(slope, rel=0.02)
    assert trace_indices(t, a, events=[T0])["peak_jerk"] == pytest.approx(slope, rel=0.02)
    # sharp corners: the jerk is a step, and its low-passed peak is the slope
    # times the overshoot of the zero-phase filter's step response (3.4 %)
    a = A_INIT + slope * np.clip(u, 0.0, t_ramp)
    r = event_indices(t, a, T0)
    tf = grid(100_000.0, 2.0)
    step = signal.sosfiltfilt(signal.butter(2, 10.0, fs=1e5, output="sos"), (tf >= 1.0) * 1.0)
    assert r["peak_jerk"] == pytest.approx(slope * step.max(), rel=0.005)
    assert r["delta"] == pytest.approx(slope * t_ramp, rel=1e-3)


def test_lowpass_zero_phase_gain_and_phase():
    fs, fc = FS, 10.0
    t = grid(fs, 4.0)
    x = np.sin(2 * np.pi * fc * t)
    y = lowpass_zero_phase(x, fs, fc)
    mid = slice(1000, 3000)
    # |H|^2 = 1/2 at fc (-6 dB), no phase shift
    assert np.max(np.abs(y[mid] - 0.5 * x[mid])) < 5e-3
    # a line passes unchanged (odd extension at the ends)
    line = 0.3 + 2.0 * t
    np.testing.assert_allclose(lowpass_zero_phase(line, fs, fc), line, atol=1e-9)
    # ... also for records shorter than the extension (repeated reflection)
    short = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(lowpass_zero_phase(short, fs, fc), short, atol=1e-3)
    assert lowpass_zero_phase(np.ones((2, 5)), fs, fc).shape == (2, 5)


def test_detrend_linear_is_scipys_detrend_bit_for_bit():
    """The noise floor's least-squares detrend with its design matrix cached is scipy.signal.detrend."""
    rng = np.random.default_rng(4)
    for n in (1, 2, 10, 500, 2999):
        x = 1.3 + np.linspace(0.0, 0.4, n) + 1e-3 * rng.normal(size=n)
        for rec in (x, x[::-1], np.round(x, 2)):
            assert np.array_equal(detrend_linear(rec), signal.detrend(rec))
    assert detrend_linear(np.array([])).size == 0


@pytest.mark.parametrize("fs, fc, n", [(1000.0, 10.0, 5001), (1000.0, 10.0, 302), (200.0, 10.0, 2000),
                                       (1000.0, 2.5, 20001), (999.9, 10.0, 777)])
def test_lowpass_zero_phase_is_scipys_sosfiltfilt_bit_for_bit(fs, fc, n):
    """The low-pass with its design cached is scipy.signal.sosfiltfilt (odd padding over ceil(3 fs / fc)
    samples), to the last bit, for single records and batches."""
    rng = np.random.default_rng(n)
    x = np.cumsum(rng.normal(size=(3, n)), axis=-1) + 0.2 * rng.normal(size=(3, n))
    pad = math.ceil(3 * fs / fc)
    ref = signal.sosfiltfilt(signal.butter(2, fc, fs=fs, output="sos"), x, axis=-1, padtype="odd", padlen=pad)
    assert np.array_equal(lowpass_zero_phase(x, fs, fc), ref)
    assert np.array_equal(lowpass_zero_phase(x[1], fs, fc), ref[1])


def test_shuffle_band_energy_of_sine():
    fs, amp, f, T = FS, 0.8, 4.0, 8.0
    t = grid(fs, T)
    a = 1.0 + amp * np.sin(2 * np.pi * f * t)
    for taper in (0.05, None):  # Tukey with 50 ms tapers, and full Hann
        r = event_indices(t, a, 0.0, energy_taper=taper)
        assert r["shuffle_band_energy"] == pytest.approx(amp**2 * T / 2, rel=0.03)
    # out of band: nothing
    r = event_indices(t, 1.0 + amp * np.sin(2 * np.pi * 25.0 * t), 0.0)
    assert r["shuffle_band_energy"] < 1e-3 * amp**2 * T
    # same number as scipy.signal.periodogram with the stated options
    from scipy import fft

    x = a + 0.1 * t
    n = x.size
    f_k, p = signal.periodogram(
        x, fs, window="hann", detrend="linear", nfft=fft.next_fast_len(n, real=True)
    )
    sel = (f_k >= 1.0) & (f_k <= 10.0)
    expected = p[sel].sum() * (f_k[1] - f_k[0]) * n / fs
    r = event_indices(t, x, 0.0, energy_taper=None)
    assert r["shuffle_band_energy"] == pytest.approx(expected, rel=1e-9)


def test_event_vdv_is_wd_over_window():
    t = grid(FS)
    a = shuffle_step(t, 2.0)
    r = event_indices(t, a, T0, window=3.0)
    aw = iso2631.weight(a, FS, "Wd")
    sel = (t >= T0) & (t <= T0 + 3.0)
    assert r["vdv"] == pytest.approx(float(np.sum(aw[sel] ** 4) / FS) ** 0.25, rel=1e-9)
    assert r["t_end"] == pytest.approx(T0 + 3.0)


def test_degenerate_inputs_give_nan():
    t = grid(FS, 2.0)
    const = np.full(t.size, 1.2)
    r = event_indices(t, const, 0.5)
    for k in (
        "response_delay",
        "rise_time",
        "first_shuffle_pp",
        "shuffle_frequency_hz",
        "damping_ratio",
        "settling_time",
        "overshoot",
    ):
        assert math.isnan(r[k]), k
    assert r["delta"] == pytest.approx(0.0, abs=1e-12)
    assert r["peak_jerk"] == pytest.approx(0.0, abs=1e-9)
    bad_inputs = [
        (t[:3], const[:3], 0.001),  # too short
        (np.array([]), np.array([]), 0.0),
        (t, const[:-1], 0.5),  # length mismatch
        (t, np.where(t > 1, np.nan, 1.0), 0.5),  # non-finite
        (t, const, 5.0),  # t0 after the trace
        (t, const, float("nan")),
        (t[::-1], const, 0.5),  # not increasing
    ]
    for tt, aa, t0 in bad_inputs:
        r = event_indices(tt, aa, t0)
        assert set(EVENT_KEYS) <= set(r)
        assert math.isnan(r["rise_time"]) and math.isnan(r["vdv"])
        tr = trace_indices(tt, aa)
        assert tr["events"] == [] or math.isnan(tr["events"][0]["rise_time"])
    # event at the very end: too few samples in the window
    r = event_indices(t, const, t[-2])
    assert math.isnan(r["a_ss"])
    # constant trace: no events, finite whole-trace values
    tr = trace_indices(t, const)
    assert tr["events"] == []
    assert math.isnan(tr["shuffle_frequency_hz"])
    assert tr["vdv"] == pytest.approx(0.0, abs=1e-9)
    assert tr["peak_jerk"] == pytest.approx(0.0, abs=1e-9)


def two_event_trace():
    t = grid(FS, 8.0)
    a = shuffle_step(t, 2.0, t0=1.0) + shuffle_step(t, -2.0, t0=4.5, a_init=0.0)
    return t, a


def test_trace_indices_detects_events():
    t, a = two_event_trace()
    ev = detect_events(t, a)
    assert len(ev) == 2
    # onsets a few tens of ms before the change (zero-phase filter pre-response)
    for t_true, t_det in zip([1.0, 4.5], ev):
        assert t_true - 0.06 <= t_det <= t_true + 0.005
    r = trace_indices(t, a)
    assert [e["t0"] for e in r["events"]] == pytest.approx(ev)
    assert r["events"][0]["t_end"] == pytest.approx(ev[1])
    assert r["events"][1]["delta"] == pytest.approx(-2.0, abs=0.01)
    # first event merged under the event_indices names
    assert r["shuffle_frequency_hz"] == pytest.approx(FD, rel=0.02)
    assert r["damping_ratio"] == pytest.approx(ZETA, rel=0.10)
    assert r["first_shuffle_pp"] == r["events"][0]["first_shuffle_pp"]
    assert r["t0"] == r["events"][0]["t0"]
    # whole-trace values keep their names; the event's are prefixed
    assert r["event_vdv"] == r["events"][0]["vdv"]
    assert r["event_peak_jerk"] == r["events"][0]["peak_jerk"]
    assert r["peak_jerk"] >= max(e["peak_jerk"] for e in r["events"])
    aw = iso2631.weight(a, FS, "Wd")
    assert r["vdv"] == pytest.approx(iso2631.vdv(aw, FS, None), rel=1e-12)
    assert r["rms_w"] == pytest.approx(iso2631.rms(aw), rel=1e-12)
    assert r["mtvv"] == pytest.approx(iso2631.running_rms_mtvv(aw, FS), rel=1e-12)
    # given events: same per-event numbers as event_indices with that window
    r2 = trace_indices(t, a, events=[4.5, 1.0])
    e1 = event_indices(t, a, 1.0, window=3.5)
    for k in EVENT_KEYS:
        assert r2["events"][0][k] == pytest.approx(e1[k], nan_ok=True), k
    assert r2["response_delay"] == pytest.approx(e1["response_delay"])


def test_detector_ignores_shuffle_and_small_changes():
    t = grid(FS, 10.0)
    # big step with a lightly damped 3 Hz shuffle: one event, not one per cycle
    a = shuffle_step(t, 4.0, zeta=0.05, fd=3.0, t0=2.0)
    assert len(detect_events(t, a)) == 1
    # a 0.2 m/s^2 step is below the 0.3 m/s^2 threshold; noise alone is nothing
    assert detect_events(t, A_INIT + 0.2 * (t >= 2.0)) == []
    noise = np.random.default_rng(0).normal(0.0, 0.1, t.size)
    assert detect_events(t, noise) == []


def _same(d1, d2):
    """Two index dicts equal to the last bit (NaN equal to NaN), events included."""
    assert list(d1) == list(d2)
    for k, v in d1.items():
        if k == "events":
            assert len(v) == len(d2[k])
            for e1, e2 in zip(v, d2[k]):
                _same(e1, e2)
        else:
            assert v == d2[k] or (math.isnan(v) and math.isnan(d2[k])), k


def noisy_three_events(noise, fs=FS, seed=0):
    """Tip-in, tip-out, tip-in 3 s apart with a zeta = 0.08 shuffle and white noise of ``noise`` m/s^2."""
    t = grid(fs, 10.0)
    a = (shuffle_step(t, 1.5, zeta=0.08, t0=1.0) + shuffle_step(t, -2.0, zeta=0.08, t0=4.0, a_init=0.0)
         + shuffle_step(t, 1.0, zeta=0.08, t0=7.0, a_init=0.0))
    return t, a + noise * np.random.default_rng(seed).standard_normal(t.size)


def test_cached_and_uncached_designs_give_identical_indices():
    """The filter designs, weighting responses and windows cached per rate and length change nothing:
    indices computed right after clearing every cache, with the caches warm, after another rate has been
    through them, and from a prepared trace are the same to the last bit."""
    t, a = noisy_three_events(0.05)
    t2, a2 = noisy_three_events(0.05, fs=200.0)
    clear_caches()
    cold = trace_indices(t, a, events=[1.0, 4.0, 7.0])
    warm = trace_indices(t, a, events=[1.0, 4.0, 7.0])
    trace_indices(t2, a2, events=[1.0, 4.0, 7.0])
    again = trace_indices(t, a, events=[1.0, 4.0, 7.0])
    prepared = trace_indices(t, a, events=[1.0, 4.0, 7.0], prepared=prepare_trace(t, a))
    for d in (warm, again, prepared):
        _same(cold, d)
    # a trace prepared with another cut-off is not used for this one
    _same(cold, trace_indices(t, a, events=[1.0, 4.0, 7.0], prepared=prepare_trace(t, a, fc=5.0)))
    clear_caches()
    _same(event_indices(t, a, 4.0, window=3.0), event_indices(t, a, 4.0, window=3.0))


@pytest.mark.parametrize("noise", [0.0, 0.002, 0.01, 0.03, 0.1, 0.4])
def test_estimated_noise_floor_gives_the_indices_of_the_exact_fit(noise, monkeypatch):
    """Where the closed-form estimate of the tail's noise settles the threshold, the indices are those of
    scipy's least-squares fit on every window: from noise-free to noise-dominated traces, and an
    undamped shuffle whose tail is no noise at all."""
    t, a = noisy_three_events(noise, seed=3)
    undamped = shuffle_step(t, 1.0, zeta=0.002, t0=1.0)
    quick = [trace_indices(t, x, events=[1.0, 4.0, 7.0]) for x in (a, undamped)]
    monkeypatch.setattr(I, "NOISE_FLOOR_ESTIMATE", False)
    exact = [trace_indices(t, x, events=[1.0, 4.0, 7.0]) for x in (a, undamped)]
    for q, e in zip(quick, exact):
        _same(q, e)
