"""Controllers the simulator runs: linear controllers run in compiled code, and the per-sample driver.

The protocol every controller follows (``dt``, ``reset()``, ``step(t, y, ref, gear=None) -> T_e``,
and the optional capabilities ``output`` / ``update``, ``clutch_pressure``, ``start``) is written out
in :mod:`drivesynth.sim.protocol`.  This module holds:

* :class:`LinearController`, the matrices-carrying kind: a gear-scheduled discrete LTI law whose
  matrices :func:`~drivesynth.sim.simulate.simulate` runs inside the compiled loop,

      u[k] = sat(C_g x_c[k] + D_g v[k]),   x_c[k+1] = A_g x_c[k] + B_g v[k] + E_g u_applied[k],
      v = [y; ref],  g = engaged gear (matrices stacked for the gear slots g = -1, 0, 1..N)

  (a linear controller's ``initial_state(y0, ref0, gear) -> x_c`` is what it starts from; by
  default ``x0``);
* :func:`speed_difference_damper`, the textbook anti-shuffle law as a :class:`LinearController`;
* the reference signals a controller asks for (:func:`reference_signals`, :func:`tip_out_reserve`);
* :class:`SampledController`, which runs any controller once per sample for the Python-side drivers.
"""

from __future__ import annotations

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed.layout import U_GEAR, U_TENG
from drivesynth.sim.protocol import (
    ClutchPressureController,
    SplitController,
    StartsAtRun,
    check_controller,
    step_takes_gear,
)
from drivesynth.spec.gears import gear_range, gear_slots, n_slots

__all__ = ["MEASUREMENTS", "LinearController", "SampledController", "empty_stacks", "loop_signals",
           "reference_signals", "speed_difference_damper", "tip_out_reserve", "tip_out_reserve_shaping"]

MEASUREMENTS = ("omega_e", "omega_vehicle")


class LinearController:
    """A gear-scheduled discrete LTI controller, the kind the compiled loop runs (see the module docstring).

    Parameters
    ----------
    A, B, C, D : array_like
        The discrete state-space matrices: one matrix for every gear (a law that does not depend on the
        gear), or a stack over the gear slots -1, 0, 1..N of the vehicle it is designed for (first axis
        N + 2, index gear + 1; every stack the same length).  Shapes per gear: A (n, n), B (n, n_v),
        C (1, n), D (1, n_v), with n_v = 2 + len(ref_names) inputs v = [omega_e, omega_vehicle [rad/s]; ref].
        :meth:`stacks` gives the matrices for a vehicle's gear slots.
    E : array_like, optional
        (n,) per gear: the applied torque [N m] fed back into the state (an observer); default 0.
    dt : float
        Sample time [s].
    u_min, u_max : float
        Bounds on the command T_e [N m].
    x0 : array_like, optional
        Initial controller state (default 0).
    ref_names : tuple of str
        The reference signals v[2:] (see :func:`reference_signals`).
    name : str
        Label for reports.
    meta : dict, optional
        Free-form design information carried along.
    u_max_curve : (speeds, torques), optional
        Upper limit over the measured |omega_e| [rad/s] -> [N m] (the full-load curve), clamped at
        its ends; the command is clipped to min(u_max, curve).
    """

    def __init__(self, A, B, C, D, E=None, *, dt=0.01, u_min=-np.inf, u_max=np.inf, x0=None,
                 ref_names=("T_e_demand",), name="linear", meta=None, u_max_curve=None):
        A = np.asarray(A, float)
        n = A.shape[-1] if A.size else 0
        self.ref_names = tuple(ref_names)
        nv = len(MEASUREMENTS) + len(self.ref_names)
        mats = {"A": (A, (n, n)), "B": (np.asarray(B, float), (n, nv)), "C": (np.asarray(C, float), (1, n)),
                "D": (np.asarray(D, float), (1, nv)), "E": (np.zeros(n) if E is None else np.asarray(E, float), (n,))}
        slots = {M.shape[0] for M, shp in mats.values() if _is_stack(M, shp)}
        if len(slots) > 1:
            raise ValueError(f"A, B, C, D, E: stacks over different numbers of gear slots ({sorted(slots)})")
        #: True when the law depends on the engaged gear (its matrices are stacks over the gear slots)
        self.scheduled = bool(slots)
        k = slots.pop() if slots else 1          # a law for every gear: one slot, broadcast by stacks()
        for key, (M, shp) in mats.items():
            setattr(self, key, _stack(M, shp, k))
        self.dt = float(dt)
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        # optional upper limit over the measured engine speed (the full-load curve): (speeds rad/s, torques N m),
        # clamped at its ends; the command is clipped to min(u_max, curve(|omega_e measured|))
        if u_max_curve is None:
            self.u_max_w, self.u_max_T = np.zeros(0), np.zeros(0)
        else:
            w, T = (np.asarray(c, float).ravel() for c in u_max_curve)
            if w.size < 1 or w.size != T.size or np.any(np.diff(w) <= 0) or not np.all(np.isfinite(T)):
                raise ValueError("u_max_curve: speeds must increase and match the torques one to one")
            self.u_max_w, self.u_max_T = w, T
        self.x0 = np.zeros(n) if x0 is None else np.asarray(x0, float).reshape(n)
        self.name = name
        self.meta = dict(meta or {})
        self.inputs = MEASUREMENTS + self.ref_names
        self.outputs = ("T_e",)
        self.reset()

    @property
    def n_states(self):
        """Number of controller states n."""
        return self.x0.size

    def reset(self):
        """Back to ``x0``."""
        self._x = self.x0.copy()

    def initial_state(self, y0, ref0, gear):
        """x_c at t = 0 given the first measurement (override: e.g. an observer at the plant's state)."""
        return self.x0.copy()

    def start(self, y0, ref0, gear):
        """Start from :meth:`initial_state` at the first measurement ``y0`` [rad/s], reference ``ref0``, gear."""
        self._x = np.asarray(self.initial_state(y0, ref0, gear), float).reshape(self.n_states).copy()

    def output(self, t, y, ref, gear=1):
        """The command sat(C_g x_c + D_g v) [N m] of the sample, v = [y [rad/s]; ref]; the state is
        advanced by :meth:`update`."""
        g = int(gear) + 1 if self.scheduled else 0
        v = np.concatenate([np.asarray(y, float), np.atleast_1d(np.asarray(ref, float))])
        self._v = v
        self._g = g
        u = float(self.C[g, 0] @ self._x + self.D[g, 0] @ v)
        return min(max(u, self.u_min), float(self.upper_limit(v[0])))

    def upper_limit(self, omega_e):
        """The upper torque limit at the measured engine speed(s) ``omega_e``: u_max, or the curve if lower."""
        if not self.u_max_w.size:
            return np.full(np.shape(omega_e), self.u_max) if np.ndim(omega_e) else self.u_max
        return np.minimum(self.u_max, np.interp(np.abs(omega_e), self.u_max_w, self.u_max_T))

    def update(self, u_applied):
        """x_c <- A_g x_c + B_g v + E_g u_applied, with the torque the engine got, ``u_applied`` [N m]."""
        g = self._g
        self._x = self.A[g] @ self._x + self.B[g] @ self._v + self.E[g] * float(u_applied)

    def step(self, t, y, ref, gear=1):
        """:meth:`output` then :meth:`update` with the command itself: T_e [N m] of the sample."""
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u

    @property
    def n_slots(self) -> int | None:
        """The number of gear slots the law is scheduled on (N + 2), None for a law for every gear."""
        return int(self.A.shape[0]) if self.scheduled else None

    def check_gears(self, n_gears: int) -> None:
        """The law against a vehicle with ``n_gears`` forward gears: a scheduled law needs one slot per gear.

        Raises
        ------
        InputError
            When the law is scheduled on another number of gears than the vehicle has (one line).
        """
        if self.scheduled and self.A.shape[0] != n_slots(n_gears):
            have = self.A.shape[0] - 2
            raise InputError(f"controller '{self.name}': its law is scheduled on gears -1, 0, {gear_range(have)} "
                             f"({have} forward gears), and the vehicle has {n_gears}; fix: design the "
                             f"controller for this vehicle (one law per gear slot -1, 0, {gear_range(n_gears)})")

    def stacks(self, n_gears: int) -> tuple:
        """(A, B, C, D, E) stacked over the gear slots -1, 0, 1..``n_gears`` of a vehicle (contiguous, first
        axis ``n_gears`` + 2, index gear + 1), for the compiled loop.

        Raises
        ------
        InputError
            When the law is scheduled on another number of gears than the vehicle has (:meth:`check_gears`).
        """
        self.check_gears(n_gears)
        k = n_slots(n_gears)
        if self.scheduled:
            return self.A, self.B, self.C, self.D, self.E
        return tuple(np.ascontiguousarray(np.broadcast_to(M[0], (k,) + M.shape[1:]))
                     for M in (self.A, self.B, self.C, self.D, self.E))

    @classmethod
    def static_gain(cls, D, **kw):
        """u = D v: a memoryless law (e.g. feedback of the measured speeds)."""
        nv = len(MEASUREMENTS) + len(kw.get("ref_names", ("T_e_demand",)))
        return cls(A=np.zeros((0, 0)), B=np.zeros((0, nv)), C=np.zeros((1, 0)), D=D, **kw)


def _is_stack(M, shape) -> bool:
    """Whether ``M`` is a stack of matrices of ``shape`` over gear slots (one more axis, in front)."""
    return M.ndim == len(shape) + 1 and M.shape[1:] == tuple(shape)


def _stack(M, shape, k):
    """A stack of ``k`` gear slots: ``M`` itself if it is one, else one matrix broadcast to every slot."""
    M = np.asarray(M, float)
    if _is_stack(M, shape):
        return np.ascontiguousarray(M)
    return np.ascontiguousarray(np.broadcast_to(M.reshape(shape), (k,) + tuple(shape)))


def empty_stacks(n_gears: int, nv: int) -> tuple:
    """The (A, B, C, D, E) of no controller (zero states) for the compiled loop, over ``n_gears`` + 2 slots."""
    k = n_slots(n_gears)
    return (np.zeros((k, 0, 0)), np.zeros((k, 0, nv)), np.zeros((k, 1, 0)), np.zeros((k, 1, nv)),
            np.zeros((k, 0)))


def speed_difference_damper(veh, gear, gain, dt=0.01, u_min=-60.0, u_max=145.0):
    """A 100 Hz active damper: T_e = T_demand - gain (omega_e - r omega_vehicle).

    The twist rate of the driveline seen through the two measured speeds is
    fed back, a textbook anti-shuffle law (used by the benchmark and tests).
    With ``gear=None`` it is scheduled on the engaged gear (off in neutral).
    ``gain``: one K for every gear, or one per forward gear 1..N of ``veh`` (reverse takes 1st's):
    the wheel-side damping of one K falls with the square of the gear ratio.

    Parameters
    ----------
    veh : Vehicle
        The vehicle (gear ratios, final drive).
    gear : int or None
        The one gear it acts in (the demand passes through in the others), or None for every gear.
    gain : float or sequence of N floats
        K [N m s/rad], N = ``veh.n_gears``.
    dt : float
        Sample time [s].
    u_min, u_max : float
        Bounds on the command [N m].

    Returns
    -------
    LinearController
        A memoryless law v = [omega_e, omega_vehicle, T_e_demand] -> T_e.
    """
    n = veh.n_gears
    gains = [float(k) for k in gain] if np.ndim(gain) else [float(gain)] * n
    if len(gains) != n:
        raise InputError(f"gain: {len(gains)} values, and vehicle {veh.meta.name} has {n} forward gears; fix: give "
                         f"one value for every gear, or {n}: one per forward gear {gear_range(n)}")
    D = np.zeros((n_slots(n), 1, 3))
    for g in gear_slots(n):
        if g == 0 or (gear is not None and g != gear):
            D[g + 1, 0] = [0.0, 0.0, 1.0]
        else:
            K = gains[max(g, 1) - 1]
            r = float(veh.gear_ratio(g)) * float(veh.gearbox.tau_diff)
            D[g + 1, 0] = [-K, K * r, 1.0]
    label = f"{gains[0]:g}" if len(set(gains)) == 1 else "/".join(f"{k:g}" for k in gains)
    return LinearController.static_gain(D=D, dt=dt, u_min=u_min, u_max=u_max,
                                        name=f"speed-difference damper K={label}")


def tip_out_reserve(demand, gear, dt, floor, reserve_by_gear, tau, band=0.5):
    """The demand with a torque reserve above the closed-throttle floor after each tip-out (causal).

    When the demand falls from above to within ``band`` N m of ``floor`` (a tip-out), the shaped demand
    becomes max(demand, floor + R_g exp(-(t - t_tip) / tau)), R_g = ``reserve_by_gear[g + 1]`` for the
    gear lever g of the sample (gear slots -1, 0, 1..N; a gear beyond the list has no reserve); it ends
    when the demand leaves the floor.  A run that starts
    at the floor has had no tip-out and gets none.  A law that would sit at the floor keeps torque on both
    sides for the shuffle after the step, fading out slower than it.

    Parameters
    ----------
    demand : array_like, shape (n,)
        The driver's demand per sample [N m].
    gear : array_like, shape (n,)
        The gear lever per sample (-1, 0, 1..N).
    dt : float
        Sample time [s].
    floor : float
        The closed-throttle torque floor [N m].
    reserve_by_gear : sequence of floats
        R_g for the gear slots -1, 0, 1..N [N m] (engine side).
    tau : float
        Decay time of the reserve [s].
    band : float
        How close to the floor [N m] counts as at the floor.

    Returns
    -------
    ndarray, shape (n,)
        The shaped demand [N m].
    """
    d = np.asarray(demand, float)
    g = np.asarray(gear).astype(int)
    out = d.copy()
    k0 = -1           # sample of the tip-out being shaped (-1: none)
    above = False     # the demand was above the floor band at some earlier sample of this stretch
    for k in range(d.size):
        if d[k] <= floor + band:
            if k0 < 0 and above:
                k0 = k
            above = False
            if k0 >= 0:
                i = max(g[k] + 1, 0)
                R = float(reserve_by_gear[i]) if i < len(reserve_by_gear) else 0.0
                out[k] = max(d[k], floor + R * np.exp(-(k - k0) * dt / tau))
        else:
            k0 = -1
            above = True
    return out


def tip_out_reserve_shaping(floor, reserve_wheel, tau, ratios, n_gears=None):
    """The ``demand_shaping`` dict of a controller for :func:`tip_out_reserve`: ``reserve_wheel`` N m at
    the wheel, divided by each gear's overall ratio (``ratios``: gear -> ratio; gears without one get no
    reserve), for the gear slots -1, 0, 1..``n_gears`` (default: up to the highest gear of ``ratios``).
    None when the reserve is 0 (off)."""
    R = float(reserve_wheel)
    if R <= 0.0:
        return None
    ratios = {int(g): float(r) for g, r in ratios.items()}
    top = int(n_gears) if n_gears is not None else max([1, *ratios])
    return {"floor": float(floor), "tau": float(tau),
            "reserve_by_gear": [R / ratios[g] if g in ratios else 0.0 for g in gear_slots(top)]}


def reference_signals(ctrl, u_sched, index_te):
    """The reference columns a controller asks for (by name), one row per sample.  A controller with a
    ``demand_shaping`` dict (floor, reserve_by_gear, tau) gets the demand through :func:`tip_out_reserve`."""
    names = getattr(ctrl, "ref_names", ("T_e_demand",))
    shaping = getattr(ctrl, "demand_shaping", None)
    cols = []
    for nm in names:
        if nm == "T_e_demand":
            d = u_sched[:, index_te]
            if shaping:
                d = tip_out_reserve(d, u_sched[:, U_GEAR], float(ctrl.dt), float(shaping["floor"]),
                                    shaping["reserve_by_gear"], float(shaping["tau"]))
            cols.append(d)
        elif nm == "t_engine":      # the engine (oil) temperature the ECU measures, degC
            cols.append(np.asarray(u_sched[:, U_TENG], float))
        elif nm == "one":
            cols.append(np.ones(u_sched.shape[0]))
        else:
            raise InputError(f"controller reference '{nm}': unknown signal; fix: use T_e_demand, t_engine or one")
    return np.ascontiguousarray(np.stack(cols, axis=1)) if cols else np.zeros((u_sched.shape[0], 0))


class SampledController:
    """Runs any controller once per sample for the Python-side drivers (the same law as the kernel's).

    What the controller can do is decided once, from the protocols of :mod:`drivesynth.sim.protocol`:
    a :class:`~drivesynth.sim.protocol.SplitController` is run through ``output`` and ``update``
    (its observer sees the applied torque), any other :class:`~drivesynth.sim.protocol.Controller`
    through ``step``; a :class:`~drivesynth.sim.protocol.StartsAtRun` gets ``start`` before the first
    sample, a :class:`~drivesynth.sim.protocol.ClutchPressureController` commands the clutch
    pressure (:meth:`pressure`).  The gear goes by keyword, ``gear=g``; the one adapter: a ``step``
    without a ``gear`` parameter (the protocol's earlier ``step(t, y, ref)``) is called without it.

    Parameters
    ----------
    ctrl : Controller
        The controller; :func:`~drivesynth.sim.protocol.check_controller` refuses anything else
        with an :class:`~drivesynth.base.errors.InputError`.
    delay : int
        Actuator delay [samples]: the torque applied at sample k is the command of sample k - delay.
    u0 : float
        Engine torque [N m] applied over the first ``delay`` samples.
    """

    def __init__(self, ctrl, delay, u0):
        check_controller(ctrl)
        self.ctrl = ctrl
        self.delay = int(delay)
        self.buf = [float(u0)] * (self.delay + 1)
        self.split = isinstance(ctrl, SplitController)
        self.has_pressure = isinstance(ctrl, ClutchPressureController)
        self.starts = isinstance(ctrl, StartsAtRun)
        self.takes_gear = self.split or step_takes_gear(ctrl)
        ctrl.reset()
        # optional torque limits (protocol: u_min / u_max, default unbounded), read once like the compiled loop's
        self.lo, self.hi = getattr(ctrl, "u_min", -np.inf), getattr(ctrl, "u_max", np.inf)

    def command(self, k, t, y, ref_k, gear):
        """The engine torque [N m] applied over sample ``k`` (instant ``t`` [s]).

        Parameters
        ----------
        k : int
            Sample index.
        t : float
            Sample instant k dt [s].
        y : ndarray, shape (2,)
            Measured [omega_e, omega_vehicle] [rad/s].
        ref_k : ndarray
            The reference signals of the sample.
        gear : int
            Engaged gear, -1, 0, 1..N.

        Returns
        -------
        float
            The command of sample k - ``delay`` clipped to [u_min, u_max] [N m].
        """
        c = self.ctrl
        if k == 0 and self.starts:
            c.start(y, ref_k, gear)
        if self.split:
            cmd = c.output(t, y, ref_k, gear=gear)
        elif self.takes_gear:
            cmd = c.step(t, y, ref_k, gear=gear)
        else:
            cmd = c.step(t, y, ref_k)
        cmd, lo, hi = float(cmd), self.lo, self.hi
        cmd = lo if lo > cmd else cmd     # min(max(cmd, lo), hi), without the builtins' argument handling
        cmd = hi if hi < cmd else cmd
        ua = cmd
        if self.delay > 0:
            self.buf[k % (self.delay + 1)] = cmd
            ua = self.buf[(k + 1) % (self.delay + 1)]
        if self.split:
            c.update(ua)
        return ua

    def pressure(self, t, y, ref_k, p_sched, gear):
        """The clutch pressure [Pa] of sample ``t`` [s]: the scenario's ``p_sched`` [Pa] unless the
        controller commands it; called after :meth:`command` of the same sample."""
        if not self.has_pressure:
            return p_sched
        return float(self.ctrl.clutch_pressure(t, y, ref_k, p_sched, gear=gear))


def loop_signals(controller, dt, u_sched, index_te, ref=None, y_noise=None):
    """Check the controller's sample time and build the (ref, y_noise) arrays of a closed-loop run."""
    n = u_sched.shape[0]
    if controller is not None and abs(getattr(controller, "dt", dt) - dt) > 1e-12:
        raise InputError(f"controller.dt: {controller.dt} s differs from the scenario's dt = {dt} s; "
                         "fix: design the controller at the scenario's sample time or set scenario.dt")
    if ref is None:
        ref = reference_signals(controller, u_sched, index_te)
    ref = np.ascontiguousarray(ref, float).reshape(n, -1)
    y_noise = np.zeros((n, 2)) if y_noise is None else np.ascontiguousarray(y_noise, float)
    return ref, y_noise
