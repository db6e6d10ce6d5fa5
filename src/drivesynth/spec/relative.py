"""Numbers stated relative to the vehicle: ``{ of_P_max = f }``, ``{ of_idle = f }``, ``{ of_full_load = f }``.

Some numbers of a scenario, a campaign's damper and a plan's design settings are properties of the car
rather than of the manoeuvre: "the clutch fully engaged" is the clutch's full pressure, "the engine at
idle" its idle speed, "the engine's torque limit" the peak of its full-load curve.  Written in SI units
they hold one car's numbers; written as a fraction of the vehicle's own number they follow the car:

* ``{ of_P_max = f }``: f times the clutch's full pressure ``clutch.P_max`` (Pa);
* ``{ of_idle = f }``: f times the engine's idle speed ``engine.idle_speed`` (rad/s);
* ``{ of_M_v = f }``: f times the vehicle's mass ``body.M_v`` (kg; a plan's design mass);
* ``{ of_full_load = f }``: f times the peak of the full-load curve, the largest entry of
  ``engine.full_load_torque`` (N m): one number, not the curve at the operating speed, so that a torque
  limit or demand stays a constant of the manoeuvre.

A field takes the relative form only where its annotation says so (:func:`relative`); anywhere else
``{ of_... = f }`` is a one-line error naming the key (:class:`RelativeAware`).  A table of values
(a scenario's input time table) gives the fractions in place of ``value``:
``{ t = [...], of_P_max = [...] }``.

Resolution happens in one place, :func:`resolve`: a validated spec with relative forms becomes the same
spec with plain SI numbers, against one vehicle (a campaign's, the ``--vehicle`` of ``simulate`` or
``design``).  The number is ``f`` times the vehicle's number, computed on the two decimal numbers as
written and rounded once to the nearest float (:func:`scaled`): 0.45 of 165822.0 Pa is 74619.9 Pa,
as written by hand, where the float product gives 74619.90000000001; a fraction 1.0 is the vehicle's
number itself.
"""

from __future__ import annotations

import decimal
import difflib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, ClassVar, TypeVar

from pydantic import BaseModel, Discriminator, Field, Tag, model_validator

from drivesynth.spec.common import NonNeg, Num, SpecDocument, SpecModel, problem
from drivesynth.spec.messages import _submodels, validate_model

if TYPE_CHECKING:  # pragma: no cover
    from drivesynth.spec.vehicle import Vehicle

__all__ = [
    "PREFIX",
    "REFERENCES",
    "OfFullLoad",
    "OfIdle",
    "OfMass",
    "OfPMax",
    "Reference",
    "Relative",
    "RelativeAware",
    "check_relative_keys",
    "has_relative",
    "reference_value",
    "relative",
    "resolve",
    "resolve_tree",
    "scaled",
]

#: Every relative key starts with this; a table key of this form is a relative form.
PREFIX = "of_"


@dataclass(frozen=True)
class Reference:
    """What a relative key refers to: its vehicle key, meaning, unit and how to read it off a vehicle."""

    key: str
    vehicle_key: str
    what: str
    unit: str
    get: Callable[[Any], float]


REFERENCES: dict[str, Reference] = {
    "of_P_max": Reference("of_P_max", "clutch.P_max", "the clutch's full pressure", "Pa",
                          lambda v: float(v.clutch.P_max)),
    "of_idle": Reference("of_idle", "engine.idle_speed", "the engine's idle speed", "rad/s",
                         lambda v: float(v.engine.idle_speed)),
    "of_M_v": Reference("of_M_v", "body.M_v", "the vehicle's mass", "kg", lambda v: float(v.body.M_v)),
    "of_full_load": Reference("of_full_load", "max(engine.full_load_torque)",
                              "the peak of the engine's full-load curve", "N m",
                              lambda v: float(max(v.engine.full_load_torque))),
}


def reference_value(key: str, vehicle: Vehicle) -> float:
    """The vehicle's number a relative key refers to.

    Parameters
    ----------
    key : str
        A key of :data:`REFERENCES`.
    vehicle : Vehicle
        The vehicle.

    Returns
    -------
    float
        clutch.P_max in Pa, engine.idle_speed in rad/s or the largest engine.full_load_torque in N m.
    """
    return REFERENCES[key].get(vehicle)


def scaled(fraction: float, reference: float) -> float:
    """``fraction`` times ``reference``, as decimal numbers written out, rounded once to the nearest float.

    Parameters
    ----------
    fraction : float
        The fraction (as read from the file).
    reference : float
        The vehicle's number.

    Returns
    -------
    float
        The product of the shortest decimal forms of the two (exact), rounded to the nearest float:
        what a hand calculation from the numbers in the files gives (``scaled(1.0, x) == x``).
    """
    with decimal.localcontext() as ctx:
        ctx.prec = 60   # two 17-digit numbers: the product is exact before the one rounding to float
        return float(decimal.Decimal(repr(float(fraction))) * decimal.Decimal(repr(float(reference))))


# --------------------------------------------------------------------------
# The relative forms
# --------------------------------------------------------------------------


class Relative(SpecModel):
    """Base of ``{ of_X = f }``: a fraction of the vehicle's number X (see :data:`REFERENCES`)."""

    RELATIVE_KEY: ClassVar[str] = ""

    @property
    def fraction(self) -> float:
        """The fraction f."""
        return float(getattr(self, self.RELATIVE_KEY))

    def value(self, vehicle: Vehicle) -> float:
        """The number in SI units on ``vehicle`` (:func:`scaled`)."""
        return scaled(self.fraction, reference_value(self.RELATIVE_KEY, vehicle))


class OfPMax(Relative):
    """``{ of_P_max = f }``: f times the clutch's full pressure clutch.P_max (Pa)."""

    RELATIVE_KEY: ClassVar[str] = "of_P_max"
    of_P_max: NonNeg = Field(description="the fraction of the vehicle's clutch.P_max (>= 0)")


class OfIdle(Relative):
    """``{ of_idle = f }``: f times the engine's idle speed engine.idle_speed (rad/s)."""

    RELATIVE_KEY: ClassVar[str] = "of_idle"
    of_idle: NonNeg = Field(description="the fraction of the vehicle's engine.idle_speed (>= 0)")


class OfMass(Relative):
    """``{ of_M_v = f }``: f times the vehicle's mass body.M_v (kg)."""

    RELATIVE_KEY: ClassVar[str] = "of_M_v"
    of_M_v: NonNeg = Field(description="the fraction of the vehicle's body.M_v (>= 0)")


class OfFullLoad(Relative):
    """``{ of_full_load = f }``: f times the peak of the full-load curve, max(engine.full_load_torque) (N m)."""

    RELATIVE_KEY: ClassVar[str] = "of_full_load"
    of_full_load: Num = Field(description="the fraction of the peak of the vehicle's engine.full_load_torque")


def _relative_tag(v: Any) -> str:
    """The discriminator tag of a number-or-relative field."""
    return "<relative>" if isinstance(v, (dict, Relative)) else "<number>"


def relative(number_type: Any, form: type[Relative]) -> Any:
    """The annotation of a number in SI units that may instead be given relative to the vehicle.

    Parameters
    ----------
    number_type : Any
        The annotation of the SI number (e.g. ``Num``, ``NonNeg``).
    form : type of Relative
        The relative form it takes (:class:`OfPMax`, :class:`OfIdle` or :class:`OfFullLoad`).

    Returns
    -------
    Any
        ``number_type | form`` with a discriminator (a table is the relative form).
    """
    return Annotated[
        Annotated[number_type, Tag("<number>")] | Annotated[form, Tag("<relative>")],
        Discriminator(_relative_tag),
    ]


# --------------------------------------------------------------------------
# Where a relative form is allowed
# --------------------------------------------------------------------------


def _allowed_key(model: type[BaseModel], name: str) -> str | None:
    """The relative key field ``name`` of ``model`` takes (a relative form or table in its annotation), or None."""
    for sub in _submodels(model.model_fields[name].annotation):
        key = getattr(sub, "RELATIVE_KEY", "")
        if key:
            return key
    return None


def _field_name(model: type[BaseModel], key: str) -> str | None:
    """The field of ``model`` a table key names (by name or alias)."""
    if key in model.model_fields:
        return key
    return next((n for n, f in model.model_fields.items() if f.alias == key), None)


def check_relative_keys(model: type[BaseModel], data: Any) -> None:
    """Before validation: every ``of_...`` key in a field's table is the one relative key that field takes.

    Parameters
    ----------
    model : type of BaseModel
        The model ``data`` is validated as.
    data : Any
        The raw table (anything but a dict passes).

    Raises
    ------
    PydanticCustomError
        A :func:`~drivesynth.spec.common.problem` naming ``<field>.<of_key>``: a relative form on a
        quantity that has no vehicle reference, an unknown relative key, or fractions beside values.
    """
    if not isinstance(data, dict):
        return
    for k, v in data.items():
        name = _field_name(model, str(k))
        if name is None or not isinstance(v, dict):
            continue
        rel = [str(x) for x in v if str(x).startswith(PREFIX)]
        if not rel:
            continue
        desc = model.model_fields[name].description or name
        allowed = _allowed_key(model, name)
        bad = rel[0]
        if allowed is None:
            table = " or a table { t = [...], value = [...] }" if "t" in v or "value" in v else ""
            raise problem("has no vehicle reference (only clutch pressures, engine speeds, engine torques and "
                          "masses can be stated relative to the vehicle)", f"give {k} as a number{table}: {desc}",
                          got=v[bad], key=(str(k), bad))
        wrong = [x for x in rel if x != allowed]
        if wrong:
            ref = REFERENCES[allowed]
            close = difflib.get_close_matches(wrong[0], list(REFERENCES), n=1)
            what = (f"is not what {k} is relative to" if wrong[0] in REFERENCES
                    else "unknown relative key" + (f" (did you mean {close[0]}?)" if close else ""))
            raise problem(what, f"give {k} = {{ {allowed} = f }}, f times {ref.what} {ref.vehicle_key} "
                          f"({ref.unit}), or a number in {ref.unit}", got=v[wrong[0]], key=(str(k), wrong[0]))
        if "value" in v:
            raise problem("gives both value and relative fractions", f"give either value = [...] in "
                          f"{REFERENCES[allowed].unit} or {allowed} = [...] (fractions), not both",
                          got=v["value"], key=(str(k), "value"))


class RelativeAware(SpecModel):
    """A spec table whose numbers take ``{ of_X = f }`` only where their annotation allows it
    (:func:`check_relative_keys` before the fields are validated)."""

    @model_validator(mode="before")
    @classmethod
    def _relative_keys(cls, data: Any) -> Any:
        check_relative_keys(cls, data)
        return data


# --------------------------------------------------------------------------
# Resolution
# --------------------------------------------------------------------------


def has_relative(obj: Any) -> bool:
    """Whether a validated spec (or any part of one) holds a relative form anywhere.

    Parameters
    ----------
    obj : Any
        A model, or a tuple / list / dict of them.

    Returns
    -------
    bool
    """
    if getattr(obj, "RELATIVE_KEY", ""):
        return True
    if isinstance(obj, BaseModel):
        return any(has_relative(getattr(obj, n)) for n in type(obj).model_fields)
    if isinstance(obj, dict):
        return any(has_relative(x) for x in obj.values())
    if isinstance(obj, (tuple, list)):
        return any(isinstance(x, (BaseModel, dict, tuple, list)) and has_relative(x) for x in obj)
    return False


def resolve_tree(tree: Any, vehicle: Vehicle) -> Any:
    """A spec as plain data (``model_dump(mode="json")``) with every relative form replaced by its SI number.

    ``{ of_X = f }`` becomes the number; a table ``{ t = [...], of_X = [...] }`` becomes
    ``{ t = [...], value = [...] }``.

    Parameters
    ----------
    tree : Any
        The data (dicts, lists, numbers).
    vehicle : Vehicle
        The vehicle the fractions refer to.

    Returns
    -------
    Any
        A new tree (``tree`` is not changed).
    """
    if isinstance(tree, dict):
        rel = [k for k in tree if isinstance(k, str) and k in REFERENCES]
        if rel and len(tree) == 1 and not isinstance(tree[rel[0]], (list, tuple)):
            return scaled(tree[rel[0]], reference_value(rel[0], vehicle))
        out = {}
        for k, v in tree.items():
            if k in rel and isinstance(v, (list, tuple)):
                ref = reference_value(k, vehicle)
                out["value"] = [scaled(f, ref) for f in v]
            else:
                out[k] = resolve_tree(v, vehicle)
        return out
    if isinstance(tree, list):
        return [resolve_tree(x, vehicle) for x in tree]
    return tree


ModelT = TypeVar("ModelT", bound=BaseModel)


def resolve(model: ModelT, vehicle: Vehicle, file: str | None = None) -> ModelT:
    """The spec with every relative form resolved against ``vehicle``: the one place this happens.

    Parameters
    ----------
    model : BaseModel
        A validated spec document (a scenario, design settings) or table (a damper).
    vehicle : Vehicle
        The vehicle the numbers refer to (the one simulated or designed for).
    file : str, optional
        The label of validation errors of the result (default: the document's source, on the vehicle).

    Returns
    -------
    BaseModel
        ``model`` itself when it holds no relative form, else a new one of the same type with plain SI
        numbers (same ``source``); its ``spec_hash`` is that of the same spec written in SI numbers.

    Raises
    ------
    SpecError
        If a resolved number breaks a bound of its field (e.g. an engine speed that must be > 0).
    """
    if not has_relative(model):
        return model
    tree = resolve_tree(model.model_dump(mode="json"), vehicle)
    if isinstance(model, SpecDocument):
        label = file if file is not None else f"{model.source} (on vehicle {vehicle.meta.name})"
        return type(model)._validated(tree, label, model.source)
    return validate_model(type(model), tree, file if file is not None else f"(on vehicle {vehicle.meta.name})")
