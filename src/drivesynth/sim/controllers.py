"""Controllers the simulator runs: the protocol, and linear controllers run in compiled code.

Protocol (any controller):

* ``dt`` [s], ``inputs`` / ``outputs`` (signal names), ``u_min`` / ``u_max``;
* ``reset()``;
* ``step(t, y, ref, gear=None) -> u`` with y = [omega_e, omega_vehicle]
  (measured), ``ref`` the reference vector of the sample and ``gear`` the
  engaged gear (-1..5); the output is held (ZOH) over the sample.

A controller may split ``step`` into ``output(t, y, ref, gear) -> u`` and
``update(u_applied)`` so that its internal model (an observer) sees the torque
the engine really got after saturation and actuator delay; the simulator then
calls both.  A controller with an internal state may also provide
``start(y0, ref0, gear)``, called once with the first measurement before the
first sample (a linear controller's ``initial_state(y0, ref0, gear) -> x_c``
is what it starts from; by default ``x0``).  A :class:`LinearController` also exposes its discrete
state-space matrices, scheduled on the gear, so
:func:`~drivesynth.sim.simulate.simulate` runs it inside the compiled loop:

    u[k] = sat(C_g x_c[k] + D_g v[k]),   x_c[k+1] = A_g x_c[k] + B_g v[k] + E_g u_applied[k],
    v = [y; ref],  g = engaged gear (matrices stacked for g = -1..5)
"""

from __future__ import annotations

import inspect

import numpy as np

N_GEARS = 7  # -1 (reverse), 0 (neutral), 1..5
MEASUREMENTS = ("omega_e", "omega_vehicle")


class LinearController:
    """A gear-scheduled discrete LTI controller (see the module docstring)."""

    def __init__(self, A, B, C, D, E=None, *, dt=0.01, u_min=-np.inf, u_max=np.inf, x0=None,
                 ref_names=("T_e_demand",), name="linear", meta=None, u_max_curve=None):
        A = np.asarray(A, float)
        n = A.shape[-1] if A.size else 0
        self.ref_names = tuple(ref_names)
        nv = len(MEASUREMENTS) + len(self.ref_names)
        self.A = _stack(A, (n, n))
        self.B = _stack(np.asarray(B, float), (n, nv))
        self.C = _stack(np.asarray(C, float), (1, n))
        self.D = _stack(np.asarray(D, float), (1, nv))
        self.E = _stack(np.zeros(n) if E is None else np.asarray(E, float), (n,))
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
        return self.x0.size

    def reset(self):
        self._x = self.x0.copy()

    def initial_state(self, y0, ref0, gear):
        """x_c at t = 0 given the first measurement (override: e.g. an observer at the plant's state)."""
        return self.x0.copy()

    def start(self, y0, ref0, gear):
        self._x = np.asarray(self.initial_state(y0, ref0, gear), float).reshape(self.n_states).copy()

    def output(self, t, y, ref, gear=1):
        g = int(gear) + 1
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
        g = self._g
        self._x = self.A[g] @ self._x + self.B[g] @ self._v + self.E[g] * float(u_applied)

    def step(self, t, y, ref, gear=1):
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u

    @classmethod
    def static_gain(cls, D, **kw):
        """u = D v: a memoryless law (e.g. feedback of the measured speeds)."""
        nv = len(MEASUREMENTS) + len(kw.get("ref_names", ("T_e_demand",)))
        return cls(A=np.zeros((0, 0)), B=np.zeros((0, nv)), C=np.zeros((1, 0)), D=D, **kw)


def _stack(M, shape):
    """Broadcast one matrix to all gears, or accept a (7, *shape) stack."""
    M = np.asarray(M, float)
    if M.shape == (N_GEARS,) + tuple(shape):
        return np.ascontiguousarray(M)
    return np.ascontiguousarray(np.broadcast_to(M.reshape(shape), (N_GEARS,) + tuple(shape)))


def speed_difference_damper(veh, gear, gain, dt=0.01, u_min=-60.0, u_max=145.0):
    """A 100 Hz active damper: T_e = T_demand - gain (omega_e - r omega_vehicle).

    The twist rate of the driveline seen through the two measured speeds is
    fed back, a textbook anti-shuffle law (used by the benchmark and tests).
    With ``gear=None`` it is scheduled on the engaged gear (off in neutral).
    ``gain``: one K for every gear, or five (gears 1..5; reverse takes 1st's):
    the wheel-side damping of one K falls with the square of the gear ratio.
    """
    gains = [float(k) for k in gain] if np.ndim(gain) else [float(gain)] * 5
    if len(gains) != 5:
        raise ValueError(f"gain: one value or five (gears 1..5), got {len(gains)}")
    D = np.zeros((N_GEARS, 1, 3))
    for g in range(-1, 6):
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
    gear lever g of the sample (gears -1..5); it ends when the demand leaves the floor.  A run that starts
    at the floor has had no tip-out and gets none.  A law that would sit at the floor keeps torque on both
    sides for the shuffle after the step, fading out slower than it.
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
                R = float(reserve_by_gear[min(max(g[k] + 1, 0), len(reserve_by_gear) - 1)])
                out[k] = max(d[k], floor + R * np.exp(-(k - k0) * dt / tau))
        else:
            k0 = -1
            above = True
    return out


def tip_out_reserve_shaping(floor, reserve_wheel, tau, ratios):
    """The ``demand_shaping`` dict of a controller for :func:`tip_out_reserve`: ``reserve_wheel`` N m at
    the wheel, divided by each gear's overall ratio (``ratios``: gear -> ratio; gears without one get no
    reserve), for gears -1..5.  None when the reserve is 0 (off)."""
    R = float(reserve_wheel)
    if R <= 0.0:
        return None
    ratios = {int(g): float(r) for g, r in ratios.items()}
    return {"floor": float(floor), "tau": float(tau),
            "reserve_by_gear": [R / ratios[g] if g in ratios else 0.0 for g in range(-1, 6)]}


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
                from drivesynth.models.detailed.layout import U_GEAR

                d = tip_out_reserve(d, u_sched[:, U_GEAR], float(getattr(ctrl, "dt")), float(shaping["floor"]),
                                    shaping["reserve_by_gear"], float(shaping["tau"]))
            cols.append(d)
        elif nm == "t_engine":      # the engine (oil) temperature the ECU measures, degC
            from drivesynth.models.detailed.layout import U_TENG

            cols.append(np.asarray(u_sched[:, U_TENG], float))
        elif nm == "one":
            cols.append(np.ones(u_sched.shape[0]))
        else:
            from drivesynth.base.errors import InputError

            raise InputError(f"controller reference '{nm}': unknown signal; fix: use T_e_demand, t_engine or one")
    return np.ascontiguousarray(np.stack(cols, axis=1)) if cols else np.zeros((u_sched.shape[0], 0))


class SampledController:
    """Runs any controller once per sample for the Python-side drivers (same law as the kernel)."""

    def __init__(self, ctrl, delay, u0):
        self.ctrl = ctrl
        self.delay = int(delay)
        self.buf = [float(u0)] * (self.delay + 1)
        self.split = hasattr(ctrl, "output") and hasattr(ctrl, "update")
        # a controller that also commands the clutch: clutch_pressure(t, y, ref, P_scheduled, gear) -> P_clutch
        self.has_pressure = hasattr(ctrl, "clutch_pressure")
        self.takes_gear = False
        if not self.split:
            try:
                self.takes_gear = "gear" in inspect.signature(ctrl.step).parameters
            except (TypeError, ValueError):
                self.takes_gear = False
        if hasattr(ctrl, "reset"):
            ctrl.reset()

    def command(self, k, t, y, ref_k, gear):
        c = self.ctrl
        if k == 0 and hasattr(c, "start"):
            c.start(y, ref_k, gear)
        if self.split:
            cmd = c.output(t, y, ref_k, gear)
        elif self.takes_gear:
            cmd = c.step(t, y, ref_k, gear=gear)
        else:
            cmd = c.step(t, y, ref_k)
        lo, hi = getattr(c, "u_min", -np.inf), getattr(c, "u_max", np.inf)
        cmd = min(max(float(cmd), lo), hi)
        self.buf[k % (self.delay + 1)] = cmd
        ua = self.buf[(k + 1) % (self.delay + 1)] if self.delay > 0 else cmd
        if self.split:
            c.update(ua)
        return ua

    def pressure(self, t, y, ref_k, p_sched, gear):
        """The clutch pressure of sample t (the scenario's ``p_sched`` unless the controller commands it);
        called after :meth:`command` of the same sample."""
        if not self.has_pressure:
            return p_sched
        return float(self.ctrl.clutch_pressure(t, y, ref_k, p_sched, gear))


def loop_signals(controller, dt, u_sched, index_te, ref=None, y_noise=None):
    """Check the controller's sample time and build the (ref, y_noise) arrays of a closed-loop run."""
    n = u_sched.shape[0]
    if controller is not None and abs(getattr(controller, "dt", dt) - dt) > 1e-12:
        from drivesynth.base.errors import InputError

        raise InputError(f"controller.dt: {controller.dt} s differs from the scenario's dt = {dt} s; "
                         "fix: design the controller at the scenario's sample time or set scenario.dt")
    if ref is None:
        ref = reference_signals(controller, u_sched, index_te)
    ref = np.ascontiguousarray(ref, float).reshape(n, -1)
    y_noise = np.zeros((n, 2)) if y_noise is None else np.ascontiguousarray(y_noise, float)
    return ref, y_noise
