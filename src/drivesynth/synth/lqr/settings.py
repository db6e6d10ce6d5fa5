"""The LQR design settings, controllers/settings/lqr.toml: validation and loading."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import AfterValidator, Field, model_validator

from drivesynth.spec.common import Num, Pos, SpecModel, Str, problem
from drivesynth.spec.gears import check_gears, check_per_gear, per_gear_value
from drivesynth.synth.common.settings import TipOutReserveSettings, as_settings, load_settings_file
from drivesynth.synth.common.settings import default_settings_path as kind_settings_path
from drivesynth.synth.lqr.layout import SETTINGS_REL

__all__ = ["BRYSON_KEYS", "DesignSection", "KalmanSection", "LimitsSection", "LqrSection", "LqrSettings", "PerGear",
           "coerce_settings", "default_settings_path", "load_settings", "load_settings_lqr"]

#: a forward gear (1..N: :meth:`LqrSettings.check_vehicle` checks it against the vehicle designed for)
GearNum = Annotated[int, Field(ge=1, strict=True)]


class DesignSection(SpecModel):
    """[design]"""

    name: Str = Field(description="the design name written to the gain file")
    dt: Annotated[Pos, Field(le=1.0)] = Field(description="the controller sample time in s")
    gears: Annotated[tuple[GearNum, ...], Field(min_length=1)] = Field(
        description="the forward gears (1..N of the vehicle) to design an LQR for")
    b_method: Literal["lsq", "decay"] = Field(description="the identification method of H_m's b_i")

    @model_validator(mode="after")
    def _unique(self):
        if len(set(self.gears)) != len(self.gears):
            raise problem("lists a gear twice", "list each gear of {desc} once", got=self.gears, key="gears")
        return self


def _positive(v) -> bool:
    """A finite number > 0 (not a boolean)."""
    return not isinstance(v, bool) and isinstance(v, (int, float)) and bool(np.isfinite(v)) and v > 0


def _per_gear(v):
    """A Bryson maximum: one positive number for every gear, or a list of them, one per forward gear (its
    length is checked against the vehicle designed for, :meth:`LqrSettings.check_vehicle`)."""
    if _positive(v):
        return float(v)
    if isinstance(v, (list, tuple)) and len(v) >= 1:
        for i, x in enumerate(v):
            if not _positive(x):
                raise problem("must be a positive number", "give {desc} as positive numbers", got=x, key=i)
        return tuple(float(x) for x in v)
    raise problem("must be a positive number or a list of them, one per forward gear",
                  "give {desc} as one positive number, or one per forward gear of the vehicle", got=v)


#: a Bryson maximum: one value for every gear, or one per forward gear 1..N of the vehicle
PerGear = Annotated[Any, AfterValidator(_per_gear)]

#: the Bryson maxima of [lqr], each one value or one per forward gear 1..N
BRYSON_KEYS = ("twist_rate_max", "error_max", "integral_max", "torque_max")


class LqrSection(SpecModel):
    """[lqr]: Bryson maxima (weight = 1 / max^2), each one value for every gear or one per forward gear 1..N."""

    twist_rate_max: PerGear = Field(
        description="the acceptable twist rate omega_e/r - omega_v in rad/s (one value, or one per forward gear)")
    error_max: PerGear = Field(
        description="the acceptable wheel-torque tracking error in N m (one value, or one per forward gear)")
    integral_max: PerGear = Field(
        description="the acceptable integral of the tracking error in N m s (one value, or one per forward gear)")
    torque_max: PerGear = Field(
        description="the acceptable engine-torque correction in N m (one value, or one per forward gear)")
    anti_windup: Annotated[Num, Field(ge=0.0, le=1.0)] = Field(
        description="the anti-windup conditioning gain of the integrator (0 to 1)")

    def maxima(self, gear: int) -> dict[str, float]:
        """The Bryson maxima of one gear.

        Parameters
        ----------
        gear : int
            The forward gear 1..N.

        Returns
        -------
        dict
            ``twist_rate_max`` [rad/s], ``error_max`` [N m], ``integral_max`` [N m s], ``torque_max`` [N m].
        """
        return {key: per_gear_value(getattr(self, key), gear) for key in BRYSON_KEYS}


class KalmanSection(SpecModel):
    """[kalman]: noise levels of the steady-state Kalman filter."""

    sigma_omega_e: Pos = Field(description="the engine speed measurement noise (standard deviation) in rad/s")
    sigma_omega_v: Pos = Field(description="the vehicle speed measurement noise (standard deviation) in rad/s")
    sigma_engine_torque: Pos = Field(description="the engine torque process noise (standard deviation) in N m")
    sigma_load_torque: Pos = Field(description="the road-load random-walk intensity in N m/sqrt(s)")


def _limit(names: tuple[str, ...]):
    """A torque limit: one of ``names`` or a finite number (N m)."""
    choices = " or ".join(f'"{n}"' for n in names)

    def check(v):
        if isinstance(v, str):
            if v in names:
                return v
            raise problem(f"unknown limit rule \"{v}\"", f"use {choices} or a number in N m", got=v)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise problem(f"must be {choices} or a finite number", f"give {{desc}} as {choices} or a number in N m",
                          got=v)
        return float(v)

    return Annotated[Any, AfterValidator(check)]


class LimitsSection(TipOutReserveSettings):
    """[limits]: the engine-torque command limits and the tip-out reserve."""

    u_min: _limit(("closed_throttle",)) = Field(description="the lower engine-torque limit")
    u_max: _limit(("full_load_curve", "full_load_min", "full_load_max")) = Field(
        description="the upper engine-torque limit")


class LqrSettings(SpecModel):
    """The whole controllers/settings/lqr.toml."""

    design: DesignSection = Field(description="the [design] table")
    lqr: LqrSection = Field(description="the [lqr] table")
    kalman: KalmanSection = Field(description="the [kalman] table")
    limits: LimitsSection = Field(description="the [limits] table")

    def check_vehicle(self, vehicle, source: str) -> None:
        """The settings against the vehicle designed for: every design gear one of its forward gears, every
        per-gear list of [lqr] one entry per forward gear.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle.
        source : str
            The settings file, for the messages.

        Raises
        ------
        SpecError
            One line naming the key, the vehicle's gear count and the fix.
        """
        check_gears(self.design.gears, vehicle, source, "design.gears", forward_only=True)
        for key in BRYSON_KEYS:
            check_per_gear(getattr(self.lqr, key), vehicle, source, f"lqr.{key}")


def default_settings_path() -> Path:
    """The default LQR settings file.

    Returns
    -------
    Path
        controllers/settings/lqr.toml of the project, else the one shipped with drivesynth.
    """
    return kind_settings_path(SETTINGS_REL)


def load_settings(path: str | os.PathLike[str] | None = None) -> LqrSettings:
    """Read and validate LQR design settings.

    Parameters
    ----------
    path : str, os.PathLike or None
        The settings file; None for controllers/settings/lqr.toml.

    Returns
    -------
    LqrSettings
        The validated settings; a one-line SpecError on problems.
    """
    return load_settings_file(LqrSettings, path, SETTINGS_REL)


# alias with the kind in its name (the CLI's naming)
load_settings_lqr = load_settings


def coerce_settings(settings: Any) -> LqrSettings:
    """LQR settings from validated settings, their content as a dict, a settings file or None (the default).

    Parameters
    ----------
    settings : LqrSettings, dict, str, os.PathLike or None
        What ``design()`` was given.

    Returns
    -------
    LqrSettings
        The validated settings; SpecError on invalid content, InputError on an unusable type.
    """
    return as_settings(LqrSettings, settings, SETTINGS_REL)
