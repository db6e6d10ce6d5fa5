"""Scenario spec: duration and sampling, initial state, exogenous inputs.

The inputs are the exogenous inputs of the paper's model H_M (Fig. 5): engine
torque T_e, clutch pressure P_clutch, gear lever position, road slope, brake
torque T_brake and engine temperature t_engine. Each is a constant or a time
table ``{t = [...], value = [...], interp = "linear" | "step"}``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag, model_validator

from drivesynth.spec.common import (
    SCENARIOS_REL,
    Int,
    NonNeg,
    Num,
    Pos,
    SpecDocument,
    SpecModel,
    Str,
    _Raw,
    fmt_value,
    list_check,
    missing_named_file,
    problem,
    read_toml,
    repo_root,
    require_order,
    require_same_length,
    spec_error,
)

if TYPE_CHECKING:  # pragma: no cover
    from drivesynth.spec.vehicle import Vehicle

#: Relative tolerance for "duration / dt is an integer" and "dt / output_dt is an integer".
RATIO_RTOL = 1e-9

INPUT_NAMES = ("T_e", "t_engine", "T_brake", "slope", "P_clutch", "gear")

GearInt = Annotated[Int, Field(ge=-1, le=5)]
SlopeNum = Annotated[Num, Field(ge=-30, le=30)]
TempNum = Annotated[Num, Field(ge=-40, le=150)]


def _integer_ratio(num: float, den: float) -> int | None:
    """``num / den`` if it is a whole number >= 1 (to :data:`RATIO_RTOL`), else None."""
    r = num / den
    k = round(r)
    if k >= 1 and abs(r - k) <= RATIO_RTOL * r:
        return int(k)
    return None


def _require_divides(model: SpecModel, key: str, whole: str, fix: str) -> None:
    """In a model validator: the time step ``key`` must divide the time ``whole`` (both in s)."""
    step, total = getattr(model, key), getattr(model, whole)
    if _integer_ratio(total, step) is None:
        raise problem(
            f"must divide {whole} = {fmt_value(total)} s a whole number of times "
            f"({whole}/{key} = {total / step:.9g})",
            fix,
            got=step, key=key,
        )


# --------------------------------------------------------------------------
# [scenario], [initial]
# --------------------------------------------------------------------------


class ScenarioMeta(SpecModel):
    """[scenario]"""

    name: Str = Field(description="a short name of the scenario")
    description: Str = Field(description="a one-line description of the scenario")
    duration: Pos = Field(description="the simulated time in s")
    dt: Pos = Field(description="the input sample time in s")
    output_dt: Pos = Field(description="the output sample time in s (<= dt, dividing dt)")

    @model_validator(mode="after")
    def _cross(self) -> ScenarioMeta:
        _require_divides(self, "dt", "duration", "choose dt so that duration / dt is an integer, e.g. 0.01 or 0.001")
        require_order(self, "output_dt", "<=", "dt", "give the output sample time in s, no larger than dt")
        _require_divides(self, "output_dt", "dt",
                         "choose output_dt so that dt / output_dt is an integer, e.g. dt / 10")
        return self


class Initial(SpecModel):
    """[initial]"""

    gear: GearInt = Field(description="the initial gear (-1 reverse, 0 neutral, 1..5)")
    speed_kmh: Num = Field(description="the initial vehicle speed in km/h")
    clutch: Literal["open", "slip", "close"] = Field(description="the initial clutch state")
    omega_e: NonNeg | None = Field(
        default=None,
        description="the initial engine speed in rad/s (required unless the clutch is closed with a gear engaged)",
    )

    @model_validator(mode="after")
    def _cross(self) -> Initial:
        if self.omega_e is None and (self.clutch != "close" or self.gear == 0):
            why = f'clutch = "{self.clutch}"' if self.clutch != "close" else "gear = 0 (neutral)"
            raise problem(
                f"missing key: required with {why}, the engine speed does not follow from the vehicle speed",
                "add omega_e = <initial engine speed in rad/s> to [initial] (idle is 73.41 rad/s)",
                got=_Raw("nothing"), key="omega_e",
            )
        return self


# --------------------------------------------------------------------------
# [inputs]
# --------------------------------------------------------------------------


class InputTable(SpecModel):
    """A time table of one input: ``{t = [...], value = [...], interp = "linear" | "step"}`` (t in s)."""

    t: Annotated[tuple[NonNeg, ...], list_check(min_n=1, increasing=True)] = Field(
        description="the table times in s (strictly increasing, from t >= 0)"
    )
    interp: Literal["linear", "step"] = Field(
        default="linear", description='the interpolation, "linear" or "step" (previous-value hold)'
    )

    @model_validator(mode="after")
    def _same_len(self) -> InputTable:
        require_same_length(self, "value", "t", "give one value per time in t")
        return self


class TeTable(InputTable):
    """A table of the engine torque T_e in N m."""

    value: tuple[Num, ...] = Field(description="the engine torque values in N m")


class PClutchTable(InputTable):
    """A table of the clutch pressure P_clutch in Pa."""

    value: tuple[NonNeg, ...] = Field(description="the clutch pressure values in Pa (>= 0)")


class SlopeTable(InputTable):
    """A table of the road slope in percent."""

    value: tuple[SlopeNum, ...] = Field(description="the road slope values in percent (-30 to 30)")


class TBrakeTable(InputTable):
    """A table of the brake torque T_brake in N m."""

    value: tuple[NonNeg, ...] = Field(description="the brake torque values in N m (>= 0)")


class TEngineTable(InputTable):
    """A table of the engine temperature t_engine in degC."""

    value: tuple[TempNum, ...] = Field(description="the engine temperature values in degC (-40 to 150)")


class GearTable(InputTable):
    """A table of the gear lever position (-1..5), held between breakpoints."""

    value: tuple[GearInt, ...] = Field(description="the gear lever positions (integers -1..5)")
    interp: Literal["step"] = Field(
        default="step", description='the interpolation; gear changes are discrete, only "step" is allowed'
    )


def _is_table(v: Any) -> str:
    """The discriminator tag of an input: ``"<table>"`` or ``"<number>"``."""
    return "<table>" if isinstance(v, (dict, InputTable)) else "<number>"


def _signal(number_type: Any, table: type[InputTable]) -> Any:
    """The annotation of an input that is a constant of ``number_type`` or a ``table``."""
    return Annotated[
        Annotated[number_type, Tag("<number>")] | Annotated[table, Tag("<table>")],
        Discriminator(_is_table),
    ]


class Inputs(SpecModel):
    """[inputs]: every exogenous input, a constant or a table."""

    T_e: _signal(Num, TeTable) = Field(description="the engine torque T_e in N m")  # type: ignore[valid-type]
    P_clutch: _signal(NonNeg, PClutchTable) = Field(  # type: ignore[valid-type]
        description="the clutch pressure P_clutch in Pa (>= 0)"
    )
    gear: _signal(GearInt, GearTable) = Field(  # type: ignore[valid-type]
        description="the gear lever position (-1 reverse, 0 neutral, 1..5)"
    )
    slope: _signal(SlopeNum, SlopeTable) = Field(  # type: ignore[valid-type]
        description="the road slope in percent (-30 to 30)"
    )
    T_brake: _signal(NonNeg, TBrakeTable) = Field(  # type: ignore[valid-type]
        description="the brake torque T_brake in N m (>= 0)"
    )
    t_engine: _signal(TempNum, TEngineTable) = Field(  # type: ignore[valid-type]
        description="the engine temperature t_engine in degC (-40 to 150)"
    )


class Plant(SpecModel):
    """[plant]: optional vehicle overrides for this scenario."""

    overrides: dict[Str, Num] = Field(
        default_factory=dict,
        description='dotted vehicle keys and their values, e.g. {"semi_axle.alpha_backlash" = 0.03}',
    )


# --------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------


def sample_signal(sig: float | int | InputTable, t: np.ndarray, tol: float = 0.0) -> np.ndarray:
    """Evaluate one input at the times ``t``.

    Constant before the first and after the last table point. ``"linear"``:
    linear interpolation; ``"step"``: previous-value hold, where a sample within
    ``tol`` of a breakpoint counts as at the breakpoint (guards against t = k*dt
    landing a rounding error before it).

    Parameters
    ----------
    sig : float, int or InputTable
        The input: a constant or a table (values in the unit of the input).
    t : numpy.ndarray
        The times in s.
    tol : float, optional
        The breakpoint tolerance of a step table in s.

    Returns
    -------
    numpy.ndarray
        The input at ``t`` (float), in the unit of the input.
    """
    t = np.asarray(t, dtype=float)
    if not isinstance(sig, InputTable):
        return np.full(t.shape, sig, dtype=float)
    tt = np.asarray(sig.t, dtype=float)
    vv = np.asarray(sig.value, dtype=float)
    if sig.interp == "linear":
        return np.interp(t, tt, vv)
    idx = np.searchsorted(tt, t + tol, side="right") - 1
    return vv[np.clip(idx, 0, len(vv) - 1)]


# --------------------------------------------------------------------------
# Scenario
# --------------------------------------------------------------------------


class Scenario(SpecDocument):
    """A validated, immutable scenario spec."""

    scenario: ScenarioMeta = Field(description="the [scenario] table (name, description, duration, dt, output_dt)")
    initial: Initial = Field(description="the [initial] table (gear, speed_kmh, clutch, omega_e)")
    inputs: Inputs = Field(description="the [inputs] table (T_e, P_clutch, gear, slope, T_brake, t_engine)")
    plant: Plant = Field(default_factory=Plant, description="the optional [plant] table (overrides)")

    # -- shortcuts ---------------------------------------------------------

    @property
    def name(self) -> str:
        """The scenario name."""
        return self.scenario.name

    @property
    def duration(self) -> float:
        """The simulated time in s."""
        return self.scenario.duration

    @property
    def dt(self) -> float:
        """The input sample time in s."""
        return self.scenario.dt

    @property
    def output_dt(self) -> float:
        """The output sample time in s."""
        return self.scenario.output_dt

    @property
    def n_samples(self) -> int:
        """round(duration / dt): number of input samples t_k = k dt, k = 0..n_samples-1."""
        return int(round(self.scenario.duration / self.scenario.dt))

    @property
    def output_per_sample(self) -> int:
        """round(dt / output_dt): output samples per input sample."""
        return int(round(self.scenario.dt / self.scenario.output_dt))

    # -- inputs ------------------------------------------------------------

    def inputs_at(self, t: np.ndarray | float, tol: float | None = None) -> dict[str, np.ndarray]:
        """Every input at the times ``t``.

        Parameters
        ----------
        t : numpy.ndarray or float
            The times in s.
        tol : float, optional
            The breakpoint tolerance of step tables in s; default 1e-9 dt.

        Returns
        -------
        dict of str to numpy.ndarray
            By input name (:data:`INPUT_NAMES`): T_e (N m), t_engine (degC), T_brake (N m),
            slope (percent), P_clutch (Pa), gear (int64).
        """
        t_arr = np.atleast_1d(np.asarray(t, dtype=float))
        tol = 1e-9 * self.scenario.dt if tol is None else tol
        out: dict[str, np.ndarray] = {}
        for name in INPUT_NAMES:
            vals = sample_signal(getattr(self.inputs, name), t_arr, tol)
            out[name] = np.rint(vals).astype(np.int64) if name == "gear" else vals
        return out

    def sample_inputs(self, n_samples: int | None = None) -> dict[str, np.ndarray]:
        """Inputs at t_k = k * dt, k = 0..n_samples-1.

        Times come from an integer counter, never from accumulating dt.

        Parameters
        ----------
        n_samples : int, optional
            The number of samples; default round(duration / dt).

        Returns
        -------
        dict of str to numpy.ndarray
            T_e (N m), t_engine (degC), T_brake (N m), slope (percent), P_clutch (Pa), gear (int64).
        """
        n = self.n_samples if n_samples is None else int(n_samples)
        k = np.arange(n, dtype=np.int64)
        return self.inputs_at(k * self.scenario.dt)

    # -- combining with a vehicle -----------------------------------------

    def kinematic_omega_e(self, vehicle: Vehicle) -> float | None:
        """The engine speed locked to the initial vehicle speed.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle (gear ratios, final drive, tire radius).

        Returns
        -------
        float or None
            The engine speed in rad/s; None in neutral.
        """
        g = self.initial.gear
        if g == 0:
            return None
        omega_w = self.initial.speed_kmh / 3.6 / vehicle.tire.R_eff
        return vehicle.gear_ratio(g) * vehicle.gearbox.tau_diff * omega_w

    def initial_omega_e(self, vehicle: Vehicle) -> float:
        """The initial engine speed: ``initial.omega_e`` if given, else the kinematic value.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle.

        Returns
        -------
        float
            The engine speed in rad/s.
        """
        if self.initial.omega_e is not None:
            return self.initial.omega_e
        w = self.kinematic_omega_e(vehicle)
        assert w is not None  # guaranteed by Initial validation
        return w

    def apply_to(self, vehicle: Vehicle) -> Vehicle:
        """The vehicle with this scenario's [plant] overrides applied, after checking the initial state against it.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle.

        Returns
        -------
        Vehicle
            The vehicle with the overrides (validated; ``vehicle`` itself without overrides).

        Raises
        ------
        SpecError
            If an override is invalid, or with a closed clutch the engine would turn backwards or
            ``initial.omega_e`` differs by more than 1 % from the locked engine speed.
        """
        veh = vehicle.model_copy_with(
            dict(self.plant.overrides),
            label=f"{self.source} (plant.overrides on {vehicle.source})",
            key_prefix="plant.overrides.",
        )
        ini = self.initial
        if ini.clutch == "close" and ini.gear != 0:
            w_kin = self.kinematic_omega_e(veh)
            assert w_kin is not None
            if w_kin < 0:
                raise spec_error(
                    self.source, "initial.speed_kmh",
                    f"with gear {ini.gear} and a closed clutch the engine would turn backwards "
                    f"(kinematic omega_e = {w_kin:.4g} rad/s)",
                    ini.speed_kmh,
                    "use a negative speed_kmh for reverse (gear -1) and a positive one for forward gears",
                )
            if ini.omega_e is not None and abs(ini.omega_e - w_kin) > 0.01 * abs(w_kin):
                raise spec_error(
                    self.source, "initial.omega_e",
                    f"differs by more than 1 % from the engine speed locked to speed_kmh = "
                    f"{fmt_value(ini.speed_kmh)} in gear {ini.gear} ({w_kin:.6g} rad/s)",
                    ini.omega_e,
                    f"remove omega_e (it follows from the vehicle speed) or set it to {w_kin:.6g}",
                )
        return veh


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """Load and validate a scenario spec TOML file.

    Parameters
    ----------
    path : str or path
        The scenario ``.toml`` file (see :func:`scenario_path` for bare names).

    Returns
    -------
    Scenario
        The validated scenario.

    Raises
    ------
    SpecError
        A one-line message naming the file and key of the first problem.
    """
    data = read_toml(path)
    if "scenario" not in data and "engine" in data:
        raise spec_error(
            path, "engine", "this is a vehicle spec, not a scenario spec", _Raw("an [engine] table"),
            "pass a scenario spec (with [scenario], [initial], [inputs] tables), e.g. specs/scenarios/tip_in_2nd.toml",
        )
    return Scenario.from_dict(data, source=path)


def scenario_path(name: str | os.PathLike[str]) -> Path:
    """An existing file path as is, or a bare name like ``"tip_in_2nd"`` resolved to
    ``specs/scenarios/tip_in_2nd.toml`` in the repository.

    Parameters
    ----------
    name : str or path
        A scenario file path or a bare scenario name.

    Returns
    -------
    Path
        The scenario file.

    Raises
    ------
    SpecError
        If there is no such file or name (the message says where it looked and lists the known names).
    """
    p = Path(name)
    if p.is_file():
        return p
    root = repo_root()
    s = str(name)
    if root is not None and os.sep not in s and "/" not in s:
        stem = s[:-5] if s.endswith(".toml") else s
        cand = root / SCENARIOS_REL / f"{stem}.toml"
        if cand.is_file():
            return cand
    raise missing_named_file(s, "scenario", root / SCENARIOS_REL if root is not None else None, SCENARIOS_REL)


__all__ = [
    "INPUT_NAMES",
    "RATIO_RTOL",
    "GearInt",
    "GearTable",
    "Initial",
    "InputTable",
    "Inputs",
    "PClutchTable",
    "Plant",
    "Scenario",
    "ScenarioMeta",
    "SlopeNum",
    "SlopeTable",
    "TBrakeTable",
    "TEngineTable",
    "TeTable",
    "TempNum",
    "load_scenario",
    "sample_signal",
    "scenario_path",
]
