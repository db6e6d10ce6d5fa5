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
import os
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from drivesynth.base.errors import InputError
from drivesynth.base.io import output_files
from drivesynth.spec import default_vehicle_path, load_vehicle
from drivesynth.spec.common import read_toml
from drivesynth.spec.names import VEHICLES_REL, find_file, find_named
from drivesynth.spec.project import defaults_root, portable, search_roots, write_root
from drivesynth.spec.relative import resolve
from drivesynth.synth.common.settings import SETTINGS_DIR, settings_file
from drivesynth.synth.export import lqr_header
from drivesynth.synth.gains import check_vehicle, dumps, read_gain_file, write_gain_file, write_text_file
from drivesynth.synth.lqr import prime

__all__ = ["GAINS_DIR", "KINDS", "Kind", "controller_for_run", "default_out", "design_recipe", "design_record",
           "ensure_designs", "get_kind", "load_controller", "settings_path",
           "read_gain_file_kind", "run_design", "settings_kind", "stale_reason"]


@dataclass(frozen=True)
class Kind:
    """One design kind: the module that implements it and the names of its entry points."""

    name: str
    module: str
    load_settings: str
    design: str
    controller: str = "controller_from_gains"
    #: The version of the kind's design code, recorded in every gain file it writes: raise it whenever a
    #: change of the design code changes what it writes, so that every gain file designed before is stale.
    version: int = 1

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


#: The folder of gain files, relative to a project (and to the defaults shipped with drivesynth).
GAINS_DIR = Path("controllers") / "gains"


def default_out(kind_name: str, vehicle_name: str = "default") -> Path:
    """Where a design writes without ``--out``: controllers/gains/<kind>_<vehicle>.json of the project.

    Parameters
    ----------
    kind_name : str
        The design kind, or the stem of the settings file it was designed from.
    vehicle_name : str, optional
        The vehicle's ``meta.name``: the file's name follows the car.

    Returns
    -------
    Path
        Under the project root (:func:`drivesynth.spec.project.write_root`), never the package.
    """
    return write_root() / GAINS_DIR / f"{kind_name}_{vehicle_name}.json"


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
    # inside the project a missing folder is made (controllers/gains/ of a new project); elsewhere it is a typo
    if not default and not path.parent.exists() and not _inside(path, write_root()):
        raise InputError(f"{opt} {path}: folder {path.parent} does not exist; fix: create it first")


def settings_path(kind: str, settings=None) -> Path:
    """The settings file a design of ``kind`` reads: ``settings`` (a path or a bare name in controllers/settings/),
    or the kind's default controllers/settings/<kind>.toml, in the project first, then in the shipped defaults."""
    return settings_file(settings, SETTINGS_DIR / f"{kind}.toml")


def design_record(kind: str, settings_p: Path) -> dict:
    """The ``design`` entry of a gain file: the design code's version and the settings file it was designed from."""
    return {"version": KINDS[kind].version, "settings_file": portable(settings_p)}


def run_design(kind: str, vehicle=None, settings=None, out=None, header=None, *, write=True, more_files=None):
    """Design ``kind`` and write its files; returns (content, summary, written paths).

    Everything is computed before anything is written; the gain file, the lqr's C header and the
    ``more_files(content)`` (a list of ``(option, path, text)``, e.g. a plan's replay scenario) then replace
    the previous files together or not at all (:func:`drivesynth.base.io.output_files`): an interrupted or
    failed design leaves every previous file as it was.

    ``vehicle`` / ``settings`` / ``out`` / ``header``: paths (or names) or None for the defaults: the
    project's vehicle, the kind's settings file, ``controllers/gains/<settings>_<vehicle>.json`` of the project
    (``<settings>`` is the kind for its default settings file: ``lqr_default.json`` for the default car).
    The gain file records the vehicle's spec hash, the settings and where they came from, and the design
    code's version (:func:`stale_reason`).
    """
    get_kind(kind)
    veh_p = Path(vehicle) if vehicle is not None else default_vehicle_path()
    veh = load_vehicle(veh_p)
    settings_p = settings_path(kind, settings)
    if out is not None:
        out_p = Path(out)
    else:
        out_p = default_out(kind if settings is None else _stem_for(settings_p.stem, veh.meta.name), veh.meta.name)
    _check_out("--out", out_p, ".json", out is None)
    head_p = None
    if kind == "lqr":
        head_p = Path(header) if header is not None else out_p.with_suffix(".h")
        _check_out("--header", head_p, ".h", header is None and out is None)
    elif header is not None:
        raise InputError(f"--header: only the lqr design writes a C header (got kind {kind}); fix: drop --header")
    mod, load_settings, design = _kind_functions(kind)
    st = load_settings(settings_p)
    if hasattr(st, "check_vehicle"):      # per-gear settings against the vehicle's gears, naming the file
        st.check_vehicle(veh, str(settings_p))
    content = dict(design(veh, st))
    content["design"] = design_record(kind, settings_p)
    text = dumps(content)                  # fails here (before writing) if the content is not storable
    norm = json.loads(text)
    htext = None
    if kind == "lqr":
        htext = lqr_header(norm)
    summary = mod.design_summary(norm) if hasattr(mod, "design_summary") else norm
    more = list(more_files(norm)) if more_files is not None else []
    written = []
    if write:
        written = [out_p] + ([head_p] if head_p is not None else []) + [p for _, p, _ in more]
        opts = ["--out"] + (["--header"] if head_p is not None else []) + [o for o, _, _ in more]
        with output_files(written, opts) as st:      # all of them or none: else the previous files stay
            write_gain_file(st[out_p], content)
            if head_p is not None:
                write_text_file(st[head_p], htext)
            for _, p, t in more:
                write_text_file(st[p], t)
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

    Up to date: designed for ``veh`` (default: the project's vehicle; compared by spec hash) with the
    settings that its settings file holds now (``settings``, else the file the gain file records, else its
    kind's default settings file) by the version of the design code this drivesynth has.
    """
    data = read_gain_file(path)
    kind = data.get("kind")
    if kind not in KINDS:
        return None
    veh = veh if veh is not None else load_vehicle(default_vehicle_path())
    if data.get("vehicle", {}).get("spec_hash") != veh.spec_hash:
        return (f"designed for another vehicle spec ({data.get('vehicle', {}).get('name')!s}, hash "
                f"{str(data.get('vehicle', {}).get('spec_hash'))[:12]}; the vehicle is {veh.meta.name}, hash "
                f"{veh.spec_hash[:12]})")
    record = data.get("design") if isinstance(data.get("design"), dict) else {}
    version = record.get("version")
    if version != KINDS[kind].version:
        if version is None:
            return f"designed before the {kind} design code recorded its version (this drivesynth has version " \
                   f"{KINDS[kind].version})"
        return f"designed by version {version} of the {kind} design code (this drivesynth has version " \
               f"{KINDS[kind].version})"
    if settings is None:
        settings = _recorded_settings(record) or settings_path(kind)
    _, load_settings, _ = _kind_functions(kind)
    # the settings in SI numbers on veh: the gain file records what its design used (relative values resolved)
    now = resolve(load_settings(settings), veh).model_dump(mode="json")
    if dumps({"s": now}) != dumps({"s": data.get("settings")}):
        return f"its design settings changed ({portable(settings)} holds other values than it was designed with)"
    return None


def _recorded_settings(record: dict) -> Path | None:
    """The settings file a gain file records (``design.settings_file``), found in the project or the defaults."""
    name = record.get("settings_file")
    if not isinstance(name, str):
        return None
    return find_file(name, write_root(), search_roots())


def design_recipe(path: Path, vehicle_name: str) -> tuple[str, Path] | None:
    """How the main job designs the gain file ``path`` again: its kind and settings file, or None.

    In each search root in turn (the project, then the shipped defaults), the first settings file of:
    controllers/settings/NAME.toml of the gain file's own name NAME; the settings file the gain file records
    (``design.settings_file``); NAME without its ``_<vehicle>`` suffix; ``<kind>.toml`` for a name
    ``<kind>_...`` (``lqr_default.json``, ``lqr_my_car.json`` -> lqr.toml; ``shift_3_4.json``,
    ``shift_3_4_my_car.json`` -> shift_3_4.toml).  So a project's own settings always come before the
    shipped ones.  None: no such settings file (the file is the user's own, checked but never rewritten).
    """
    kind = read_gain_file_kind(path) if path.exists() else None
    recorded = None
    if path.exists():
        try:
            rec = read_gain_file(path).get("design")
        except InputError:
            rec = None
        if isinstance(rec, dict) and isinstance(rec.get("settings_file"), str):
            recorded = Path(rec["settings_file"])
    stem = path.stem
    rels = [SETTINGS_DIR / f"{stem}.toml"]
    if recorded is not None:
        rels.append(recorded)
    if stem.endswith(f"_{vehicle_name}"):
        rels.append(SETTINGS_DIR / f"{stem[: -len(vehicle_name) - 1]}.toml")
    rels += [SETTINGS_DIR / f"{k}.toml" for k in KINDS if stem.startswith(f"{k}_")]
    roots = search_roots()
    cands = [rel for rel in rels if rel.is_absolute()] + [r / rel for r in roots for rel in rels
                                                          if not rel.is_absolute()]
    for st in dict.fromkeys(cands):
        if not st.is_file():
            continue
        k = kind or settings_kind(st)
        if k in KINDS:
            return k, st
    return None


def _campaign_vehicle(doc: dict, base: Path):
    """The vehicle file of a campaign's ``campaign.vehicle`` (None: the campaign's own check will say why)."""
    v = doc.get("campaign", {}).get("vehicle", "default") if isinstance(doc.get("campaign"), dict) else "default"
    if not isinstance(v, str):
        return None
    roots = search_roots()
    return find_file(v, base, roots) or find_named(v, VEHICLES_REL, roots)


def _inside(p: Path, root: Path) -> bool:
    return Path(os.path.normpath(p.absolute())).is_relative_to(root.absolute())


def _write_target(found: Path | None, spec: str) -> Path | None:
    """Where a redesigned gain file goes: the file itself when it is the project's, else the project's copy.

    A file found among the defaults shipped with drivesynth is never rewritten: its redesign goes to the
    same relative path under the project, which the campaign then finds first.  None: the file (or, when
    missing, the path the campaign gives) lies outside the project, where a redesign must not write.
    """
    root = write_root()
    if found is not None:
        for shipped in (defaults_root().absolute(), defaults_root().resolve()):    # before and after its links
            for f in (found.absolute(), found.resolve()):
                if f.is_relative_to(shipped):
                    return root / f.relative_to(shipped)
        return found if _inside(found, root) else None
    p = Path(spec)
    target = p if p.is_absolute() else root / p
    return target if _inside(target, root) else None


def _arg(path: Path, rel: Path, suffix: str = ".toml") -> str:
    """A file as a command-line argument: its bare name when that finds it, else its absolute path."""
    hit = find_named(path.stem, rel, search_roots(), suffix)
    return path.stem if hit is not None and hit.resolve() == path.resolve() else str(path.absolute())


def _design_command(kind: str, vpath: Path, st: Path, target: Path, veh_name: str) -> str:
    """The ``drivesynth design`` command that writes ``target`` (``--out`` left out where it is the default)."""
    cmd = f"drivesynth design {kind} --vehicle {_arg(vpath, VEHICLES_REL)} --settings {_arg(st, SETTINGS_DIR)}"
    default = default_out(kind if st.stem == kind else _stem_for(st.stem, veh_name), veh_name)
    if target.absolute() != default.absolute():
        cmd += f" --out {target.absolute()}"
    return cmd


def _stem_for(settings_stem: str, vehicle_name: str) -> str:
    """The gain-file stem of a settings file's stem: without a ``_<vehicle>`` suffix it already has."""
    suffix = f"_{vehicle_name}"
    return settings_stem[: -len(suffix)] if settings_stem.endswith(suffix) else settings_stem


def ensure_designs(campaign_file, log=print, *, design=True):
    """Redesign every gain file of a campaign that is missing or out of date (the main job).

    The campaign's controllers and its ``plan =`` scenarios are looked at. A gain file is redesigned when
    :func:`design_recipe` knows how (its recorded settings file, or a settings file its name points to) and
    it is missing or :func:`stale_reason` finds it out of date: designed for another vehicle spec than the
    campaign's, with other settings, or by another version of the design code. Any other gain file is the
    user's and is checked, not rewritten, by the campaign.

    Parameters
    ----------
    campaign_file : path
        The campaign.
    log : callable, optional
        Prints one line per redesign.
    design : bool, optional
        False (``verify --no-design``): raise instead of designing.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    InputError
        With ``design=False``, for the first missing or stale file: one line naming it, the reason and the
        command that designs it.
    """
    campaign_file = Path(campaign_file)
    doc = read_toml(campaign_file)
    base = campaign_file.parent
    vpath = _campaign_vehicle(doc, base)
    if vpath is None:
        return []
    try:
        veh = load_vehicle(vpath)
    except InputError:
        return []              # the campaign's own check names the problem
    ctrls = doc.get("controllers", {}) if isinstance(doc.get("controllers"), dict) else {}
    scens = doc.get("scenarios", {}) if isinstance(doc.get("scenarios"), dict) else {}
    refs = [(f"controller {n}", s.get("file") if isinstance(s, dict) and s.get("kind") == "gain_file" else s)
            for n, s in ctrls.items()]
    refs += [(f"scenario {n}", s.get("plan")) for n, s in scens.items() if isinstance(s, dict)]
    roots = search_roots()
    written, done = [], set()
    for what, spec in refs:
        if not (isinstance(spec, str) and spec.endswith(".json")):
            continue
        found = find_file(spec, base, roots)
        target = _write_target(found, spec)
        key = (found or target or Path(spec)).absolute()
        if key in done:
            continue
        done.add(key)
        recipe = design_recipe(found or target or Path(spec), veh.meta.name)
        if recipe is None:
            continue
        kind, st = recipe
        if found is not None:
            try:
                read_gain_file(found)
            except InputError:
                continue           # a malformed gain file: the campaign's check names it, in its own words
        why = "missing" if found is None else stale_reason(found, veh, settings=st)   # a bad settings file: one line
        if why is None:
            continue
        state = why if why == "missing" else f"out of date: {why}"
        if target is None:
            raise InputError(
                f"{spec}: gain file is {state}, and {found or spec} lies outside the project {write_root()}, "
                "where verify does not write; fix: name a gain file inside the project in the campaign, or design "
                f"it yourself: {_design_command(kind, vpath, st, found or Path(spec), veh.meta.name)}")
        if not design:
            raise InputError(
                f"{spec}: gain file is {state}; fix: {_design_command(kind, vpath, st, target, veh.meta.name)}, "
                "or run verify without --no-design")
        again = "" if why == "missing" else " again"
        log(f"  {what}: {Path(spec).name} is {state}; designing it{again} ({kind}, {portable(st)}, "
            f"vehicle {veh.meta.name}) into {portable(target)}")
        target.parent.mkdir(parents=True, exist_ok=True)
        _, _, paths = run_design(kind, vehicle=vpath, settings=st, out=target)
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
