"""Vehicle spec: the parameters of the detailed driveline model H_M.

SI units everywhere (angles in rad, speeds in rad/s, torques in N m). The
sections follow section 2 of the paper (Balluchi et al.); see
``specs/vehicles/default.toml`` for the reference car and the source of each
number.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Annotated

from pydantic import Field, model_validator

from drivesynth.spec.common import (
    Int,
    NonNeg,
    Num,
    Pos,
    SpecDocument,
    SpecModel,
    Str,
    _Raw,
    apply_dotted,
    fmt_value,
    list_check,
    problem,
    read_toml,
    require_order,
    require_same_length,
    spec_error,
)
from drivesynth.spec.gears import check_gear
from drivesynth.spec.names import VEHICLES_REL, find_file, find_named, is_bare, missing_named_file
from drivesynth.spec.project import MARKER, defaults_root, find_project, project_file, search_roots

Temperature = Annotated[Num, Field(ge=-40, le=150)]


class Meta(SpecModel):
    """[meta]"""

    name: Str = Field(description="a short name of the vehicle")
    description: Str = Field(description="a one-line description of the vehicle")


class Engine(SpecModel):
    """[engine]: crankshaft + flywheel, eq. (2); friction table T_fric(omega, t_engine)."""

    J_e: Pos = Field(description="the crankshaft+flywheel inertia in kg m^2")
    idle_speed: Pos = Field(description="the idle speed in rad/s")
    max_speed: Pos = Field(description="the maximum engine speed in rad/s")
    friction_speed: Annotated[
        tuple[NonNeg, ...], list_check(min_n=3, increasing=True, first=0.0)
    ] = Field(description="the speed axis of the friction table in rad/s (starting at 0.0)")
    friction_temperature: Annotated[
        tuple[Temperature, ...], list_check(min_n=1, increasing=True)
    ] = Field(description="the oil temperature axis of the friction table in degC (-40 to 150)")
    friction_torque: tuple[tuple[NonNeg, ...], ...] = Field(
        description="the friction torque table in N m (one row per temperature, one column per speed)"
    )
    full_load_speed: Annotated[tuple[Pos, ...], list_check(min_n=2, increasing=True)] = Field(
        description="the speed axis of the full-load torque curve in rad/s"
    )
    full_load_torque: tuple[Pos, ...] = Field(description="the full-load engine torque in N m")

    @model_validator(mode="after")
    def _cross(self) -> Engine:
        require_order(self, "max_speed", ">", "idle_speed",
                      "give the maximum engine speed in rad/s, above the idle speed")
        n_t, n_w = len(self.friction_temperature), len(self.friction_speed)
        if len(self.friction_torque) != n_t:
            raise problem(
                f"must have one row per friction_temperature entry ({n_t} rows), has {len(self.friction_torque)}",
                "give one list of friction torques per temperature in friction_temperature",
                got=self.friction_torque, key="friction_torque",
            )
        for i, row in enumerate(self.friction_torque):
            if len(row) != n_w:
                raise problem(
                    f"must have one entry per friction_speed entry ({n_w}), has {len(row)}",
                    "give one friction torque in N m per speed in friction_speed",
                    got=row, key=("friction_torque", i),
                )
        require_same_length(self, "full_load_torque", "full_load_speed",
                            "give one full-load torque in N m per speed in full_load_speed")
        return self


class Clutch(SpecModel):
    """[clutch]: clutch plate, eqs. (3)-(6)."""

    J_clutch: Pos = Field(description="the clutch plate inertia in kg m^2")
    n_s: Annotated[Int, Field(ge=1)] = Field(description="the number of friction surfaces (integer)")
    R_ext: Pos = Field(description="the outer friction radius in m")
    R_int: NonNeg = Field(description="the inner friction radius in m (0 <= R_int < R_ext)")
    mu_s: Pos = Field(description="the static friction coefficient")
    mu_d_slip_speed: Annotated[tuple[NonNeg, ...], list_check(min_n=1, increasing=True, first=0.0)] = Field(
        description="the slip-speed axis of the kinetic friction table in rad/s (starting at 0.0)"
    )
    mu_d: tuple[Pos, ...] = Field(description="the kinetic friction coefficients, one per slip speed")
    P_max: Pos = Field(description="the fully engaged clamp pressure in Pa")
    stick_band: Annotated[NonNeg, Field(lt=0.1)] = Field(
        description="the relative stick band of the clutch lock-up test (0 <= x < 0.1)"
    )

    @model_validator(mode="after")
    def _cross(self) -> Clutch:
        require_order(self, "R_int", "<", "R_ext", "give the inner friction radius in m, smaller than R_ext")
        require_same_length(self, "mu_d", "mu_d_slip_speed",
                            "give one kinetic friction coefficient per slip speed in mu_d_slip_speed")
        if self.mu_s < self.mu_d[0]:
            raise problem(
                f"must be >= mu_d[0] = {fmt_value(self.mu_d[0])} (static friction below kinetic friction)",
                "raise mu_s (typically 1.0 to 1.5 times mu_d) or lower mu_d",
                got=self.mu_s, key="mu_s",
            )
        return self

    def capacity(self, pressure: float) -> float:
        """Static torque capacity mu_s n_s (2 pi / 3) (R_ext^3 - R_int^3) P.

        Parameters
        ----------
        pressure : float
            The clamp pressure P in Pa.

        Returns
        -------
        float
            The capacity in N m.
        """
        return self.mu_s * self.n_s * (2.0 * math.pi / 3.0) * (self.R_ext**3 - self.R_int**3) * pressure


class ClutchSprings(SpecModel):
    """[clutch_springs]: 8-segment piecewise-linear damper characteristic through (0, 0), eq. (7)."""

    breakpoints: Annotated[tuple[Num, ...], list_check(n=7, increasing=True)] = Field(
        description="the 7 torsion-angle breakpoints of the spring characteristic in rad"
    )
    stiffness: Annotated[tuple[Pos, ...], list_check(n=8)] = Field(
        description="the 8 segment stiffnesses in N m/rad"
    )
    damping: Annotated[tuple[NonNeg, ...], list_check(n=8)] = Field(
        description="the 8 segment damping coefficients in N m s/rad"
    )


class Suspension(SpecModel):
    """[suspension]: engine block roll on its mounts, eqs. (8)-(9)."""

    J_b: Pos = Field(description="the cylinder block roll inertia in kg m^2")
    k_low: Pos = Field(description="the mount stiffness inside +-alpha_1 in N m/rad")
    k_high: Pos = Field(description="the mount stiffness beyond +-alpha_1 in N m/rad")
    alpha_1: Pos = Field(description="the mount knee angle in rad")
    B_low: NonNeg = Field(description="the mount damping inside +-alpha_1 in N m s/rad")
    B_high: NonNeg = Field(description="the mount damping beyond +-alpha_1 in N m s/rad")


class Gearbox(SpecModel):
    """[gearbox]: eqs. (10)-(12)."""

    ratios: Annotated[tuple[Pos, ...], list_check(min_n=1, decreasing=True)] = Field(
        description="the forward gear ratios (input/output speed), one per forward gear, gear 1 first"
    )
    reverse_ratio: Pos = Field(description="the reverse gear ratio as a positive number (the model applies the sign)")
    tau_diff: Pos = Field(description="the final drive ratio (input/output speed)")
    J_p: Pos = Field(description="the primary axle inertia in kg m^2")
    k_p: Pos = Field(description="the primary axle stiffness in N m/rad")
    B_p: NonNeg = Field(description="the primary axle viscous friction in N m s/rad")
    B_ps: NonNeg = Field(description="the primary axle torsional damping in N m s/rad")
    J_s: Pos = Field(description="the secondary axle inertia in kg m^2")
    B_s: NonNeg = Field(description="the secondary axle viscous friction in N m s/rad")
    J_d: Pos = Field(description="the differential inertia in kg m^2")
    B_d: NonNeg = Field(description="the differential viscous friction in N m s/rad")


class SemiAxle(SpecModel):
    """[semi_axle]: half-shafts with backlash, eqs. (13)-(17)."""

    k_l: Pos = Field(description="the left half-shaft stiffness in N m/rad")
    k_r: Pos = Field(description="the right half-shaft stiffness in N m/rad")
    b_sma: NonNeg = Field(description="the half-shaft damping in N m s/rad")
    alpha_backlash: NonNeg = Field(
        description="the backlash half-gap alpha in rad at the wheel (total gap is twice this)"
    )


class Wheel(SpecModel):
    """[wheel]: the two driven wheel groups, eq. (18)."""

    J_w: Pos = Field(description="the inertia of the two driven wheel groups in kg m^2")
    b_w: NonNeg = Field(description="the hub bearing viscous friction in N m s/rad")


class Tire(SpecModel):
    """[tire]: torsional hysteresis of the two driven tires, eqs. (19)-(23)."""

    k_lin: Pos = Field(description="the linear torsional stiffness of the two driven tires in N m/rad")
    k_hyst: Pos = Field(description="the hysteresis-branch stiffness of the two tires in N m/rad (> k_lin)")
    alpha_l: Pos = Field(description="the hysteresis torsion angle alpha_l in rad")
    b_t: NonNeg = Field(description="the torsional damping of the two tires in N m s/rad")
    R_eff: Pos = Field(description="the effective rolling radius in m")

    @model_validator(mode="after")
    def _cross(self) -> Tire:
        require_order(self, "k_hyst", ">", "k_lin",
                      "give the hysteresis stiffness k_hyst larger than k_lin (typically about 3 k_lin)")
        return self


class Body(SpecModel):
    """[body]: vehicle body, eqs. (24)-(27), plus rolling resistance."""

    M_v: Pos = Field(description="the vehicle test mass in kg")
    C_x: Pos = Field(description="the aerodynamic drag coefficient")
    A: Pos = Field(description="the frontal area in m^2")
    rho: Pos = Field(description="the air density in kg/m^3")
    c_roll: NonNeg = Field(description="the rolling resistance coefficient")
    g: Pos = Field(description="the gravitational acceleration in m/s^2")


class Vehicle(SpecDocument):
    """A validated, immutable vehicle spec.

    ``source`` is the file it came from; ``spec_hash`` the sha256 of the canonical
    JSON of the validated content (sorted keys, ``source`` excluded).
    """

    meta: Meta = Field(description="the [meta] table (name, description)")
    engine: Engine = Field(description="the [engine] table")
    clutch: Clutch = Field(description="the [clutch] table")
    clutch_springs: ClutchSprings = Field(description="the [clutch_springs] table")
    suspension: Suspension = Field(description="the [suspension] table")
    gearbox: Gearbox = Field(description="the [gearbox] table")
    semi_axle: SemiAxle = Field(description="the [semi_axle] table")
    wheel: Wheel = Field(description="the [wheel] table")
    tire: Tire = Field(description="the [tire] table")
    body: Body = Field(description="the [body] table")

    # -- variants ----------------------------------------------------------

    def model_copy_with(
        self,
        overrides: dict[str, float],
        *,
        label: str | None = None,
        key_prefix: str = "",
    ) -> Vehicle:
        """A new validated Vehicle with dotted keys replaced.

        Parameters
        ----------
        overrides : dict of str to float
            Dotted keys and their values in the SI unit of each key, e.g.
            ``{"semi_axle.alpha_backlash": 0.03, "body.M_v": 1300}`` (rad, kg).
        label : str, optional
            The file the errors name; default ``"<source> (with overrides)"``.
        key_prefix : str, optional
            Prepended to the keys in the errors (``Scenario.apply_to`` gives ``"plant.overrides."``).

        Returns
        -------
        Vehicle
            The new vehicle (same ``source``, its own ``spec_hash``); ``self`` without overrides.

        Raises
        ------
        SpecError
            For an unknown key or an invalid result.
        """
        if not overrides:
            return self
        file = label if label is not None else f"{self.source} (with overrides)"
        data = apply_dotted(self.model_dump(mode="json"), dict(overrides), type(self), file, key_prefix)
        # same origin (source); spec_hash tells the variants apart
        return type(self)._validated(data, file, self.source)

    # -- convenient derived values ----------------------------------------

    @property
    def n_gears(self) -> int:
        """The number N of forward gears (``gearbox.ratios``); the gearbox has N + 2 states (R, N, 1..N)."""
        return len(self.gearbox.ratios)

    @property
    def forward_gears(self) -> tuple[int, ...]:
        """The forward gears 1..N."""
        return tuple(range(1, self.n_gears + 1))

    def gear_ratio(self, gear: int) -> float:
        """The signed gearbox ratio of a gear.

        Parameters
        ----------
        gear : int
            The gear, -1 (reverse), 0 (neutral) or 1..N (:attr:`n_gears`).

        Returns
        -------
        float
            The ratio (input / output speed): negative in reverse, 0 in neutral.

        Raises
        ------
        SpecError
            For a gear the gearbox does not have (one line naming its gear count).
        """
        if gear == 0:
            return 0.0
        if gear == -1:
            return -self.gearbox.reverse_ratio
        if not 1 <= gear <= self.n_gears:
            check_gear(gear, self, str(self.source), "gear")
        return self.gearbox.ratios[gear - 1]


def load_vehicle(path: str | os.PathLike[str]) -> Vehicle:
    """Load and validate a vehicle spec TOML file.

    Parameters
    ----------
    path : str or path
        The vehicle ``.toml`` file.

    Returns
    -------
    Vehicle
        The validated vehicle.

    Raises
    ------
    SpecError
        A one-line message naming the file and key of the first problem.
    """
    path = vehicle_path(path)
    data = read_toml(path)
    if "engine" not in data and "scenario" in data:
        raise spec_error(
            path, "scenario", "this is a scenario spec, not a vehicle spec", _Raw("a [scenario] table"),
            "pass a vehicle spec (with [engine], [clutch], ... tables), e.g. specs/vehicles/default.toml",
        )
    return Vehicle.from_dict(data, source=path)


def vehicle_path(name: str | os.PathLike[str]) -> Path:
    """A vehicle spec file: an existing path as is, else a bare name as ``specs/vehicles/NAME.toml``.

    Bare names are looked up in the project first, then in the vehicles shipped with drivesynth
    (:mod:`drivesynth.spec.project`).

    Parameters
    ----------
    name : str or path
        A path, or a bare vehicle name such as ``"default"``.

    Returns
    -------
    Path
        The file (a path that does not exist is returned as is: reading it gives the one-line error).

    Raises
    ------
    SpecError
        For a bare name that names no vehicle (the message lists the known names).
    """
    p = Path(name)
    if p.is_file() or not is_bare(str(name)):
        return p
    hit = find_named(str(name), VEHICLES_REL, search_roots())
    if hit is None:
        raise missing_named_file(str(name), "vehicle", VEHICLES_REL)
    return hit


def default_vehicle_path(root: Path | None = None) -> Path:
    """The project's vehicle (``vehicle`` in its drivesynth.toml), else the default car shipped with drivesynth.

    Parameters
    ----------
    root : Path, optional
        The project root (default: the project of the working directory, :func:`find_project`).

    Returns
    -------
    Path
        The vehicle spec file.

    Raises
    ------
    SpecError
        If the project's marker names no vehicle file or name (one line naming the marker and the fix).
    """
    root = find_project() if root is None else root
    name = project_file(root).project.vehicle
    roots = search_roots() if root is None else (root, defaults_root())
    hit = (find_file(name, root, roots) if root is not None else None) or find_named(name, VEHICLES_REL, roots)
    if hit is None:
        marker = (root / MARKER) if root is not None else Path(MARKER)
        raise spec_error(str(marker), "project.vehicle", "no such vehicle file or name", name,
                         "give a vehicle name (specs/vehicles/NAME.toml of the project or shipped with drivesynth) "
                         "or the path of a vehicle spec relative to the project")
    return hit


__all__ = [
    "Body",
    "Clutch",
    "ClutchSprings",
    "Engine",
    "Gearbox",
    "Meta",
    "SemiAxle",
    "Suspension",
    "Temperature",
    "Tire",
    "Vehicle",
    "Wheel",
    "default_vehicle_path",
    "vehicle_path",
    "load_vehicle",
]
