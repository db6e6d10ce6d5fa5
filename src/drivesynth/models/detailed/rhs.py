"""The assembled flow of H_M (Sec. 2): dx/dt = f(x, u, mode, mem).

Every torque law lives in its subsystem module; this file only wires them
together and adds the energy accumulators (x[12:16]).
"""

from drivesynth.base.jit import njit_inline
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.backlash import t_sma
from drivesynth.models.detailed.body import t_air, t_roll, t_slope
from drivesynth.models.detailed.clutch import t_clutch_locked, t_clutch_slip
from drivesynth.models.detailed.clutch_springs import springs_damping, springs_elastic, t_springs
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.gearbox import ratio
from drivesynth.models.detailed.suspension import susp_damping, t_susp
from drivesynth.models.detailed.tire import tire_elastic
from drivesynth.models.detailed.wheel import t_brake_applied

__all__ = ["clutch_torque_locked", "kinetic_energy", "potential_energy", "rhs", "springs_potential", "susp_potential"]


@njit_inline
def rhs(x, u, mode, mem, P, dx):
    """Fill ``dx`` with dx/dt of H_M (all NX components): accelerations [rad/s^2], twist rates [rad/s] and
    powers [W] at the state ``x`` (speeds [rad/s], twists [rad]) with the inputs ``u`` held (layout.py)."""
    we = x[L.OMEGA_E]
    wc = x[L.OMEGA_CLUTCH]
    wp = x[L.OMEGA_P]
    wd = x[L.OMEGA_DIFF]
    wb = x[L.OMEGA_B]
    ww = x[L.OMEGA_W]
    wv = x[L.OMEGA_V]
    te = u[L.U_TE]
    cl = mode[L.M_CLUTCH]
    seg = mode[L.M_SPRINGS]
    gear = mode[L.M_GEAR]
    r = ratio(P, gear)

    tfr = t_fric(P, we, u[L.U_TENG])                                  # Fig. 6
    dws = wc - wp
    ts = t_springs(P, seg, x[L.ALPHA_SPRINGS], dws)                   # eq. 7
    # primary axle / gear mesh (eq. 10)
    if gear != 0:
        dap = wp - r * (wd - wb)
        tp = P[L.K_P] * x[L.ALPHA_P] + P[L.B_PS] * dap
    else:
        dap = 0.0
        tp = 0.0
    bl = mode[L.M_BACKLASH]
    dwd = wd - ww
    tsma = t_sma(P, bl, x[L.ALPHA_DW], dwd)                           # eqs. 14-16
    tsu = t_susp(P, mode[L.M_SUSP], x[L.ALPHA_B], wb)                 # eq. 9
    dwt = ww - wv
    tel = tire_elastic(P, mode[L.M_TIRE], x[L.ALPHA_TIRE],
                       mem[L.MEM_TIRE_A0], mem[L.MEM_TIRE_T0])        # eqs. 20-22
    that = tel + P[L.B_T] * dwt
    trl = t_roll(P, wv)                                               # eq. 23
    tsl = t_slope(P, u[L.U_SLOPE])                                    # eq. 26
    tai = t_air(P, wv)                                                # eq. 27
    tbr = t_brake_applied(P, u[L.U_TBRAKE], ww)

    # crankshaft (eq. 2) and clutch plate (eq. 6)
    pslip = 0.0
    if cl == L.CLUTCH_CLOSE:
        acc = (te - tfr - ts) / (P[L.J_E] + P[L.J_CLUTCH])
        dx[L.OMEGA_E] = acc
        dx[L.OMEGA_CLUTCH] = acc
    elif cl == L.CLUTCH_SLIP:
        tc = t_clutch_slip(P, u[L.U_PCLUTCH], we - wc, mem[L.MEM_SLIP_SIGN])  # eq. 5
        dx[L.OMEGA_E] = (te - tfr - tc) / P[L.J_E]
        dx[L.OMEGA_CLUTCH] = (tc - ts) / P[L.J_CLUTCH]
        pslip = tc * (we - wc)
    else:
        dx[L.OMEGA_E] = (te - tfr) / P[L.J_E]
        dx[L.OMEGA_CLUTCH] = -ts / P[L.J_CLUTCH]
    dx[L.ALPHA_SPRINGS] = dws
    dx[L.OMEGA_P] = (ts - P[L.B_P] * wp - tp) / P[L.J_P]
    dx[L.ALPHA_P] = dap
    dx[L.OMEGA_DIFF] = (r * tp - P[L.B_HAT] * wd - tsma) / P[L.J_HAT]
    dx[L.ALPHA_B] = wb
    dx[L.OMEGA_B] = (-tsu - r * tp) / P[L.J_B]
    dx[L.ALPHA_DW] = dwd
    dx[L.OMEGA_W] = (tsma - tbr - that - P[L.B_W] * ww) / P[L.J_W]    # eq. 18
    dx[L.ALPHA_TIRE] = dwt                                            # eq. 19
    dx[L.OMEGA_V] = (that - trl - tsl - tai) / P[L.J_V]               # eq. 24

    # energy accumulators
    bs = springs_damping(P, seg)
    pdiss = (tfr * we + pslip + bs * dws * dws + P[L.B_P] * wp * wp
             + P[L.B_PS] * dap * dap + P[L.B_HAT] * wd * wd
             + susp_damping(P, mode[L.M_SUSP]) * wb * wb
             + P[L.B_W] * ww * ww + tbr * ww + P[L.B_T] * dwt * dwt
             + trl * wv + tai * wv)
    if bl != 1:
        pdiss += P[L.B_SMA] * dwd * dwd
    dx[L.W_IN] = te * we
    dx[L.W_DISS] = pdiss
    dx[L.W_TIRE] = tel * dwt
    dx[L.W_SLOPE] = tsl * wv


@njit_inline
def clutch_torque_locked(x, u, mode, P):
    """T_clutch of eq. 4 at state x [N m] (the torque a locked clutch must carry)."""
    tfr = t_fric(P, x[L.OMEGA_E], u[L.U_TENG])
    ts = t_springs(P, mode[L.M_SPRINGS], x[L.ALPHA_SPRINGS],
                   x[L.OMEGA_CLUTCH] - x[L.OMEGA_P])
    return t_clutch_locked(P, u[L.U_TE], tfr, ts)


@njit_inline
def potential_energy(x, mode, P):
    """Elastic energy stored in the conservative springs [J] (the tire's is in W_TIRE)."""
    e = 0.5 * P[L.K_P] * x[L.ALPHA_P] * x[L.ALPHA_P]
    # clutch springs: integral of the piecewise-linear characteristic from 0
    e += springs_potential(P, x[L.ALPHA_SPRINGS])
    e += susp_potential(P, x[L.ALPHA_B])
    a = abs(x[L.ALPHA_DW]) - P[L.ALPHA_BL]
    if a > 0.0:
        e += 0.5 * P[L.K_SMA] * a * a
    return e


@njit_inline
def springs_potential(P, alpha):
    """∫_0^α T_springs,static dα [J] for the 8-segment characteristic; ``alpha`` [rad]."""
    off = int(P[L.SPR_OFF])
    e = 0.0
    # walk from 0 to alpha through the segments
    lo = 0.0
    hi = alpha
    sgn = 1.0
    if alpha < 0.0:
        lo = alpha
        hi = 0.0
        sgn = -1.0
    for s in range(8):
        if s == 0:
            a_left = -1e30
        else:
            a_left = P[off + s - 1]
        if s == 7:
            a_right = 1e30
        else:
            a_right = P[off + s]
        a = max(lo, a_left)
        b = min(hi, a_right)
        if b > a:
            ta = springs_elastic(P, s, a)
            tb = springs_elastic(P, s, b)
            e += 0.5 * (ta + tb) * (b - a)
    return sgn * e


@njit_inline
def susp_potential(P, alpha_b):
    """Elastic energy of the engine suspensions [J] at the block angle ``alpha_b`` [rad] (eq. 9)."""
    a1 = P[L.ALPHA_1]
    kl = P[L.K_LOW]
    aa = abs(alpha_b)
    if aa <= a1:
        return 0.5 * kl * aa * aa
    d = aa - a1
    return 0.5 * kl * a1 * a1 + kl * a1 * d + 0.5 * P[L.K_HIGH] * d * d


@njit_inline
def kinetic_energy(x, P):
    """Kinetic energy of every inertia of H_M [J] at state ``x``."""
    return 0.5 * (P[L.J_E] * x[L.OMEGA_E] ** 2 + P[L.J_CLUTCH] * x[L.OMEGA_CLUTCH] ** 2
                  + P[L.J_P] * x[L.OMEGA_P] ** 2 + P[L.J_HAT] * x[L.OMEGA_DIFF] ** 2
                  + P[L.J_B] * x[L.OMEGA_B] ** 2 + P[L.J_W] * x[L.OMEGA_W] ** 2
                  + P[L.J_V] * x[L.OMEGA_V] ** 2)
