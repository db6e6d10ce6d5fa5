#!/usr/bin/env python3
"""Plan the gear shift on H_m (CasADi Opti, multiple shooting, minimum time under jerk / torque limits)
and write its gain file: the feedforward (T_e, P_clutch, gear lever per sample), the node trajectories
and the tracking law.

    python controllers/design_shift.py [--vehicle specs/vehicles/default.toml]
                                       [--settings controllers/settings/shift.toml]
                                       [--out controllers/gains/shift_default.json] [--json]
                                       [--scenario specs/scenarios/trajopt_shift_2_3.toml]

The same as ``drivesynth design shift`` (drivesynth.synth.trajopt.load_shift_settings /
design_shift); ``--scenario`` also writes the replay scenario of the plan (T_e = the feedforward,
P_clutch and the lever from the plan) for ``drivesynth simulate``.  Nothing time-dependent is
written, so the same inputs give byte-identical files.  Exit status 2 (nothing written) on bad
input, including a request the limits make impossible.
"""

from __future__ import annotations

import sys

from drivesynth.cli import main

if __name__ == "__main__":
    sys.exit(main(["design", "shift", *sys.argv[1:]]))
