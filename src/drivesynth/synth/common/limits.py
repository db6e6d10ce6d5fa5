"""The engine-torque limits of the designs: the full-load curve above, the closed-throttle floor below.

T_e, the input of the models, is the combustion torque: H_M and H_m subtract the friction torque
T_fric(omega_e, t_engine) themselves (eq. 2), so a closed throttle is T_e = 0 and brakes the crankshaft
with the whole friction torque.  A plant whose T_e is the net engine torque instead has the floor
T_e >= -T_fric(omega_e, t_engine) (``"minus_friction"``).  The upper limit is the vehicle's full-load
curve engine.full_load_torque over engine.full_load_speed, interpolated in |omega_e| and clamped at the
table's ends.
"""

from __future__ import annotations

from drivesynth.models.detailed.crankshaft import t_fric_py
from drivesynth.models.detailed.params import build_params

__all__ = ["CLOSED_THROTTLE_TORQUE", "full_load_table", "torque_floor_table"]

#: T_e at a closed throttle [N m] (the models subtract T_fric themselves)
CLOSED_THROTTLE_TORQUE = 0.0


def full_load_table(veh) -> tuple[list[float], list[float]]:
    """The vehicle's full-load curve as plain lists.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.

    Returns
    -------
    speeds : list of float
        engine.full_load_speed [rad/s].
    torques : list of float
        engine.full_load_torque [N m].
    """
    e = veh.engine
    return [float(v) for v in e.full_load_speed], [float(v) for v in e.full_load_torque]


def torque_floor_table(veh, lower_bound: str, t_engine: float) -> tuple[list[float], list[float]]:
    """The lower engine-torque limit over the friction table's speeds.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    lower_bound : {"closed_throttle", "minus_friction"}
        ``"closed_throttle"``: T_e >= 0; ``"minus_friction"``: T_e >= -T_fric(omega_e, t_engine).
    t_engine : float
        The engine temperature of the friction floor [degC] (``"minus_friction"`` only).

    Returns
    -------
    speeds : list of float
        engine.friction_speed [rad/s].
    torques : list of float
        The floor at those speeds [N m].
    """
    speeds = [float(v) for v in veh.engine.friction_speed]
    if lower_bound == "closed_throttle":
        return speeds, [CLOSED_THROTTLE_TORQUE for _ in speeds]
    P = build_params(veh)
    return speeds, [-float(t_fric_py(P, w, t_engine)) for w in speeds]
