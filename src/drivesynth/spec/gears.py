"""The gears of a vehicle: how many, their names, and the checks of gears and per-gear lists against them.

A vehicle has N forward gears (``gearbox.ratios``, gear 1 first, N >= 1), a reverse gear (-1) and
neutral (0).  Everything that is stated per gear follows the spec's N: the gearbox FSM of H_M (N + 2
states, Fig. 13), H_m's closed-clutch systems (one per forward gear and one for reverse), the gear
slots of a gear-scheduled controller (-1, 0, 1..N: N + 2 slots, slot index gear + 1) and the per-gear
lists of the design settings and of the damper (one value for every gear, or one per forward gear).

The checks raise the one-line :class:`~drivesynth.base.errors.SpecError` naming the file, the key, the
vehicle's gear count and the fix.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from drivesynth.base.errors import SpecError
from drivesynth.spec.common import spec_error

__all__ = ["check_gear", "check_gears", "check_per_gear", "forward_gears", "gear_name", "gear_range",
           "gear_slots", "n_slots", "per_gear_value"]


def forward_gears(n_gears: int) -> tuple[int, ...]:
    """The forward gears 1..``n_gears``."""
    return tuple(range(1, int(n_gears) + 1))


def gear_slots(n_gears: int) -> tuple[int, ...]:
    """The gear slots of a gear-scheduled law: -1 (reverse), 0 (neutral), 1..``n_gears``; slot index gear + 1."""
    return tuple(range(-1, int(n_gears) + 1))


def n_slots(n_gears: int) -> int:
    """The number of gear slots, ``n_gears`` + 2 (reverse, neutral and the forward gears)."""
    return int(n_gears) + 2


def gear_range(n_gears: int) -> str:
    """The forward gears as the messages write them: ``1..6`` (``1`` for a single gear)."""
    return "1" if int(n_gears) == 1 else f"1..{int(n_gears)}"


def gear_name(gear: int) -> str:
    """The gearbox FSM's name of a gear: ``Reverse``, ``Neutral``, ``1st``, ``2nd``, ``3rd``, ``4th`` ..."""
    g = int(gear)
    if g == -1:
        return "Reverse"
    if g == 0:
        return "Neutral"
    suffix = "th" if 10 <= g % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(g % 10, "th")
    return f"{g}{suffix}"


def _vehicle_gears(vehicle) -> tuple[str, int]:
    """(the vehicle's name, its number of forward gears)."""
    return vehicle.meta.name, len(vehicle.gearbox.ratios)


def check_gear(gear: int, vehicle, file: str, key: str, *, forward_only: bool = False) -> None:
    """A gear of a spec against the vehicle's gearbox.

    Parameters
    ----------
    gear : int
        The gear (-1 reverse, 0 neutral, 1..N).
    vehicle : Vehicle
        The vehicle (its ``gearbox.ratios`` give N).
    file, key : str
        The file and the dotted key the message names.
    forward_only : bool
        Only the forward gears 1..N are allowed (a design per forward gear).

    Raises
    ------
    SpecError
        One line naming the key, the vehicle's gear count and the fix.
    """
    name, n = _vehicle_gears(vehicle)
    g = int(gear)
    lo = 1 if forward_only else -1
    if lo <= g <= n:
        return
    allowed = f"a forward gear {gear_range(n)}" if forward_only else f"-1 (reverse), 0 (neutral) or {gear_range(n)}"
    if g > n:
        what = f"gear {g} is beyond the top gear of vehicle {name} ({n} forward gears)"
    else:
        what = f"gear {g} is not {'a forward gear' if forward_only else 'a gear'} of vehicle {name}"
    raise spec_error(file, key, what, g, f"give {allowed}")


def check_gears(gears: Sequence[int], vehicle, file: str, key: str, *, forward_only: bool = False) -> None:
    """Every gear of a list (:func:`check_gear`); the message names the list entry ``key[i]``."""
    for i, g in enumerate(gears):
        check_gear(g, vehicle, file, f"{key}[{i}]", forward_only=forward_only)


def check_per_gear(value: Any, vehicle, file: str, key: str, what: str = "value") -> None:
    """A per-gear setting: one value for every gear, or a list with one per forward gear of the vehicle.

    Parameters
    ----------
    value : float or sequence
        The setting as validated (a number, or a list / tuple of numbers).
    vehicle : Vehicle
        The vehicle designed for.
    file, key : str
        The file and the dotted key the message names.
    what : str
        What one entry is, for the fix (``"value"``, ``"gain"``, ``"weight"``).

    Raises
    ------
    SpecError
        When a list does not have one entry per forward gear: one line naming the key, the vehicle's
        gear count and the fix.
    """
    if not isinstance(value, (list, tuple)):
        return
    name, n = _vehicle_gears(vehicle)
    if len(value) == n:
        return
    raise spec_error(file, key, f"lists {len(value)} {what}s, and vehicle {name} has {n} forward gears", list(value),
                     f"give one {what} for every gear, or {n}: one per forward gear {gear_range(n)}")


def per_gear_value(value: Any, gear: int) -> float:
    """The entry of forward gear ``gear`` (1..N) of a per-gear setting (a number applies to every gear).

    Raises
    ------
    SpecError
        When a list has no entry for ``gear`` (the setting was not checked against the vehicle).
    """
    if not isinstance(value, (list, tuple)):
        return float(value)
    g = int(gear)
    if not 1 <= g <= len(value):
        raise SpecError(f"per-gear setting: no entry for gear {g} in a list of {len(value)}; fix: give one value "
                        "for every gear, or one per forward gear of the vehicle")
    return float(value[g - 1])
