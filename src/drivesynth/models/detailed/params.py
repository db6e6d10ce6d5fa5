"""Flatten a validated :class:`~drivesynth.spec.vehicle.Vehicle` into the kernel's ``P`` array."""

from __future__ import annotations

import math

import numpy as np

from drivesynth.models.detailed import layout as L

__all__ = ["V_EPS_DEFAULT", "build_params", "clutch_cap", "default_atol", "overall_ratios", "springs_characteristic",
           "springs_table"]

V_EPS_DEFAULT = 0.05  # rad/s at the wheel (0.05 km/h): regularisation of Coulomb terms


def clutch_cap(veh) -> float:
    """n_s (2π/3)(R_ext³ - R_int³): torque per (Pa x friction coefficient) [N m/Pa] (eq. 3)."""
    c = veh.clutch
    return c.n_s * (2.0 * math.pi / 3.0) * (c.R_ext ** 3 - c.R_int ** 3)


def overall_ratios(veh) -> np.ndarray:
    """Overall ratios r = τ_i τ_diff (input / output speed) for gears -1 (reverse, < 0), 0 (neutral, 0), 1..N
    (N + 2 entries, index gear + 1)."""
    gb = veh.gearbox
    r = [-gb.reverse_ratio * gb.tau_diff, 0.0] + [g * gb.tau_diff for g in gb.ratios]
    return np.array(r, dtype=np.float64)


def springs_table(veh):
    """(breakpoints[7] [rad], stiffness[8] [N m/rad], damping[8] [N m s/rad], T^i[8] [N m]) with T^i the
    characteristic at α_0^i."""
    cs = veh.clutch_springs
    bp = np.asarray(cs.breakpoints, dtype=float)
    k = np.asarray(cs.stiffness, dtype=float)
    b = np.asarray(cs.damping, dtype=float)
    # static characteristic T(α) continuous, T(0) = 0; value at each breakpoint
    tb = np.empty(7)
    # integrate slopes from 0 outwards
    nodes = np.concatenate([bp, [0.0]])
    order = np.argsort(nodes)
    nodes = nodes[order]

    def seg_of(a):
        return int(np.searchsorted(bp, a, side="right")) if a not in bp else int(np.searchsorted(bp, a))

    def char(a):
        # ∫_0^a slope(s) ds
        if a == 0.0:
            return 0.0
        lo, hi, sg = (0.0, a, 1.0) if a > 0 else (a, 0.0, -1.0)
        edges = np.concatenate([[-np.inf], bp, [np.inf]])
        tot = 0.0
        for s in range(8):
            x0 = max(lo, edges[s])
            x1 = min(hi, edges[s + 1])
            if x1 > x0:
                tot += k[s] * (x1 - x0)
        return sg * tot

    for i in range(7):
        tb[i] = char(bp[i])
    t0 = np.empty(8)
    t0[0] = tb[0]           # segment 0 is referenced at its right breakpoint bp[0]
    for s in range(1, 8):
        t0[s] = tb[s - 1]   # segment s referenced at its left breakpoint bp[s-1]
    return bp, k, b, t0


def springs_characteristic(veh, alpha):
    """Static clutch-spring torque T_springs(α) [N m] (Fig. 10), vectorised."""
    bp, k, _, t0 = springs_table(veh)
    a = np.asarray(alpha, dtype=float)
    seg = np.searchsorted(bp, a, side="left")
    ref = np.where(seg == 0, bp[0], bp[np.maximum(seg - 1, 0)])
    return k[seg] * (a - ref) + t0[seg]


def build_params(veh, v_eps: float = V_EPS_DEFAULT) -> np.ndarray:
    """The kernel's parameter vector ``P`` for ``veh`` (contiguous float64): the scalars of layout.py in SI
    units, then the friction, μ_d, clutch-spring and ratio tables at the offsets stored in ``P``; ``v_eps`` is
    the regularisation speed of the Coulomb terms (rolling resistance, brake) [rad/s]."""
    e, c, gb, sa, w, ti, bo, su = (veh.engine, veh.clutch, veh.gearbox, veh.semi_axle,
                                   veh.wheel, veh.tire, veh.body, veh.suspension)
    P = np.zeros(L.NSCALAR)
    P[L.J_E] = e.J_e
    P[L.J_CLUTCH] = c.J_clutch
    P[L.CLUTCH_CAP] = clutch_cap(veh)
    P[L.MU_S] = c.mu_s
    P[L.STICK_BAND] = c.stick_band
    P[L.J_P] = gb.J_p
    P[L.K_P] = gb.k_p
    P[L.B_P] = gb.B_p
    P[L.B_PS] = gb.B_ps
    P[L.J_HAT] = gb.J_s * gb.tau_diff ** 2 + gb.J_d      # eq. 11, input/output ratio convention
    P[L.B_HAT] = gb.B_s * gb.tau_diff ** 2 + gb.B_d
    P[L.J_B] = su.J_b
    P[L.K_LOW] = su.k_low
    P[L.K_HIGH] = su.k_high
    P[L.ALPHA_1] = su.alpha_1
    P[L.B_LOW] = su.B_low
    P[L.B_HIGH] = su.B_high
    P[L.K_SMA] = 4.0 * sa.k_l * sa.k_r / (sa.k_l + sa.k_r)  # eq. 13
    P[L.B_SMA] = sa.b_sma
    P[L.ALPHA_BL] = sa.alpha_backlash
    P[L.J_W] = w.J_w
    P[L.B_W] = w.b_w
    P[L.K_LIN] = ti.k_lin
    P[L.K_HYST] = ti.k_hyst
    P[L.ALPHA_L] = ti.alpha_l
    P[L.B_T] = ti.b_t
    P[L.R_EFF] = ti.R_eff
    P[L.J_V] = bo.M_v * ti.R_eff ** 2                    # eq. 25
    P[L.M_V] = bo.M_v
    P[L.G_ACC] = bo.g
    P[L.AIR_COEF] = 0.5 * bo.rho * bo.C_x * bo.A * ti.R_eff ** 3   # eq. 27
    P[L.T_ROLL] = bo.c_roll * bo.M_v * bo.g * ti.R_eff
    P[L.V_EPS] = v_eps

    tables = []
    off = L.NSCALAR

    def put(arr):
        nonlocal off
        a = np.asarray(arr, dtype=float).ravel()
        tables.append(a)
        start = off
        off += a.size
        return start

    fs = np.asarray(e.friction_speed, float)
    ft = np.asarray(e.friction_temperature, float)
    fq = np.asarray(e.friction_torque, float)
    P[L.FR_NW] = fs.size
    P[L.FR_NT] = ft.size
    P[L.FR_OFF] = put(fs)
    put(ft)
    put(fq)
    ms = np.asarray(c.mu_d_slip_speed, float)
    P[L.MU_N] = ms.size
    P[L.MU_OFF] = put(ms)
    put(np.asarray(c.mu_d, float))
    bp, k, b, t0 = springs_table(veh)
    P[L.SPR_OFF] = put(bp)
    put(k)
    put(b)
    put(t0)
    P[L.RATIO_OFF] = put(overall_ratios(veh))
    return np.ascontiguousarray(np.concatenate([P] + tables))


def default_atol(veh, torque_tol: float = 1e-3, speed_tol: float = 1e-5) -> np.ndarray:
    """Absolute tolerances of the physical states: speeds ``speed_tol`` [rad/s], each twist the angle [rad]
    that moves its element's torque by ``torque_tol`` [N m] (torque_tol / stiffness; the clutch springs 20 x
    tighter)."""
    atol = np.full(L.NS, speed_tol)
    kspr = min(veh.clutch_springs.stiffness)
    atol[L.ALPHA_SPRINGS] = torque_tol / max(kspr, 1e-9) * 0.05
    atol[L.ALPHA_P] = torque_tol / veh.gearbox.k_p
    atol[L.ALPHA_B] = torque_tol / veh.suspension.k_high
    ksma = 4.0 * veh.semi_axle.k_l * veh.semi_axle.k_r / (veh.semi_axle.k_l + veh.semi_axle.k_r)
    atol[L.ALPHA_DW] = torque_tol / ksma
    atol[L.ALPHA_TIRE] = torque_tol / veh.tire.k_hyst
    return atol
