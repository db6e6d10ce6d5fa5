"""The affine split of H_M's flow per mode: dx/dt = A_m x + B_m n(x, u, mem), the input of the exponential path.

Between guards every torque law of Sec. 2 is linear in the state except a few slow terms, so the
flow of :func:`~drivesynth.models.detailed.rhs.rhs` (physical rows 0..11) is written exactly as

    dx/dt = A_m x + B_m n

with A_m (12 x 12) depending on the mode m only (clutch state, spring segment, suspension regime,
gear, backlash side, tire branch) and n a short vector of *channel torques* [N m]:

====  =================================  =====================================  =========
 ch   torque                              equation                               varies
====  =================================  =====================================  =========
 0    T_e                                 eq. 2 (input, held over a sample)      no
 1    T_fric(ω_e, t_engine)               eq. 2, Fig. 6 (table)                  yes
 2    T_clutch in Slip                    eq. 5 (μ_d table, slip sign)           yes
 3    spring segment offset T^i − K α_0    eq. 7                                  no
 4    suspension regime offset             eq. 9                                  no
 5    semi-axle offset ∓ k_sma α           eqs. 15-16                             no
 6    tire branch offset T_0 − k α_0       eqs. 20-22                             no
 7    brake torque T_brake sat(ω_w/ε)      eq. 18 (deviation 8)                   yes
 8    T_roll + T_air                       eqs. 23, 27                            yes
 9    T_slope                              eq. 26 (input)                         no
====  =================================  =====================================  =========

The channels that vary with the state (1, 2, 7, 8) are the slow remainder an exponential
integrator treats as a forcing; the others are constant while the mode and the inputs are.
The dissipated power of the flow (the rate of the accumulator W_diss of ``rhs``) is the quadratic
form z^T Q_m z of z = [x; n] (:func:`dissipation_form`): the dampers of eqs. 7, 9, 10, 11, 15-16,
18, 19 and the channel torques 1, 2, 7, 8 times the speed they act on.

Guards (``hybrid.guard_values``) are affine in x along a fixed *direction* per guard slot:
g = σ (c_dir · x) + d, with c_dir one of :data:`NDIR` rows (:func:`direction_rows`) and σ, d from
the mode, the FSM memory and the channels (:func:`guard_affine`); the locked-clutch torque of
eq. 4 is affine in x with T_fric taken from channel 1.
"""

import numpy as np

from drivesynth.base.jit import njit, njit_leaf
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.body import t_air, t_roll, t_slope
from drivesynth.models.detailed.clutch import t_clutch_max, t_clutch_slip
from drivesynth.models.detailed.clutch_springs import breakpoint, springs_damping
from drivesynth.models.detailed.crankshaft import bracket, t_fric
from drivesynth.models.detailed.gearbox import ratio
from drivesynth.models.detailed.suspension import susp_damping
from drivesynth.models.detailed.wheel import t_brake_applied

__all__ = ["CH_BACKLASH", "CH_BRAKE", "CH_FRIC", "CH_ROAD", "CH_SLIP", "CH_SLOPE", "CH_SPRINGS", "CH_SUSP",
           "CH_TE", "CH_TIRE", "DIR_ALPHA_B", "DIR_ALPHA_DW", "DIR_ALPHA_SPRINGS", "DIR_ALPHA_TIRE", "DIR_SLIP",
           "DIR_T_LOCKED", "DIR_TIRE_RATE", "NCH", "NDIR", "NVAR", "VARYING", "channels", "direction_rows",
           "dissipation_form", "friction_at", "friction_row", "guard_affine", "linear_part", "mode_key",
           "slow_channels", "slow_channels_row", "t4_offset", "tire_antiderivative"]

CH_TE, CH_FRIC, CH_SLIP, CH_SPRINGS, CH_SUSP, CH_BACKLASH, CH_TIRE, CH_BRAKE, CH_ROAD, CH_SLOPE = range(10)
NCH = 10
VARYING = (CH_FRIC, CH_SLIP, CH_BRAKE, CH_ROAD)   # the slow remainder (state-dependent channels)
NVAR = 4

# guard directions: c_dir . x
DIR_ALPHA_SPRINGS, DIR_ALPHA_B, DIR_ALPHA_DW, DIR_ALPHA_TIRE, DIR_TIRE_RATE, DIR_SLIP, DIR_T_LOCKED = range(7)
NDIR = 7


@njit_leaf
def mode_key(mode):
    """One integer per mode of A_m: gear, clutch, spring segment, suspension regime, backlash side, tire branch.

    The gear slot (gear + 1, 0..N + 1) is the leading digit, so the key is one to one for a gearbox of any
    number of gears; the other FSMs have fixed sizes."""
    k = mode[L.M_GEAR] + 1
    k = k * 3 + mode[L.M_CLUTCH]
    k = k * 8 + mode[L.M_SPRINGS]
    k = k * 3 + mode[L.M_SUSP]
    k = k * 3 + mode[L.M_BACKLASH]
    return k * 5 + mode[L.M_TIRE]


@njit_leaf
def _springs_coeffs(P, seg):
    """(K_fi, B_fi, offset T^i − K_fi α_0^i) of eq. 7 in segment ``seg``."""
    off = int(P[L.SPR_OFF])
    k = P[off + 7 + seg]
    a0 = P[off] if seg == 0 else P[off + seg - 1]
    return k, springs_damping(P, seg), P[off + 23 + seg] - k * a0


@njit_leaf
def _tire_k(P, branch):
    """Tire stiffness of the branch (eqs. 20-22, text's labels): k_lin on One / Three, else k_hyst."""
    if branch == L.TIRE_ONE or branch == L.TIRE_THREE:
        return P[L.K_LIN]
    return P[L.K_HYST]


@njit
def linear_part(P, mode, A, B):
    """Fill A (12 x 12) [1/s, 1/s^2, ...] and B (12 x NCH) [1/(kg m^2)] of the mode's affine split.

    The flow of ``rhs`` (eqs. 2, 6-12, 13-19, 24) in this mode is A x + B n exactly, n the channel
    torques of :func:`channels` [N m]; the rows of the energy accumulators are not part of it.
    """
    A[:, :] = 0.0
    B[:, :] = 0.0
    cl = mode[L.M_CLUTCH]
    gear = mode[L.M_GEAR]
    r = ratio(P, gear)
    ks, bs, _ = _springs_coeffs(P, mode[L.M_SPRINGS])
    je, jc, jp, jd, jb, jw, jv = P[L.J_E], P[L.J_CLUTCH], P[L.J_P], P[L.J_HAT], P[L.J_B], P[L.J_W], P[L.J_V]
    # T_s = ks α_s + bs (ω_c − ω_p) + ch3 acts on the clutch side (row list) and on ω_p (eq. 7)
    ts_coef = np.zeros(L.NS)
    ts_coef[L.ALPHA_SPRINGS] = ks
    ts_coef[L.OMEGA_CLUTCH] = bs
    ts_coef[L.OMEGA_P] = -bs
    if cl == L.CLUTCH_CLOSE:
        jt = je + jc
        for row in (L.OMEGA_E, L.OMEGA_CLUTCH):
            for j in range(L.NS):
                A[row, j] = -ts_coef[j] / jt
            B[row, CH_TE] = 1.0 / jt
            B[row, CH_FRIC] = -1.0 / jt
            B[row, CH_SPRINGS] = -1.0 / jt
    else:
        B[L.OMEGA_E, CH_TE] = 1.0 / je
        B[L.OMEGA_E, CH_FRIC] = -1.0 / je
        for j in range(L.NS):
            A[L.OMEGA_CLUTCH, j] = -ts_coef[j] / jc
        B[L.OMEGA_CLUTCH, CH_SPRINGS] = -1.0 / jc
        if cl == L.CLUTCH_SLIP:
            B[L.OMEGA_E, CH_SLIP] = -1.0 / je
            B[L.OMEGA_CLUTCH, CH_SLIP] = 1.0 / jc
    A[L.ALPHA_SPRINGS, L.OMEGA_CLUTCH] = 1.0
    A[L.ALPHA_SPRINGS, L.OMEGA_P] = -1.0
    # primary axle / mesh, eq. 10: T_p = k_p α_p + B_ps (ω_p − r (ω_d − ω_b))
    tp_coef = np.zeros(L.NS)
    if gear != 0:
        tp_coef[L.ALPHA_P] = P[L.K_P]
        tp_coef[L.OMEGA_P] = P[L.B_PS]
        tp_coef[L.OMEGA_DIFF] = -P[L.B_PS] * r
        tp_coef[L.OMEGA_B] = P[L.B_PS] * r
        A[L.ALPHA_P, L.OMEGA_P] = 1.0
        A[L.ALPHA_P, L.OMEGA_DIFF] = -r
        A[L.ALPHA_P, L.OMEGA_B] = r
    for j in range(L.NS):
        A[L.OMEGA_P, j] = (ts_coef[j] - tp_coef[j]) / jp
    A[L.OMEGA_P, L.OMEGA_P] -= P[L.B_P] / jp
    B[L.OMEGA_P, CH_SPRINGS] = 1.0 / jp
    # semi-axle, eqs. 14-16
    bl = mode[L.M_BACKLASH]
    tsma = np.zeros(L.NS)
    if bl != 1:
        tsma[L.ALPHA_DW] = P[L.K_SMA]
        tsma[L.OMEGA_DIFF] = P[L.B_SMA]
        tsma[L.OMEGA_W] = -P[L.B_SMA]
    # differential, eq. 10
    for j in range(L.NS):
        A[L.OMEGA_DIFF, j] = (r * tp_coef[j] - tsma[j]) / jd
    A[L.OMEGA_DIFF, L.OMEGA_DIFF] -= P[L.B_HAT] / jd
    B[L.OMEGA_DIFF, CH_BACKLASH] = -1.0 / jd
    # block, eqs. 8-9 (deviations 2, 3)
    seg_b = mode[L.M_SUSP]
    k_b = P[L.K_LOW] if seg_b == 1 else P[L.K_HIGH]
    A[L.ALPHA_B, L.OMEGA_B] = 1.0
    for j in range(L.NS):
        A[L.OMEGA_B, j] = -r * tp_coef[j] / jb
    A[L.OMEGA_B, L.ALPHA_B] -= k_b / jb
    A[L.OMEGA_B, L.OMEGA_B] -= susp_damping(P, seg_b) / jb
    B[L.OMEGA_B, CH_SUSP] = -1.0 / jb
    # wheel (eq. 18), tire (eqs. 19-22), body (eq. 24)
    kt = _tire_k(P, mode[L.M_TIRE])
    A[L.ALPHA_DW, L.OMEGA_DIFF] = 1.0
    A[L.ALPHA_DW, L.OMEGA_W] = -1.0
    that = np.zeros(L.NS)
    that[L.ALPHA_TIRE] = kt
    that[L.OMEGA_W] = P[L.B_T]
    that[L.OMEGA_V] = -P[L.B_T]
    for j in range(L.NS):
        A[L.OMEGA_W, j] = (tsma[j] - that[j]) / jw
        A[L.OMEGA_V, j] = that[j] / jv
    A[L.OMEGA_W, L.OMEGA_W] -= P[L.B_W] / jw
    B[L.OMEGA_W, CH_BACKLASH] = 1.0 / jw
    B[L.OMEGA_W, CH_TIRE] = -1.0 / jw
    B[L.OMEGA_W, CH_BRAKE] = -1.0 / jw
    A[L.ALPHA_TIRE, L.OMEGA_W] = 1.0
    A[L.ALPHA_TIRE, L.OMEGA_V] = -1.0
    B[L.OMEGA_V, CH_TIRE] = 1.0 / jv
    B[L.OMEGA_V, CH_ROAD] = -1.0 / jv
    B[L.OMEGA_V, CH_SLOPE] = -1.0 / jv


@njit_leaf
def slow_channels(x, u, mode, mem, P, n):
    """Fill the state-dependent channels of ``n`` (:data:`VARYING`) [N m] at (x, u); the others are left."""
    n[CH_FRIC] = t_fric(P, x[L.OMEGA_E], u[L.U_TENG])
    if mode[L.M_CLUTCH] == L.CLUTCH_SLIP:
        n[CH_SLIP] = t_clutch_slip(P, u[L.U_PCLUTCH], x[L.OMEGA_E] - x[L.OMEGA_CLUTCH], mem[L.MEM_SLIP_SIGN])
    else:
        n[CH_SLIP] = 0.0
    n[CH_BRAKE] = t_brake_applied(P, u[L.U_TBRAKE], x[L.OMEGA_W])
    wv = x[L.OMEGA_V]
    n[CH_ROAD] = t_roll(P, wv) + t_air(P, wv)


@njit_leaf
def friction_row(P, t_engine, row):
    """Fill ``row`` (the table's speed count) with T_fric at the table's speeds for ``t_engine`` [degC]
    (Fig. 6, interpolated in temperature as ``crankshaft.t_fric`` does) [N m]."""
    nw = int(P[L.FR_NW])
    nt = int(P[L.FR_NT])
    off = int(P[L.FR_OFF])
    off_q = off + nw + nt
    if nt == 1:
        for i in range(nw):
            row[i] = P[off_q + i]
        return
    j, ft = bracket(P, off + nw, nt, t_engine)
    r0 = off_q + j * nw
    for i in range(nw):
        row[i] = P[r0 + i] + ft * (P[r0 + nw + i] - P[r0 + i])


@njit_leaf
def friction_at(P, row, omega_e, hint):
    """T_fric(ω_e) [N m] from a :func:`friction_row` (odd extension below 0, clamped at the ends, as
    ``crankshaft.t_fric``); ``hint[0]`` is the table interval of the previous call, updated."""
    nw = int(P[L.FR_NW])
    off = int(P[L.FR_OFF])
    w = abs(omega_e)
    if w <= P[off]:
        val = row[0]
    elif w >= P[off + nw - 1]:
        val = row[nw - 1]
    else:
        i = hint[0]
        if i < 0 or i > nw - 2:
            i = 0
        while i > 0 and w < P[off + i]:
            i -= 1
        while i < nw - 2 and w >= P[off + i + 1]:
            i += 1
        hint[0] = i
        x0 = P[off + i]
        val = row[i] + (w - x0) / (P[off + i + 1] - x0) * (row[i + 1] - row[i])
    return -val if omega_e < 0.0 else val


@njit_leaf
def slow_channels_row(x, u, mode, mem, P, row, hint, n):
    """:func:`slow_channels` with T_fric from a :func:`friction_row` at the inputs' temperature."""
    n[CH_FRIC] = friction_at(P, row, x[L.OMEGA_E], hint)
    if mode[L.M_CLUTCH] == L.CLUTCH_SLIP:
        n[CH_SLIP] = t_clutch_slip(P, u[L.U_PCLUTCH], x[L.OMEGA_E] - x[L.OMEGA_CLUTCH], mem[L.MEM_SLIP_SIGN])
    else:
        n[CH_SLIP] = 0.0
    n[CH_BRAKE] = t_brake_applied(P, u[L.U_TBRAKE], x[L.OMEGA_W])
    wv = x[L.OMEGA_V]
    n[CH_ROAD] = t_roll(P, wv) + t_air(P, wv)


@njit_leaf
def channels(x, u, mode, mem, P, n):
    """Fill ``n`` (NCH) with the channel torques [N m] at (x, u) in the mode, FSM memory ``mem``."""
    n[CH_TE] = u[L.U_TE]
    slow_channels(x, u, mode, mem, P, n)
    n[CH_SPRINGS] = _springs_coeffs(P, mode[L.M_SPRINGS])[2]
    seg_b = mode[L.M_SUSP]
    a1 = P[L.ALPHA_1]
    if seg_b == 1:
        n[CH_SUSP] = 0.0
    elif seg_b == 2:
        n[CH_SUSP] = (P[L.K_LOW] - P[L.K_HIGH]) * a1
    else:
        n[CH_SUSP] = (P[L.K_HIGH] - P[L.K_LOW]) * a1
    bl = mode[L.M_BACKLASH]
    if bl == 2:
        n[CH_BACKLASH] = -P[L.K_SMA] * P[L.ALPHA_BL]
    elif bl == 0:
        n[CH_BACKLASH] = P[L.K_SMA] * P[L.ALPHA_BL]
    else:
        n[CH_BACKLASH] = 0.0
    br = mode[L.M_TIRE]
    if br == L.TIRE_START:
        n[CH_TIRE] = 0.0
    else:
        n[CH_TIRE] = mem[L.MEM_TIRE_T0] - _tire_k(P, br) * mem[L.MEM_TIRE_A0]
    n[CH_SLOPE] = t_slope(P, u[L.U_SLOPE])


@njit
def dissipation_form(P, mode, Q):
    """Fill Q ((12 + NCH) x (12 + NCH), symmetric) so that z^T Q z, z = [x; n], is the dissipated power [W].

    The same terms as the W_diss rate of ``rhs``: the dampers B_fi (eq. 7), B_p, B_ps (eq. 10),
    B̂ (eq. 11), the suspension's (eq. 9), b_sma in contact (eqs. 15-16), b_w (eq. 18), b_t (eq. 19),
    and T_fric ω_e, T_clutch (ω_e − ω_c) in Slip, T_brake ω_w, (T_roll + T_air) ω_v.
    """
    Q[:, :] = 0.0
    gear = mode[L.M_GEAR]
    r = ratio(P, gear)
    c = np.zeros(L.NS)

    def add(Q, c, b):
        for i in range(L.NS):
            for j in range(L.NS):
                Q[i, j] += b * c[i] * c[j]

    c[L.OMEGA_CLUTCH] = 1.0
    c[L.OMEGA_P] = -1.0
    add(Q, c, springs_damping(P, mode[L.M_SPRINGS]))
    c[:] = 0.0
    Q[L.OMEGA_P, L.OMEGA_P] += P[L.B_P]
    if gear != 0:
        c[L.OMEGA_P] = 1.0
        c[L.OMEGA_DIFF] = -r
        c[L.OMEGA_B] = r
        add(Q, c, P[L.B_PS])
        c[:] = 0.0
    Q[L.OMEGA_DIFF, L.OMEGA_DIFF] += P[L.B_HAT]
    Q[L.OMEGA_B, L.OMEGA_B] += susp_damping(P, mode[L.M_SUSP])
    Q[L.OMEGA_W, L.OMEGA_W] += P[L.B_W]
    c[L.OMEGA_W] = 1.0
    c[L.OMEGA_V] = -1.0
    add(Q, c, P[L.B_T])
    c[:] = 0.0
    if mode[L.M_BACKLASH] != 1:
        c[L.OMEGA_DIFF] = 1.0
        c[L.OMEGA_W] = -1.0
        add(Q, c, P[L.B_SMA])
    o = L.NS
    # channel torque x speed: symmetric halves
    for ch, row, s in ((CH_FRIC, L.OMEGA_E, 1.0), (CH_SLIP, L.OMEGA_E, 1.0), (CH_SLIP, L.OMEGA_CLUTCH, -1.0),
                       (CH_BRAKE, L.OMEGA_W, 1.0), (CH_ROAD, L.OMEGA_V, 1.0)):
        Q[o + ch, row] += 0.5 * s
        Q[row, o + ch] += 0.5 * s


@njit
def direction_rows(P, mode, C):
    """Fill C (NDIR x 12) with the guard directions of the mode: α_springs, α_b, α_dw, α_tire,
    ω_w − ω_v (tire reversal), ω_e − ω_c (slip), and the x-part of the locked-clutch torque of eq. 4."""
    C[:, :] = 0.0
    C[DIR_ALPHA_SPRINGS, L.ALPHA_SPRINGS] = 1.0
    C[DIR_ALPHA_B, L.ALPHA_B] = 1.0
    C[DIR_ALPHA_DW, L.ALPHA_DW] = 1.0
    C[DIR_ALPHA_TIRE, L.ALPHA_TIRE] = 1.0
    C[DIR_TIRE_RATE, L.OMEGA_W] = 1.0
    C[DIR_TIRE_RATE, L.OMEGA_V] = -1.0
    C[DIR_SLIP, L.OMEGA_E] = 1.0
    C[DIR_SLIP, L.OMEGA_CLUTCH] = -1.0
    # eq. 4: T4 = ((T_e − T_fric) J_c + T_s J_e) / (J_c + J_e); the x-part of T_s J_e / (J_c + J_e)
    ks, bs, _ = _springs_coeffs(P, mode[L.M_SPRINGS])
    w = P[L.J_E] / (P[L.J_E] + P[L.J_CLUTCH])
    C[DIR_T_LOCKED, L.ALPHA_SPRINGS] = ks * w
    C[DIR_T_LOCKED, L.OMEGA_CLUTCH] = bs * w
    C[DIR_T_LOCKED, L.OMEGA_P] = -bs * w


@njit_leaf
def guard_affine(slot, u, mode, mem, n, P):
    """(direction, σ, d) of guard ``slot``: g = σ (c_dir · x) + d, or direction −1 when the guard is inactive.

    The locked-clutch guard of Close, T^max (1 + band) − |T4(x)|, is returned as direction
    DIR_T_LOCKED with σ = 0 and d = T^max (1 + band) and T4 = c_dir · x + t4_offset(u, n, P):
    the caller forms |·| itself (:func:`t4_offset`).
    """
    if slot <= L.G_SPR_HI:
        seg = mode[L.M_SPRINGS]
        if slot == L.G_SPR_LO:
            if seg == 0:
                return -1, 0.0, 0.0
            return DIR_ALPHA_SPRINGS, 1.0, -breakpoint(P, seg - 1)
        if seg == 7:
            return -1, 0.0, 0.0
        return DIR_ALPHA_SPRINGS, -1.0, breakpoint(P, seg)
    if slot <= L.G_BL_HI:
        if slot <= L.G_SUSP_HI:
            seg = mode[L.M_SUSP]
            a = P[L.ALPHA_1]
            dr = DIR_ALPHA_B
            lo_slot = L.G_SUSP_LO
        else:
            seg = mode[L.M_BACKLASH]
            a = P[L.ALPHA_BL]
            dr = DIR_ALPHA_DW
            lo_slot = L.G_BL_LO
        if slot == lo_slot:
            if seg == 0:
                return -1, 0.0, 0.0
            return dr, 1.0, (a if seg == 1 else -a)
        if seg == 2:
            return -1, 0.0, 0.0
        return dr, -1.0, (-a if seg == 0 else a)
    if slot == L.G_CLUTCH:
        cl = mode[L.M_CLUTCH]
        if cl == L.CLUTCH_SLIP:
            return DIR_SLIP, mem[L.MEM_SLIP_SIGN], 0.0
        if cl == L.CLUTCH_CLOSE:
            return DIR_T_LOCKED, 0.0, t_clutch_max(P, u[L.U_PCLUTCH]) * (1.0 + P[L.STICK_BAND])
        return -1, 0.0, 0.0
    br = mode[L.M_TIRE]
    a0 = mem[L.MEM_TIRE_A0]
    al = P[L.ALPHA_L]
    if br == L.TIRE_ONE:
        if slot == L.G_TIRE_A:
            return DIR_TIRE_RATE, 1.0, 0.0
        return -1, 0.0, 0.0
    if br == L.TIRE_THREE:
        if slot == L.G_TIRE_A:
            return DIR_TIRE_RATE, -1.0, 0.0
        return -1, 0.0, 0.0
    if br == L.TIRE_START:
        if slot == L.G_TIRE_A:
            return DIR_ALPHA_TIRE, 1.0, 0.5 * al
        return DIR_ALPHA_TIRE, -1.0, 0.5 * al
    if br == L.TIRE_TWO:
        if slot == L.G_TIRE_A:
            return DIR_ALPHA_TIRE, 1.0, al - a0
        return DIR_ALPHA_TIRE, -1.0, a0
    if slot == L.G_TIRE_A:
        return DIR_ALPHA_TIRE, 1.0, -a0
    return DIR_ALPHA_TIRE, -1.0, a0 + al


@njit_leaf
def t4_offset(n, P):
    """The part of eq. 4's locked-clutch torque that is not in c_dir · x [N m]: ((T_e − T_fric) J_c
    + (spring offset) J_e) / (J_c + J_e), from the channel torques ``n``."""
    je = P[L.J_E]
    jc = P[L.J_CLUTCH]
    return ((n[CH_TE] - n[CH_FRIC]) * jc + n[CH_SPRINGS] * je) / (jc + je)


@njit_leaf
def tire_antiderivative(P, branch, alpha, a0, t0):
    """F(α) with dF/dα = T_el (eqs. 20-22) in ``branch`` [J]: W_tire over a stretch in one branch is ΔF."""
    if branch == L.TIRE_START:
        return 0.5 * P[L.K_HYST] * alpha * alpha
    d = alpha - a0
    return 0.5 * _tire_k(P, branch) * d * d + t0 * d
