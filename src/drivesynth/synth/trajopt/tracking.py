"""The controller of a shift / launch gain file: the plan's feedforward and its tracking law.

Tracking law (stored in the gain file and played by :class:`TrajectoryController`)::

    T_e = sat( T_ff(t) + K_speed (omega_e_ref(t) - omega_e) - K_twist ((omega_e - r omega_v) - d_ref(t)) )

with T_ff the feedforward (the plan's T_e, its mean over the sample), r the
overall ratio of the phase's gear (0 in neutral), d_ref = omega_e - r omega_v
along the plan, K_twist active with the clutch Close and a gear engaged
(anti-shuffle: r (d alpha_t/dt) is the twist rate seen at the engine),
K_speed in neutral / Open (engine-speed synchronisation, idle hold) and in Slip
(engine speed while coupling; in Slip also + K_speed_slip_i times the integral of
omega_e_ref - omega_e over the phase, held while the command saturates: it takes up
the difference between H_m's friction line and clutch and H_M's); sat to
[T_e_min, T_max(omega_e)].  Before the
plan the driver's demand T_e_before is fed forward, after it the scenario's
demand (reference ``T_e_demand``) with the K_twist damping.

The controller reads the gain file only (no optimiser, no CasADi).
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.base.errors import InputError

__all__ = ["DT_TOL", "FeedforwardOnly", "TrajectoryController", "controller_from_gains"]

DT_TOL = 1e-9       # s: a time within DT_TOL of a phase's start belongs to that phase


def _phase_index(phases, t):
    """The phase (with its wait) that holds time t, or -1 before / len after the plan."""
    if t < phases[0]["t0"] - DT_TOL:
        return -1
    for i, p in enumerate(phases):
        if t < p["t_next"] - DT_TOL:
            return i
    return len(phases)


class TrajectoryController:
    """Plays a shift / launch plan (feedforward + tracking law, see the module docstring) through the protocol.

    Parameters
    ----------
    data : dict
        The content of a shift / launch gain file (kind "shift" or "launch"); InputError otherwise.

    Notes
    -----
    Inputs ``omega_e``, ``omega_vehicle`` [rad/s] and the references ``T_e_demand`` [N m] (and
    ``t_engine`` [degC] with the clutch estimate); output ``T_e`` [N m]; the clutch pressure [Pa]
    through :meth:`clutch_pressure`.
    """

    def __init__(self, data: dict):
        if data.get("kind") not in ("shift", "launch"):
            raise InputError(f"gain file: kind '{data.get('kind')}' is not a trajectory; "
                             f"fix: load a shift or launch gain file")
        self.data = data
        self.name = data.get("name", data["kind"])
        self.dt = float(data["dt"])
        tr = data["tracking"]
        self.ref_names = tuple(tr.get("ref_names", ["T_e_demand"]))
        self.inputs = ("omega_e", "omega_vehicle") + self.ref_names
        self.outputs = ("T_e",)
        self.K_twist = float(tr["K_twist"])
        self.K_neutral = float(tr["K_speed_neutral"])
        self.K_slip = float(tr["K_speed_slip"])
        self.K_slip_i = float(tr.get("K_speed_slip_i", 0.0))
        self.adapt_tau = float(tr.get("clutch_adapt_tau", 0.0))
        self.cm = tr.get("clutch_model")
        if self.adapt_tau > 0.0 and (not self.cm or "t_engine" not in self.ref_names):
            raise InputError("gain file: tracking.clutch_adapt_tau > 0 needs tracking.clutch_model and the reference "
                             "t_engine in tracking.ref_names; fix: re-run drivesynth design launch")
        self._i_teng = self.ref_names.index("t_engine") if "t_engine" in self.ref_names else -1
        self.ratios = {int(g): float(r) for g, r in tr["ratios"].items()}
        self.ratios[0] = 0.0
        self.fl_w = np.asarray(tr["full_load"]["omega"], float)
        self.fl_T = np.asarray(tr["full_load"]["T"], float)
        self.u_min = float(tr["T_e_min"])
        self.u_max = float(np.max(self.fl_T))
        plan = data["plan"]
        self.t_start, self.t_end = float(plan["t_start"]), float(plan["t_end"])
        self.phases = plan["phases"]
        nd = plan["nodes"]
        self.tn = np.asarray(nd["t"], float)
        self.te = np.asarray(nd["T_e"], float)
        self.we = np.asarray(nd["omega_e"], float)
        self.dref = np.asarray(nd["d_ref"], float)
        sched = data["schedule"]
        self.te_before = float(sched["T_e"]["value"][0])
        hold = data["hold"]
        self.hold_t = np.asarray(hold["t"], float) + 0.0
        self.hold_we = np.asarray(hold["omega_e"], float)
        self.first = self.phases[0]
        self.last = self.phases[-1]
        self.before_gear = int(sched["gear"]["value"][0])
        self.before_mode = "open" if data["kind"] == "launch" else "close"
        self.reset()

    def reset(self):
        """Forget the clutch estimate and the integral of the engine-speed error (a new run)."""
        self._s = 1.0           # the clutch's friction against H_m's, estimated in Slip (the pressure divisor)
        self._prev = None       # (omega_e, T_e applied, P applied) of the previous Slip sample
        self._u = None
        self._i_err = 0.0       # integral of (omega_e_ref - omega_e) over the Slip phase [rad]
        self._i_pending = 0.0   # this sample's increment (0 when the command saturated), added by update()

    def output(self, t, y, ref, gear=None):
        """The engine torque command [N m] of sample ``t`` [s] from y = (omega_e, omega_vehicle) [rad/s]
        and the references ``ref`` (T_e_demand [N m], t_engine [degC])."""
        we, wv = float(y[0]), float(y[1])
        ref = np.atleast_1d(np.asarray(ref, float))
        i = _phase_index(self.phases, t)
        if i < 0:
            mode, g = self.before_mode, self.before_gear
            tff = self.te_before
            w_ref = float(np.interp(t, self.hold_t, self.hold_we))
            d_ref = 0.0
        elif i >= len(self.phases):
            mode, g = "close", int(self.last["gear"])
            tff = float(ref[0]) if ref.size else float(self.te[-1])
            w_ref, d_ref = we, 0.0
        else:
            p = self.phases[i]
            mode, g = p["mode"], int(p["gear"])
            tff = float(np.interp(t + 0.5 * self.dt, self.tn, self.te))
            w_ref = float(np.interp(t, self.tn, self.we))
            d_ref = float(np.interp(t, self.tn, self.dref))
        r = self.ratios.get(g, 0.0) if g != 0 else 0.0
        u = tff
        if mode == "close":
            u -= self.K_twist * ((we - r * wv) - d_ref)
        elif mode in ("neutral", "open"):
            u += self.K_neutral * (w_ref - we)
        elif mode == "slip":
            u += self.K_slip * (w_ref - we) + self.K_slip_i * self._i_err
        if mode != "slip":
            self._i_err = 0.0
        hi = float(np.interp(we, self.fl_w, self.fl_T))
        u_free = u
        u = min(max(u, self.u_min), hi)
        # anti-windup: this sample's error is integrated (by update) only when the command is not clipped
        self._i_pending = (w_ref - we) * self.dt if mode == "slip" and u == u_free else 0.0
        self._u = u
        return u

    def _friction(self, w, t_engine):
        fr = self.cm["friction"]
        rows = [np.interp(abs(w), fr["omega"], r) for r in fr["T"]]
        return float(np.interp(t_engine, fr["t_engine"], rows)) if len(rows) > 1 else float(rows[0])

    def clutch_pressure(self, t, y, ref, p_ff, gear=None):
        """The clutch pressure of sample t: the plan's ``p_ff`` (the scenario's P_clutch), in Slip divided by
        the estimated friction ratio s when clutch_adapt_tau > 0 (a grabby clutch gets less pressure, a weak
        one more).

        s is the clutch torque the engine felt over the last sample, from the engine's own equation in Slip,
        T_c = T_e - T_fric(omega_e, t_engine) - J_e domega_e/dt (the engine's friction map at the measured
        temperature, the reference ``t_engine``), over the cap_d P that H_m predicts for the pressure
        applied; clipped to [0.5, 2] and low-passed with clutch_adapt_tau."""
        if self.adapt_tau <= 0.0:
            return p_ff
        cm = self.cm
        i = _phase_index(self.phases, t)
        slip = 0 <= i < len(self.phases) and self.phases[i]["mode"] == "slip"
        we = float(y[0])
        ref = np.atleast_1d(np.asarray(ref, float))
        t_eng = float(ref[self._i_teng])
        if slip and self._prev is not None:
            we0, te0, p0 = self._prev
            if p0 > 0.05 * cm["P_max"]:
                tc = te0 - self._friction(0.5 * (we + we0), t_eng) - cm["J_e"] * (we - we0) / self.dt
                s_meas = min(max(tc / (cm["cap_d"] * p0), 0.5), 2.0)
                self._s += (1.0 - math.exp(-self.dt / self.adapt_tau)) * (s_meas - self._s)
        p = min(max(p_ff / self._s, 0.0), cm["P_max"]) if slip else p_ff
        self._prev = (we, float(self._u if self._u is not None else 0.0), p) if slip else None
        return p

    def update(self, u_applied):
        """Take the torque actually applied [N m] and the sample's integral increment."""
        self._i_err += self._i_pending
        self._i_pending = 0.0
        self._u = float(u_applied)

    def step(self, t, y, ref, gear=None):
        """:meth:`output` then :meth:`update`; returns the command [N m]."""
        u = self.output(t, y, ref, gear)
        self.update(u)
        return u


def controller_from_gains(data: dict) -> TrajectoryController:
    """The controller of a shift / launch gain file (feedforward + tracking law).

    Parameters
    ----------
    data : dict
        The gain file's content (kind "shift" or "launch").

    Returns
    -------
    TrajectoryController
        The controller for ``simulate()`` (T_e in N m, P_clutch in Pa, at the file's dt in s).
    """
    return TrajectoryController(data)


class FeedforwardOnly(TrajectoryController):
    """The plan's feedforward alone (tracking gains zero): the open-loop replay through the protocol."""

    def __init__(self, data):
        super().__init__(data)
        self.K_twist = self.K_neutral = self.K_slip = self.K_slip_i = 0.0
        self.adapt_tau = 0.0
