"""The exponential path of H_M (``simulate(..., method="exact")``): exact per-mode propagation.

Between guards H_M's flow is affine in the state up to a few slow channel torques
(:mod:`drivesynth.models.detailed.linear`).  Each output step h = output_dt of a sample is taken
with the mode's cached propagators (:mod:`drivesynth.sim.exact_cache`):

1. predictor (exponential Euler, the forcing held): a = E [x_0; n_0; 0];
2. corrector (ETD2, the forcing linear in time): x_1 = a + E_Δ Δn, Δn = n_slow(a) − n_slow(x_0), and
   n_slow(a) starts the next step's forcing (so it is continuous and piecewise linear in time);
   the error estimate is E_Δ Δn in the fast path's norm (rtol, atol per state): above 1 the split
   does not hold over the step (a Coulomb term near standstill, a clutch frozen by chatter) and
   the rest of the sample is left to the Dormand-Prince kernel (the fallback: today's fast path);
3. guards: every active guard is affine in x (``linear.guard_affine``); one whose value at the
   ends of the step is within reach of zero (|g| <= h (|ġ_0| + |ġ_1|) + |Δg|) is evaluated on
   the exact solution at NSUB − 1 interior points; a negative value, or a sampled minimum below a
   quarter of the sequence's largest second difference (the dip a sampled sum of damped
   sinusoids can hide between points), hands the step to the Dormand-Prince kernel
   (:func:`~drivesynth.sim.kernel.integrate_interval`), which locates the crossing on its dense
   output and takes the transition as the fast path does; the exact steps resume at the next
   output instant in the new mode.  Should the kernel freeze a chattering FSM in that step, it
   finishes the sample (the fast path's chatter policy holds to the sample's end);
4. energy: W_diss += ζ^T M ζ, W_in += T_e ∫ω_e, W_slope += T_slope ∫ω_v (exact for the step's
   trajectory) and W_tire += ΔF(α_tire) (the branch's antiderivative).

A mode not yet in the cache returns control to Python (status ``NEED_MODE``), which builds it and
calls again; the run resumes at the same sample.  The Dormand-Prince kernel stays the path for
scenarios whose sample time is not a whole number of output steps.
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.base.jit import njit, njit_leaf
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed import linear as LN
from drivesynth.models.detailed.automaton import measure
from drivesynth.models.detailed.hybrid import INF, repair_segments, sample_update
from drivesynth.sim import kernel as K
from drivesynth.sim.controllers import LinearController, SampledController, empty_stacks
from drivesynth.sim.exact_cache import CONST, EXPM_PER_MODE, NC, NP, NSUB, NZ, cache_for

__all__ = ["E_CACHE_HITS", "E_DP5_SAMPLES", "E_EXACT_STEPS", "E_FORCING_HANDOVERS", "E_GUARD_HANDOVERS",
           "E_SUBPOINT_CHECKS", "NECNT", "NEED_MODE", "S_KEY", "S_NEXT", "S_Q", "S_STARTED", "exact_loop", "run_exact"]

# exact-path counters (ecnt)
E_EXACT_STEPS = 0        # steps taken with the exact propagators
E_GUARD_HANDOVERS = 1    # steps handed to the Dormand-Prince kernel for a guard crossing
E_FORCING_HANDOVERS = 2  # ... because the slow-forcing error estimate exceeded the tolerance
E_CACHE_HITS = 3         # samples whose mode was in the cache
E_DP5_SAMPLES = 4        # samples integrated entirely by the Dormand-Prince kernel
E_SUBPOINT_CHECKS = 5    # guard evaluations at the sub-points (near guards)
NECNT = 6

# resumable loop state
S_NEXT = 0      # next sample to run
S_STARTED = 1   # 1 when the sample's controller and input-driven transitions are already applied
S_KEY = 2       # mode key wanted when returning NEED_MODE
S_Q = 3         # next output step inside the sample
NEED_MODE = 1


@njit_leaf
def _lookup(keys, n, key):
    for i in range(min(n, keys.shape[0])):     # (a cache grown by another thread: these are its old arrays)
        if keys[i] == key:
            return i
    return -1


@njit_leaf
def _record_row(x, u, mode, mem, out_x, out_mode, out_mem, out_u, cnt):
    j = cnt[K.C_OUT]
    if j < out_x.shape[0]:
        for i in range(L.NX):
            out_x[j, i] = x[i]
        for i in range(L.NM):
            out_mode[j, i] = mode[i]
        for i in range(L.NMEM):
            out_mem[j, i] = mem[i]
        for i in range(L.NU):
            out_u[j, i] = u[i]
        cnt[K.C_OUT] = j + 1


@njit_leaf
def _dir_value(d, Ci, x):
    """c_dir · x of direction ``d`` (row ``Ci[d]`` for the locked-clutch torque)."""
    if d == LN.DIR_ALPHA_SPRINGS:
        return x[L.ALPHA_SPRINGS]
    if d == LN.DIR_ALPHA_B:
        return x[L.ALPHA_B]
    if d == LN.DIR_ALPHA_DW:
        return x[L.ALPHA_DW]
    if d == LN.DIR_ALPHA_TIRE:
        return x[L.ALPHA_TIRE]
    if d == LN.DIR_TIRE_RATE:
        return x[L.OMEGA_W] - x[L.OMEGA_V]
    if d == LN.DIR_SLIP:
        return x[L.OMEGA_E] - x[L.OMEGA_CLUTCH]
    return Ci[d, L.ALPHA_SPRINGS] * x[L.ALPHA_SPRINGS] + Ci[d, L.OMEGA_CLUTCH] * x[L.OMEGA_CLUTCH] \
        + Ci[d, L.OMEGA_P] * x[L.OMEGA_P]


@njit_leaf
def _dir_rate(d, CRi, x, n):
    """d/dt (c_dir · x) [per s] at (x, n): a speed difference for the twists, c_dir [A B] [x; n] otherwise."""
    if d == LN.DIR_ALPHA_SPRINGS:
        return x[L.OMEGA_CLUTCH] - x[L.OMEGA_P]
    if d == LN.DIR_ALPHA_B:
        return x[L.OMEGA_B]
    if d == LN.DIR_ALPHA_DW:
        return x[L.OMEGA_DIFF] - x[L.OMEGA_W]
    if d == LN.DIR_ALPHA_TIRE:
        return x[L.OMEGA_W] - x[L.OMEGA_V]
    s = 0.0
    for j in range(L.NS):
        s += CRi[d, j] * x[j]
    for j in range(LN.NCH):
        s += CRi[d, L.NS + j] * n[j]
    return s


@njit_leaf
def _gval(d, sg, off, y, t4):
    """The guard from its direction value ``y`` (and the locked-clutch offset ``t4``)."""
    if d == LN.DIR_T_LOCKED:
        return off - abs(y + t4)
    return sg * y + off


@njit_leaf
def _dips(d, sg, off, g0, g1, t40, t41, z, Ri, gq):
    """Whether a guard (direction ``d``) may reach zero inside the step: its values at the interior
    sub-points on the exact solution (rows ``Ri``, ζ = ``z``) and the dip test of the module
    docstring; ``gq`` is scratch (NSUB + 1)."""
    gq[0] = g0
    for q in range(NSUB - 1):
        s = 0.0
        for j in range(NZ):
            s += Ri[q, d, j] * z[j]
        th = (q + 1.0) / NSUB
        gq[q + 1] = _gval(d, sg, off, s, (1.0 - th) * t40 + th * t41)
    gq[NSUB] = g1
    lo = INF
    curv = 0.0
    for q in range(1, NSUB + 1):
        if gq[q] < lo:
            lo = gq[q]
        if q < NSUB:
            c = abs(gq[q - 1] - 2.0 * gq[q] + gq[q + 1])
            if c > curv:
                curv = c
    return lo < 0.0 or lo < 0.25 * curv


@njit_leaf
def _segment(i, x, u, mode, mem, P, ET, M, LI, Ci, CRi, n, z, bs, ws, gdir, gsig, goff, g0, r0):
    """Per-mode, per-input set-up of a run of exact steps from x: the constant channels folded into
    ``bs`` (x(h)), ``ws`` and the returned scalars (W_diss, ∫ω_e, ∫ω_v), the active guards' directions,
    signs and offsets, and their values and rates at x."""
    LN.channels(x, u, mode, mem, P, n)
    for j in range(NC):
        z[NP + j] = n[CONST[j]]
    for r in range(L.NS):
        s = 0.0
        for j in range(NC):
            s += ET[i, NP + j, r] * z[NP + j]
        bs[r] = s
    cs = 0.0
    for p in range(NP):
        s = 0.0
        for j in range(NC):
            s += M[i, p, NP + j] * z[NP + j]
        ws[p] = 2.0 * s
    for j in range(NC):
        for m in range(NC):
            cs += z[NP + j] * M[i, NP + j, NP + m] * z[NP + m]
    le = 0.0
    lv = 0.0
    for j in range(NC):
        le += LI[i, 0, NP + j] * z[NP + j]
        lv += LI[i, 1, NP + j] * z[NP + j]
    t4 = LN.t4_offset(n, P)
    for slot in range(L.NG):
        d, sg, off = LN.guard_affine(slot, u, mode, mem, n, P)
        gdir[slot] = d
        gsig[slot] = sg
        goff[slot] = off
        if d >= 0:
            g0[slot] = _gval(d, sg, off, _dir_value(d, Ci, x), t4)
            r0[slot] = _dir_rate(d, CRi, x, n)
    return cs, le, lv


@njit_leaf
def _exact_step(h, x, u, mode, mem, P, atol, rtol, ETi, MUi, LIi, Ri, Ci, CRi, n, n1, z, a, x1, bs, ws, segc,
                gdir, gt, gq, frow, fhint, ecnt):
    """One step of length h with the propagators ``ETi``, ``MUi``, ``LIi``, ``Ri`` of the mode (set up by
    :func:`_segment`: ``segc`` its three scalars, ``gt`` the guards' σ, offset, value and rate; ``frow``,
    ``fhint`` the friction table at the sample's temperature); x, n and the guard values / rates advanced
    in place.  One body on purpose (longer than the style's 80 lines): it runs 10 000 times per 10 s
    scenario, inlined into :func:`exact_loop`, and splitting it adds array arguments whose reference
    counting costs as much as the step (the reason the kernel's ``integrate_interval`` is one body).

    Returns 0 (taken), 1 (a guard may cross: not taken) or 2 (forcing error too large: not taken).
    """
    ns = L.NS
    nv = LN.NVAR
    gsig = gt[0]
    goff = gt[1]
    g0 = gt[2]
    r0 = gt[3]
    for j in range(ns):
        z[j] = x[j]
    for k in range(nv):
        z[ns + k] = n[LN.VARYING[k]]
        z[ns + nv + k] = 0.0
    # predictor a = E [p; c] with Δn = 0 (ET stored transposed: axpy over contiguous rows)
    for r in range(ns):
        a[r] = bs[r]
    for j in range(ns + nv):
        zj = z[j]
        if zj != 0.0:
            for r in range(ns):
                a[r] += ETi[j, r] * zj
    for r in range(L.NX):
        x1[r] = a[r] if r < ns else x[r]
    for j in range(LN.NCH):
        n1[j] = n[j]
    LN.slow_channels_row(x1, u, mode, mem, P, frow, fhint, n1)
    for k in range(nv):
        z[ns + nv + k] = n1[LN.VARYING[k]] - z[ns + k]
    # corrector and error estimate (the fast path's norm)
    en = 0.0
    for r in range(ns):
        e = 0.0
        for k in range(nv):
            e += ETi[ns + nv + k, r] * z[ns + nv + k]
        x1[r] = a[r] + e
        sc = atol[r] + rtol * max(abs(x[r]), abs(x1[r]))
        en += (e / sc) ** 2
    if not (math.sqrt(en / ns) <= 1.0):
        return 2
    # n1 = n(a) ends this step's forcing and starts the next one's (continuous, piecewise linear in time;
    # n(x_1) differs from it by the slope times the correction)
    # guards at the step's end; the sub-points of those within reach of zero
    t40 = LN.t4_offset(n, P)
    t41 = LN.t4_offset(n1, P)
    for slot in range(L.NG):
        d = gdir[slot]
        if d < 0:
            continue
        g1 = _gval(d, gsig[slot], goff[slot], _dir_value(d, Ci, x1), t41)
        if g1 < 0.0:
            return 1
        r1 = _dir_rate(d, CRi, x1, n1)
        gq[slot] = g1
        gq[L.NG + slot] = r1
        if min(g0[slot], g1) <= h * (abs(r0[slot]) + abs(r1)) + abs(g1 - g0[slot]):
            ecnt[E_SUBPOINT_CHECKS] += 1
            if _dips(d, gsig[slot], goff[slot], g0[slot], g1, t40, t41, z, Ri, gq[2 * L.NG:]):
                return 1
    # energy over the step, exact for its trajectory
    wd = segc[0]
    for p in range(NP):
        zp = z[p]
        if zp != 0.0:
            s = ws[p]
            for q in range(p, NP):
                s += MUi[p, q] * z[q]
            wd += zp * s
    wi = segc[1]
    wv = segc[2]
    for p in range(NP):
        wi += LIi[0, p] * z[p]
        wv += LIi[1, p] * z[p]
    br = mode[L.M_TIRE]
    a0 = mem[L.MEM_TIRE_A0]
    t0 = mem[L.MEM_TIRE_T0]
    x[L.W_TIRE] += (LN.tire_antiderivative(P, br, x1[L.ALPHA_TIRE], a0, t0)
                    - LN.tire_antiderivative(P, br, x[L.ALPHA_TIRE], a0, t0))
    for r in range(ns):
        x[r] = x1[r]
    x[L.W_DISS] += wd
    x[L.W_IN] += n[LN.CH_TE] * wi
    x[L.W_SLOPE] += n[LN.CH_SLOPE] * wv
    for j in range(LN.NCH):
        n[j] = n1[j]
    for slot in range(L.NG):
        if gdir[slot] >= 0:
            g0[slot] = gq[slot]
            r0[slot] = gq[L.NG + slot]
    ecnt[E_EXACT_STEPS] += 1
    return 0


@njit_leaf
def _controller(k, x, mode, u, u_sched, Ac, Bc, Cc, Dc, Ec, xc, xc_new, v, ref, y_noise, y_quant, delay,
                te_lo, te_hi, hi_w, hi_T, buf, u_ctrl):
    """The gear-scheduled linear controller of :func:`~drivesynth.sim.kernel.run_lti`, once at sample k."""
    gi = mode[L.M_GEAR] + 1
    nxc = Ac.shape[1]
    nv = 2 + ref.shape[1]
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


@njit
def exact_loop(k_end, state, x, mode, mem, P, atol, rtol, work, cnt, ev, u_sched, u, dt, out_dt, n_sub,
               out_x, out_mode, out_mem, out_u,
               use_ctrl, Ac, Bc, Cc, Dc, Ec, xc, ref, y_noise, y_quant, delay, te_lo, te_hi, hi_w, hi_T, buf,
               u_ctrl, keys, nkeys, ET, M, MU, LI, R, C, CR, ecnt):
    """Run samples state[S_NEXT] .. k_end − 1 on the exponential path; see the module docstring.

    ``u`` holds the inputs of the current sample (kept across a NEED_MODE return), ``n_sub`` the
    output steps per sample (0: every sample on the Dormand-Prince kernel).  The linear controller
    arguments are :func:`~drivesynth.sim.kernel.run_lti`'s (``use_ctrl`` False: the inputs of
    ``u_sched`` as they are).  Returns 0 when done or stopped (cnt[C_STATUS] >= 2), NEED_MODE with
    the wanted key in state[S_KEY] (the run resumes at sample state[S_NEXT], step state[S_Q]).
    Longer than the style's 80 lines for the reason given in :func:`_exact_step`: the sample loop, the
    exact steps and the hand-overs are one compiled body.
    """
    Kst, y1, ytmp, g, g0d, g1d, gend, disabled = (np.empty((7, L.NX)), np.empty(L.NX), np.empty(L.NX),
                                                   np.empty(L.NG), np.empty(L.NG), np.empty(L.NG),
                                                   np.empty(L.NG), np.zeros(L.NM, dtype=np.int64))
    z = np.zeros(NZ)
    a = np.empty(L.NS)
    x1 = np.empty(L.NX)
    n = np.empty(LN.NCH)
    n1 = np.empty(LN.NCH)
    bs = np.empty(L.NS)
    ws = np.empty(NP)
    gdir = np.empty(L.NG, dtype=np.int64)
    gt = np.empty((4, L.NG))
    segc = np.empty(3)
    frow = np.empty(int(P[L.FR_NW]))
    fhint = np.zeros(1, dtype=np.int64)
    gq = np.empty(2 * L.NG + NSUB + 1)
    v = np.empty(2 + ref.shape[1])
    xc_new = np.empty(max(Ac.shape[1], 1))
    h = out_dt
    k = state[S_NEXT]
    while k < k_end:
        if state[S_STARTED] == 0:
            for i in range(L.NU):
                u[i] = u_sched[k, i]
            if use_ctrl:
                _controller(k, x, mode, u, u_sched, Ac, Bc, Cc, Dc, Ec, xc, xc_new, v, ref, y_noise, y_quant,
                            delay, te_lo, te_hi, hi_w, hi_T, buf, u_ctrl)
            repair_segments(x, mode, P, cnt)
            sample_update(k * dt, x, u, mode, mem, P, g, ev, cnt)
            state[S_STARTED] = 1
            state[S_Q] = 0
        t0 = k * dt
        t1 = (k + 1) * dt
        q = state[S_Q]
        if n_sub == 0:
            ecnt[E_DP5_SAMPLES] += 1
            K.integrate_interval(t0, t1, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt, out_x, out_mode,
                                 out_mem, out_u, Kst, y1, ytmp, g, g0d, g1d, gend, disabled)
            q = n_sub
        while q < n_sub:
            key = LN.mode_key(mode)
            idx = _lookup(keys, nkeys[0], key)
            if idx < 0:
                state[S_NEXT] = k
                state[S_Q] = q
                state[S_KEY] = key
                return NEED_MODE
            ecnt[E_CACHE_HITS] += 1
            Ci = C[idx]
            CRi = CR[idx]
            ETi = ET[idx]
            MUi = MU[idx]
            LIi = LI[idx]
            Ri = R[idx]
            LN.friction_row(P, u[L.U_TENG], frow)
            segc[0], segc[1], segc[2] = _segment(idx, x, u, mode, mem, P, ET, M, LI, Ci, CRi, n, z, bs, ws, gdir,
                                                 gt[0], gt[1], gt[2], gt[3])
            rc = 0
            while q < n_sub:
                rc = _exact_step(h, x, u, mode, mem, P, atol, rtol, ETi, MUi, LIi, Ri, Ci, CRi, n, n1, z, a, x1,
                                 bs, ws, segc, gdir, gt, gq, frow, fhint, ecnt)
                if rc != 0:
                    break
                q += 1
                _record_row(x, u, mode, mem, out_x, out_mode, out_mem, out_u, cnt)
            if rc == 0:
                break
            # the Dormand-Prince kernel over this output step (a guard) or to the sample's end (the forcing,
            # or a freeze after chatter: the fast path's policy holds to the end of the sample)
            ch0 = cnt[K.C_CHATTER]
            t_end = t1 if (rc == 2 or q + 1 >= n_sub) else t0 + (q + 1) * h
            if rc == 1:
                ecnt[E_GUARD_HANDOVERS] += 1
            else:
                ecnt[E_FORCING_HANDOVERS] += 1
            K.integrate_interval(t0 + q * h, t_end, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt, out_x,
                                 out_mode, out_mem, out_u, Kst, y1, ytmp, g, g0d, g1d, gend, disabled)
            q = n_sub if t_end == t1 else q + 1
            if cnt[K.C_CHATTER] != ch0 and q < n_sub:
                K.integrate_interval(t0 + q * h, t1, x, u, mode, mem, P, atol, rtol, work, cnt, ev, out_dt,
                                     out_x, out_mode, out_mem, out_u, Kst, y1, ytmp, g, g0d, g1d, gend, disabled)
                q = n_sub
            if cnt[K.C_STATUS] >= 2:
                return 0
        state[S_STARTED] = 0
        k += 1
        state[S_NEXT] = k
        if cnt[K.C_STATUS] >= 2:
            return 0
    return 0

def _lti_arrays(run, ctrl, ref, y_noise, y_quant):
    """The controller arguments of :func:`exact_loop` (as :func:`~drivesynth.sim.kernel.run_lti`'s)."""
    if ctrl is None:
        A, B, C, D, E = empty_stacks(run.veh.n_gears, 2 + ref.shape[1])
        return A, B, C, D, E, np.zeros(0), -np.inf, np.inf, np.zeros(0), np.zeros(0)
    y0 = measure(run.x, y_noise[0], y_quant)
    xc = np.ascontiguousarray(ctrl.initial_state(y0, ref[0], int(run.mode[L.M_GEAR])), float).copy()
    hi_w = np.ascontiguousarray(getattr(ctrl, "u_max_w", np.zeros(0)), float)
    hi_T = np.ascontiguousarray(getattr(ctrl, "u_max_T", np.zeros(0)), float)
    return (*ctrl.stacks(run.veh.n_gears), xc, ctrl.u_min, ctrl.u_max, hi_w, hi_T)


def run_exact(run, controller, ref, y_noise, y_quant, delay):
    """Run H_M on the exponential path (the runner's context ``run``, as the other paths take it).

    A :class:`~drivesynth.sim.controllers.LinearController` (or none) runs inside the compiled
    loop; any other controller once per sample from Python.  The exact-path counters are left in
    ``run.extra_counters``: exact steps, hand-overs to the Dormand-Prince kernel, propagators built
    (``mode_cache_misses``: one per mode new to this vehicle in this process) and cache hits.
    """
    ratio = run.dt / run.out_dt
    n_sub = int(round(ratio)) if abs(ratio - round(ratio)) < 1e-9 else 0
    cache = cache_for(run.P, run.out_dt)
    built0 = cache.built
    ecnt = np.zeros(NECNT, dtype=np.int64)
    state = np.zeros(4, dtype=np.int64)
    u = run.u_sched[0].copy()
    run.out_x[0], run.out_mode[0], run.out_mem[0], run.out_u[0] = run.x, run.mode, run.mem, run.u_sched[0]
    run.cnt[K.C_OUT] = 1
    yq = np.asarray(y_quant, float)
    yn = np.ascontiguousarray(y_noise, float)
    run.u_cmd = np.zeros(run.n)
    inside = controller is None or isinstance(controller, LinearController)
    if inside:
        A, B, C, D, E, xc, lo, hi, hi_w, hi_T = _lti_arrays(run, controller, ref, yn, yq)
        u_s = run.u_sched
    else:
        sc = SampledController(controller, delay, run.u_sched[0, L.U_TE])
        A, B, C, D, E, xc, lo, hi, hi_w, hi_T = _lti_arrays(run, None, ref, yn, yq)
        u_s = run.u_sched.copy()
    buf = np.full(delay + 1, run.u_sched[0, L.U_TE])
    use_ctrl = controller is not None and inside
    # the loop's arguments after k_end, gathered once (a controller in Python calls the loop once a sample);
    # the cache's arrays are taken again after a build (it may have grown them)
    head = (state, run.x, run.mode, run.mem, run.P, run.atol, run.rtol, run.work, run.cnt, run.ev, u_s, u, run.dt,
            run.out_dt, n_sub, run.out_x, run.out_mode, run.out_mem, run.out_u, use_ctrl, A, B, C, D, E, xc, ref, yn,
            yq, int(delay), lo, hi, hi_w, hi_T, buf, run.u_cmd)
    args = (*head, *cache.arrays(), ecnt)
    x, mode, cnt, dt = run.x, run.mode, run.cnt, run.dt
    k = 0
    while k < run.n:
        k_end = run.n
        if not inside:
            y = measure(x, yn[k], yq)
            gear = int(mode[L.M_GEAR])
            u_s[k, L.U_TE] = run.u_cmd[k] = sc.command(k, k * dt, y, ref[k], gear)
            if sc.has_pressure:
                u_s[k, L.U_PCLUTCH] = sc.pressure(k * dt, y, ref[k], u_s[k, L.U_PCLUTCH], gear)
            k_end = k + 1
        while exact_loop(k_end, *args) == NEED_MODE:
            cache.build(int(state[S_KEY]), mode.copy())
            args = (*head, *cache.arrays(), ecnt)
        k = int(state[S_NEXT])
        if cnt[K.C_STATUS] >= 2:
            break
    if not inside:
        run.u_sched = u_s
    elif controller is None:
        run.u_cmd = None
    run.extra_counters = {
        "exact_steps": int(ecnt[E_EXACT_STEPS]),
        "dp5_steps": int(run.cnt[K.C_STEPS]),
        "guard_handovers": int(ecnt[E_GUARD_HANDOVERS]),
        "forcing_handovers": int(ecnt[E_FORCING_HANDOVERS]),
        "dp5_samples": int(ecnt[E_DP5_SAMPLES]),
        "subpoint_checks": int(ecnt[E_SUBPOINT_CHECKS]),
        "mode_cache_hits": int(ecnt[E_CACHE_HITS]),
        "mode_cache_misses": int(cache.built - built0),
        "matrix_exponentials": int(cache.built - built0) * EXPM_PER_MODE,
        "modes_cached": int(cache.n[0]),
    }
    run.cnt[K.C_STEPS] += ecnt[E_EXACT_STEPS]
