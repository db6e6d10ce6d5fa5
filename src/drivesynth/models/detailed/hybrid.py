"""Guards, transitions and resets of H_M (the discrete part of Sec. 2).

Convention: every guard g is >= 0 while the current mode is valid; the
transition fires when g becomes negative.  The integrator locates the root
and calls :func:`apply_guard` at the point just past it, so the guard that
leads back is >= 0 in the new mode (no ping-pong).

Memoryless FSMs (clutch-spring segment, suspension regime, backlash side)
are segment indices of a piecewise-linear characteristic; they are carried
as modes so that a step never straddles a kink, and they are checked against
x at every sample (:func:`repair_segments`).  FSMs with memory (clutch, tire
branch, gearbox) change only here.
"""

import math

from drivesynth.base.jit import njit_inline
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.clutch import (
    clutch_at_sample,
    locked_torque_needed,
    sign_nz,
    t_clutch_max,
    unfreeze_at_sample,
)
from drivesynth.models.detailed.clutch_springs import breakpoint
from drivesynth.models.detailed.gearbox import ratio
from drivesynth.models.detailed.rhs import clutch_torque_locked, kinetic_energy
from drivesynth.models.detailed.tire import tire_elastic

__all__ = ["CASCADE_TOL", "INF", "MAX_CASCADE", "apply_guard", "cascade", "freeze", "guard_rate", "guard_values",
           "log_event", "merge_clutch", "next_gear", "repair_segments", "sample_update", "seg_lo_hi", "seg_of",
           "shift_gear"]

INF = 1e300
CASCADE_TOL = 1e-10
MAX_CASCADE = 12

# event kinds written to the event log (column 4 carries a value):
#   backlash: relative speed omega_diff - omega_w at the crossing [rad/s]
#   clutch lock-up: slip speed removed by the merge [rad/s]


@njit_inline
def seg_lo_hi(P, fsm, seg):
    """(lower, upper) breakpoints of segment ``seg`` of a segment FSM."""
    if fsm == L.M_SPRINGS:
        lo = -INF if seg == 0 else breakpoint(P, seg - 1)
        hi = INF if seg == 7 else breakpoint(P, seg)
        return lo, hi
    if fsm == L.M_SUSP:
        a = P[L.ALPHA_1]
    else:
        a = P[L.ALPHA_BL]
    if seg == 0:
        return -INF, -a
    if seg == 1:
        return -a, a
    return a, INF


@njit_inline
def seg_of(P, fsm, value):
    """Segment index that contains ``value`` (for initialisation and repair)."""
    if fsm == L.M_SPRINGS:
        s = 0
        while s < 7 and value > breakpoint(P, s):
            s += 1
        return s
    if fsm == L.M_SUSP:
        a = P[L.ALPHA_1]
    else:
        a = P[L.ALPHA_BL]
    if value < -a:
        return 0
    if value > a:
        return 2
    return 1


@njit_inline
def guard_values(x, u, mode, mem, P, g):
    """Fill g[0:NG] with the guards of the current mode (INF = inactive)."""
    lo, hi = seg_lo_hi(P, L.M_SPRINGS, mode[L.M_SPRINGS])
    a = x[L.ALPHA_SPRINGS]
    g[L.G_SPR_LO] = a - lo if lo > -INF else INF
    g[L.G_SPR_HI] = hi - a if hi < INF else INF
    lo, hi = seg_lo_hi(P, L.M_SUSP, mode[L.M_SUSP])
    a = x[L.ALPHA_B]
    g[L.G_SUSP_LO] = a - lo if lo > -INF else INF
    g[L.G_SUSP_HI] = hi - a if hi < INF else INF
    lo, hi = seg_lo_hi(P, L.M_BACKLASH, mode[L.M_BACKLASH])
    a = x[L.ALPHA_DW]
    g[L.G_BL_LO] = a - lo if lo > -INF else INF
    g[L.G_BL_HI] = hi - a if hi < INF else INF

    br = mode[L.M_TIRE]
    at = x[L.ALPHA_TIRE]
    a0 = mem[L.MEM_TIRE_A0]
    al = P[L.ALPHA_L]
    dw = x[L.OMEGA_W] - x[L.OMEGA_V]
    if br == L.TIRE_START:
        g[L.G_TIRE_A] = at + 0.5 * al
        g[L.G_TIRE_B] = 0.5 * al - at
    elif br == L.TIRE_ONE:
        g[L.G_TIRE_A] = dw
        g[L.G_TIRE_B] = INF
    elif br == L.TIRE_TWO:
        g[L.G_TIRE_A] = at - (a0 - al)
        g[L.G_TIRE_B] = a0 - at
    elif br == L.TIRE_THREE:
        g[L.G_TIRE_A] = -dw
        g[L.G_TIRE_B] = INF
    else:
        g[L.G_TIRE_A] = at - a0
        g[L.G_TIRE_B] = (a0 + al) - at

    cl = mode[L.M_CLUTCH]
    if cl == L.CLUTCH_SLIP:
        g[L.G_CLUTCH] = mem[L.MEM_SLIP_SIGN] * (x[L.OMEGA_E] - x[L.OMEGA_CLUTCH])
    elif cl == L.CLUTCH_CLOSE:
        g[L.G_CLUTCH] = t_clutch_max(P, u[L.U_PCLUTCH]) * (1.0 + P[L.STICK_BAND]) \
            - abs(clutch_torque_locked(x, u, mode, P))
    else:
        g[L.G_CLUTCH] = INF


@njit_inline
def guard_rate(slot, mode, mem, dx):
    """dg/dt of a guard that is linear in the state (NaN for the locked-clutch torque guard)."""
    if slot == L.G_SPR_LO:
        return dx[L.ALPHA_SPRINGS]
    if slot == L.G_SPR_HI:
        return -dx[L.ALPHA_SPRINGS]
    if slot == L.G_SUSP_LO:
        return dx[L.ALPHA_B]
    if slot == L.G_SUSP_HI:
        return -dx[L.ALPHA_B]
    if slot == L.G_BL_LO:
        return dx[L.ALPHA_DW]
    if slot == L.G_BL_HI:
        return -dx[L.ALPHA_DW]
    if slot == L.G_CLUTCH:
        if mode[L.M_CLUTCH] == L.CLUTCH_SLIP:
            return mem[L.MEM_SLIP_SIGN] * (dx[L.OMEGA_E] - dx[L.OMEGA_CLUTCH])
        return math.nan
    br = mode[L.M_TIRE]
    if br == L.TIRE_ONE:
        return dx[L.OMEGA_W] - dx[L.OMEGA_V]
    if br == L.TIRE_THREE:
        return -(dx[L.OMEGA_W] - dx[L.OMEGA_V])
    if slot == L.G_TIRE_A:
        return dx[L.ALPHA_TIRE]
    return -dx[L.ALPHA_TIRE]


@njit_inline
def log_event(ev, cnt, t, fsm, frm, to, val):
    """Append (t [s], fsm, from, to, value) to the event log ``ev``; flag an overflow in ``cnt`` when full."""
    n = cnt[0]
    if n < ev.shape[0]:
        ev[n, 0] = t
        ev[n, 1] = fsm
        ev[n, 2] = frm
        ev[n, 3] = to
        ev[n, 4] = val
        cnt[0] = n + 1
    else:
        cnt[1] = 1  # event log overflow


@njit_inline
def merge_clutch(x, mem, P):
    """Lock-up: ω_e = ω_clutch = momentum-weighted mean; the kinetic energy lost is booked [J].

    Returns the slip speed removed, ω_e - ω_clutch before the merge [rad/s].
    """
    je = P[L.J_E]
    jc = P[L.J_CLUTCH]
    we = x[L.OMEGA_E]
    wc = x[L.OMEGA_CLUTCH]
    w = (je * we + jc * wc) / (je + jc)
    mem[L.MEM_W_RESET] += 0.5 * (je * we * we + jc * wc * wc) - 0.5 * (je + jc) * w * w
    x[L.OMEGA_E] = w
    x[L.OMEGA_CLUTCH] = w
    return we - wc


@njit_inline
def apply_guard(slot, t, x, u, mode, mem, P, ev, cnt):
    """Take the transition of guard ``slot`` at (t, x); log it."""
    if slot <= L.G_BL_HI:
        fsm = L.GUARD_FSM[slot]
        frm = mode[fsm]
        to = frm - 1 if (slot % 2) == 0 else frm + 1
        mode[fsm] = to
        val = 0.0
        if fsm == L.M_BACKLASH:
            val = x[L.OMEGA_DIFF] - x[L.OMEGA_W]
        log_event(ev, cnt, t, fsm, frm, to, val)
        return
    if slot == L.G_CLUTCH:
        frm = mode[L.M_CLUTCH]
        t4 = clutch_torque_locked(x, u, mode, P)
        if frm == L.CLUTCH_CLOSE:
            mode[L.M_CLUTCH] = L.CLUTCH_SLIP
            mem[L.MEM_SLIP_SIGN] = sign_nz(t4)
            log_event(ev, cnt, t, L.M_CLUTCH, frm, L.CLUTCH_SLIP, 0.0)
        else:
            if abs(t4) <= t_clutch_max(P, u[L.U_PCLUTCH]) * (1.0 + P[L.STICK_BAND]):
                dw = merge_clutch(x, mem, P)
                mode[L.M_CLUTCH] = L.CLUTCH_CLOSE
                log_event(ev, cnt, t, L.M_CLUTCH, frm, L.CLUTCH_CLOSE, dw)
            else:
                mem[L.MEM_SLIP_SIGN] = sign_nz(t4)
                log_event(ev, cnt, t, L.M_CLUTCH, frm, frm, 0.0)
        return
    # tire (slots G_TIRE_A, G_TIRE_B): continuity sets the new branch origin
    br = mode[L.M_TIRE]
    at = x[L.ALPHA_TIRE]
    tnow = tire_elastic(P, br, at, mem[L.MEM_TIRE_A0], mem[L.MEM_TIRE_T0])
    if br == L.TIRE_START:
        to = L.TIRE_THREE if slot == L.G_TIRE_A else L.TIRE_ONE
    elif br == L.TIRE_ONE:
        to = L.TIRE_TWO
    elif br == L.TIRE_TWO:
        to = L.TIRE_THREE if slot == L.G_TIRE_A else L.TIRE_ONE
    elif br == L.TIRE_THREE:
        to = L.TIRE_FOUR
    else:
        to = L.TIRE_THREE if slot == L.G_TIRE_A else L.TIRE_ONE
    mode[L.M_TIRE] = to
    mem[L.MEM_TIRE_A0] = at
    mem[L.MEM_TIRE_T0] = tnow
    log_event(ev, cnt, t, L.M_TIRE, br, to, 0.0)


@njit_inline
def cascade(t, x, u, mode, mem, P, g, ev, cnt):
    """Apply every transition whose guard is already negative at (t, x)."""
    for _ in range(MAX_CASCADE):
        guard_values(x, u, mode, mem, P, g)
        worst = -1
        gmin = -CASCADE_TOL
        for i in range(L.NG):
            if g[i] < gmin:
                gmin = g[i]
                worst = i
        if worst < 0:
            return
        apply_guard(worst, t, x, u, mode, mem, P, ev, cnt)


@njit_inline
def shift_gear(t, x, mode, mem, P, new_gear, ev, cnt):
    """Gearbox transition (Fig. 13) with the resets described in gearbox.py."""
    old = mode[L.M_GEAR]
    if old != 0:
        ap = x[L.ALPHA_P]
        mem[L.MEM_W_RESET] += 0.5 * P[L.K_P] * ap * ap
        x[L.ALPHA_P] = 0.0
    if new_gear != 0:
        r = ratio(P, new_gear)
        ke0 = kinetic_energy(x, P)
        jp = P[L.J_P]
        jd = P[L.J_HAT]
        jb = P[L.J_B]
        mis = x[L.OMEGA_P] - r * (x[L.OMEGA_DIFF] - x[L.OMEGA_B])
        imp = mis / (1.0 / jp + r * r / jd + r * r / jb)
        x[L.OMEGA_P] -= imp / jp
        x[L.OMEGA_DIFF] += r * imp / jd
        x[L.OMEGA_B] -= r * imp / jb
        mem[L.MEM_W_RESET] += ke0 - kinetic_energy(x, P)
    mode[L.M_GEAR] = new_gear
    log_event(ev, cnt, t, L.M_GEAR, old, new_gear, 0.0)


@njit_inline
def freeze(fsm, mode, mem, cnt):
    """Freeze an FSM that chatters until the next sample (its guards are no longer located).

    A clutch frozen in Slip switches to a regularised sign (see clutch.t_clutch_slip)
    so that friction keeps opposing the actual slip; it is unfrozen by sample_update.
    """
    if fsm == L.M_CLUTCH and mode[L.M_CLUTCH] == L.CLUTCH_SLIP:
        mem[L.MEM_SLIP_SIGN] = 0.0
    cnt[4] += 1


@njit_inline
def next_gear(cur, req):
    """One FSM step of the gearbox toward the lever request (Fig. 13, see gearbox.py)."""
    if req == 0 or cur == 0:
        return req
    if (req > 0) != (cur > 0):
        return 0
    return cur + 1 if req > cur else cur - 1


@njit_inline
def sample_update(t, x, u, mode, mem, P, g, ev, cnt):
    """Input-driven transitions at a sample instant: gear lever, clutch pressure.

    The gear takes one FSM step toward the lever (:func:`shift_gear`); then the clutch: a clutch
    frozen by chatter in the previous sample is released (and locks up, merging the inertias, if
    the speeds agree and it sticks), and the pressure moves the FSM
    (:func:`~drivesynth.models.detailed.clutch.clutch_at_sample`); last, every guard already
    negative fires (:func:`cascade`).

    The clutch decisions are the functions H_m's ``sample_update``
    (``drivesynth.models.reduced.hybrid``) calls too.  What differs, and why each model keeps its
    own body around them: the state layout (ω_clutch at ``L.OMEGA_CLUTCH`` here, ``RL.OMEGA_C``
    there), the locked-clutch torque (eq. 4 with the clutch springs here, eq. 31 with H_m's
    T_load there), the lock-up merge (:func:`merge_clutch` over J_e, J_clutch here, J_e,
    J_clutch_eq there), the cascade (every guard of H_M here, H_m's single clutch guard there),
    the synchroniser reset of :func:`shift_gear` (on the primary axle here, on H_m's merged plate
    there) and the non-finite state check (:func:`repair_segments` here, at the end there).

    Parameters
    ----------
    t : float
        The sample instant [s] (logged with the events).
    x, mode, mem : ndarray
        State [rad/s, rad, J], FSM states and FSM memory, changed in place.
    u : ndarray, shape (NU,)
        The inputs of the sample (gear lever, P_clutch [Pa], T_e [N m], ...).
    P : ndarray
        The kernel's parameter vector.
    g : ndarray, shape (NG,)
        Scratch for the guards.
    ev, cnt : ndarray
        Event log and counters.
    """
    req = int(u[L.U_GEAR])
    cur = mode[L.M_GEAR]
    if req != cur:
        shift_gear(t, x, mode, mem, P, next_gear(cur, req), ev, cnt)
    cl = mode[L.M_CLUTCH]
    dw = x[L.OMEGA_E] - x[L.OMEGA_CLUTCH]
    t4 = t_stick = 0.0      # read by the decisions only when locked_torque_needed
    if locked_torque_needed(cl, mem[L.MEM_SLIP_SIGN], u[L.U_PCLUTCH], dw):
        t4 = clutch_torque_locked(x, u, mode, P)
        t_stick = t_clutch_max(P, u[L.U_PCLUTCH]) * (1.0 + P[L.STICK_BAND])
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
    cascade(t, x, u, mode, mem, P, g, ev, cnt)


@njit_inline
def repair_segments(x, mode, P, cnt):
    """Check the memoryless FSMs against x; fix and count any mismatch (should be 0)."""
    s = seg_of(P, L.M_SPRINGS, x[L.ALPHA_SPRINGS])
    lo, hi = seg_lo_hi(P, L.M_SPRINGS, mode[L.M_SPRINGS])
    a = x[L.ALPHA_SPRINGS]
    if a < lo - 1e-9 or a > hi + 1e-9:
        mode[L.M_SPRINGS] = s
        cnt[3] += 1
    lo, hi = seg_lo_hi(P, L.M_SUSP, mode[L.M_SUSP])
    a = x[L.ALPHA_B]
    if a < lo - 1e-9 or a > hi + 1e-9:
        mode[L.M_SUSP] = seg_of(P, L.M_SUSP, a)
        cnt[3] += 1
    lo, hi = seg_lo_hi(P, L.M_BACKLASH, mode[L.M_BACKLASH])
    a = x[L.ALPHA_DW]
    if a < lo - 1e-9 or a > hi + 1e-9:
        mode[L.M_BACKLASH] = seg_of(P, L.M_BACKLASH, a)
        cnt[3] += 1
    if math.isnan(x[0]):
        cnt[2] = 2
