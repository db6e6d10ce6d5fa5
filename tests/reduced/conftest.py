"""Shared fixtures of the H_m tests: the default car and its reduced model (identified once)."""

from __future__ import annotations

import pytest

from drivesynth.reduction import reduce
from drivesynth.spec import default_vehicle_path, load_vehicle


@pytest.fixture(scope="session")
def veh():
    return load_vehicle(default_vehicle_path())


@pytest.fixture(scope="session")
def rm(veh):
    return reduce(veh)
