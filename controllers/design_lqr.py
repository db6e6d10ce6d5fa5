#!/usr/bin/env python3
"""Design the anti-shuffle LQR + Kalman filter (per gear, on H_m) and write its gain file and C header.

    python controllers/design_lqr.py [--vehicle specs/vehicles/default.toml]
                                     [--settings controllers/settings/lqr.toml]
                                     [--out controllers/gains/lqr_default.json]
                                     [--header controllers/gains/lqr_default.h] [--json]

The same as ``drivesynth design lqr``: reads the vehicle spec and the design settings, runs
``drivesynth.synth.lqr.design`` and writes the gain file (vehicle spec hash, settings, per
gear the discrete design matrices, the LQR and Kalman gains and the whole controller) and the
C header; nothing time-dependent, so the same inputs give byte-identical files.  Exit status 2
(and nothing written) on bad input.
"""

from __future__ import annotations

import sys

from drivesynth.cli import main

if __name__ == "__main__":
    sys.exit(main(["design", "lqr", *sys.argv[1:]]))
