"""H_m for a vehicle (Sec. 4): every parameter by formula (eqs. 29, 32, 37-41), the damping b_i identified on H_M."""

from __future__ import annotations

import math

from drivesynth.base.errors import InputError
from drivesynth.models.reduced.reduction import DampingFit, ReducedModel, analytic
from drivesynth.reduction.identify import identify_damping

__all__ = ["reduce"]

_CACHE: dict = {}


def reduce(veh, *, b=None, b_method: str = "lsq", cache: bool = True) -> ReducedModel:
    """H_m for vehicle ``veh`` (Sec. 4): eqs. 29, 32, 37-41 by formula, b_i identified on H_M.

    b: None (identify every gear on H_M, see :mod:`.identify`), a number (the
    same b_i in every gear) or a dict gear -> b_i (gears missing from it are
    identified).  b_method: "lsq" (least squares of H_m's step response
    against H_M's, the default) or "decay" (b_i such that H_m's shuffle has
    the damping ratio measured on H_M).  The result is cached per vehicle
    spec hash and method.
    """
    if b_method not in ("lsq", "decay"):
        raise InputError(f"b_method: unknown '{b_method}'; fix: use 'lsq' or 'decay'")
    key = (veh.spec_hash, b_method, None if b is None else repr(b))
    if cache and key in _CACHE:
        return _CACHE[key]
    rm = analytic(veh)
    given = {}
    if b is not None:
        if isinstance(b, dict):
            given = {int(g): float(v) for g, v in b.items()}
        else:
            given = {g: float(b) for g in rm.gears}
    for g, v in given.items():
        if g not in rm.gears:
            raise InputError(f"b: gear {g} does not exist; fix: use gears {tuple(rm.gears)} (reverse -1 and the "
                             f"{len(rm.forward_gears)} forward gears of vehicle {veh.meta.name})")
        if not (v >= 0.0 and math.isfinite(v)):
            raise InputError(f"b: gear {g}: {v} is not a damping >= 0; fix: give b_i in N m s/rad")
        rm.gears[g].b = v
        rm.gears[g].fit = DampingFit("given", float("nan"), float("nan"), float("nan"), float("nan"),
                                     float("nan"), float("nan"), float("nan"))
    todo = [g for g in rm.gears if g not in given]
    if todo:
        for g in todo:
            fit, bval = identify_damping(veh, rm, g, method=b_method)
            rm.gears[g].b = bval
            rm.gears[g].fit = fit
    if cache:
        _CACHE[key] = rm
    return rm
