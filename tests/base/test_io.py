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


def test_staged_files_replace_together(tmp_path):
    a, b = tmp_path / "g.json", tmp_path / "sub" / "g.h"
    a.write_text("old a")
    with base_io.staged_files([a, b]) as st:
        st[a].write_text("new a")
        st[b].write_text("new b")
        assert a.read_text() == "old a" and not b.exists()
    assert st.committed and a.read_text() == "new a" and b.read_text() == "new b"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["g.json", "sub"]
    assert [q.name for q in b.parent.iterdir()] == ["g.h"]
    umask = os.umask(0)
    os.umask(umask)
    assert b.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_staged_files_failure_leaves_every_target(tmp_path, exc):
    a, b = tmp_path / "g.json", tmp_path / "g.h"
    a.write_text("old a")
    b.write_text("old b")
    with pytest.raises(exc), base_io.staged_files([a, b]) as st:
        st[a].write_text("new a")
        raise exc("stop")
    assert not st.committed and a.read_text() == "old a" and b.read_text() == "old b"
    assert sorted(q.name for q in tmp_path.iterdir()) == ["g.h", "g.json"]


def test_staged_files_a_failed_rename_restores_the_earlier_ones(tmp_path, monkeypatch):
    """The second rename fails (the disk is full): the first target gets its previous bytes back."""
    import errno

    a, b, c = tmp_path / "g.json", tmp_path / "g.h", tmp_path / "new.toml"
    a.write_text("old a")
    b.write_text("old b")
    real = os.replace

    def replace(src, dst):
        if str(dst) == str(b):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(base_io.os, "replace", replace)
    with pytest.raises(OSError), base_io.staged_files([c, a, b]) as st:
        for p in (a, b, c):
            st[p].write_text("new")
    assert a.read_text() == "old a" and b.read_text() == "old b" and not c.exists()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["g.h", "g.json"]


def test_staged_files_refuses_a_folder_and_a_repeated_target(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(IsADirectoryError), base_io.staged_files([tmp_path / "d"]):
        pass
    with pytest.raises(ValueError), base_io.staged_files([tmp_path / "x", tmp_path / "." / "x"]):
        pass
    assert [q.name for q in tmp_path.iterdir()] == ["d"]


def test_output_folder_notes_and_errors(tmp_path):
    from drivesynth.base.errors import InputError
    from drivesynth.base.interrupt import Interrupted

    target = tmp_path / "out"
    with pytest.raises(Interrupted) as ei, base_io.output_folder(target):
        raise Interrupted(2)
    assert ei.value.note == f"nothing written, {target} is as it was" and not target.exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(InputError, match=r"^--out .*: cannot write the results .*nothing written"), \
            base_io.output_folder(blocker / "out"):
        pass
    a, b = tmp_path / "a.json", tmp_path / "a.h"
    with pytest.raises(Interrupted) as ei, base_io.output_files([a, b]):
        raise Interrupted(15)
    assert ei.value.note == f"nothing written, {a} and {b} are as they were"
    with pytest.raises(InputError, match=r"^--out .* and --header .*: cannot write"), \
            base_io.output_files([a, blocker / "a.h"], ["--out", "--header"]):
        pass
    assert sorted(q.name for q in tmp_path.iterdir()) == ["file"]


def test_check_output_folder(tmp_path):
    from drivesynth.base.errors import InputError

    new = tmp_path / "new" / "out"
    assert base_io.check_output_folder(new, "m.json", "thing", "m.json") == new
    assert not (tmp_path / "new").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    with pytest.raises(InputError, match="not empty and holds no m.json, so not a thing's folder"):
        base_io.check_output_folder(mine, "m.json", "thing", "m.json")
    (mine / "m.json").write_text("{}")
    assert base_io.check_output_folder(mine, "m.json", "thing", "m.json") == mine
    with pytest.raises(InputError, match="exists and is not a folder; fix: give a folder for m.json"):
        base_io.check_output_folder(mine / "notes.txt", "m.json", "thing", "m.json")
