"""The ``drivesynth design lqr|mpc|shift|launch`` verbs.

Each verb reads the vehicle spec (``--vehicle``, a file or a bare name; default the project's vehicle, the
``vehicle`` of its drivesynth.toml) and the design settings (``--settings``, a file or a bare name; default
controllers/settings/<kind>.toml of the project, else the one shipped with drivesynth), runs the kind's
``design(veh, settings)`` (:func:`drivesynth.synth.registry.run_design`) and writes the gain file
(``--out``, default controllers/gains/<settings>_<vehicle>.json under the project root, where <settings> is
the kind for its default settings file and <vehicle> the vehicle's ``meta.name``: lqr_default.json for the
default car; for lqr also the C header, ``--header``, default the same path with ``.h``; for shift and
launch, with ``--scenario FILE``, the plan's replay scenario).  Everything is computed before anything is
written, so a bad input (exit status 2) writes nothing, and the files are then replaced together or not at
all: an interrupted (exit status 130 for Ctrl-C, 143 for SIGTERM) or failed design leaves the previous files
byte for byte as they were.
``--json`` prints the design (for lqr, per gear the discrete A, B, Q, R and K) as JSON.
The design scripts ``controllers/design_<kind>.py`` run these verbs.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from drivesynth.base.errors import InputError

HELP = {
    "lqr": "anti-shuffle LQR with Kalman filter per gear on H_m (gain file + C header)",
    "mpc": "anti-shuffle MPC on OSQP per gear on H_m",
    "shift": "gear-shift trajectory optimisation (CasADi) and its tracking law",
    "launch": "launch-from-standstill trajectory optimisation (CasADi) and its tracking law",
}


def _scenario_out(path) -> Path | None:
    """The ``--scenario`` file checked before any work (a .toml in an existing folder), or None."""
    if path is None:
        return None
    p = Path(path)
    if p.suffix.lower() != ".toml":
        raise InputError(f"--scenario {p}: unknown file type '{p.suffix}'; fix: use a .toml file")
    if not p.parent.exists():
        raise InputError(f"--scenario {p}: folder {p.parent} does not exist; fix: create it first")
    return p


def cmd_design(args) -> int:
    from drivesynth.base.interrupt import Interrupted
    from drivesynth.synth.registry import run_design

    scenario = _scenario_out(getattr(args, "scenario", None))
    more = None
    if scenario is not None:
        from drivesynth.spec.plan import scenario_toml

        def more(content):
            return [("--scenario", scenario, scenario_toml(content, name=scenario.stem))]

    try:
        content, summary, written = run_design(args.kind, args.vehicle, args.settings, args.out,
                                               getattr(args, "header", None), more_files=more)
    except Interrupted as e:          # interrupted while designing: nothing was written
        e.note = e.note or "nothing written, the previous files are as they were"
        raise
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
                  f"                     {so['f_d_hz']:.2f} Hz / {so['zeta']:.3f}"
                  f" -> {sc['f_d_hz']:.2f} Hz / {sc['zeta']:.3f}"
                  f"     {d['loop']['spectral_radius']:.5f}")
    for p in written:
        print(f"  wrote {p}")
    return 0


def add_parsers(subparsers) -> argparse.ArgumentParser:
    """Add ``design`` with the sub-verbs lqr, mpc, shift, launch to a top-level ``add_subparsers()``."""
    p = subparsers.add_parser("design", help="synthesise controllers on H_m and write gain files")
    sub = p.add_subparsers(dest="kind", required=True, metavar="{lqr,mpc,shift,launch}")
    for kind in HELP:
        s = sub.add_parser(kind, help=HELP[kind])
        s.add_argument("--vehicle", help="vehicle spec, a file or a bare name (default: the project's vehicle, "
                       "drivesynth.toml)")
        s.add_argument("--settings", help=f"design settings TOML, a file or a bare name (default: "
                       f"controllers/settings/{kind}.toml of the project, else the one shipped with drivesynth)")
        s.add_argument("--out", help=f"gain file .json (default: controllers/gains/<settings>_<vehicle>.json under "
                       f"the project, e.g. {kind}_default.json for the default car)")
        if kind == "lqr":
            s.add_argument("--header", help="C header .h (default: the --out path with .h)")
        if kind in ("shift", "launch"):
            s.add_argument("--scenario", help="also write the plan's replay scenario to this .toml file "
                           "(e.g. specs/scenarios/trajopt_shift_2_3.toml)")
        s.add_argument("--json", action="store_true",
                       help="print the design as JSON" + (" (per gear the discrete A, B, Q, R and K)"
                                                          if kind == "lqr" else ""))
        s.set_defaults(func=cmd_design)
    return p



