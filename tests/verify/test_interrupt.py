"""Interrupting ``drivesynth verify``, and its all-or-nothing output folder.

Signals go to a real run in a subprocess; the assertions are on the exit status, the one line on stderr,
the output folder's file hashes and the absence of worker processes, never on times.  Every wait is bounded
and the run is killed in a ``finally``.
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from verify_helpers import SMALL, write

from drivesynth.base.errors import InputError
from drivesynth.cli import main
from drivesynth.spec import load_campaign
from drivesynth.verify.cases import expand

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

LONG = SMALL.replace("draws = 2", "draws = 60")      # about 240 cases: still running when signalled
TINY = SMALL.replace("draws = 2", "draws = 1")


def hashes(d: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def children(pid: int) -> set[int]:
    """Live (not zombie) processes whose parent is ``pid``."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def earlier_run(tmp_path: Path) -> Path:
    """A folder holding an earlier run's files (their content does not matter for the folder's fate)."""
    d = tmp_path / "out"
    d.mkdir()
    (d / "summary.json").write_text('{"campaign": {"seed": 1}}\n')
    (d / "indices.csv").write_text("case\n0\n")
    (d / "index.html").write_text("<html>earlier</html>\n")
    return d


def start(tmp_path: Path, out: Path) -> subprocess.Popen:
    camp = write(tmp_path, LONG)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "drivesynth.cli", "verify", str(camp), "--out", str(out),
                             "--workers", "2", "--no-report"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env, start_new_session=True)


def wait_for_workers(proc: subprocess.Popen, n: int = 2, timeout: float = 120.0) -> set[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        kids = children(proc.pid)
        if len(kids) >= n:
            return kids
        time.sleep(0.1)
    pytest.fail("the workers did not start")


def stop(proc: subprocess.Popen, kids: set[int]) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    for k in kids:
        if alive(k):
            os.kill(k, signal.SIGKILL)


@pytest.mark.parametrize("sig, count, code", [(signal.SIGINT, 1, 130), (signal.SIGINT, 2, 130),
                                              (signal.SIGTERM, 1, 143), (signal.SIGHUP, 1, 129)])
def test_signal_during_the_sweep(tmp_path, sig, count, code):
    out = earlier_run(tmp_path)
    before = hashes(out)
    proc = start(tmp_path, out)
    kids: set[int] = set()
    try:
        kids = wait_for_workers(proc)
        for _ in range(count):
            if sig == signal.SIGINT:
                os.killpg(proc.pid, sig)          # as a terminal's Ctrl-C: the whole process group
            else:
                proc.send_signal(sig)
            time.sleep(0.2)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"drivesynth: interrupted; nothing written, {out} is as "
                                                       "it was"), err
        assert "Traceback" not in err
        deadline = time.monotonic() + 10
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if alive(k)]
        assert hashes(out) == before
        # beside the folder only the finished cases' cache (for --resume), nothing else
        assert sorted(p.name for p in tmp_path.iterdir()) in (["c.toml", "out"], [".out.cases", "c.toml", "out"])
    finally:
        stop(proc, kids)


def cached_rows(out: Path) -> int:
    try:
        return len((out.parent / f".{out.name}.cases" / "rows.jsonl").read_text().splitlines())
    except OSError:
        return 0


def test_resume_after_an_interruption_gives_the_uninterrupted_bytes(tmp_path, capsys):
    out = tmp_path / "out"
    proc = start(tmp_path, out)
    kids: set[int] = set()
    try:
        kids = wait_for_workers(proc)
        deadline = time.monotonic() + 300
        while cached_rows(out) < 40 and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 130, err
        assert "finished cases kept for the same command with --resume" in err, err
    finally:
        stop(proc, kids)
    kept = cached_rows(out)
    assert 40 <= kept < 240 and not out.exists()
    camp = tmp_path / "c.toml"
    assert main(["verify", str(camp), "--out", str(out), "--workers", "2", "--no-report", "--resume"]) == 0
    said = capsys.readouterr().out
    assert f"{kept} of them read back from the interrupted run" in said, said
    assert not (tmp_path / ".out.cases").exists()            # a completed run removes its cache
    whole = tmp_path / "whole"
    assert main(["verify", str(camp), "--out", str(whole), "--workers", "1", "--no-report"]) == 0
    assert (out / "indices.csv").read_bytes() == (whole / "indices.csv").read_bytes()
    ja, jb = (json.loads((d / "summary.json").read_text()) for d in (out, whole))
    ja.pop("run"), jb.pop("run")
    assert ja == jb


def test_resume_ignores_a_cache_of_another_campaign(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["verify", str(write(tmp_path, TINY)), "--out", str(out), "--workers", "1", "--no-report"]) == 0
    cache = tmp_path / ".out.cases"
    cache.mkdir()
    (cache / "key.json").write_text('{"key": "another"}\n')
    (cache / "rows.jsonl").write_text('{"case": 0, "vdv": 1.0}\n')
    assert main(["verify", str(tmp_path / "c.toml"), "--out", str(out), "--workers", "1", "--no-report",
                 "--resume"]) == 0
    assert "read back" not in capsys.readouterr().out and not cache.exists()


def test_signal_during_the_report(tmp_path):
    out = earlier_run(tmp_path)
    before = hashes(out)
    camp = write(tmp_path, SMALL)
    proc = subprocess.Popen([sys.executable, "-m", "drivesynth.cli", "verify", str(camp), "--out", str(out),
                             "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    kids: set[int] = set()
    try:
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline:          # the report's pool, drawing in the staged folder
            assert proc.poll() is None, proc.communicate()
            staged = [p for p in tmp_path.iterdir() if p.name.startswith(".out.") and p.name.endswith(".partial")]
            kids = children(proc.pid)
            if staged and (staged[0] / "summary.json").exists() and len(kids) >= 2:
                break
            time.sleep(0.1)
        else:
            pytest.fail("the report did not start")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        n = len(expand(load_campaign(camp)))          # every case finished: only the report was cut short
        assert err.strip().splitlines() == [f"drivesynth: interrupted; nothing written, {out} is as it was; "
                                            f"{n} finished cases kept for the same command with --resume"]
        deadline = time.monotonic() + 10
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if alive(k)]
        assert hashes(out) == before
        assert sorted(p.name for p in tmp_path.iterdir()) == [".out.cases", "c.toml", "out"]
    finally:
        stop(proc, kids)


def test_killed_parent_leaves_no_worker(tmp_path):
    proc = start(tmp_path, tmp_path / "out")
    kids: set[int] = set()
    try:
        kids = wait_for_workers(proc)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        deadline = time.monotonic() + 10
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if alive(k)]
    finally:
        stop(proc, kids)


def test_refuses_a_folder_that_is_not_a_verification(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["verify", str(write(tmp_path, TINY)), "--out", str(out), "--workers", "1", "--no-report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no summary.json" in err[0]
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_rerun_replaces_the_folder_and_a_failed_report_keeps_it(tmp_path, capsys, monkeypatch):
    camp = str(write(tmp_path, TINY))
    out = earlier_run(tmp_path)
    (out / "stale.txt").write_text("from an earlier run")
    assert main(["verify", camp, "--out", str(out), "--workers", "1", "--no-report"]) in (0, 1)
    assert sorted(p.name for p in out.iterdir()) == ["indices.csv", "summary.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
    before = hashes(out)
    capsys.readouterr()

    import drivesynth.report.html as report_html

    def broken(*a, **k):
        raise InputError("report failed")

    monkeypatch.setattr(report_html, "write_report", broken)
    assert main(["verify", camp, "--out", str(out), "--workers", "1"]) == 2
    assert hashes(out) == before
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("drivesynth: error: report failed; ") and "--resume" in err[0], err
    # the finished cases are kept beside the folder: the same command with --resume redraws only the report
    assert sorted(p.name for p in tmp_path.iterdir()) == [".out.cases", "c.toml", "out"]
    monkeypatch.undo()
    assert main(["verify", camp, "--out", str(out), "--workers", "1", "--resume"]) in (0, 1)
    assert "read back from the interrupted run" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
