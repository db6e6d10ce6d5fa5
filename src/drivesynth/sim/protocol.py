"""The controller protocol: what the simulator asks of a controller, and the optional capabilities.

Every controller, whatever its synthesis, is a :class:`Controller`: a sample
time ``dt`` [s], ``reset()`` and ``step(t, y, ref, gear=None) -> T_e``, called
once per sample with

* ``t`` [s], the sample instant k dt;
* ``y`` = [omega_e, omega_vehicle] [rad/s], the measured engine and vehicle
  speeds (sensor noise and quantisation included);
* ``ref``, the reference vector of the sample, one entry per name of the
  controller's ``ref_names`` (default ``("T_e_demand",)``, the driver's demand
  [N m]; see :func:`drivesynth.sim.controllers.reference_signals`);
* ``gear``, the engaged gear (-1 reverse, 0 neutral, 1..N: the vehicle's forward gears);

and returning the engine torque command T_e [N m], held (ZOH) over the sample.

**The gear rule.**  The simulator passes the engaged gear by keyword,
``step(t, y, ref, gear=g)``, ``output(t, y, ref, gear=g)`` and
``clutch_pressure(t, y, ref, P_scheduled, gear=g)``; a controller declares the
parameter ``gear``, with a default of its own for calls outside the simulator
(None for the trajectory controllers, 1st gear for the linear and MPC ones).
A ``step(t, y, ref)`` without a ``gear`` parameter, the earlier form of this
protocol, is still run: :class:`~drivesynth.sim.controllers.SampledController`
detects it once and calls it without the gear.

Optional capabilities, each its own runtime-checkable protocol, which the
simulator detects with ``isinstance``:

* :class:`SplitController`: ``output(t, y, ref, gear) -> T_e`` and
  ``update(u_applied)``.  The simulator calls both instead of ``step``, so the
  controller's internal model (an observer) sees the torque the engine really
  got after saturation and actuator delay.  A split controller needs no
  ``step`` of its own.
* :class:`ClutchPressureController`: ``clutch_pressure(t, y, ref, P_scheduled, gear) -> P_clutch``
  [Pa], called after the torque command of the same sample; the controller
  commands the clutch pressure instead of the scenario.
* :class:`StartsAtRun`: ``start(y0, ref0, gear)``, called once with the first
  measurement before the first sample (a controller with an internal state
  starts from the measured state).

Optional attributes: ``u_min`` / ``u_max`` [N m] (the simulator clips the
command to them; default unbounded), ``ref_names`` (above),
``demand_shaping`` (the tip-out reserve of
:func:`drivesynth.sim.controllers.tip_out_reserve`), ``inputs`` / ``outputs``
(signal names, for reports).

**The matrices-carrying kind.**  A :class:`~drivesynth.sim.controllers.LinearController`
(or a subclass, such as the LQR's) is a :class:`Controller` that also carries
its discrete state-space matrices, scheduled on the gear (:class:`MatrixController`
lists what the compiled loop reads).  The fast path of H_M runs an instance of
that class inside the compiled loop, without a call into Python per sample:

    u[k] = sat(C_g x_c[k] + D_g v[k]),   x_c[k+1] = A_g x_c[k] + B_g v[k] + E_g u_applied[k],
    v = [y; ref],  g = engaged gear (matrices stacked for the gear slots g = -1, 0, 1..N)

Any other controller runs once per sample from Python; the matrices alone do
not qualify an object for the compiled loop (its ``step`` must be the same law,
which ``LinearController`` guarantees by construction).
"""

from __future__ import annotations

import inspect
from typing import Protocol, runtime_checkable

import numpy as np

from drivesynth.base.errors import InputError

__all__ = ["ClutchPressureController", "Controller", "MatrixController", "SampleTimed", "SplitController",
           "StartsAtRun", "check_controller", "step_takes_gear"]


@runtime_checkable
class SampleTimed(Protocol):
    """What every controller has, whichever way it computes its command: a sample time and a reset."""

    dt: float
    """Sample time [s]; it must equal the scenario's ``dt``."""

    def reset(self) -> None:
        """Back to the initial state (called once before a run)."""


@runtime_checkable
class Controller(SampleTimed, Protocol):
    """A controller the simulator runs once per sample (see the module docstring)."""

    def step(self, t: float, y: np.ndarray, ref: np.ndarray, gear: int | None = None) -> float:
        """The engine torque command of one sample.

        Parameters
        ----------
        t : float
            Sample instant [s].
        y : ndarray, shape (2,)
            Measured [omega_e, omega_vehicle] [rad/s].
        ref : ndarray, shape (n_ref,)
            The reference signals of the sample (``ref_names``; the demand in N m).
        gear : int or None
            Engaged gear, -1, 0, 1..N (None outside the simulator).

        Returns
        -------
        float
            Engine torque command T_e [N m], held over the sample.
        """


@runtime_checkable
class SplitController(Protocol):
    """A controller whose ``step`` is split in two, so its observer sees the torque actually applied."""

    def output(self, t: float, y: np.ndarray, ref: np.ndarray, gear: int | None = None) -> float:
        """The command T_e [N m] of the sample (arguments as :meth:`Controller.step`); no state update."""

    def update(self, u_applied: float) -> None:
        """Advance the internal state with the torque the engine got, ``u_applied`` [N m]
        (after saturation and actuator delay)."""


@runtime_checkable
class ClutchPressureController(Protocol):
    """A controller that commands the clutch pressure as well as the engine torque."""

    def clutch_pressure(self, t: float, y: np.ndarray, ref: np.ndarray, p_scheduled: float,
                        gear: int | None = None) -> float:
        """The clutch pressure P_clutch [Pa] of sample ``t`` [s]; ``p_scheduled`` [Pa] is the scenario's.

        Called after the torque command of the same sample; ``y``, ``ref`` and ``gear`` as
        :meth:`Controller.step`.
        """


@runtime_checkable
class StartsAtRun(Protocol):
    """A controller that starts its internal state from the first measurement of a run."""

    def start(self, y0: np.ndarray, ref0: np.ndarray, gear: int) -> None:
        """Called once before the first sample with the first measurement ``y0`` [rad/s], the first
        reference ``ref0`` and the engaged gear."""


@runtime_checkable
class MatrixController(Controller, Protocol):
    """The matrices-carrying kind: what the compiled loop reads of a
    :class:`~drivesynth.sim.controllers.LinearController`.

    Stacks over the gear slots g = -1, 0, 1..N of the vehicle (first axis S = N + 2, index g + 1; one
    slot for a law for every gear, which ``LinearController.stacks(N)`` broadcasts to the vehicle's
    slots), n_c controller states, n_v = 2 + n_ref inputs v = [y; ref]:  A (S, n_c, n_c),
    B (S, n_c, n_v), C (S, 1, n_c), D (S, 1, n_v), E (S, n_c) (the applied torque fed back to an
    observer).  ``u_min``,
    ``u_max`` [N m] bound the command, ``u_max_w`` [rad/s] / ``u_max_T`` [N m] an optional
    upper limit over the measured engine speed (empty: none).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    E: np.ndarray
    u_min: float
    u_max: float
    u_max_w: np.ndarray
    u_max_T: np.ndarray

    def initial_state(self, y0: np.ndarray, ref0: np.ndarray, gear: int) -> np.ndarray:
        """x_c at t = 0 given the first measurement ``y0`` [rad/s], reference ``ref0`` and gear."""


def check_controller(ctrl) -> None:
    """Refuse an object the simulator cannot run as a controller, with one line naming what it lacks.

    A controller is a :class:`Controller` (``dt``, ``reset()``, ``step``), or a :class:`SampleTimed`
    :class:`SplitController` (``dt``, ``reset()``, ``output``, ``update``).

    Raises
    ------
    InputError
        When ``ctrl`` is neither.
    """
    if isinstance(ctrl, Controller) or (isinstance(ctrl, SampleTimed) and isinstance(ctrl, SplitController)):
        return
    missing = [name for name in ("dt", "reset()") if not hasattr(ctrl, name.rstrip("()"))]
    if not hasattr(ctrl, "step") and not isinstance(ctrl, SplitController):
        missing.append("step(t, y, ref, gear=None)")
    raise InputError(f"controller {type(ctrl).__name__}: lacks {', '.join(missing)}; fix: give it dt [s], reset() "
                     "and step(t, y, ref, gear=None) -> T_e [N m] (drivesynth.sim.protocol.Controller), or "
                     "output(t, y, ref, gear) and update(u_applied) in place of step")


def step_takes_gear(ctrl) -> bool:
    """Whether ``ctrl.step`` declares a ``gear`` parameter (False for the earlier ``step(t, y, ref)`` form)."""
    try:
        return "gear" in inspect.signature(ctrl.step).parameters
    except (TypeError, ValueError):
        return False
