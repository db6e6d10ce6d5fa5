"""The index catalogue: every index a case row (or a trace's events) carries has a unit and a description."""

from __future__ import annotations

import pytest
from verify_helpers import SMALL, write

from drivesynth.spec import load_campaign
from drivesynth.verify import catalogue
from drivesynth.verify.backlash import BACKLASH_KEYS
from drivesynth.verify.case_run import INDEX_KEYS, META_KEYS, PARAM_PREFIX, PER_EVENT_KEYS, SIM_KEYS, run_case
from drivesynth.verify.cases import Context, expand
from drivesynth.verify.indices import EVENT_KEYS, TRACE_KEYS
from drivesynth.verify.manoeuvre import MANOEUVRE_INDEX_KEYS, MANOEUVRE_KEYS

#: Every index column a case row can carry (the per-event ones as the first event's).
ROW_INDEX_KEYS = tuple(dict.fromkeys(
    tuple(INDEX_KEYS) + tuple(BACKLASH_KEYS) + tuple(MANOEUVRE_INDEX_KEYS) + tuple(MANOEUVRE_KEYS) + tuple(TRACE_KEYS)
    + tuple(f"e1.{k}" for k in PER_EVENT_KEYS)))


def missing_entries(keys, cat=None) -> list[str]:
    """The keys without a catalogue entry carrying a unit string and a description."""
    cat = catalogue.CATALOGUE if cat is None else cat
    out = []
    for k in keys:
        name = catalogue.EVENT_RENAMED.get(k.split(".", 1)[1], k.split(".", 1)[1]) if k.startswith("e1.") else k
        e = cat.get(name)
        if e is None or not isinstance(e.unit, str) or not e.description:
            out.append(k)
    return out


def test_every_row_index_has_an_entry():
    assert missing_entries(ROW_INDEX_KEYS) == []
    # the levels of a trace's events (the indices verb prints them)
    assert missing_entries(EVENT_KEYS) == []


def test_a_missing_entry_is_found():
    cat = dict(catalogue.CATALOGUE)
    del cat["bl_max_impact_speed"]
    assert missing_entries(ROW_INDEX_KEYS, cat) == ["bl_max_impact_speed"]


def test_every_column_of_a_simulated_row_has_an_entry(tmp_path):
    """A real row: every column but the case's identity, its parameters and the status string."""
    camp = load_campaign(write(tmp_path, SMALL))
    row = run_case(expand(camp)[-1], Context.of(camp)).row
    cols = [k for k in row if k not in META_KEYS and not k.startswith(PARAM_PREFIX) and k != SIM_KEYS[0]]
    assert "e1.peak_jerk" in cols and "bl_max_impact_speed" in cols and "man_t0" in cols
    assert [k for k in cols if catalogue.lookup(k) is None] == []


@pytest.mark.parametrize("key, unit", [("peak_jerk", "m/s^3"), ("e2.peak_jerk", "m/s^3"), ("e1.vdv", "m/s^1.75"),
                                       ("bl_max_impact_speed", "rad/s"), ("clutch_energy", "J"),
                                       ("damping_ratio", ""), ("no_such_index", "")])
def test_units(key, unit):
    assert catalogue.unit(key) == unit
    if "." not in key:
        assert catalogue.INDEX_UNITS.get(key, "") == unit


def test_directions_and_explanations():
    assert catalogue.direction("damping_ratio") == catalogue.HIGHER
    assert catalogue.direction("peak_jerk") == catalogue.LOWER
    assert catalogue.direction("shuffle_frequency_hz") == catalogue.NO_DIRECTION
    assert catalogue.describe("peak_jerk") == ("largest |da/dt| of the 10 Hz low-passed acceleration over the run "
                                               "(m/s^3); lower is better")
    assert catalogue.describe("n_events") == "pedal-step and brake events judged in the case"
    assert catalogue.describe("no_such_index") == ""


def test_regress_takes_its_directions_from_the_catalogue():
    from drivesynth.report.regress import DIRECTIONS

    assert {k: catalogue.direction(k) for k in INDEX_KEYS} == {k: DIRECTIONS[k] for k in INDEX_KEYS}
