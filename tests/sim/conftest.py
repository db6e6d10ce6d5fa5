"""Shared by the path-comparison tests: each reference run (scipy DOP853 at 1e-10, seconds each) once per session."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def reference_runs():
    """A dict (scenario name, controller label) -> the reference path's result, filled by the tests that need it."""
    return {}
