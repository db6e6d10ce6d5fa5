"""`drivesynth indices TRACE.csv`: a synthetic trace with known answers; bad traces give one line and exit 2."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from drivesynth.cli import main
from drivesynth.verify import iso2631

FS, T0, ZETA, FD, DELTA, A0 = 1000.0, 1.0, 0.1, 5.0, 2.0, 0.5


def shuffle_trace(fs=FS, t_end=6.0):
    t = np.arange(int(round(t_end * fs))) / fs
    wd = 2 * np.pi * FD
    sigma = ZETA * wd / math.sqrt(1 - ZETA**2)
    tau = np.clip(t - T0, 0.0, None)
    a = A0 + np.where(t >= T0, DELTA * (1 - np.exp(-sigma * tau) * np.cos(wd * tau)), 0.0)
    return t, a


def write_csv(path, t, a, extra=True):
    cols = {"time[s]": t, "a_vehicle[m/s^2]": a}
    if extra:
        cols["v_vehicle[m/s]"] = np.cumsum(a) / FS    # other columns are ignored
    pd.DataFrame(cols).to_csv(path, index=False, float_format="%.12g")
    return path


def run(capsys, *argv):
    rc = main(["indices", *map(str, argv)])
    out, err = capsys.readouterr()
    return rc, out, err


def test_json_known_answers(tmp_path, capsys):
    t, a = shuffle_trace()
    p = write_csv(tmp_path / "trace.csv", t, a)
    rc, out, err = run(capsys, p, "--json", "--events", "1.0")
    assert rc == 0 and err == ""
    d = json.loads(out)
    for k in ("vdv", "peak_jerk", "first_shuffle_pp", "shuffle_frequency_hz", "damping_ratio", "settling_time",
              "response_delay"):
        assert isinstance(d[k], float), k
    assert d["shuffle_frequency_hz"] == pytest.approx(FD, rel=2e-3)
    assert d["damping_ratio"] == pytest.approx(ZETA, rel=5e-3)
    assert d["vdv"] == pytest.approx(float(iso2631.vdv(a, FS, "Wd")), rel=1e-9)   # whole trace, m/s^1.75
    assert d["delta"] == pytest.approx(DELTA, rel=0.02)
    assert 0 <= d["response_delay"] < 0.02
    assert d["n_samples"] == t.size and d["fs_hz"] == pytest.approx(FS)
    assert d["events_detected"] is False and len(d["events"]) == 1 and d["resampled"] is False


def test_detected_events_and_text_output(tmp_path, capsys):
    t, a = shuffle_trace()
    p = write_csv(tmp_path / "trace.csv", t, a, extra=False)
    rc, out, _ = run(capsys, p, "--json")
    d = json.loads(out)
    assert rc == 0 and d["events_detected"] and len(d["events"]) == 1
    assert d["events"][0]["t0"] == pytest.approx(T0, abs=0.06)
    rc, out, _ = run(capsys, p)
    assert rc == 0 and "whole trace:" in out and "shuffle_frequency_hz" in out and "m/s^1.75" in out


def test_non_uniform_trace_is_resampled(tmp_path, capsys):
    t, a = shuffle_trace()
    keep = np.ones(t.size, bool)
    keep[1::7] = False                       # drop samples: steps of 1 and 2 ms
    p = write_csv(tmp_path / "nu.csv", t[keep], a[keep])
    rc, out, _ = run(capsys, p, "--json", "--events", "1.0")
    d = json.loads(out)
    assert rc == 0 and d["resampled"] is True
    assert d["shuffle_frequency_hz"] == pytest.approx(FD, rel=0.01)


@pytest.mark.parametrize("case,needle", [
    ("missing", "file not found"),
    ("no_column", "column a_vehicle[m/s^2] missing"),
    ("text", "are not all numbers"),
    ("unsorted", "not strictly increasing"),
    ("short", "at least 8 samples"),
    ("bad_events", "--events"),
    ("events_outside", "outside the trace"),
])
def test_bad_traces_exit_2(tmp_path, capsys, case, needle):
    t, a = shuffle_trace(t_end=2.0)
    p = tmp_path / "bad.csv"
    args = [p]
    if case == "no_column":
        pd.DataFrame({"time[s]": t, "a[m/s^2]": a}).to_csv(p, index=False)
    elif case == "text":
        p.write_text("time[s],a_vehicle[m/s^2]\n0,1\n0.001,x\n" + "".join(f"{i / 1e3},1\n" for i in range(2, 20)))
    elif case == "unsorted":
        write_csv(p, t[::-1].copy(), a)
    elif case == "short":
        write_csv(p, t[:5], a[:5])
    elif case == "bad_events":
        write_csv(p, t, a)
        args += ["--events", "1.0,x"]
    elif case == "events_outside":
        write_csv(p, t, a)
        args += ["--events", "5.0"]
    rc, out, err = run(capsys, *args)
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and lines[0].startswith("drivesynth: error:"), err
