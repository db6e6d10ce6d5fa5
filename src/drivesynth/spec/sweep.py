"""The [[sweep]] blocks of a campaign: operating points, parameter grids, Monte Carlo distributions, sensors.

A sweep is one block of the campaign's cartesian product: controllers x scenarios x operating points
(gear, initial speed) x parameter grid x Monte Carlo draws, with sensor noise, quantisation and actuator
delay.  A varied parameter is a dotted key of the vehicle spec (``"semi_axle.alpha_backlash"``) or one of
the scenario-level :data:`INPUT_PARAMETERS`; :func:`check_sweep_parameters` checks the names and that the
ends of every range give valid vehicles.  The expansion into cases is in :mod:`drivesynth.verify.cases`.
"""

from __future__ import annotations

from typing import Annotated, Any

import numpy as np
from pydantic import Discriminator, Field, Tag, model_validator

from drivesynth.spec.common import (
    Int,
    NonNeg,
    Num,
    SpecModel,
    Str,
    _key,
    _Raw,
    apply_dotted,
    fmt_value,
    forbid_unknown,
    problem,
    spec_error,
)
from drivesynth.spec.names import PLAIN_NAME
from drivesynth.spec.scenario import GearInt
from drivesynth.spec.vehicle import Vehicle

__all__ = [
    "INPUT_PARAMETERS",
    "Distribution",
    "Factor",
    "GridValues",
    "Sensors",
    "Sweep",
    "check_sweep_parameters",
    "nominal_value",
    "scale_value",
]

#: Scenario-level parameters a sweep may vary (constant inputs); every other
#: parameter name is a dotted key of the vehicle spec.
INPUT_PARAMETERS = {
    "inputs.slope": ("slope", -30.0, 30.0, "the road slope in percent"),
    "inputs.t_engine": ("t_engine", -40.0, 150.0, "the engine temperature in degC"),
}


class Factor(SpecModel):
    """``{ factor = [...] }``: grid values relative to the nominal (lists scaled entrywise)."""

    factor: Annotated[tuple[Num, ...], Field(min_length=1)] = Field(
        description="the factors applied to the nominal value")

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, v: Any) -> Any:
        forbid_unknown(v, cls, "a grid table")
        return v


def _grid_tag(v: Any) -> str:
    return "<table>" if isinstance(v, (dict, Factor)) else "<list>"


GridValues = Annotated[
    Annotated[Annotated[tuple[Num, ...], Field(min_length=1)], Tag("<list>")] | Annotated[Factor, Tag("<table>")],
    Discriminator(_grid_tag),
]


class Distribution(SpecModel):
    """A Monte Carlo distribution: exactly one of uniform, normal, choice."""

    uniform: tuple[Num, Num] | None = Field(default=None, description="[low, high] of a uniform draw")
    normal: tuple[Num, NonNeg] | None = Field(default=None, description="[mean, standard deviation] of a normal draw")
    choice: Annotated[tuple[Num, ...], Field(min_length=1)] | None = Field(
        default=None, description="the values to choose from with equal probability")
    clip: tuple[Num, Num] | None = Field(default=None, description="[low, high] bounds a normal draw is clipped to")
    relative: bool = Field(default=False, description="true: the drawn value multiplies the nominal value")

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, v: Any) -> Any:
        forbid_unknown(v, cls, "a distribution")
        return v

    @model_validator(mode="after")
    def _cross(self) -> Distribution:
        given = [k for k in ("uniform", "normal", "choice") if getattr(self, k) is not None]
        if len(given) != 1:
            raise problem("needs exactly one of uniform, normal, choice",
                          "write e.g. { uniform = [0.9, 1.1], relative = true } or { normal = [1191.0, 30.0] }",
                          got=_Raw(", ".join(given) if given else "none of them"), key="uniform")
        if self.uniform is not None and not self.uniform[0] <= self.uniform[1]:
            raise problem("must be [low, high] with low <= high", "swap the two bounds",
                          got=self.uniform, key="uniform")
        if self.clip is not None:
            if self.normal is None:
                raise problem("applies to a normal draw only", "remove clip, or use normal = [mean, std]",
                              got=self.clip, key="clip")
            if not self.clip[0] <= self.clip[1]:
                raise problem("must be [low, high] with low <= high", "swap the two bounds", got=self.clip, key="clip")
        return self

    def bounds(self) -> tuple[float, float] | None:
        """The range a draw can take, if bounded.

        Returns
        -------
        tuple of float or None
            ``(low, high)`` in the unit of the parameter (a factor if ``relative``); None for an
            unclipped normal draw.
        """
        if self.uniform is not None:
            return float(self.uniform[0]), float(self.uniform[1])
        if self.choice is not None:
            return float(min(self.choice)), float(max(self.choice))
        if self.clip is not None:
            return float(self.clip[0]), float(self.clip[1])
        return None

    def draw(self, rng: np.random.Generator) -> float:
        """One draw of the distribution.

        Parameters
        ----------
        rng : numpy.random.Generator
            The random generator of the case (one draw per call, in the order of the sweep's keys).

        Returns
        -------
        float
            The drawn value in the unit of the parameter, or a dimensionless factor if ``relative``.
        """
        if self.uniform is not None:
            return float(rng.uniform(self.uniform[0], self.uniform[1]))
        if self.normal is not None:
            v = float(rng.normal(self.normal[0], self.normal[1]))
            if self.clip is not None:
                v = min(max(v, self.clip[0]), self.clip[1])
            return v
        assert self.choice is not None
        return float(self.choice[int(rng.integers(len(self.choice)))])


class Sensors(SpecModel):
    """[sweep.sensors]: measurement noise and quantisation, actuator delay (closed loop)."""

    noise_omega_e: NonNeg = Field(default=0.0, description="the standard deviation of the engine speed noise in rad/s")
    noise_omega_vehicle: NonNeg = Field(
        default=0.0, description="the standard deviation of the vehicle (wheel-equivalent) speed noise in rad/s")
    quant_omega_e: NonNeg = Field(default=0.0, description="the engine speed quantisation step in rad/s (0: none)")
    quant_omega_vehicle: NonNeg = Field(
        default=0.0, description="the vehicle speed quantisation step in rad/s (0: none)")
    delay: Annotated[Int, Field(ge=0, le=100)] = Field(
        default=0, description="the actuator delay in controller samples (0 to 100)")


class Sweep(SpecModel):
    """[[sweep]]: one block of the campaign's cartesian product."""

    name: Str = Field(description="the sweep name (part of every case id)")
    controllers: Annotated[tuple[Str, ...], Field(min_length=1)] = Field(
        description="the names of the controllers (keys of [controllers]) to run")
    scenarios: Annotated[tuple[Str, ...], Field(min_length=1)] = Field(
        description="the names of the scenarios (keys of [scenarios]) to run")
    points: tuple[tuple[GearInt, Num], ...] | None = Field(
        default=None, description="the operating points [gear, initial speed in km/h]")
    gears: tuple[GearInt, ...] | None = Field(
        default=None, description="the initial gears (with speeds_kmh: all pairs)")
    speeds_kmh: tuple[Num, ...] | None = Field(default=None, description="the initial vehicle speeds in km/h")
    draws: Annotated[Int, Field(ge=1, le=100000)] = Field(
        default=1, description="the Monte Carlo draws per operating point and grid point (>= 1)")
    grid: dict[Str, GridValues] = Field(  # type: ignore[valid-type]
        default_factory=dict,
        description='parameter grids: "dotted.key" = [values] or { factor = [...] }, all combinations')
    random: dict[Str, Distribution] = Field(
        default_factory=dict, description='Monte Carlo parameters: "dotted.key" = { uniform = [a, b] } etc.')
    sensors: Sensors = Field(default_factory=Sensors, description="the [sweep.sensors] table")

    @model_validator(mode="after")
    def _cross(self) -> Sweep:
        if not PLAIN_NAME.match(self.name):
            raise problem("must be a plain name (letters, digits, _ and -)",
                          "rename the sweep with letters, digits, _ and - only (it is part of case ids)",
                          got=self.name, key="name")
        if self.points is not None and (self.gears is not None or self.speeds_kmh is not None):
            raise problem("points cannot be combined with gears / speeds_kmh",
                          "give either points = [[gear, speed_kmh], ...] or gears and speeds_kmh",
                          got=self.points, key="points")
        both = set(self.grid) & set(self.random)
        if both:
            k = sorted(both)[0]
            raise problem("is both in grid and in random", "vary a parameter either on a grid or at random",
                          got=k, key=("random", k))
        for label, names in (("controllers", self.controllers), ("scenarios", self.scenarios)):
            dup = sorted({n for n in names if names.count(n) > 1})
            if dup:
                raise problem(f"lists {dup[0]} twice", f"list each of the {label} once", got=names, key=label)
        return self

    def operating_points(self) -> list[tuple[int | None, float | None]]:
        """The operating points of the sweep.

        Returns
        -------
        list of (int or None, float or None)
            ``(gear, initial speed in km/h)`` pairs: ``points`` as given, else every gear with every speed;
            None keeps the scenario's own value.
        """
        if self.points is not None:
            return [(int(g), float(v)) for g, v in self.points]
        gears = list(self.gears) if self.gears is not None else [None]
        speeds = list(self.speeds_kmh) if self.speeds_kmh is not None else [None]
        return [(g, None if v is None else float(v)) for g in gears for v in speeds]


def _is_relative(spec: Any) -> bool:
    """True for a ``{ factor = [...] }`` grid or a ``relative = true`` distribution."""
    return isinstance(spec, Factor) or (isinstance(spec, Distribution) and spec.relative)


def _extremes(spec: Any, nominal: Any, key: str) -> list[Any]:
    """The values a grid / distribution can take at its ends (absolute)."""
    if isinstance(spec, Factor):
        vals = [min(spec.factor), max(spec.factor)]
    elif isinstance(spec, Distribution):
        b = spec.bounds()
        vals = list(b) if b is not None else [spec.normal[0]] if spec.normal is not None else []
    else:
        vals = [min(spec), max(spec)]
    if _is_relative(spec):
        return [scale_value(nominal, f) for f in vals]
    return vals


def scale_value(nominal: Any, factor: float) -> Any:
    """``nominal * factor`` for a number or (entrywise) a list.

    Parameters
    ----------
    nominal : float or list
        The nominal value, in the unit of its vehicle key (nested lists are scaled entrywise).
    factor : float
        The dimensionless factor.

    Returns
    -------
    float or list
        The scaled value, in the unit of ``nominal``.
    """
    if isinstance(nominal, (list, tuple)):
        return [scale_value(x, factor) for x in nominal]
    return float(nominal) * float(factor)


def _get_dotted(data: dict, key: str) -> Any:
    """The entry of a nested dict at a dotted key."""
    node: Any = data
    for part in key.split("."):
        node = node[part]
    return node


def nominal_value(vehicle: Vehicle, key: str) -> Any:
    """The nominal value of a dotted vehicle key (a number or a list).

    Parameters
    ----------
    vehicle : Vehicle
        The vehicle spec.
    key : str
        A dotted key of the vehicle spec, e.g. ``"semi_axle.alpha_backlash"``.

    Returns
    -------
    float or list
        The value in the SI unit of that key (e.g. rad for ``semi_axle.alpha_backlash``).
    """
    return _get_dotted(vehicle.model_dump(mode="json"), key)


def check_sweep_parameters(sw: Sweep, pre: str, file: str, veh: Vehicle) -> None:
    """Check the names and ranges of a sweep's grid and random parameters against the vehicle.

    A scenario parameter (``inputs.*``) must be one of :data:`INPUT_PARAMETERS`, absolute and inside its
    range; a vehicle parameter must be a dotted key of the vehicle spec (a list only relative to the
    nominal), and both ends of its range must give valid vehicles.

    Parameters
    ----------
    sw : Sweep
        The sweep.
    pre : str
        Its key in the campaign, e.g. ``"sweep[0]"``.
    file : str
        The campaign file, for the error messages.
    veh : Vehicle
        The campaign's vehicle.

    Raises
    ------
    SpecError
        On the first parameter that is unknown or out of range.
    """
    nominal = veh.model_dump(mode="json")
    for part, table in (("grid", sw.grid), ("random", sw.random)):
        for key, spec in table.items():
            shown = f"{pre}.{part}.{_key(key)}"
            if key.startswith("inputs."):
                if key not in INPUT_PARAMETERS:
                    raise spec_error(file, shown, "unknown scenario parameter", key,
                                     f"use one of {', '.join(INPUT_PARAMETERS)} or a dotted vehicle key "
                                     "such as semi_axle.alpha_backlash")
                _, lo, hi, what = INPUT_PARAMETERS[key]
                for v in _extremes(spec, 1.0 if _is_relative(spec) else None, key):
                    if isinstance(v, list) or not (lo <= v <= hi):
                        raise spec_error(file, shown, f"gives a value outside {lo:g} to {hi:g} ({what})", v,
                                         f"keep {key} between {lo:g} and {hi:g}")
                if _is_relative(spec):
                    raise spec_error(file, shown, "cannot be relative (the scenario's input may be a table)",
                                     key, "give absolute values for scenario parameters")
                continue
            # a dotted vehicle key: must exist and give valid vehicles at the range ends
            apply_dotted(veh.model_dump(mode="json"), {key: 0.0}, Vehicle, file, key_prefix=f"{pre}.{part}.")
            nom = _get_dotted(nominal, key)
            if isinstance(nom, list) and not _is_relative(spec):
                raise spec_error(file, shown, f"is a list in the vehicle spec ({fmt_value(nom)})", spec,
                                 "vary it relative to the nominal: { factor = [...] } or "
                                 "{ uniform = [0.9, 1.1], relative = true }")
            for v in _extremes(spec, nom, key):
                veh.model_copy_with({key: v}, label=f"{file} ({shown} = {fmt_value(v)})", key_prefix="")
