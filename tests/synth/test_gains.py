"""The shared gain-file format: deterministic bytes, one-line errors, the vehicle check, the dispatch."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from drivesynth.base.errors import InputError
from drivesynth.spec import default_vehicle_path, load_vehicle
from drivesynth.synth import gains, registry


@pytest.fixture(scope="module")
def veh():
    return load_vehicle(default_vehicle_path())


def _content(veh, **extra):
    c = {"format": gains.FORMAT, "kind": "mpc", "name": "t", "vehicle": gains.vehicle_block(veh),
         "settings": {"b": 1, "a": 0.1}, "dt": 0.01}
    c.update(extra)
    return c


def test_same_content_same_bytes_sorted_with_final_newline(tmp_path, veh):
    a = _content(veh, gears={"2": {"K": np.array([[1.0 / 3.0, -2.5e-7]])}, "1": {"K": [[1, 2]]}})
    b = json.loads(json.dumps(gains.to_jsonable(a)))     # same values, other key order and types
    b = dict(reversed(list(b.items())))
    pa, pb = gains.write_gain_file(tmp_path / "a.json", a), gains.write_gain_file(tmp_path / "b.json", b)
    ta, tb = pa.read_bytes(), pb.read_bytes()
    assert ta == tb
    assert ta.endswith(b"}\n") and not ta.endswith(b"\n\n")
    text = ta.decode()
    assert text == json.dumps(json.loads(text), sort_keys=True, indent=2) + "\n"
    # floats survive as repr: the read-back values are the same doubles
    assert gains.read_gain_file(pa)["gears"]["2"]["K"][0][0] == 1.0 / 3.0


def test_negative_zero_written_as_zero_and_nan_refused(tmp_path, veh):
    p = gains.write_gain_file(tmp_path / "z.json", _content(veh, x=np.array([-0.0, 0.0])))
    assert "-0.0" not in p.read_text()
    with pytest.raises(ValueError, match="x"):
        gains.write_gain_file(tmp_path / "n.json", _content(veh, x=[1.0, float("nan")]))
    assert not (tmp_path / "n.json").exists()


def test_write_is_atomic_and_leaves_no_temporary_files(tmp_path, veh):
    p = tmp_path / "g.json"
    p.write_text("old")
    with pytest.raises(TypeError):
        gains.write_gain_file(p, _content(veh, bad=object()))
    assert p.read_text() == "old"                       # failed write: old file intact
    gains.write_gain_file(p, _content(veh))
    assert sorted(os.listdir(tmp_path)) == ["g.json"]
    with pytest.raises(ValueError, match="dt"):
        c = _content(veh)
        del c["dt"]
        gains.write_gain_file(p, c)


@pytest.mark.parametrize("text, fragment", [
    (None, "gain file not found"),
    ("{not json", "not valid JSON"),
    ("[1, 2]", "must be a JSON object"),
    ('{"format": "other/9", "kind": "lqr", "name": "x", "vehicle": {"name": "v", "spec_hash": "h"}, '
     '"settings": {}, "dt": 0.01}', "format"),
    ('{"format": "drivesynth-gains/1", "kind": "pid", "name": "x", "vehicle": {"name": "v", "spec_hash": "h"}, '
     '"settings": {}, "dt": 0.01}', "kind"),
    ('{"format": "drivesynth-gains/1", "kind": "lqr", "name": "x", "vehicle": {"name": "v", "spec_hash": "h"}, '
     '"settings": {}, "dt": -1}', "dt"),
    ('{"format": "drivesynth-gains/1", "kind": "lqr", "name": "x", "settings": {}, "dt": 0.01}', "vehicle"),
])
def test_read_errors_are_one_line_input_errors(tmp_path, text, fragment):
    p = tmp_path / "g.json"
    if text is not None:
        p.write_text(text)
    with pytest.raises(InputError) as ei:
        gains.read_gain_file(p)
    msg = str(ei.value)
    assert "\n" not in msg and fragment in msg and "fix:" in msg and str(p) in msg


def test_vehicle_hash_mismatch(tmp_path, veh):
    c = _content(veh, kind="lqr")
    c["vehicle"] = {"name": "other car", "spec_hash": "0" * 64}
    p = gains.write_gain_file(tmp_path / "g.json", c)
    with pytest.raises(InputError, match="designed for vehicle 'other car'.*fix: re-run the design"):
        registry.load_controller(p, veh)


def test_dispatch_on_kind(veh):
    """The committed gain files load into the controller of their kind (the real modules)."""
    from drivesynth.synth.lqr import LqrController
    from drivesynth.synth.mpc import MPCController

    root = default_vehicle_path().parents[2]
    lqr = registry.load_controller(root / "controllers" / "gains" / "lqr_default.json", veh)
    mpc = registry.load_controller(root / "controllers" / "gains" / "mpc_default.json", veh)
    assert isinstance(lqr, LqrController) and isinstance(mpc, MPCController)
    assert lqr.dt == mpc.dt == 0.01
