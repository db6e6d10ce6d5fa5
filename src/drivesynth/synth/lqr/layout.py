"""The names of the LQR design: its kind, its files, its signals, states and gear slots."""

from __future__ import annotations

from pathlib import Path

from drivesynth.sim.controllers import N_GEARS

__all__ = ["CONTROLLER_GEARS", "CONTROLLER_STATES", "DESIGN_STATES", "ESTIMATOR_STATES", "GAINS_REL", "INPUT_NAMES",
           "KIND", "REF_NAMES", "SETTINGS_REL"]

KIND = "lqr"
SETTINGS_REL = Path("controllers") / "settings" / "lqr.toml"
GAINS_REL = Path("controllers") / "gains" / "lqr_default.json"
#: the reference signals the law reads (the demand and a constant one)
REF_NAMES = ("T_e_demand", "one")
#: the law's input vector v
INPUT_NAMES = ("omega_e", "omega_vehicle", "T_e_demand", "one")
#: the Kalman filter's state
ESTIMATOR_STATES = ("alpha_t", "omega_e", "omega_v", "T_load")
#: the compiled law's state: the filter's prediction and the integrator held as a torque
CONTROLLER_STATES = ESTIMATOR_STATES + ("x_u",)
#: the LQR design model's state z
DESIGN_STATES = ("eps", "s", "x_i")
#: the gear slots of a gear-scheduled controller, -1 (reverse), 0 (neutral), 1..5; slot index = gear + 1
CONTROLLER_GEARS = tuple(range(-1, N_GEARS - 1))
