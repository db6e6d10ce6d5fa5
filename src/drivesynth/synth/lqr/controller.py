"""The LQR + Kalman law of a gain file as a gear-scheduled linear controller, and its start state."""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.params import build_params
from drivesynth.sim.context import input_schedule
from drivesynth.sim.controllers import LinearController
from drivesynth.sim.initial import initial_state
from drivesynth.synth.lqr.layout import CONTROLLER_STATES, KIND, REF_NAMES, gains_slots

__all__ = ["LqrController", "controller_from_gains", "initial_controller_state", "prime"]


class LqrController(LinearController):
    """The LQR + Kalman law as a gear-scheduled LinearController (runs in the compiled loop),
    with :meth:`initial_state` to start the filter at the measured state instead of at zero."""

    def __init__(self, *a, init=None, **kw):
        self._init = init or {}
        super().__init__(*a, **kw)

    def initial_state(self, y0, ref0, gear):
        """x_c at t = 0 consistent with the measured speeds ``y0`` = (omega_e, omega_v) [rad/s] and the demand
        ``ref0[0]`` [N m] in gear ``gear``: the quasi-static state of H_m (the driveline accelerating as one
        body, H_m's road load on a flat road), the integrator at zero."""
        return initial_controller_state(self._init, y0, ref0, gear)

    def reset(self, y0=None, ref0=None, gear=None):
        """Back to ``x0``; with the first measurement ``y0`` (and ``ref0``, ``gear``) to :meth:`initial_state`."""
        if y0 is None:
            super().reset()
        else:
            self._x = self.initial_state(y0, ref0, 1 if gear is None else gear)


def initial_controller_state(init: dict, y0, ref0, gear) -> np.ndarray:
    """The law's state consistent with a first measurement (see ``LqrController.initial_state``).

    Parameters
    ----------
    init : dict
        ``plant``: H_m's constants (T_roll, air_coef, v_eps, T_offset, b_e, B_p, b_v_eq); ``gears``: per
        designed gear its ratio, k [N m/rad] and rigid shares a_n, a_w.
    y0 : array_like
        The measured (omega_e, omega_v) [rad/s].
    ref0 : array_like
        The reference at t = 0; ``ref0[0]`` the demanded engine torque [N m].
    gear : int
        The engaged gear.

    Returns
    -------
    ndarray, (5,)
        (alpha_t [rad], omega_e, omega_v [rad/s], T_load [N m], x_u = 0 [N m]); alpha_t = 0 in a gear
        without a design.
    """
    y_e, y_v = (float(v) for v in np.ravel(y0)[:2])
    t_dem = float(np.ravel(ref0)[0])
    pl = init["plant"]
    d0 = pl["T_roll"] * float(np.clip(y_v / pl["v_eps"], -1.0, 1.0)) + pl["air_coef"] * y_v * abs(y_v)
    alpha0 = 0.0
    gd = init["gears"].get(str(int(gear)))
    if gd is not None:
        r, k, a_n, a_w = gd["ratio"], gd["k"], gd["a_n"], gd["a_w"]
        n_dem = t_dem - pl["T_offset"] - (pl["b_e"] + pl["B_p"]) * y_e
        alpha0 = (a_n * r * n_dem + a_w * (pl["b_v_eq"] * y_v + d0)) / k
    return np.array([alpha0, y_e, y_v, d0, 0.0])


def prime(ctrl, veh, scen):
    """Start a controller at its :meth:`~LqrController.initial_state` of a scenario's t = 0.

    For simulators that start a LinearController at ``x0``: sets ``ctrl.x0`` from the measured speeds,
    the demand and the gear at t = 0 of the scenario's initial state.

    Parameters
    ----------
    ctrl : LqrController
        The controller (any with ``initial_state(y0, ref0, gear)`` and ``x0``).
    veh : Vehicle
        The vehicle simulated.
    scen : Scenario
        The scenario.

    Returns
    -------
    LqrController
        ``ctrl``, reset to its new ``x0``.
    """
    scen = scen.resolved(veh)        # inputs stated relative to the vehicle: the simulated one's numbers
    u = input_schedule(scen)
    x, _, _ = initial_state(veh, build_params(veh), scen, u[0])
    y0 = np.array([x[L.OMEGA_E], x[L.OMEGA_V]])
    ctrl.x0 = np.asarray(ctrl.initial_state(y0, [u[0, L.U_TE], 1.0], int(scen.initial.gear)), float)
    ctrl.reset()
    return ctrl


def _read_gains(data: dict) -> dict:
    """The matrix stacks (one per gear slot -1, 0, 1..N of the vehicle designed for: the file's designed and
    pass-through gears), limits and start data of an LQR gain file."""
    gears = data["gears"]
    pt = data["passthrough"]
    n = len(CONTROLLER_STATES)
    slots = gains_slots(data)
    k = len(slots)
    stacks = {"A": np.zeros((k, n, n)), "B": np.zeros((k, n, 4)),
              "C": np.zeros((k, 1, n)), "D": np.zeros((k, 1, 4)), "E": np.zeros((k, n))}
    shapes = {"A": (n, n), "B": (n, 4), "C": (1, n), "D": (1, 4), "E": (n,)}
    for g in slots:
        src_m = gears[str(g)]["controller"] if str(g) in gears else pt
        for key, shp in shapes.items():
            M = np.asarray(src_m[key], float)
            if M.shape != shp:
                raise ValueError(f"gear {g} {key} has shape {M.shape}, expected {shp}")
            if not np.all(np.isfinite(M)):
                raise ValueError(f"gear {g} {key} holds a non-finite number")
            stacks[key][g + 1] = M
    dt = float(data["dt"])
    u_min, u_max = float(data["u_min"]), float(data["u_max"])
    curve = data.get("u_max_curve")
    if curve is not None:
        curve = (np.asarray(curve[0], float), np.asarray(curve[1], float))
    ref_names = tuple(data.get("ref_names", REF_NAMES))
    pl = data["plant"]
    init = {"plant": {k: float(pl[k]) for k in ("T_roll", "air_coef", "v_eps", "T_offset", "b_e", "B_p",
                                                "b_v_eq")},
            "gears": {g: {"ratio": float(d["ratio"]), "k": float(d["k"]),
                          "a_n": float(d["reference"]["a_n"]), "a_w": float(d["reference"]["a_w"])}
                      for g, d in gears.items()}}
    return {"stacks": stacks, "dt": dt, "u_min": u_min, "u_max": u_max, "curve": curve, "ref_names": ref_names,
            "init": init}


def controller_from_gains(data: dict) -> LqrController:
    """The gear-scheduled LinearController of an LQR gain file.

    Parameters
    ----------
    data : dict
        The gain-file content (``_path``: the file, for the messages).

    Returns
    -------
    LqrController
        The law for the gear slots -1, 0, 1..N, its limits [N m], sample time [s] and tip-out reserve.

    Raises
    ------
    InputError
        When the file is malformed or its reference signals are not the law's.
    """
    src = data.get("_path", "gain file")
    try:
        g = _read_gains(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{src}: LQR gain file is malformed ({type(exc).__name__}: {exc}); "
                         "fix: re-run drivesynth design lqr") from None
    if g["ref_names"] != REF_NAMES:
        raise InputError(f"{src}: ref_names: expected {list(REF_NAMES)} (got {list(g['ref_names'])}); "
                         "fix: re-run drivesynth design lqr")
    s = g["stacks"]
    ctrl = LqrController(s["A"], s["B"], s["C"], s["D"], s["E"], dt=g["dt"], init=g["init"],
                         u_min=g["u_min"], u_max=g["u_max"], u_max_curve=g["curve"], ref_names=REF_NAMES,
                         name=f"LQR+Kalman {data.get('name', '')}".strip(),
                         meta={"kind": KIND, "name": data.get("name"), "vehicle": data.get("vehicle")})
    res = data.get("tip_out_reserve")
    ctrl.demand_shaping = None if not res else {"floor": float(res["floor"]), "tau": float(res["tau"]),
                                                "reserve_by_gear": [float(v) for v in res["reserve_by_gear"]]}
    return ctrl
