"""Names and paths of a campaign: plain names, and where the files a campaign names are found.

A campaign, its sweeps, controllers and scenarios carry plain names (they make up report folders and
case ids).  The files a campaign refers to (its vehicle, requirement files, scenario files, gain files)
are looked up as absolute paths, else relative to the campaign file's folder, else relative to the
repository; bare campaign and requirement names resolve to ``verification/campaigns/NAME.toml`` and
``specs/requirements/NAME.toml``.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

from drivesynth.spec.common import closest, listing, missing_named_file, repo_root

__all__ = [
    "CAMPAIGNS_REL",
    "PLAIN_NAME",
    "REQUIREMENTS_REL",
    "campaign_path",
    "find_file",
    "find_requirements",
    "not_found",
]

CAMPAIGNS_REL = Path("verification") / "campaigns"
REQUIREMENTS_REL = Path("specs") / "requirements"

#: A plain name: letters, digits, ``_`` and ``-`` (campaign, sweep, controller and scenario names).
PLAIN_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def find_file(name: str, base: Path, root: Path | None) -> Path | None:
    """``name`` as an absolute path, else relative to the campaign's folder, else to the repository.

    Parameters
    ----------
    name : str
        The file name or path as written in the campaign.
    base : Path
        The folder of the campaign file.
    root : Path or None
        The repository root (None: not found).

    Returns
    -------
    Path or None
        The first candidate that is an existing file, or None.
    """
    p = Path(name)
    cands = [p] if p.is_absolute() else [base / p] + ([root / p] if root is not None else [])
    return next((c for c in cands if c.is_file()), None)


def find_requirements(name: str, base: Path, root: Path | None) -> Path | None:
    """A requirements file: a path as for :func:`find_file`, else a bare name in ``specs/requirements/``.

    Parameters
    ----------
    name : str
        A path to a ``.toml`` file, or a bare name such as ``"default"``.
    base : Path
        The folder of the campaign file.
    root : Path or None
        The repository root (None: not found).

    Returns
    -------
    Path or None
        The requirements file, or None if there is none of that name.
    """
    p = find_file(name, base, root)
    if p is not None:
        return p
    if root is not None and "/" not in name and os.sep not in name:
        stem = name[:-5] if name.endswith(".toml") else name
        c = root / REQUIREMENTS_REL / f"{stem}.toml"
        if c.is_file():
            return c
    return None


def campaign_path(name: str | os.PathLike[str] | None = None) -> Path:
    """An existing file as is, or a bare name like ``"ci"`` resolved to ``verification/campaigns/ci.toml``.

    Parameters
    ----------
    name : str, path or None
        A campaign file path or a bare campaign name; None gives ``default.toml``.

    Returns
    -------
    Path
        The campaign file.

    Raises
    ------
    SpecError
        If there is no such file or campaign name (the message says where it looked and lists the known names).
    """
    if name is None:
        name = "default"
    p = Path(name)
    if p.is_file():
        return p
    root = repo_root()
    s = str(name)
    if root is not None and "/" not in s and os.sep not in s:
        stem = s[:-5] if s.endswith(".toml") else s
        c = root / CAMPAIGNS_REL / f"{stem}.toml"
        if c.is_file():
            return c
    raise missing_named_file(s, "campaign", root / CAMPAIGNS_REL if root is not None else None, CAMPAIGNS_REL)


def not_found(name: str, base: Path, root: Path | None, kind: str, rel: Path | None = None,
              suffix: str = ".toml") -> tuple[str, str]:
    """Where a file a campaign names was looked for, and the fix: what the folders hold.

    Parameters
    ----------
    name : str
        The file name, path or bare name as written in the campaign.
    base : Path
        The folder of the campaign file.
    root : Path or None
        The repository root.
    kind : str
        What the file is, e.g. ``"scenario"``, ``"requirements"``, ``"vehicle"``.
    rel : Path, optional
        The repository folder of bare names (``specs/scenarios``), if ``kind`` has them.
    suffix : str, optional
        The file type (``".toml"``, ``".json"``).

    Returns
    -------
    (str, str)
        ``"looked for A and B"`` and the fix, naming what the folders looked in hold (or that they are
        empty or missing), with the closest name if one is close.
    """
    p = Path(name)
    looked = [p] if p.is_absolute() else [base / p] + ([root / p] if root is not None else [])
    bare = "/" not in name and os.sep not in name
    folder = root / rel if (root is not None and rel is not None) else None
    if bare and folder is not None:
        looked.append(folder / (name if name.endswith(suffix) else f"{name}{suffix}"))
    where = "looked for " + " and ".join(str(c) for c in looked)
    if bare and folder is not None:
        fix = (f"{closest(name, folder, suffix, stems=True)}give a {kind} name ({listing(folder, suffix, stems=True)}) "
               f"or the path of a {kind} {suffix} file, relative to the campaign file or the repository")
    else:
        near = next((c.parent for c in looked if c.parent.is_dir()), looked[0].parent)   # a folder that exists
        fix = (f"{closest(p.name, near, suffix)}check the path ({listing(near, suffix)}; it is taken "
               "relative to the campaign file, then to the repository)")
        if folder is not None:
            fix += f", or give a {kind} name ({listing(folder, suffix, stems=True)})"
    return where, fix
