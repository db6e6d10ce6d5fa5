"""Settings tables shared by more than one design kind."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from drivesynth.spec.common import Num, Pos, SpecModel

__all__ = ["TipOutReserveSettings"]


class TipOutReserveSettings(SpecModel):
    """The tip-out torque reserve of a ``[limits]`` table (LQR and MPC settings alike; see
    :func:`drivesynth.sim.controllers.tip_out_reserve`)."""

    tip_out_reserve: Annotated[Num, Field(ge=0)] = Field(
        default=0.0, description="the torque reserve above the floor after a tip-out, in N m at the wheel")
    tip_out_reserve_time: Pos = Field(default=0.3, description="the fade-out time constant of the reserve in s")
