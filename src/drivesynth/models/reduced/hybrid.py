"""H_m as a hybrid automaton (Sec. 4): flow, guard, transitions, resets.

Continuous state ``x`` (layout.py): α_t, ω_e, ω_clutch, ω_v and the energy
accumulators.  Discrete state in H_M's ``mode`` layout: the clutch FSM
(Fig. 8: Open / Slip / Close) and the sequential gearbox with neutral
(Fig. 13); the other FSM fields hold ``ABSENT``.

Flow (r = τ_i τ_diff of the engaged gear; F(ω_e) = b_e ω_e + T_offset):

    crankshaft (eq. 29)   J_e ω̇_e = T_e − F(ω_e) − T_clutch
    clutch plate (eq. 34) J_clutch_eq ω̇_c = T_clutch − T_load − B_p ω_c
    gearbox (eq. 35)      α̇_t = ω_c / r − ω_v,  T_sma = k_i α_t + b_i α̇_t,  T_load = T_sma / r
    neutral (eq. 36)      T_sma = T_load = 0 and α_t is held at 0 (not a state)
    body (eq. 39)         J_v_eq ω̇_v = T_sma − b_v_eq ω_v − T_slope − T_air − T_roll − T_brake
    Close                 ω_e ≡ ω_c, (J_e + J_clutch_eq) ω̇ = T_e − F − B_p ω − T_load
    Slip (eq. 33)         T_clutch = μ̆_d n_s (2π/3)(R_ext³ − R_int³) P_clutch · s, s the slip direction
    Close (eq. 31)        T_clutch = ((T_e − F) J_clutch_eq + (T_load + B_p ω_c) J_e) / (J_e + J_clutch_eq)

T_slope, T_air, T_roll and the brake are H_M's (eqs. 23, 26, 27 and
docs/model.md items 8-9); the rolling resistance, absent from eq. 39, is kept
as a load torque like T_slope (without it H_m's steady state could not match
H_M's).  The brake and rolling torques act on the lumped wheel + vehicle
inertia with sat(ω_v/ε).  Below |ω_e| = 1 rad/s the offset of the friction
line is regularised as T_offset sat(ω_e / 1 rad/s), so that a stalled engine
is not driven backwards by the line's offset (the linear model is unaffected).

Guards and resets follow H_M (hybrid.py there): Close → Slip when
|T_clutch(eq. 31)| > T^max (1 + band); in Slip, at ω_e − ω_c = 0 the clutch
locks if |T_clutch(eq. 31)| ≤ T^max (1 + band), merging the two inertias with
conserved momentum (the lost energy booked in W_reset), else the slip restarts
in the direction of that torque.  P_clutch = 0 → Open at the sample; P_clutch >
0 in Open → Slip (or Close if the speeds are equal and the torque fits).
Gear lever: one FSM state per sample toward the request (as H_M).  Leaving
a gear releases ½ k_i α_t² (W_reset); engaging one applies an ideal
synchroniser: a momentum-conserving impulsive reset of ω_c (with ω_e if the
clutch is Close) and ω_v onto ω_c = r ω_v, the kinetic energy removed booked
in W_reset (H_M's synchroniser acts on its primary axle, which H_m merges with
the clutch plate, eq. 32).
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.models.automaton import HybridAutomaton, measure_speeds
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.clutch import clutch_at_sample, locked_torque_needed, unfreeze_at_sample
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.params import build_params
from drivesynth.models.reduced import layout as RL

__all__ = ["REDUCED", "HmParams", "ReducedEvents", "apply_clutch", "cascade", "friction", "guard",
           "kinetic_energy", "next_gear", "rhs", "road_load", "sample_update", "shift_gear", "slip_torque",
           "torques"]

INF = 1e300
CASCADE_TOL = 1e-10
MAX_CASCADE = 12
SLIP_EPS = 1e-3      # rad/s: sign() regularisation of a clutch frozen by chatter (as H_M)
OMEGA_E_EPS = 1.0    # rad/s: regularisation of the friction offset through ω_e = 0


def _sat(v, eps):
    if v > eps:
        return 1.0
    if v < -eps:
        return -1.0
    return v / eps


def _sign_nz(v):
    return 1.0 if v >= 0.0 else -1.0


def next_gear(cur: int, req: int) -> int:
    """One FSM step of the gearbox toward the lever request (Fig. 13), as H_M's gearbox."""
    if req == 0 or cur == 0:
        return req
    if (req > 0) != (cur > 0):
        return 0
    return cur + 1 if req > cur else cur - 1


class HmParams:
    """Flat parameters of H_m for the flow (plain floats, per-gear lists indexed by gear + 1)."""

    def __init__(self, rm, veh=None):
        self.rm = rm
        self.table = None
        if getattr(rm, "friction_model", "line") == "table":
            # diagnostic variant: H_M's T_fric table at the input's t_engine instead of the line
            self.table = build_params(veh)
            self.t_fric = t_fric
        self.J_e = rm.J_e
        self.J_c = rm.J_clutch_eq
        self.J_v = rm.J_v_eq
        self.b_e = rm.b_e
        self.T_off = rm.T_offset
        self.B_p = rm.B_p
        self.b_v = rm.b_v_eq
        self.cap_d = rm.mu_d * rm.clutch_cap
        self.cap_s = rm.mu_s * rm.clutch_cap
        self.band = rm.stick_band
        self.slope_coef = rm.g * rm.M_v * rm.R_eff
        self.air = rm.air_coef
        self.roll = rm.T_roll
        self.v_eps = rm.v_eps
        slots = max(rm.gears) + 2      # gear slots -1, 0, 1..N (index gear + 1); neutral stays 0
        self.r = [0.0] * slots
        self.k = [0.0] * slots
        self.b = [0.0] * slots
        for g, gm in rm.gears.items():
            self.r[g + 1] = gm.ratio
            self.k[g + 1] = gm.k
            self.b[g + 1] = gm.b


def friction(P: HmParams, we: float, t_engine: float) -> float:
    """H_m's engine friction b_e ω_e + T_offset (eq. 29), offset regularised through 0.

    (With ``ReducedModel.friction_model == "table"``, a diagnostic variant, H_M's
    table T_fric(ω_e, t_engine) instead.)
    """
    if P.table is not None:
        return float(P.t_fric(P.table, we, t_engine))
    return P.b_e * we + P.T_off * _sat(we, OMEGA_E_EPS)


def road_load(P: HmParams, u, wv: float):
    """(T_slope, T_air + T_roll + T_brake) on the vehicle [N m] (eqs. 23, 26, 27; brake, roll with sat)."""
    tsl = P.slope_coef * math.sin(math.atan(u[L.U_SLOPE] * 0.01))
    s = _sat(wv, P.v_eps)
    return tsl, P.air * wv * abs(wv) + P.roll * s + u[L.U_TBRAKE] * s


def torques(x, u, mode, P: HmParams):
    """(F, T_sma, T_load, α̇_t) at state x."""
    gear = int(mode[L.M_GEAR])
    f = friction(P, x[RL.OMEGA_E], u[L.U_TENG])
    if gear != 0:
        r = P.r[gear + 1]
        dat = x[RL.OMEGA_C] / r - x[RL.OMEGA_V]
        tsma = P.k[gear + 1] * x[RL.ALPHA_T] + P.b[gear + 1] * dat
        return f, tsma, tsma / r, dat
    return f, 0.0, 0.0, 0.0


def clutch_torque_locked(x, u, mode, P: HmParams) -> float:
    """T_clutch a locked clutch must carry (eq. 31, with the plate's B_p ω_c)."""
    f, _, tload, _ = torques(x, u, mode, P)
    return ((u[L.U_TE] - f) * P.J_c + (tload + P.B_p * x[RL.OMEGA_C]) * P.J_e) / (P.J_e + P.J_c)


def slip_torque(P: HmParams, u, mem, slip):
    s = mem[L.MEM_SLIP_SIGN]
    if s == 0.0:
        s = _sat(slip, SLIP_EPS)
    return P.cap_d * u[L.U_PCLUTCH] * s


def rhs(x, u, mode, mem, P: HmParams) -> np.ndarray:
    """dx/dt of H_m (all NX components)."""
    we, wc, wv = x[RL.OMEGA_E], x[RL.OMEGA_C], x[RL.OMEGA_V]
    te = u[L.U_TE]
    f, tsma, tload, dat = torques(x, u, mode, P)
    tsl, tres = road_load(P, u, wv)
    cl = mode[L.M_CLUTCH]
    dx = np.empty(RL.NX)
    pslip = 0.0
    if cl == L.CLUTCH_CLOSE:
        acc = (te - f - P.B_p * wc - tload) / (P.J_e + P.J_c)
        dx[RL.OMEGA_E] = acc
        dx[RL.OMEGA_C] = acc
    elif cl == L.CLUTCH_SLIP:
        tc = slip_torque(P, u, mem, we - wc)
        dx[RL.OMEGA_E] = (te - f - tc) / P.J_e
        dx[RL.OMEGA_C] = (tc - tload - P.B_p * wc) / P.J_c
        pslip = tc * (we - wc)
    else:
        dx[RL.OMEGA_E] = (te - f) / P.J_e
        dx[RL.OMEGA_C] = (-tload - P.B_p * wc) / P.J_c
    dx[RL.ALPHA_T] = dat
    dx[RL.OMEGA_V] = (tsma - P.b_v * wv - tsl - tres) / P.J_v
    g = int(mode[L.M_GEAR])
    b = P.b[g + 1] if g != 0 else 0.0
    dx[RL.W_IN] = te * we
    dx[RL.W_DISS] = f * we + pslip + P.B_p * wc * wc + b * dat * dat + P.b_v * wv * wv + tres * wv
    dx[RL.W_SLOPE] = tsl * wv
    return dx


def guard(x, u, mode, mem, P: HmParams) -> float:
    cl = mode[L.M_CLUTCH]
    if cl == L.CLUTCH_SLIP:
        if mem[L.MEM_SLIP_SIGN] == 0.0:
            return INF  # frozen by chatter
        return mem[L.MEM_SLIP_SIGN] * (x[RL.OMEGA_E] - x[RL.OMEGA_C])
    if cl == L.CLUTCH_CLOSE:
        return P.cap_s * u[L.U_PCLUTCH] * (1.0 + P.band) - abs(clutch_torque_locked(x, u, mode, P))
    return INF


def log_event(ev, cnt, t, fsm, frm, to, val):
    n = cnt[0]
    if n < ev.shape[0]:
        ev[n] = (t, fsm, frm, to, val)
        cnt[0] = n + 1
    else:
        cnt[1] = 1


def merge_clutch(x, mem, P: HmParams) -> float:
    we, wc = x[RL.OMEGA_E], x[RL.OMEGA_C]
    w = (P.J_e * we + P.J_c * wc) / (P.J_e + P.J_c)
    mem[L.MEM_W_RESET] += 0.5 * (P.J_e * we * we + P.J_c * wc * wc) - 0.5 * (P.J_e + P.J_c) * w * w
    x[RL.OMEGA_E] = w
    x[RL.OMEGA_C] = w
    return we - wc


def _fits(x, u, mode, P):
    return abs(clutch_torque_locked(x, u, mode, P)) <= P.cap_s * u[L.U_PCLUTCH] * (1.0 + P.band)


def apply_clutch(t, x, u, mode, mem, P, ev, cnt):
    frm = int(mode[L.M_CLUTCH])
    t4 = clutch_torque_locked(x, u, mode, P)
    if frm == L.CLUTCH_CLOSE:
        mode[L.M_CLUTCH] = L.CLUTCH_SLIP
        mem[L.MEM_SLIP_SIGN] = _sign_nz(t4)
        log_event(ev, cnt, t, L.M_CLUTCH, frm, L.CLUTCH_SLIP, 0.0)
    elif _fits(x, u, mode, P):
        dw = merge_clutch(x, mem, P)
        mode[L.M_CLUTCH] = L.CLUTCH_CLOSE
        log_event(ev, cnt, t, L.M_CLUTCH, frm, L.CLUTCH_CLOSE, dw)
    else:
        mem[L.MEM_SLIP_SIGN] = _sign_nz(t4)
        log_event(ev, cnt, t, L.M_CLUTCH, frm, frm, 0.0)


def cascade(t, x, u, mode, mem, P, ev, cnt):
    for _ in range(MAX_CASCADE):
        if guard(x, u, mode, mem, P) >= -CASCADE_TOL:
            return
        apply_clutch(t, x, u, mode, mem, P, ev, cnt)


def kinetic_energy(x, P: HmParams) -> float:
    return 0.5 * (P.J_e * x[RL.OMEGA_E] ** 2 + P.J_c * x[RL.OMEGA_C] ** 2 + P.J_v * x[RL.OMEGA_V] ** 2)


def shift_gear(t, x, mode, mem, P: HmParams, new, ev, cnt):
    old = int(mode[L.M_GEAR])
    if old != 0:
        mem[L.MEM_W_RESET] += 0.5 * P.k[old + 1] * x[RL.ALPHA_T] ** 2
        x[RL.ALPHA_T] = 0.0
    if new != 0:
        r = P.r[new + 1]
        ke0 = kinetic_energy(x, P)
        closed = mode[L.M_CLUTCH] == L.CLUTCH_CLOSE
        j_in = P.J_e + P.J_c if closed else P.J_c
        mis = x[RL.OMEGA_C] - r * x[RL.OMEGA_V]
        imp = mis / (1.0 / j_in + r * r / P.J_v)
        x[RL.OMEGA_C] -= imp / j_in
        if closed:
            x[RL.OMEGA_E] = x[RL.OMEGA_C]
        x[RL.OMEGA_V] += r * imp / P.J_v
        mem[L.MEM_W_RESET] += ke0 - kinetic_energy(x, P)
    mode[L.M_GEAR] = new
    log_event(ev, cnt, t, L.M_GEAR, old, new, 0.0)


def sample_update(t, x, u, mode, mem, P: HmParams, ev, cnt):
    """Input-driven transitions at a sample instant: gear lever, clutch pressure (as H_M).

    The clutch decisions are H_M's own compiled functions, called from here
    (:func:`~drivesynth.models.detailed.clutch.unfreeze_at_sample`,
    :func:`~drivesynth.models.detailed.clutch.clutch_at_sample`), so both models move the clutch
    FSM by one rule.  What differs from ``drivesynth.models.detailed.hybrid.sample_update``, and
    why this body is H_m's own: the state layout (ω_clutch at ``RL.OMEGA_C``), the locked-clutch
    torque (eq. 31, with T_load and the plate's B_p ω_c), the stick threshold from H_m's
    ``cap_s`` and ``band``, the lock-up merge over J_e and J_clutch_eq (:func:`merge_clutch`),
    the cascade over H_m's single clutch guard, the synchroniser reset of :func:`shift_gear` on
    the merged plate, and the non-finite state check at the end (H_M makes it in
    ``repair_segments``).

    Parameters
    ----------
    t : float
        The sample instant [s] (logged with the events).
    x, mode, mem : ndarray
        H_m's state (layout.py) [rad, rad/s, J], the FSM states and memory, changed in place.
    u : ndarray, shape (NU,)
        The inputs of the sample (gear lever, P_clutch [Pa], T_e [N m], ...).
    P : HmParams
        H_m's parameters.
    ev, cnt : ndarray
        Event log and counters.
    """
    req = int(u[L.U_GEAR])
    cur = int(mode[L.M_GEAR])
    if req != cur:
        shift_gear(t, x, mode, mem, P, next_gear(cur, req), ev, cnt)
    cl = int(mode[L.M_CLUTCH])
    dw = x[RL.OMEGA_E] - x[RL.OMEGA_C]
    t4 = t_stick = 0.0      # read by the decisions only when locked_torque_needed
    if locked_torque_needed(cl, mem[L.MEM_SLIP_SIGN], u[L.U_PCLUTCH], dw):
        t4 = clutch_torque_locked(x, u, mode, P)
        t_stick = P.cap_s * u[L.U_PCLUTCH] * (1.0 + P.band)
    if cl == L.CLUTCH_SLIP and mem[L.MEM_SLIP_SIGN] == 0.0:
        # release a clutch frozen by chatter in the previous sample
        sign, lock = unfreeze_at_sample(dw, t4, t_stick)
        mem[L.MEM_SLIP_SIGN] = sign
        if lock:
            merge_clutch(x, mem, P)
            mode[L.M_CLUTCH] = L.CLUTCH_CLOSE
            log_event(ev, cnt, t, L.M_CLUTCH, cl, L.CLUTCH_CLOSE, dw)
            cl = L.CLUTCH_CLOSE
    to, sign = clutch_at_sample(cl, u[L.U_PCLUTCH], dw, t4, t_stick)
    if to != cl:
        mode[L.M_CLUTCH] = to
        if to == L.CLUTCH_SLIP:
            mem[L.MEM_SLIP_SIGN] = sign
        log_event(ev, cnt, t, L.M_CLUTCH, cl, to, 0.0)
    cascade(t, x, u, mode, mem, P, ev, cnt)
    if not math.isfinite(x[0]):
        cnt[2] = 2


class ReducedEvents(HybridAutomaton):
    """H_m as seen by the generic solve_ivp event driver (:func:`drivesynth.sim.reference.run_events`)."""

    guard_fsm = (L.M_CLUTCH,)

    def rhs(self, x, u, mode, mem, P):
        return rhs(x, u, mode, mem, P)

    def guards(self, x, u, mode, mem, P):
        return np.array([guard(x, u, mode, mem, P)])

    def apply(self, slot, t, x, u, mode, mem, P, ev, cnt):
        apply_clutch(t, x, u, mode, mem, P, ev, cnt)
        cascade(t, x, u, mode, mem, P, ev, cnt)

    def freeze(self, fsm, mode, mem, cnt):
        if fsm == L.M_CLUTCH and mode[L.M_CLUTCH] == L.CLUTCH_SLIP:
            mem[L.MEM_SLIP_SIGN] = 0.0
        cnt[4] += 1

    def sample_update(self, t, x, u, mode, mem, P, ev, cnt):
        sample_update(t, x, u, mode, mem, P, ev, cnt)

    def measure(self, x, noise, quant):
        return measure_speeds(x, RL.OMEGA_E, RL.OMEGA_V, noise, quant)


REDUCED = ReducedEvents()
