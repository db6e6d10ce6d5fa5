"""The entries a design's controller reads from its gain file, per kind, and their check.

A design's gain file (``"format": "drivesynth-gains/1"``) carries, beside what every design writes
(format, kind, name, vehicle, dt), the tables its kind's controller is built from: the LQR's per-gear
laws, the MPC's model, limits and per-gear estimator, a plan's tracking law, schedule and hold.  The spec
layer builds no controller, so the shape of those tables is stated here (:data:`DESIGN_ENTRIES`) and
:func:`check_design_entries` checks a gain file against it when the file is read (a campaign, ``drivesynth
check``): a missing or mistyped entry is one line naming the file and the entry, before any case runs,
instead of an error deep inside the controller while a case runs.

The reference signals a controller may ask for by name (``ref_names``) are :data:`REFERENCE_SIGNALS`,
checked here for the plain state-space laws too (:func:`check_ref_names`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from drivesynth.base.errors import SpecError
from drivesynth.spec.messages import fmt_value

__all__ = ["DESIGN_ENTRIES", "REFERENCE_SIGNALS", "check_design_entries", "check_ref_names", "entry_path"]

#: The signals a controller's ``ref_names`` may name (drivesynth.sim.controllers.reference_signals): the
#: driver's torque demand (N m), the engine oil temperature (degC) and a constant one.
REFERENCE_SIGNALS = ("T_e_demand", "t_engine", "one")


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numbers(v) -> bool:
    """A non-empty list of numbers, or of such lists (a vector or a matrix)."""
    return isinstance(v, list) and len(v) > 0 and all(_number(x) or _numbers(x) for x in v)


def _whole(v) -> bool:
    return _number(v) and math.isfinite(v) and float(v) == int(v)


#: Value kinds: (test, what a good value is).
NUM = (_number, "a number")
INT = (_whole, "a whole number")
NUMS = (_numbers, "a list of numbers")
TEXT = (lambda v: isinstance(v, str), "a text")
TABLE = (lambda v: isinstance(v, dict), "a table")
SIGNALS = (lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v), "a list of signal names")
GEARS = (lambda v: isinstance(v, list) and all(_whole(x) for x in v), "a list of gear numbers")

# A schema is a dict: key -> kind, or key -> a schema (a table with those entries), or key -> [schema] (a
# non-empty list of such tables).  A key ending in "?" is optional (absent or null); the key "*" stands for
# every entry of a table keyed by gear number (a table of gears); the key "&" lists groups of optional
# entries that come together (all of a group or none).
_LAW = {"A": NUMS, "B": NUMS, "C": NUMS, "D": NUMS, "E": NUMS}
_LQR = {
    "u_min": NUM, "u_max": NUM, "ref_names?": SIGNALS,
    "gears": {"*": {"controller": _LAW, "ratio": NUM, "k": NUM, "reference": {"a_n": NUM, "a_w": NUM}}},
    "passthrough": {**_LAW, "gears": GEARS},
    "plant": {k: NUM for k in ("T_roll", "air_coef", "v_eps", "T_offset", "b_e", "B_p", "b_v_eq")},
    "tip_out_reserve?": {"floor": NUM, "tau": NUM, "reserve_by_gear": NUMS},
}
_MPC_GEAR = {"gear": INT, "ratio": NUM, "k": NUM, "b": NUM, "Ad": NUMS, "Bd": NUMS, "kalman_gain": NUMS,
             "shaft_reference": NUMS, "Ad_gap?": NUMS, "Bd_gap?": NUMS, "kalman_gain_gap?": NUMS, "A_gap?": NUMS,
             "&": [("Ad_gap", "Bd_gap", "kalman_gain_gap", "A_gap")]}      # the estimator across the backlash gap
_MPC = {
    "settings": TABLE,
    "model": {"J_1": NUM, "J_v_eq": NUM, "T_offset": NUM, "T_roll": NUM, "air_coef": NUM, "b_e": NUM,
              "alpha_backlash?": NUM, "friction_speed?": NUMS, "friction_temperature?": NUMS,
              "friction_torque?": NUMS},
    "limits": {"full_load_speed": NUMS, "full_load_torque": NUMS, "floor_speed": NUMS, "floor_torque": NUMS,
               "torque_rate_max": NUM, "slip_speed": NUM, "release_speed?": NUM, "engage_samples": INT},
    "gears": {"*": _MPC_GEAR},
}
_PLAN = {
    "tracking": {"K_twist": NUM, "K_speed_neutral": NUM, "K_speed_slip": NUM, "K_speed_slip_i?": NUM,
                 "clutch_adapt_tau?": NUM, "T_e_min": NUM, "ref_names?": SIGNALS,
                 "clutch_model?": {"J_e": NUM, "P_max": NUM, "cap_d": NUM,
                                   "friction": {"omega": NUMS, "t_engine": NUMS, "T": NUMS}},
                 "ratios": {"*": NUM}, "full_load": {"omega": NUMS, "T": NUMS}},
    "plan": {"t_start": NUM, "t_end": NUM, "phases": [{"t0": NUM, "t_next": NUM, "mode": TEXT, "gear": INT}],
             "nodes": {"t": NUMS, "T_e": NUMS, "omega_e": NUMS, "d_ref": NUMS}},
    "schedule": {"T_e": {"value": NUMS}, "gear": {"value": NUMS}},
    "hold": {"t": NUMS, "omega_e": NUMS},
}
#: Design kind -> the entries its controller reads (beside format, kind, name, vehicle, dt).
DESIGN_ENTRIES: dict[str, dict] = {"lqr": _LQR, "mpc": _MPC, "shift": _PLAN, "launch": _PLAN}


def entry_path(path: tuple) -> str:
    """A gain-file entry as the messages name it: ``gears.2.controller.E``, ``plan.phases[0].gear``."""
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(file)"


def _walk(v: Any, schema, path: tuple, bad: Callable[[tuple, str], SpecError]) -> None:
    """Check ``v`` against ``schema`` (see the module's schemas); ``bad(path, what)`` makes the error."""
    if isinstance(schema, tuple):
        test, what = schema
        if not test(v):
            raise bad(path, f"is {fmt_value(v)}, not {what}")
        return
    if isinstance(schema, list):
        if not (isinstance(v, list) and v):
            raise bad(path, f"is {fmt_value(v)}, not a list of tables")
        for i, x in enumerate(v):
            _walk(x, schema[0], path + (i,), bad)
        return
    if not isinstance(v, dict):
        raise bad(path, f"is {fmt_value(v)}, not a table")
    if "*" in schema:
        if not v:
            raise bad(path, "is an empty table (one entry per gear expected)")
        for k, x in v.items():
            try:
                int(k)
            except ValueError:
                raise bad(path + (k,), "is not a gear number (the keys of this table are gears)") from None
            _walk(x, schema["*"], path + (k,), bad)
        return
    for group in schema.get("&", ()):
        given = [k for k in group if v.get(k) is not None]
        if given and len(given) < len(group):
            absent = next(k for k in group if k not in given)
            raise bad(path + (absent,), f"is missing (with {given[0]} given, {', '.join(group)} come together)")
    for key, sub in schema.items():
        if key == "&":
            continue
        name = key.rstrip("?")
        if v.get(name) is None:
            if key.endswith("?"):
                continue
            raise bad(path + (name,), "is missing")
        _walk(v[name], sub, path + (name,), bad)


def check_design_entries(data: dict, bad: Callable[[tuple, str], SpecError]) -> None:
    """Check the entries a design's controller reads (:data:`DESIGN_ENTRIES` of its ``kind``).

    Parameters
    ----------
    data : dict
        The gain file's content (its kind known to be a string).
    bad : callable
        ``bad(path, what)`` -> the SpecError to raise for the entry at ``path`` (a tuple of keys and list
        indices) that ``what`` describes (e.g. ``"is missing"``).

    Raises
    ------
    SpecError
        For the first entry missing or not of its kind; an unknown ``kind`` too.
    """
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in DESIGN_ENTRIES:
        raise bad(("kind",), f"is {fmt_value(kind)}, not a design kind ({', '.join(DESIGN_ENTRIES)})")
    _walk(data, {"name": TEXT, "vehicle": TABLE}, (), bad)
    _walk(data, DESIGN_ENTRIES[kind], (), bad)
    for path in (("ref_names",), ("tracking", "ref_names")):
        v: Any = data
        for k in path:
            v = v.get(k) if isinstance(v, dict) else None
        if v is not None:
            check_ref_names(v, path, bad)


def check_ref_names(names, path: tuple, bad: Callable[[tuple, str], SpecError]) -> None:
    """``ref_names``: a list of :data:`REFERENCE_SIGNALS`, each once."""
    if not (isinstance(names, list) and all(isinstance(x, str) for x in names)):
        raise bad(path, f"is {fmt_value(names)}, not a list of signal names ({', '.join(REFERENCE_SIGNALS)})")
    unknown = [x for x in names if x not in REFERENCE_SIGNALS]
    if unknown:
        raise bad(path, f"names the unknown signal {unknown[0]!r} (known: {', '.join(REFERENCE_SIGNALS)})")
    if len(set(names)) != len(names):
        raise bad(path, "names a signal twice")
