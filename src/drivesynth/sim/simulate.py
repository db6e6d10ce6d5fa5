"""simulate(vehicle, scenario, controller=None, *, model=...) -> SimulationResult: a dispatch over the models.

H_M runs on :mod:`drivesynth.sim.detailed` (the compiled kernel, or the solve_ivp reference path),
H_m on :mod:`drivesynth.sim.reduced`.  The reduced model itself is derived from H_M a stage above the
simulator (:func:`drivesynth.reduction.reduce`); :func:`drivesynth.reduction.simulate` takes
``model="Hm"`` and derives it for the vehicle.
"""

from __future__ import annotations

from drivesynth.base.errors import InputError
from drivesynth.models.reduced.reduction import ReducedModel
from drivesynth.sim.detailed import simulate_detailed
from drivesynth.sim.reduced import simulate_reduced
from drivesynth.sim.result import SimulationResult

__all__ = ["MODELS", "simulate"]

MODELS = ("HM", "Hm")


def simulate(vehicle, scenario, controller=None, *, method="fast", rtol=1e-6, atol=None,
             ref=None, y_noise=None, y_quant=(0.0, 0.0), delay=0, P=None, model="HM") -> SimulationResult:
    """Simulate H_M (``model="HM"``, the default) or H_m (a ``ReducedModel``) on ``scenario``.

    model: "HM" (the detailed model, :mod:`drivesynth.sim.detailed`) or a ``ReducedModel``
    (:func:`drivesynth.reduction.reduce` of this vehicle); H_m runs on the solve_ivp event
    driver (see :mod:`drivesynth.sim.reduced`), ``P`` is ignored.

    controller: None (open loop: the scenario's T_e is applied), a
    :class:`~drivesynth.sim.controllers.LinearController` (run inside the
    compiled loop on H_M's fast path), or any
    :class:`~drivesynth.sim.protocol.Controller`: ``dt`` [s], ``reset()`` and
    ``step(t, y, ref, gear=None) -> T_e`` [N m], called once per sample with
    the measurements y = [ω_e, ω_vehicle] [rad/s] and the engaged gear (the
    optional capabilities are in :mod:`drivesynth.sim.protocol`).  ``ref``
    defaults to the signals the controller names (the scenario's T_e, the
    driver's demand), shape (n_samples, n_ref).

    Inputs the scenario states relative to the vehicle (``{ of_P_max = f }``, ...) are resolved against
    ``vehicle``, the vehicle simulated (:meth:`~drivesynth.spec.scenario.Scenario.resolved`).
    """
    scenario = scenario.resolved(vehicle)
    if isinstance(model, ReducedModel):
        return simulate_reduced(vehicle, scenario, model, controller, method=method, rtol=rtol, atol=atol,
                                ref=ref, y_noise=y_noise, y_quant=y_quant, delay=delay)
    if isinstance(model, str) and model == "Hm":
        raise InputError("model: 'Hm' needs the reduced model of the vehicle; fix: pass model=reduce(vehicle) "
                         "(drivesynth.reduction.reduce) or call drivesynth.reduction.simulate")
    if not (isinstance(model, str) and model == "HM"):
        raise InputError(f"model: unknown '{model}'; fix: use one of {', '.join(MODELS)} or a ReducedModel")
    return simulate_detailed(vehicle, scenario, controller, method=method, rtol=rtol, atol=atol, ref=ref,
                             y_noise=y_noise, y_quant=y_quant, delay=delay, P=P)
