"""A new project folder for a car: ``drivesynth init DIR [--vehicle FILE] [--name NAME]``.

The project (:mod:`drivesynth.spec.project`) gets

* the marker ``drivesynth.toml`` naming the car;
* ``specs/vehicles/<name>.toml``: a copy of the vehicle spec (the default car when none is given), its
  ``[meta] name`` set to ``<name>``;
* ``specs/requirements/default.toml``: the shipped requirement set;
* ``controllers/settings/*.toml``: the shipped design settings (a shipped ``<stem>_<name>.toml`` tuned for
  this car is copied in place of ``<stem>.toml``);
* ``verification/campaigns/{ci,default}.toml``: a shipped ``<name>_<campaign>.toml`` tuned for this car, else
  the shipped campaigns stated for this car: its vehicle, its
  gain files ``controllers/gains/<stem>_<name>.json``, the mass ranges as fractions of its own mass, per-gear
  values and gear points for its gear count (:func:`campaign_for`);
* ``verification/counterexamples/``: empty, for the counterexamples the searches will find;
* a README of the project's commands.

Nothing is written into a folder that already holds a project marker, and nothing is written at all on bad
input (every file is prepared first, then written).
"""

from __future__ import annotations

import os
import re
import tomllib
from collections.abc import Callable
from pathlib import Path

from drivesynth.base.errors import InputError
from drivesynth.spec.common import read_text
from drivesynth.spec.names import CAMPAIGNS_REL, PLAIN_NAME, REQUIREMENTS_REL, VEHICLES_REL
from drivesynth.spec.project import MARKER, defaults_root
from drivesynth.spec.vehicle import Vehicle, load_vehicle, vehicle_path

__all__ = ["SETTINGS_REL", "campaign_for", "drop_plans", "init_project", "project_readme", "settings_for"]

SETTINGS_REL = Path("controllers") / "settings"
COUNTEREXAMPLES_REL = Path("verification") / "counterexamples"

_ABS_RANDOM = re.compile(r'"body\.M_v" = \{ uniform = \[([0-9.]+), ([0-9.]+)\] \}')
_ABS_GRID = re.compile(r'"body\.M_v" = \[([0-9., ]+)\]')
_GAIN_FILE = re.compile(r'"controllers/gains/([A-Za-z0-9_]+?)(_default)?\.json"')
_DAMPER = re.compile(r"(damper = \{ kind = \"damper\", gain = )\[([0-9., ]+)\]")
_POINTS = re.compile(r"^points = \[(.*)\](\s*#.*)?$", re.MULTILINE)


def _factor(x: float, nominal: float) -> str:
    return f"{x / nominal:.4g}"


def _per_gear(values: list[float], n: int) -> list[float]:
    """A per-gear list of the five-speed default car for ``n`` forward gears: cut, or the top gear's value
    repeated for the gears above 5th (a starting point to tune)."""
    return values[:n] if n <= len(values) else values + [values[-1]] * (n - len(values))


def campaign_for(text: str, name: str, veh: Vehicle, default_mass: float) -> str:
    """A shipped campaign's text stated for the car ``veh`` called ``name``.

    Parameters
    ----------
    text : str
        The campaign as shipped (for the default car).
    name : str
        The project's vehicle name.
    veh : Vehicle
        The project's car.
    default_mass : float
        ``body.M_v`` of the default car the shipped ranges were written for [kg].

    Returns
    -------
    str
        The campaign for this car: ``vehicle = "<name>"``; gain files ``controllers/gains/<stem>_<name>.json``;
        absolute ``body.M_v`` ranges as fractions of the car's own mass (the same fractions of the default
        car's); a per-gear damper list cut or extended to the car's gear count; gear points beyond its top
        gear dropped (``[[sweep]]`` blocks left without points are then dropped by the caller).  The
        counterexamples replayed are those of the project's own verification/counterexamples/.
    """
    n = len(veh.gearbox.ratios)
    out = re.sub(r'^vehicle = "[^"]*"', f'vehicle = "{name}"', text, count=1, flags=re.MULTILINE)
    out = _GAIN_FILE.sub(lambda m: f'"controllers/gains/{m.group(1)}_{name}.json"', out)
    out = _ABS_RANDOM.sub(
        lambda m: (f'"body.M_v" = {{ uniform = [{_factor(float(m.group(1)), default_mass)}, '
                   f'{_factor(float(m.group(2)), default_mass)}], relative = true }}'), out)
    out = re.sub(r"(relative = true \})(\s*)# kg:", r"\1\2# fractions of the car's mass:", out)
    out = _ABS_GRID.sub(
        lambda m: '"body.M_v" = { factor = [' + ", ".join(
            _factor(float(v), default_mass) for v in m.group(1).split(",")) + "] }", out)
    out = _DAMPER.sub(lambda m: m.group(1) + "[" + ", ".join(
        f"{v:g}" if v != int(v) else f"{v:.1f}" for v in _per_gear([float(x) for x in m.group(2).split(",")], n))
        + "]", out)

    def points(m: re.Match) -> str:
        pts = re.findall(r"\[(\d+), ([0-9.]+)\]", m.group(1))
        kept = [f"[{g}, {s}]" for g, s in pts if int(g) <= n]
        return f"points = [{', '.join(kept)}]{m.group(2) or ''}" if kept else "points = []"

    return _POINTS.sub(points, out)


_GEARS_LIST = re.compile(r"^(gears = )\[1, 2, 3, 4, 5\]", re.MULTILINE)
_FIVE_LIST = re.compile(r"^([A-Za-z_]+ = )\[([-0-9.eE]+(?:, [-0-9.eE]+){4})\]", re.MULTILINE)


_DESIGN_MASS = re.compile(r"^(M_v = )([0-9.]+)(\s*)# kg:", re.MULTILINE)


def settings_for(text: str, n: int, default_mass: float | None = None) -> str:
    """Design settings written for the five-speed default car, stated for another car of ``n`` forward gears.

    ``gears = [1, 2, 3, 4, 5]`` becomes every forward gear; every other list of five numbers (the per-gear
    weights and limits of the LQR and the MPC) is cut to ``n`` or extended with the top gear's value (a
    starting point to tune, said in a comment). With ``default_mass`` (the default car's ``body.M_v``), a plan's
    design mass ``M_v = X  # kg`` becomes the same fraction of the car's own mass (``{ of_M_v = f }``).
    """
    out = text
    if default_mass is not None:
        out = _DESIGN_MASS.sub(lambda m: f"{m.group(1)}{{ of_M_v = {float(m.group(2)) / default_mass:.4g} }}"
                               f"{m.group(3)}# fraction of the car's mass:", out)
    if n == 5:
        return out
    out = _GEARS_LIST.sub(lambda m: m.group(1) + "[" + ", ".join(str(g) for g in range(1, n + 1)) + "]", out)
    changed = []

    def five(m: re.Match) -> str:
        vals = m.group(2).split(", ")
        changed.append(m.group(1).split(" =")[0])
        return m.group(1) + "[" + ", ".join(vals[:n] if n <= 5 else vals + [vals[-1]] * (n - 5)) + "]"

    out = _FIVE_LIST.sub(five, out)
    if changed:
        out = (f"# Stated for {n} forward gears by drivesynth init from the five-speed default car's settings:\n"
               f"# {', '.join(changed)} {'cut to' if n < 5 else 'extended with the top gear value to'} {n} "
               "values (a starting point: tune them for this car).\n" + out)
    return out


def _drop_empty_sweeps(text: str) -> str:
    """Remove every ``[[sweep]]`` block whose points were all beyond the car's top gear."""
    blocks = re.split(r"(?m)^(?=\[\[sweep\]\])", text)
    return "".join(b for b in blocks if "\npoints = []" not in b)


def _campaign_text(camp: str, name: str, car: str, veh: Vehicle, default_mass: float) -> str:
    """The project's campaign ``camp``: a shipped ``<name>_<camp>.toml`` tuned for this car (renamed ``camp``,
    replaying the project's counterexamples), else the shipped ``<camp>.toml`` stated for the car
    (:func:`campaign_for`)."""
    tuned = defaults_root() / CAMPAIGNS_REL / f"{car}_{camp}.toml"
    if not tuned.is_file():
        text = read_text(defaults_root() / CAMPAIGNS_REL / f"{camp}.toml")
        return _drop_empty_sweeps(campaign_for(text, name, veh, default_mass))
    text = re.sub(rf'(?m)^name = "{re.escape(car)}_{camp}"', f'name = "{camp}"', read_text(tuned), count=1)
    text = re.sub(rf'(?m)^vehicle = "{re.escape(car)}"', f'vehicle = "{name}"', text, count=1)
    text = re.sub(rf'"controllers/gains/([A-Za-z0-9_]+?)_{re.escape(car)}\.json"',
                  rf'"controllers/gains/\1_{name}.json"', text)
    if not re.search(r"(?m)^replay = ", text):
        text = re.sub(r'(?m)^(method = "[a-z]+".*)$',
                      r'\1\nreplay = ["../counterexamples"]   # every file there, every run', text, count=1)
    return text


def project_readme(name: str, veh_file: str) -> str:
    """The README of a new project: its own commands."""
    return f"""# {name}: a drivesynth project

This folder is a drivesynth project (the marker is `drivesynth.toml`): every command run in it or below it
reads its files first, then the defaults shipped with drivesynth, and writes its gain files and reports here.

    {veh_file}                           the car (edit it: every number labelled S / D / E)
    specs/requirements/default.toml      the driveability requirements
    controllers/settings/*.toml          the design settings (LQR, MPC, shift and launch plans)
    verification/campaigns/ci.toml       a small campaign (about a hundred cases, under a minute)
    verification/campaigns/default.toml  the full campaign

Commands (from this folder):

    drivesynth check {veh_file}          the car's spec, with plausibility warnings
    drivesynth info                      its hybrid model: continuous and discrete states, parameters
    drivesynth verify ci                 designs the missing or out-of-date gain files into
                                         controllers/gains/, verifies, writes reports/ci/
    drivesynth verify                    the same for the full campaign (reports/default/)
    drivesynth regress BASELINE reports/ci/summary.json    a CI gate against a committed baseline

A gain file is designed again whenever the car, its settings or the design code changed;
`drivesynth verify ci --no-design` refuses instead, naming the file and the command that designs it.
"""


def _settings_files(name: str, car: str, n: int, default_mass: float) -> tuple[dict[str, str], set[str]]:
    """The design settings to copy (``file name -> text``), and the stems of the plans the car cannot make.

    A shipped ``<stem>_<car>.toml`` (settings tuned for the car copied, ``car`` its spec's own name) is copied
    as ``<stem>.toml``; settings tuned for another shipped car (``<stem>_<other car>.toml``) are left out; the
    others are stated for the car's ``n`` forward gears (:func:`settings_for`).  A shift or launch plan whose
    gears the car does not have (``condition.from_gear``, ``to_gear`` or ``gear`` above ``n``) is left out,
    and its stem returned.  The settings' gain-file names follow the project's car ``name``.
    """
    src = defaults_root() / SETTINGS_REL
    cars = {p.stem for p in (defaults_root() / VEHICLES_REL).glob("*.toml")} - {"default"}
    out, dropped = {}, set()
    for p in sorted(src.glob("*.toml")):
        if any(p.stem.endswith(f"_{c}") for c in cars):
            continue
        tuned = src / f"{p.stem}_{car}.toml"
        text = read_text(tuned) if tuned.is_file() else settings_for(read_text(p), n, default_mass)
        cond = tomllib.loads(text).get("condition", {})
        if any(isinstance(cond.get(k), int) and cond[k] > n for k in ("from_gear", "to_gear", "gear")):
            dropped.add(p.stem)
            continue
        text = re.sub(rf'(?m)^(name = "[A-Za-z0-9_]+?)_(default|{re.escape(car)})"', rf'\1_{name}"', text, count=1)
        out[f"{p.stem}.toml"] = text
    return out, dropped


def _blocks(text: str) -> list[tuple[str, str]]:
    """A TOML text cut at its table headers: ``(header, text)`` pairs, the first with header ``""``."""
    parts = re.split(r"(?m)^(?=\[)", text)
    return [(re.match(r"\[+([^\]]*)\]+", b).group(1).strip() if b.startswith("[") else "", b) for b in parts]


def drop_plans(text: str, gain_files: set[str]) -> str:
    """A campaign without the plans of ``gain_files`` (``controllers/gains/X.json`` as the campaign names them):
    their controllers, their ``plan =`` scenarios and every sweep that runs either."""
    if not gain_files:
        return text
    doc = tomllib.loads(text)
    ctrls = {k for k, v in doc.get("controllers", {}).items() if isinstance(v, str) and v in gain_files}
    scens = {k for k, v in doc.get("scenarios", {}).items() if isinstance(v, dict) and v.get("plan") in gain_files}
    out, i_sweep, skip_sweep = [], -1, False
    for header, block in _blocks(text):
        if header == "sweep" and block.startswith("[["):
            i_sweep += 1
            sw = doc["sweep"][i_sweep]
            skip_sweep = bool(ctrls & set(sw.get("controllers", [])) or scens & set(sw.get("scenarios", [])))
        elif not header.startswith("sweep."):
            skip_sweep = False
        if skip_sweep or any(header == f"scenarios.{s}" or header.startswith(f"scenarios.{s}.") for s in scens):
            continue
        if header == "controllers":
            block = "".join(line for line in block.splitlines(keepends=True)
                            if not any(re.match(rf"{re.escape(c)}\s*=", line) for c in ctrls))
        out.append(block)
    return "".join(out)


def init_project(folder: str | os.PathLike[str], vehicle: str | os.PathLike[str] | None = None,
                 name: str | None = None, log: Callable[[str], object] = print) -> list[Path]:
    """Scaffold a project for a car in ``folder`` (created if needed; must not be a project already).

    Parameters
    ----------
    folder : str or path
        The project folder.
    vehicle : str or path, optional
        The car: a vehicle spec file or a vehicle name (default: the default car shipped with drivesynth).
    name : str, optional
        The car's name in the project (default: the spec's ``meta.name``; for the default car, the folder's name).
    log : callable, optional
        One line per file written.

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    InputError
        One line naming the problem and the fix (a folder that is a project already, a bad name or vehicle);
        nothing is written then.
    """
    root = Path(folder).absolute()
    if (root / MARKER).exists():
        raise InputError(f"{folder}: is a drivesynth project already ({root / MARKER} exists); "
                         "fix: give a new or empty folder, or edit that project")
    if root.exists() and not root.is_dir():
        raise InputError(f"{folder}: is a file, not a folder; fix: give a new or empty folder")
    src = vehicle_path(vehicle) if vehicle is not None else defaults_root() / VEHICLES_REL / "default.toml"
    veh = load_vehicle(src)                      # one line naming the key of a bad spec
    given = name is not None
    if name is None:
        name = veh.meta.name if vehicle is not None else re.sub(r"[^A-Za-z0-9_-]", "_", root.name)
    if not PLAIN_NAME.match(name or ""):
        what = f"--name {name!r}" if given else f"{src}: meta.name {name!r} (the car's name in the project)"
        raise InputError(f"{what}: must be a plain name (letters, digits, _ and -); fix: give e.g. "
                         "--name my_car")
    veh_text = read_text(src)
    veh_text, n_sub = re.subn(r'(?m)^(\[meta\][^\[]*?^name = )"[^"]*"', rf'\1"{name}"', veh_text, count=1)
    if n_sub == 0:
        raise InputError(f"{src}: [meta] name: not found as a name = \"...\" line; fix: add it to the vehicle spec")
    default_veh = load_vehicle(defaults_root() / VEHICLES_REL / "default.toml")
    veh_rel = (VEHICLES_REL / f"{name}.toml").as_posix()
    files: dict[Path, str] = {
        Path(MARKER): (f'# A drivesynth project: names resolve here first, then in the defaults shipped with '
                       f'drivesynth;\n# every command writes its gain files and reports under this folder.\n\n'
                       f'[project]\nname = "{name}"\nvehicle = "{name}"     # {veh_rel}\n'),
        VEHICLES_REL / f"{name}.toml": veh_text,
        REQUIREMENTS_REL / "default.toml": read_text(defaults_root() / REQUIREMENTS_REL / "default.toml"),
        COUNTEREXAMPLES_REL / "README.md": ("# Counterexamples\n\nThe cases a worst-case search found violating a "
                                            "requirement (`drivesynth falsify`, or `drivesynth verify` with\nits "
                                            "`[falsify]` table) are kept here as one-case campaigns; the campaigns "
                                            "replay every file here on every run.\n"),
        Path("README.md"): project_readme(name, veh_rel),
    }
    settings, dropped = _settings_files(name, veh.meta.name, len(veh.gearbox.ratios), default_veh.body.M_v)
    for fname, text in settings.items():
        files[SETTINGS_REL / fname] = text
    gone = {f"controllers/gains/{stem}_{name}.json" for stem in dropped}     # as campaign_for names them
    for camp in ("ci", "default"):
        text = drop_plans(_campaign_text(camp, name, veh.meta.name, veh, default_veh.body.M_v), gone)
        files[CAMPAIGNS_REL / f"{camp}.toml"] = text
    clash = [rel for rel in files if (root / rel).exists()]
    if clash:
        raise InputError(f"{folder}: already holds {clash[0].as_posix()}; fix: give a new or empty folder")
    written: list[Path] = []
    made = [d for d in (root, *root.parents) if not d.exists()]
    try:
        for rel, text in files.items():
            p = root / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text, encoding="utf-8")
            written.append(p)
    except OSError as exc:                      # all or nothing: what was written goes again
        for q in written:
            q.unlink(missing_ok=True)
        for d in sorted({q.parent for q in written} | set(made), key=lambda d: len(d.parts), reverse=True):
            if d.is_dir() and not any(d.iterdir()) and (d in made or d.is_relative_to(root)):
                d.rmdir()
        raise InputError(f"{folder}: cannot write {exc.filename or root} ({exc.strerror or exc}); "
                         "fix: give a folder you can write to") from None
    for p in written:
        log(f"  wrote {p}")
    return written
