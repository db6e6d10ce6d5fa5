"""A plain description of H_M: states with units, FSMs with their states, counts."""

from __future__ import annotations

import math

from drivesynth.models.detailed import layout as L

__all__ = ["describe", "discrete_state_count"]

# states of each FSM that recur once the model has left its initial state:
# the tire's Start (virgin loading) is left at the first |α_tire| > α_l/2 and
# never re-entered, so the paper's count of 6048 = 3·8·3·7·3·4 uses 4 tire states.
_TRANSIENT = {"tire": {0}}


def discrete_state_count(n_gears: int, transient: bool = False) -> int:
    """The number of discrete states of H_M with an ``n_gears``-speed gearbox.

    The product of the FSMs' state counts (Sec. 2): clutch 3 (Open, Slip, Close, Fig. 8), clutch springs 8
    (segments, Fig. 11), suspension 3 (High1, Low, High2, Fig. 12), gearbox N + 2 (reverse, neutral and the
    N forward gears, Fig. 13), backlash 3 (Coupled-Down, Free, Coupled-Up, Fig. 14) and tire 4 (One..Four,
    Fig. 16; 5 with the transient Start): 3 * 8 * 3 * (N + 2) * 3 * 4 = 864 (N + 2), 6048 for the paper's
    five gears (1080 (N + 2) = 7560 with Start).

    Parameters
    ----------
    n_gears : int
        The number N of forward gears.
    transient : bool
        Count the tire's Start state too.

    Returns
    -------
    int
        The count.
    """
    return _count(n_gears, transient)


def _count(n_gears: int, transient: bool) -> int:
    sizes = [len(s) - (0 if transient else len(_TRANSIENT.get(name, ())))
             for name, s in L.fsm_states(n_gears).items()]
    return math.prod(sizes)


def describe(n_gears: int) -> dict:
    """H_M's structure as plain data for a vehicle with ``n_gears`` forward gears: continuous states with
    units, FSMs with their states (the gearbox's follow the gear count), the discrete-state count (recurring
    states, and including the transient tire Start; :func:`discrete_state_count`), inputs with units and the
    energy accumulators [J]."""
    fsms = []
    for i, (name, states) in enumerate(L.fsm_states(n_gears).items()):
        fsms.append({
            "name": name, "field": i, "n_states": len(states),
            "states": {str(k): v for k, v in states.items()},
            "transient_states": sorted(_TRANSIENT.get(name, ())),
        })
    return {
        "H_M": {
            "continuous_states": L.NS,
            "forward_gears": int(n_gears),
            "discrete_states": _count(n_gears, False),
            "discrete_states_including_transient": _count(n_gears, True),
            "discrete_states_formula": "3 (clutch) x 8 (clutch springs) x 3 (suspension) x (N + 2) (gearbox: R, N, "
                                       "1..N) x 3 (backlash) x 4 (tire) = 864 (N + 2)",
            "states": [{"name": n, "unit": u, "description": d}
                       for n, u, d in zip(L.STATE_NAMES, L.STATE_UNITS, L.STATE_DESCRIPTIONS)],
            "fsms": fsms,
            "inputs": [{"name": n, "unit": u} for n, u in zip(L.INPUT_NAMES, L.INPUT_UNITS)],
            "energy_accumulators": ["W_in[J]", "W_diss[J]", "W_tire[J]", "W_slope[J]"],
        }
    }
