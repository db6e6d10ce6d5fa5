"""The design kinds and what each one provides: its settings, its designer, its controller loader.

A kind (``lqr``, ``mpc``, ``shift``, ``launch``) is a :class:`Kind`: the module that implements it and the
names of its settings loader, its ``design(veh, settings) -> content`` function and its
``controller_from_gains(data)``.  The modules load on first use (casadi only for the plans, osqp only for
the MPC).  On top of the table: :func:`run_design` (design and write a gain file, nothing written on bad
input), :func:`load_controller` (a gain file to a controller object, dispatching on its ``kind``),
:func:`stale_reason` / :func:`ensure_designs` (the main job's redesign of out-of-date gain files).
"""

from __future__ import annotations

import importlib
import json
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from drivesynth.base.errors import InputError
from drivesynth.spec import default_vehicle_path, load_vehicle
from drivesynth.spec.common import read_toml, repo_root
from drivesynth.synth.export import lqr_header
from drivesynth.synth.gains import check_vehicle, dumps, read_gain_file, write_gain_file, write_text_file
from drivesynth.synth.lqr import prime

__all__ = ["KINDS", "Kind", "controller_for_run", "default_out", "ensure_designs", "get_kind", "load_controller",
           "read_gain_file_kind", "run_design", "settings_kind", "stale_reason"]


@dataclass(frozen=True)
class Kind:
    """One design kind: the module that implements it and the names of its entry points."""

    name: str
    module: str
    load_settings: str
    design: str
    controller: str = "controller_from_gains"

    def load(self) -> ModuleType:
        """The implementing module (imported on first use); InputError if this installation lacks it."""
        try:
            mod = importlib.import_module(self.module)
        except ImportError as exc:
            raise InputError(f"design {self.name}: {self.module} is not available in this installation ({exc}); "
                             "fix: update drivesynth") from None
        missing = [n for n in (self.load_settings, self.design, self.controller) if not hasattr(mod, n)]
        if missing:
            raise InputError(f"design {self.name}: {self.module} has no {', '.join(missing)} in this "
                             "installation; fix: update drivesynth")
        return mod


#: kind name -> Kind
KINDS = {k.name: k for k in (
    Kind("lqr", "drivesynth.synth.lqr", "load_settings", "design"),
    Kind("mpc", "drivesynth.synth.mpc", "load_settings", "design"),
    Kind("shift", "drivesynth.synth.trajopt", "load_shift_settings", "design_shift"),
    Kind("launch", "drivesynth.synth.trajopt", "load_launch_settings", "design_launch"),
)}


def get_kind(name: str) -> Kind:
    """The :class:`Kind` called ``name``; InputError naming the known kinds otherwise."""
    if name not in KINDS:
        raise InputError(f"design: unknown kind '{name}'; fix: use one of {', '.join(KINDS)}")
    return KINDS[name]


def _root() -> Path:
    return repo_root() or Path.cwd()


def default_out(kind_name: str) -> Path:
    """The shipped gain file of a kind: controllers/gains/<kind>_default.json of the project."""
    return _root() / "controllers" / "gains" / f"{kind_name}_default.json"


def _kind_functions(kind_name: str):
    k = KINDS[kind_name]
    mod = k.load()
    return mod, getattr(mod, k.load_settings), getattr(mod, k.design)


def load_controller(path, veh=None):
    """A controller object for ``simulate()`` from a gain file (or its already-read content).

    Dispatches on the file's ``kind`` to that kind's ``controller_from_gains``; with ``veh`` the
    vehicle spec hash is checked (InputError naming the file otherwise).
    """
    data = path if isinstance(path, dict) else read_gain_file(path)
    check_vehicle(data, veh, "gain file" if isinstance(path, dict) else str(path))
    k = KINDS[data["kind"]]
    return getattr(k.load(), k.controller)(data)


def _check_out(opt: str, path: Path, suffix: str, default: bool) -> None:
    if path.suffix.lower() != suffix:
        raise InputError(f"{opt} {path}: unknown file type '{path.suffix}'; fix: use a {suffix} file")
    if path.exists() and path.is_dir():
        raise InputError(f"{opt} {path}: is a folder; fix: give a {suffix} file name")
    if not default and not path.parent.exists():
        raise InputError(f"{opt} {path}: folder {path.parent} does not exist; fix: create it first")


def run_design(kind: str, vehicle=None, settings=None, out=None, header=None, *, write=True):
    """Design ``kind`` and write its files; returns (content, summary, written paths).

    ``vehicle`` / ``settings`` / ``out`` / ``header``: paths or None for the defaults.
    """
    get_kind(kind)
    out_p = Path(out) if out is not None else default_out(kind)
    _check_out("--out", out_p, ".json", out is None)
    head_p = None
    if kind == "lqr":
        head_p = Path(header) if header is not None else out_p.with_suffix(".h")
        _check_out("--header", head_p, ".h", header is None and out is None)
    elif header is not None:
        raise InputError(f"--header: only the lqr design writes a C header (got kind {kind}); fix: drop --header")
    mod, load_settings, design = _kind_functions(kind)
    veh = load_vehicle(vehicle if vehicle is not None else default_vehicle_path())
    st = load_settings(settings)
    content = design(veh, st)
    text = dumps(content)                  # fails here (before writing) if the content is not storable
    norm = json.loads(text)
    htext = None
    if kind == "lqr":
        htext = lqr_header(norm)
    summary = mod.design_summary(norm) if hasattr(mod, "design_summary") else norm
    written = []
    if write:
        write_gain_file(out_p, content)
        written.append(out_p)
        if head_p is not None:
            write_text_file(head_p, htext)
            written.append(head_p)
    return norm, summary, written




def controller_for_run(path, veh, scen=None, plant=None):
    """The controller of gain file ``path`` for ``simulate(plant, scen, controller=...)``.

    ``veh`` is the vehicle spec the file must have been designed for (spec hash; InputError
    otherwise); ``plant`` the vehicle actually simulated (``scen.apply_to(veh)``, default ``veh``).
    With ``scen`` a controller that has ``initial_state(y0, ref0, gear)`` (the LQR) is started at
    the scenario's initial state (its ``x0``), so that its observer does not start from zero speeds.
    """
    ctrl = load_controller(path, veh)
    if scen is not None and hasattr(ctrl, "initial_state") and hasattr(ctrl, "x0"):
        prime(ctrl, veh if plant is None else plant, scen)
    return ctrl


def stale_reason(path, veh=None, settings=None):
    """Why the gain file ``path`` is out of date, or None when up to date.

    Up to date: designed for ``veh`` (default: the default vehicle; compared by spec hash) with
    the settings that ``settings`` (default: its kind's default settings file) holds now.
    """
    data = read_gain_file(path)
    kind = data.get("kind")
    if kind not in KINDS:
        return None
    veh = veh if veh is not None else load_vehicle(default_vehicle_path())
    if data.get("vehicle", {}).get("spec_hash") != veh.spec_hash:
        return f"designed for another vehicle spec (hash {str(data.get('vehicle', {}).get('spec_hash'))[:12]})"
    _, load_settings, _ = _kind_functions(kind)
    now = load_settings(settings).model_dump(mode="json")
    if dumps({"s": now}) != dumps({"s": data.get("settings")}):
        return "its design settings changed"
    return None


def ensure_designs(campaign_file, log=print):
    """Redesign every default gain file that a campaign uses and that is out of date (the main job).

    Redesigned (with the default vehicle): controllers/gains/<kind>_default.json from its kind's
    default settings, and any controllers/gains/NAME.json that has a controllers/settings/NAME.toml
    beside it (e.g. shift_3_4.json from shift_3_4.toml). Any other gain file is the user's and is
    checked, not rewritten, by the campaign. The campaign's controllers and its ``plan =`` scenarios
    are looked at. Returns the list of files written.
    """
    doc = read_toml(campaign_file)
    refs = [(f"controller {n}", s) for n, s in doc.get("controllers", {}).items()]
    refs += [(f"scenario {n}", s.get("plan")) for n, s in doc.get("scenarios", {}).items() if isinstance(s, dict)]
    written, done = [], set()
    for what, spec in refs:
        if not (isinstance(spec, str) and spec.endswith(".json")):
            continue
        p = (Path(spec) if Path(spec).is_absolute() else _root() / spec).resolve()
        if p in done:
            continue
        done.add(p)
        kind = next((k for k in KINDS if p == default_out(k).resolve()), None)
        settings = None
        if kind is None:
            st = _root() / "controllers" / "settings" / f"{p.stem}.toml"
            if p.parent != (_root() / "controllers" / "gains").resolve() or not st.exists():
                continue
            kind = read_gain_file_kind(p) if p.exists() else settings_kind(st)
            if kind not in KINDS:
                continue
            settings = st
        why = "missing" if not p.exists() else stale_reason(p, settings=settings)
        if why is None:
            continue
        log(f"  {what}: {p.name} is {why}; designing it again ({kind})")
        _, _, paths = run_design(kind, settings=settings, out=None if settings is None else p)
        written.extend(paths)
    return written


def settings_kind(path):
    """The design kind whose settings model accepts the settings file ``path`` (None if none does)."""
    for kind in KINDS:
        try:
            _kind_functions(kind)[1](path)
        except Exception:  # noqa: BLE001 - not this kind's settings
            continue
        return kind
    return None


def read_gain_file_kind(path):
    """The ``kind`` of a gain file (None if it is not a design's)."""
    try:
        return read_gain_file(path).get("kind")
    except Exception:  # noqa: BLE001 - an unreadable file is the campaign's to report, with its one line
        return None
