"""Atomic writing of files and folders: a temporary one beside the target, then a rename.

A reader (or an interrupted run) never sees a half-written file: either the previous content or the
new one.  The written file gets the usual permissions (0666 minus the umask), not mkstemp's 0600.
:func:`staged_folder` does the same for a whole folder of results: they are written into a fresh hidden
folder beside the target, which replaces the target only when the block completes; :func:`staged_files`
for a few files that belong together (in any folders): all of them are replaced, or none.

:func:`output_folder` and :func:`output_files` are the two as a command uses them: an interruption
(:class:`~drivesynth.base.interrupt.Interrupted`) gets the note of what became of the output (nothing
written and the previous files as they were, or the results complete), a folder that cannot be written
(no permission, no space) is one :class:`~drivesynth.base.errors.InputError` line.
:func:`check_output_folder` checks a command's output folder before any work.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import secrets
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.base.interrupt import Interrupted, held_signals

__all__ = ["NO_ROOM", "StagedFiles", "StagedFolder", "atomic_write", "atomic_write_text", "check_output_folder",
           "output_files", "output_folder", "staged_files", "staged_folder", "unchanged"]

#: The errors of a folder that cannot take the output (no permission, read-only, no space, over quota).
NO_ROOM = (errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT)


def _temp_beside(p: Path, suffix: str) -> Path:
    """A fresh hidden file ``.<name>.<random><suffix>`` beside ``p``, with the usual permissions."""
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=suffix)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    try:
        os.chmod(tmp, 0o666 & ~umask)
    except BaseException:
        os.unlink(tmp)
        raise
    return Path(tmp)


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
    tmp = _temp_beside(p, p.suffix if suffix is None else suffix)
    try:
        writer(str(tmp))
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


@dataclass
class StagedFiles:
    """The temporary files a :func:`staged_files` block writes, and whether they have replaced their targets."""

    paths: dict[Path, Path] = field(default_factory=dict)     # target -> its temporary file
    committed: bool = False

    def __getitem__(self, target: str | os.PathLike[str]) -> Path:
        """The temporary file (a path) to write in place of ``target``."""
        return self.paths[Path(target)]


def _replace_all(paths: dict[Path, Path]) -> None:
    """Rename every temporary file onto its target; on a failure the targets renamed so far are restored."""
    done: list[tuple[Path, Path | None]] = []
    backup = None
    try:
        for target, tmp in paths.items():
            backup = None
            if os.path.lexists(target):
                backup = target.with_name(f".{target.name}.{secrets.token_hex(4)}.old")
                try:
                    os.link(target, backup, follow_symlinks=False)
                except OSError:            # no hard links here: a copy
                    shutil.copy2(target, backup, follow_symlinks=False)
            os.replace(tmp, target)
            done.append((target, backup))
            backup = None
    except BaseException:
        if backup is not None:             # the failed one's target was not touched
            os.unlink(backup)
        for target, old in reversed(done):
            if old is not None:
                os.replace(old, target)
            else:
                os.unlink(target)
        raise
    for _, old in done:
        if old is not None:
            os.unlink(old)


@contextlib.contextmanager
def staged_files(targets: Sequence[str | os.PathLike[str]], *, make_parents: bool = True) -> Iterator[StagedFiles]:
    """Write a few files together: all replace their targets when the block completes, or none does.

    Each target gets a fresh hidden temporary file beside it (as :func:`atomic_write` makes them), which the
    block writes (``staged[target]``).  When the block completes, the temporary files are renamed onto their
    targets one after the other with the interrupting signals held back; should a rename fail, the targets
    renamed before it get their previous content back (kept as hard links until all are in place).  When the
    block raises (an error, :class:`KeyboardInterrupt`), the temporary files are removed and every target is
    left exactly as it was.

    Parameters
    ----------
    targets : sequence of path-like
        The files to create or replace (distinct).
    make_parents : bool
        Create missing parent folders first (otherwise a missing folder raises ``FileNotFoundError``).

    Yields
    ------
    StagedFiles
        ``staged[target]`` is the path to write for ``target``; ``.committed`` turns True once all are in place.

    Raises
    ------
    IsADirectoryError
        When a target is a folder (nothing is created).
    ValueError
        When a target is named twice.
    """
    ts = [Path(t) for t in targets]
    if len({os.path.abspath(t) for t in ts}) != len(ts):
        raise ValueError(f"staged_files: a target is named twice ({', '.join(map(str, ts))})")
    for t in ts:
        if t.is_dir():
            raise IsADirectoryError(f"{t}: is a folder")
    st = StagedFiles()
    try:
        for t in ts:
            if make_parents:
                t.parent.mkdir(parents=True, exist_ok=True)
            st.paths[t] = _temp_beside(t, t.suffix or ".tmp")
        yield st
        with held_signals():
            _replace_all(st.paths)
            st.committed = True
    finally:
        if not st.committed:
            with held_signals():
                for tmp in st.paths.values():
                    if os.path.lexists(tmp):
                        os.unlink(tmp)


def _names(paths: Sequence[str | os.PathLike[str]]) -> str:
    ps = [str(p) for p in paths]
    return ps[0] if len(ps) == 1 else ", ".join(ps[:-1]) + " and " + ps[-1]


def unchanged(*targets: str | os.PathLike[str]) -> str:
    """The note of a run that wrote nothing: ``nothing written, X is as it was`` (``X and Y are as they were``)."""
    return (f"nothing written, {_names(targets)} " + ("is as it was" if len(targets) == 1 else "are as they were"))


@contextlib.contextmanager
def output_folder(target: str | os.PathLike[str], opt: str = "--out") -> Iterator[StagedFolder]:
    """:func:`staged_folder` for a command's output folder ``target``, with what the command says when it fails.

    An interruption in the block gets the note ``nothing written, TARGET is as it was`` (or, when the signal
    came while the folder was being swapped in, ``results complete in TARGET``); a folder that cannot be
    written (:data:`NO_ROOM`, or the staged folder cannot be made at all) is one
    :class:`~drivesynth.base.errors.InputError` naming ``opt`` and ``target``.  Any other error passes through.

    Parameters
    ----------
    target : path-like
        The output folder (replaced as a whole).
    opt : str
        The option that named it, for the message.

    Yields
    ------
    StagedFolder
    """
    shown = Path(target)
    st = None
    try:
        with staged_folder(target) as st:
            yield st
    except Interrupted as e:
        e.note = f"results complete in {shown}" if st is not None and st.committed else unchanged(shown)
        raise
    except OSError as exc:
        if st is not None and (st.committed or exc.errno not in NO_ROOM):
            raise
        raise InputError(f"{opt} {shown}: cannot write the results ({exc.strerror or exc}); {unchanged(shown)}; "
                         "fix: choose a writable folder with free space") from None


@contextlib.contextmanager
def output_files(targets: Sequence[str | os.PathLike[str]], opts: Sequence[str] | None = None
                 ) -> Iterator[StagedFiles]:
    """:func:`staged_files` for a command's output files, with what the command says when it fails.

    As :func:`output_folder`: an interruption gets the note ``nothing written, A and B are as they were`` (or
    ``A and B written`` when the signal came while they were being renamed), a file that cannot be written
    (:data:`NO_ROOM`, or its temporary file cannot be made) is one :class:`~drivesynth.base.errors.InputError`
    line naming the files (``opts``: the option that named each, for the message).

    Parameters
    ----------
    targets : sequence of path-like
    opts : sequence of str, optional
        One option name per target (e.g. ``--out``, ``--header``).

    Yields
    ------
    StagedFiles
    """
    ts = [Path(t) for t in targets]
    named = [f"{o} {t}" for o, t in zip(opts, ts)] if opts is not None else [str(t) for t in ts]
    st = None
    try:
        with staged_files(ts) as st:
            yield st
    except Interrupted as e:
        e.note = f"{_names(ts)} written" if st is not None and st.committed else unchanged(*ts)
        raise
    except OSError as exc:
        if st is not None and (st.committed or exc.errno not in NO_ROOM):
            raise
        raise InputError(f"{_names(named)}: cannot write ({exc.strerror or exc}); {unchanged(*ts)}; "
                         "fix: choose a writable folder with free space") from None


def check_output_folder(out: str | os.PathLike[str], marker: str, owner: str, what: str,
                        opt: str = "--out") -> Path:
    """Check a command's output folder before any work: creatable, and the command's own (nothing is created).

    The folder is replaced as a whole when the command completes (:func:`output_folder`), so a folder that
    holds files but not the command's ``marker`` file is someone else's and refused.

    Parameters
    ----------
    out : path-like
        The folder.
    marker : str
        The file every folder of this command holds (e.g. ``summary.json``).
    owner : str
        What the folder is, for the message (e.g. ``verification``).
    what : str
        What the command writes there, for the message (e.g. ``indices.csv and summary.json``).
    opt : str
        The option that named it.

    Returns
    -------
    Path

    Raises
    ------
    drivesynth.base.errors.InputError
        When ``out`` is a file, a folder that is not empty and has no ``marker``, or cannot be created.
    """
    p = Path(out)
    if p.exists() and not p.is_dir():
        raise InputError(f"{opt} {p}: exists and is not a folder; fix: give a folder for {what}")
    if p.is_dir() and not (p / marker).is_file() and any(p.iterdir()):
        raise InputError(f"{opt} {p}: not empty and holds no {marker}, so not a {owner}'s folder (it would be "
                         f"replaced as a whole); fix: give a new or empty folder, or an earlier {opt}")
    anc = p.parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK | os.X_OK):
        raise InputError(f"{opt} {p}: cannot create the folder ({anc} is not a writable folder); fix: choose a "
                         "writable folder")
    return p
