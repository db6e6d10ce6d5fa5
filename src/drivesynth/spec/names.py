"""Names and paths of a campaign: plain names, and where the files a campaign names are found.

A campaign, its sweeps, controllers and scenarios carry plain names (they make up report folders and
case ids).  The files a campaign refers to (its vehicle, requirement files, scenario files, gain files)
are looked up as absolute paths, else relative to the campaign file's folder, else relative to each
search root (the project, then the defaults shipped with drivesynth: :mod:`drivesynth.spec.project`);
bare names resolve to ``verification/campaigns/NAME.toml``, ``specs/scenarios/NAME.toml``,
``specs/requirements/NAME.toml`` and ``specs/vehicles/NAME.toml`` under the same roots.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

from drivesynth.base.errors import SpecError
from drivesynth.spec.common import closest, listing
from drivesynth.spec.messages import spec_error
from drivesynth.spec.project import listing_all, search_roots

__all__ = [
    "CAMPAIGNS_REL",
    "PLAIN_NAME",
    "REQUIREMENTS_REL",
    "SCENARIOS_REL",
    "VEHICLES_REL",
    "campaign_path",
    "find_file",
    "find_named",
    "find_requirements",
    "is_bare",
    "missing_named_file",
    "not_found",
]

CAMPAIGNS_REL = Path("verification") / "campaigns"
REQUIREMENTS_REL = Path("specs") / "requirements"
SCENARIOS_REL = Path("specs") / "scenarios"
VEHICLES_REL = Path("specs") / "vehicles"

#: A plain name: letters, digits, ``_`` and ``-`` (campaign, sweep, controller and scenario names).
PLAIN_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


def is_bare(name: str) -> bool:
    """True for a name without a folder part (``"tip_in_2nd"``, ``"ci.toml"``)."""
    return "/" not in name and os.sep not in name


def find_file(name: str, base: Path, roots: Sequence[Path]) -> Path | None:
    """``name`` as an absolute path, else relative to the campaign's folder, else to each search root.

    Parameters
    ----------
    name : str
        The file name or path as written in the campaign.
    base : Path
        The folder of the campaign file.
    roots : sequence of Path
        The search roots (:func:`drivesynth.spec.project.search_roots`), in order.

    Returns
    -------
    Path or None
        The first candidate that is an existing file, or None.
    """
    p = Path(name)
    cands = [p] if p.is_absolute() else [base / p, *(r / p for r in roots)]
    return next((c for c in cands if c.is_file()), None)


def find_named(name: str, rel: Path, roots: Sequence[Path], suffix: str = ".toml") -> Path | None:
    """A bare name (``"tip_in_2nd"``) as ``REL/NAME.toml`` under the first search root that has it.

    Parameters
    ----------
    name : str
        The name, with or without its suffix; a name with a folder part is not a bare name (None).
    rel : Path
        The folder of such names relative to a root (``specs/scenarios``).
    roots : sequence of Path
        The search roots, in order.
    suffix : str, optional
        The file type.

    Returns
    -------
    Path or None
        The file, or None.
    """
    if not is_bare(name):
        return None
    stem = name[: -len(suffix)] if name.endswith(suffix) else name
    return next((c for c in (r / rel / f"{stem}{suffix}" for r in roots) if c.is_file()), None)


def find_requirements(name: str, base: Path, roots: Sequence[Path]) -> Path | None:
    """A requirements file: a path as for :func:`find_file`, else a bare name in ``specs/requirements/``.

    Parameters
    ----------
    name : str
        A path to a ``.toml`` file, or a bare name such as ``"default"``.
    base : Path
        The folder of the campaign file.
    roots : sequence of Path
        The search roots, in order.

    Returns
    -------
    Path or None
        The requirements file, or None if there is none of that name.
    """
    return find_file(name, base, roots) or find_named(name, REQUIREMENTS_REL, roots)


def missing_named_file(name: str, kind: str, rel: Path, roots: Sequence[Path] | None = None) -> SpecError:
    """The error for a path or bare name that names no file: where it was looked for, what is there, the fix.

    Parameters
    ----------
    name : str
        The path or bare name as given (e.g. ``"tip_in_2n"``, ``"runs/x.toml"``, a folder).
    kind : str
        What it should name, e.g. ``"scenario"``, ``"campaign"``.
    rel : Path
        The folder of such names relative to a search root (``specs/scenarios``).
    roots : sequence of Path, optional
        The search roots (default: :func:`~drivesynth.spec.project.search_roots`).

    Returns
    -------
    SpecError
        To be raised: ``<name>: (file): no such <kind> file or <kind> name (got looked for ...); fix: ...``,
        naming the folders of the names and what they hold.
    """
    roots = search_roots() if roots is None else roots
    p = Path(name)
    stem = name[:-5] if name.endswith(".toml") else name
    dirs = [r / rel for r in roots]
    looked = [str(p.absolute())]
    if is_bare(name):
        looked += [str(d / f"{stem}.toml") for d in dirs]
    names = listing_all(dirs, stems=True)
    if p.is_dir():
        what = f"is a folder, not a {kind} file"
        fix = f"give one of its .toml files ({listing(p)}) or a {kind} name ({names})"
    elif is_bare(name):
        what = f"no such {kind} file or {kind} name"
        hint = next((h for h in (closest(stem, d, stems=True) for d in dirs) if h), "")
        fix = f"{hint}give a {kind} name ({names}) or the path of a {kind} .toml file"
    else:
        what = f"no such {kind} file or {kind} name"
        fix = f"{closest(p.name, p.parent)}check the path ({listing(p.parent)}), or give a {kind} name ({names})"
    return spec_error(name, "(file)", f"{what}; looked for {' and '.join(looked)}", name, fix)


def campaign_path(name: str | os.PathLike[str] | None = None) -> Path:
    """An existing file as is, or a bare name like ``"ci"`` resolved to ``verification/campaigns/ci.toml``.

    The name is looked up in the project first, then in the campaigns shipped with drivesynth.

    Parameters
    ----------
    name : str, path or None
        A campaign file path or a bare campaign name; None gives ``default``.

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
    s = str(name)
    hit = find_named(s, CAMPAIGNS_REL, search_roots())
    if hit is not None:
        return hit
    raise missing_named_file(s, "campaign", CAMPAIGNS_REL)


def not_found(name: str, base: Path, roots: Sequence[Path], kind: str, rel: Path | None = None,
              suffix: str = ".toml") -> tuple[str, str]:
    """Where a file a campaign names was looked for, and the fix: what the folders hold.

    Parameters
    ----------
    name : str
        The file name, path or bare name as written in the campaign.
    base : Path
        The folder of the campaign file.
    roots : sequence of Path
        The search roots, in order.
    kind : str
        What the file is, e.g. ``"scenario"``, ``"requirements"``, ``"vehicle"``.
    rel : Path, optional
        The folder of bare names relative to a root (``specs/scenarios``), if ``kind`` has them.
    suffix : str, optional
        The file type (``".toml"``, ``".json"``).

    Returns
    -------
    (str, str)
        ``"looked for A and B"`` and the fix, naming what the folders looked in hold (or that they are
        empty or missing), with the closest name if one is close.
    """
    p = Path(name)
    looked = [p] if p.is_absolute() else [base / p, *(r / p for r in roots)]
    bare = is_bare(name)
    dirs = [r / rel for r in roots] if rel is not None else []
    if bare and dirs:
        looked += [d / (name if name.endswith(suffix) else f"{name}{suffix}") for d in dirs]
    where = "looked for " + " and ".join(str(c) for c in looked)
    if bare and dirs:
        hint = next((h for h in (closest(name, d, suffix, stems=True) for d in dirs) if h), "")
        fix = (f"{hint}give a {kind} name ({listing_all(dirs, suffix, stems=True)}) "
               f"or the path of a {kind} {suffix} file, relative to the campaign file or the project")
    else:
        near = next((c.parent for c in looked if c.parent.is_dir()), looked[0].parent)   # a folder that exists
        fix = (f"{closest(p.name, near, suffix)}check the path ({listing(near, suffix)}; it is taken "
               "relative to the campaign file, then to the project, then to the defaults shipped with drivesynth)")
        if dirs:
            fix += f", or give a {kind} name ({listing_all(dirs, suffix, stems=True)})"
    return where, fix
