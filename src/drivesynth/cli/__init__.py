"""The ``drivesynth`` command line: a package of verbs that compose the stages; no logic of its own.

    drivesynth init DIR [--vehicle FILE]                      (drivesynth.cli.project)
    drivesynth info | check | simulate | reduce | compare     (drivesynth.cli.model)
    drivesynth design lqr | mpc | shift | launch              (drivesynth.cli.design)
    drivesynth verify | indices                               (drivesynth.cli.verify)
    drivesynth report | regress                               (drivesynth.cli.report)

Bad input is one line on stderr and exit status 2 (:func:`drivesynth.base.errors.run_cli`).
"""

from __future__ import annotations

import argparse

from drivesynth import __version__
from drivesynth.base.errors import run_cli
from drivesynth.cli import design, falsify, model, project, report, verify

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every verb."""
    p = argparse.ArgumentParser(prog="drivesynth", description="Driveline controller synthesis and verification "
                                "on the hybrid models H_M / H_m of Balluchi et al.")
    p.add_argument("--version", action="version", version=f"drivesynth {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True)
    project.add_parsers(sub)
    model.add_parsers(sub)
    design.add_parsers(sub)
    verify.add_parsers(sub)
    falsify.add_parsers(sub)
    report.add_parsers(sub)
    return p


def main(argv=None) -> int:
    """Run ``drivesynth`` with ``argv`` (default: the command line); returns the exit status."""
    return run_cli(build_parser(), argv)
