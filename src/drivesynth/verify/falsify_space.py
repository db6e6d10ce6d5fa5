"""The search space of a falsification: targets and the boxes the campaign states.

A *target* is one (closed-loop controller, scenario, gear) of one ``[[sweep]]`` with the requirements
that apply to it (:meth:`~drivesynth.spec.requirements.Requirement.applies_to`); the open loop is not a
target.  Its box is what the campaign itself states, no value outside it:

* each ``random`` key over its distribution's support: uniform ``[low, high]``; normal its ``clip``
  range, or mean +- 3 standard deviations without one; choice the interval of its choices, a point
  of it rounded to the nearest choice;
* each ``grid`` key over the range of its values (``{ factor = [...] }``: of its factors, relative to the
  nominal as the sweep applies them);
* the initial speed (km/h) as a continuous range between the sweep's operating points of that gear
  (one point: fixed).

A point of the box becomes a :class:`~drivesynth.verify.cases.Case` built as
:func:`~drivesynth.verify.cases.expand` builds one (absolute parameter values, the sweep's sensors, the
events of the modified scenario), so a searched run is exactly the run ``drivesynth verify`` makes for
those values.  Its seed is ``sample_seed(seed, sweep name, 0)``: every run of a target sees the same
sensor-noise realisation, and a one-point campaign with that seed and sweep name replays it.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError, SpecError
from drivesynth.spec.campaign import INPUT_PARAMETERS, Campaign, Distribution, Factor, nominal_value, scale_value
from drivesynth.spec.common import fmt_value
from drivesynth.spec.requirements import Requirement, Requirements
from drivesynth.spec.sweep import INTEGER_PARAMETERS
from drivesynth.verify.cases import Case, Context, case_events, modified_scenario, sample_seed

__all__ = ["SPEED_KEY", "Dimension", "Target", "find_targets", "target_seed"]

#: The name of the initial-speed dimension (km/h) in parameter vectors.
SPEED_KEY = "speed_kmh"
#: An unclipped normal distribution is searched over mean +- this many standard deviations.
NORMAL_SIGMAS = 3.0


@dataclass(frozen=True)
class Dimension:
    """One searched input: its key, its range and how a point of the range becomes a value.

    ``low`` / ``high`` are in the unit of the parameter (km/h for :data:`SPEED_KEY`), or dimensionless
    factors when ``relative`` (the value is ``nominal * factor``, lists entrywise).  ``choices`` (sorted)
    makes the dimension discrete: a point is rounded to the nearest choice.
    """

    key: str
    low: float
    high: float
    relative: bool = False
    nominal: Any = None
    choices: tuple[float, ...] | None = None
    source: str = "grid"          # "grid", "random", "search" or "points"
    integer: bool = False         # whole numbers only (a point is rounded)

    @property
    def fixed(self) -> bool:
        """True when the range is one point (nothing to search)."""
        return not self.high > self.low

    def coordinate(self, u: float) -> float:
        """The range coordinate (a factor if relative) of a point ``u`` in [0, 1] of the unit interval.

        Parameters
        ----------
        u : float
            The position in the range, 0 at ``low`` and 1 at ``high`` (clipped to [0, 1]).

        Returns
        -------
        float
            In the unit of the parameter, or a factor when ``relative``; a choice for a discrete dimension.
        """
        if self.fixed:
            x = float(self.low)
        else:
            x = float(self.low + min(max(float(u), 0.0), 1.0) * (self.high - self.low))
        if self.choices is not None:
            c = np.asarray(self.choices, float)
            x = float(c[int(np.argmin(np.abs(c - x)))])
        if self.integer:
            x = float(min(max(round(x), math.ceil(self.low)), math.floor(self.high)))
        return x

    def value(self, coordinate: float) -> Any:
        """The absolute parameter value of a range coordinate (as the sweep applies it).

        Parameters
        ----------
        coordinate : float
            A value of :meth:`coordinate`.

        Returns
        -------
        float or list
            The absolute value (``scale_value(nominal, factor)`` when ``relative``).
        """
        return scale_value(self.nominal, coordinate) if self.relative else float(coordinate)

    def unit(self, value: Any) -> float | None:
        """The point of the unit interval whose :meth:`value` is ``value`` (clipped to [0, 1]).

        Parameters
        ----------
        value : float or list
            An absolute value as a case carries it (a list entrywise ``nominal * factor`` when relative).

        Returns
        -------
        float or None
            None when the value cannot be read (missing, not a number, a zero nominal).
        """
        try:
            if self.relative:
                v = np.asarray(value, float).ravel()
                nom = np.asarray(self.nominal, float).ravel()
                i = int(np.argmax(np.abs(nom)))
                if nom[i] == 0:
                    return None
                x = float(v[i] / nom[i])
            else:
                x = float(value)
        except (TypeError, ValueError, IndexError):
            return None
        if not np.isfinite(x):
            return None
        if self.fixed:
            return 0.0
        return float(min(max((x - self.low) / (self.high - self.low), 0.0), 1.0))

    def as_json(self) -> dict:
        """The dimension as plain data (for falsification.json)."""
        d: dict[str, Any] = {"key": self.key, "from": self.source, "low": self.low, "high": self.high,
                             "relative": self.relative, "fixed": self.fixed}
        if self.integer:
            d["integer"] = True
        if self.choices is not None:
            d["choices"] = list(self.choices)
        return d


@dataclass
class Target:
    """One (closed-loop controller, scenario, gear) of a sweep, its box and its requirements."""

    sweep_index: int
    sweep: str
    controller: str
    controller_kind: str
    scenario: str
    scenario_class: str
    gear: int | None
    dims: list[Dimension]            # the speed first (if any), then grid keys, then random keys
    requirements: list[Requirement]
    sensors: dict = field(default_factory=dict)
    seed: int = 0                    # the case seed: sample_seed(search seed, sweep, 0)
    events: tuple | None = None      # the scenario entry's events (None: from the inputs)
    base_scenario: Any = None        # Scenario

    @property
    def id(self) -> str:
        """``<sweep>/<controller>/<scenario>/g<gear>`` (``g-`` for the scenario's own gear)."""
        return f"{self.sweep}/{self.controller}/{self.scenario}/g{'-' if self.gear is None else self.gear}"

    @property
    def free(self) -> list[Dimension]:
        """The dimensions with a range to search (the optimiser's coordinates, in this order)."""
        return [d for d in self.dims if not d.fixed]

    def coordinates(self, u: np.ndarray | list[float]) -> dict[str, float]:
        """The range coordinates of every dimension for a point ``u`` of the unit cube of :attr:`free`.

        Parameters
        ----------
        u : array of float
            One value in [0, 1] per free dimension.

        Returns
        -------
        dict
            Key -> coordinate (km/h for the speed; a factor for a relative dimension).
        """
        it = iter(np.asarray(u, float).ravel().tolist())
        return {d.key: d.coordinate(0.0 if d.fixed else next(it)) for d in self.dims}

    def owns(self, row: dict) -> bool:
        """True when a sampled case's row belongs to this target (its sweep, controller, scenario and gear)."""
        g = row.get("gear")
        gear = None if g is None or g == "" or (isinstance(g, float) and np.isnan(g)) else int(g)
        return (str(row.get("sweep")) == self.sweep and str(row.get("controller")) == self.controller
                and str(row.get("scenario")) == self.scenario and (self.gear is None or gear == self.gear))

    def unit_point(self, row: dict) -> np.ndarray | None:
        """The point of the unit cube of :attr:`free` of a sampled case's row (None when a value is unreadable).

        Parameters
        ----------
        row : dict
            A row of :func:`~drivesynth.verify.case_run.run_case` (``speed_kmh`` and ``param.<key>`` entries).

        Returns
        -------
        numpy.ndarray or None
        """
        u = []
        for d in self.free:
            v = row.get(SPEED_KEY) if d.key == SPEED_KEY else row.get(f"param.{d.key}")
            if (v is None or v == "") and d.source == "search":
                v = self.nominal_input(d)      # a search-only input: the sampled case ran at its nominal
            x = d.unit(v) if v is not None else None
            if x is None:
                return None
            u.append(x)
        return np.asarray(u, float)

    def nominal_input(self, d: Dimension) -> Any:
        """The value a sampled case has for a search-only dimension (None when it has no single value)."""
        if d.key == "inputs.pedal_step":
            return 1.0
        if d.key == "inputs.pedal_time":
            return 0.0
        if d.key in INPUT_PARAMETERS:
            name = INPUT_PARAMETERS[d.key][0]
            v = getattr(self.base_scenario.inputs, name, None) if self.base_scenario is not None else None
            return v if isinstance(v, (int, float)) else None
        return d.nominal

    def values(self, coords: dict[str, float]) -> dict[str, Any]:
        """The absolute values (the speed in km/h, parameters as the case carries them) of coordinates."""
        return {d.key: d.value(coords[d.key]) for d in self.dims}

    def case(self, coords: dict[str, float], index: int = 0) -> Case:
        """The case of a point, built as :func:`~drivesynth.verify.cases.expand` builds one.

        Parameters
        ----------
        coords : dict
            Key -> range coordinate (:meth:`coordinates`).
        index : int
            The case index (the run number of the search).

        Returns
        -------
        Case
            Case id ``<sweep>.0000.<controller>`` (the id the counterexample campaign gives it).
        """
        vals = self.values(coords)
        speed = vals.pop(SPEED_KEY, None)
        speed = None if speed is None else float(speed)
        mscen = modified_scenario(self.base_scenario, self.gear, speed, vals, label=f"falsify {self.id}")
        events = case_events(self.events, mscen, vals)
        return Case(index=int(index), case_id=f"{self.sweep}.0000.{self.controller}", sweep=self.sweep, sample=0,
                    controller=self.controller, scenario=self.scenario, scenario_class=self.scenario_class,
                    gear=self.gear, speed_kmh=speed, params=vals, seed=self.seed, sensors=dict(self.sensors),
                    events=tuple(events))

    def as_json(self) -> dict:
        """The target's identity and box as plain data."""
        return {"id": self.id, "sweep": self.sweep, "controller": self.controller, "scenario": self.scenario,
                "class": self.scenario_class, "gear": self.gear, "seed": self.seed,
                "requirements": [r.id for r in self.requirements], "space": [d.as_json() for d in self.dims]}


def target_seed(seed: int, target_id: str) -> int:
    """The optimiser's seed of one target: independent of which other targets are searched.

    Parameters
    ----------
    seed : int
        The search seed.
    target_id : str
        :attr:`Target.id`.

    Returns
    -------
    int
        A 63-bit seed.
    """
    ss = np.random.SeedSequence(int(seed), spawn_key=(zlib.crc32(target_id.encode("utf-8")),))
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


# --------------------------------------------------------------------------
# building the targets of a campaign
# --------------------------------------------------------------------------


def _distribution_dim(key: str, dist: Distribution, nom: Any) -> Dimension:
    """The dimension of a random key over its distribution's support."""
    choices = None
    if dist.uniform is not None:
        lo, hi = float(dist.uniform[0]), float(dist.uniform[1])
    elif dist.choice is not None:
        choices = tuple(sorted(float(c) for c in dist.choice))
        lo, hi = choices[0], choices[-1]
    elif dist.clip is not None:
        lo, hi = float(dist.clip[0]), float(dist.clip[1])
    else:
        assert dist.normal is not None
        m, s = float(dist.normal[0]), float(dist.normal[1])
        lo, hi = m - NORMAL_SIGMAS * s, m + NORMAL_SIGMAS * s
    return Dimension(key, lo, hi, relative=dist.relative, nominal=nom if dist.relative else None,
                     choices=choices, source="random")


def _grid_dim(key: str, g: Any, nom: Any, source: str = "grid") -> Dimension:
    """The dimension of a grid (or search) key over the range of its values (or factors)."""
    if isinstance(g, Factor):
        return Dimension(key, float(min(g.factor)), float(max(g.factor)), relative=True, nominal=nom,
                         source=source)
    return Dimension(key, float(min(g)), float(max(g)), nominal=nom, source=source,
                     integer=key in INTEGER_PARAMETERS)


def _check_dim(camp: Campaign, d: Dimension, where: str) -> None:
    """Both ends of a dimension give a valid input / vehicle (an unclipped normal is checked only here)."""
    file = camp.source
    for c in (d.low, d.high):
        v = d.value(c)
        if d.key in INPUT_PARAMETERS:
            _, lo, hi, what = INPUT_PARAMETERS[d.key]
            if not lo <= v <= hi:
                raise InputError(f"{file}: {where}: {d.key} is searched up to {fmt_value(v)}, outside {lo:g} to "
                                 f"{hi:g} ({what}); fix: give its normal distribution a clip range inside that")
            continue
        try:
            camp.vehicle.model_copy_with({d.key: v}, label=f"{file} ({where})", key_prefix="")
        except SpecError as exc:
            raise InputError(f"{file}: {where}: {d.key} = {fmt_value(v)} at the end of the searched range gives an "
                             f"invalid vehicle ({str(exc).splitlines()[0]}); fix: give its normal distribution a "
                             "clip range of valid values") from None


def _speed_dims(points: list[tuple[int | None, float | None]], gear: int | None) -> list[Dimension]:
    """The speed dimension of one gear: between its operating points' speeds (none: the scenario's own)."""
    speeds = [v for g, v in points if g == gear and v is not None]
    if not speeds:
        return []
    return [Dimension(SPEED_KEY, float(min(speeds)), float(max(speeds)), source="points")]


def find_targets(camp: Campaign, ctx: Context, req_sets: list[Requirements], seed: int,
                 controllers: list[str] | None = None, requirement_ids: list[str] | None = None) -> list[Target]:
    """Every target of a campaign (see the module docstring), in sweep, controller, scenario, gear order.

    Parameters
    ----------
    camp : Campaign
        The resolved campaign.
    ctx : Context
        Its context (controller kinds).
    req_sets : list of Requirements
        The campaign's requirement files.
    seed : int
        The search seed (the cases' noise seed is ``sample_seed(seed, sweep name, 0)``).
    controllers : list of str, optional
        Search only these controllers (default: every closed-loop controller).
    requirement_ids : list of str, optional
        Search only these requirements (default: every requirement that applies).

    Returns
    -------
    list of Target
        Only targets that at least one searched requirement applies to.

    Raises
    ------
    drivesynth.base.errors.InputError
        For an unknown or open-loop controller name, an unknown requirement id, a searched range that gives
        an invalid vehicle, or when nothing is left to search.
    """
    all_reqs = [r for rs in req_sets for r in rs.requirement]
    _check_names(camp, ctx, all_reqs, controllers, requirement_ids)
    reqs = [r for r in all_reqs if requirement_ids is None or r.id in requirement_ids]
    out: list[Target] = []
    for si, sw in enumerate(camp.sweep):
        where = f"sweep[{si}] ({sw.name})"
        dims = [_grid_dim(k, g, _nominal(camp, k)) for k, g in sw.grid.items()]
        dims += [_distribution_dim(k, d, _nominal(camp, k)) for k, d in sw.random.items()]
        dims += [_grid_dim(k, g, _nominal(camp, k), source="search") for k, g in sw.search.items()]
        for d in dims:
            _check_dim(camp, d, where)
        points = sw.operating_points()
        gears = list(dict.fromkeys(g for g, _ in points))
        for cname in sw.controllers:
            kind = ctx.controllers[cname]["kind"]
            if kind == "open_loop" or (controllers is not None and cname not in controllers):
                continue
            for sname in sw.scenarios:
                entry = camp.scenarios[sname]
                for gear in gears:
                    applying = [r for r in reqs if r.applies_to(entry.scenario_class, cname, kind)]
                    if not applying:
                        continue
                    out.append(Target(
                        sweep_index=si, sweep=sw.name, controller=cname, controller_kind=kind, scenario=sname,
                        scenario_class=entry.scenario_class, gear=gear, dims=_speed_dims(points, gear) + dims,
                        requirements=applying, sensors=sw.sensors.model_dump(),
                        seed=sample_seed(seed, sw.name, 0),
                        events=tuple(entry.events) if entry.events is not None else None,
                        base_scenario=camp.scenario_specs[sname]))
    if not out:
        what = []
        if controllers is not None:
            what.append(f"--controller {' '.join(controllers)}")
        if requirement_ids is not None:
            what.append(f"--requirement {' '.join(requirement_ids)}")
        raise InputError(f"{camp.source}: no target to search: no closed-loop controller of a sweep has a requirement "
                         f"that applies to it{' with ' + ' and '.join(what) if what else ''}; fix: name a "
                         "closed-loop controller and a requirement of its scenario classes")
    return out


def _nominal(camp: Campaign, key: str) -> Any:
    """The nominal value of a vehicle key (None for a scenario input, which is never relative)."""
    return None if key in INPUT_PARAMETERS else nominal_value(camp.vehicle, key)


def _check_names(camp: Campaign, ctx: Context, reqs: list[Requirement], controllers: list[str] | None,
                 requirement_ids: list[str] | None) -> None:
    """Unknown or open-loop controller names and unknown requirement ids are bad input."""
    closed = [c for c, s in ctx.controllers.items() if s["kind"] != "open_loop"]
    for c in controllers or ():
        if c not in ctx.controllers:
            raise InputError(f"--controller {c}: not a controller of {camp.source}; fix: use one of "
                             f"{', '.join(closed) or '(none: the campaign has no closed-loop controller)'}")
        if c not in closed:
            raise InputError(f"--controller {c}: is the open loop, which has nothing to falsify; fix: use one of "
                             f"{', '.join(closed) or '(none)'}")
    ids = [r.id for r in reqs]
    for r in requirement_ids or ():
        if r not in ids:
            raise InputError(f"--requirement {r}: not a requirement of the campaign's requirement files; fix: use "
                             f"one of {', '.join(ids)}")
