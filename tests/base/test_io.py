"""Atomic writers: a file and a whole folder replaced only when complete."""

from __future__ import annotations

import hashlib
import os

import pytest

from drivesynth.base import io as base_io
from drivesynth.base.io import atomic_write_text, staged_folder


def hashes(d):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir())}


def test_atomic_write_text(tmp_path):
    p = atomic_write_text(tmp_path / "a.txt", "one\n")
    atomic_write_text(p, "two\n")
    assert p.read_text() == "two\n"
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]


def test_staged_folder_creates(tmp_path):
    target = tmp_path / "sub" / "out"
    with staged_folder(target) as st:
        assert st.path.parent == target.parent and st.path.name.startswith(".out.")
        (st.path / "x.txt").write_text("x")
        assert not target.exists()
    assert st.committed
    assert (target / "x.txt").read_text() == "x"
    assert sorted(q.name for q in target.parent.iterdir()) == ["out"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o777 & ~umask


@pytest.mark.parametrize("exchange", [True, False])
def test_staged_folder_replaces_whole(tmp_path, monkeypatch, exchange):
    if not exchange:
        monkeypatch.setattr(base_io, "_exchange", lambda a, b: False)      # the two-rename fallback
    target = tmp_path / "out"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with staged_folder(target) as st:
        (st.path / "new.txt").write_text("new")
    assert sorted(q.name for q in target.iterdir()) == ["new.txt"]
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out"]


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_staged_folder_failure_leaves_target(tmp_path, exc):
    target = tmp_path / "out"
    target.mkdir()
    (target / "a.csv").write_text("1,2\n")
    (target / "b.json").write_text("{}\n")
    before = hashes(target)
    with pytest.raises(exc), staged_folder(target) as st:
        (st.path / "a.csv").write_text("3,4\n")
        raise exc("stop")
    assert not st.committed
    assert hashes(target) == before
    assert sorted(q.name for q in tmp_path.iterdir()) == ["out"]


def test_staged_folder_failure_without_target(tmp_path):
    with pytest.raises(RuntimeError), staged_folder(tmp_path / "new"):
        raise RuntimeError("stop")
    assert list(tmp_path.iterdir()) == []


def test_staged_folder_refuses_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("keep")
    with pytest.raises(NotADirectoryError), staged_folder(f):
        pass
    assert f.read_text() == "keep" and sorted(q.name for q in tmp_path.iterdir()) == ["f"]


def test_staged_folder_relative(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with staged_folder("rel") as st:
        assert not st.path.is_absolute() and str(st.path).startswith(".rel.")
    assert (tmp_path / "rel").is_dir()
