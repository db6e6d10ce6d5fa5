"""SimulationResult: traces, discrete states, events and the physics checks of one run."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drivesynth.base.errors import InputError
from drivesynth.base.io import atomic_write
from drivesynth.models.detailed import layout as L
from drivesynth.sim.derived import DERIVED

__all__ = ["FSM_COLUMNS", "ClutchPowerCheck", "EnergyCheck", "SimulationResult"]

FSM_COLUMNS = L.FSM_NAMES


@dataclass
class EnergyCheck:
    """Whole-driveline energy balance: W_in = ΔE_kin + ΔE_el + W_tire + W_slope + W_diss + W_reset."""

    w_in: float
    d_kinetic: float
    d_elastic: float
    w_tire: float
    w_slope: float
    w_diss: float
    w_reset: float
    residual: float
    relative: float

    def as_dict(self):
        """The check as a plain dict [J]."""
        return dict(self.__dict__)


@dataclass
class ClutchPowerCheck:
    """Eq. 28 / Fig. 19: P_in - P_out = P_th (slip loss), integrated over the run per clutch state."""

    residual_rel: float          # ∫|P_in - P_out - P_th| dt / ∫|P_in| dt
    slip_loss_J: float           # ∫ P_th dt  (>= 0)
    min_slip_power_W: float      # min P_th (must be >= 0)
    by_state: dict = field(default_factory=dict)

    def as_dict(self):
        """The check as a plain dict."""
        return dict(self.__dict__)


@dataclass
class SimulationResult:
    """One run: the output trace (SI units, see :meth:`columns`), the discrete states, the event log,
    the counters of the integrator and the physics checks.

    ``result["name"]`` gives a column by name: ``time`` [s], a state of ``L.STATE_NAMES``, a derived
    signal of :data:`~drivesynth.sim.derived.DERIVED`, an FSM of ``L.FSM_NAMES`` or an input of
    ``L.INPUT_NAMES``.
    """

    model: str                   # "H_M" (or "H_m")
    method: str                  # "fast" or "reference"
    scenario: str
    vehicle: str
    vehicle_hash: str
    t: np.ndarray
    x: np.ndarray                # (n, NX): 12 states + energy accumulators
    modes: np.ndarray            # (n, NM) int
    mem: np.ndarray              # (n, NMEM)
    u: np.ndarray                # (n, NU) inputs applied
    derived: np.ndarray          # (n, ND)
    events: np.ndarray           # (n_ev, 5): t, fsm, from, to, value
    counters: dict
    energy: EnergyCheck
    clutch_power: ClutchPowerCheck
    u_command: np.ndarray | None = None   # controller command per sample (closed loop)
    wall_time_s: float = float("nan")
    n_gears: int | None = None   # forward gears of the vehicle simulated (its gearbox FSM: -1, 0, 1..N)

    # -- access --------------------------------------------------------------
    state_names = L.STATE_NAMES

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.t
        if name in L.STATE_NAMES:
            return self.x[:, L.STATE_NAMES.index(name)]
        names = [d[0] for d in DERIVED]
        if name in names:
            return self.derived[:, names.index(name)]
        if name in L.FSM_NAMES:
            return self.modes[:, L.FSM_NAMES.index(name)]
        if name in L.INPUT_NAMES:
            return self.u[:, L.INPUT_NAMES.index(name)]
        raise KeyError(name)

    @property
    def chatter(self) -> bool:
        """Whether any sample froze a chattering FSM."""
        return self.counters["chatter_samples"] > 0

    @property
    def ok(self) -> bool:
        """Whether the integrator finished the run (status "ok")."""
        return self.counters["status"] == "ok"

    def columns(self):
        """(name, unit, array) for every exported column, in order."""
        cols = [("time", "s", self.t)]
        for i, (n, un) in enumerate(zip(L.STATE_NAMES, L.STATE_UNITS)):
            cols.append((n, un, self.x[:, i]))
        for i, n in enumerate(L.FSM_NAMES):
            cols.append((n, "", self.modes[:, i].astype(np.int64)))
        for i, (n, un) in enumerate(zip(L.INPUT_NAMES, L.INPUT_UNITS)):
            if n == "gear":
                n = "gear_lever"
            cols.append((n, un, self.u[:, i]))
        for i, (n, un) in enumerate(DERIVED):
            cols.append((n, un, self.derived[:, i]))
        return cols

    def to_dataframe(self):
        """The columns as a pandas DataFrame, headers ``name[unit]``."""
        import pandas as pd  # pandas, a heavy import only the exports need: loaded on first use

        data = {}
        for n, un, a in self.columns():
            data[f"{n}[{un}]" if un else n] = a
        return pd.DataFrame(data)

    def events_table(self):
        """List of dicts: time, fsm, from, to, and the value (impact speed for backlash)."""
        rows = []
        for t, f, a, b, v in self.events:
            f = int(f)
            name = L.FSM_NAMES[f]
            rows.append({"time": float(t), "fsm": name, "from": L.state_name(name, int(a)),
                         "to": L.state_name(name, int(b)), "from_id": int(a), "to_id": int(b),
                         "value": float(v)})
        return rows

    def backlash_contacts(self):
        """Events where the backlash leaves Free: (time, side, impact speed ω_diff - ω_w)."""
        out = []
        for t, f, a, b, v in self.events:
            if int(f) == L.M_BACKLASH and int(a) == 1:
                out.append((float(t), int(b), float(v)))
        return out

    # -- export --------------------------------------------------------------
    def to_csv(self, path):
        """Write the columns to CSV at ``path`` (atomically; its folder must exist)."""
        df = self.to_dataframe()
        _write_out(path, lambda p: df.to_csv(p, index=False, float_format="%.10g"))

    def to_mat(self, path):
        """Write the columns, the events and the units to a MATLAB .mat file at ``path`` (atomically)."""
        import scipy.io

        data = {}
        for n, _un, a in self.columns():
            data[n] = np.asarray(a)
        data["events"] = self.events
        data["units"] = np.array([f"{n}[{un}]" for n, un, _ in self.columns()], dtype=object)
        _write_out(path, lambda p: scipy.io.savemat(p, data, do_compression=True), suffix=".mat")

    def events_to_csv(self, path):
        """Write :meth:`events_table` to CSV at ``path`` (atomically)."""
        import pandas as pd

        rows = self.events_table()
        df = pd.DataFrame(rows, columns=["time", "fsm", "from", "to", "from_id", "to_id", "value"])
        df = df.rename(columns={"time": "time[s]", "value": "value"})
        _write_out(path, lambda p: df.to_csv(p, index=False, float_format="%.12g"))

    def summary(self) -> dict:
        """The run's metadata, counters and checks as plain data (duration [s], wall time [s])."""
        return {
            "model": self.model, "method": self.method, "scenario": self.scenario,
            "vehicle": self.vehicle, "vehicle_hash": self.vehicle_hash,
            "duration_s": float(self.t[-1]), "n_output": int(self.t.size),
            "n_events": int(self.events.shape[0]), "counters": self.counters,
            "energy": self.energy.as_dict(), "clutch_power": self.clutch_power.as_dict(),
            "wall_time_s": self.wall_time_s,
        }


def _write_out(path, writer, suffix=None):
    """Write an output file atomically (:func:`drivesynth.base.io.atomic_write`); its folder must exist."""
    path = Path(path)
    if not path.parent.exists():
        raise InputError(f"--out {path}: folder {path.parent} does not exist; fix: create it or choose another path")
    atomic_write(path, writer, suffix=suffix)
