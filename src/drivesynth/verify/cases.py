"""Campaign cases: the expansion of a campaign into seeded cases, and finding one of them.

Expansion (:func:`expand`) walks every ``[[sweep]]`` in order:

    scenario x operating point x grid point x draw  ->  a plant sample
    plant sample x controller                       ->  a case

Every plant sample gets a seed from ``numpy.random.SeedSequence(campaign
seed, spawn_key=(crc32(sweep name), sample index))``; its 63-bit integer
``seed`` is stored with the case.  From that seed two independent streams
are spawned: stream 0 draws the Monte Carlo parameters (in the order the
``random`` table lists them), stream 1 the sensor noise.  All controllers
of a sweep see the same plant samples and the same noise (common random
numbers), so their indices compare case by case.

A case carries everything needed to run it alone (:class:`Case`: scenario
name, gear, speed, the absolute parameter values, the seed, the sensor
settings, the event times); :mod:`drivesynth.verify.case_run` runs it, a
pure function of the case and the campaign's resolved context
(:class:`Context`: vehicle, scenarios, controllers).
"""

from __future__ import annotations

import itertools
import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError, SpecError
from drivesynth.spec.campaign import (
    INPUT_PARAMETERS,
    Campaign,
    Factor,
    GainFile,
    nominal_value,
    scale_value,
)
from drivesynth.spec.scenario import InputTable, Scenario
from drivesynth.spec.sweep import apply_inputs

#: Event detection from the scenario's inputs (when a scenario gives no events):
#: a T_e table segment changing by at least this much (N m) ...
EVENT_MIN_TE_STEP = 10.0
#: ... within at most this time (s) is a pedal step starting at the segment start;
EVENT_MAX_RAMP = 0.5
#: a T_brake change of at least this much (N m) within EVENT_MAX_RAMP is a brake event;
EVENT_MIN_BRAKE_STEP = 100.0
#: events closer than this (s) to an earlier one are merged into it,
EVENT_MERGE = 0.3
#: and events later than duration - EVENT_TAIL (s) are dropped (no window to judge).
EVENT_TAIL = 0.5


# --------------------------------------------------------------------------
# the case
# --------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """Everything that defines one run (picklable, JSON-able)."""

    index: int
    case_id: str
    sweep: str
    sample: int
    controller: str
    scenario: str
    scenario_class: str
    gear: int | None             # None: the scenario's own
    speed_kmh: float | None      # None: the scenario's own
    params: dict = field(default_factory=dict)   # dotted key -> absolute value (number or list)
    seed: int = 0
    sensors: dict = field(default_factory=dict)
    events: tuple = ()

    def to_json(self) -> dict:
        """The case as plain JSON-able data (``class`` for the scenario class)."""
        return {"index": self.index, "case_id": self.case_id, "sweep": self.sweep, "sample": self.sample,
                "controller": self.controller, "scenario": self.scenario, "class": self.scenario_class,
                "gear": self.gear, "speed_kmh": self.speed_kmh, "params": dict(self.params), "seed": self.seed,
                "sensors": dict(self.sensors), "events": list(self.events)}


@dataclass
class Context:
    """The campaign's resolved data that every case needs (sent once to each worker)."""

    vehicle: Any                      # Vehicle
    scenarios: dict                   # name -> Scenario
    controllers: dict                 # name -> controller spec dict (kind, ...)
    campaign_source: str = "<memory>"
    plan_starts: dict = field(default_factory=dict)   # scenario name -> the plan's t_start (plan = scenarios)
    method: str = "exact"             # the H_M integrator of every case ([campaign] method)

    @classmethod
    def of(cls, campaign: Campaign) -> Context:
        """The context of a resolved campaign (gain files loaded, controller specs as dicts).

        Parameters
        ----------
        campaign : Campaign

        Returns
        -------
        Context
        """
        ctrls = {}
        for name, c in campaign.controllers.items():
            if isinstance(c, GainFile):
                g = campaign.gains[name]
                ctrls[name] = {"kind": "gain_file", "file": g["_path"],
                               "gains": {k: v for k, v in g.items() if k != "_path"}}
            else:
                ctrls[name] = c.model_dump()
        starts = {name: p["t_start"] for name, p in campaign.plans.items()}
        return cls(campaign.vehicle, dict(campaign.scenario_specs), ctrls, campaign.source, starts,
                   campaign.campaign.method)


def _spawn_key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def sample_seed(campaign_seed: int, sweep_name: str, sample: int) -> int:
    """The 63-bit seed of one plant sample (see the module docstring).

    Parameters
    ----------
    campaign_seed : int
        The campaign's master seed.
    sweep_name : str
        The sweep (its crc32 is the first spawn key).
    sample : int
        The plant sample's index in the sweep.

    Returns
    -------
    int
    """
    ss = np.random.SeedSequence(int(campaign_seed), spawn_key=(_spawn_key(sweep_name), int(sample)))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def streams(seed: int) -> tuple[np.random.Generator, np.random.Generator]:
    """The two random streams of a case seed.

    Parameters
    ----------
    seed : int
        A case seed (:func:`sample_seed`).

    Returns
    -------
    (numpy.random.Generator, numpy.random.Generator)
        The parameter stream and the sensor-noise stream.
    """
    return (np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(0,))),
            np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(1,))))


def demand_events(scen: Scenario) -> tuple[float, ...]:
    """Pedal-step (and brake) event times from the scenario's T_e / T_brake tables.

    A T_e change of at least :data:`EVENT_MIN_TE_STEP` N m (T_brake: :data:`EVENT_MIN_BRAKE_STEP`) within
    :data:`EVENT_MAX_RAMP` s is an event; events closer than :data:`EVENT_MERGE` s to an earlier one are
    merged into it, and those in the last :data:`EVENT_TAIL` s dropped.

    Parameters
    ----------
    scen : Scenario

    Returns
    -------
    tuple of float
        Event times (s), sorted.
    """
    ev: list[float] = []
    for name, min_step in (("T_e", EVENT_MIN_TE_STEP), ("T_brake", EVENT_MIN_BRAKE_STEP)):
        sig = getattr(scen.inputs, name)
        if not isinstance(sig, InputTable):
            continue
        t, v = list(sig.t), list(sig.value)
        if sig.interp == "step":
            ev += [t[i] for i in range(1, len(t)) if abs(v[i] - v[i - 1]) >= min_step]
        else:
            ev += [t[i] for i in range(len(t) - 1)
                   if abs(v[i + 1] - v[i]) >= min_step and t[i + 1] - t[i] <= EVENT_MAX_RAMP]
    out: list[float] = []
    for e in sorted(ev):
        if e > scen.duration - EVENT_TAIL:
            continue
        if out and e - out[-1] < EVENT_MERGE:
            continue
        out.append(float(e))
    return tuple(out)


def modified_scenario(scen: Scenario, gear: int | None, speed: float | None, params: dict,
                      label: str = "<case>") -> Scenario:
    """The scenario with a case's gear, initial speed and input parameters applied.

    Parameters
    ----------
    scen : Scenario
    gear : int or None
        The gear (None: the scenario's own).
    speed : float or None
        The initial speed (km/h; None: the scenario's own).
    params : dict
        The case's parameters; those of the inputs (``inputs.*``) are applied here.
    label : str
        Where the modified scenario comes from (for error messages).

    Returns
    -------
    Scenario
        ``scen`` itself when nothing changes.
    """
    inputs = {k: v for k, v in params.items() if k in INPUT_PARAMETERS and not k.startswith("sensors.")}
    if gear is None and speed is None and not inputs:
        return scen
    d = scen.model_dump(mode="json")
    if gear is not None:
        d["initial"]["gear"] = int(gear)
        d["inputs"]["gear"] = int(gear)
    if speed is not None:
        d["initial"]["speed_kmh"] = float(speed)
    apply_inputs(d, inputs)
    return Scenario.from_dict(d, source=label)


def case_events(entry_events, scen: Scenario, params: dict) -> tuple[float, ...]:
    """The event times (s) of a case: the scenario entry's own, moved with ``inputs.pedal_time``, or those
    of its (modified) scenario's inputs (:func:`demand_events`).

    Parameters
    ----------
    entry_events : tuple of float or None
        ``[scenarios.NAME].events`` of the campaign.
    scen : Scenario
        The case's modified scenario.
    params : dict
        The case's parameters.

    Returns
    -------
    tuple of float
    """
    if entry_events is None:
        return demand_events(scen)
    dt = float(params.get("inputs.pedal_time", 0.0))
    return tuple(float(e) + dt for e in entry_events)


#: The most cases a campaign may expand to unless the caller raises it (``drivesynth verify --max-cases``):
#: at about 50 ms a case, 200 000 cases are some hours on two cores.
MAX_CASES = 200_000


def count_cases(campaign: Campaign) -> dict[str, int]:
    """How many cases each sweep expands to, without expanding it.

    A sweep's count is scenarios x operating points x grid points (the product of its grid's value
    counts) x draws x controllers.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    dict
        Sweep name -> its case count (an int, however large).
    """
    out = {}
    for sw in campaign.sweep:
        n_grid = math.prod(len(g.factor) if isinstance(g, Factor) else len(g) for g in sw.grid.values())
        out[sw.name] = (len(sw.scenarios) * len(sw.operating_points()) * n_grid * int(sw.draws)
                        * len(sw.controllers))
    return out


def check_case_count(campaign: Campaign, max_cases: int = MAX_CASES) -> int:
    """The campaign's case count; SpecError (one line) when it exceeds ``max_cases``.

    Parameters
    ----------
    campaign : Campaign
    max_cases : int
        The cap.

    Returns
    -------
    int
        The total number of cases.
    """
    counts = count_cases(campaign)
    total = sum(counts.values())
    if total > max_cases:
        big = max(counts, key=counts.get)
        raise SpecError(f"{campaign.source}: the campaign expands to {total:,} cases (sweep {big}: "
                        f"{counts[big]:,} = scenarios x operating points x grid points x draws x controllers), "
                        f"more than the cap of {max_cases:,}; fix: thin the grids or the draws, or raise the cap "
                        "with --max-cases")
    return total


def expand(campaign: Campaign, max_cases: int = MAX_CASES) -> list[Case]:
    """All cases of the campaign, in a fixed order (see the module docstring).

    Every drawn vehicle is validated here, so that a draw outside a
    parameter's valid range is a SpecError before anything runs.

    Parameters
    ----------
    campaign : Campaign

    Returns
    -------
    list of Case

    Raises
    ------
    drivesynth.base.errors.SpecError
        When a draw lies outside a parameter's valid range, or the campaign has more than ``max_cases``
        cases (:func:`check_case_count`, before anything is drawn).
    """
    check_case_count(campaign, max_cases)
    cases: list[Case] = []
    veh = campaign.vehicle
    file = campaign.source
    for si, sw in enumerate(campaign.sweep):
        grid_keys = list(sw.grid)
        grid_vals = []
        for k in grid_keys:
            g = sw.grid[k]
            if isinstance(g, Factor):
                nom = nominal_value(veh, k)
                grid_vals.append([scale_value(nom, f) for f in g.factor])
            else:
                grid_vals.append([float(x) for x in g])
        sensors = sw.sensors.model_dump()
        sample = 0
        for sname in sw.scenarios:
            scen = campaign.scenario_specs[sname]
            entry = campaign.scenarios[sname]
            for gear, speed in sw.operating_points():
                for combo in itertools.product(*grid_vals) if grid_keys else [()]:
                    for _draw in range(sw.draws):
                        seed = sample_seed(campaign.seed, sw.name, sample)
                        prng, _ = streams(seed)
                        params: dict[str, Any] = dict(zip(grid_keys, combo))
                        for k, dist in sw.random.items():
                            x = dist.draw(prng)
                            params[k] = scale_value(nominal_value(veh, k), x) if dist.relative else x
                        _check_params(veh, params, file, f"sweep[{si}] ({sw.name}) sample {sample}")
                        mscen = modified_scenario(scen, gear, speed, params,
                                                  label=f"{file}: sweep[{si}] ({sw.name}) sample {sample}")
                        events = case_events(entry.events, mscen, params)
                        for cname in sw.controllers:
                            cases.append(Case(
                                index=len(cases), case_id=f"{sw.name}.{sample:04d}.{cname}", sweep=sw.name,
                                sample=sample, controller=cname, scenario=sname,
                                scenario_class=entry.scenario_class, gear=gear, speed_kmh=speed,
                                params=params, seed=seed, sensors=sensors, events=events))
                        sample += 1
    return cases


def _check_params(veh, params: dict, file: str, where: str) -> None:
    vp = {k: v for k, v in params.items() if k not in INPUT_PARAMETERS}
    for k, v in params.items():
        if k in INPUT_PARAMETERS:
            _, lo, hi, what = INPUT_PARAMETERS[k]
            if not lo <= v <= hi:
                raise SpecError(f"{file}: {where}: {k}: draws {v:.6g}, outside {lo:g} to {hi:g} ({what}); "
                                f"fix: narrow the distribution of {k}")
    if vp:
        veh.model_copy_with(vp, label=f"{file}: {where} (drawn parameters)", key_prefix="")


# --------------------------------------------------------------------------
# finding a case
# --------------------------------------------------------------------------


def find_case(cases: list[Case], ident: str | int) -> Case:
    """A case by its id (``"tips.0003.damper"``) or its integer index.

    Parameters
    ----------
    cases : list of Case
    ident : str or int

    Returns
    -------
    Case

    Raises
    ------
    drivesynth.base.errors.InputError
        When there is no such case (naming some ids that exist).
    """
    s = str(ident)
    for c in cases:
        if c.case_id == s:
            return c
    if s.isdigit() and int(s) < len(cases):
        return cases[int(s)]
    near = [c.case_id for c in cases if c.case_id.startswith(s.split(".")[0])][:3] or [c.case_id for c in cases[:3]]
    raise InputError(f"--case {s}: no such case in the campaign ({len(cases)} cases); "
                     f"fix: give a case id from indices.csv, e.g. {', '.join(near)}, or an index 0..{len(cases) - 1}")



__all__ = [
    "EVENT_MAX_RAMP",
    "EVENT_MERGE",
    "EVENT_MIN_BRAKE_STEP",
    "EVENT_MIN_TE_STEP",
    "EVENT_TAIL",
    "MAX_CASES",
    "Case",
    "Context",
    "case_events",
    "check_case_count",
    "count_cases",
    "demand_events",
    "expand",
    "find_case",
    "modified_scenario",
    "sample_seed",
    "streams",
]
