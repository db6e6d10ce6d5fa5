"""The compiled core: an event-locating Dormand-Prince 5(4) for H_M.

* Dormand-Prince 5(4) with Shampine's free 4th-order dense output (the
  tableau is read from ``scipy.integrate.RK45`` so it cannot be mistyped),
  error per state with ``atol + rtol |x|`` (scipy's norm), restarting exactly
  at every sample instant t_k = k dt (integer sample counter).
* After each accepted step the guards of the current mode are evaluated on
  the dense output at θ = 1/4, 1/2, 3/4 and 1, so a guard crossed twice
  inside one step is still seen; the earliest crossing is located by the
  Illinois method to ``T_TOL``, the step is cut there, the transition taken
  at the point just past the root and the integration restarted.
* At most ``MAX_EV_SAMPLE`` events per sample: beyond that the FSM that keeps
  switching is frozen until the next sample and the chatter is counted and
  logged; at most ``MAX_STEPS_SAMPLE`` steps per sample.  Either way the run
  finishes and reports it (never a hang).
* The whole scenario runs in one compiled call (:func:`run_lti`), with an
  optional linear discrete controller inside the loop; :func:`run_span`
  advances a few samples for controllers that live in Python (MPC).
"""

import numpy as np
import scipy.integrate

from drivesynth.base.jit import njit, njit_inline
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.clutch import t_clutch_max
from drivesynth.models.detailed.hybrid import (
    INF,
    apply_guard,
    cascade,
    freeze,
    guard_rate,
    guard_values,
    repair_segments,
    sample_update,
)
from drivesynth.models.detailed.rhs import rhs

__all__ = ["C_CHATTER", "C_FIRST_CHATTER_FSM", "C_NEV", "C_OUT", "C_OVERFLOW", "C_REJECT", "C_REPAIRS", "C_RHS",
           "C_STATUS", "C_STEPS", "DENSE_REACH", "H_MIN", "MAX_EV_SAMPLE", "MAX_STEPS_SAMPLE", "NCNT", "NWORK",
           "T_TOL", "W_ERR_OLD", "W_FIRST_CHATTER_T", "W_H", "integrate_interval", "run_lti", "run_span"]

_RK = scipy.integrate.RK45
RK_C = np.ascontiguousarray(_RK.C, dtype=np.float64)
RK_A = np.ascontiguousarray(_RK.A, dtype=np.float64)
RK_B = np.ascontiguousarray(_RK.B, dtype=np.float64)
RK_E = np.ascontiguousarray(_RK.E, dtype=np.float64)
RK_P = np.ascontiguousarray(_RK.P, dtype=np.float64)


def _dense_reach(P):
    """max over θ in [0, 1] of |Q_j(θ)| = |Σ_k P[j, k] θ^(k+1)| per stage j (the dense-output weights),
    on a fine grid with 1 % to spare."""
    th = np.linspace(0.0, 1.0, 20001)
    Q = np.stack([th ** (k + 1) for k in range(P.shape[1])], axis=0)      # (4, n)
    return np.ascontiguousarray(np.abs(P @ Q).max(axis=1) * 1.01)


DENSE_REACH = _dense_reach(RK_P)

T_TOL = 1e-10            # event location tolerance in time [s]
MAX_EV_SAMPLE = 200      # events per sample before chatter is declared
MAX_STEPS_SAMPLE = 20000
H_MIN = 1e-12

# cnt[] layout (int64 counters shared with Python)
C_NEV = 0        # events logged
C_OVERFLOW = 1   # 1 if the event log overflowed
C_STATUS = 2     # 0 ok, 1 too many steps in a sample, 2 non-finite state, 3 step size underflow
C_REPAIRS = 3    # mode/state inconsistencies repaired at samples (expected 0)
C_CHATTER = 4    # samples in which chatter was detected
C_STEPS = 5      # accepted steps
C_REJECT = 6     # rejected steps
C_OUT = 7        # next output row
C_RHS = 8        # right-hand side evaluations
C_FIRST_CHATTER_FSM = 9
NCNT = 10

# work[] layout (float64 scratch shared between calls)
W_H = 0          # current step size
W_FIRST_CHATTER_T = 1
W_ERR_OLD = 2    # previous accepted error norm (PI controller)
NWORK = 3
PI_BETA = 0.04
PI_ALPHA = 0.2 - 0.75 * PI_BETA


@njit_inline
def _dense(y0, K, h, theta, out, n):
    """Shampine dense output of DP5 at θ for components 0..n-1."""
    t1 = theta
    t2 = t1 * theta
    t3 = t2 * theta
    t4 = t3 * theta
    for i in range(n):
        s = 0.0
        for j in range(7):
            s += K[j, i] * (RK_P[j, 0] * t1 + RK_P[j, 1] * t2 + RK_P[j, 2] * t3 + RK_P[j, 3] * t4)
        out[i] = y0[i] + h * s


@njit_inline
def _record(t, h, t_end, y0, K, u, mode, mem, out_dt, out_x, out_mode, out_mem, out_u, cnt, ytmp):
    """Record every output instant in (t, t_end] from the dense output of the step (t, h)."""
    j = cnt[C_OUT]
    nout = out_x.shape[0]
    while j < nout and j * out_dt <= t_end + 1e-9 * out_dt:
        if h > 0.0:
            theta = (j * out_dt - t) / h
            if theta > 1.0:
                theta = 1.0
            _dense(y0, K, h, theta, ytmp, L.NX)
        else:
            for i in range(L.NX):
                ytmp[i] = y0[i]
        for i in range(L.NX):
            out_x[j, i] = ytmp[i]
        for i in range(L.NM):
            out_mode[j, i] = mode[i]
        for i in range(L.NMEM):
            out_mem[j, i] = mem[i]
        for i in range(L.NU):
            out_u[j, i] = u[i]
        j += 1
    cnt[C_OUT] = j


@njit_inline
def _locate(y0, K, h, t, u, mode, mem, P, g, g0, gb_all, ytmp, disabled):
    """Find the first guard crossing inside the step (θ in (0, 1]).

    Returns (slot, theta_right) or (-1, 1.0).  ``g0`` holds the guards at θ=0.
    """
    thetas = (0.25, 0.5, 0.75, 1.0)
    th_a = 0.0
    for q in range(4):
        th_b = thetas[q]
        _dense(y0, K, h, th_b, ytmp, L.NS)
        guard_values(ytmp, u, mode, mem, P, g)
        hit = False
        for i in range(L.NG):
            if g[i] < 0.0 and disabled[L.GUARD_FSM[i]] == 0:
                hit = True
        if hit:
            # Illinois on each crossing guard inside [th_a, th_b]; keep the earliest
            best_slot = -1
            best_th = 2.0
            for i in range(L.NG):
                gb_all[i] = g[i]
            for i in range(L.NG):
                if gb_all[i] < 0.0 and disabled[L.GUARD_FSM[i]] == 0:
                    a = th_a
                    b = th_b
                    ga = g0[i]
                    if ga < 0.0:
                        ga = 0.0
                    gb = gb_all[i]
                    side = 0
                    for _ in range(100):
                        if (b - a) * h <= T_TOL:
                            break
                        if ga - gb != 0.0:
                            c = b - gb * (b - a) / (gb - ga)
                        else:
                            c = 0.5 * (a + b)
                        if not (c > a and c < b):
                            c = 0.5 * (a + b)
                        _dense(y0, K, h, c, ytmp, L.NS)
                        guard_values(ytmp, u, mode, mem, P, g)
                        gc = g[i]
                        if gc < 0.0:
                            b = c
                            gb = gc
                            if side == -1:
                                ga *= 0.5
                            side = -1
                        else:
                            a = c
                            ga = gc
                            if side == 1:
                                gb *= 0.5
                            side = 1
                    if b < best_th:
                        best_th = b
                        best_slot = i
            return best_slot, best_th
        # guards at th_b become the new left values
        for i in range(L.NG):
            g0[i] = g[i]
        th_a = th_b
    return -1, 1.0


@njit_inline
def integrate_interval(t0, t1, x, u, mode, mem, P, atol, rtol, work, cnt, ev,
                       out_dt, out_x, out_mode, out_mem, out_u,
                       K, y1, ytmp, g, g0, g1, gend, disabled):
    """Advance (x, mode, mem) from t0 to t1 [s] with the inputs u held; guard crossings located.

    One body on purpose (longer than the style's 80 lines): the loop runs once per attempted step,
    about 12 000 times per 10 s scenario, and every call numba makes into a separately compiled
    helper with array arguments increments and decrements the reference count of each array.
    In the prototypes that bookkeeping took two thirds of the run time (1.7 ms instead of 0.7 ms
    per scenario; docs/architecture.md).  The torque laws and guards it calls are inlined
    (``njit_leaf``) or called once per step; the step itself is not split.

    Map of one pass of the loop (one attempted step from t with size h):

    1. stop at t1 (within 1e-13 relative), or after ``MAX_STEPS_SAMPLE`` steps (status 1);
    2. K[0] = f(x) unless carried over (FSAL) from the previous accepted step; cut h to t1;
    3. the six further Dormand-Prince stages K[1..6] and the 5th-order solution y1;
    4. the error norm on the physical states (scipy's RK45 norm); NaN gives status 2;
    5. rejected (norm > 1): shrink h (factor >= 0.2), status 3 below ``H_MIN``, try again;
    6. accepted: the guards at the step's end; the dense output is searched (:func:`_locate`) only
       if a guard is negative there, or one that is linear in the state turned around inside the
       step and could have reached zero (``DENSE_REACH`` bound), or the locked-clutch torque
       guard is near the capacity;
    7. a crossing: record the outputs up to it, move x to the point just past the root, take
       the transition (:func:`~drivesynth.models.detailed.hybrid.apply_guard`) and any cascade;
       past ``MAX_EV_SAMPLE`` events in the sample the chattering FSM is frozen until the next
       sample; restart from the event time with the same h;
    8. no crossing: record the outputs in (t, t + h], x = y1, the end guards become the next
       step's start guards, and the next h from the PI controller (Gustafsson, beta 0.04),
       never grown right after a rejection.

    Parameters
    ----------
    t0, t1 : float
        The sample interval [s].
    x, mode, mem : ndarray
        The state (advanced in place), the FSM states, the FSM memory.
    u : ndarray, shape (NU,)
        The inputs held over the interval.
    P, atol, rtol
        The parameter vector, the absolute tolerances per state, the relative tolerance.
    work, cnt, ev : ndarray
        Scratch shared across calls (step size, PI memory), the counters and the event log.
    out_dt, out_x, out_mode, out_mem, out_u
        Output period [s] and the recorded trace.
    K, y1, ytmp, g, g0, g1, gend, disabled : ndarray
        Scratch of the run (:func:`_scratch`).
    """
    for i in range(L.NM):
        disabled[i] = 0
    t = t0
    h = work[W_H]
    n_ev0 = cnt[C_NEV]
    steps = 0
    need_k1 = True
    g0_stale = True
    rejected = False
    while t < t1:
        if t1 - t < 1e-13 * (1.0 + abs(t1)):
            break
        steps += 1
        if steps > MAX_STEPS_SAMPLE:
            cnt[C_STATUS] = 1
            break
        if need_k1:
            rhs(x, u, mode, mem, P, K[0])
            cnt[C_RHS] += 1
            need_k1 = False
        last = False
        if t + h >= t1:
            h = t1 - t
            last = True
        # stages
        for s in range(1, 6):
            for i in range(L.NX):
                acc = 0.0
                for j in range(s):
                    acc += RK_A[s, j] * K[j, i]
                ytmp[i] = x[i] + h * acc
            rhs(ytmp, u, mode, mem, P, K[s])
        for i in range(L.NX):
            acc = 0.0
            for j in range(6):
                acc += RK_B[j] * K[j, i]
            y1[i] = x[i] + h * acc
        rhs(y1, u, mode, mem, P, K[6])
        cnt[C_RHS] += 6
        # error norm (scipy RK45: rms of h K^T E / (atol + rtol max(|y0|, |y1|))) on physical states
        en = 0.0
        for i in range(L.NS):
            e = 0.0
            for j in range(7):
                e += RK_E[j] * K[j, i]
            sc = atol[i] + rtol * max(abs(x[i]), abs(y1[i]))
            r = h * e / sc
            en += r * r
        en = np.sqrt(en / L.NS)
        if not (en == en):
            cnt[C_STATUS] = 2
            break
        if en > 1.0:
            fac = 0.9 * en ** -PI_ALPHA
            if fac < 0.2:
                fac = 0.2
            h *= fac
            rejected = True
            cnt[C_REJECT] += 1
            if h < H_MIN:
                cnt[C_STATUS] = 3
                break
            continue
        # accepted: look for guard crossings inside the step.  g0 (guards at the
        # step start) is carried over from the previous step's end; the dense
        # output is searched only if a guard is negative at the end, or may have
        # dipped below zero and come back inside the step (its rate changes
        # from negative to positive), or is the locked-clutch torque guard near
        # the capacity (not linear in x).
        if g0_stale:
            guard_values(x, u, mode, mem, P, g0)
        guard_values(y1, u, mode, mem, P, gend)
        search = False
        for i in range(L.NG):
            if disabled[L.GUARD_FSM[i]] != 0 or g0[i] >= INF:
                continue
            if gend[i] < 0.0:
                search = True
                break
            r0 = guard_rate(i, mode, mem, K[0])
            if r0 != r0:
                if min(g0[i], gend[i]) < 0.25 * t_clutch_max(P, u[L.U_PCLUTCH]):
                    search = True
                    break
            elif r0 < 0.0 and guard_rate(i, mode, mem, K[6]) > 0.0:
                # the guard turned around inside the step. It is linear in the state, so along the dense
                # output g(θ) = g0 + h Σ_j r_j Q_j(θ) (r_j its rate at stage j): it cannot reach zero
                # unless g0 <= h Σ_j |r_j| max|Q_j| (DENSE_REACH), and then the dense output is searched
                reach = 0.0
                for s in range(7):
                    reach += DENSE_REACH[s] * abs(guard_rate(i, mode, mem, K[s]))
                if g0[i] <= h * reach:
                    search = True
                    break
        slot = -1
        th = 1.0
        if search:
            slot, th = _locate(x, K, h, t, u, mode, mem, P, g, g0, g1, ytmp, disabled)
        cnt[C_STEPS] += 1
        if slot >= 0:
            h_ev = th * h
            _record(t, h, t + h_ev, x, K, u, mode, mem, out_dt, out_x, out_mode, out_mem, out_u, cnt, ytmp)
            _dense(x, K, h, th, ytmp, L.NX)
            for i in range(L.NX):
                x[i] = ytmp[i]
            t_ev = t + h_ev
            apply_guard(slot, t_ev, x, u, mode, mem, P, ev, cnt)
            cascade(t_ev, x, u, mode, mem, P, g, ev, cnt)
            if cnt[C_NEV] - n_ev0 > MAX_EV_SAMPLE:
                fsm = L.GUARD_FSM[slot]
                if disabled[fsm] == 0:
                    disabled[fsm] = 1
                    if cnt[C_CHATTER] == 0:
                        cnt[C_FIRST_CHATTER_FSM] = fsm
                        work[W_FIRST_CHATTER_T] = t_ev
                    freeze(fsm, mode, mem, cnt)
            t = t_ev
            need_k1 = True
            g0_stale = True
            rejected = False
            # keep h (it was fine for the whole step)
            continue
        _record(t, h, t + h, x, K, u, mode, mem, out_dt, out_x, out_mode, out_mem, out_u, cnt, ytmp)
        for i in range(L.NX):
            x[i] = y1[i]
            K[0, i] = K[6, i]  # FSAL
        for i in range(L.NG):
            g0[i] = gend[i]
        g0_stale = False
        t = t1 if last else t + h
        # PI step-size control (Gustafsson; as in Hairer's DOPRI5, beta = 0.04):
        # fewer rejections where stability, not accuracy, bounds the step
        en_c = max(en, 1e-10)
        fac = 0.9 * en_c ** -PI_ALPHA * work[W_ERR_OLD] ** PI_BETA
        if fac > 10.0:
            fac = 10.0
        if fac < 0.2:
            fac = 0.2
        work[W_ERR_OLD] = max(en, 1e-4)
        if rejected and fac > 1.0:
            fac = 1.0
        rejected = False
        if not last:
            h *= fac
        elif fac < 1.0:
            h *= fac
    work[W_H] = h


@njit
def _scratch():
    """Work arrays of one run (allocated once per compiled call)."""
    return (np.empty((7, L.NX)), np.empty(L.NX), np.empty(L.NX), np.empty(L.NG), np.empty(L.NG),
            np.empty(L.NG), np.empty(L.NG), np.zeros(L.NM, dtype=np.int64), np.empty(L.NU))


@njit_inline
def _advance_sample(k, dt, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt,
                    out_x, out_mode, out_mem, out_u, K, y1, ytmp, g, g0, g1, gend, disabled):
    """One sample: check the memoryless modes, take the input-driven transitions, integrate."""
    repair_segments(x, mode, P, cnt)
    sample_update(k * dt, x, u, mode, mem, P, g, ev, cnt)
    integrate_interval(k * dt, (k + 1) * dt, x, u, mode, mem, P, atol, rtol, work, cnt, ev,
                       out_dt, out_x, out_mode, out_mem, out_u,
                       K, y1, ytmp, g, g0, g1, gend, disabled)


@njit
def run_lti(x, mode, mem, P, atol, rtol, work, cnt, ev, u_sched, dt, out_dt,
            out_x, out_mode, out_mem, out_u,
            use_ctrl, Ac, Bc, Cc, Dc, Ec, xc, ref, y_noise, y_quant, delay, te_lo, te_hi, hi_w, hi_T, u_ctrl):
    """Run a whole scenario: samples k = 0..n-1 of length dt.

    ``u_sched[k]`` holds the scheduled inputs of sample k.  With ``use_ctrl``
    T_e is replaced by the output of a linear controller scheduled on the
    engaged gear g (matrices ``Ac[g + 1]`` ..., g = -1, 0, 1..N: the stacks carry the vehicle's gear
    count as data, their first axis N + 2), computed at each
    sample from v = [ω_e, ω_vehicle (measured: + noise, quantised), ref[k]]:

        cmd = sat(C x_c + D v),   x_c <- A x_c + B v + E u_applied

    where sat clips to [te_lo, te_hi] and, when ``hi_w`` is not empty, to the
    curve (hi_w, hi_T) at the measured |ω_e| (the full-load curve); u_applied
    is the clipped command after ``delay`` samples of actuator delay (E lets an
    observer inside the controller see what the engine really got: no windup);
    ``u_ctrl[k]`` records u_applied.
    """
    n = u_sched.shape[0]
    K, y1, ytmp, g, g0, g1, gend, disabled, u = _scratch()
    nxc = Ac.shape[1]
    nv = 2 + ref.shape[1]
    v = np.empty(nv)
    xc_new = np.empty(max(nxc, 1))
    buf = np.zeros(delay + 1)
    if use_ctrl:
        for i in range(delay + 1):
            buf[i] = u_sched[0, L.U_TE]
    _record(0.0, 0.0, 0.0, x, K, u_sched[0], mode, mem, out_dt, out_x, out_mode, out_mem, out_u, cnt, ytmp)
    for k in range(n):
        for i in range(L.NU):
            u[i] = u_sched[k, i]
        if use_ctrl:
            gi = mode[L.M_GEAR] + 1
            y0 = x[L.OMEGA_E] + y_noise[k, 0]
            y1v = x[L.OMEGA_V] + y_noise[k, 1]
            if y_quant[0] > 0.0:
                y0 = np.round(y0 / y_quant[0]) * y_quant[0]
            if y_quant[1] > 0.0:
                y1v = np.round(y1v / y_quant[1]) * y_quant[1]
            v[0] = y0
            v[1] = y1v
            for i in range(ref.shape[1]):
                v[2 + i] = ref[k, i]
            cmd = 0.0
            for j in range(nxc):
                cmd += Cc[gi, 0, j] * xc[j]
            for j in range(nv):
                cmd += Dc[gi, 0, j] * v[j]
            hi_k = te_hi
            if hi_w.shape[0] > 0:
                c_hi = np.interp(abs(y0), hi_w, hi_T)
                if c_hi < hi_k:
                    hi_k = c_hi
            if cmd < te_lo:
                cmd = te_lo
            if cmd > hi_k:
                cmd = hi_k
            # actuator delay: ring buffer
            buf[k % (delay + 1)] = cmd
            ua = buf[(k + 1) % (delay + 1)] if delay > 0 else cmd
            u[L.U_TE] = ua
            u_ctrl[k] = ua
            for i in range(nxc):
                acc = Ec[gi, i] * ua
                for j in range(nxc):
                    acc += Ac[gi, i, j] * xc[j]
                for j in range(nv):
                    acc += Bc[gi, i, j] * v[j]
                xc_new[i] = acc
            for i in range(nxc):
                xc[i] = xc_new[i]
        _advance_sample(k, dt, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt,
                        out_x, out_mode, out_mem, out_u, K, y1, ytmp, g, g0, g1, gend, disabled)
        if cnt[C_STATUS] >= 2:
            break


@njit
def run_span(k0, k1, x, mode, mem, P, atol, rtol, work, cnt, ev, u_sched, dt, out_dt,
             out_x, out_mode, out_mem, out_u):
    """Advance samples k0..k1-1 with the inputs u_sched[k] (controllers in Python)."""
    K, y1, ytmp, g, g0, g1, gend, disabled, u = _scratch()
    if k0 == 0 and cnt[C_OUT] == 0:
        _record(0.0, 0.0, 0.0, x, K, u_sched[0], mode, mem, out_dt, out_x, out_mode, out_mem, out_u, cnt, ytmp)
    for k in range(k0, k1):
        for i in range(L.NU):
            u[i] = u_sched[k, i]
        _advance_sample(k, dt, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt,
                        out_x, out_mode, out_mem, out_u, K, y1, ytmp, g, g0, g1, gend, disabled)
        if cnt[C_STATUS] >= 2:
            break
