"""Gain files: the one on-disk format every synthesis writes and the library loads.

A gain file ``controllers/gains/<name>.json`` is a JSON object::

    {"format": "drivesynth-gains/1", "kind": "lqr" | "mpc" | "shift" | "launch",
     "name": ..., "vehicle": {"name": ..., "spec_hash": ...},
     "settings": {...validated design settings...}, "dt": 0.01,
     ...kind-specific content (per gear under "gears": {"1": {...}, ...})}

:func:`write_gain_file` writes it deterministically (sorted keys, indent 2,
floats as ``repr``, a final newline, nothing time-dependent, atomically via a
temporary file and ``os.replace``), so the same inputs give a byte-identical
file. :func:`read_gain_file` reads one back (one-line :class:`InputError` for a
missing or malformed file); :func:`drivesynth.synth.registry.load_controller`
turns it into a controller object, dispatching on ``kind``.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.base.io import atomic_write_text
from drivesynth.spec.common import listing
from drivesynth.spec.plan import GAINS_FORMAT

FORMAT = GAINS_FORMAT
KINDS = ("lqr", "mpc", "shift", "launch")
_REQUIRED = ("format", "kind", "name", "vehicle", "settings", "dt")


def to_jsonable(obj: Any, _where: str = "") -> Any:
    """Plain JSON types from numpy arrays / scalars, tuples, nested dicts (keys as str).

    A NaN or infinity is a bug in the design (JSON cannot hold it): ValueError.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, f"{_where}.{k}" if _where else str(k)) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), _where)
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{_where}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            raise ValueError(f"gain file content {_where or '(value)'} is {x!r}; JSON holds finite numbers only")
        return 0.0 if x == 0.0 else x  # no "-0.0": the same design gives the same bytes
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"gain file content {_where or '(value)'}: cannot store {type(obj).__name__}")


def dumps(content: dict[str, Any]) -> str:
    """The exact text :func:`write_gain_file` writes."""
    return json.dumps(to_jsonable(content), sort_keys=True, indent=2, allow_nan=False) + "\n"


def write_gain_file(path: str | os.PathLike[str], content: dict[str, Any]) -> Path:
    """Write ``content`` as a gain file (deterministic bytes, atomic replace); returns the path."""
    for key in _REQUIRED:
        if key not in content:
            raise ValueError(f"gain file content lacks '{key}'")
    return write_text_file(path, dumps(content))


def write_text_file(path: str | os.PathLike[str], text: str) -> Path:
    """Atomic write of a generated text file (a gain file, the C header), creating its folder."""
    return atomic_write_text(path, text, make_parents=True)


def read_gain_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a gain file; one-line InputError if it is missing or malformed."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8-sig")       # a UTF-8 byte order mark at the start is dropped
    except FileNotFoundError:
        raise InputError(f"{path}: gain file not found; fix: check the path ({listing(p.parent, '.json')}) or run "
                         "the design (drivesynth design lqr|mpc|shift|launch)") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a gain file; fix: give the path of a .json gain file") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: gain file is not UTF-8 text; "
                         f"fix: give a .json gain file written by a design") from None
    except OSError as exc:
        raise InputError(f"{path}: gain file cannot be read ({exc.strerror or exc}); "
                         f"fix: check the file permissions") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: gain file is not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg}); "
                         "fix: re-run the design to regenerate it") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: gain file must be a JSON object (got {type(data).__name__}); "
                         "fix: re-run the design to regenerate it")
    for key in _REQUIRED:
        if key not in data:
            raise InputError(f"{path}: {key}: missing key in gain file; fix: re-run the design to regenerate it")
    if data["format"] != FORMAT:
        raise InputError(f"{path}: format: unsupported gain-file format (got {data['format']!r}); "
                         f"fix: re-run the design to write a {FORMAT!r} file")
    if data["kind"] not in KINDS:
        raise InputError(f"{path}: kind: unknown controller kind (got {data['kind']!r}); "
                         f"fix: use one of {', '.join(KINDS)}")
    veh = data["vehicle"]
    if not isinstance(veh, dict) or "spec_hash" not in veh or "name" not in veh:
        raise InputError(f"{path}: vehicle: must be a table with name and spec_hash; fix: re-run the design")
    dt = data["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise InputError(f"{path}: dt: must be a positive number (got {dt!r}); fix: re-run the design")
    return data


def check_vehicle(data: dict[str, Any], veh: Any, source: str = "gain file") -> None:
    """InputError if the gain file was designed for another vehicle than ``veh``."""
    if veh is None:
        return
    want = data["vehicle"]["spec_hash"]
    if want != veh.spec_hash:
        src = source
        raise InputError(
            f"{src}: gain file was designed for vehicle {data['vehicle']['name']!r} (hash {want[:12]}), "
            f"not for {veh.meta.name!r} (hash {veh.spec_hash[:12]}); fix: re-run the design for this vehicle")


def vehicle_block(veh: Any) -> dict[str, str]:
    """The ``"vehicle"`` entry of a gain file."""
    return {"name": veh.meta.name, "spec_hash": veh.spec_hash}


__all__ = [
    "FORMAT",
    "KINDS",
    "check_vehicle",
    "dumps",
    "read_gain_file",
    "to_jsonable",
    "vehicle_block",
    "write_gain_file",
    "write_text_file",
]
