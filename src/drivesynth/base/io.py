"""Atomic writing of files and folders: a temporary one beside the target, then a rename.

A reader (or an interrupted run) never sees a half-written file: either the previous content or the
new one.  The written file gets the usual permissions (0666 minus the umask), not mkstemp's 0600.
:func:`staged_folder` does the same for a whole folder of results: they are written into a fresh hidden
folder beside the target, which replaces the target only when the block completes.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from drivesynth.base.interrupt import held_signals

__all__ = ["StagedFolder", "atomic_write", "atomic_write_text", "staged_folder"]


def atomic_write(path: str | os.PathLike[str], writer: Callable[[str], object], *, suffix: str | None = None,
                 make_parents: bool = False) -> Path:
    """Write ``path`` by calling ``writer(tmp)`` on a temporary file beside it, then renaming it.

    Parameters
    ----------
    path : path-like
        The file to (re)place.
    writer : callable
        ``writer(tmp_path)`` writes the whole content to ``tmp_path`` (a str).
    suffix : str, optional
        The temporary file's suffix (default: ``path``'s own), for writers that pick the format by it.
    make_parents : bool
        Create missing parent folders first (otherwise a missing folder raises ``FileNotFoundError``).

    Returns
    -------
    Path
        ``path``.
    """
    p = Path(path)
    if make_parents:
        p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=p.suffix if suffix is None else suffix)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
        writer(tmp)
        os.replace(tmp, p)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return p


def atomic_write_text(path: str | os.PathLike[str], text: str, *, make_parents: bool = False) -> Path:
    """Write ``text`` (UTF-8, newlines as given) to ``path`` atomically; see :func:`atomic_write`."""
    def write(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(text)

    return atomic_write(path, write, suffix=".tmp", make_parents=make_parents)


@dataclass
class StagedFolder:
    """The folder a :func:`staged_folder` block writes into, and whether it has replaced its target."""

    path: Path
    target: Path
    committed: bool = False


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths in one step (Linux ``renameat2(RENAME_EXCHANGE)``); False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        f = libc.renameat2
    except (OSError, AttributeError):
        return False
    f.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return f(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0


def _swap_in(new: Path, target: Path) -> None:
    """Put folder ``new`` at ``target``; the previous ``target`` folder (if any) is removed."""
    if not os.path.lexists(target):
        os.rename(new, target)
        return
    if not target.is_dir() or target.is_symlink():
        raise NotADirectoryError(f"{target}: exists and is not a folder")
    if _exchange(new, target):
        shutil.rmtree(new, ignore_errors=True)        # now the previous content
        return
    old = new.with_name(new.name + ".old")            # unique: the staged folder's name is
    os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def staged_folder(target: str | os.PathLike[str], *, make_parents: bool = True) -> Iterator[StagedFolder]:
    """Write a folder atomically: the block fills a fresh hidden folder beside ``target``, which then replaces it.

    The staged folder is ``<parent>/.<name>.<random>.partial`` (same file system, so the swap is a rename;
    on Linux one ``renameat2(RENAME_EXCHANGE)``, elsewhere two renames), created with the usual
    permissions (0777 minus the umask).  When the block completes, the staged folder takes ``target``'s
    place and the previous ``target`` folder, with everything in it, is removed.  When the block raises
    (an error, :class:`KeyboardInterrupt`), the staged folder is removed and ``target`` is left exactly as
    it was.  Interrupting signals are held back during the swap and the cleanup.

    Parameters
    ----------
    target : path-like
        The folder to create or replace as a whole.  A ``target`` that is a symbolic link is followed: the
        folder it points to is replaced.
    make_parents : bool
        Create missing parent folders first (otherwise a missing parent raises ``FileNotFoundError``).

    Yields
    ------
    StagedFolder
        ``.path`` is the folder to write into (named with ``target``'s parent as given, so relative stays
        relative); ``.committed`` turns True once it has replaced ``target``.

    Raises
    ------
    NotADirectoryError
        When ``target`` exists and is not a folder (nothing is created).
    """
    t = Path(target)
    if t.is_symlink():
        t = Path(os.path.realpath(t))
    if os.path.lexists(t) and not t.is_dir():
        raise NotADirectoryError(f"{t}: exists and is not a folder")
    if make_parents:
        t.parent.mkdir(parents=True, exist_ok=True)
    st = StagedFolder(t.parent / Path(tempfile.mkdtemp(dir=t.parent, prefix=f".{t.name}.", suffix=".partial")).name,
                      Path(target))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(st.path, 0o777 & ~umask)
        yield st
        with held_signals():
            _swap_in(st.path, t)
            st.committed = True
    finally:
        if not st.committed:
            with held_signals():
                shutil.rmtree(st.path, ignore_errors=True)
