#!/usr/bin/env python3
"""Design the anti-shuffle MPC (per gear, on H_m, solved by OSQP) and write its gain file.

    python controllers/design_mpc.py [--vehicle specs/vehicles/default.toml]
                                     [--settings controllers/settings/mpc.toml]
                                     [--out controllers/gains/mpc_default.json] [--json]

The same as ``drivesynth design mpc``: reads the vehicle spec and the design settings, runs
``drivesynth.synth.mpc.design`` and writes the gain file (vehicle spec hash, settings, the
H_m constants, the engine-torque limits and, per gear, the discrete model, the Kalman gain
and the shaft-torque reference, from which the QPs are rebuilt deterministically); nothing
time-dependent, so the same inputs give a byte-identical file.  Exit status 2 (and nothing
written) on bad input.
"""

from __future__ import annotations

import sys

from drivesynth.cli import main

if __name__ == "__main__":
    sys.exit(main(["design", "mpc", *sys.argv[1:]]))
