"""Atomic file writing: a temporary file in the target's folder, then ``os.replace``.

A reader (or an interrupted run) never sees a half-written file: either the previous content or the
new one.  The written file gets the usual permissions (0666 minus the umask), not mkstemp's 0600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["atomic_write", "atomic_write_text"]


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
