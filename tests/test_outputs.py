"""All or nothing: ``drivesynth falsify``, ``compare`` and ``design`` replace their output as a whole.

Each run is a subprocess.  A signal arrives at a chosen point (the command's own function there sends it to
its process: the run is then exactly where the test wants it) or from outside while worker processes run;
a failure is forced the same way (the disk is full when a file is written).  The assertions are on the exit
status, the one line on stderr, the hashes of the previous output (unchanged) and what is left beside it
(nothing but what the message names), never on times.  Every wait is bounded and a run is killed in a
``finally``.
"""

from __future__ import annotations

import hashlib
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals and /proc")

#: Runs ``drivesynth ARGS`` with ``MODULE.NAME`` wrapped: on its first call it sends ACTION (SIGINT, SIGTERM)
#: to this process, or, with ACTION "ENOSPC:SUFFIX", raises "no space left" when called on a path ending
#: in SUFFIX.  ``python -c DRIVER MODULE NAME ACTION ARGS...``
DRIVER = textwrap.dedent("""\
    import errno, importlib, os, signal, sys
    mod, name, action = sys.argv[1:4]
    m = importlib.import_module(mod)
    real = getattr(m, name)
    def hooked(*a, **k):
        if action.startswith("ENOSPC:"):
            if any(isinstance(x, (str, os.PathLike)) and os.fspath(x).endswith(action[7:]) for x in a):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        else:
            os.kill(os.getpid(), getattr(signal, action))
        return real(*a, **k)
    setattr(m, name, hooked)
    from drivesynth.cli import main
    sys.exit(main(sys.argv[4:]))
    """)

#: One closed-loop target, two short searched runs.
CAMPAIGN = """\
[campaign]
name = "one"
description = "the damper on a tip-in"
seed = 7

[controllers]
open_loop = "open_loop"
damper = { kind = "damper", gain = 4.0 }

[scenarios.tip_in]
file = "tip_in_2nd"
class = "tip_in"

[[sweep]]
name = "tips"
controllers = ["open_loop", "damper"]
scenarios = ["tip_in"]
points = [[2, 30.0]]
draws = 2

[sweep.random]
"body.M_v" = { uniform = [1100.0, 1450.0] }
"""


def hashes(d: Path) -> dict:
    """Every file under ``d`` (relative path -> sha256)."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*")) if p.is_file()}


def driven(hook: str, action: str, *args, timeout: float = 600) -> subprocess.CompletedProcess:
    mod, name = hook.rsplit(".", 1)
    return subprocess.run([sys.executable, "-c", DRIVER, mod, name, action, *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env=dict(os.environ, PYTHONUNBUFFERED="1"))


def one_line(p: subprocess.CompletedProcess, code: int, start: str) -> str:
    assert p.returncode == code, (p.returncode, p.stderr)
    assert "Traceback" not in p.stderr, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(start), p.stderr
    return lines[0]


def earlier(folder: Path, marker: str) -> dict:
    """An earlier run's folder (its content does not matter for its fate): its hashes."""
    folder.mkdir()
    (folder / marker).write_text('{"earlier": true}\n')
    (folder / "other.txt").write_text("from the earlier run\n")
    return hashes(folder)


# --------------------------------------------------------------------------
# falsify
# --------------------------------------------------------------------------


@pytest.fixture
def campaign(tmp_path) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(CAMPAIGN)
    return p


def falsify_args(campaign: Path, out: Path, budget: int = 2, workers: int = 1) -> list:
    return ["falsify", campaign, "--budget", budget, "--method", "random", "--out", out, "--workers", workers]


@pytest.mark.parametrize("hook, action, code", [
    ("drivesynth.verify.falsify.search_target", "SIGINT", 130),            # while searching
    ("drivesynth.verify.falsify.falsification_summary", "SIGTERM", 143),   # while the folder is written
])
def test_falsify_interrupted_leaves_the_folder(tmp_path, campaign, hook, action, code):
    out = tmp_path / "f"
    before = earlier(out, "falsification.json")
    p = driven(hook, action, *falsify_args(campaign, out))
    one_line(p, code, f"drivesynth: interrupted; nothing written, {out} is as it was")
    assert hashes(out) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["c.toml", "f"]


def test_falsify_disk_full_leaves_the_folder(tmp_path, campaign):
    out = tmp_path / "f"
    before = earlier(out, "falsification.json")
    p = driven("drivesynth.verify.falsify.atomic_write_text", "ENOSPC:/falsification.json",
               *falsify_args(campaign, out))
    line = one_line(p, 2, f"drivesynth: error: --out {out}: cannot write the results (No space left on device); "
                          f"nothing written, {out} is as it was; fix: ")
    assert "free space" in line
    assert hashes(out) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["c.toml", "f"]


def test_falsify_replaces_the_folder_whole_and_refuses_a_foreign_one(tmp_path, campaign):
    from drivesynth.cli import main

    out = tmp_path / "f"
    earlier(out, "falsification.json")
    assert main([str(a) for a in falsify_args(campaign, out)]) in (0, 1)
    names = {q.name for q in out.iterdir()}
    assert "falsification.json" in names and "other.txt" not in names       # the earlier folder is gone
    assert sorted(q.name for q in tmp_path.iterdir()) == ["c.toml", "f"]
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    p = subprocess.run([sys.executable, "-m", "drivesynth.cli", *map(str, falsify_args(campaign, mine))],
                       capture_output=True, text=True, timeout=300)
    one_line(p, 2, f"drivesynth: error: --out {mine}: not empty and holds no falsification.json")
    assert [q.name for q in mine.iterdir()] == ["notes.txt"]


def _children(pid: int) -> set[int]:
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def _wait_for_workers(proc: subprocess.Popen, n: int = 2, timeout_s: float = 180) -> None:
    """Wait until the process has ``n`` worker processes."""
    deadline = time.monotonic() + timeout_s
    while len(_children(proc.pid)) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the workers did not start"
        time.sleep(0.1)


def test_ctrl_c_while_several_targets_are_searched_at_once(tmp_path):
    """Ctrl-C while the search threads of the CI campaign's targets wait on the pool's workers: the process
    ends with 130 and the one line, within seconds, and leaves nothing running."""
    out = tmp_path / "f"
    ci = Path(__file__).resolve().parents[1] / "verification" / "campaigns" / "ci.toml"
    proc = subprocess.Popen([sys.executable, "-m", "drivesynth.cli", "falsify", str(ci), "--budget", "200", "--method",
                             "cma", "--out", str(out), "--workers", "2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for_workers(proc)
        time.sleep(1.5)                    # the threads are searching
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("drivesynth: interrupted; nothing written"), err
        assert not out.exists()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=30)


def test_falsify_ctrl_c_on_the_pool(tmp_path, campaign):
    """Ctrl-C (SIGINT to the process group) while worker processes run the searched cases."""
    out = tmp_path / "f"
    before = earlier(out, "falsification.json")
    proc = subprocess.Popen([sys.executable, "-m", "drivesynth.cli",
                             *map(str, falsify_args(campaign, out, budget=400, workers=2))],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for_workers(proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert err.strip().splitlines() == [f"drivesynth: interrupted; nothing written, {out} is as it was"], err
        assert hashes(out) == before
        assert sorted(q.name for q in tmp_path.iterdir()) == ["c.toml", "f"]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate(timeout=30)


# --------------------------------------------------------------------------
# compare
# --------------------------------------------------------------------------


@pytest.mark.parametrize("hook", ["drivesynth.verify.agreement.simulate",          # while running
                                  "drivesynth.report.comparison.plot_comparison"])  # while the folder is written
def test_compare_interrupted_leaves_the_folder(tmp_path, hook):
    out = tmp_path / "cmp"
    before = earlier(out, "comparison.json")
    p = driven(hook, "SIGINT", "compare", "--out", out, "--scenario", "tip_out_tip_in_2nd")
    one_line(p, 130, f"drivesynth: interrupted; nothing written, {out} is as it was")
    assert hashes(out) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["cmp"]


def test_compare_refuses_a_foreign_folder(tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    p = subprocess.run([sys.executable, "-m", "drivesynth.cli", "compare", "--out", str(mine)], capture_output=True,
                       text=True, timeout=300)
    one_line(p, 2, f"drivesynth: error: --out {mine}: not empty and holds no comparison.json")
    assert [q.name for q in mine.iterdir()] == ["notes.txt"]


# --------------------------------------------------------------------------
# design
# --------------------------------------------------------------------------


def earlier_design(tmp_path: Path) -> tuple[Path, Path, dict]:
    g, h = tmp_path / "g.json", tmp_path / "g.h"
    g.write_text('{"earlier": "gain file"}\n')
    h.write_text("/* the earlier header */\n")
    return g, h, hashes(tmp_path)


def test_design_interrupted_between_the_two_files_leaves_both(tmp_path):
    """SIGINT when the gain file is written and the header is not yet: neither is replaced."""
    g, h, before = earlier_design(tmp_path)
    p = driven("drivesynth.synth.registry.write_text_file", "SIGINT", "design", "lqr", "--out", g)
    one_line(p, 130, f"drivesynth: interrupted; nothing written, {g} and {h} are as they were")
    assert hashes(tmp_path) == before


def test_design_failed_header_leaves_both(tmp_path):
    """The disk is full when the header replaces the earlier one: the gain file gets its earlier bytes back."""
    g, h, before = earlier_design(tmp_path)
    p = driven("os.replace", "ENOSPC:/g.h", "design", "lqr", "--out", g)
    line = one_line(p, 2, f"drivesynth: error: --out {g} and --header {h}: cannot write (No space left on device)")
    assert f"nothing written, {g} and {h} are as they were; fix: " in line
    assert hashes(tmp_path) == before


def test_design_terminated_while_designing_leaves_both(tmp_path):
    g, h, before = earlier_design(tmp_path)
    p = driven("drivesynth.synth.registry.load_vehicle", "SIGTERM", "design", "lqr", "--out", g)
    one_line(p, 143, "drivesynth: interrupted; nothing written, the previous files are as they were")
    assert hashes(tmp_path) == before
