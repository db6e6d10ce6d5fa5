"""The one-line spec error messages: formatting values and keys, and describing pydantic errors.

Everything a user can get wrong in a spec file ends up as one
:class:`drivesynth.base.errors.SpecError` whose message is a single line::

    <file>: <dotted.key>: <what is wrong> (got <value>); fix: <how to fix>

:func:`spec_error` builds that line; :func:`validate_model` turns the first
pydantic error of a validation into it, describing the problem from the field it
concerns (its ``Field(description=...)`` says what the value is and in which
unit) or taking the message and fix of a ``problem`` raised by a validator.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import types
import typing
from collections.abc import Sequence
from typing import Annotated, Any

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

from drivesynth.base.errors import SpecError

__all__ = [
    "NOTHING",
    "TAG_PREFIX",
    "dotted",
    "fmt_value",
    "spec_error",
    "validate_model",
]

#: Discriminator tags used for "number or table" inputs; stripped from key paths.
TAG_PREFIX = "<"

# --------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def fmt_value(v: Any, limit: int = 80) -> str:
    """A short, single-line, TOML-like rendering of a value.

    Parameters
    ----------
    v : Any
        The value (numbers, strings, lists, dicts, models).
    limit : int, optional
        The longest rendering in characters; longer ones end in ``...``.

    Returns
    -------
    str
        One line, e.g. ``[0.0, 1.5]`` or ``"text"``.
    """
    s = _fmt(v)
    s = " ".join(s.split())  # never more than one line
    if len(s) > limit:
        s = s[: limit - 3] + "..."
    return s


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(str(k))} = {_fmt(x)}" for k, x in v.items()) + "}"
    if isinstance(v, BaseModel):
        return _fmt(v.model_dump())
    return repr(v)


def _key(part: str) -> str:
    return part if _BARE_KEY.match(part) else '"' + part + '"'


def dotted(loc: Sequence[str | int]) -> str:
    """A location as a dotted key: ``("engine", "friction_torque", 1, 3)`` -> ``engine.friction_torque[1][3]``.

    Parameters
    ----------
    loc : sequence of (str or int)
        A pydantic error location (discriminator tags are skipped).

    Returns
    -------
    str
        The dotted key, or ``"(top level)"`` for an empty location.
    """
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.startswith(TAG_PREFIX):
            continue
        else:
            out += ("." if out else "") + _key(part)
    return out or "(top level)"


def spec_error(file: str | os.PathLike[str], key: str, what: str, got: Any, fix: str) -> SpecError:
    """Build the one-line :class:`SpecError` ``<file>: <key>: <what> (got <value>); fix: <fix>``.

    Parameters
    ----------
    file : str or path
        The spec file (or a label such as ``"<memory>"``).
    key : str
        The dotted key of the problem.
    what : str
        What is wrong.
    got : Any
        The offending value (formatted with :func:`fmt_value` unless already a ``_Raw`` text).
    fix : str
        How to fix it.

    Returns
    -------
    SpecError
        To be raised; white space runs are collapsed so the message is one line.
    """
    got_s = got if isinstance(got, _Raw) else fmt_value(got)
    msg = f"{file}: {key}: {what} (got {got_s}); fix: {fix}"
    return SpecError(" ".join(msg.split()))


class _Raw(str):
    """A ``got`` text that is already formatted."""


NOTHING = _Raw("nothing")


# --------------------------------------------------------------------------
# Walking the model tree (to find descriptions and allowed keys)
# --------------------------------------------------------------------------


def _submodels(annotation: Any) -> list[type[BaseModel]]:
    """BaseModel classes reachable in an annotation (through unions, Annotated, tuples)."""
    found: list[type[BaseModel]] = []

    def walk(a: Any) -> None:
        if isinstance(a, type) and issubclass(a, BaseModel):
            found.append(a)
            return
        origin = typing.get_origin(a)
        if origin is None and not isinstance(a, types.UnionType):
            return
        for arg in typing.get_args(a):
            walk(arg)

    walk(annotation)
    return found


def _walk(
    root: type[BaseModel], loc: Sequence[str | int],
) -> tuple[list[type[BaseModel]], FieldInfo | None, str | None]:
    """Follow ``loc``; return (models holding the last key, its FieldInfo, its name)."""
    models: list[type[BaseModel]] = [root]
    info: FieldInfo | None = None
    name: str | None = None
    parts = [p for p in loc if isinstance(p, str) and not p.startswith(TAG_PREFIX)]
    for i, part in enumerate(parts):
        holder = next((m for m in models if part in m.model_fields), None)
        if holder is None:
            return (models if i == len(parts) - 1 else []), None, part
        info = holder.model_fields[part]
        name = part
        if i < len(parts) - 1:
            models = _submodels(info.annotation)
            if not models:  # a dict-valued field (e.g. plant.overrides): stop here
                return [], info, name
        else:
            models = [holder]
    return models, info, name


def _desc(info: FieldInfo | None, name: str | None) -> str:
    if info is not None and info.description:
        return info.description
    return name or "this value"


def _table_name(loc_parent: Sequence[str | int]) -> str:
    d = dotted(loc_parent)
    return "the top level" if d == "(top level)" else f"[{d}]"


def _model_class(annotation: Any) -> type[BaseModel] | None:
    """The model class if the annotation is exactly one model (a table), else None."""
    a = annotation
    while typing.get_origin(a) is Annotated:
        a = typing.get_args(a)[0]
    if isinstance(a, type) and issubclass(a, BaseModel):
        return a
    return None


def _num(x: Any) -> str:
    if isinstance(x, float) and x.is_integer():
        return str(int(x))
    return str(x)


def _describe(err: dict[str, Any], root: type[BaseModel]) -> tuple[str, str, str, Any]:
    """(dotted key, what is wrong, fix, got) for one pydantic error.

    A :func:`problem` raised by a validator carries its own message; any other error is described
    from the field it concerns: an unknown or missing key, a signal (constant or table), a number
    out of type or bounds, a value of the wrong type.
    """
    loc = list(err["loc"])
    etype = err["type"]
    ctx = err.get("ctx") or {}
    got = err.get("input")
    if etype == "spec":
        return _describe_problem(loc, ctx, root)

    key = dotted(loc)
    models, info, name = _walk(root, loc)
    desc = _desc(info, name)
    last = loc[-1] if loc else None
    what_of = f"each entry of {desc}" if isinstance(last, int) else desc
    in_signal = any(isinstance(p, str) and p == "<number>" for p in loc)

    found = _describe_key(etype, loc, key, models, info, desc, got)
    if found is None and in_signal:
        found = _describe_signal(etype, key, desc, got)
    if found is None:
        found = _describe_number(etype, ctx, key, what_of, got)
    if found is None:
        found = _describe_type(etype, ctx, key, desc, got)
    if found is None:
        found = key, str(err.get("msg", "invalid value")), f"check {desc}", got
    return found


def _describe_problem(loc: list[str | int], ctx: dict[str, Any], root: type[BaseModel]) -> tuple[str, str, str, Any]:
    """A :func:`problem`: its key appended to the location, ``{desc}`` in its fix filled in."""
    extra_key = ctx.get("key")
    if isinstance(extra_key, tuple):
        loc.extend(extra_key)
    elif extra_key:
        loc.append(extra_key)
    key = dotted(loc)
    models, info, name = _walk(root, loc)
    fix = str(ctx["fix"]).replace("{desc}", _desc(info, name))
    return key, str(ctx["msg"]), fix, ctx.get("got")


def _describe_key(
    etype: str, loc: list[str | int], key: str, models: list[type[BaseModel]], info: FieldInfo | None,
    desc: str, got: Any,
) -> tuple[str, str, str, Any] | None:
    """An unknown key (with the allowed keys and the closest one) or a missing key; else None."""
    last = loc[-1] if loc else None
    if etype == "extra_forbidden":
        allowed = list(dict.fromkeys(k for m in models for k in m.model_fields)) if models else []
        where = "allowed top-level tables" if len(loc) == 1 else f"allowed keys in {_table_name(loc[:-1])}"
        allowed_s = ", ".join(allowed) if allowed else "(none)"
        close = difflib.get_close_matches(str(last), allowed, n=1)
        hint = f"did you mean {close[0]}? " if close else ""
        return key, "unknown key", f"{hint}remove it or rename it; {where}: {allowed_s}", got
    if etype == "missing":
        table = _table_name(loc[:-1])
        sub_model = _model_class(info.annotation) if info is not None else None
        if sub_model is not None:
            keys = ", ".join(sub_model.model_fields)
            return key, "missing key", f"add a [{key}] table with the keys {keys}", NOTHING
        if _submodels(info.annotation if info is not None else None):
            return (key, "missing key",
                    f"add {_key(str(last))} = ... to {table}: {desc}, a constant or a table "
                    "{t = [...], value = [...]}", NOTHING)
        return key, "missing key", f"add {_key(str(last))} = ... to {table}: {desc}", NOTHING
    return None


def _describe_signal(etype: str, key: str, desc: str, got: Any) -> tuple[str, str, str, Any] | None:
    """A bad number where an input signal (a constant or a table) is expected; else None."""
    if etype not in ("float_type", "int_type", "finite_number"):
        return None
    if etype == "finite_number":
        return key, "must be a finite number", f"replace nan/inf by a finite value for {desc}", got
    kind = "an integer" if etype == "int_type" else "a number"
    return (
        key,
        f"must be {kind} (a constant) or a table {{t = [...], value = [...]}}",
        f"give {desc} as a constant like 0 or as an inline table "
        f"{{t = [0.0, 1.0], value = [..., ...]}}",
        got,
    )


def _describe_number(
    etype: str, ctx: dict[str, Any], key: str, what_of: str, got: Any,
) -> tuple[str, str, str, Any] | None:
    """Not a number, not an integer, not finite, or outside a bound; else None."""
    if etype in ("float_type", "float_parsing"):
        extra = ", not a boolean" if isinstance(got, bool) else ""
        return key, f"must be a number{extra}", f"give {what_of} as a plain number without quotes", got
    if etype in ("int_type", "int_parsing", "int_from_float"):
        extra = ", not a boolean" if isinstance(got, bool) else ""
        return key, f"must be an integer{extra}", f"give {what_of} as a whole number without decimal point", got
    if etype == "finite_number":
        return key, "must be a finite number (nan and inf are not allowed)", f"give {what_of} as a finite number", got
    if etype == "greater_than":
        gt = ctx.get("gt")
        fix = f"give {what_of} as a positive number" if gt == 0 else f"give {what_of} greater than {_num(gt)}"
        return key, f"must be > {_num(gt)}", fix, got
    if etype == "greater_than_equal":
        ge = ctx.get("ge")
        fix = (f"give {what_of} as a number >= 0 (zero allowed)" if ge == 0
               else f"give {what_of} as a number >= {_num(ge)}")
        return key, f"must be >= {_num(ge)}", fix, got
    if etype == "less_than":
        return key, f"must be < {_num(ctx.get('lt'))}", f"give {what_of} smaller than {_num(ctx.get('lt'))}", got
    if etype == "less_than_equal":
        return key, f"must be <= {_num(ctx.get('le'))}", f"give {what_of} as a number <= {_num(ctx.get('le'))}", got
    return None


def _describe_type(etype: str, ctx: dict[str, Any], key: str, desc: str, got: Any) -> tuple[str, str, str, Any] | None:
    """Not a string, not one of the allowed literals, not a list, not a table; else None."""
    if etype in ("string_type", "string_sub_type"):
        return key, "must be a string", f'give {desc} as text in double quotes, like "..."', got
    if etype == "literal_error":
        exp = ctx.get("expected", "")
        return key, f"must be {exp}", f"use {exp} for {desc}", got
    if etype in ("tuple_type", "list_type"):
        return key, "must be a list", f"give {desc} as a list [a, b, ...]", got
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        return key, "must be a table", f"write {key} as a [{key}] table or an inline table {{ ... }}", got
    return None


def validate_model(cls: type[BaseModel], data: Any, file: str | os.PathLike[str]) -> Any:
    """``cls.model_validate(data)``, with any ValidationError turned into a one-line SpecError.

    Parameters
    ----------
    cls : type of BaseModel
        The model to validate as.
    data : Any
        The parsed TOML data.
    file : str or path
        The spec file, for the message.

    Returns
    -------
    BaseModel
        The validated model.

    Raises
    ------
    SpecError
        On the first problem (an unknown key before the others).
    """
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        errs = exc.errors(include_url=False)
        # An unknown key is usually a misspelt one: report it before the "missing key" it causes.
        first = next((e for e in errs if e["type"] == "extra_forbidden"), errs[0])
        key, what, fix, got = _describe(first, cls)
        raise spec_error(file, key, what, got, fix) from None
