"""The spec package's modules: every public name they list exists, and the campaign module still offers
every name its importers use (the campaign's pieces live in their own modules)."""

from __future__ import annotations

import importlib

import pytest

import drivesynth.spec.campaign as campaign

MODULES = ["campaign", "common", "controllers", "messages", "names", "plan", "plausibility", "requirements",
           "scenario", "sweep", "vehicle"]


@pytest.mark.parametrize("name", MODULES)
def test_every_module_lists_its_public_names(name):
    mod = importlib.import_module(f"drivesynth.spec.{name}")
    assert mod.__all__, name
    missing = [n for n in mod.__all__ if not hasattr(mod, n)]
    assert not missing, (name, missing)
    assert len(set(mod.__all__)) == len(mod.__all__)


@pytest.mark.parametrize("module, names", [
    ("controllers", ["CONTROLLER_KINDS", "GAIN_FILE_KEYS", "PLAN_KINDS", "ControllerSpec", "Damper",
                     "GainFile", "OpenLoop"]),
    ("sweep", ["INPUT_PARAMETERS", "Distribution", "Factor", "GridValues", "Sensors", "Sweep", "nominal_value",
               "scale_value"]),
    ("names", ["CAMPAIGNS_REL", "REQUIREMENTS_REL", "campaign_path"]),
    ("common", ["forbid_unknown"]),
])
def test_the_campaign_module_re_exports_its_pieces(module, names):
    mod = importlib.import_module(f"drivesynth.spec.{module}")
    for n in names:
        assert getattr(campaign, n) is getattr(mod, n), n
        assert n in campaign.__all__, n


def test_the_names_importers_use_come_from_the_campaign_module():
    from drivesynth.spec.campaign import (  # noqa: F401 - the import is the test
        INPUT_PARAMETERS,
        SCENARIO_CLASSES,
        Campaign,
        Factor,
        GainFile,
        ScenarioClass,
        campaign_path,
        load_campaign,
        nominal_value,
        scale_value,
    )
