"""What every runner shares: the sampled input schedule and the counters of a finished run."""

from __future__ import annotations

import numpy as np

from drivesynth.models.detailed import layout as L
from drivesynth.sim import kernel as K

__all__ = ["MAX_EVENTS", "STATUS", "input_schedule", "run_counters"]

MAX_EVENTS = 50000
STATUS = {0: "ok", 1: "too many steps in one sample", 2: "non-finite state", 3: "step size underflow"}


def input_schedule(scenario) -> np.ndarray:
    """(n_samples, NU) array of the scheduled inputs, sample k held over [k dt, (k+1) dt)."""
    n = int(round(scenario.scenario.duration / scenario.scenario.dt))
    s = scenario.sample_inputs(n)
    u = np.empty((n, L.NU))
    for i, name in enumerate(L.INPUT_NAMES):
        u[:, i] = s[name]
    return u


def run_counters(run, n_out, repairs=True) -> dict:
    """The counters of a finished run (kernel or event driver): status, steps, events, chatter."""
    status = STATUS.get(int(run.cnt[K.C_STATUS]), "unknown")
    if n_out < run.out_x.shape[0] and status == "ok":
        status = "incomplete"
    return {
        "status": status,
        "accepted_steps": int(run.cnt[K.C_STEPS]),
        "rejected_steps": int(run.cnt[K.C_REJECT]),
        "rhs_evaluations": int(run.cnt[K.C_RHS]),
        "events": int(run.cnt[K.C_NEV]),
        "event_log_overflow": bool(run.cnt[K.C_OVERFLOW]),
        "mode_repairs": int(run.cnt[K.C_REPAIRS]) if repairs else 0,
        "chatter_samples": int(run.cnt[K.C_CHATTER]),
        "first_chatter": ({"time": float(run.work[K.W_FIRST_CHATTER_T]),
                           "fsm": L.FSM_NAMES[int(run.cnt[K.C_FIRST_CHATTER_FSM])]}
                          if run.cnt[K.C_CHATTER] else None),
    }
