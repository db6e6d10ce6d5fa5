"""The [controllers] table of a campaign: controller references and the checks of their gain files.

Each controller is named as ``"open_loop"`` (the baseline: the scenario's T_e is applied), a gain-file
path (a ``.json`` written by the synthesis scripts) or an inline table ``{ kind = "damper", gain = K }``
(the speed-difference damper of :func:`drivesynth.sim.controllers.speed_difference_damper`).
:func:`load_gain_file` reads and checks a gain file before anything runs; the controller itself is built
when a case runs (the spec layer runs nothing).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Discriminator, Field, Tag, model_validator

from drivesynth.base.errors import SpecError
from drivesynth.spec.common import (
    Num,
    SpecModel,
    Str,
    _Raw,
    fmt_value,
    forbid_unknown,
    problem,
    read_text,
    spec_error,
)
from drivesynth.spec.gain_entries import check_design_entries, check_ref_names, entry_path
from drivesynth.spec.gears import n_slots
from drivesynth.spec.names import find_file, not_found
from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.spec.relative import OfFullLoad, Relative, RelativeAware, has_relative, relative, resolve
from drivesynth.spec.vehicle import Vehicle

__all__ = [
    "CONTROLLER_KINDS",
    "GAIN_FILE_KEYS",
    "PLAN_FILE_KEYS",
    "PLAN_KINDS",
    "ControllerSpec",
    "Damper",
    "GainFile",
    "OpenLoop",
    "check_gain_content",
    "check_gain_file",
    "load_gain_file",
    "resolve_damper",
]

CONTROLLER_KINDS = ("open_loop", "damper", "gain_file")
GAIN_FILE_KEYS = ("A", "B", "C", "D", "dt")
#: Gain-file kinds that carry a plan (a schedule of their own): a campaign replays them with ``plan =``.
PLAN_KINDS = ("shift", "launch")
#: What a plan's controller needs besides every design's keys: the engine-speed hold and the tracking law's
#: gains (its plan and replay schedule are checked where the campaign replays it, ``plan = FILE``).
PLAN_FILE_KEYS = ("hold", "tracking")


class OpenLoop(SpecModel):
    """``"open_loop"``: no controller, the scenario's T_e is applied."""

    kind: Literal["open_loop"] = Field(description='the controller kind "open_loop"')


def _damper_gain(v):
    """One gain or a list of gains, numbers only (bools are not numbers here)."""
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    if num(v) or (isinstance(v, list) and all(num(x) for x in v)):
        return [float(x) for x in v] if isinstance(v, list) else float(v)
    raise problem("must be a number or a list of numbers", "give gain = K or gain = [K1, K2, ...] "
                  "(N m s/rad, one per forward gear of the vehicle)", got=v)


class Damper(RelativeAware):
    """``{ kind = "damper", gain = K }``: T_e = T_demand - K (omega_e - r omega_vehicle), 100 Hz.

    The torque limits are N m or fractions of the peak of the engine's full-load curve
    (``{ of_full_load = f }``, :mod:`drivesynth.spec.relative`); the upper one is by default the peak
    itself, ``{ of_full_load = 1.0 }``.  :func:`resolve_damper` turns them into N m for the campaign's car.
    """

    kind: Literal["damper"] = Field(description='the controller kind "damper"')
    gain: Annotated[Num | list[Num], BeforeValidator(_damper_gain)] = Field(
        description="the damper gain K in N m s/rad (any sign; negative destabilises), or a list of them, one per "
                    "forward gear 1..N of the campaign's vehicle")
    u_min: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        default=-60.0, description="the lower limit of the commanded engine torque in N m, or { of_full_load = f }")
    u_max: relative(Num, OfFullLoad) = Field(  # type: ignore[valid-type]
        default=OfFullLoad(of_full_load=1.0),
        description="the upper limit of the commanded engine torque in N m, or { of_full_load = f } (f times the "
                    "peak of the engine's full-load curve; default the peak, f = 1.0)")

    @model_validator(mode="after")
    def _cross(self) -> Damper:
        if isinstance(self.gain, list) and not self.gain:    # its length is checked against the vehicle
            raise problem("lists no gains", "give one gain, or one per forward gear of the campaign's vehicle",
                          got=self.gain, key="gain")
        if has_relative(self):
            return self       # the limits are compared once resolved (resolve_damper)
        if not self.u_min < self.u_max:
            raise problem(f"must be < u_max = {fmt_value(self.u_max)}",
                          "give the torque limits with u_min < u_max (N m)", got=self.u_min, key="u_min")
        return self


class GainFile(SpecModel):
    """A gain-file path: a design's gain file or a plain discrete state-space law (see :func:`load_gain_file`)."""

    kind: Literal["gain_file"] = Field(description='the controller kind "gain_file"')
    file: Str = Field(description="the path of the gain file (.json), relative to the campaign, the project or the "
                                  "shipped defaults")


def resolve_damper(damper: Damper, vehicle: Vehicle, file: str, key: str) -> Damper:
    """A damper with its torque limits in N m on ``vehicle`` (:func:`drivesynth.spec.relative.resolve`).

    Parameters
    ----------
    damper : Damper
        The damper as validated (limits in N m or ``{ of_full_load = f }``).
    vehicle : Vehicle
        The campaign's vehicle.
    file, key : str
        The campaign file and the damper's dotted key (``controllers.NAME``), for the message.

    Returns
    -------
    Damper
        ``damper`` itself when both limits are in N m, else a damper with both in N m.

    Raises
    ------
    SpecError
        If the resolved limits are not u_min < u_max.
    """
    if not has_relative(damper):
        return damper
    lo = damper.u_min.value(vehicle) if isinstance(damper.u_min, Relative) else damper.u_min
    hi = damper.u_max.value(vehicle) if isinstance(damper.u_max, Relative) else damper.u_max
    if not lo < hi:
        raise spec_error(file, f"{key}.u_min", f"is {fmt_value(lo)} N m on vehicle {vehicle.meta.name}, not below "
                         f"u_max = {fmt_value(hi)} N m", damper.u_min,
                         "give the torque limits with u_min < u_max (N m or fractions of the full-load peak)")
    return resolve(damper, vehicle, file=f"{file}: {key}")


_KIND_MODELS: dict[str, type[SpecModel]] = {"open_loop": OpenLoop, "damper": Damper, "gain_file": GainFile}


def _controller_before(v: Any) -> Any:
    """A controller entry as a table with its ``kind`` (a string is open loop or a gain-file path)."""
    if isinstance(v, str):
        return {"kind": "open_loop"} if v == "open_loop" else {"kind": "gain_file", "file": v}
    if isinstance(v, dict):
        kind = v.get("kind")
        if kind is None:
            raise problem("missing key kind", 'add kind = "damper" (or "open_loop", "gain_file") to the inline table',
                          got=_Raw("nothing"), key="kind")
        if kind not in CONTROLLER_KINDS:
            raise problem("unknown controller kind",
                          'use kind = "damper" with gain = K, "open_loop", or give a gain-file path as a string',
                          got=kind, key="kind")
        forbid_unknown(v, _KIND_MODELS[kind], f'a {kind} controller')
        return v
    raise problem("must be \"open_loop\", a gain-file path or an inline table",
                  'write e.g. open_loop = "open_loop", lqr = "controllers/gains/lqr.json" or '
                  'damper = { kind = "damper", gain = 2.0 }', got=v)


def _controller_tag(v: Any) -> str:
    """The discriminator tag of a controller entry: ``"<kind>"``."""
    kind = v.get("kind") if isinstance(v, dict) else getattr(v, "kind", None)
    return f"<{kind}>"


ControllerSpec = Annotated[
    Annotated[
        Annotated[OpenLoop, Tag("<open_loop>")]
        | Annotated[Damper, Tag("<damper>")]
        | Annotated[GainFile, Tag("<gain_file>")],
        Discriminator(_controller_tag),
    ],
    BeforeValidator(_controller_before),
]


def load_gain_file(name: str, base: Path, roots: Sequence[Path], file: str, key: str, vehicle: Vehicle) -> dict:
    """A gain file, in one of two forms.

    * The synthesis gain files (``drivesynth.synth.gains``, ``"format":
      "drivesynth-gains/1"``): checked here for the format, ``kind``, ``dt`` and
      that it was designed for the campaign's vehicle (its spec hash); the
      controller is built by ``drivesynth.synth.gains.load_controller`` when a
      case runs.
    * A plain discrete state-space law (no ``format`` key): ``A, B, C, D``
      (lists of rows, or stacks of N + 2, one per gear slot -1, 0, 1..N of the vehicle, for a gear-scheduled
      law; inputs v =
      [omega_e, omega_vehicle, T_e_demand]), ``dt`` in s and optionally ``E``,
      ``u_min``, ``u_max``, ``x0``, ``name``, ``ref_names``; extra keys are kept.

    Parameters
    ----------
    name : str
        The gain-file path as written in the campaign.
    base : Path
        The folder of the campaign file (``name`` is looked up there, then under each search root).
    roots : sequence of Path
        The search roots (the project, then the defaults shipped with drivesynth).
    file : str
        The campaign file, for the error messages.
    key : str
        The dotted key of the entry, e.g. ``"controllers.lqr"``, for the error messages.
    vehicle : Vehicle
        The campaign's vehicle (a design's gain file must carry its spec hash).

    Returns
    -------
    dict
        The gain file's content (``dt`` in s), plus ``"_path"``: the file it was read from.

    Raises
    ------
    SpecError
        If the file is missing, not a JSON object, of another format or vehicle, or inconsistent (torque
        limits, start state, matrix shapes, a non-finite number); one line naming the file and the entry.
    """
    p = find_file(name, base, roots)
    if p is None:
        where, fix = not_found(name, base, roots, "gain", suffix=".json")
        raise spec_error(file, key, f"gain file not found; {where}", name,
                         f"{fix}; drivesynth verify designs a missing design's gain file from its settings in "
                         f'controllers/settings/ (or run drivesynth design KIND); or give "open_loop" or an inline '
                         f'{{ kind = "damper", gain = K }}')
    data = _read_json(p, file, key, name)
    check_gain_content(data, p, vehicle, file, key, name)
    data = dict(data)
    data["_path"] = str(p)
    return data


def check_gain_file(path: str | Path, vehicle: Vehicle | None = None) -> dict:
    """The checks :func:`load_gain_file` makes, on a gain file named on its own (``drivesynth check``).

    Parameters
    ----------
    path : str or Path
        The gain file (.json).
    vehicle : Vehicle, optional
        The vehicle a design's gain file must have been designed for (its spec hash); None skips that
        check.

    Returns
    -------
    dict
        The gain file's content (``dt`` in s).

    Raises
    ------
    SpecError
        One line naming the file and the entry, as :func:`load_gain_file`.
    """
    p = Path(path)
    read_text(p, "gain file")     # missing, a folder, unreadable: one line naming where it looked
    data = _read_json(p, str(p), "(file)", str(p))
    check_gain_content(data, p, vehicle, str(p), "(file)", str(p))
    return data


def _read_json(p: Path, file: str, key: str, name: str) -> dict:
    """A gain file's JSON object (a UTF-8 byte order mark at its start is dropped)."""
    try:
        data = json.loads(p.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as exc:
        raise spec_error(file, key, f"gain file {p} is not readable JSON (line {exc.lineno}, column {exc.colno}: "
                         f"{exc.msg})", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise spec_error(file, key, f"gain file {p} is not readable JSON ({type(exc).__name__})", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)") from None
    if not isinstance(data, dict):
        raise spec_error(file, key, f"gain file {p} is not a JSON object", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)")
    return data


def check_gain_content(data: dict, p: Path, vehicle: Vehicle | None, file: str, key: str, name: str) -> None:
    """Every check of a gain file's content: a design's (format, keys, dt, vehicle, numbers, shapes,
    torque limits) or a plain state-space law's (keys, shapes, finite numbers, torque limits, start state).

    Parameters
    ----------
    data : dict
        The gain file's JSON object.
    p : Path
        The file it was read from.
    vehicle : Vehicle or None
        The vehicle a design's gain file must carry the spec hash of (None: not checked).
    file, key, name : str
        The file, the dotted key and the gain file as written there, for the messages.

    Raises
    ------
    SpecError
        On the first problem, one line.
    """
    if "format" in data:
        _check_design_gains(data, p, file, key, name, vehicle)
        fix = f"re-run the design (drivesynth design {data['kind']})" if isinstance(data["kind"], str) else \
            "re-run the design"
        check_design_entries(data, lambda path, what: _gain_error(name, f"{entry_path(path)} {what}", fix, file, key))
        _check_design_numbers(data, name, file, key)
        _check_plain_limits(data, name, file, key, design=True)
        try:
            _check_curve(data)
        except (ValueError, TypeError) as exc:
            raise _gain_error(name, str(exc), "re-run the design", file, key) from None
    else:
        missing = [k for k in GAIN_FILE_KEYS if k not in data]
        if missing:
            raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name,
                             "give the discrete state-space matrices A, B, C, D and the sample time dt, "
                             f'or a design\'s gain file ("format": "{GAINS_FORMAT}")')
        if "ref_names" in data:
            check_ref_names(data["ref_names"], ("ref_names",), lambda path, what: _gain_error(
                name, f"{entry_path(path)} {what}", "name only the signals T_e_demand, t_engine or one, each once",
                file, key))
        try:
            _check_state_space(data, vehicle)
        except (ValueError, TypeError) as exc:
            raise spec_error(file, key, f"gain file {p} has inconsistent matrices ({exc})", name,
                             "A is n x n, B n x 3, C 1 x n, D 1 x 3 (inputs omega_e, omega_vehicle, T_e demand), "
                             "dt > 0, all finite") from None
        _check_plain_limits(data, name, file, key)


def _check_design_gains(data: dict, p: Path, file: str, key: str, name: str, vehicle: Vehicle | None) -> None:
    """A design's gain file: its format, the keys every design writes, ``dt`` > 0 and the vehicle's spec hash."""
    if data["format"] != GAINS_FORMAT:
        raise spec_error(file, key, f"gain file {p} has an unsupported format", data["format"],
                         f'use a "{GAINS_FORMAT}" file (re-run the design)')
    missing = [k for k in ("kind", "name", "vehicle", "dt") if k not in data]
    if data.get("kind") in PLAN_KINDS:
        missing += [k for k in PLAN_FILE_KEYS if k not in data]
    if missing:
        raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name, "re-run the design")
    dt = data["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise spec_error(file, key, f"gain file {p} has dt = {dt!r}", name, "re-run the design")
    want = data["vehicle"].get("spec_hash") if isinstance(data["vehicle"], dict) else None
    if vehicle is not None and want != vehicle.spec_hash:
        raise spec_error(file, key, f"gain file {p} was designed for another vehicle (spec hash "
                         f"{str(want)[:12]}, the campaign's is {vehicle.spec_hash[:12]})", name,
                         "re-run the design for the campaign's vehicle, or set campaign.vehicle to the vehicle "
                         "it was designed for (the sweeps vary the plant around it)")


def _check_state_space(data: dict, vehicle: Vehicle | None = None) -> None:
    """Shapes and values of a discrete state-space controller (numpy only: the spec layer runs nothing).

    Each matrix is one matrix for every gear or a stack of N + 2, one per gear slot -1, 0, 1..N of the
    vehicle (a gear-scheduled controller; without a vehicle any stack of at least 3 slots); v =
    [omega_e, omega_vehicle, references...] with the references named by ``ref_names`` (default one: the
    T_e demand).
    """
    nv = 2 + len(data.get("ref_names", ("T_e_demand",)))
    A = np.asarray(data["A"], float)
    n = A.shape[-1] if A.size else 0
    slots = n_slots(vehicle.n_gears) if vehicle is not None else None

    def fit(key, shape):
        M = np.asarray(data[key], float)
        if M.size == 0 and 0 in shape:
            return M
        stacked = M.ndim == len(shape) + 1 and M.shape[1:] == shape
        if stacked and (M.shape[0] == slots if slots is not None else M.shape[0] >= 3):
            return M
        if M.size == int(np.prod(shape)):
            return M.reshape(shape)
        stack = [slots if slots is not None else "N + 2", *shape]
        raise ValueError(f"{key} has shape {list(M.shape)}, expected {list(shape)} or {stack} (one per gear slot "
                         f"-1, 0, 1..N{'' if vehicle is None else f' = {vehicle.n_gears}'})")

    mats = [fit("A", (n, n)), fit("B", (n, nv)), fit("C", (1, n)), fit("D", (1, nv))]
    if "E" in data:
        mats.append(fit("E", (n,)))
    dt = float(data["dt"])
    if not all(np.all(np.isfinite(m)) for m in mats) or not (math.isfinite(dt) and dt > 0):
        raise ValueError("non-finite entries or dt <= 0")
    _check_curve(data)


def _check_curve(data: dict) -> None:
    """The optional ``u_max_curve``: [[speeds in rad/s, increasing], [torques in N m]] of equal length."""
    if "u_max_curve" in data:
        c = data["u_max_curve"]
        w, T = (np.asarray(x, float).ravel() for x in c) if isinstance(c, (list, tuple)) and len(c) == 2 else ((), ())
        if not (np.size(w) >= 1 and np.size(w) == np.size(T) and np.all(np.diff(w) > 0)
                and np.all(np.isfinite(w)) and np.all(np.isfinite(T))):
            raise ValueError("u_max_curve must be [[speeds rad/s, increasing], [torques N m]] of equal length")


def _gain_error(name: str, what: str, fix: str, file: str, key: str) -> SpecError:
    """The one-line error ``<gain file>: <what> (<key> of <campaign>); fix: <fix>`` (without the campaign
    part for a gain file checked on its own)."""
    where = "" if file == name else f" ({key} of {file})"
    return SpecError(" ".join(f"{name}: {what}{where}; fix: {fix}".split()))


def _check_plain_limits(data: dict, name: str, file: str, key: str, design: bool = False) -> None:
    """A gain file's torque limits (u_min < u_max, N m, where given) and a plain law's start state (one
    entry per state).  ``design``: a design's gain file, whose fix is to design it again."""
    lim = {}
    for k, default in (("u_min", -math.inf), ("u_max", math.inf)):
        v = data.get(k, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise _gain_error(name, f"{k} is {fmt_value(v)}, not a number",
                              "re-run the design" if design else f"give {k} as a torque in N m "
                              "(or leave it out: unbounded)", file, key)
        lim[k] = v
    if not lim["u_min"] < lim["u_max"]:
        raise _gain_error(name, f"u_min {fmt_value(lim['u_min'])} is not below u_max {fmt_value(lim['u_max'])}",
                          "re-run the design (check the [limits] of its settings)" if design
                          else "give the torque limits with u_min < u_max (N m)", file, key)
    if design:
        return
    if data.get("x0") is not None and "A" in data:
        n = np.asarray(data["A"], float).shape[-1] if np.size(data["A"]) else 0
        try:
            x0 = np.asarray(data["x0"], float)
        except (ValueError, TypeError):
            x0 = None
        if x0 is None or x0.ndim != 1:
            raise _gain_error(name, "x0 is not a list of numbers", f"give x0 as {n} numbers, one per controller "
                              "state (or leave it out: zeros)", file, key)
        if x0.size != n:
            raise _gain_error(name, f"x0 has {x0.size} entries, the controller has {n} states",
                              f"give x0 with {n} numbers, one per controller state (or leave it out: zeros)",
                              file, key)
        if not np.all(np.isfinite(x0)):
            raise _gain_error(name, "x0 holds a non-finite number", "give finite start states", file, key)


def _entry_name(path: tuple) -> str:
    """A gain-file entry as the messages name it: ``gear 2 D`` for ``gears.2.controller.D``."""
    parts = [str(x) for x in path if not isinstance(x, int)]
    if len(parts) >= 2 and parts[0] == "gears":
        rest = parts[2:] if parts[2:3] != ["controller"] else parts[3:]
        return " ".join([f"gear {parts[1]}", ".".join(rest)]).strip()
    return ".".join(parts) or "(value)"


def _non_finite(v, path: tuple = ()) -> tuple | None:
    """The path of the first non-finite number in a JSON value, or None."""
    if isinstance(v, float):
        return None if math.isfinite(v) else path
    if isinstance(v, dict):
        items = v.items()
    elif isinstance(v, list):
        items = enumerate(v)
    else:
        return None
    for k, x in items:
        bad = _non_finite(x, path + (k,))
        if bad is not None:
            return bad
    return None


def _state_space_blocks(v, path: tuple = ()):
    """Every ``{A, B, C, D}`` table in a design's gain file, with its path (a per-gear controller law)."""
    if isinstance(v, dict):
        if all(k in v for k in ("A", "B", "C", "D")):
            yield path, v
        for k, x in v.items():
            yield from _state_space_blocks(x, path + (k,))


def _check_design_numbers(data: dict, name: str, file: str, key: str) -> None:
    """A design's gain file: every number finite, every state-space law's matrices of consistent shapes."""
    bad = _non_finite(data)
    if bad is not None:
        raise _gain_error(name, f"{_entry_name(bad)} holds a non-finite number", "re-run the design", file, key)
    for path, law in _state_space_blocks(data):
        try:
            mats = {k: np.asarray(law[k], float) for k in ("A", "B", "C", "D", "E") if k in law}
        except (ValueError, TypeError):
            raise _gain_error(name, f"{_entry_name(path + ('A',))}..D are not matrices of numbers",
                              "re-run the design", file, key) from None
        A, B = mats["A"], mats["B"]
        n = A.shape[0] if A.ndim == 2 else -1
        m = B.shape[1] if B.ndim == 2 else -1
        q = mats["C"].shape[0] if mats["C"].ndim == 2 else -1
        want = {"A": (n, n), "B": (n, m), "C": (q, n), "D": (q, m), "E": (n,)}
        for k, M in mats.items():
            if min(want[k]) < 0 or M.shape != want[k]:
                exp = list(want[k]) if min(want[k]) >= 0 else "a matrix"
                raise _gain_error(name, f"{_entry_name(path + (k,))} has shape {list(M.shape)}, expected {exp} "
                                  "(A is n x n, B n x m, C q x n, D q x m)", "re-run the design", file, key)
