"""Consistent initial state of H_M for a scenario.

The driveline starts in its quasi-static state: every group of inertias
joined by rigid or elastic links (clutch Close, springs, gear, semi-axle,
tire) accelerates as one body under the inputs at t = 0, and each elastic
element carries the torque that this common acceleration needs, so there is
no artificial initial transient.  Links that do not transmit a fixed
kinematic relation (clutch Open or Slip, gearbox in neutral) carry their
own torque (0, or the slip torque of eq. 5) and split the chain into groups.
"""

from __future__ import annotations

import math

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.body import t_air, t_roll, t_slope
from drivesynth.models.detailed.clutch import mu_d
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.params import overall_ratios, springs_table
from drivesynth.models.detailed.wheel import t_brake_applied

__all__ = ["initial_state"]

_CLUTCH = {"open": L.CLUTCH_OPEN, "slip": L.CLUTCH_SLIP, "close": L.CLUTCH_CLOSE}


def _inverse_piecewise(bp, k, t0, torque):
    """α such that the continuous piecewise-linear characteristic gives ``torque``."""
    # characteristic value at breakpoints
    tb = np.empty(len(bp))
    for i in range(len(bp)):
        seg = i + 1
        tb[i] = t0[seg] if seg < len(t0) else None
    seg = int(np.searchsorted(tb, torque, side="left"))
    ref = bp[0] if seg == 0 else bp[seg - 1]
    return ref + (torque - t0[seg]) / k[seg], seg


def _susp_inverse(veh, torque):
    su = veh.suspension
    a1 = su.alpha_1
    tk = su.k_low * a1
    if abs(torque) <= tk:
        return torque / su.k_low, 1
    if torque > 0:
        return a1 + (torque - tk) / su.k_high, 2
    return -a1 + (torque + tk) / su.k_high, 0


def initial_state(veh, P, scen, u0):
    """The consistent initial state of H_M (see the module docstring).

    Parameters
    ----------
    veh : Vehicle
        The vehicle spec.
    P : ndarray
        The kernel's parameter vector of ``veh`` (:func:`~drivesynth.models.detailed.params.build_params`).
    scen : Scenario
        The scenario; its ``initial`` table gives gear, clutch state, speed [km/h] and omega_e [rad/s].
    u0 : ndarray, shape (NU,)
        The inputs at t = 0 (T_e [N m], t_engine [degC], T_brake [N m], slope [%], P_clutch [Pa], gear).

    Returns
    -------
    x : ndarray, shape (NX,)
        Speeds [rad/s], twists [rad], energy accumulators [J] (zero).
    mode : ndarray of int64, shape (NM,)
        The FSM states (clutch, gear, segments of the piecewise-linear links, tire branch).
    mem : ndarray, shape (NMEM,)
        FSM memory (slip direction, tire branch origin [rad, N m]).
    """
    ini = scen.initial
    gear = int(ini.gear)
    r = float(overall_ratios(veh)[gear + 1])
    clutch = _CLUTCH[ini.clutch]
    if u0[L.U_PCLUTCH] <= 0.0:
        clutch = L.CLUTCH_OPEN
    w = _node_speeds(veh, ini, gear, r, clutch)
    J, text = _inertias_and_external_torques(veh, P, u0, w)
    # links 0 clutch, 1 springs, 2 gear, 3 semi-axle, 4 tire: ratio (upstream/downstream speed)
    ratio_link = [1.0, 1.0, r, 1.0, 1.0]
    rigid = [clutch == L.CLUTCH_CLOSE, True, gear != 0, True, True]
    fixed = _fixed_link_torques(P, u0, w, clutch)
    link_t = _link_torques(J, text, ratio_link, rigid, fixed)

    x = np.zeros(L.NX)
    mode = np.zeros(L.NM, dtype=np.int64)
    mem = np.zeros(L.NMEM)
    x[L.OMEGA_E], x[L.OMEGA_CLUTCH], x[L.OMEGA_P] = w[0], w[1], w[2]
    x[L.OMEGA_DIFF], x[L.OMEGA_W], x[L.OMEGA_V] = w[3], w[4], w[5]
    _twist_links(veh, P, gear, r, link_t, x, mode, mem)
    mode[L.M_CLUTCH] = clutch
    mode[L.M_GEAR] = gear
    if clutch == L.CLUTCH_SLIP:
        mem[L.MEM_SLIP_SIGN] = math.copysign(1.0, w[0] - w[1])
    else:
        mem[L.MEM_SLIP_SIGN] = 1.0
    return x, mode, mem


def _node_speeds(veh, ini, gear, r, clutch):
    """Speeds [rad/s] of the six nodes: engine, plate, primary, diff, wheel, vehicle."""
    wv = ini.speed_kmh / 3.6 / veh.tire.R_eff
    if clutch == L.CLUTCH_CLOSE and gear != 0:
        we = r * wv
    else:
        we = ini.omega_e if ini.omega_e is not None else veh.engine.idle_speed
    if gear != 0:
        wplate = r * wv
    else:
        wplate = we if clutch == L.CLUTCH_CLOSE else we
    if clutch == L.CLUTCH_CLOSE:
        we = wplate if gear != 0 else we
        wplate = we
    return np.array([we, wplate, wplate, wv, wv, wv])


def _inertias_and_external_torques(veh, P, u0, w):
    """(J [kg m^2], external torque [N m]) of each node at the node speeds ``w`` and inputs ``u0``."""
    J = np.array([veh.engine.J_e, veh.clutch.J_clutch, veh.gearbox.J_p, P[L.J_HAT], veh.wheel.J_w, P[L.J_V]])
    text = np.array([
        u0[L.U_TE] - t_fric(P, w[0], u0[L.U_TENG]),
        0.0,
        -P[L.B_P] * w[2],
        -P[L.B_HAT] * w[3],
        -P[L.B_W] * w[4] - t_brake_applied(P, u0[L.U_TBRAKE], w[4]),
        -t_roll(P, w[5]) - t_slope(P, u0[L.U_SLOPE]) - t_air(P, w[5]),
    ])
    return J, text


def _fixed_link_torques(P, u0, w, clutch):
    """The torque [N m] of each link that is not rigid but carries its own law: the slipping clutch (eq. 5)."""
    fixed = [0.0] * 5
    if clutch == L.CLUTCH_SLIP:
        dw = w[0] - w[1]
        if dw == 0.0:
            raise InputError("initial.clutch: 'slip' needs omega_e different from the clutch plate speed; "
                             "fix: give initial.omega_e or start with clutch = 'close'")
        fixed[0] = mu_d(P, dw) * P[L.CLUTCH_CAP] * u0[L.U_PCLUTCH] * math.copysign(1.0, dw)
    return fixed


def _link_torques(J, text, ratio_link, rigid, fixed):
    """The torque [N m] each link carries when every group of rigidly joined nodes accelerates as one body.

    The chain splits at every non-rigid link into groups; each group's common acceleration follows from
    its external torques plus the fixed torques of the links at its ends, and each link inside a group
    carries what the nodes downstream of it need.
    """
    link_t = np.zeros(5)
    start = 0
    while start < 6:
        end = start
        while end < 5 and rigid[end]:
            end += 1
        # nodes start..end form a group; speed factor n_i relative to node `start`
        n = np.ones(end - start + 1)
        for i in range(start + 1, end + 1):
            n[i - start] = n[i - start - 1] / ratio_link[i - 1]
        ext = text[start:end + 1].copy()
        if start > 0:
            ext[0] += fixed[start - 1] * ratio_link[start - 1]
        if end < 5:
            ext[-1] -= fixed[end]
        jn = J[start:end + 1]
        a_ref = float(np.dot(n, ext) / np.dot(n * n, jn))
        t_in = fixed[start - 1] * ratio_link[start - 1] if start > 0 else 0.0
        for i in range(start, end):
            # torque leaving node i through link i
            t_out = t_in + text[i] - J[i] * n[i - start] * a_ref
            link_t[i] = t_out
            t_in = t_out * ratio_link[i]
        if end < 5:
            link_t[end] = fixed[end]
        start = end + 1
    return link_t


def _twist_links(veh, P, gear, r, link_t, x, mode, mem):
    """Set the twist of every elastic link (and its segment / branch) to carry its torque ``link_t`` [N m]."""
    bp, k, _, t0 = springs_table(veh)
    x[L.ALPHA_SPRINGS], mode[L.M_SPRINGS] = _inverse_piecewise(bp, k, t0, link_t[1])
    if gear != 0:
        tp = link_t[2]
        x[L.ALPHA_P] = tp / veh.gearbox.k_p
        x[L.ALPHA_B], mode[L.M_SUSP] = _susp_inverse(veh, -r * tp)
    else:
        mode[L.M_SUSP] = 1
    tsma = link_t[3]
    a = veh.semi_axle.alpha_backlash
    ksma = P[L.K_SMA]
    if tsma > 0.0:
        x[L.ALPHA_DW], mode[L.M_BACKLASH] = a + tsma / ksma, 2
    elif tsma < 0.0:
        x[L.ALPHA_DW], mode[L.M_BACKLASH] = -a + tsma / ksma, 0
    else:
        x[L.ALPHA_DW], mode[L.M_BACKLASH] = 0.0, 1
    tt = link_t[4]
    ti = veh.tire
    half = 0.5 * ti.alpha_l
    if abs(tt) <= ti.k_hyst * half:
        x[L.ALPHA_TIRE], mode[L.M_TIRE] = tt / ti.k_hyst, L.TIRE_START
    else:
        sg = 1.0 if tt > 0 else -1.0
        a0, tq0 = sg * half, sg * ti.k_hyst * half
        x[L.ALPHA_TIRE] = a0 + (tt - tq0) / ti.k_lin
        mode[L.M_TIRE] = L.TIRE_ONE if sg > 0 else L.TIRE_THREE
        mem[L.MEM_TIRE_A0], mem[L.MEM_TIRE_T0] = a0, tq0
