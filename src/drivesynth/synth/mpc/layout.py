"""The names of the MPC design: its kind, its files, its reference signal and the log's statuses."""

from __future__ import annotations

from pathlib import Path

__all__ = ["DEFAULT_OUT_REL", "DEFAULT_SETTINGS_REL", "GAP_STATUS", "KIND", "REF_NAMES"]

KIND = "mpc"
DEFAULT_SETTINGS_REL = Path("controllers") / "settings" / "mpc.toml"
DEFAULT_OUT_REL = Path("controllers") / "gains" / "mpc_default.json"
#: the reference signal the controller reads
REF_NAMES = ("T_e_demand",)
#: history() status of a sample run by the backlash traverse law (no QP)
GAP_STATUS = "gap traverse"
