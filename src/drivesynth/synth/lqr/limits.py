"""The LQR's engine-torque command limits ([limits] settings) and its tip-out reserve."""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.synth.common.limits import CLOSED_THROTTLE_TORQUE, full_load_table
from drivesynth.synth.lqr.settings import LqrSettings

__all__ = ["full_load_curve", "reserve_block", "torque_limits"]


def full_load_curve(veh, st: LqrSettings):
    """The upper limit's curve when ``limits.u_max`` is ``"full_load_curve"``.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    st : LqrSettings
        The design settings.

    Returns
    -------
    tuple of (list, list) or None
        (engine speeds [rad/s], torques [N m]) of the full-load curve, else None.
    """
    if st.limits.u_max != "full_load_curve":
        return None
    return full_load_table(veh)


def torque_limits(veh, st: LqrSettings, source: str = "settings") -> tuple[float, float, dict]:
    """The engine-torque command limits of the [limits] rules.

    u_min ``"closed_throttle"`` is T_e = 0 (the models subtract T_fric) or a number >= 0; u_max
    ``"full_load_curve"`` (the compiled loop interpolates the curve at the measured engine speed; here its
    peak), ``"full_load_min"`` / ``"full_load_max"`` (the curve's smallest / largest torque) or a number up to
    the curve's peak.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec (engine.full_load_torque).
    st : LqrSettings
        The design settings.
    source : str
        The label of the error messages.

    Returns
    -------
    u_min : float
        The lower limit [N m].
    u_max : float
        The upper limit [N m].
    how : dict
        ``u_min`` / ``u_max``: how each limit was obtained (text).

    Raises
    ------
    InputError
        On a negative u_min, a u_max above the full-load peak or u_max <= u_min.
    """
    fl = np.asarray(veh.engine.full_load_torque, float)
    lim = st.limits
    if lim.u_min == "closed_throttle":
        lo, how_lo = CLOSED_THROTTLE_TORQUE, "closed throttle: T_e = 0 (the model subtracts T_fric)"
    else:
        lo, how_lo = float(lim.u_min), "given"
        if lo < 0.0:
            raise InputError(f"{source}: limits.u_min: a combustion torque cannot be negative (got {lo!r}); "
                             'fix: use "closed_throttle" (T_e = 0: the friction brakes) or a number >= 0')
    if lim.u_max == "full_load_curve":
        hi, how_hi = float(fl.max()), "engine.full_load_torque over engine.full_load_speed at the measured speed"
    elif lim.u_max == "full_load_min":
        hi, how_hi = float(fl.min()), "smallest torque of engine.full_load_torque"
    elif lim.u_max == "full_load_max":
        hi, how_hi = float(fl.max()), "largest torque of engine.full_load_torque"
    else:
        hi, how_hi = float(lim.u_max), "given"
        if hi > fl.max():
            raise InputError(f"{source}: limits.u_max: {hi!r} N m exceeds the engine's full-load maximum "
                             f"{float(fl.max())!r} N m; fix: give at most {float(fl.max())!r} or use "
                             '"full_load_min" / "full_load_max"')
    if not hi > lo:
        raise InputError(f"{source}: limits.u_max: must be > limits.u_min = {lo!r} N m (got {hi!r}); "
                         "fix: raise u_max or lower u_min")
    return lo, hi, {"u_min": how_lo, "u_max": how_hi}


def reserve_block(st: LqrSettings, floor: float, ratios: dict, n_gears: int | None = None) -> dict | None:
    """The tip-out reserve of the gain file.

    Parameters
    ----------
    st : LqrSettings
        The design settings (``limits.tip_out_reserve`` [N m at the wheel], ``tip_out_reserve_time`` [s]).
    floor : float
        The lower torque limit the reserve sits above [N m].
    ratios : dict
        Designed gear -> overall ratio [-].
    n_gears : int, optional
        The vehicle's number of forward gears: ``reserve_by_gear`` has one entry per gear slot -1, 0, 1..N
        (default: up to the highest designed gear).

    Returns
    -------
    dict or None
        ``floor``, ``tau``, ``reserve_by_gear`` (engine side, gear slots -1, 0, 1..N) and ``reserve_wheel``
        [N m]; None when the reserve is off.
    """
    block = st.limits.reserve_shaping(floor, ratios, n_gears)
    return None if block is None else {**block, "reserve_wheel": float(st.limits.tip_out_reserve)}
