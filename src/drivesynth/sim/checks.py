"""The physics checks of every run: the energy balance and the clutch power balance of eq. 28."""

from __future__ import annotations

import numpy as np

from drivesynth.models.detailed import layout as L
from drivesynth.sim.derived import DERIVED
from drivesynth.sim.result import ClutchPowerCheck, EnergyCheck

__all__ = ["clutch_power_check", "energy_check"]


def energy_check(x, der, mem) -> EnergyCheck:
    """The whole-driveline energy balance of a run [J] (docs/model.md, "Physics checks").

    W_in = ΔE_kin + ΔE_el + W_tire + W_slope + W_diss + W_reset between the first and the last
    output row; the residual is also given relative to the larger side.

    Parameters
    ----------
    x : ndarray, shape (n, NX)
        The state trace in H_M's layout (energy accumulators W_* in J).
    der : ndarray, shape (n, ND)
        The derived signals (E_kinetic, E_elastic [J]).
    mem : ndarray, shape (n, NMEM)
        The FSM memory trace (W_reset [J]).
    """
    names = [d[0] for d in DERIVED]
    ek = der[:, names.index("E_kinetic")]
    ee = der[:, names.index("E_elastic")]
    w_in = x[-1, L.W_IN] - x[0, L.W_IN]
    dk = ek[-1] - ek[0]
    de = ee[-1] - ee[0]
    wt = x[-1, L.W_TIRE] - x[0, L.W_TIRE]
    ws = x[-1, L.W_SLOPE] - x[0, L.W_SLOPE]
    wd = x[-1, L.W_DISS] - x[0, L.W_DISS]
    wr = mem[-1, L.MEM_W_RESET] - mem[0, L.MEM_W_RESET]
    res = w_in - (dk + de + wt + ws + wd + wr)
    scale = max(abs(w_in), abs(dk) + abs(de) + abs(wt) + abs(ws) + abs(wd) + abs(wr), 1e-12)
    return EnergyCheck(float(w_in), float(dk), float(de), float(wt), float(ws), float(wd), float(wr),
                       float(res), float(abs(res) / scale))


def clutch_power_check(t, der, modes) -> ClutchPowerCheck:
    """The clutch power balance of eq. 28 / Fig. 19 over a run: P_in - P_out = P_th [W], per clutch state.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Output instants [s].
    der : ndarray, shape (n, ND)
        The derived signals (P_in, P_out, P_th [W]).
    modes : ndarray, shape (n, NM)
        The FSM trace (the clutch state).
    """
    names = [d[0] for d in DERIVED]
    pin = der[:, names.index("P_in")]
    pout = der[:, names.index("P_out")]
    pth = der[:, names.index("P_th")]
    res = pin - pout - pth
    denom = max(float(np.trapezoid(np.abs(pin), t)), 1e-12)
    by = {}
    cl = modes[:, L.M_CLUTCH]
    for sid, name in L.CLUTCH_STATES.items():
        m = cl == sid
        if m.any():
            by[name] = {"time_s": float(m.sum() * (t[1] - t[0]) if t.size > 1 else 0.0),
                        "max_abs_residual_W": float(np.max(np.abs(res[m]))),
                        "mean_P_th_W": float(np.mean(pth[m]))}
    return ClutchPowerCheck(
        residual_rel=float(np.trapezoid(np.abs(res), t) / denom),
        slip_loss_J=float(np.trapezoid(pth, t)),
        min_slip_power_W=float(pth.min()) if pth.size else 0.0,
        by_state=by)
