"""H_m, the reduced hybrid model of Sec. 4: its parameters (``reduction``), its flow, guards and resets
(``hybrid``) and its state layout (``layout``).

H_m is derived from H_M for a vehicle by :func:`drivesynth.reduction.reduce` (the b_i identification
simulates H_M, so it sits above the simulator), simulated by :mod:`drivesynth.sim.reduced` and compared
with H_M by :mod:`drivesynth.verify.agreement`.  See the last section of docs/model.md.
"""

from drivesynth.models.reduced import layout
from drivesynth.models.reduced.reduction import DampingFit, GearModel, ReducedModel

__all__ = ["DampingFit", "GearModel", "ReducedModel", "layout"]
