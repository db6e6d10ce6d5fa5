"""The H_M -> H_m reduction (Sec. 4): H_m's parameters by formula, its damping identified on H_M.

This stage sits above the simulator because the identification simulates H_M::

    from drivesynth.reduction import reduce, simulate
    rm = reduce(veh)                      # ReducedModel: b_e, T_offset, K_clutch, gears[i].k / .b, ...
    res = simulate(veh, scen, model="Hm") # H_m of this vehicle (derived and cached), or "HM"
"""

from __future__ import annotations

from drivesynth.base.errors import InputError
from drivesynth.models.reduced.reduction import ReducedModel
from drivesynth.reduction.model import reduce
from drivesynth.sim.result import SimulationResult
from drivesynth.sim.simulate import MODELS
from drivesynth.sim.simulate import simulate as _simulate

__all__ = ["reduce", "resolve_model", "simulate"]


def resolve_model(vehicle, model="HM"):
    """The simulator's model for a name: "HM" stays, "Hm" becomes ``reduce(vehicle)``, a ReducedModel stays."""
    if isinstance(model, ReducedModel) or (isinstance(model, str) and model == "HM"):
        return model
    if isinstance(model, str) and model == "Hm":
        return reduce(vehicle)
    raise InputError(f"model: unknown '{model}'; fix: use one of {', '.join(MODELS)} or a ReducedModel")


def simulate(vehicle, scenario, controller=None, *, model="HM", **kwargs) -> SimulationResult:
    """:func:`drivesynth.sim.simulate.simulate` with ``model="Hm"`` meaning H_m of ``vehicle``.

    Parameters
    ----------
    vehicle, scenario, controller
        As for :func:`drivesynth.sim.simulate.simulate`.
    model : {"HM", "Hm"} or ReducedModel
        "Hm" derives (and caches, per vehicle spec hash) the reduced model with :func:`reduce`.
    **kwargs
        Passed on (method, rtol, atol, ref, y_noise, y_quant, delay, P).
    """
    return _simulate(vehicle, scenario, controller, model=resolve_model(vehicle, model), **kwargs)
