#!/usr/bin/env python3
"""Plan the launch from standstill on H_m (CasADi Opti: clutch pressure and engine torque from Open
through Slip to lock-up without stalling, under a jerk limit) and write its gain file.

    python controllers/design_launch.py [--vehicle specs/vehicles/default.toml]
                                        [--settings controllers/settings/launch.toml]
                                        [--out controllers/gains/launch_default.json] [--json]
                                        [--scenario specs/scenarios/trajopt_launch.toml]

The same as ``drivesynth design launch`` (drivesynth.synth.trajopt.load_launch_settings /
design_launch); ``--scenario`` also writes the replay scenario of the plan.  Deterministic output;
exit status 2 (nothing written) on bad input.
"""

from __future__ import annotations

import sys

from drivesynth.cli import main

if __name__ == "__main__":
    sys.exit(main(["design", "launch", *sys.argv[1:]]))
