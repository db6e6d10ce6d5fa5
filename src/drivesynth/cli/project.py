"""The ``init`` verb: a new project folder for a car.

    drivesynth init DIR [--vehicle FILE|NAME] [--name NAME]

Exit status: 0 written, 2 bad input (nothing written).
"""

from __future__ import annotations

import shlex

__all__ = ["add_parsers", "cmd_init"]


def cmd_init(args) -> int:
    from drivesynth.spec.scaffold import init_project

    written = init_project(args.dir, vehicle=args.vehicle, name=args.name)
    print(f"project {args.dir}: {len(written)} files; next: cd {shlex.quote(str(args.dir))} && drivesynth verify ci")
    return 0


def add_parsers(sub) -> None:
    """Register ``init`` on an argparse subparsers object."""
    p = sub.add_parser("init", help="make a folder a drivesynth project for a car",
                       description="Scaffold a project: the marker drivesynth.toml, the car's spec, the requirements, "
                       "the design settings, the ci and default campaigns stated for that car, and a README. "
                       "Inside it, `drivesynth verify ci` designs the car's controllers into controllers/gains/ and "
                       "verifies them into reports/ci/.")
    p.add_argument("dir", metavar="DIR", help="the project folder (created; must not be a project already)")
    p.add_argument("--vehicle", metavar="FILE", default=None,
                   help="the car: a vehicle spec file or a shipped vehicle name (default: the default car)")
    p.add_argument("--name", metavar="NAME", default=None,
                   help="the car's name in the project: its spec's file name and the suffix of its gain files "
                   "(default: the spec's meta.name; for the default car, the folder's name)")
    p.set_defaults(func=cmd_init)
