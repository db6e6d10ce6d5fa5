"""Derived signals of a recorded H_M trace, from the same torque laws as the flow."""

import numpy as np

from drivesynth.base.jit import njit
from drivesynth.models.detailed import layout as L
from drivesynth.models.detailed.backlash import t_sma
from drivesynth.models.detailed.clutch import t_clutch_slip
from drivesynth.models.detailed.clutch_springs import t_springs
from drivesynth.models.detailed.crankshaft import t_fric
from drivesynth.models.detailed.rhs import clutch_torque_locked, kinetic_energy, potential_energy, rhs
from drivesynth.models.detailed.tire import tire_elastic

__all__ = ["DERIVED", "ND", "compute_derived"]

DERIVED = (
    ("T_fric", "N m"), ("T_clutch", "N m"), ("T_springs", "N m"), ("T_p", "N m"),
    ("T_sma", "N m"), ("T_tire", "N m"), ("v_vehicle", "m/s"), ("v_vehicle_kmh", "km/h"),
    ("a_vehicle", "m/s^2"), ("engine_speed_rpm", "rpm"), ("domega_e", "rad/s^2"),
    ("domega_clutch", "rad/s^2"), ("P_in", "W"), ("P_out", "W"), ("P_th", "W"),
    ("E_kinetic", "J"), ("E_elastic", "J"),
)
ND = len(DERIVED)


@njit
def compute_derived(P, x, mode, mem, u, out):
    """Fill ``out`` (n, ND) with the derived signals of :data:`DERIVED` (names and units) for a recorded trace.

    Parameters
    ----------
    P : ndarray
        The kernel's parameter vector.
    x, mode, mem, u : ndarray
        The recorded state, FSM states, FSM memory and inputs, one row per output instant.
    out : ndarray, shape (n, ND)
        Output: torques [N m], speeds, accelerations, powers [W] and energies [J].
    """
    n = x.shape[0]
    dx = np.empty(L.NX)
    for j in range(n):
        xj = x[j]
        mj = mode[j]
        uj = u[j]
        rhs(xj, uj, mj, mem[j], P, dx)
        tfr = t_fric(P, xj[L.OMEGA_E], uj[L.U_TENG])
        ts = t_springs(P, mj[L.M_SPRINGS], xj[L.ALPHA_SPRINGS], xj[L.OMEGA_CLUTCH] - xj[L.OMEGA_P])
        cl = mj[L.M_CLUTCH]
        if cl == L.CLUTCH_CLOSE:
            tc = clutch_torque_locked(xj, uj, mj, P)
        elif cl == L.CLUTCH_SLIP:
            tc = t_clutch_slip(P, uj[L.U_PCLUTCH], xj[L.OMEGA_E] - xj[L.OMEGA_CLUTCH], mem[j, L.MEM_SLIP_SIGN])
        else:
            tc = 0.0
        gear = mj[L.M_GEAR]
        if gear != 0:
            r = P[int(P[L.RATIO_OFF]) + gear + 1]
            tp = P[L.K_P] * xj[L.ALPHA_P] + P[L.B_PS] * (xj[L.OMEGA_P] - r * (xj[L.OMEGA_DIFF] - xj[L.OMEGA_B]))
        else:
            tp = 0.0
        tsm = t_sma(P, mj[L.M_BACKLASH], xj[L.ALPHA_DW], xj[L.OMEGA_DIFF] - xj[L.OMEGA_W])
        that = tire_elastic(P, mj[L.M_TIRE], xj[L.ALPHA_TIRE], mem[j, L.MEM_TIRE_A0], mem[j, L.MEM_TIRE_T0]) \
            + P[L.B_T] * (xj[L.OMEGA_W] - xj[L.OMEGA_V])
        we = xj[L.OMEGA_E]
        wc = xj[L.OMEGA_CLUTCH]
        out[j, 0] = tfr
        out[j, 1] = tc
        out[j, 2] = ts
        out[j, 3] = tp
        out[j, 4] = tsm
        out[j, 5] = that
        out[j, 6] = xj[L.OMEGA_V] * P[L.R_EFF]
        out[j, 7] = xj[L.OMEGA_V] * P[L.R_EFF] * 3.6
        out[j, 8] = dx[L.OMEGA_V] * P[L.R_EFF]
        out[j, 9] = we * 30.0 / np.pi
        out[j, 10] = dx[L.OMEGA_E]
        out[j, 11] = dx[L.OMEGA_CLUTCH]
        # clutch power balance, eq. 28 / Fig. 19
        pin = (uj[L.U_TE] - tfr) * we
        pout = P[L.J_E] * dx[L.OMEGA_E] * we + P[L.J_CLUTCH] * dx[L.OMEGA_CLUTCH] * wc + ts * wc
        out[j, 12] = pin
        out[j, 13] = pout
        out[j, 14] = tc * (we - wc) if cl == L.CLUTCH_SLIP else 0.0
        out[j, 15] = kinetic_energy(xj, P)
        out[j, 16] = potential_energy(xj, mj, P)
