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
  requirements select on), from a scenario file (``file = "tip_in_2nd"``),
  inline (``[scenarios.NAME.spec]`` with the tables of a scenario spec) or
  as the replay of a shift / launch plan (``plan = "controllers/gains/shift_default.json"``);
* ``[[sweep]]``: controllers x scenarios x operating points (gear, initial
  speed) x parameter grid x Monte Carlo draws, with sensor noise,
  quantisation and actuator delay;
* ``[falsify]`` (optional): the worst-case search ``drivesynth verify`` runs
  beside the sampled cases (runs per closed-loop target, method, seed) and the
  counterexample campaigns it replays every time (``replay``: files or
  folders of them).

Validation follows the vehicle and scenario specs: pydantic with unknown keys
forbidden and one-line :class:`~drivesynth.base.errors.SpecError` messages
``<file>: <dotted.key>: <what> (got <value>); fix: <how>``.  Everything that
needs another file (the vehicle, the scenario files, gain files, parameter
names checked against the vehicle spec, gears and speeds against the engine
speed range) is checked by :func:`load_campaign` before anything runs.

The pieces live in their own modules and are re-exported here:
:mod:`drivesynth.spec.controllers` (the [controllers] table and the gain-file
checks), :mod:`drivesynth.spec.sweep` (the [[sweep]] blocks) and
:mod:`drivesynth.spec.names` (plain names, where files are found).
The expansion into cases (seeds, draws) is in :mod:`drivesynth.verify.cases`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, PrivateAttr, model_validator

from drivesynth.base.errors import SpecError
from drivesynth.spec.common import (
    Int,
    NonNeg,
    SpecDocument,
    SpecModel,
    Str,
    _Raw,
    fmt_value,
    forbid_unknown,
    problem,
    read_toml,
    spec_error,
)
from drivesynth.spec.controllers import (
    CONTROLLER_KINDS,
    GAIN_FILE_KEYS,
    PLAN_KINDS,
    ControllerSpec,
    Damper,
    GainFile,
    OpenLoop,
    load_gain_file,
    resolve_damper,
)
from drivesynth.spec.gears import check_gear, check_per_gear
from drivesynth.spec.names import (
    CAMPAIGNS_REL,
    PLAIN_NAME,
    REQUIREMENTS_REL,
    SCENARIOS_REL,
    VEHICLES_REL,
    campaign_path,
    find_file,
    find_named,
    find_requirements,
    not_found,
)
from drivesynth.spec.plan import scenario_dict
from drivesynth.spec.project import search_roots
from drivesynth.spec.scenario import InputTable, Scenario, scenario_path
from drivesynth.spec.sweep import (
    INPUT_PARAMETERS,
    PEDAL_PARAMETERS,
    Distribution,
    Factor,
    GridValues,
    Sensors,
    Sweep,
    apply_inputs,
    check_sweep_parameters,
    nominal_value,
    range_ends,
    scale_value,
)
from drivesynth.spec.vehicle import Vehicle, load_vehicle

__all__ = [
    # the campaign document (this module)
    "SCENARIO_CLASSES",
    "Campaign",
    "CampaignMeta",
    "FalsifySettings",
    "SEARCH_METHODS",
    "ScenarioClass",
    "ScenarioEntry",
    "load_campaign",
    # re-exported from drivesynth.spec.controllers
    "CONTROLLER_KINDS",
    "GAIN_FILE_KEYS",
    "PLAN_KINDS",
    "ControllerSpec",
    "Damper",
    "GainFile",
    "OpenLoop",
    # re-exported from drivesynth.spec.sweep
    "INPUT_PARAMETERS",
    "Distribution",
    "Factor",
    "GridValues",
    "Sensors",
    "Sweep",
    "nominal_value",
    "scale_value",
    # re-exported from drivesynth.spec.names and drivesynth.spec.common
    "CAMPAIGNS_REL",
    "REQUIREMENTS_REL",
    "campaign_path",
    "forbid_unknown",
]

#: Scenario classes a requirement can select.
SCENARIO_CLASSES = (
    "tip_in", "tip_out", "tip_out_tip_in", "launch", "upshift", "downshift",
    "slope_start", "brake", "other",
)
ScenarioClass = Literal[
    "tip_in", "tip_out", "tip_out_tip_in", "launch", "upshift", "downshift",
    "slope_start", "brake", "other",
]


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
    requirements: Annotated[tuple[Str, ...], Field(min_length=1)] = Field(
        default=("default",),
        description="the requirement files: names in specs/requirements/ or paths to .toml files")
    # "exact": the exponential path (exact per mode between guards), "fast": the Dormand-Prince kernel
    # (docs/model.md, "Numerical method")
    method: Literal["exact", "fast"] = Field(default="exact", description="the H_M integrator of every case")

    @model_validator(mode="after")
    def _cross(self) -> CampaignMeta:
        if not PLAIN_NAME.match(self.name):
            raise problem("must be a plain name (letters, digits, _ and -)",
                          "rename the campaign with letters, digits, _ and - only (it names the report folder)",
                          got=self.name, key="name")
        return self


# --------------------------------------------------------------------------
# [scenarios.NAME]
# --------------------------------------------------------------------------


class ScenarioEntry(SpecModel):
    """[scenarios.NAME]: a scenario file, an inline scenario or a plan's replay scenario, with its class."""

    model_config = SpecModel.model_config | {"populate_by_name": True}

    file: Str | None = Field(
        default=None, description="a scenario name in specs/scenarios/ or a path to a scenario .toml")
    spec: dict[Str, Any] | None = Field(
        default=None,
        description="an inline scenario: the [scenario], [initial] and [inputs] tables of a scenario spec")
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
# [falsify]
# --------------------------------------------------------------------------

#: The worst-case search methods (:mod:`drivesynth.verify.falsify`): uniform random sampling (the baseline),
#: scipy's differential evolution, CMA-ES.
SEARCH_METHODS = ("random", "de", "cma")


class FalsifySettings(SpecModel):
    """[falsify]: the worst-case search of every closed-loop target, run by ``drivesynth verify``."""

    budget: Annotated[Int, Field(ge=1, le=100000)] = Field(
        description="the simulated runs per closed-loop target (controller, scenario, gear of a sweep)")
    method: Literal["random", "de", "cma"] = Field(
        default="cma", description="the search method: random (the baseline), de or cma")
    seed: Annotated[Int, Field(ge=0)] | None = Field(
        default=None, description="the search seed (default: the campaign's seed)")
    replay: tuple[Str, ...] = Field(
        default=(), description="counterexample campaign files, or folders of them, that every run replays "
                                "(relative to the campaign file, the project or the shipped defaults)")

    @model_validator(mode="before")
    @classmethod
    def _keys(cls, v: Any) -> Any:
        forbid_unknown(v, cls, "the [falsify] table")
        return v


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
    falsify: FalsifySettings | None = Field(
        default=None, description="the [falsify] table: the worst-case search verify runs beside the sampled cases")

    # resolved by load_campaign / resolve()
    _vehicle: Vehicle | None = PrivateAttr(default=None)
    _scenario_specs: dict[str, Scenario] = PrivateAttr(default_factory=dict)
    _gains: dict[str, dict] = PrivateAttr(default_factory=dict)
    _requirement_paths: tuple[Path, ...] = PrivateAttr(default=())
    _plans: dict[str, dict] = PrivateAttr(default_factory=dict)   # scenario name -> {"path", "kind", "name", "t_start"}
    _replay_paths: tuple[Path, ...] = PrivateAttr(default=())

    @model_validator(mode="after")
    def _cross(self) -> Campaign:
        if not self.controllers:
            raise problem("must name at least one controller", 'add e.g. open_loop = "open_loop" to [controllers]',
                          got=_Raw("an empty table"), key="controllers")
        if not self.scenarios:
            raise problem("must name at least one scenario", 'add a [scenarios.NAME] table with file = "tip_in_2nd"',
                          got=_Raw("an empty table"), key="scenarios")
        for name in list(self.controllers) + list(self.scenarios):
            if not PLAIN_NAME.match(name):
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
        """The campaign name."""
        return self.campaign.name

    @property
    def seed(self) -> int:
        """The master seed."""
        return self.campaign.seed

    @property
    def vehicle(self) -> Vehicle:
        """The campaign's vehicle (RuntimeError before :meth:`resolve`)."""
        if self._vehicle is None:
            raise RuntimeError("campaign not resolved: use load_campaign() or Campaign.resolve()")
        return self._vehicle

    @property
    def scenario_specs(self) -> dict[str, Scenario]:
        """The resolved scenarios by name."""
        return self._scenario_specs

    @property
    def gains(self) -> dict[str, dict]:
        """Gain-file contents by controller name (``dt`` in s; ``"_path"``: the file read)."""
        return self._gains

    @property
    def requirement_paths(self) -> tuple[Path, ...]:
        """The requirement files, in the order of ``campaign.requirements``."""
        return self._requirement_paths

    @property
    def plans(self) -> dict[str, dict]:
        """The scenarios that replay a shift / launch plan: name -> {"path", "kind", "name", "t_start" (s)}."""
        return self._plans

    @property
    def replay_paths(self) -> tuple[Path, ...]:
        """The counterexample campaign files of ``[falsify].replay`` (folders expanded, sorted)."""
        return self._replay_paths

    # -- resolution (files the campaign refers to) ---------------------------

    def resolve(self) -> Campaign:
        """Load and check everything the campaign refers to.

        In this order: the vehicle, the requirement files, the controllers' gain files (and a damper's
        torque limits stated relative to the engine, resolved against the vehicle), the scenarios (each
        resolved against the vehicle, :meth:`Scenario.for_vehicle`, and checked against it), then every
        sweep (:meth:`_check_sweep`).  Every consumer of the campaign sees SI numbers.

        Returns
        -------
        Campaign
            ``self``, resolved (:attr:`vehicle`, :attr:`scenario_specs`, :attr:`gains`,
            :attr:`requirement_paths` and :attr:`plans` filled in).

        Raises
        ------
        SpecError
            Naming the key of the first problem.
        """
        file = self.source
        base = Path(file).parent if file != "<memory>" else Path.cwd()
        roots = search_roots()
        self._vehicle = self._resolve_vehicle(file, base, roots)
        self._requirement_paths = self._resolve_requirements(file, base, roots)
        for name, c in self.controllers.items():
            if isinstance(c, GainFile):
                self._gains[name] = load_gain_file(c.file, base, roots, file, f"controllers.{name}", self._vehicle)
            elif isinstance(c, Damper):   # torque limits relative to the engine: SI numbers of the campaign's car
                self.controllers[name] = resolve_damper(c, self._vehicle, file, f"controllers.{name}")
                check_per_gear(c.gain, self._vehicle, file, f"controllers.{name}.gain", "gain")
        self._hash = None
        for name, entry in self.scenarios.items():
            self._scenario_specs[name] = self._resolve_scenario(name, entry, file, base, roots)
        for i, sw in enumerate(self.sweep):
            self._check_sweep(i, sw, file)
        if self.falsify is not None:
            self._replay_paths = self._resolve_replay(file, base, roots)
        return self

    def _resolve_replay(self, file: str, base: Path, roots: Sequence[Path]) -> tuple[Path, ...]:
        """The files of ``[falsify].replay``: each a campaign file or a folder of them (every ``*.toml``)."""
        out: list[Path] = []
        for i, name in enumerate(self.falsify.replay):
            p = Path(name)
            cands = [p] if p.is_absolute() else [base / p, *(r / p for r in roots)]
            hit = next((c for c in cands if c.exists()), None)
            if hit is None:
                where, fix = not_found(name, base, roots, "counterexample campaign")
                raise spec_error(file, f"falsify.replay[{i}]", f"no such file or folder; {where}", name,
                                 f"give a counterexample campaign file or a folder of them; {fix}")
            if hit.is_dir():
                out += sorted(q.resolve() for q in hit.glob("*.toml"))
            else:
                out.append(hit.resolve())
        return tuple(dict.fromkeys(out))

    def _resolve_vehicle(self, file: str, base: Path, roots: Sequence[Path]) -> Vehicle:
        """The vehicle of ``campaign.vehicle``: a vehicle name (specs/vehicles/NAME.toml) or a vehicle spec file."""
        vkey = "campaign.vehicle"
        v = self.campaign.vehicle
        vpath = find_file(v, base, roots) or find_named(v, VEHICLES_REL, roots)
        if vpath is None:
            where, fix = not_found(v, base, roots, "vehicle", VEHICLES_REL)
            raise spec_error(file, vkey, f"file not found; {where}", v,
                             f"give a vehicle name or the path of a vehicle spec .toml; {fix}")
        return load_vehicle(vpath)

    def _resolve_requirements(self, file: str, base: Path, roots: Sequence[Path]) -> tuple[Path, ...]:
        """The files of ``campaign.requirements`` (paths or names in specs/requirements/)."""
        paths = []
        for i, r in enumerate(self.campaign.requirements):
            p = find_requirements(r, base, roots)
            if p is None:
                where, fix = not_found(r, base, roots, "requirements", REQUIREMENTS_REL)
                raise spec_error(file, f"campaign.requirements[{i}]", f"no such requirements file or name; {where}",
                                 r, fix)
            paths.append(p)
        return tuple(paths)

    def _resolve_scenario(self, name: str, entry: ScenarioEntry, file: str, base: Path,
                          roots: Sequence[Path]) -> Scenario:
        """The scenario of ``[scenarios.NAME]`` (a file, a plan or inline), checked against the vehicle.

        A plan's scenario is also recorded in :attr:`plans`.
        """
        key = f"scenarios.{name}"
        if entry.file is not None:
            scen = _scenario_from_file(entry.file, key, file, base, roots)
        elif entry.plan is not None:
            scen, plan = _scenario_from_plan(entry.plan, key, file, base, roots, self.vehicle)
            self._plans[name] = plan
        else:
            scen = Scenario.from_dict(entry.spec, source=f"{file}: {key}.spec")
        if entry.events is not None:
            _check_events(entry.events, scen, key, file)
        # the scenario must fit the vehicle as it stands; its relative inputs become the campaign car's numbers
        return scen.for_vehicle(self.vehicle)

    def _check_sweep(self, i: int, sw: Sweep, file: str) -> None:
        """Check one sweep against the resolved vehicle, scenarios and gain files.

        In this order: the parameter names and ranges (:func:`~drivesynth.spec.sweep.check_sweep_parameters`),
        plan controllers on their own plan's scenario only, the operating points, the sample times.
        """
        pre = f"sweep[{i}]"
        check_sweep_parameters(sw, pre, file, self.vehicle)
        self._check_pedal_parameters(sw, pre, file)
        self._check_plan_controllers(sw, pre, file)
        self._check_operating_points(sw, pre, file)
        self._check_sample_times(sw, file)

    def _check_pedal_parameters(self, sw: Sweep, pre: str, file: str) -> None:
        """The T_e-table parameters (``inputs.pedal_step`` / ``pedal_time``) on each scenario of the sweep.

        A plan's T_e is its feedforward, not a driver's pedal: not varied.  A scenario without a T_e table
        has no pedal step to vary.  At both ends of the range the scenario must stay valid (table times
        increasing, inside the scenario).
        """
        for part, table in (("grid", sw.grid), ("random", sw.random), ("search", sw.search)):
            for key, spec in table.items():
                if key not in PEDAL_PARAMETERS:
                    continue
                shown = f"{pre}.{part}.{key}"
                for name in sw.scenarios:
                    scen = self._scenario_specs[name]
                    if name in self._plans:
                        raise spec_error(file, shown, f"varies the T_e of scenario {name}, a plan's feedforward",
                                         key, "vary the pedal only on driver scenarios (tip-in, tip-out)")
                    if not isinstance(scen.inputs.T_e, InputTable):
                        raise spec_error(file, shown, f"needs a T_e table, and scenario {name} has a constant "
                                         "T_e (no pedal step)", key, "remove it, or give the scenario a T_e table")
                    for v in range_ends(spec, None, key):
                        d = apply_inputs(scen.model_dump(mode="json"), {key: v})
                        try:
                            Scenario.from_dict(d, source=f"{file}: {shown} = {fmt_value(v)} on {name}")
                        except SpecError as exc:
                            raise spec_error(file, shown, f"= {fmt_value(v)} makes scenario {name} invalid "
                                             f"({str(exc).splitlines()[0]})", v,
                                             "narrow the range so that every T_e step stays inside the "
                                             "scenario and its table times increasing") from None

    def _check_plan_controllers(self, sw: Sweep, pre: str, file: str) -> None:
        """A plan's controller plays its own plan: it runs on that plan's scenario only."""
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

    def _check_operating_points(self, sw: Sweep, pre: str, file: str) -> None:
        """Each operating point against each scenario of the sweep.

        Every gear is one of the vehicle's (-1, 0, 1..N: a gear beyond its top gear is an error); a plan's
        scenario keeps its own condition; a gear table keeps its gears; with a closed clutch the engine
        speed (rad/s) of gear and speed must lie between idle and the maximum speed; an initial speed
        needs a closed clutch.
        """
        veh = self.vehicle
        if sw.points is not None:      # every gear a gear of the vehicle (-1, 0, 1..N)
            for j, (g, _) in enumerate(sw.points):
                check_gear(g, veh, file, f"{pre}.points[{j}]")
        for j, g in enumerate(sw.gears or ()):
            check_gear(g, veh, file, f"{pre}.gears[{j}]")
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

    def _check_sample_times(self, sw: Sweep, file: str) -> None:
        """The sample time (s) of each gain-file controller equals that of each scenario it runs."""
        for c in sw.controllers:
            if c in self._gains:
                dt = float(self._gains[c]["dt"])
                for name in sw.scenarios:
                    sdt = self._scenario_specs[name].dt
                    if abs(dt - sdt) > 1e-12:
                        raise spec_error(file, f"controllers.{c}", f"gain file dt = {dt:g} s differs from scenario "
                                         f"{name}'s dt = {sdt:g} s", dt,
                                         "design the controller at the scenario's sample time or use other scenarios")


# --------------------------------------------------------------------------
# Resolving one scenario entry
# --------------------------------------------------------------------------


def _scenario_from_file(name: str, key: str, file: str, base: Path, roots: Sequence[Path]) -> Scenario:
    """``file = NAME``: a scenario file path, or a bare name in specs/scenarios/."""
    p = find_file(name, base, roots)
    if p is None:
        try:
            p = scenario_path(name)
        except SpecError:
            where, fix = not_found(name, base, roots, "scenario", SCENARIOS_REL)
            raise spec_error(file, f"{key}.file", f"no such scenario file or scenario name; {where}", name,
                             fix) from None
    data = read_toml(p)
    return Scenario.from_dict(data, source=p)


def _scenario_from_plan(name: str, key: str, file: str, base: Path, roots: Sequence[Path],
                        veh: Vehicle) -> tuple[Scenario, dict]:
    """``plan = FILE``: the replay scenario of a shift / launch gain file, and its plan record
    ``{"path", "kind", "name", "t_start"}`` (``t_start`` in s)."""
    g = load_gain_file(name, base, roots, file, f"{key}.plan", veh)
    if g.get("kind") not in PLAN_KINDS:
        what = g.get("kind") or "plain state-space"
        raise spec_error(file, f"{key}.plan", f"is a {what} gain file, not a plan", name,
                         "give a shift or launch gain file (drivesynth design shift | launch)")
    # the replay scenario is the plan's own schedule (converted by drivesynth.spec.plan)
    try:
        sd = scenario_dict(g, name=f"plan_{g['name']}")
        t_start = float(g["plan"]["t_start"])
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise spec_error(file, f"{key}.plan", f"gain file {g['_path']} has no usable plan "
                         f"({type(exc).__name__}: {exc})", name,
                         f"re-run drivesynth design {g['kind']}") from None
    scen = Scenario.from_dict(sd, source=f"{file}: {key}.plan ({g['_path']})")
    plan = {"path": str(Path(g["_path"]).resolve()), "kind": g["kind"], "name": g["name"], "t_start": t_start}
    return scen, plan


def _check_events(events: tuple[float, ...], scen: Scenario, key: str, file: str) -> None:
    """Every event time (s) lies inside the scenario's duration."""
    for j, t in enumerate(events):
        if not t < scen.duration:
            raise spec_error(file, f"{key}.events[{j}]", f"is not inside the scenario's duration "
                             f"({fmt_value(scen.duration)} s)", t,
                             "give event times between 0 and the scenario duration")


# --------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------


def load_campaign(path: str | os.PathLike[str]) -> Campaign:
    """Load, validate and resolve a campaign spec TOML file.

    Parameters
    ----------
    path : str or path
        The campaign ``.toml`` file (see :func:`~drivesynth.spec.names.campaign_path` for bare names).

    Returns
    -------
    Campaign
        The validated campaign, resolved (:meth:`Campaign.resolve`).

    Raises
    ------
    SpecError
        A one-line message naming the file and key of the first problem.
    """
    data = read_toml(path)
    if "campaign" not in data:
        kind = ("a vehicle spec" if "engine" in data else "a scenario spec" if "scenario" in data
                else "a requirements spec" if "requirements" in data else "not a campaign")
        raise spec_error(path, "campaign", f"missing key: this is {kind}", _Raw("no [campaign] table"),
                         "pass a campaign spec (with [campaign], [controllers], [scenarios.*], [[sweep]]), "
                         "e.g. verification/campaigns/ci.toml")
    return Campaign.from_dict(data, source=path).resolve()
