"""The evidence of a verification as plain data: a worst case replayed, the worst cases of a summary."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from verify_helpers import SMALL, write

from drivesynth.spec import load_campaign
from drivesynth.verify.case_run import run_case
from drivesynth.verify.cases import Context, expand
from drivesynth.verify.evidence import CASE_CHANNELS, case_evidence, prepared, same_indices, worst_cases


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    camp = load_campaign(write(tmp_path_factory.mktemp("evidence"), SMALL))
    case = expand(camp)[-1]          # a closed loop with sensor noise on a tip-out -> tip-in
    return camp, case, run_case(case, Context.of(camp), keep=True)


def test_replayed_case_is_its_run(small):
    camp, case, cr = small
    stored = {k: repr(v) if isinstance(v, float) else str(v) for k, v in cr.row.items()}   # as read from the CSV
    ev = case_evidence(camp, case.case_id, stored)
    assert ev.same is True
    assert ev.case_id == case.case_id and ev.seed == case.seed and ev.params == case.params
    assert ev.row == cr.row or all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in
                                   ((ev.row[k], cr.row[k]) for k in cr.row) if isinstance(a, float))
    assert set(ev.trace.channels) == set(CASE_CHANNELS)
    np.testing.assert_array_equal(ev.trace.t, cr.result.t)
    np.testing.assert_array_equal(ev.trace["a_vehicle"], cr.result["a_vehicle"])
    assert [c.t_contact for c in ev.crossings] == [c.t_contact for c in cr.backlash.crossings]
    assert ev.energy == cr.result.energy.as_dict()
    # plain data: it crosses a process boundary
    back = pickle.loads(pickle.dumps(ev))
    assert back.case_id == ev.case_id and np.array_equal(back.trace["T_sma"], ev.trace["T_sma"])


def test_changed_row_and_no_row(small):
    camp, case, cr = small
    stored = dict(cr.row, peak_jerk=cr.row["peak_jerk"] * 1.01)
    assert same_indices(stored, cr.row) is False
    assert same_indices(None, cr.row) is None
    assert case_evidence(camp, case.case_id).same is None


def test_context_cached_by_content(small):
    camp, _, _ = small
    a = prepared(camp)
    assert prepared(pickle.loads(pickle.dumps(camp))) is a     # a copy (as a pool worker gets it) hits the cache


def test_worst_cases_order_and_tags():
    summary = {
        "requirements": [{"id": "r1", "worst_case": {"case_id": "a"}}, {"id": "r2", "worst_case": {"case_id": "b"}},
                         {"id": "r3", "worst_case": {"case_id": "a"}}, {"id": "r4", "worst_case": None}],
        "by_controller": {"damper": {"r2": {"verdict": "fail", "worst_case_id": "c"},
                                     "r1": {"verdict": "fail", "worst_case_id": "a"},
                                     "r3": {"verdict": "pass", "worst_case_id": "d"}}},
    }
    assert worst_cases(summary) == {"a": ["r1", "r3"], "b": ["r2"], "c": ["r2 (damper)"]}
