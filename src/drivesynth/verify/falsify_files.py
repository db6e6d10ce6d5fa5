"""Counterexample campaigns: a violation found by the search, as a campaign of one case.

A counterexample file is a small campaign TOML beside ``falsification.json``.  It refers to the same
vehicle, requirement files, controller and scenario as the source campaign (paths relative to the
project root for files of the project, else to the defaults shipped with drivesynth for theirs, which a
campaign resolves wherever it lies, so that a counterexample kept in the project replays on any machine;
absolute paths otherwise), and has one
``[[sweep]]`` with the source sweep's name, the one controller and scenario, the operating point and
every searched parameter as a grid of one value: absolute for a number (written with ``repr``, exact),
``{ factor = [f] }`` for a list-valued vehicle entry (a campaign varies lists only relatively; the
expansion scales the nominal by exactly the factor the search used).  Its seed is the search seed, so
the one case's seed, ``sample_seed(seed, sweep name, 0)``, and with it the sensor noise are the
search's own: ``drivesynth verify FILE`` runs exactly the searched case and ``drivesynth verify FILE
--case <sweep>.0000.<controller>`` replays it.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from drivesynth.base.io import atomic_write_text
from drivesynth.spec.campaign import Campaign, Damper, GainFile
from drivesynth.spec.common import toml_key, toml_value
from drivesynth.spec.project import portable
from drivesynth.verify.falsify_space import SPEED_KEY, Target

__all__ = ["counterexample_name", "counterexample_toml", "write_counterexample"]

_NOT_PLAIN = re.compile(r"[^A-Za-z0-9_-]+")


def counterexample_name(campaign: str, target: Target, requirement_id: str) -> str:
    """The plain name of a counterexample campaign (also its file stem).

    Parameters
    ----------
    campaign : str
        The source campaign's name.
    target : Target
    requirement_id : str

    Returns
    -------
    str
        ``<campaign>-cx-<sweep>-<controller>-<scenario>-g<gear>-<requirement>``, characters other than
        letters, digits, ``_`` and ``-`` replaced by ``_``.
    """
    gear = "own" if target.gear is None else str(target.gear)
    raw = f"{campaign}-cx-{target.sweep}-{target.controller}-{target.scenario}-g{gear}-{requirement_id}"
    return _NOT_PLAIN.sub("_", raw)


def _path(p) -> str:
    """A file as a counterexample names it: relative to the project (or to the shipped defaults), else absolute."""
    return portable(Path(p).resolve())


def _controller_entry(camp: Campaign, name: str) -> Any:
    """The controller as the counterexample states it (a gain file by its absolute path)."""
    c = camp.controllers[name]
    if isinstance(c, GainFile):
        return _path(camp.gains[name]["_path"])
    if isinstance(c, Damper):
        return {"kind": "damper", "gain": c.gain, "u_min": c.u_min, "u_max": c.u_max}
    return "open_loop"


def _scenario_entry(camp: Campaign, name: str) -> dict:
    """The scenario entry as the counterexample states it (files by absolute path, inline as a table)."""
    entry = camp.scenarios[name]
    d: dict[str, Any] = {}
    if entry.file is not None:
        d["file"] = _path(camp.scenario_specs[name].source)
    elif entry.plan is not None:
        d["plan"] = _path(camp.plans[name]["path"])
    else:
        d["spec"] = entry.spec
    d["class"] = entry.scenario_class
    if entry.events is not None:
        d["events"] = [float(e) for e in entry.events]
    return d


def counterexample_toml(camp: Campaign, target: Target, coords: dict[str, float], seed: int, requirement_id: str,
                        note: str = "") -> str:
    """The text of a counterexample campaign (see the module docstring).

    Parameters
    ----------
    camp : Campaign
        The source campaign.
    target : Target
        The target searched.
    coords : dict
        The violating point: key -> range coordinate (km/h for the speed, a factor for a relative key).
    seed : int
        The search seed (the counterexample campaign's seed).
    requirement_id : str
        The requirement it violates (names the campaign).
    note : str
        A comment line on what was found (e.g. the value and the limit).

    Returns
    -------
    str
    """
    name = counterexample_name(camp.name, target, requirement_id)
    vals = target.values(coords)
    speed = vals.pop(SPEED_KEY, None)
    lines = [f"# Counterexample of {requirement_id} found by drivesynth falsify in {_path(camp.source)}",
             f"# target {target.id}" + (f": {note}" if note else ""),
             f"# Run: drivesynth verify FILE    replay: drivesynth verify FILE --case {target.sweep}.0000."
             f"{target.controller}", "",
             "[campaign]",
             f"name = {toml_value(name)}",
             f"description = {toml_value(f'counterexample of {requirement_id}: {target.id} of campaign {camp.name}')}",
             f"seed = {int(seed)}",
             f"vehicle = {toml_value(_path(camp.vehicle.source))}",
             f"requirements = {toml_value([_path(p) for p in camp.requirement_paths])}",
             f"method = {toml_value(camp.campaign.method)}", "",
             "[controllers]",
             f"{toml_key(target.controller)} = {toml_value(_controller_entry(camp, target.controller))}", "",
             f"[scenarios.{toml_key(target.scenario)}]"]
    lines += [f"{toml_key(k)} = {toml_value(v)}" for k, v in _scenario_entry(camp, target.scenario).items()]
    lines += ["", "[[sweep]]", f"name = {toml_value(target.sweep)}", f"controllers = {toml_value([target.controller])}",
              f"scenarios = {toml_value([target.scenario])}"]
    if target.gear is not None and speed is not None:
        lines.append(f"points = [[{int(target.gear)}, {toml_value(float(speed))}]]")
    elif target.gear is not None:
        lines.append(f"gears = [{int(target.gear)}]")
    elif speed is not None:
        lines.append(f"speeds_kmh = [{toml_value(float(speed))}]")
    lines.append("draws = 1")
    grid = {}
    for d in target.dims:
        if d.key == SPEED_KEY:
            continue
        v = vals[d.key]
        grid[d.key] = {"factor": [coords[d.key]]} if isinstance(v, list) else [v]
    if grid:
        lines += ["", "[sweep.grid]"] + [f"{toml_key(k)} = {toml_value(v)}" for k, v in grid.items()]
    sens = {k: v for k, v in target.sensors.items() if v}
    if sens:
        lines += ["", "[sweep.sensors]"] + [f"{k} = {toml_value(v)}" for k, v in sens.items()]
    return "\n".join(lines) + "\n"


def write_counterexample(path: Path, text: str) -> Path:
    """Write a counterexample file atomically (the folder is created if missing).

    Parameters
    ----------
    path : Path
    text : str
        :func:`counterexample_toml`.

    Returns
    -------
    Path
    """
    return atomic_write_text(path, text, make_parents=True)
