"""The project a command works in, and the defaults that ship inside the package.

A folder holding a ``drivesynth.toml`` marker is a drivesynth project; the project of a command is the
first such folder found walking up from the working directory (as git finds its repository).  Every
file a campaign, a design or a command names by a relative path or a bare name is looked up

1. in the project (``specs/vehicles``, ``specs/scenarios``, ``specs/requirements``, ``controllers/settings``,
   ``controllers/gains``, ``verification/campaigns``, ...), then
2. in the defaults shipped inside the package (``drivesynth/defaults``: the default car, the standard
   scenarios, the requirement sets, the design settings, the default designs and campaigns),

and everything a command writes by default (gain files, reports) goes under the project root, never into
the package.  Outside any project the working directory plays the project's part.

The marker is a small TOML file::

    [project]
    name = "my_car"             # a plain name, for the reader
    vehicle = "my_car"          # the project's car: a vehicle name (specs/vehicles/NAME.toml) or a path

The project's vehicle is what ``drivesynth info``, ``design``, ``simulate`` ... use without ``--vehicle``.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

from pydantic import Field

from drivesynth.spec.common import SpecModel, listing, read_toml, validate_model

__all__ = [
    "MARKER",
    "ProjectFile",
    "defaults_root",
    "find",
    "find_project",
    "folders",
    "listing_all",
    "portable",
    "project_file",
    "search_roots",
    "write_root",
]

#: The marker file of a project folder.
MARKER = "drivesynth.toml"


class ProjectSection(SpecModel):
    """``[project]`` of the marker file."""

    name: str = Field(default="project", pattern=r"^[A-Za-z0-9_-]+$")
    vehicle: str = "default"
    description: str = ""


class ProjectFile(SpecModel):
    """The marker file ``drivesynth.toml``."""

    project: ProjectSection = Field(default_factory=ProjectSection)


def defaults_root() -> Path:
    """The folder of the defaults shipped inside the package (``drivesynth/defaults``)."""
    return Path(str(importlib.resources.files("drivesynth") / "defaults"))


def find_project(start: str | os.PathLike[str] | None = None) -> Path | None:
    """The project root: the first folder at or above ``start`` (default: the working directory) with the marker.

    Parameters
    ----------
    start : str or path, optional
        Where to start walking up.

    Returns
    -------
    Path or None
        The folder holding ``drivesynth.toml``, or None outside any project.
    """
    here = Path(start if start is not None else Path.cwd()).absolute()
    for d in (here, *here.parents):
        if (d / MARKER).is_file():
            return d
    return None


def project_file(root: Path | None = None) -> ProjectFile:
    """The project's marker file, validated (defaults when outside a project).

    Parameters
    ----------
    root : Path, optional
        The project root (default: :func:`find_project`).

    Returns
    -------
    ProjectFile
        Its ``[project]`` table.

    Raises
    ------
    SpecError
        One line naming the marker file and the key of a problem.
    """
    root = find_project() if root is None else root
    if root is None:
        return ProjectFile()
    path = root / MARKER
    return validate_model(ProjectFile, read_toml(path), str(path))


def write_root() -> Path:
    """Where a command writes by default: the project root, else the working directory."""
    return find_project() or Path.cwd().absolute()


def search_roots() -> tuple[Path, ...]:
    """The folders relative names resolve in, in order: the project (or the working directory), the defaults."""
    roots = [write_root(), defaults_root()]
    out: list[Path] = []
    for r in roots:
        if all(r.resolve() != q.resolve() for q in out):
            out.append(r)
    return tuple(out)


def find(rel: str | os.PathLike[str], *, folder: bool = False) -> Path | None:
    """``rel`` under the first search root that has it (:func:`search_roots`).

    Parameters
    ----------
    rel : str or path
        A path relative to a project root, e.g. ``specs/vehicles/default.toml``.
    folder : bool, optional
        Look for a folder instead of a file.

    Returns
    -------
    Path or None
        The existing file (or folder), or None.
    """
    for r in search_roots():
        c = r / rel
        if (c.is_dir() if folder else c.is_file()):
            return c
    return None


def folders(rel: str | os.PathLike[str]) -> tuple[Path, ...]:
    """``rel`` under every search root, in lookup order (whether they exist or not)."""
    return tuple(r / rel for r in search_roots())


def listing_all(dirs, suffix: str = ".toml", *, stems: bool = False) -> str:
    """What the folders a name was looked up in hold, for a "not found" message.

    Parameters
    ----------
    dirs : sequence of Path
        The folders, in lookup order (:func:`folders`); one that is the same folder as an earlier one
        (a link) is named once, one that does not exist is named only if no other exists.
    suffix : str, optional
        The kind of file looked for.
    stems : bool, optional
        Name the files without their suffix.

    Returns
    -------
    str
        ``"folder P holds a, b; folder D holds c (shipped with drivesynth)"``.
    """
    shipped = defaults_root().resolve()
    seen: list[Path] = []
    parts = []
    real = [d for d in dirs if Path(d).is_dir()]
    for d in (real or list(dirs)[:1]):
        r = Path(d).resolve()
        if r in seen:
            continue
        seen.append(r)
        text = listing(d, suffix, stems=stems)
        parts.append(f"{text} (shipped with drivesynth)" if Path(d).absolute().is_relative_to(shipped) else text)
    return "; ".join(parts) if parts else "no folder to look in"


def portable(path: str | os.PathLike[str]) -> str:
    """A path as a report, a summary or a baseline names it: relative to the project, else to the defaults.

    Parameters
    ----------
    path : str or path
        A file path.

    Returns
    -------
    str
        ``specs/scenarios/tip_in_2nd.toml`` for a file of the project or of the shipped defaults (POSIX
        separators), the absolute path of any other file.
    """
    p = Path(path).absolute()
    for cand in (p.resolve(), p):
        for r in search_roots():
            for base in (r.resolve(), r.absolute()):
                try:
                    return cand.relative_to(base).as_posix()
                except ValueError:
                    pass
    # a shipped file reached through one of the defaults' links (an editable install links them to a checkout)
    shipped = defaults_root()
    for link in _default_links(shipped):
        try:
            return (link.relative_to(shipped) / p.resolve().relative_to(link.resolve())).as_posix()
        except ValueError:
            pass
    return str(p)


def _default_links(shipped: Path) -> list[Path]:
    """The folders of the shipped defaults that are links (to a checkout's folders, in an editable install)."""
    if not shipped.is_dir():
        return []
    out = []
    for d in (shipped, *(q for q in shipped.iterdir() if q.is_dir() and not q.is_symlink())):
        out += [q for q in d.iterdir() if q.is_symlink()]
    return out
