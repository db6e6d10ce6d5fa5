"""The settings of a shift / launch plan: controllers/settings/shift*.toml and launch*.toml, validated.

A shift's settings (:class:`ShiftSettings`) and a launch's (:class:`LaunchSettings`) share the
[limits], [grid], [solver] and [tracking] tables; they differ in [design] (a shift names its variant
of Sec. 1.3) and [condition] (the shift's gears, speed and torques; the launch's gear and idle speed).

Numbers that are properties of the car may be stated relative to it (:mod:`drivesynth.spec.relative`):
the launch's start speed as a fraction of the idle speed (``omega_e_start = { of_idle = 1.0 }``), the
engine torques of [condition] and ``limits.T_e_min`` as fractions of the peak of the full-load curve
(``{ of_full_load = f }``).  :func:`settings_for_vehicle` resolves them against the vehicle designed
for; the designs and the gain file's ``settings`` see SI numbers only, so a gain file is stale exactly
when the numbers its design used change (the settings' resolved values, or the vehicle's spec hash).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from drivesynth.spec.common import (
    Int,
    Num,
    Pos,
    SpecDocument,
    Str,
    problem,
    read_toml,
    spec_error,
)
from drivesynth.spec.gears import check_gear
from drivesynth.spec.relative import OfFullLoad, OfIdle, OfMass, RelativeAware, relative, resolve
from drivesynth.synth.common.settings import settings_file

__all__ = [
    "SETTINGS_REL", "DesignSection", "ShiftDesign", "ShiftCondition", "LaunchCondition", "Limits", "Grid",
    "SolverSection", "Tracking", "ShiftSettings", "LaunchSettings", "load_shift_settings",
    "load_launch_settings", "settings_for_vehicle", "settings_with",
]

SETTINGS_REL = Path("controllers") / "settings"


class DesignSection(RelativeAware):
    """[design]"""

    name: Str = Field(description="the gain file's name")
    dt: Pos = Field(description="the ECU sample time in s (the feedforward is played at this rate)")
    M_v: relative(Pos, OfMass) | None = Field(  # type: ignore[valid-type]
        default=None, description="the vehicle mass in kg (or { of_M_v = f }) the plan is designed on (default: "
                                  "the vehicle spec's body.M_v); the plan is timed for it, so a launch designed at "
                                  "the kerb mass locks up at a lower engine speed in a laden car")


class ShiftDesign(DesignSection):
    variant: Literal["no_clutch", "clutch"] = Field(
        description='the shift strategy of Sec. 1.3: "no_clutch" (engine-speed sync in neutral) or "clutch"')


class ShiftCondition(RelativeAware):
    """[condition] of a shift"""

    from_gear: Annotated[Int, Field(ge=1)] = Field(
        description="the gear engaged before the shift (a forward gear 1..N of the vehicle)")
    to_gear: Annotated[Int, Field(ge=1)] = Field(
        description="the gear engaged after the shift (a forward gear 1..N of the vehicle)")
    speed_kmh: Pos = Field(description="the vehicle speed in km/h when the shift starts")
    T_e_before: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        description="the steady engine torque in N m before the shift, or { of_full_load = f }")
    T_e_after: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        description="the engine torque in N m demanded after the shift, or { of_full_load = f }")
    slope: Annotated[Num, Field(ge=-30, le=30)] = Field(description="the road slope in percent")
    t_engine: Annotated[Num, Field(ge=-40, le=150)] = Field(
        description="the engine temperature in degC of the replay scenario")
    t_before: Annotated[Num, Field(ge=0)] = Field(
        description="the time in s before the shift starts (a multiple of dt)")
    t_after: Pos = Field(description="the time in s after the shift ends (a multiple of dt)")

    @model_validator(mode="after")
    def _cross(self):
        if self.to_gear == self.from_gear:
            raise problem("must differ from from_gear", "give the gear to shift to (1..N), not the current one",
                          got=self.to_gear, key="to_gear")
        return self


class LaunchCondition(RelativeAware):
    """[condition] of a launch"""

    gear: Annotated[Int, Field(ge=1)] = Field(description="the launch gear (a forward gear 1..N of the vehicle)")
    omega_e_start: relative(Pos, OfIdle) = Field(  # type: ignore[valid-type]
        description="the engine speed in rad/s before the launch (at least idle), or { of_idle = f }")
    T_e_after: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        description="the engine torque in N m demanded after lock-up, or { of_full_load = f }")
    slope: Annotated[Num, Field(ge=-30, le=30)] = Field(description="the road slope in percent")
    t_engine: Annotated[Num, Field(ge=-40, le=150)] = Field(
        description="the engine temperature in degC of the replay scenario")
    t_before: Annotated[Num, Field(ge=0)] = Field(
        description="the time in s at rest before the launch (a multiple of dt)")
    t_after: Pos = Field(description="the time in s after the launch ends (a multiple of dt)")


class Limits(RelativeAware):
    """[limits]"""

    jerk_max: Pos = Field(description="the jerk limit |d a_vehicle/dt| in m/s^3")
    T_e_min: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        description="the smallest engine torque in N m (closed throttle: 0), or { of_full_load = f }")
    T_e_rate_max: Pos = Field(description="the engine-torque rate limit in N m/s")
    P_rate_max: Pos = Field(description="the clutch-pressure rate limit in Pa/s")
    omega_e_min_factor: Annotated[Num, Field(gt=0, lt=1)] = Field(
        description="the no-stall bound: omega_e >= factor x idle speed (0 < factor < 1)")
    neutral_min_s: Annotated[Num, Field(ge=0)] = Field(default=0.0, description="the shortest time in neutral in s")
    phase_min_s: Pos = Field(description="the shortest duration of a phase in s")
    phase_max_s: Pos = Field(description="the longest duration of a phase in s")
    total_max_s: Pos = Field(description="the longest total duration of the manoeuvre in s")
    capacity_margin: Annotated[Num, Field(ge=1)] = Field(
        description="the closed clutch's capacity over the torque it carries (>= 1)")
    lock_slip_rate: Annotated[Num, Field(ge=0)] = Field(
        description="the slip deceleration at lock-up in rad/s^2 (>= 0)")

    @model_validator(mode="after")
    def _cross(self):
        if not self.phase_min_s < self.phase_max_s:
            raise problem(f"must be > phase_min_s = {self.phase_min_s}", "give the longest phase duration in s",
                          got=self.phase_max_s, key="phase_max_s")
        if not self.neutral_min_s <= self.phase_max_s:
            raise problem(f"must be <= phase_max_s = {self.phase_max_s}", "give the shortest neutral time in s",
                          got=self.neutral_min_s, key="neutral_min_s")
        return self


class Grid(RelativeAware):
    """[grid]"""

    intervals: Annotated[Int, Field(ge=4, le=200)] = Field(description="the shooting intervals per phase (4..200)")
    substeps: Annotated[Int, Field(ge=1, le=20)] = Field(description="the RK4 steps per interval (1..20)")
    smoothing: Annotated[Num, Field(ge=0)] = Field(description="the weight of the squared input rates (>= 0)")


class SolverSection(RelativeAware):
    """[solver]"""

    name: Literal["ipopt"] = Field(description='the NLP solver: "ipopt" (bundled with CasADi)')
    hessian: Literal["exact", "limited-memory"] = Field(description='"exact" or "limited-memory"')
    tol: Pos = Field(description="the solver tolerance")
    max_iter: Annotated[Int, Field(ge=1)] = Field(description="the iteration limit")


class Tracking(RelativeAware):
    """[tracking]"""

    K_twist: Annotated[Num, Field(ge=0)] = Field(description="the twist-rate gain in N m s/rad (clutch Close, in gear)")
    K_speed_neutral: Annotated[Num, Field(ge=0)] = Field(
        description="the engine-speed gain in N m s/rad in neutral / Open")
    K_speed_slip: Annotated[Num, Field(ge=0)] = Field(description="the engine-speed gain in N m s/rad in Slip")
    K_speed_slip_i: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the integral gain on the engine-speed error in N m/rad in Slip")
    clutch_adapt_tau: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the time constant in s of the clutch-friction estimate that scales the plan's "
                                 "clutch pressure in Slip (0: the plan's pressure as is)")


def _require_multiple(model, key, dt, what):
    v = getattr(model.condition, key)
    n = v / dt
    if abs(n - round(n)) > 1e-6:
        raise problem(f"must be a multiple of design.dt = {dt} s", f"give {what} as a whole number of samples",
                      got=v, key=("condition", key))


class ShiftSettings(SpecDocument):
    """controllers/settings/shift.toml, validated."""

    design: ShiftDesign = Field(description="the [design] table (name, dt, variant)")
    condition: ShiftCondition = Field(description="the [condition] table")
    limits: Limits = Field(description="the [limits] table")
    grid: Grid = Field(description="the [grid] table")
    solver: SolverSection = Field(description="the [solver] table")
    tracking: Tracking = Field(description="the [tracking] table")

    @model_validator(mode="after")
    def _cross(self):
        _require_multiple(self, "t_before", self.design.dt, "the time before the shift")
        _require_multiple(self, "t_after", self.design.dt, "the time after the shift")
        return self

    def check_vehicle(self, vehicle, source: str) -> None:
        """Both gears of the shift against the vehicle's forward gears (SpecError naming the key, one line)."""
        for key in ("from_gear", "to_gear"):
            check_gear(getattr(self.condition, key), vehicle, source, f"condition.{key}", forward_only=True)


class LaunchSettings(SpecDocument):
    """controllers/settings/launch.toml, validated."""

    design: DesignSection = Field(description="the [design] table (name, dt)")
    condition: LaunchCondition = Field(description="the [condition] table")
    limits: Limits = Field(description="the [limits] table")
    grid: Grid = Field(description="the [grid] table")
    solver: SolverSection = Field(description="the [solver] table")
    tracking: Tracking = Field(description="the [tracking] table")

    @model_validator(mode="after")
    def _cross(self):
        _require_multiple(self, "t_before", self.design.dt, "the time before the launch")
        _require_multiple(self, "t_after", self.design.dt, "the time after the launch")
        return self

    def check_vehicle(self, vehicle, source: str) -> None:
        """The launch gear against the vehicle's forward gears (SpecError naming the key, one line)."""
        check_gear(self.condition.gear, vehicle, source, "condition.gear", forward_only=True)


def _settings_path(kind: str, path) -> Path:
    return settings_file(path, SETTINGS_REL / f"{kind}.toml")


def load_shift_settings(path=None) -> ShiftSettings:
    """Load and validate the settings of a gear shift.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The settings file; default controllers/settings/shift.toml of the project, else the one shipped with
        drivesynth.

    Returns
    -------
    ShiftSettings
        The validated settings (times in s, torques in N m, pressures in Pa, speeds in km/h or rad/s
        as the fields say).

    Raises
    ------
    SpecError
        One line naming the file, the key and the fix when the file is missing or invalid.
    """
    p = _settings_path("shift", path)
    return ShiftSettings.from_dict(read_toml(p), source=p)


def load_launch_settings(path=None) -> LaunchSettings:
    """Load and validate the settings of a launch.

    Parameters
    ----------
    path : str or os.PathLike, optional
        The settings file; default controllers/settings/launch.toml of the project, else the one shipped with
        drivesynth.

    Returns
    -------
    LaunchSettings
        The validated settings (times in s, torques in N m, pressures in Pa, engine speed in rad/s).

    Raises
    ------
    SpecError
        One line naming the file, the key and the fix when the file is missing or invalid.
    """
    p = _settings_path("launch", path)
    return LaunchSettings.from_dict(read_toml(p), source=p)


def settings_for_vehicle(settings, veh):
    """The settings in SI numbers for the vehicle ``veh`` (relative values resolved), checked against it.

    Parameters
    ----------
    settings : ShiftSettings or LaunchSettings
        The validated settings (numbers in SI units or relative to the vehicle).
    veh : Vehicle
        The vehicle designed for (the spec vehicle; its idle speed and full-load curve).

    Returns
    -------
    ShiftSettings or LaunchSettings
        ``settings`` itself when nothing is relative, else a copy with SI numbers (same ``source``).

    Raises
    ------
    SpecError
        If a gear of the condition is not a forward gear of the vehicle, a launch starts below the
        vehicle's idle speed (a running engine stalls below it), or a resolved number breaks its bound.
    """
    settings.check_vehicle(veh, str(settings.source))
    st = resolve(settings, veh)
    cond = st.condition
    if isinstance(cond, LaunchCondition) and cond.omega_e_start < veh.engine.idle_speed:
        raise spec_error(settings.source, "condition.omega_e_start",
                         f"is below the idle speed of vehicle {veh.meta.name} (engine.idle_speed = "
                         f"{veh.engine.idle_speed:g} rad/s): the engine stalls there", cond.omega_e_start,
                         "start the launch at or above idle, e.g. omega_e_start = { of_idle = 1.0 }")
    return st


def settings_with(settings, changes: dict, source: str = "<memory>"):
    """A re-validated copy of ``settings`` with dotted keys replaced.

    Parameters
    ----------
    settings : ShiftSettings or LaunchSettings
        The settings to copy.
    changes : dict
        Dotted key -> new value, in the units of the settings file, e.g. ``{"condition.speed_kmh": 40.0}``
        (km/h).
    source : str
        The name the copy reports in its validation errors.

    Returns
    -------
    ShiftSettings or LaunchSettings
        The copy, of the type of ``settings``, validated again (SpecError on a bad value).
    """
    data = settings.model_dump(mode="json")
    for k, v in changes.items():
        node = data
        parts = k.split(".")
        for q in parts[:-1]:
            node = node[q]
        node[parts[-1]] = v
    return type(settings).from_dict(data, source=source)
