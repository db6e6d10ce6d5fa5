"""The one-line spec error messages: formatting values and keys, and describing pydantic errors.

Everything a user can get wrong in a spec file ends up as one
:class:`drivesynth.base.errors.SpecError` whose message is a single line::

    <file>: <dotted.key>: <what is wrong> (got <value>); fix: <how to fix>

:func:`spec_error` builds that line; :func:`validate_model` turns the first
pydantic error of a validation into it, describing the problem from the field it
concerns (its ``Field(description=...)`` says what the value is and in which
unit) or taking the message and fix of a ``problem`` raised by a validator.

pydantic's own wording ("Input should be ...", "Tuple should have at least 1 item
after validation") never reaches the user: every error type a TOML document can
cause (a missing or unknown key, a wrong type, a bool where a number belongs, a
value out of bounds, a list too short or too long, a value outside a fixed set)
is described in the product's words, with the field path and the fix; any other
type is rewritten by :func:`plain_wording` as a last resort.
"""

from __future__ import annotations

import datetime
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
    "plain_wording",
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
    if isinstance(v, (datetime.date, datetime.time)):   # TOML dates and times, as TOML writes them
        return v.isoformat()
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


def _dict_value(annotation: Any) -> Any | None:
    """The value annotation of a dict-valued field (through ``Optional`` and ``Annotated``), else None."""
    a = annotation
    while typing.get_origin(a) is Annotated:
        a = typing.get_args(a)[0]
    if typing.get_origin(a) is dict:
        args = typing.get_args(a)
        return args[1] if len(args) == 2 else Any
    if typing.get_origin(a) is typing.Union or isinstance(a, types.UnionType):
        for arg in typing.get_args(a):
            v = _dict_value(arg)
            if v is not None:
                return v
    return None


def _field(models: Sequence[type[BaseModel]], part: str) -> tuple[type[BaseModel], FieldInfo] | None:
    """The model holding field ``part`` (by name or by alias, e.g. ``class``) and its FieldInfo, or None."""
    for m in models:
        if part in m.model_fields:
            return m, m.model_fields[part]
        for f in m.model_fields.values():
            if f.alias == part:
                return m, f
    return None


def _walk(
    root: type[BaseModel], loc: Sequence[str | int],
) -> tuple[list[type[BaseModel]], FieldInfo | None, str | None]:
    """Follow ``loc``; return (models holding the last key, its FieldInfo, its name).

    A key below a dict-valued field (``[controllers]``, ``[scenarios.NAME]``, a sweep's ``grid``) is a
    name the user chose: it is stepped over, and when it is the last key its name is
    ``the <field> entry <key>``.
    """
    models: list[type[BaseModel]] = [root]
    info: FieldInfo | None = None
    name: str | None = None
    parts = [p for p in loc if isinstance(p, str) and not p.startswith(TAG_PREFIX)]
    i = 0
    while i < len(parts):
        part = parts[i]
        last = i == len(parts) - 1
        hit = _field(models, part)
        if hit is None:
            return (models if last else []), None, part
        holder, info = hit
        name = part
        if last:
            return [holder], info, name
        value = _dict_value(info.annotation)
        if value is not None:            # the next key is an entry of the table
            i += 1
            if i == len(parts) - 1:
                return [], None, f"the {part} entry {_key(parts[i])}"
            models = _submodels(value)
        else:
            models = _submodels(info.annotation)
        if not models:                   # a table of plain values (e.g. plant.overrides): stop here
            return [], info, name
        i += 1
    return models, info, name


def _fixed_length(annotation: Any) -> int | None:
    """The number of entries of a fixed-length tuple annotation (``tuple[Num, Num]``: 2), else None."""
    a = annotation
    while typing.get_origin(a) is Annotated:
        a = typing.get_args(a)[0]
    if typing.get_origin(a) is tuple:
        args = typing.get_args(a)
        return len(args) if args and Ellipsis not in args else None
    if typing.get_origin(a) is typing.Union or isinstance(a, types.UnionType):
        for arg in typing.get_args(a):
            n = _fixed_length(arg)
            if n is not None:
                return n
    return None


def _element(annotation: Any, i: int) -> Any | None:
    """The annotation of entry ``i`` of a list or tuple annotation (through ``Optional`` and ``Annotated``)."""
    a = annotation
    while typing.get_origin(a) is Annotated:
        a = typing.get_args(a)[0]
    if typing.get_origin(a) is typing.Union or isinstance(a, types.UnionType):
        return next((e for e in (_element(x, i) for x in typing.get_args(a)) if e is not None), None)
    args = typing.get_args(a)
    if typing.get_origin(a) is tuple and args:
        return args[0] if Ellipsis in args else (args[i] if i < len(args) else None)
    if typing.get_origin(a) is list and args:
        return args[0]
    return None


def _list_annotation(info: FieldInfo | None, loc: Sequence[str | int]) -> Any | None:
    """The annotation of the list at ``loc``: the field's, or of its entry ``[i][j]...`` for a trailing index."""
    if info is None:
        return None
    trailing: list[int] = []
    for part in reversed(loc):
        if isinstance(part, int):
            trailing.insert(0, part)
        elif not (isinstance(part, str) and part.startswith(TAG_PREFIX)):
            break
    a = info.annotation
    for i in trailing:
        a = _element(a, i)
        if a is None:
            return None
    return a


def _count(n: Any, what: str = "value") -> str:
    """``one value``, ``3 values``, ``2 entries``."""
    if n == 1:
        return f"one {what}"
    return f"{n} {what[:-1]}ies" if what.endswith("y") else f"{n} {what}s"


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
        found = _describe_length(etype, ctx, loc, what_of, got, info)
    if found is None:
        found = _describe_type(etype, ctx, key, what_of, got)
    if found is None:
        found = key, plain_wording(str(err.get("msg", "invalid value"))), f"check {desc}", got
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
    if etype == "missing" and isinstance(last, int):
        # a fixed-length list (e.g. uniform = [low, high]) with too few entries
        n = _fixed_length(_list_annotation(info, loc[:-1]))
        want = f"exactly {_count(n)}" if n is not None else f"more than {_count(last)}"
        return dotted(loc[:-1]), f"must have {want}, has {last or 'none'}", f"give {desc} as a list of {want}", got
    if etype == "missing":
        table = _table_name(loc[:-1])
        sub_model = _model_class(info.annotation) if info is not None else None
        if sub_model is not None:
            keys = ", ".join(sub_model.model_fields)
            return key, "missing key", f"add a [{key}] table with the keys {keys}", NOTHING
        if info is not None and _dict_value(info.annotation) is not None:
            fix = f"add {desc}" if desc.startswith(f"the [{key}]") else f"add a [{key}] table: {desc}"
            return key, "missing key", fix, NOTHING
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


def _describe_length(
    etype: str, ctx: dict[str, Any], loc: list[str | int], desc: str, got: Any, info: FieldInfo | None,
) -> tuple[str, str, str, Any] | None:
    """A list (or table, or text) with too few or too many entries; else None."""
    key = dotted(loc)
    has = ctx.get("actual_length")
    has_s = "none" if has == 0 else str(has)
    if etype in ("too_short", "too_long"):
        unit = "entry" if ctx.get("field_type") == "Dictionary" else "value"
        fixed = _fixed_length(_list_annotation(info, loc))
        if fixed is not None:
            want = f"exactly {_count(fixed, unit)}"
        elif etype == "too_short":
            want = f"at least {_count(ctx.get('min_length'), unit)}"
        else:
            want = f"at most {_count(ctx.get('max_length'), unit)}"
        if unit == "entry":
            return key, f"must have {want}, has {has_s}", f"give {desc} with {want}", got
        return key, f"must have {want}, has {has_s}", f"give {desc} as a list of {want}", got
    if etype == "string_too_short":
        return key, "must not be empty", f'give {desc} as text in double quotes, like "..."', got
    if etype == "string_too_long":
        n = ctx.get("max_length")
        return key, f"must be at most {_count(n, 'character')} long", f"shorten {desc} to {n} characters", got
    return None


def _describe_type(etype: str, ctx: dict[str, Any], key: str, desc: str, got: Any) -> tuple[str, str, str, Any] | None:
    """Not a string, not a boolean, not one of the allowed literals, not a list, not a table; else None."""
    if etype in ("string_type", "string_sub_type"):
        return key, "must be a string", f'give {desc} as text in double quotes, like "..."', got
    if etype in ("bool_type", "bool_parsing"):
        return key, "must be true or false", f"give {desc} as true or false, without quotes", got
    if etype in ("literal_error", "enum"):
        exp = ctx.get("expected", "")
        allowed = re.findall(r"'([^']*)'", exp)
        close = difflib.get_close_matches(got, allowed, n=1) if isinstance(got, str) else []
        hint = f"did you mean '{close[0]}'? " if close else ""
        return key, f"must be {exp}", f"{hint}use {exp} for {desc}", got
    if etype in ("tuple_type", "list_type"):
        return key, "must be a list", f"give {desc} as a list [a, b, ...]", got
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        table = re.sub(r"\[\d+\]", "", key)        # sweep[1].grid is written [sweep.grid] below its [[sweep]]
        below = f" below its [[{table.split('.')[0]}]] entry" if table != key else ""
        return key, "must be a table", f"write {key} as a [{table}] table{below} or an inline table {{ ... }}", got
    return None


_PYDANTIC_WORDING = (
    (re.compile(r"^(Value error|Assertion failed), "), ""),
    (re.compile(r"^Field required$"), "missing key"),
    (re.compile(r"^Extra inputs are not permitted$"), "unknown key"),
    (re.compile(r"^(Input|Tuple|List|Dictionary|Set|Frozenset|Data|Value|String) should (be|have|match) "),
     r"must \2 "),
    (re.compile(r" after validation"), ""),
    (re.compile(r"\bat (least|most) 1 item\b"), r"at \1 one value"),
    (re.compile(r"\b(\d+) items\b"), r"\1 values"),
    (re.compile(r", not (\d+)$"), r", has \1"),
    (re.compile(r"\ba valid "), "a "),
)


def plain_wording(msg: str) -> str:
    """pydantic's message of an error type without a description of its own, in the product's words.

    Parameters
    ----------
    msg : str
        pydantic's message, e.g. ``"Tuple should have at least 1 item after validation, not 0"``.

    Returns
    -------
    str
        E.g. ``"must have at least one value, has 0"``: no "Input should", no "after validation".
    """
    out = msg.strip()
    for pattern, repl in _PYDANTIC_WORDING:
        out = pattern.sub(repl, out)
    if out[1:2].islower():            # "Must be ..." -> "must be ...", an acronym stays as it is
        out = out[:1].lower() + out[1:]
    return out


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
