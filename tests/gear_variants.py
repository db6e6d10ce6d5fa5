"""Variants of the default car with 4-, 6- and 8-speed gearboxes, shared by the spec and simulator tests."""

from __future__ import annotations

from drivesynth.spec import Vehicle, default_vehicle_path, load_vehicle

DEFAULT = load_vehicle(default_vehicle_path())

#: forward gear ratios of 4-, 6- and 8-speed variants of the default car (input / output speed)
RATIOS = {
    4: [3.25, 1.81, 1.21, 0.86],
    6: [3.25, 1.95, 1.35, 1.03, 0.83, 0.69],
    8: [4.70, 3.14, 2.11, 1.67, 1.29, 1.00, 0.84, 0.67],
}


def variant(n: int) -> Vehicle:
    """The default car with an ``n``-speed gearbox (:data:`RATIOS`)."""
    d = DEFAULT.model_dump(mode="json")
    d["gearbox"]["ratios"] = RATIOS[n]
    d["meta"]["name"] = f"default_{n}speed"
    return Vehicle.from_dict(d, source=f"<{n}-speed variant>")
