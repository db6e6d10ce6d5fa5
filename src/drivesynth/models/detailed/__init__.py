"""H_M, the detailed hybrid model of Sec. 2 (one module per subsystem)."""

from drivesynth.models.detailed import layout
from drivesynth.models.detailed.describe import describe

__all__ = ["layout", "describe"]
