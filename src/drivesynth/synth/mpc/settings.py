"""The MPC design settings, controllers/settings/mpc.toml: validation and loading."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BeforeValidator, Field, model_validator

from drivesynth.spec.common import Bool, Int, NonNeg, Num, Pos, SpecModel, problem, validate_model
from drivesynth.spec.gears import check_gears, check_per_gear
from drivesynth.synth.common.settings import TipOutReserveSettings, load_settings_file
from drivesynth.synth.common.settings import default_settings_path as kind_settings_path
from drivesynth.synth.mpc.layout import DEFAULT_SETTINGS_REL

__all__ = ["Backlash", "Estimator", "Friction", "Horizon", "Limits", "MPCSettings", "OSQPSettings", "Scaling",
           "Weights", "default_settings_path", "load_settings", "settings_from_dict"]


class Horizon(SpecModel):
    """[horizon]: the prediction horizon, the sample time and the actuator delay."""

    N: Annotated[Int, Field(ge=1, le=200)] = Field(description="the horizon length in samples (1..200)")
    dt: Pos = Field(description="the sample time in s")
    delay: Annotated[Int, Field(ge=0, le=10)] = Field(
        description="the actuator delay in samples that the prediction compensates (0..10)")


def _one_or_list(v):
    """A number as the list of one (the same weight in every gear); anything else as given."""
    return (v,) if isinstance(v, (int, float)) and not isinstance(v, bool) else v


class Weights(SpecModel):
    """[weights]: the weights of the cost (in the scaled units of [scaling])."""

    shaft_torque: NonNeg = Field(description="the weight of the shaft-torque tracking term")
    twist_rate: Annotated[tuple[NonNeg, ...], BeforeValidator(_one_or_list)] = Field(
        description="the weight of the twist-rate (shuffle) term: one number, or a list, one per forward gear 1..N "
                    "of the vehicle")
    demand: NonNeg = Field(description="the weight of the engine torque against the demand")
    move: NonNeg = Field(description="the weight of the torque moves")
    terminal: NonNeg = Field(description="the factor on the output terms of the last step")

    @model_validator(mode="after")
    def _some_output(self):
        if not self.twist_rate:
            raise problem("has no entries", "give one number, or a list with one per forward gear of the vehicle",
                          got=self.twist_rate, key="twist_rate")
        for g in range(1, len(self.twist_rate) + 1):
            if self.shaft_torque + self.twist_rate_of(g) <= 0.0:
                raise problem(f"shaft_torque and twist_rate are both 0 (gear {g}): the MPC would not act on the "
                              "driveline", "give shaft_torque or twist_rate a positive weight", got=self.twist_rate,
                              key="twist_rate")
        return self

    def twist_rate_of(self, gear: int) -> float:
        """The twist-rate weight of forward gear ``gear`` (1..N; one number applies to every gear)."""
        w = self.twist_rate
        return float(w[0] if len(w) == 1 else w[int(gear) - 1])


class Limits(TipOutReserveSettings):
    """[limits]: the gears with an MPC, the engine-torque bounds and rate, the clutch hand-over and the
    tip-out reserve."""

    gears: tuple[Int, ...] = Field(description="the gears with an MPC, a list of distinct forward gears 1..N of the "
                                               "vehicle")
    lower_bound: Literal["closed_throttle", "minus_friction"] = Field(
        description='the lower engine-torque bound, "closed_throttle" or "minus_friction"')
    t_engine: Num = Field(description="the engine temperature in degC of the friction floor")
    torque_rate_max: Pos = Field(description="the engine-torque rate limit in N m/s")
    slip_speed: Pos = Field(description="the clutch-closed threshold on |omega_e - r omega_v| in rad/s (take-over)")
    release_speed: Pos = Field(description="the clutch-slip threshold on |omega_e - r omega_v| in rad/s while the "
                                           "MPC runs (>= slip_speed)")
    engage_samples: Annotated[Int, Field(ge=1)] = Field(
        description="the number of samples below slip_speed before the MPC takes over")

    @model_validator(mode="after")
    def _gears(self):
        if not self.gears:
            raise problem("is empty", "list at least one forward gear of the vehicle, e.g. gears = [1, 2, 3]",
                          got=self.gears, key="gears")
        for g in self.gears:
            if g < 1:
                raise problem(f"gear {g} has no MPC (forward gears only)",
                              "list forward gears 1..N only; neutral and reverse pass the demand through",
                              got=self.gears, key="gears")
        if self.release_speed < self.slip_speed:
            raise problem("is below slip_speed (the hysteresis would run backwards)",
                          "set release_speed >= slip_speed", got=self.release_speed, key="release_speed")
        if len(set(self.gears)) != len(self.gears):
            raise problem("lists a gear twice", "list each gear once", got=self.gears, key="gears")
        return self


class Scaling(SpecModel):
    """[scaling]: the scales of the QP's and the estimator's variables."""

    alpha_t: Pos = Field(description="the twist scale in rad")
    omega_e: Pos = Field(description="the engine-speed scale in rad/s")
    omega_v: Pos = Field(description="the wheel-speed scale in rad/s")
    torque: Pos = Field(description="the torque scale in N m (engine side)")
    twist_rate: Pos = Field(description="the twist-rate scale in rad/s (engine side)")


class Estimator(SpecModel):
    """[estimator]: the noise levels of the steady-state Kalman filter."""

    torque_noise: Pos = Field(description="the std of the engine-torque process noise in N m")
    load_noise: Pos = Field(description="the std of the road-load random walk per sample in N m")
    omega_e_noise: Pos = Field(description="the std of the omega_e measurement noise in rad/s")
    omega_v_noise: Pos = Field(description="the std of the omega_v measurement noise in rad/s")


class Backlash(SpecModel):
    """[backlash]: the estimator's backlash-gap mode and the traverse law."""

    traverse: Bool = Field(description="the backlash-gap mode of the estimator and the traverse law, true or false")
    traverse_speed: Pos = Field(description="the target relative speed across the gap in rad/s at the wheel")
    traverse_time: Pos = Field(description="the time constant of the traverse law in s")


class Friction(SpecModel):
    """[friction]: the engine friction of the controller's model (H_m's line, or the vehicle's table at the
    measured oil temperature)."""

    model: Literal["line", "table"] = Field(
        default="line",
        description='the engine friction of the prediction, the estimator and the traverse law: "line" (H_m\'s '
                    'b_e omega_e + T_offset, linearised at 110 degC) or "table" (the friction table at the '
                    'measured engine temperature)')


class OSQPSettings(SpecModel):
    """[osqp]: the solver settings, the warm start and the call path into OSQP."""

    eps_abs: Annotated[Num, Field(gt=0, le=1e-2)] = Field(description="OSQP's absolute tolerance (0 < eps <= 1e-2)")
    eps_rel: Annotated[Num, Field(ge=0, le=1e-2)] = Field(description="OSQP's relative tolerance (0 <= eps <= 1e-2)")
    check_termination: Annotated[Int, Field(ge=1)] = Field(
        description="the iteration interval of OSQP's termination check")
    polishing: Bool = Field(description="OSQP's solution polishing, true or false")
    max_iter: Annotated[Int, Field(ge=1)] = Field(description="OSQP's iteration limit")
    rho: Pos = Field(description="OSQP's initial ADMM step rho")
    alpha: Annotated[Num, Field(gt=0, lt=2)] = Field(description="OSQP's relaxation parameter alpha (0 < alpha < 2)")
    sigma: Pos = Field(description="OSQP's primal regularisation sigma")
    adaptive_rho_interval: Annotated[Int, Field(ge=0)] = Field(
        description="the iteration interval of OSQP's rho adaptation (0: none)")
    warm_start: Literal["shift", "previous", "none"] = Field(
        description='the warm start, "shift", "previous" or "none"')
    interface: Literal["direct", "wrapper"] = Field(
        description='the call path into OSQP, "direct" (the solver object) or "wrapper" (the public API)')


class MPCSettings(SpecModel):
    """The whole controllers/settings/mpc.toml."""

    horizon: Horizon = Field(description="the [horizon] table")
    weights: Weights = Field(description="the [weights] table")
    limits: Limits = Field(description="the [limits] table")
    scaling: Scaling = Field(description="the [scaling] table")
    estimator: Estimator = Field(description="the [estimator] table")
    backlash: Backlash = Field(description="the [backlash] table")
    friction: Friction = Field(default_factory=Friction, description="the [friction] table")
    osqp: OSQPSettings = Field(description="the [osqp] table")

    def check_vehicle(self, vehicle, source: str) -> None:
        """The settings against the vehicle designed for: every MPC gear one of its forward gears, a list of
        twist-rate weights one entry per forward gear.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle.
        source : str
            The settings file, for the messages.

        Raises
        ------
        SpecError
            One line naming the key, the vehicle's gear count and the fix.
        """
        check_gears(self.limits.gears, vehicle, source, "limits.gears", forward_only=True)
        w = self.weights.twist_rate
        check_per_gear(w[0] if len(w) == 1 else w, vehicle, source, "weights.twist_rate", "weight")


def default_settings_path() -> Path:
    """The default MPC settings file.

    Returns
    -------
    Path
        controllers/settings/mpc.toml of the project, else the one shipped with drivesynth.
    """
    return kind_settings_path(DEFAULT_SETTINGS_REL)


def load_settings(path: str | os.PathLike[str] | None = None) -> MPCSettings:
    """Read and validate MPC design settings.

    Parameters
    ----------
    path : str, os.PathLike or None
        The settings file; None for controllers/settings/mpc.toml.

    Returns
    -------
    MPCSettings
        The validated settings; a one-line SpecError naming the file and the key if bad.
    """
    return load_settings_file(MPCSettings, path, DEFAULT_SETTINGS_REL)


def settings_from_dict(data, source: str = "<settings>") -> MPCSettings:
    """Validate MPC design settings given as a dict.

    Parameters
    ----------
    data : dict
        The settings' content (the tables of mpc.toml).
    source : str
        The label of the error messages.

    Returns
    -------
    MPCSettings
        The validated settings; a one-line SpecError naming ``source`` and the key if bad.
    """
    return validate_model(MPCSettings, data, source)
