"""The numbers of H_m a plan is optimised on: :class:`HmNumbers`, taken from H_m's simulator parameters.

:func:`hm_numbers` reduces the vehicle (``drivesynth.reduction.reduce``) and takes every parameter the
simulator's flow uses from :class:`drivesynth.models.reduced.hybrid.HmParams`, so the NLP and the
replay on H_m share one set of numbers; :func:`design_vehicle` is the car a plan is designed on and
:func:`quasi_static_state` H_m's steady state in a gear (the start of a shift).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivesynth.models.reduced.hybrid import HmParams
from drivesynth.reduction import reduce

__all__ = ["HmNumbers", "SHARED_WITH_HMPARAMS", "design_vehicle", "hm_numbers", "quasi_static_state"]

#: The fields of :class:`HmNumbers` that are :class:`~drivesynth.models.reduced.hybrid.HmParams`' own
#: (same name, same value: the simulator's numbers of H_m).
SHARED_WITH_HMPARAMS = ("J_e", "J_c", "J_v", "b_e", "T_off", "B_p", "b_v", "cap_s", "cap_d", "band", "air",
                        "roll", "v_eps", "slope_coef")


@dataclass(frozen=True)
class HmNumbers:
    """The parameters of H_m the optimisation uses (plain floats).

    The fields of :data:`SHARED_WITH_HMPARAMS` are the simulator's (``HmParams`` of
    drivesynth.models.reduced.hybrid, built by :func:`hm_numbers`).  HmNumbers is a separate record
    because the NLP needs its numbers in another form and a few more of them:

    * the engine friction is the line of eq. 29, ``b_e omega_e + T_off`` (:meth:`friction`), a smooth
      expression for the solver: the simulator's ``hybrid.friction`` regularises the offset through
      omega_e = 0 (T_off sat(omega_e / 1 rad/s)) and has a diagnostic "table" variant; the plans keep
      omega_e >= omega_e_min_factor x idle, where the line and the regularised line agree;
    * the per-gear ratio, stiffness and damping keyed by the gear (``HmParams``: lists indexed by
      gear + 1), the gain file's ``tracking.ratios`` in the order of ``ReducedModel.gears``;
    * R (R_eff, the vehicle speed and acceleration from omega_v), P_max, the idle speed and the
      full-load curve: the NLP's bounds, which the simulator takes from the scenario and H_M's spec.
    """

    J_e: float
    J_c: float            # J_clutch + J_p (eq. 32)
    J_v: float            # eq. 40
    b_e: float
    T_off: float
    B_p: float
    b_v: float
    cap_s: float          # mu_s n_s (2 pi/3)(R_ext^3 - R_int^3) [N m / Pa]
    cap_d: float          # mu_d-constant version (eq. 33)
    band: float
    R: float
    air: float
    roll: float
    v_eps: float
    slope_coef: float     # g M_v R_eff
    P_max: float
    idle: float
    ratio: dict
    k: dict
    b: dict
    fl_w: tuple
    fl_T: tuple

    @property
    def J_1(self):
        """J_e + J_c [kg m^2]: the engine-side inertia with the clutch Close."""
        return self.J_e + self.J_c

    def friction(self, w):
        """The engine friction line b_e omega_e + T_off [N m] at ``w`` [rad/s] (eq. 29)."""
        return self.b_e * w + self.T_off

    def t_slope(self, slope_pct):
        """The slope torque on the wheel [N m] of a road of ``slope_pct`` [%]."""
        return self.slope_coef * math.sin(math.atan(slope_pct * 0.01))

    def full_load(self, w):
        """T_max(omega_e) [N m] at ``w`` [rad/s]: the spec's full-load curve, linear between its points."""
        return float(np.interp(w, self.fl_w, self.fl_T))


def design_vehicle(veh, settings):
    """The car a plan is designed on.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    settings : ShiftSettings or LaunchSettings
        The plan's settings; ``[design] M_v`` [kg], when set, replaces the spec's body.M_v.

    Returns
    -------
    Vehicle
        ``veh`` itself, or a copy at ``[design] M_v`` when that is set and differs.
    """
    m = settings.design.M_v
    if m is None or float(m) == float(veh.body.M_v):
        return veh
    return veh.model_copy_with({"body.M_v": float(m)}, label=f"{settings.source}: design.M_v", key_prefix="")


def hm_numbers(veh, rm=None) -> HmNumbers:
    """The numbers of H_m for ``veh``.

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec (P_max [Pa], idle speed [rad/s] and full-load curve [rad/s, N m] from it).
    rm : ReducedModel, optional
        H_m of ``veh``; default ``drivesynth.reduction.reduce(veh)``.

    Returns
    -------
    HmNumbers
        The fields of :data:`SHARED_WITH_HMPARAMS` from ``HmParams(rm, veh)``, the rest from ``rm``
        and ``veh`` (SI units throughout).
    """
    rm = reduce(veh) if rm is None else rm
    sim = HmParams(rm, veh)
    return HmNumbers(
        **{name: getattr(sim, name) for name in SHARED_WITH_HMPARAMS},
        R=rm.R_eff, P_max=float(veh.clutch.P_max), idle=float(veh.engine.idle_speed),
        ratio={g: sim.r[g + 1] for g in rm.gears}, k={g: sim.k[g + 1] for g in rm.gears},
        b={g: sim.b[g + 1] for g in rm.gears},
        fl_w=tuple(float(v) for v in veh.engine.full_load_speed),
        fl_T=tuple(float(v) for v in veh.engine.full_load_torque))


def quasi_static_state(hm: HmNumbers, gear, omega_v, T_e, t_slope):
    """H_m's closed driveline moving as one body under a constant engine torque.

    Parameters
    ----------
    hm : HmNumbers
        The numbers of H_m.
    gear : int
        The engaged gear.
    omega_v : float
        The wheel speed [rad/s].
    T_e : float
        The engine torque [N m].
    t_slope : float
        The slope torque on the wheel [N m].

    Returns
    -------
    tuple of float
        (alpha_t [rad], omega_e [rad/s]): the twist that carries the common acceleration and the
        engine speed r omega_v (H_m's initial state).
    """
    r = hm.ratio[gear]
    we = r * omega_v
    tres = hm.air * omega_v * abs(omega_v) + hm.roll * max(-1.0, min(1.0, omega_v / hm.v_eps))
    t_v = -hm.b_v * omega_v - t_slope - tres
    t_c = T_e - hm.friction(we) - hm.B_p * we
    a_v = (r * t_c + t_v) / (hm.J_1 * r * r + hm.J_v)
    tsma = hm.J_v * a_v - t_v
    return tsma / hm.k[gear], we
