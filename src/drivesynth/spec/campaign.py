"""Campaign spec: what a verification sweep runs on the detailed model H_M.

A campaign (``verification/campaigns/*.toml``) names

* ``[campaign]``: name, description, the master ``seed``, the vehicle spec and
  the requirement files its verdicts use;
* ``[controllers]``: each controller by name, as ``"open_loop"`` (the
  baseline: the scenario's T_e is applied), a gain-file path (a ``.json``
  written by the synthesis scripts) or an inline table
  ``{ kind = "damper", gain = K }`` (the speed-difference damper of
  :func:`drivesynth.sim.controllers.speed_difference_damper`);
* ``[scenarios.NAME]``: each scenario with its ``class`` (what the
  requirements select on), from a scenario file (``file = "tip_in_2nd"``)
  or inline (``[scenarios.NAME.spec]`` with the tables of a scenario spec);
* ``[[sweep]]``: controllers x scenarios x operating points (gear, initial
  speed) x parameter grid x Monte Carlo draws, with sensor noise,
  quantisation and actuator delay.

Validation follows the vehicle and scenario specs: pydantic with unknown keys
forbidden and one-line :class:`~drivesynth.base.errors.SpecError` messages
``<file>: <dotted.key>: <what> (got <value>); fix: <how>``.  Everything that
needs another file (the vehicle, the scenario files, gain files, parameter
names checked against the vehicle spec, gears and speeds against the engine
speed range) is checked by :func:`load_campaign` before anything runs.

The expansion into cases (seeds, draws) is in :mod:`drivesynth.verify.cases`.
"""

from __future__ import annotations

import difflib
import json
import math
import os
import re
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
from pydantic import BeforeValidator, Discriminator, Field, PrivateAttr, Tag, model_validator

from drivesynth.base.errors import SpecError
from drivesynth.spec.common import (
    DEFAULT_VEHICLE_REL,
    Int,
    NonNeg,
    Num,
    SpecDocument,
    SpecModel,
    Str,
    _key,
    _Raw,
    apply_dotted,
    fmt_value,
    problem,
    read_toml,
    repo_root,
    spec_error,
)
from drivesynth.spec.plan import GAINS_FORMAT, scenario_dict
from drivesynth.spec.scenario import GearInt, Scenario, InputTable, scenario_path
from drivesynth.spec.vehicle import Vehicle, load_vehicle

CAMPAIGNS_REL = Path("verification") / "campaigns"
REQUIREMENTS_REL = Path("specs") / "requirements"

#: Scenario classes a requirement can select.
SCENARIO_CLASSES = (
    "tip_in", "tip_out", "tip_out_tip_in", "launch", "upshift", "downshift",
    "slope_start", "brake", "other",
)
ScenarioClass = Literal[
    "tip_in", "tip_out", "tip_out_tip_in", "launch", "upshift", "downshift",
    "slope_start", "brake", "other",
]

#: Scenario-level parameters a sweep may vary (constant inputs); every other
#: parameter name is a dotted key of the vehicle spec.
INPUT_PARAMETERS = {
    "inputs.slope": ("slope", -30.0, 30.0, "the road slope in percent"),
    "inputs.t_engine": ("t_engine", -40.0, 150.0, "the engine temperature in degC"),
}

CONTROLLER_KINDS = ("open_loop", "damper", "gain_file")
GAIN_FILE_KEYS = ("A", "B", "C", "D", "dt")
N_GEARS = 7  # a gear-scheduled gain file stacks one matrix per gear -1..5
#: The synthesis gain-file format (``drivesynth.synth.gains.FORMAT``; the spec layer does not import synth).
#: Gain-file kinds that carry a plan (a schedule of their own): a campaign replays them with ``plan =``.
PLAN_KINDS = ("shift", "launch")

_NAME = re.compile(r"^[A-Za-z0-9_-]+$")


# --------------------------------------------------------------------------
# [campaign]
# --------------------------------------------------------------------------


class CampaignMeta(SpecModel):
    """[campaign]"""

    name: Str = Field(description="the campaign name (also the default report folder reports/<name>/)")
    description: Str = Field(description="a one-line description of the campaign")
    seed: Annotated[Int, Field(ge=0)] = Field(description="the master seed of the campaign")
    vehicle: Str = Field(default="default",
                         description='the vehicle spec: "default" or a path to a vehicle .toml')
    requirements: tuple[Str, ...] = Field(
        default=("default",),
        description="the requirement files: names in specs/requirements/ or paths to .toml files")

    @model_validator(mode="after")
    def _cross(self) -> CampaignMeta:
        if not _NAME.match(self.name):
            raise problem("must be a plain name (letters, digits, _ and -)",
                          "rename the campaign with letters, digits, _ and - only (it names the report folder)",
                          got=self.name, key="name")
        return self


# --------------------------------------------------------------------------
# [controllers]
# --------------------------------------------------------------------------


class OpenLoop(SpecModel):
    kind: Literal["open_loop"] = Field(description='the controller kind "open_loop"')


def _damper_gain(v):
    """One gain or a list of gains, numbers only (bools are not numbers here)."""
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    if num(v) or (isinstance(v, list) and all(num(x) for x in v)):
        return [float(x) for x in v] if isinstance(v, list) else float(v)
    raise problem("must be a number or a list of five numbers", "give gain = K or gain = [K1, K2, K3, K4, K5] "
                  "(N m s/rad, one per forward gear)", got=v)


class Damper(SpecModel):
    """``{ kind = "damper", gain = K }``: T_e = T_demand - K (omega_e - r omega_vehicle), 100 Hz."""

    kind: Literal["damper"] = Field(description='the controller kind "damper"')
    gain: Annotated[Num | list[Num], BeforeValidator(_damper_gain)] = Field(
        description="the damper gain K in N m s/rad (any sign; negative destabilises), or five, one per gear 1..5")
    u_min: Num = Field(default=-60.0, description="the lower limit of the commanded engine torque in N m")
    u_max: Num = Field(default=145.0, description="the upper limit of the commanded engine torque in N m")

    @model_validator(mode="after")
    def _cross(self) -> Damper:
        if isinstance(self.gain, list) and len(self.gain) != 5:
            raise problem(f"lists {len(self.gain)} gains", "give one gain, or five: one per forward gear 1..5",
                          got=self.gain, key="gain")
        if not self.u_min < self.u_max:
            raise problem(f"must be < u_max = {fmt_value(self.u_max)}",
                          "give the torque limits with u_min < u_max (N m)", got=self.u_min, key="u_min")
        return self


class GainFile(SpecModel):
    kind: Literal["gain_file"] = Field(description='the controller kind "gain_file"')
    file: Str = Field(description="the path of the gain file (.json), relative to the campaign or the repository")


def forbid_unknown(v: Any, model: type[SpecModel], table: str) -> None:
    """An unknown key in an inline table, reported with the allowed keys (before validation)."""
    if isinstance(v, dict):
        for k in v:
            if k not in model.model_fields and not any(f.alias == k for f in model.model_fields.values()):
                allowed = [f.alias or n for n, f in model.model_fields.items()]
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f"did you mean {close[0]}? " if close else ""
                raise problem("unknown key", f"{hint}remove it or rename it; allowed keys in {table}: "
                              f"{', '.join(allowed)}", got=v[k], key=str(k))


_KIND_MODELS: dict[str, type[SpecModel]] = {}


def _controller_before(v: Any) -> Any:
    if isinstance(v, str):
        return {"kind": "open_loop"} if v == "open_loop" else {"kind": "gain_file", "file": v}
    if isinstance(v, dict):
        kind = v.get("kind")
        if kind is None:
            raise problem("missing key kind", 'add kind = "damper" (or "open_loop", "gain_file") to the inline table',
                          got=_Raw("nothing"), key="kind")
        if kind not in CONTROLLER_KINDS:
            raise problem("unknown controller kind",
                          'use kind = "damper" with gain = K, "open_loop", or give a gain-file path as a string',
                          got=kind, key="kind")
        forbid_unknown(v, _KIND_MODELS[kind], f'a {kind} controller')
        return v
    raise problem("must be \"open_loop\", a gain-file path or an inline table",
                  'write e.g. open_loop = "open_loop", lqr = "controllers/gains/lqr.json" or '
                  'damper = { kind = "damper", gain = 2.0 }', got=v)


_KIND_MODELS.update(open_loop=OpenLoop, damper=Damper, gain_file=GainFile)


def _controller_tag(v: Any) -> str:
    kind = v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None)
    return f"<{kind}>"


ControllerSpec = Annotated[
    Annotated[
        Union[
            Annotated[OpenLoop, Tag("<open_loop>")],
            Annotated[Damper, Tag("<damper>")],
            Annotated[GainFile, Tag("<gain_file>")],
        ],
        Discriminator(_controller_tag),
    ],
    BeforeValidator(_controller_before),
]


# --------------------------------------------------------------------------
# [scenarios.NAME]
# --------------------------------------------------------------------------


class ScenarioEntry(SpecModel):
    """[scenarios.NAME]: a scenario file or an inline scenario, with its class."""

    model_config = SpecModel.model_config | {"populate_by_name": True}

    file: Str | None = Field(default=None, description="a scenario name in specs/scenarios/ or a path to a scenario .toml")
    spec: dict[Str, Any] | None = Field(
        default=None, description="an inline scenario: the [scenario], [initial] and [inputs] tables of a scenario spec")
    plan: Str | None = Field(
        default=None, description="a shift or launch gain file (drivesynth design shift|launch): its replay scenario "
                                  "(the plan's T_e feedforward, P_clutch and gear lever), always in step with the file")
    scenario_class: ScenarioClass = Field(
        alias="class", description=f"the scenario class, one of {', '.join(SCENARIO_CLASSES)}")
    events: tuple[NonNeg, ...] | None = Field(
        default=None,
        description="the event (pedal step) times in s for the event indices; default: from the T_e and T_brake tables")

    @model_validator(mode="after")
    def _cross(self) -> ScenarioEntry:
        given = [k for k in ("file", "spec", "plan") if getattr(self, k) is not None]
        if len(given) != 1:
            raise problem("needs exactly one of file, spec and plan",
                          'give file = "tip_in_2nd" (a scenario file), a [scenarios.NAME.spec] table or '
                          'plan = "controllers/gains/shift_default.json" (a shift / launch plan), only one',
                          got=_Raw(" and ".join(given) if given else "none"), key=given[-1] if given else "file")
        return self


# --------------------------------------------------------------------------
# [[sweep]]
# --------------------------------------------------------------------------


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
    Union[Annotated[Annotated[tuple[Num, ...], Field(min_length=1)], Tag("<list>")],
          Annotated[Factor, Tag("<table>")]],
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
            raise problem("must be [low, high] with low <= high", "swap the two bounds", got=self.uniform, key="uniform")
        if self.clip is not None:
            if self.normal is None:
                raise problem("applies to a normal draw only", "remove clip, or use normal = [mean, std]",
                              got=self.clip, key="clip")
            if not self.clip[0] <= self.clip[1]:
                raise problem("must be [low, high] with low <= high", "swap the two bounds", got=self.clip, key="clip")
        return self

    def bounds(self) -> tuple[float, float] | None:
        """The range a draw can take, if bounded."""
        if self.uniform is not None:
            return float(self.uniform[0]), float(self.uniform[1])
        if self.choice is not None:
            return float(min(self.choice)), float(max(self.choice))
        if self.clip is not None:
            return float(self.clip[0]), float(self.clip[1])
        return None

    def draw(self, rng: np.random.Generator) -> float:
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
    gears: tuple[GearInt, ...] | None = Field(default=None, description="the initial gears (with speeds_kmh: all pairs)")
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
        if not _NAME.match(self.name):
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
        """(gear, speed) pairs; None keeps the scenario's own value."""
        if self.points is not None:
            return [(int(g), float(v)) for g, v in self.points]
        gears = list(self.gears) if self.gears is not None else [None]
        speeds = list(self.speeds_kmh) if self.speeds_kmh is not None else [None]
        return [(g, None if v is None else float(v)) for g in gears for v in speeds]


# --------------------------------------------------------------------------
# Campaign
# --------------------------------------------------------------------------


class Campaign(SpecDocument):
    """A validated, immutable campaign spec (see the module docstring)."""

    campaign: CampaignMeta = Field(description="the [campaign] table (name, description, seed, vehicle, requirements)")
    controllers: dict[Str, ControllerSpec] = Field(  # type: ignore[valid-type]
        description='the [controllers] table: name = "open_loop" | "gains.json" | { kind = "damper", gain = K }')
    scenarios: dict[Str, ScenarioEntry] = Field(description="the [scenarios.NAME] tables")
    sweep: Annotated[tuple[Sweep, ...], Field(min_length=1)] = Field(description="the [[sweep]] blocks")

    # resolved by load_campaign / resolve()
    _vehicle: Vehicle | None = PrivateAttr(default=None)
    _scenario_specs: dict[str, Scenario] = PrivateAttr(default_factory=dict)
    _gains: dict[str, dict] = PrivateAttr(default_factory=dict)
    _requirement_paths: tuple[Path, ...] = PrivateAttr(default=())
    _plans: dict[str, dict] = PrivateAttr(default_factory=dict)   # scenario name -> {"path", "kind", "t_start"}

    @model_validator(mode="after")
    def _cross(self) -> Campaign:
        if not self.controllers:
            raise problem("must name at least one controller", 'add e.g. open_loop = "open_loop" to [controllers]',
                          got=_Raw("an empty table"), key="controllers")
        if not self.scenarios:
            raise problem("must name at least one scenario", 'add a [scenarios.NAME] table with file = "tip_in_2nd"',
                          got=_Raw("an empty table"), key="scenarios")
        for name in list(self.controllers) + list(self.scenarios):
            if not _NAME.match(name):
                where = "controllers" if name in self.controllers else "scenarios"
                raise problem("must be a plain name (letters, digits, _ and -)",
                              "rename it with letters, digits, _ and - only (it is part of case ids)",
                              got=name, key=(where, name))
        seen: set[str] = set()
        for i, sw in enumerate(self.sweep):
            if sw.name in seen:
                raise problem("repeats an earlier sweep name", "give every [[sweep]] its own name",
                              got=sw.name, key=(i, "name"))
            seen.add(sw.name)
            for j, c in enumerate(sw.controllers):
                if c not in self.controllers:
                    raise problem("is not a controller of [controllers]",
                                  f"use one of {', '.join(self.controllers)} or add it to [controllers]",
                                  got=c, key=("sweep", i, "controllers", j))
            for j, s in enumerate(sw.scenarios):
                if s not in self.scenarios:
                    raise problem("is not a scenario of [scenarios]",
                                  f"use one of {', '.join(self.scenarios)} or add a [scenarios.{s}] table",
                                  got=s, key=("sweep", i, "scenarios", j))
        return self

    # -- shortcuts ---------------------------------------------------------

    @property
    def name(self) -> str:
        return self.campaign.name

    @property
    def seed(self) -> int:
        return self.campaign.seed

    @property
    def vehicle(self) -> Vehicle:
        if self._vehicle is None:
            raise RuntimeError("campaign not resolved: use load_campaign() or Campaign.resolve()")
        return self._vehicle

    @property
    def scenario_specs(self) -> dict[str, Scenario]:
        return self._scenario_specs

    @property
    def gains(self) -> dict[str, dict]:
        """Gain-file contents by controller name."""
        return self._gains

    @property
    def requirement_paths(self) -> tuple[Path, ...]:
        return self._requirement_paths

    @property
    def plans(self) -> dict[str, dict]:
        """The scenarios that replay a shift / launch plan: name -> {"path", "kind", "name", "t_start"}."""
        return self._plans

    # -- resolution (files the campaign refers to) ---------------------------

    def resolve(self) -> Campaign:
        """Load and check everything the campaign refers to; SpecError naming the key on any problem."""
        file = self.source
        base = Path(file).parent if file != "<memory>" else Path.cwd()
        root = repo_root()
        # vehicle
        vkey = "campaign.vehicle"
        if self.campaign.vehicle == "default":
            if root is None:
                raise spec_error(file, vkey, "cannot locate the repository for the default vehicle", "default",
                                 "give the path of a vehicle spec, or set DRIVESYNTH_ROOT")
            vpath = root / DEFAULT_VEHICLE_REL
        else:
            vpath = _find_file(self.campaign.vehicle, base, root)
            if vpath is None:
                raise spec_error(file, vkey, "file not found", self.campaign.vehicle,
                                 'give "default" or the path of a vehicle spec .toml (relative to the campaign '
                                 "file or the repository)")
        self._vehicle = load_vehicle(vpath)
        veh = self._vehicle
        # requirements
        paths = []
        for i, r in enumerate(self.campaign.requirements):
            p = _find_requirements(r, base, root)
            if p is None:
                known = sorted(q.stem for q in (root / REQUIREMENTS_REL).glob("*.toml")) if root else []
                raise spec_error(file, f"campaign.requirements[{i}]", "no such requirements file or name", r,
                                 f"give a path to a .toml file or one of the names in specs/requirements/: "
                                 f"{', '.join(known) or '(none found)'}")
            paths.append(p)
        self._requirement_paths = tuple(paths)
        # controllers: gain files
        for name, c in self.controllers.items():
            if isinstance(c, GainFile):
                self._gains[name] = _load_gain_file(c.file, base, root, file, f"controllers.{name}", veh)
        # scenarios
        for name, entry in self.scenarios.items():
            key = f"scenarios.{name}"
            if entry.file is not None:
                p = _find_file(entry.file, base, root)
                if p is None:
                    try:
                        p = scenario_path(entry.file)
                    except SpecError:
                        known = ", ".join(sorted(q.stem for q in (root / "specs" / "scenarios").glob("*.toml"))) \
                            if root else "(none found)"
                        raise spec_error(file, f"{key}.file", "no such scenario file or scenario name", entry.file,
                                         f"give a path to a scenario .toml or one of the names in specs/scenarios/: "
                                         f"{known}") from None
                data = read_toml(p)
                scen = Scenario.from_dict(data, source=p)
            elif entry.plan is not None:
                g = _load_gain_file(entry.plan, base, root, file, f"{key}.plan", veh)
                if g.get("kind") not in PLAN_KINDS:
                    what = g.get("kind") or "plain state-space"
                    raise spec_error(file, f"{key}.plan", f"is a {what} gain file, not a plan", entry.plan,
                                     "give a shift or launch gain file (drivesynth design shift | launch)")
                # the replay scenario is the plan's own schedule (the synthesis layer owns its format)

                try:
                    sd = scenario_dict(g, name=f"plan_{g['name']}")
                    t_start = float(g["plan"]["t_start"])
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    raise spec_error(file, f"{key}.plan", f"gain file {g['_path']} has no usable plan "
                                     f"({type(exc).__name__}: {exc})", entry.plan,
                                     f"re-run drivesynth design {g['kind']}") from None
                scen = Scenario.from_dict(sd, source=f"{file}: {key}.plan ({g['_path']})")
                self._plans[name] = {"path": str(Path(g["_path"]).resolve()), "kind": g["kind"],
                                     "name": g["name"], "t_start": t_start}
            else:
                scen = Scenario.from_dict(entry.spec, source=f"{file}: {key}.spec")
            if entry.events is not None:
                for j, t in enumerate(entry.events):
                    if not t < scen.duration:
                        raise spec_error(file, f"{key}.events[{j}]", f"is not inside the scenario's duration "
                                         f"({fmt_value(scen.duration)} s)", t,
                                         "give event times between 0 and the scenario duration")
            # the scenario must fit the vehicle as it stands
            scen.apply_to(veh)
            self._scenario_specs[name] = scen
        # sweeps
        for i, sw in enumerate(self.sweep):
            self._check_sweep(i, sw, file)
        return self

    def _check_sweep(self, i: int, sw: Sweep, file: str) -> None:
        veh = self.vehicle
        pre = f"sweep[{i}]"
        # parameter names and ranges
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
        # a plan's controller plays its own plan: it runs on that plan's scenario only
        for j, c in enumerate(sw.controllers):
            g = self._gains.get(c)
            if g is None or g.get("kind") not in PLAN_KINDS:
                continue
            for name in sw.scenarios:
                if self._plans.get(name, {}).get("path") != str(Path(g["_path"]).resolve()):
                    raise spec_error(file, f"{pre}.controllers[{j}]",
                                     f"is the {g['kind']} plan {Path(g['_path']).name}, which plays its own schedule "
                                     f"and cannot run scenario {name}", c,
                                     f'add a [scenarios.NAME] table with plan = "{self.controllers[c].file}" '
                                     "and give this sweep that scenario only")
        # operating points
        for name in sw.scenarios:
            scen = self._scenario_specs[name]
            gear_table = isinstance(scen.inputs.gear, InputTable)
            for j, (g, v) in enumerate(sw.operating_points()):
                key = f"{pre}.points[{j}]" if sw.points is not None else f"{pre}.gears"
                if name in self._plans and (g is not None or v is not None):
                    if sw.points is None:
                        key = f"{pre}.gears" if g is not None else f"{pre}.speeds_kmh"
                    raise spec_error(file, key, f"moves scenario {name} off its plan's condition (gear "
                                     f"{scen.initial.gear}, {fmt_value(scen.initial.speed_kmh)} km/h)", [g, v],
                                     "remove gears and speeds from this sweep: a plan is designed for one "
                                     "condition (design it again for another: drivesynth design shift)")
                if g is not None and gear_table:
                    raise spec_error(file, key, f"sets the gear, but scenario {name} changes gear (a gear table)",
                                     g, f"remove the gears from this sweep or move {name} to a sweep without them")
                gear = scen.initial.gear if g is None else g
                speed = scen.initial.speed_kmh if v is None else v
                if scen.initial.clutch == "close" and gear != 0:
                    w = veh.gear_ratio(gear) * veh.gearbox.tau_diff * speed / 3.6 / veh.tire.R_eff
                    if not veh.engine.idle_speed <= w <= veh.engine.max_speed:
                        raise spec_error(
                            file, key if sw.points is not None else f"{pre}.speeds_kmh",
                            f"gear {gear} at {fmt_value(speed)} km/h puts the engine at {w:.4g} rad/s, outside "
                            f"idle {veh.engine.idle_speed:g} to max {veh.engine.max_speed:g} rad/s (scenario {name})",
                            [gear, speed], "choose a speed in that gear that keeps the engine between idle and "
                            "its maximum speed")
                elif v is not None and scen.initial.clutch != "close":
                    raise spec_error(file, key if sw.points is not None else f"{pre}.speeds_kmh",
                                     f"sets the initial speed, but scenario {name} starts with the clutch "
                                     f"{scen.initial.clutch}", v,
                                     "remove the speeds for scenarios that start with an open or slipping clutch")
        # controllers against the scenarios' sample time
        for c in sw.controllers:
            if c in self._gains:
                dt = float(self._gains[c]["dt"])
                for name in sw.scenarios:
                    sdt = self._scenario_specs[name].dt
                    if abs(dt - sdt) > 1e-12:
                        raise spec_error(file, f"controllers.{c}", f"gain file dt = {dt:g} s differs from scenario "
                                         f"{name}'s dt = {sdt:g} s", dt,
                                         "design the controller at the scenario's sample time or use other scenarios")


def _is_relative(spec: Any) -> bool:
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
    """``nominal * factor`` for a number or (entrywise) a list."""
    if isinstance(nominal, (list, tuple)):
        return [scale_value(x, factor) for x in nominal]
    return float(nominal) * float(factor)


def _get_dotted(data: dict, key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        node = node[part]
    return node


def nominal_value(vehicle: Vehicle, key: str) -> Any:
    """The nominal value of a dotted vehicle key (a number or a list)."""
    return _get_dotted(vehicle.model_dump(mode="json"), key)


def _find_file(name: str, base: Path, root: Path | None) -> Path | None:
    """``name`` as an absolute path, else relative to the campaign's folder, else to the repository."""
    p = Path(name)
    cands = [p] if p.is_absolute() else [base / p] + ([root / p] if root is not None else [])
    return next((c for c in cands if c.is_file()), None)


def _find_requirements(name: str, base: Path, root: Path | None) -> Path | None:
    p = _find_file(name, base, root)
    if p is not None:
        return p
    if root is not None and "/" not in name and os.sep not in name:
        stem = name[:-5] if name.endswith(".toml") else name
        c = root / REQUIREMENTS_REL / f"{stem}.toml"
        if c.is_file():
            return c
    return None


def _load_gain_file(name: str, base: Path, root: Path | None, file: str, key: str, vehicle: Vehicle) -> dict:
    """A gain file, in one of two forms.

    * The synthesis gain files (``drivesynth.synth.gains``, ``"format":
      "drivesynth-gains/1"``): checked here for the format, ``kind``, ``dt`` and
      that it was designed for the campaign's vehicle (its spec hash); the
      controller is built by ``drivesynth.synth.gains.load_controller`` when a
      case runs.
    * A plain discrete state-space law (no ``format`` key): ``A, B, C, D``
      (lists of rows, or stacks of 7 for a gear-scheduled law; inputs v =
      [omega_e, omega_vehicle, T_e_demand]), ``dt`` in s and optionally ``E``,
      ``u_min``, ``u_max``, ``x0``, ``name``, ``ref_names``; extra keys are kept.
    """
    p = _find_file(name, base, root)
    if p is None:
        raise spec_error(file, key, "gain file not found", name,
                         'give the path of a gain .json file (relative to the campaign file or the repository), '
                         '"open_loop", or an inline { kind = "damper", gain = K }')
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise spec_error(file, key, f"gain file {p} is not readable JSON ({type(exc).__name__})", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)") from None
    if not isinstance(data, dict):
        raise spec_error(file, key, f"gain file {p} is not a JSON object", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)")
    if "format" in data:
        _check_design_gains(data, p, file, key, name, vehicle)
    else:
        missing = [k for k in GAIN_FILE_KEYS if k not in data]
        if missing:
            raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name,
                             "give the discrete state-space matrices A, B, C, D and the sample time dt, "
                             f'or a design\'s gain file ("format": "{GAINS_FORMAT}")')
        try:
            _check_state_space(data)
        except (ValueError, TypeError) as exc:
            raise spec_error(file, key, f"gain file {p} has inconsistent matrices ({exc})", name,
                             "A is n x n, B n x 3, C 1 x n, D 1 x 3 (inputs omega_e, omega_vehicle, T_e demand), "
                             "dt > 0, all finite") from None
    data = dict(data)
    data["_path"] = str(p)
    return data


def _check_design_gains(data: dict, p: Path, file: str, key: str, name: str, vehicle: Vehicle) -> None:
    if data["format"] != GAINS_FORMAT:
        raise spec_error(file, key, f"gain file {p} has an unsupported format", data["format"],
                         f'use a "{GAINS_FORMAT}" file (re-run the design)')
    missing = [k for k in ("kind", "name", "vehicle", "dt") if k not in data]
    if missing:
        raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name, "re-run the design")
    dt = data["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise spec_error(file, key, f"gain file {p} has dt = {dt!r}", name, "re-run the design")
    want = data["vehicle"].get("spec_hash") if isinstance(data["vehicle"], dict) else None
    if want != vehicle.spec_hash:
        raise spec_error(file, key, f"gain file {p} was designed for another vehicle (spec hash "
                         f"{str(want)[:12]}, the campaign's is {vehicle.spec_hash[:12]})", name,
                         "re-run the design for the campaign's vehicle, or set campaign.vehicle to the vehicle "
                         "it was designed for (the sweeps vary the plant around it)")


def _check_state_space(data: dict) -> None:
    """Shapes and values of a discrete state-space controller (numpy only: the spec layer runs nothing).

    Each matrix is one matrix for every gear or a stack of 7, one per gear -1..5
    (a gear-scheduled controller); v = [omega_e, omega_vehicle, references...]
    with the references named by ``ref_names`` (default one: the T_e demand).
    """
    nv = 2 + len(data.get("ref_names", ("T_e_demand",)))
    A = np.asarray(data["A"], float)
    n = A.shape[-1] if A.size else 0

    def fit(key, shape):
        M = np.asarray(data[key], float)
        if M.size == 0 and 0 in shape:
            return M
        if M.shape == (N_GEARS,) + shape or M.size == int(np.prod(shape)):
            return M.reshape((-1,) + shape) if M.ndim > len(shape) else M.reshape(shape)
        raise ValueError(f"{key} has shape {list(M.shape)}, expected {list(shape)} or {[N_GEARS, *shape]}")

    mats = [fit("A", (n, n)), fit("B", (n, nv)), fit("C", (1, n)), fit("D", (1, nv))]
    if "E" in data:
        mats.append(fit("E", (n,)))
    dt = float(data["dt"])
    if not all(np.all(np.isfinite(m)) for m in mats) or not (math.isfinite(dt) and dt > 0):
        raise ValueError("non-finite entries or dt <= 0")
    if "u_max_curve" in data:
        c = data["u_max_curve"]
        w, T = (np.asarray(x, float).ravel() for x in c) if isinstance(c, (list, tuple)) and len(c) == 2 else ((), ())
        if not (np.size(w) >= 1 and np.size(w) == np.size(T) and np.all(np.diff(w) > 0)
                and np.all(np.isfinite(w)) and np.all(np.isfinite(T))):
            raise ValueError("u_max_curve must be [[speeds rad/s, increasing], [torques N m]] of equal length")


def load_campaign(path: str | os.PathLike[str]) -> Campaign:
    """Load, validate and resolve a campaign spec TOML file."""
    data = read_toml(path)
    if "campaign" not in data:
        kind = ("a vehicle spec" if "engine" in data else "a scenario spec" if "scenario" in data
                else "a requirements spec" if "requirements" in data else "not a campaign")
        raise spec_error(path, "campaign", f"missing key: this is {kind}", _Raw("no [campaign] table"),
                         "pass a campaign spec (with [campaign], [controllers], [scenarios.*], [[sweep]]), "
                         "e.g. verification/campaigns/ci.toml")
    return Campaign.from_dict(data, source=path).resolve()


def campaign_path(name: str | os.PathLike[str] | None = None) -> Path:
    """An existing file as is, or a bare name like ``"ci"`` resolved to
    ``verification/campaigns/ci.toml``; None gives ``default.toml``."""
    if name is None:
        name = "default"
    p = Path(name)
    if p.is_file():
        return p
    root = repo_root()
    s = str(name)
    known = "(none found)"
    if root is not None:
        if "/" not in s and os.sep not in s:
            stem = s[:-5] if s.endswith(".toml") else s
            c = root / CAMPAIGNS_REL / f"{stem}.toml"
            if c.is_file():
                return c
        known = ", ".join(sorted(q.stem for q in (root / CAMPAIGNS_REL).glob("*.toml"))) or known
    raise spec_error(s, "(file)", "no such campaign file or campaign name", _Raw(str(p.absolute())),
                     f"give an existing .toml path or one of the names in verification/campaigns/: {known}")


__all__ = [
    "CONTROLLER_KINDS",
    "INPUT_PARAMETERS",
    "SCENARIO_CLASSES",
    "Campaign",
    "CampaignMeta",
    "Damper",
    "Distribution",
    "Factor",
    "GainFile",
    "OpenLoop",
    "ScenarioEntry",
    "Sensors",
    "Sweep",
    "campaign_path",
    "load_campaign",
    "nominal_value",
    "scale_value",
]
