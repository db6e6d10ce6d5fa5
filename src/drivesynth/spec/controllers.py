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
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BeforeValidator, Discriminator, Field, Tag, model_validator

from drivesynth.spec.common import Num, SpecModel, Str, _Raw, fmt_value, forbid_unknown, problem, spec_error
from drivesynth.spec.names import find_file
from drivesynth.spec.plan import GAINS_FORMAT
from drivesynth.spec.vehicle import Vehicle

__all__ = [
    "CONTROLLER_KINDS",
    "GAIN_FILE_KEYS",
    "N_GEARS",
    "PLAN_KINDS",
    "ControllerSpec",
    "Damper",
    "GainFile",
    "OpenLoop",
    "load_gain_file",
]

CONTROLLER_KINDS = ("open_loop", "damper", "gain_file")
GAIN_FILE_KEYS = ("A", "B", "C", "D", "dt")
N_GEARS = 7  # a gear-scheduled gain file stacks one matrix per gear -1..5
#: Gain-file kinds that carry a plan (a schedule of their own): a campaign replays them with ``plan =``.
PLAN_KINDS = ("shift", "launch")


class OpenLoop(SpecModel):
    """``"open_loop"``: no controller, the scenario's T_e is applied."""

    kind: Literal["open_loop"] = Field(description='the controller kind "open_loop"')


def _damper_gain(v):
    """One gain or a list of gains, numbers only (bools are not numbers here)."""
    num = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    if num(v) or (isinstance(v, list) and all(num(x) for x in v)):
        return [float(x) for x in v] if isinstance(v, list) else float(v)
    raise problem("must be a number or a list of five numbers", "give gain = K or gain = [K1, K2, K3, K4, K5] "
                  "(N m s/rad, one per forward gear)", got=v)


class Damper(SpecModel):
    """``{ kind = "damper", gain = K }``: T_e = T_demand - K (omega_e - r omega_vehicle), 100 Hz."""

    kind: Literal["damper"] = Field(description='the controller kind "damper"')
    gain: Annotated[Num | list[Num], BeforeValidator(_damper_gain)] = Field(
        description="the damper gain K in N m s/rad (any sign; negative destabilises), or five, one per gear 1..5")
    u_min: Num = Field(default=-60.0, description="the lower limit of the commanded engine torque in N m")
    u_max: Num = Field(default=145.0, description="the upper limit of the commanded engine torque in N m")

    @model_validator(mode="after")
    def _cross(self) -> Damper:
        if isinstance(self.gain, list) and len(self.gain) != 5:
            raise problem(f"lists {len(self.gain)} gains", "give one gain, or five: one per forward gear 1..5",
                          got=self.gain, key="gain")
        if not self.u_min < self.u_max:
            raise problem(f"must be < u_max = {fmt_value(self.u_max)}",
                          "give the torque limits with u_min < u_max (N m)", got=self.u_min, key="u_min")
        return self


class GainFile(SpecModel):
    """A gain-file path: a design's gain file or a plain discrete state-space law (see :func:`load_gain_file`)."""

    kind: Literal["gain_file"] = Field(description='the controller kind "gain_file"')
    file: Str = Field(description="the path of the gain file (.json), relative to the campaign or the repository")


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


def load_gain_file(name: str, base: Path, root: Path | None, file: str, key: str, vehicle: Vehicle) -> dict:
    """A gain file, in one of two forms.

    * The synthesis gain files (``drivesynth.synth.gains``, ``"format":
      "drivesynth-gains/1"``): checked here for the format, ``kind``, ``dt`` and
      that it was designed for the campaign's vehicle (its spec hash); the
      controller is built by ``drivesynth.synth.gains.load_controller`` when a
      case runs.
    * A plain discrete state-space law (no ``format`` key): ``A, B, C, D``
      (lists of rows, or stacks of 7 for a gear-scheduled law; inputs v =
      [omega_e, omega_vehicle, T_e_demand]), ``dt`` in s and optionally ``E``,
      ``u_min``, ``u_max``, ``x0``, ``name``, ``ref_names``; extra keys are kept.

    Parameters
    ----------
    name : str
        The gain-file path as written in the campaign.
    base : Path
        The folder of the campaign file (``name`` is looked up there, then in the repository).
    root : Path or None
        The repository root.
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
        If the file is missing, not a JSON object, of another format or vehicle, or inconsistent.
    """
    p = find_file(name, base, root)
    if p is None:
        raise spec_error(file, key, "gain file not found", name,
                         'give the path of a gain .json file (relative to the campaign file or the repository), '
                         '"open_loop", or an inline { kind = "damper", gain = K }')
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise spec_error(file, key, f"gain file {p} is not readable JSON ({type(exc).__name__})", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)") from None
    if not isinstance(data, dict):
        raise spec_error(file, key, f"gain file {p} is not a JSON object", name,
                         "write the gain file as a JSON object (a design's output, or A, B, C, D and dt)")
    if "format" in data:
        _check_design_gains(data, p, file, key, name, vehicle)
    else:
        missing = [k for k in GAIN_FILE_KEYS if k not in data]
        if missing:
            raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name,
                             "give the discrete state-space matrices A, B, C, D and the sample time dt, "
                             f'or a design\'s gain file ("format": "{GAINS_FORMAT}")')
        try:
            _check_state_space(data)
        except (ValueError, TypeError) as exc:
            raise spec_error(file, key, f"gain file {p} has inconsistent matrices ({exc})", name,
                             "A is n x n, B n x 3, C 1 x n, D 1 x 3 (inputs omega_e, omega_vehicle, T_e demand), "
                             "dt > 0, all finite") from None
    data = dict(data)
    data["_path"] = str(p)
    return data


def _check_design_gains(data: dict, p: Path, file: str, key: str, name: str, vehicle: Vehicle) -> None:
    """A design's gain file: its format, the keys every design writes, ``dt`` > 0 and the vehicle's spec hash."""
    if data["format"] != GAINS_FORMAT:
        raise spec_error(file, key, f"gain file {p} has an unsupported format", data["format"],
                         f'use a "{GAINS_FORMAT}" file (re-run the design)')
    missing = [k for k in ("kind", "name", "vehicle", "dt") if k not in data]
    if missing:
        raise spec_error(file, key, f"gain file {p} lacks {', '.join(missing)}", name, "re-run the design")
    dt = data["dt"]
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not dt > 0:
        raise spec_error(file, key, f"gain file {p} has dt = {dt!r}", name, "re-run the design")
    want = data["vehicle"].get("spec_hash") if isinstance(data["vehicle"], dict) else None
    if want != vehicle.spec_hash:
        raise spec_error(file, key, f"gain file {p} was designed for another vehicle (spec hash "
                         f"{str(want)[:12]}, the campaign's is {vehicle.spec_hash[:12]})", name,
                         "re-run the design for the campaign's vehicle, or set campaign.vehicle to the vehicle "
                         "it was designed for (the sweeps vary the plant around it)")


def _check_state_space(data: dict) -> None:
    """Shapes and values of a discrete state-space controller (numpy only: the spec layer runs nothing).

    Each matrix is one matrix for every gear or a stack of 7, one per gear -1..5
    (a gear-scheduled controller); v = [omega_e, omega_vehicle, references...]
    with the references named by ``ref_names`` (default one: the T_e demand).
    """
    nv = 2 + len(data.get("ref_names", ("T_e_demand",)))
    A = np.asarray(data["A"], float)
    n = A.shape[-1] if A.size else 0

    def fit(key, shape):
        M = np.asarray(data[key], float)
        if M.size == 0 and 0 in shape:
            return M
        if M.shape == (N_GEARS,) + shape or M.size == int(np.prod(shape)):
            return M.reshape((-1,) + shape) if M.ndim > len(shape) else M.reshape(shape)
        raise ValueError(f"{key} has shape {list(M.shape)}, expected {list(shape)} or {[N_GEARS, *shape]}")

    mats = [fit("A", (n, n)), fit("B", (n, nv)), fit("C", (1, n)), fit("D", (1, nv))]
    if "E" in data:
        mats.append(fit("E", (n,)))
    dt = float(data["dt"])
    if not all(np.all(np.isfinite(m)) for m in mats) or not (math.isfinite(dt) and dt > 0):
        raise ValueError("non-finite entries or dt <= 0")
    if "u_max_curve" in data:
        c = data["u_max_curve"]
        w, T = (np.asarray(x, float).ravel() for x in c) if isinstance(c, (list, tuple)) and len(c) == 2 else ((), ())
        if not (np.size(w) >= 1 and np.size(w) == np.size(T) and np.all(np.diff(w) > 0)
                and np.all(np.isfinite(w)) and np.all(np.isfinite(T))):
            raise ValueError("u_max_curve must be [[speeds rad/s, increasing], [torques N m]] of equal length")
