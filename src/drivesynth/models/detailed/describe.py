"""A plain description of H_M: states with units, FSMs with their states, counts."""

from __future__ import annotations

import math

from drivesynth.models.detailed import layout as L

__all__ = ["describe"]

# states of each FSM that recur once the model has left its initial state:
# the tire's Start (virgin loading) is left at the first |α_tire| > α_l/2 and
# never re-entered, so the paper's count of 6048 = 3·8·3·7·3·4 uses 4 tire states.
_TRANSIENT = {"tire": {0}}


def describe() -> dict:
    """H_M's structure as plain data: continuous states with units, FSMs with their states, the
    discrete-state count (recurring states, and including the transient tire Start), inputs with
    units and the energy accumulators [J]."""
    fsms = []
    for i, name in enumerate(L.FSM_NAMES):
        states = L.FSM_STATES[name]
        fsms.append({
            "name": name, "field": i, "n_states": len(states),
            "states": {str(k): v for k, v in states.items()},
            "transient_states": sorted(_TRANSIENT.get(name, ())),
        })
    n_all = math.prod(f["n_states"] for f in fsms)
    n_rec = math.prod(f["n_states"] - len(f["transient_states"]) for f in fsms)
    return {
        "H_M": {
            "continuous_states": L.NS,
            "discrete_states": n_rec,
            "discrete_states_including_transient": n_all,
            "states": [{"name": n, "unit": u, "description": d}
                       for n, u, d in zip(L.STATE_NAMES, L.STATE_UNITS, L.STATE_DESCRIPTIONS)],
            "fsms": fsms,
            "inputs": [{"name": n, "unit": u} for n, u in zip(L.INPUT_NAMES, L.INPUT_UNITS)],
            "energy_accumulators": ["W_in[J]", "W_diss[J]", "W_tire[J]", "W_slope[J]"],
        }
    }
