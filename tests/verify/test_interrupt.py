"""Interrupting ``drivesynth verify``, and its all-or-nothing output folder.

Signals go to a real run in a subprocess; the assertions are on the exit status, the one line on stderr,
the output folder's file hashes and the absence of worker processes, never on times.  Every wait is bounded
and the run is killed in a ``finally``.
"""

from __future__ import annotations

import hashlib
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
        assert lines == [f"drivesynth: interrupted; nothing written, {out} is as it was"], err
        assert "Traceback" not in err
        deadline = time.monotonic() + 10
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if alive(k)]
        assert hashes(out) == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
    finally:
        stop(proc, kids)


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
            staged = [p for p in tmp_path.iterdir() if p.name.startswith(".out.")]
            kids = children(proc.pid)
            if staged and (staged[0] / "summary.json").exists() and len(kids) >= 2:
                break
            time.sleep(0.1)
        else:
            pytest.fail("the report did not start")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert err.strip().splitlines() == [f"drivesynth: interrupted; nothing written, {out} is as it was"]
        deadline = time.monotonic() + 10
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [k for k in kids if alive(k)]
        assert hashes(out) == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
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
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "out"]
