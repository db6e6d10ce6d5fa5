"""drivesynth.spec: TOML vehicle and scenario specs, validated with pydantic.

Every problem in a spec raises :class:`drivesynth.base.errors.SpecError` with a
one-line message ``<file>: <dotted.key>: <what is wrong> (got <value>); fix: <how>``.

Public API::

    load_vehicle(path) -> Vehicle
    load_scenario(path) -> Scenario
    load_any(path) -> Vehicle | Scenario
    default_vehicle_path() -> Path
    scenario_path(name) -> Path
    load_campaign(path) -> Campaign          (verification campaigns)
    campaign_path(name) -> Path
    load_requirements(path) -> Requirements  (verification requirements)
"""

from __future__ import annotations

import os

from drivesynth.base.errors import SpecError
from drivesynth.spec.campaign import Campaign, campaign_path, load_campaign
from drivesynth.spec.common import _Raw, read_toml, spec_error
from drivesynth.spec.requirements import Requirement, Requirements, load_requirements
from drivesynth.spec.scenario import (
    INPUT_NAMES,
    GearTable,
    Initial,
    Inputs,
    Plant,
    Scenario,
    ScenarioMeta,
    load_scenario,
    sample_signal,
    scenario_path,
)
from drivesynth.spec.vehicle import (
    Body,
    Clutch,
    ClutchSprings,
    Engine,
    Gearbox,
    Meta,
    SemiAxle,
    Suspension,
    Tire,
    Vehicle,
    Wheel,
    default_vehicle_path,
    load_vehicle,
    vehicle_path,
)


def load_any(path: str | os.PathLike[str]) -> Vehicle | Scenario | Campaign | Requirements:
    """Load any spec by its top-level tables.

    A vehicle spec has an [engine] table, a scenario spec a [scenario] table,
    a campaign a [campaign] table, a requirements file [[requirement]] tables.

    Parameters
    ----------
    path : str or path
        The spec ``.toml`` file.

    Returns
    -------
    Vehicle, Scenario, Campaign or Requirements
        The validated spec (a campaign resolved).

    Raises
    ------
    SpecError
        If the file is none of these, or on the first problem in it.
    """
    data = read_toml(path)
    if "campaign" in data and "engine" not in data and "scenario" not in data:
        return load_campaign(path)
    if ("requirement" in data or "requirements" in data) and "engine" not in data and "scenario" not in data:
        return load_requirements(path)
    has_engine, has_scenario = "engine" in data, "scenario" in data
    if has_engine and not has_scenario:
        return Vehicle.from_dict(data, source=path)
    if has_scenario and not has_engine:
        return Scenario.from_dict(data, source=path)
    tables = ", ".join(f"[{k}]" for k in data) or "none"
    what = (
        "has both an [engine] and a [scenario] table"
        if has_engine
        else "is neither a vehicle spec (needs an [engine] table) nor a scenario spec (needs a [scenario] table)"
    )
    raise spec_error(
        path, "(top level)", what, _Raw(f"tables {tables}"),
        "a vehicle spec has [meta], [engine], [clutch], ...; a scenario spec has [scenario], [initial], [inputs]; "
        "a campaign has [campaign]; a requirements file has [[requirement]]",
    )


__all__ = [
    "INPUT_NAMES",
    "Body",
    "Campaign",
    "Requirement",
    "Requirements",
    "campaign_path",
    "load_campaign",
    "load_requirements",
    "Clutch",
    "ClutchSprings",
    "Engine",
    "GearTable",
    "Gearbox",
    "Initial",
    "Inputs",
    "Meta",
    "Plant",
    "Scenario",
    "ScenarioMeta",
    "SemiAxle",
    "SpecError",
    "Suspension",
    "Tire",
    "Vehicle",
    "Wheel",
    "default_vehicle_path",
    "vehicle_path",
    "load_any",
    "load_scenario",
    "load_vehicle",
    "sample_signal",
    "scenario_path",
]
