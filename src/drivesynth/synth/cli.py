"""The ``drivesynth design lqr|mpc|shift|launch`` verbs and the ``--controller FILE`` helper.

Wiring into the top-level parser (``drivesynth.cli``)::

    from .synth.cli import add_parsers as _add_design_parsers
    _add_design_parsers(sub)                  # in build_parser(), after the other verbs

Each verb reads the vehicle spec (``--vehicle``, default specs/vehicles/default.toml) and the
design settings (``--settings``, default controllers/settings/<kind>.toml), runs the kind's
``design(veh, settings)`` and writes the gain file (``--out``, default
controllers/gains/<kind>_default.json; for lqr also the C header, ``--header``, default the
same path with ``.h``).  Everything is computed before anything is written, so a bad input
(an :class:`~drivesynth.errors.InputError`, exit status 2) writes nothing.  ``--json``
prints the design (for lqr, per gear the discrete A, B, Q, R and K) as JSON on stdout.

The design scripts ``controllers/design_<kind>.py`` call :func:`run_design` too.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

from drivesynth.errors import InputError, run_cli

#: kind -> (module, settings loader, design function)
KINDS = {
    "lqr": ("drivesynth.synth.lqr", "load_settings", "design"),
    "mpc": ("drivesynth.synth.mpc", "load_settings", "design"),
    "shift": ("drivesynth.synth.trajopt", "load_shift_settings", "design_shift"),
    "launch": ("drivesynth.synth.trajopt", "load_launch_settings", "design_launch"),
}
HELP = {
    "lqr": "anti-shuffle LQR with Kalman filter per gear on H_m (gain file + C header)",
    "mpc": "anti-shuffle MPC on OSQP per gear on H_m",
    "shift": "gear-shift trajectory optimisation (CasADi) and its tracking law",
    "launch": "launch-from-standstill trajectory optimisation (CasADi) and its tracking law",
}


def _root() -> Path:
    from drivesynth.spec.common import repo_root

    return repo_root() or Path.cwd()


def default_out(kind: str) -> Path:
    return _root() / "controllers" / "gains" / f"{kind}_default.json"


def _kind_functions(kind: str):
    mod_name, load_name, design_name = KINDS[kind]
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise InputError(f"design {kind}: {mod_name} is not available in this installation ({exc}); "
                         "fix: update drivesynth") from None
    missing = [n for n in (load_name, design_name) if not hasattr(mod, n)]
    if missing:
        raise InputError(f"design {kind}: {mod_name} has no {', '.join(missing)} in this installation; "
                         "fix: update drivesynth")
    return mod, getattr(mod, load_name), getattr(mod, design_name)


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
    from drivesynth.spec import default_vehicle_path, load_vehicle
    from drivesynth.synth.gains import dumps, write_gain_file, write_text_file

    if kind not in KINDS:
        raise InputError(f"design: unknown kind '{kind}'; fix: use one of {', '.join(KINDS)}")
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
        from drivesynth.synth.export import lqr_header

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


def cmd_design(args) -> int:
    content, summary, written = run_design(args.kind, args.vehicle, args.settings, args.out,
                                           getattr(args, "header", None))
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
        return 0
    print(f"design {args.kind} '{content['name']}' for vehicle {content['vehicle']['name']} "
          f"(sha256 {content['vehicle']['spec_hash'][:12]}), dt {content['dt']} s")
    if args.kind == "lqr":
        print(f"  engine torque limits [{content['u_min']:g}, {content['u_max']:g}] N m "
              f"({content['limits']['u_min']}; {content['limits']['u_max']})")
        print("  gear  K (eps [N m/rad], s [N m s/rad], x_i [1/s])   shuffle f_d / zeta: open loop -> LQR"
              "   H_m loop spectral radius")
        for g, d in sorted(content["gears"].items(), key=lambda kv: int(kv[0])):
            K = d["lqr"]["K"][0]
            so, sc = d["loop"]["shuffle_open_loop"], d["loop"]["shuffle_closed_loop"]
            print(f"  {g:>4}  [{K[0]:9.3f} {K[1]:8.3f} {K[2]:8.4f}]"
                  f"                     {so['f_d_hz']:.2f} Hz / {so['zeta']:.3f} -> {sc['f_d_hz']:.2f} Hz / {sc['zeta']:.3f}"
                  f"     {d['loop']['spectral_radius']:.5f}")
    for p in written:
        print(f"  wrote {p}")
    return 0


def add_parsers(subparsers) -> argparse.ArgumentParser:
    """Add ``design`` with the sub-verbs lqr, mpc, shift, launch to a top-level ``add_subparsers()``."""
    p = subparsers.add_parser("design", help="synthesise controllers on H_m and write gain files")
    sub = p.add_subparsers(dest="kind", required=True, metavar="{lqr,mpc,shift,launch}")
    for kind in KINDS:
        s = sub.add_parser(kind, help=HELP[kind])
        s.add_argument("--vehicle", help="vehicle spec (default: specs/vehicles/default.toml)")
        s.add_argument("--settings", help=f"design settings TOML (default: controllers/settings/{kind}.toml)")
        s.add_argument("--out", help=f"gain file .json (default: controllers/gains/{kind}_default.json)")
        if kind == "lqr":
            s.add_argument("--header", help="C header .h (default: the --out path with .h)")
        s.add_argument("--json", action="store_true",
                       help="print the design as JSON" + (" (per gear the discrete A, B, Q, R and K)"
                                                          if kind == "lqr" else ""))
        s.set_defaults(func=cmd_design)
    return p


# ---------------------------------------------------------------------------
# --controller FILE (drivesynth simulate)
# ---------------------------------------------------------------------------


def controller_for_cli(path, veh, scen=None, plant=None):
    """The controller of gain file ``path`` for ``simulate(plant, scen, controller=...)``.

    ``veh`` is the vehicle spec the file must have been designed for (spec hash; InputError
    otherwise); ``plant`` the vehicle actually simulated (``scen.apply_to(veh)``, default ``veh``).
    With ``scen`` a controller that has ``initial_state(y0, ref0, gear)`` (the LQR) is started at
    the scenario's initial state (its ``x0``), so that its observer does not start from zero speeds.
    """
    from drivesynth.synth.gains import load_controller

    ctrl = load_controller(path, veh)
    if scen is not None and hasattr(ctrl, "initial_state") and hasattr(ctrl, "x0"):
        from drivesynth.synth.lqr import prime

        prime(ctrl, veh if plant is None else plant, scen)
    return ctrl


# ---------------------------------------------------------------------------
# standalone entry point (python -m drivesynth.synth.cli design lqr ...)
# ---------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="drivesynth", description="controller synthesis on H_m")
    sub = p.add_subparsers(dest="cmd", required=True)
    add_parsers(sub)
    return p


def main(argv=None) -> int:
    return run_cli(build_parser(), argv)


if __name__ == "__main__":
    sys.exit(main())


def stale_reason(path, veh=None, settings=None):
    """Why the gain file ``path`` is out of date, or None when up to date.

    Up to date: designed for ``veh`` (default: the default vehicle; compared by spec hash) with
    the settings that ``settings`` (default: its kind's default settings file) holds now.
    """
    from drivesynth.spec import default_vehicle_path, load_vehicle
    from drivesynth.synth.gains import dumps, read_gain_file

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
    import tomllib

    with open(campaign_file, "rb") as fh:
        doc = tomllib.load(fh)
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
    from drivesynth.synth.gains import read_gain_file

    try:
        return read_gain_file(path).get("kind")
    except Exception:  # noqa: BLE001 - an unreadable file is the campaign's to report, with its one line
        return None
