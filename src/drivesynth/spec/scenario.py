"""Scenario spec: duration and sampling, initial state, exogenous inputs.

The inputs are the exogenous inputs of the paper's model H_M (Fig. 5): engine
torque T_e, clutch pressure P_clutch, gear lever position, road slope, brake
torque T_brake and engine temperature t_engine. Each is a constant or a time
table ``{t = [...], value = [...], interp = "linear" | "step"}``.

The clutch pressure, the engine torque and the initial engine speed may be stated relative to the
vehicle (:mod:`drivesynth.spec.relative`): ``P_clutch = { of_P_max = 1.0 }``, a table
``{ t = [...], of_P_max = [...] }``, ``T_e = { of_full_load = 0.5 }``, ``omega_e = { of_idle = 1.0 }``.
:meth:`Scenario.for_vehicle` resolves them against the vehicle simulated and checks the initial state
against that vehicle's envelope; every consumer of the inputs sees SI numbers.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Discriminator, Field, Tag, model_validator

from drivesynth.base.errors import InputError
from drivesynth.spec.common import (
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
    problem,
    read_toml,
    require_order,
    require_same_length,
    spec_error,
)
from drivesynth.spec.gears import check_gear, check_gears
from drivesynth.spec.names import SCENARIOS_REL, find_named, missing_named_file
from drivesynth.spec.project import search_roots
from drivesynth.spec.relative import (
    PREFIX,
    OfFullLoad,
    OfIdle,
    OfPMax,
    Relative,
    RelativeAware,
    has_relative,
    relative,
    resolve,
)

if TYPE_CHECKING:  # pragma: no cover
    from drivesynth.spec.vehicle import Vehicle

#: Relative tolerance for "duration / dt is an integer" and "dt / output_dt is an integer".
RATIO_RTOL = 1e-9

INPUT_NAMES = ("T_e", "t_engine", "T_brake", "slope", "P_clutch", "gear")

#: A gear: -1 (reverse), 0 (neutral) or a forward gear; the vehicle's top gear bounds it (:meth:`Scenario.apply_to`).
GearInt = Annotated[Int, Field(ge=-1)]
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


class Initial(RelativeAware):
    """[initial]"""

    gear: GearInt = Field(description="the initial gear (-1 reverse, 0 neutral, 1..N: a forward gear of the vehicle)")
    speed_kmh: Num = Field(description="the initial vehicle speed in km/h")
    clutch: Literal["open", "slip", "close"] = Field(description="the initial clutch state")
    omega_e: relative(NonNeg, OfIdle) | None = Field(  # type: ignore[valid-type]
        default=None,
        description="the initial engine speed in rad/s or { of_idle = f } (required unless the clutch is closed "
                    "with a gear engaged)",
    )

    @model_validator(mode="after")
    def _cross(self) -> Initial:
        if self.omega_e is None and (self.clutch != "close" or self.gear == 0):
            why = f'clutch = "{self.clutch}"' if self.clutch != "close" else "gear = 0 (neutral)"
            raise problem(
                f"missing key: required with {why}, the engine speed does not follow from the vehicle speed",
                "add omega_e = <initial engine speed in rad/s> to [initial], e.g. omega_e = { of_idle = 1.0 } "
                "(the vehicle's idle speed)",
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


class RelativeTable(InputTable):
    """A time table whose values are fractions of a vehicle number (``RELATIVE_KEY`` in place of ``value``)."""

    RELATIVE_KEY: ClassVar[str] = ""

    @model_validator(mode="after")
    def _same_len(self) -> RelativeTable:
        require_same_length(self, self.RELATIVE_KEY, "t", "give one fraction per time in t")
        return self

    @property
    def fractions(self) -> tuple[float, ...]:
        """The fractions, one per time in t."""
        return tuple(getattr(self, self.RELATIVE_KEY))


class PClutchRelTable(RelativeTable):
    """A table of the clutch pressure as fractions of the vehicle's clutch.P_max."""

    RELATIVE_KEY: ClassVar[str] = "of_P_max"
    of_P_max: tuple[NonNeg, ...] = Field(description="the clutch pressure values as fractions of clutch.P_max (>= 0)")


class TeRelTable(RelativeTable):
    """A table of the engine torque as fractions of the peak of the vehicle's full-load curve."""

    RELATIVE_KEY: ClassVar[str] = "of_full_load"
    of_full_load: tuple[Num, ...] = Field(
        description="the engine torque values as fractions of the peak of engine.full_load_torque")


class GearTable(InputTable):
    """A table of the gear lever position (-1, 0, 1..N), held between breakpoints."""

    value: tuple[GearInt, ...] = Field(description="the gear lever positions (integers -1, 0 or 1..N of the vehicle)")
    interp: Literal["step"] = Field(
        default="step", description='the interpolation; gear changes are discrete, only "step" is allowed'
    )


def _input_tag(v: Any) -> str:
    """The discriminator tag of an input: ``"<number>"``, ``"<table>"``, ``"<relative>"`` or ``"<relative table>"``."""
    if isinstance(v, RelativeTable):
        return "<relative table>"
    if isinstance(v, InputTable):
        return "<table>"
    if isinstance(v, Relative):
        return "<relative>"
    if isinstance(v, dict):
        if any(str(k).startswith(PREFIX) for k in v):
            return "<relative table>" if "t" in v else "<relative>"
        return "<table>"
    return "<number>"


def _signal(number_type: Any, table: type[InputTable], form: type[Relative] | None = None,
            form_table: type[RelativeTable] | None = None) -> Any:
    """The annotation of an input: a constant of ``number_type`` or a ``table``; with ``form`` also a fraction
    of a vehicle number (``{ of_X = f }``) or a ``form_table`` of fractions."""
    choices = Annotated[number_type, Tag("<number>")] | Annotated[table, Tag("<table>")]
    if form is not None and form_table is not None:
        choices = choices | Annotated[form, Tag("<relative>")] | Annotated[form_table, Tag("<relative table>")]
    return Annotated[choices, Discriminator(_input_tag)]


class Inputs(RelativeAware):
    """[inputs]: every exogenous input, a constant or a table (P_clutch and T_e also relative to the vehicle)."""

    T_e: _signal(Num, TeTable, OfFullLoad, TeRelTable) = Field(  # type: ignore[valid-type]
        description="the engine torque T_e in N m, or { of_full_load = f } (f times the peak of the full-load curve)"
    )
    P_clutch: _signal(NonNeg, PClutchTable, OfPMax, PClutchRelTable) = Field(  # type: ignore[valid-type]
        description="the clutch pressure P_clutch in Pa (>= 0), or { of_P_max = f } (f times clutch.P_max)"
    )
    gear: _signal(GearInt, GearTable) = Field(  # type: ignore[valid-type]
        description="the gear lever position (-1 reverse, 0 neutral, 1..N of the vehicle)"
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
    if isinstance(sig, (Relative, RelativeTable)):
        raise InputError(f"an input is stated relative to the vehicle ({sig.RELATIVE_KEY}); fix: resolve the "
                         "scenario against the vehicle first (Scenario.for_vehicle(vehicle))")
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
        w0 = self.initial.omega_e
        if isinstance(w0, Relative):
            return w0.value(vehicle)
        if w0 is not None:
            return w0
        w = self.kinematic_omega_e(vehicle)
        assert w is not None  # guaranteed by Initial validation
        return w

    # -- the vehicle: relative inputs, plant overrides, the initial state ----

    @property
    def relative_inputs(self) -> bool:
        """Whether an input or the initial engine speed is stated relative to the vehicle (not yet resolved)."""
        return has_relative(self.inputs) or isinstance(self.initial.omega_e, Relative)

    def resolved(self, vehicle: Vehicle) -> Scenario:
        """This scenario with its relative inputs resolved against ``vehicle`` as given (no overrides, no checks).

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle simulated (its [plant] overrides already applied).

        Returns
        -------
        Scenario
            ``self`` when nothing is relative, else the scenario in SI numbers (same ``source``;
            :func:`drivesynth.spec.relative.resolve`).
        """
        return resolve(self, vehicle) if self.relative_inputs else self

    def for_vehicle(self, vehicle: Vehicle) -> Scenario:
        """This scenario on ``vehicle``: relative inputs resolved, the initial state checked.

        The fractions refer to ``vehicle`` with this scenario's [plant] overrides applied (the car the
        scenario runs); a campaign's sweep draws vary the plant around it, not the inputs.

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle (a campaign's, or the one ``simulate`` is given).

        Returns
        -------
        Scenario
            The scenario in SI numbers (``self`` when nothing is relative).

        Raises
        ------
        SpecError
            As :meth:`apply_to`.
        """
        veh = self._plant_vehicle(vehicle)
        scen = self.resolved(veh)
        scen._check_initial(veh)
        return scen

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
            ``initial.omega_e`` differs by more than 1 % from the locked engine speed, or the initial state
            is outside the vehicle's envelope (:meth:`_check_envelope`).
        """
        veh = self._plant_vehicle(vehicle)
        self.resolved(veh)._check_initial(veh)
        return veh

    def check_gears(self, vehicle: Vehicle) -> None:
        """The initial gear and every gear lever position against the vehicle's gearbox (-1, 0, 1..N).

        Parameters
        ----------
        vehicle : Vehicle
            The vehicle (N = its number of forward gears).

        Raises
        ------
        SpecError
            For a gear beyond the vehicle's top gear: one line naming the key, the vehicle's gear count and
            the fix.
        """
        check_gear(self.initial.gear, vehicle, str(self.source), "initial.gear")
        lever = self.inputs.gear
        if isinstance(lever, InputTable):
            check_gears(lever.value, vehicle, str(self.source), "inputs.gear.value")
        else:
            check_gear(lever, vehicle, str(self.source), "inputs.gear")

    def _plant_vehicle(self, vehicle: Vehicle) -> Vehicle:
        """``vehicle`` with the [plant] overrides applied."""
        return vehicle.model_copy_with(
            dict(self.plant.overrides),
            label=f"{self.source} (plant.overrides on {vehicle.source})",
            key_prefix="plant.overrides.",
        )

    def _check_initial(self, veh: Vehicle) -> None:
        """The initial state against ``veh`` (this scenario resolved, ``veh`` with the overrides)."""
        self.check_gears(veh)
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
        self._check_envelope(veh)

    def _check_envelope(self, veh: Vehicle) -> None:
        """The initial state inside what ``veh`` can do.

        * the vehicle speed at most what the top gear reaches at engine.max_speed;
        * the initial engine speed (given, or locked to the vehicle speed) at most engine.max_speed;
        * while the engine delivers torque at the start (T_e > 0 at t = 0), the engine speed at least
          engine.idle_speed: below idle a running engine stalls (an engine switched off, T_e = 0, may
          start at rest).
        """
        ini, eng = self.initial, veh.engine
        r_top = min(veh.gearbox.ratios) * veh.gearbox.tau_diff
        v_top = eng.max_speed / r_top * veh.tire.R_eff * 3.6
        if abs(ini.speed_kmh) > v_top:
            raise spec_error(
                self.source, "initial.speed_kmh",
                f"is above what the vehicle reaches in top gear at engine.max_speed ({v_top:.4g} km/h)",
                ini.speed_kmh, f"give a speed of at most {v_top:.4g} km/h in magnitude",
            )
        locked = ini.clutch == "close" and ini.gear != 0
        w0 = self.initial_omega_e(veh)
        if locked:
            key, got = "initial.speed_kmh", ini.speed_kmh
            r = abs(veh.gear_ratio(ini.gear)) * veh.gearbox.tau_diff
            at = f"in gear {ini.gear} with the clutch closed puts the engine at {w0:.4g} rad/s,"
        else:
            key, got, at = "initial.omega_e", ini.omega_e, "is"
        if w0 > eng.max_speed:
            fix = (f"give a speed of at most {eng.max_speed / r * veh.tire.R_eff * 3.6:.4g} km/h in gear {ini.gear}, "
                   "or a higher gear" if locked else
                   f"give an engine speed of at most engine.max_speed = {eng.max_speed:g} rad/s")
            raise spec_error(self.source, key, f"{at} above engine.max_speed = {eng.max_speed:g} rad/s", got, fix)
        te0 = float(sample_signal(self.inputs.T_e, np.zeros(1))[0])
        if te0 > 0.0 and w0 < eng.idle_speed:
            fix = (f"give a speed of at least {eng.idle_speed / r * veh.tire.R_eff * 3.6:.4g} km/h in gear "
                   f"{ini.gear}, a lower gear, or start with the clutch open and omega_e = {{ of_idle = 1.0 }}"
                   if locked else "start the engine at or above idle, e.g. omega_e = { of_idle = 1.0 } (or with "
                   "T_e = 0 at t = 0: the engine switched off)")
            raise spec_error(
                self.source, key,
                f"{at} below the vehicle's idle speed engine.idle_speed = {eng.idle_speed:g} rad/s while the "
                f"engine delivers torque (T_e = {te0:g} N m at t = 0)", got, fix,
            )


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
    ``specs/scenarios/tip_in_2nd.toml`` of the project, else of the defaults shipped with drivesynth.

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
    s = str(name)
    hit = find_named(s, SCENARIOS_REL, search_roots())
    if hit is not None:
        return hit
    raise missing_named_file(s, "scenario", SCENARIOS_REL)


__all__ = [
    "INPUT_NAMES",
    "RATIO_RTOL",
    "GearInt",
    "GearTable",
    "Initial",
    "InputTable",
    "Inputs",
    "PClutchRelTable",
    "PClutchTable",
    "Plant",
    "RelativeTable",
    "Scenario",
    "ScenarioMeta",
    "SlopeNum",
    "SlopeTable",
    "TBrakeTable",
    "TEngineTable",
    "TeRelTable",
    "TeTable",
    "TempNum",
    "load_scenario",
    "sample_signal",
    "scenario_path",
]
