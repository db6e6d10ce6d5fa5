"""Malformed gain files are refused when they are read, before any case runs: one line naming the entry.

The completeness test watches which entries each design kind's controller reads while it runs the CI
campaign's cases, then takes each of them out of (or puts a value of the wrong kind into) the shipped
gain file: the gain-file check must refuse every such file, naming the entry.  The controllers stay the
judge of what they need; the check keeps up with them.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import pytest
from verify_helpers import SMALL, write

from drivesynth.base.errors import SpecError
from drivesynth.cli import main
from drivesynth.spec import campaign_path, load_campaign
from drivesynth.spec.controllers import check_gain_content
from drivesynth.spec.gain_entries import REFERENCE_SIGNALS, entry_path
from drivesynth.verify.case_run import run_case
from drivesynth.verify.cases import Context, expand

KINDS = ("lqr", "mpc", "shift", "launch")


class _Watched(dict):
    """A gain-file table that records the entries read by key (``required``) and those only probed."""

    def __init__(self, d, path, seen):
        super().__init__(d)
        self._path, self._seen = path, seen

    def _wrap(self, k, record=True):
        v = dict.__getitem__(self, k)
        q = self._path + (k,)
        if record:
            self._seen["read"].add(q)
        if isinstance(v, dict) and not isinstance(v, _Watched):
            v = _Watched(v, q, self._seen)
            dict.__setitem__(self, k, v)
        elif isinstance(v, list) and not isinstance(v, _WatchedList):
            v = _WatchedList(v, q, self._seen)
            dict.__setitem__(self, k, v)
        return v

    def __getitem__(self, k):
        return self._wrap(k)

    def get(self, k, default=None):
        self._seen["probed"].add(self._path + (k,))
        return self._wrap(k, record=False) if dict.__contains__(self, k) else default

    def __contains__(self, k):
        self._seen["probed"].add(self._path + (k,))
        return dict.__contains__(self, k)

    def items(self):                    # enumerated, not demanded: the entries themselves are not required
        return [(k, self._wrap(k, record=False)) for k in list(dict.keys(self))]

    def values(self):
        return [v for _, v in self.items()]


class _WatchedList(list):
    def __init__(self, v, path, seen):
        super().__init__(v)
        self._path, self._seen = path, seen

    def __getitem__(self, i):
        v = list.__getitem__(self, i)
        if isinstance(i, int) and isinstance(v, dict):
            i = i % len(self)
            if not isinstance(v, _Watched):
                v = _Watched(v, self._path + (i,), self._seen)
                list.__setitem__(self, i, v)
        return v

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]


@pytest.fixture(scope="module")
def watched():
    """Per design kind: (campaign, controller name, its gain-file content, the entries its controller read)."""
    camp = load_campaign(campaign_path("ci"))
    ctx = Context.of(camp)
    cases = expand(camp)
    out = {}
    for name, spec in ctx.controllers.items():
        kind = spec.get("gains", {}).get("kind")
        if kind not in KINDS or kind in out:
            continue
        seen = {"read": set(), "probed": set()}
        plain = copy.deepcopy(spec["gains"])
        spec["gains"] = _Watched(copy.deepcopy(plain), (), seen)
        done = set()
        for c in cases:
            if c.controller == name and c.scenario not in done:
                done.add(c.scenario)
                run_case(c, ctx)
        out[kind] = (camp, name, plain, seen["read"] - seen["probed"])
    assert sorted(out) == sorted(KINDS)
    return out


def _check(camp, name, data):
    check_gain_content(data, Path(camp.gains[name]["_path"]), camp.vehicle, "c.toml", f"controllers.{name}",
                       "g.json")


def _at(data, path):
    for k in path[:-1]:
        data = data[k]
    return data


@pytest.mark.parametrize("kind", KINDS)
def test_every_entry_a_controller_reads_is_checked(watched, kind):
    camp, name, plain, required = watched[kind]
    _check(camp, name, copy.deepcopy(plain))              # the shipped file passes
    assert len(required) > 5, required
    passed = []
    for path in sorted(required, key=str):
        bad = copy.deepcopy(plain)
        del _at(bad, path)[path[-1]]
        try:
            _check(camp, name, bad)
        except SpecError as exc:
            msg = str(exc)
            assert "g.json" in msg and "controllers." in msg and "fix:" in msg and len(msg.splitlines()) == 1, msg
            assert entry_path(path) in msg or f"lacks {path[-1]}" in msg, (path, msg)
        else:
            passed.append(entry_path(path))
    assert not passed, f"gain files without these entries pass the check: {passed}"


@pytest.mark.parametrize("kind", KINDS)
def test_every_entry_of_the_wrong_kind_is_refused(watched, kind):
    camp, name, plain, required = watched[kind]
    passed = []
    for path in sorted(required, key=str):
        value = _at(plain, path)[path[-1]]
        if isinstance(value, str):
            continue
        bad = copy.deepcopy(plain)
        _at(bad, path)[path[-1]] = "x" if not isinstance(value, dict) else 5.0
        try:
            _check(camp, name, bad)
        except SpecError as exc:
            assert entry_path(path) in str(exc), (path, str(exc))
        else:
            passed.append(entry_path(path))
    assert not passed, f"gain files with these entries of the wrong kind pass the check: {passed}"


def _lqr():
    return _gains("lqr")


def _gains(kind):
    camp = load_campaign(campaign_path("ci"))
    return next({k: v for k, v in g.items() if k != "_path"} for g in camp.gains.values() if g.get("kind") == kind)


PLAIN = {"A": [[0.9]], "B": [[0.0, 0.0, 0.1]], "C": [[1.0]], "D": [[0.0, 0.0, 1.0]], "dt": 0.01}


def _malformed():
    """(label, gain-file content, what the one line says)."""
    lqr_e, lqr_plant, lqr_kind = _lqr(), _lqr(), _lqr()
    del lqr_e["gears"]["2"]["controller"]["E"]
    del lqr_plant["plant"]["b_v_eq"]
    lqr_kind["kind"] = "pid"
    mpc = _gains("mpc")
    mpc["limits"]["engage_samples"] = "3"
    mpc_gear = _gains("mpc")
    mpc_gear["gears"]["nth"] = mpc_gear["gears"]["2"]
    shift = _gains("shift")
    shift["plan"]["phases"] = []
    launch = _gains("launch")
    del launch["tracking"]["ratios"]
    return [
        ("lqr without a gear's E", lqr_e, "gears.2.controller.E is missing"),
        ("lqr without a plant entry", lqr_plant, "plant.b_v_eq is missing"),
        ("an unknown design kind", lqr_kind, 'kind is "pid", not a design kind'),
        ("mpc with a text for a count", mpc, 'limits.engage_samples is "3", not a whole number'),
        ("mpc with a gear that is no gear", mpc_gear, "gears.nth is not a gear number"),
        ("shift plan without phases", shift, "plan.phases is [], not a list of tables"),
        ("launch plan without its ratios", launch, "tracking.ratios is missing"),
        ("plain law naming an unknown signal", dict(PLAIN, ref_names=["throttle"]),
         "ref_names names the unknown signal 'throttle'"),
        ("plain law with a table for A", dict(PLAIN, A={"x": 1}), "has inconsistent matrices"),
    ]


@pytest.mark.parametrize("label, gains, says", _malformed(), ids=[m[0] for m in _malformed()])
def test_verify_and_check_refuse_a_malformed_gain_file_before_any_case(tmp_path, capsys, label, gains, says):
    camp = write(tmp_path, SMALL.replace('damper = { kind = "damper", gain = 4.0 }', 'damper = "gains.json"'))
    g = tmp_path / "gains.json"
    g.write_text(json.dumps(gains))
    capsys.readouterr()
    for argv in (["verify", str(camp), "--out", str(tmp_path / "out"), "--workers", "1"], ["check", str(camp)],
                 ["check", str(g)]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0] and "gains.json" in err[0] and "fix:" in err[0], (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "gains.json"]   # no case ran, nothing kept


def test_reference_signals_are_the_simulators():
    import numpy as np

    from drivesynth.base.errors import InputError
    from drivesynth.sim.controllers import reference_signals

    class Ctrl:
        dt = 0.01

    sched = np.zeros((4, 12))
    for name in REFERENCE_SIGNALS:
        Ctrl.ref_names = (name,)
        assert reference_signals(Ctrl(), sched, 0).shape == (4, 1)
    Ctrl.ref_names = ("throttle",)
    with pytest.raises(InputError):
        reference_signals(Ctrl(), sched, 0)
