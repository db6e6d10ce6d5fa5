"""The [[sweep]] blocks of a campaign: operating points, parameter grids, Monte Carlo distributions, sensors,
and the inputs only the worst-case search varies ([sweep.search]).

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
    Bool,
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
    "INTEGER_PARAMETERS",
    "PEDAL_PARAMETERS",
    "apply_inputs",
    "range_ends",
    "Distribution",
    "Factor",
    "GridValues",
    "Sensors",
    "Sweep",
    "check_sweep_parameters",
    "nominal_value",
    "scale_value",
]

#: Case-level parameters a sweep may vary, key -> (what it sets, low, high, meaning); every other
#: parameter name is a dotted key of the vehicle spec.  ``inputs.slope`` and ``inputs.t_engine`` replace
#: the scenario's input by a constant; ``inputs.pedal_step`` scales every step of the scenario's T_e table
#: about its first value (1: as written); ``inputs.pedal_time`` moves every T_e table point strictly inside
#: the scenario by that many seconds (0: as written; the pedal steps' timing); ``sensors.noise_seed`` picks
#: the sensor-noise realisation (an integer; default: from the case seed).  See :func:`apply_inputs`.
INPUT_PARAMETERS = {
    "inputs.slope": ("slope", -30.0, 30.0, "the road slope in percent"),
    "inputs.t_engine": ("t_engine", -40.0, 150.0, "the engine temperature in degC"),
    "inputs.pedal_step": ("T_e", 0.0, 3.0, "a factor on the size of every step of the T_e table"),
    "inputs.pedal_time": ("T_e", -10.0, 10.0, "a shift in s of every T_e table point inside the scenario"),
    "sensors.noise_seed": ("noise_seed", 0.0, float(2**31 - 1), "the sensor-noise seed, an integer"),
}
#: The case parameters that change the scenario's T_e table (not allowed on a plan's scenario).
PEDAL_PARAMETERS = ("inputs.pedal_step", "inputs.pedal_time")
#: The case parameters that take whole numbers only.
INTEGER_PARAMETERS = ("sensors.noise_seed",)


def apply_inputs(d: dict, params: dict) -> dict:
    """Apply a case's scenario-level parameters (:data:`INPUT_PARAMETERS`) to a scenario's data (in place).

    Parameters
    ----------
    d : dict
        A scenario spec as data (``Scenario.model_dump(mode="json")``).
    params : dict
        The case's parameters; other keys (vehicle keys, ``sensors.*``) are ignored here.

    Returns
    -------
    dict
        ``d``.  ``inputs.pedal_step`` f turns the T_e table's values v_i into v_0 + f (v_i - v_0);
        ``inputs.pedal_time`` dt moves each table time 0 < t_i < duration to t_i + dt; a constant T_e has
        no steps and is left as it is.
    """
    for k, v in params.items():
        if k not in INPUT_PARAMETERS or k.startswith("sensors."):
            continue
        te = d["inputs"].get("T_e")
        if k == "inputs.pedal_step":
            if isinstance(te, dict):
                v0 = float(te["value"][0])
                te["value"] = [v0 + float(v) * (float(x) - v0) for x in te["value"]]
        elif k == "inputs.pedal_time":
            if isinstance(te, dict):
                dur = float(d["scenario"]["duration"])
                te["t"] = [float(t) + float(v) if 0.0 < float(t) < dur else float(t) for t in te["t"]]
        else:
            d["inputs"][INPUT_PARAMETERS[k][0]] = float(v)
    return d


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
    relative: Bool = Field(default=False, description="true: the drawn value multiplies the nominal value")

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
    search: dict[Str, GridValues] = Field(  # type: ignore[valid-type]
        default_factory=dict,
        description='inputs only the worst-case search varies, over the range of the values given: '
                    '"dotted.key" = [low, high] or { factor = [low, high] }; the sampled cases keep them nominal')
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
        again = (set(self.grid) | set(self.random)) & set(self.search)
        if again:
            k = sorted(again)[0]
            raise problem("is in search and also in grid or random",
                          "list a parameter in [sweep.search] only when the sweep does not sample it already "
                          "(the search covers grid and random ranges by itself)", got=k, key=("search", k))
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


def range_ends(spec: Any, nominal: Any, key: str) -> list[Any]:
    """The values a grid / distribution can take at its ends (absolute; ``nominal`` scales a relative one)."""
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
    for part, table in (("grid", sw.grid), ("random", sw.random), ("search", sw.search)):
        for key, spec in table.items():
            shown = f"{pre}.{part}.{_key(key)}"
            if key.startswith(("inputs.", "sensors.")):
                if key not in INPUT_PARAMETERS:
                    raise spec_error(file, shown, "unknown case parameter", key,
                                     f"use one of {', '.join(INPUT_PARAMETERS)} or a dotted vehicle key "
                                     "such as semi_axle.alpha_backlash")
                _, lo, hi, what = INPUT_PARAMETERS[key]
                for v in range_ends(spec, 1.0 if _is_relative(spec) else None, key):
                    if isinstance(v, list) or not (lo <= v <= hi):
                        raise spec_error(file, shown, f"gives a value outside {lo:g} to {hi:g} ({what})", v,
                                         f"keep {key} between {lo:g} and {hi:g}")
                if key in INTEGER_PARAMETERS and isinstance(spec, tuple):
                    bad = [x for x in spec if float(x) != int(x)]
                    if bad:
                        raise spec_error(file, shown, f"must be whole numbers ({what})", bad[0],
                                         f"give {key} as integers")
                for v in range_ends(spec, 1.0 if _is_relative(spec) else None, key):
                    if key in INTEGER_PARAMETERS and float(v) != int(v):
                        raise spec_error(file, shown, f"must be whole numbers ({what})", v,
                                         f"give {key} as integers")
                if _is_relative(spec):
                    raise spec_error(file, shown, "cannot be relative (the scenario's input may be a table)",
                                     key, "give absolute values for scenario parameters")
                if isinstance(spec, Distribution) and key in INTEGER_PARAMETERS and spec.choice is None:
                    raise spec_error(file, shown, "takes whole numbers: draw it from a choice", key,
                                     f"write {{ choice = [0, 1, 2] }} for {key}")
                continue
            # a dotted vehicle key: must exist and give valid vehicles at the range ends
            apply_dotted(veh.model_dump(mode="json"), {key: 0.0}, Vehicle, file, key_prefix=f"{pre}.{part}.")
            nom = _get_dotted(nominal, key)
            if isinstance(nom, list) and not _is_relative(spec):
                raise spec_error(file, shown, f"is a list in the vehicle spec ({fmt_value(nom)})", spec,
                                 "vary it relative to the nominal: { factor = [...] } or "
                                 "{ uniform = [0.9, 1.1], relative = true }")
            for v in range_ends(spec, nom, key):
                veh.model_copy_with({key: v}, label=f"{file} ({shown} = {fmt_value(v)})", key_prefix="")
