"""Settings shared by more than one design kind: where a kind's settings file lives, how it is read and
validated, and the tables the kinds have in common."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, TypeVar

from pydantic import Field

from drivesynth.base.errors import InputError
from drivesynth.sim.controllers import tip_out_reserve_shaping
from drivesynth.spec.common import Num, Pos, SpecModel, read_toml, validate_model
from drivesynth.spec.names import find_named, missing_named_file
from drivesynth.spec.project import find, search_roots, write_root

__all__ = ["SETTINGS_DIR", "TipOutReserveSettings", "as_settings", "default_settings_path", "load_settings_file",
           "settings_file", "settings_source"]

#: The folder of design settings, relative to a project (and to the defaults shipped with drivesynth).
SETTINGS_DIR = Path("controllers") / "settings"

SettingsT = TypeVar("SettingsT", bound=SpecModel)


class TipOutReserveSettings(SpecModel):
    """The tip-out torque reserve of a ``[limits]`` table (LQR and MPC settings alike; see
    :func:`drivesynth.sim.controllers.tip_out_reserve`)."""

    tip_out_reserve: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the torque reserve above the floor after a tip-out, in N m at the wheel")
    tip_out_reserve_time: Pos = Field(default=0.3, description="the fade-out time constant of the reserve in s")

    def reserve_shaping(self, floor: float, ratios: dict, n_gears: int | None = None) -> dict | None:
        """The controller's ``demand_shaping`` for this reserve.

        Parameters
        ----------
        floor : float
            The engine-torque floor the reserve sits above [N m].
        ratios : dict
            Gear -> overall ratio tau_g tau_diff [-] of the gears that get the reserve.
        n_gears : int, optional
            The vehicle's number of forward gears (default: the highest gear of ``ratios``).

        Returns
        -------
        dict or None
            ``floor`` [N m], ``tau`` [s] and ``reserve_by_gear`` [N m at the engine, gear slots -1, 0, 1..N],
            as :func:`drivesynth.sim.controllers.tip_out_reserve_shaping`; None when the reserve is 0 (off).
        """
        return tip_out_reserve_shaping(floor, self.tip_out_reserve, self.tip_out_reserve_time, ratios, n_gears)


def default_settings_path(rel: Path) -> Path:
    """The default settings file of a kind.

    Parameters
    ----------
    rel : Path
        Its path relative to a project, e.g. ``controllers/settings/lqr.toml``.

    Returns
    -------
    Path
        ``rel`` in the project, else in the defaults shipped with drivesynth (:mod:`drivesynth.spec.project`);
        ``rel`` under the project when neither has it (reading it then names the folders).
    """
    return find(rel) or write_root() / rel


def settings_file(path: str | os.PathLike[str] | None, default_rel: Path) -> Path:
    """The settings file a design reads.

    Parameters
    ----------
    path : str, path or None
        A settings file, a bare settings name (``"shift_3_4"``: ``controllers/settings/shift_3_4.toml`` of the
        project, else of the defaults), or None for the kind's default file ``default_rel``.
    default_rel : Path
        The kind's default settings file relative to a project.

    Returns
    -------
    Path
        The file.

    Raises
    ------
    SpecError
        For a bare name that names no settings file (listing the names there).
    """
    if path is None:
        return default_settings_path(default_rel)
    p = Path(path)
    if p.is_file() or "/" in str(path) or os.sep in str(path):
        return p
    hit = find_named(str(path), SETTINGS_DIR, search_roots())
    if hit is None:
        raise missing_named_file(str(path), "settings", SETTINGS_DIR)
    return hit


def load_settings_file(model: type[SettingsT], path: str | os.PathLike[str] | None, default_rel: Path) -> SettingsT:
    """Read and validate a design-settings TOML file.

    Parameters
    ----------
    model : type
        The settings model (a :class:`~drivesynth.spec.common.SpecModel`) of the kind.
    path : str, os.PathLike or None
        The settings file; None for the kind's default (``default_rel`` of the project, else the one shipped
        with drivesynth).
    default_rel : Path
        The default file relative to a project.

    Returns
    -------
    SpecModel
        The validated settings; a one-line :class:`~drivesynth.base.errors.SpecError` naming the file and
        the key otherwise.
    """
    p = settings_file(path, default_rel)
    return validate_model(model, read_toml(p), str(p))


def as_settings(model: type[SettingsT], settings: Any, default_rel: Path, source: str = "settings") -> SettingsT:
    """Design settings from whatever a ``design()`` caller gives.

    Parameters
    ----------
    model : type
        The settings model of the kind.
    settings : model instance, dict, str, os.PathLike or None
        Validated settings (returned as they are), their content as a dict (validated, errors labelled
        ``source``), a settings file, or None for the kind's default file.
    default_rel : Path
        The default settings file relative to a project (of the project, else the one shipped with drivesynth).
    source : str
        The label of a dict's validation errors.

    Returns
    -------
    SpecModel
        The validated settings; SpecError on invalid content, InputError on an unusable type.
    """
    if settings is None:
        return load_settings_file(model, None, default_rel)
    if isinstance(settings, model):
        return settings
    if isinstance(settings, dict):
        return validate_model(model, settings, source)
    if isinstance(settings, (str, os.PathLike)):
        return load_settings_file(model, settings, default_rel)
    raise InputError(f"settings: cannot use a {type(settings).__name__}; fix: give a settings file path, "
                     "a dict or the result of load_settings()")


def settings_source(settings: Any, default_rel: Path, source: str = "settings") -> str:
    """The label the messages about ``settings`` (as :func:`as_settings` takes them) name: the settings file,
    the kind's default file for None, else ``source``."""
    if settings is None:
        return str(default_settings_path(default_rel))
    if isinstance(settings, (str, os.PathLike)):
        return str(settings_file(settings, default_rel))
    return source
