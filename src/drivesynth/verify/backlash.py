"""Backlash crossings from the event log, and the once-per-reversal property.

The semi-axle backlash FSM of H_M (Fig. 14) has three states: 0
Coupled-Down (the wheels drive the engine: coast), 1 Free (in the gap), 2
Coupled-Up (the engine drives the wheels).  The simulator logs every
transition at its located time; an entry into a coupled state carries the
relative speed ``omega_diff - omega_w`` at contact (the impact speed, rad/s
at the wheel).

From that log (:func:`backlash_episodes`):

* a **crossing** leaves one coupled side and makes contact on the other
  (Down -> Free -> Up is direction +1, "up"; Up -> Free -> Down is -1):
  its departure time, contact time, time spent in the gap and impact speed;
* a **rebound** leaves a coupled side and comes back to the same side (the
  shuffle separates the flanks without reversing the torque);
* a **closure** makes contact from a start in the gap (e.g. a launch from
  rest), with no departure.

**Torque reversals** (:func:`torque_reversals`) are taken from the driver's
demand, not from the simulated (controller-dependent) torque: the
quasi-static semi-axle torque is what the semi-axle would carry if the
driveline moved as one rigid body under the demand,

    T_qs = (J_ws T_drive + J_es T_load) / (J_es + J_ws),

with T_drive = r (T_demand - T_fric(omega_e)) (clutch closed),
r T_clutch (slipping), 0 (open or neutral); T_load the road load at the
wheels (rolling, slope, air, brake, hub friction); J_es the inertia on the
engine side of the gap reflected to the differential and J_ws = J_w + J_v.
Its sign says which flank the driveline should rest on.  A reversal is a
change of that sign with a hysteresis of ``band`` N m (the first time it
leaves the band counts as the first reversal when the run starts inside it).

**Property** (the ARCH-COMP drivetrain benchmark's "the gap is crossed at
most once per torque reversal and never crossed back"): within each window
from a reversal to the next, at most one crossing in the reversal's
direction and none against it; before the first reversal, none against the
initial torque sign.  Crossings are assigned to the window holding their
departure time.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from drivesynth.models.detailed import layout as L

#: Hysteresis band of the quasi-static torque sign, N m at the semi-axle.
#: 5 N m at the wheels is 0.7 N m at the crankshaft in 2nd gear, far below
#: the 10 N m and more of a pedal step and above the drift of the load terms.
REVERSAL_BAND = 5.0

DOWN, FREE, UP = 0, 1, 2

BACKLASH_KEYS = (
    "bl_contacts",
    "bl_crossings",
    "bl_rebounds",
    "bl_reversals",
    "bl_max_crossings_per_reversal",
    "bl_back_crossings",
    "bl_once_per_reversal",
    "bl_max_impact_speed",
    "bl_max_crossing_impact_speed",
    "bl_max_time_in_gap",
    "bl_first_crossing_time",
)


@dataclass
class Crossing:
    """A traversal of the backlash gap from one flank to the other (times in s, speed in rad/s at the wheel)."""

    t_leave: float          # s, departure from the coupled side
    t_contact: float        # s, contact on the other side
    direction: int          # +1 Down -> Up, -1 Up -> Down
    impact_speed: float     # rad/s, omega_diff - omega_w at contact (signed)
    time_in_gap: float      # s
    reversal: int = -1      # index of the window (-1: before the first reversal)
    against: bool = False   # True: against the window's torque direction


@dataclass
class Rebound:
    """A departure from a flank that comes back to the same flank (``side`` 0 Down, 2 Up)."""

    t_leave: float
    t_contact: float
    side: int               # 0 Down, 2 Up
    impact_speed: float
    time_in_gap: float


@dataclass
class Closure:
    """A contact made from a start in the gap (e.g. a launch from rest), with no departure."""

    t_contact: float
    side: int
    impact_speed: float


@dataclass
class Reversal:
    """A reversal of the quasi-static semi-axle torque and the crossings of its window."""

    time: float             # s, the quasi-static torque leaves the band on the new side
    direction: int          # +1 towards drive (Up), -1 towards coast (Down)
    crossings: int = 0      # crossings in its direction within its window
    back_crossings: int = 0  # crossings against it within its window
    ok: bool = True         # crossings <= 1 and back_crossings == 0


@dataclass
class BacklashReport:
    """The backlash episodes of a run, its torque reversals and the once-per-reversal property."""

    crossings: list[Crossing] = field(default_factory=list)
    rebounds: list[Rebound] = field(default_factory=list)
    closures: list[Closure] = field(default_factory=list)
    reversals: list[Reversal] = field(default_factory=list)
    initial_direction: int = 0          # sign of T_qs at the start (0: inside the band)
    initial_back_crossings: int = 0     # crossings against it before the first reversal
    initial_crossings: int = 0          # crossings with it before the first reversal

    @property
    def holds(self) -> bool:
        """Crossed at most once per torque reversal and never crossed back."""
        return self.initial_back_crossings == 0 and self.initial_crossings <= 1 and all(r.ok for r in self.reversals)

    def figures(self) -> dict[str, float]:
        """The per-case backlash columns (:data:`BACKLASH_KEYS`)."""
        contacts = [c.impact_speed for c in self.crossings] + [r.impact_speed for r in self.rebounds] \
            + [c.impact_speed for c in self.closures]
        per_rev = [r.crossings + r.back_crossings for r in self.reversals] + \
            [self.initial_crossings + self.initial_back_crossings]
        back = self.initial_back_crossings + sum(r.back_crossings for r in self.reversals)
        return {
            "bl_contacts": float(len(contacts)),
            "bl_crossings": float(len(self.crossings)),
            "bl_rebounds": float(len(self.rebounds)),
            "bl_reversals": float(len(self.reversals)),
            "bl_max_crossings_per_reversal": float(max(per_rev)),
            "bl_back_crossings": float(back),
            "bl_once_per_reversal": 1.0 if self.holds else 0.0,
            "bl_max_impact_speed": float(max((abs(v) for v in contacts), default=0.0)),
            "bl_max_crossing_impact_speed": float(max((abs(c.impact_speed) for c in self.crossings), default=0.0)),
            "bl_max_time_in_gap": float(max((c.time_in_gap for c in self.crossings), default=0.0)),
            "bl_first_crossing_time": float(self.crossings[0].t_leave) if self.crossings else math.nan,
        }

    def as_dict(self) -> dict:
        """The report as plain JSON-able data (``holds``, the counts, every episode and reversal)."""
        return {
            "holds": self.holds,
            "initial_direction": self.initial_direction,
            "initial_crossings": self.initial_crossings,
            "initial_back_crossings": self.initial_back_crossings,
            "crossings": [asdict(c) for c in self.crossings],
            "rebounds": [asdict(r) for r in self.rebounds],
            "closures": [asdict(c) for c in self.closures],
            "reversals": [asdict(r) for r in self.reversals],
        }


# --------------------------------------------------------------------------
# event log -> crossings
# --------------------------------------------------------------------------


def backlash_episodes(events, initial_side: int):
    """Crossings, rebounds and closures from an event log.

    Parameters
    ----------
    events : array_like, shape (n, 5)
        Rows ``(t, fsm, from, to, value)`` (``SimulationResult.events``: time in s, the impact speed in
        rad/s as the value of an entry into a coupled state); only the backlash FSM's rows are used.
    initial_side : int
        The backlash state at t = 0 (0 Coupled-Down, 1 Free, 2 Coupled-Up).

    Returns
    -------
    (list of Crossing, list of Rebound, list of Closure)
    """
    ev = np.asarray(events, dtype=float).reshape(-1, 5)
    ev = ev[ev[:, 1] == L.M_BACKLASH]
    crossings: list[Crossing] = []
    rebounds: list[Rebound] = []
    closures: list[Closure] = []
    side = int(initial_side)
    left_from = side if side != FREE else None  # the side last left
    t_left = math.nan
    for t, _f, a, b, v in ev:
        a, b = int(a), int(b)
        if a != FREE and b == FREE:            # departure
            left_from, t_left = a, float(t)
        elif a == FREE and b != FREE:          # contact
            if left_from is None:
                closures.append(Closure(float(t), b, float(v)))
            elif left_from == b:
                rebounds.append(Rebound(t_left, float(t), b, float(v), float(t) - t_left))
            else:
                crossings.append(Crossing(t_left, float(t), 1 if b == UP else -1, float(v), float(t) - t_left))
            left_from = None
        elif a != FREE and b != FREE and a != b:  # straight through a zero gap
            crossings.append(Crossing(float(t), float(t), 1 if b == UP else -1, float(v), 0.0))
            left_from = None
        side = b
    return crossings, rebounds, closures


# --------------------------------------------------------------------------
# quasi-static torque and reversals
# --------------------------------------------------------------------------


def _sat(v, eps):
    return np.clip(v / eps, -1.0, 1.0)


def quasi_static_torque(P, x, modes, u, t_demand, t_fric, t_clutch):
    """T_qs at every output sample; see the module docstring.

    Parameters
    ----------
    P : ndarray
        The flat parameter vector of the simulated vehicle (``build_params``).
    x, modes, u : ndarray
        The recorded state, modes and applied inputs (one row per output sample).
    t_demand : ndarray
        The driver's T_e demand at the same samples (N m).
    t_fric, t_clutch : ndarray
        The recorded engine friction and clutch torques (N m).

    Returns
    -------
    ndarray
        T_qs in N m at the semi-axle.
    """
    # a run in one gear with the clutch closed throughout (most of them) has one ratio and one inertia:
    # they are taken as scalars, which gives every sample the same value as the per-sample arrays
    gear = modes[:, L.M_GEAR]
    if (gear == gear[0]).all():
        r = 0.0 if gear[0] == 0 else P[int(P[L.RATIO_OFF]) + int(gear[0]) + 1]
    else:
        gear = gear.astype(np.int64)
        r = P[int(P[L.RATIO_OFF]) + gear + 1]
        r = np.where(gear == 0, 0.0, r)
    cl = modes[:, L.M_CLUTCH]
    closed = cl == L.CLUTCH_CLOSE
    if closed.all():
        drive = r * (t_demand - t_fric)
        j_up = P[L.J_E] + P[L.J_CLUTCH] + P[L.J_P]
    else:
        drive = np.where(closed, r * (t_demand - t_fric), np.where(cl == L.CLUTCH_SLIP, r * t_clutch, 0.0))
        j_up = np.where(closed, P[L.J_E] + P[L.J_CLUTCH], P[L.J_CLUTCH]) + P[L.J_P]
    wv = np.ascontiguousarray(x[:, L.OMEGA_V])    # read more than once: one strided pass each
    ww = np.ascontiguousarray(x[:, L.OMEGA_W])
    q = u[:, L.U_SLOPE] * 0.01
    if (q == q[0]).all():
        q = q[0]                      # one slope all run: its term is the same number at every sample
    load = (P[L.T_ROLL] * _sat(wv, P[L.V_EPS]) + P[L.G_ACC] * P[L.M_V] * P[L.R_EFF] * q / np.sqrt(1.0 + q * q)
            + P[L.AIR_COEF] * wv * np.abs(wv) + u[:, L.U_TBRAKE] * _sat(ww, P[L.V_EPS]) + P[L.B_W] * ww)
    j_es = j_up * r * r + P[L.J_HAT]
    j_ws = P[L.J_W] + P[L.J_V]
    return (j_ws * drive + j_es * load) / (j_es + j_ws)


def torque_reversals(t, torque, band: float = REVERSAL_BAND):
    """The reversals of the sign of ``torque`` with hysteresis ``band``.

    The direction is +1 above ``band``, -1 below ``-band``; it changes only when
    the torque passes the band on the other side.  A run that starts inside
    the band has initial direction 0, and its first exit is a reversal.

    Parameters
    ----------
    t : ndarray
        Sample times (s).
    torque : ndarray
        The torque at those times (N m).
    band : float
        The hysteresis half-width (N m).

    Returns
    -------
    (int, list of (float, int))
        The initial direction and every reversal as (time in s, new direction).
    """
    t = np.asarray(t, float)
    T = np.asarray(torque, float)
    dec = (T > band).astype(np.int8) - (T < -band).astype(np.int8)
    idx = np.flatnonzero(dec)
    if idx.size == 0:
        return 0, []
    s = dec[idx]
    init = int(dec[0])
    change = np.flatnonzero(np.diff(s) != 0) + 1
    starts = list(change)
    out = []
    if init == 0:
        out.append((float(t[idx[0]]), int(s[0])))
    for k in starts:
        out.append((float(t[idx[k]]), int(s[k])))
    return init, out


def analyse(crossings, rebounds, closures, initial_direction: int, reversals) -> BacklashReport:
    """Assign crossings to reversal windows and check the property.

    Parameters
    ----------
    crossings, rebounds, closures : sequence
        The episodes of :func:`backlash_episodes`.
    initial_direction : int
        The torque's direction at the start (+1, -1, 0 inside the band).
    reversals : sequence of (float, int)
        The reversals of :func:`torque_reversals` (time in s, direction).

    Returns
    -------
    BacklashReport
        Each crossing with its window (``reversal``) and whether it went against the torque.
    """
    revs = [Reversal(time=float(tr), direction=int(d)) for tr, d in reversals]
    rep = BacklashReport(crossings=list(crossings), rebounds=list(rebounds), closures=list(closures),
                         reversals=revs, initial_direction=int(initial_direction))
    times = np.array([r.time for r in revs])
    for c in rep.crossings:
        k = int(np.searchsorted(times, c.t_leave, side="right")) - 1 if times.size else -1
        c.reversal = k
        if k < 0:
            want = rep.initial_direction
            if want != 0 and c.direction != want:
                c.against = True
                rep.initial_back_crossings += 1
            else:
                rep.initial_crossings += 1
        else:
            r = revs[k]
            if c.direction == r.direction:
                r.crossings += 1
            else:
                c.against = True
                r.back_crossings += 1
    for r in revs:
        r.ok = r.crossings <= 1 and r.back_crossings == 0
    return rep


def demand_at_outputs(scenario, t_out, inputs: dict | None = None) -> np.ndarray:
    """The driver's T_e demand at the output times.

    Parameters
    ----------
    scenario : Scenario
        The scenario (its T_e, held over each input sample of ``scenario.dt``).
    t_out : array_like
        Output times (s).
    inputs : dict, optional
        ``scenario.sample_inputs()`` when the caller has it.

    Returns
    -------
    ndarray
        The demand in N m.
    """
    s = (scenario.sample_inputs() if inputs is None else inputs)["T_e"]
    k = np.floor(np.asarray(t_out) / scenario.dt + 1e-9).astype(np.int64)
    return s[np.clip(k, 0, s.size - 1)]


def backlash_report(res, P, scenario, band: float = REVERSAL_BAND, inputs: dict | None = None) -> BacklashReport:
    """The :class:`BacklashReport` of a :class:`~drivesynth.sim.result.SimulationResult`.

    Parameters
    ----------
    res : SimulationResult
        A run of H_M.
    P : ndarray
        The parameter vector of the simulated vehicle (``build_params``).
    scenario : Scenario
        The scenario that gives the driver's demand.
    band : float
        The hysteresis of the torque reversals (N m at the semi-axle).
    inputs : dict, optional
        ``scenario.sample_inputs()`` when the caller has it.

    Returns
    -------
    BacklashReport
    """
    crossings, rebounds, closures = backlash_episodes(res.events, int(res.modes[0, L.M_BACKLASH]))
    t_dem = demand_at_outputs(scenario, res.t, inputs)
    tq = quasi_static_torque(P, res.x, res.modes, res.u, t_dem, res["T_fric"], res["T_clutch"])
    init, revs = torque_reversals(res.t, tq, band)
    return analyse(crossings, rebounds, closures, init, revs)


__all__ = [
    "BACKLASH_KEYS",
    "REVERSAL_BAND",
    "BacklashReport",
    "Closure",
    "Crossing",
    "Rebound",
    "Reversal",
    "analyse",
    "backlash_episodes",
    "backlash_report",
    "demand_at_outputs",
    "quasi_static_torque",
    "torque_reversals",
]
