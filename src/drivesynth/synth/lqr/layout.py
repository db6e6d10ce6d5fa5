"""The names of the LQR design: its kind, its files, its signals, states and gear slots."""

from __future__ import annotations

from pathlib import Path

from drivesynth.spec.gears import gear_slots

__all__ = ["CONTROLLER_STATES", "DESIGN_STATES", "ESTIMATOR_STATES", "GAINS_REL", "INPUT_NAMES",
           "KIND", "REF_NAMES", "SETTINGS_REL", "controller_gears", "gains_slots"]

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


def controller_gears(n_gears: int) -> tuple[int, ...]:
    """The gear slots of a gear-scheduled controller for a vehicle with ``n_gears`` forward gears: -1 (reverse),
    0 (neutral), 1..N; slot index = gear + 1."""
    return gear_slots(n_gears)


def gains_slots(content: dict) -> tuple[int, ...]:
    """The gear slots of an LQR gain file: its designed gears and its pass-through gears together
    (-1, 0, 1..N of the vehicle it was designed for)."""
    gears = [int(g) for g in content["gears"]] + [int(g) for g in content["passthrough"]["gears"]]
    return controller_gears(max([1, *gears]))
