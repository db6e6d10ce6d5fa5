"""Shared machinery for the TOML spec loaders.

Everything a user can get wrong in a spec file ends up as one
:class:`drivesynth.base.errors.SpecError` whose message is a single line::

    <file>: <dotted.key>: <what is wrong> (got <value>); fix: <how to fix>

pydantic does the validation (strict scalar types, ``extra='forbid'``,
frozen models); :func:`validate_model` turns the first pydantic error into
that line. Field descriptions (``Field(description=...)``) say what a value
is and in which unit; the fix hints are built from them.

Loading never writes anything: files are only read.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import math
import operator
import os
import re
import tomllib
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any, Self

from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    Strict,
    ValidationError,
)
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

from drivesynth.base.errors import SpecError

# --------------------------------------------------------------------------
# Scalar types. Strict: no str -> number coercion, bools are not numbers,
# ints are accepted where a float is expected, nan / inf are rejected.
# --------------------------------------------------------------------------

Num = Annotated[float, Strict(), AllowInfNan(False)]
Pos = Annotated[Num, Field(gt=0)]
NonNeg = Annotated[Num, Field(ge=0)]
Int = Annotated[int, Strict()]
Str = Annotated[str, Strict()]

#: Discriminator tags used for "number or table" inputs; stripped from key paths.
TAG_PREFIX = "<"


class SpecModel(BaseModel):
    """Base of every spec table: unknown keys forbidden, immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=False)


# --------------------------------------------------------------------------
# Custom validation problems
# --------------------------------------------------------------------------


def problem(
    msg: str, fix: str, *, got: Any = None, key: str | tuple[str | int, ...] | None = None
) -> PydanticCustomError:
    """A validation problem with its own message and fix hint.

    ``key`` (relative to the location where it is raised, e.g. ``"mu_s"`` from a
    section-level check, or ``("friction_torque", 2)``) is appended to the error location.
    ``fix`` may contain ``{desc}``, replaced by the field description.
    """
    ctx = {"msg": msg, "fix": fix, "got": got, "key": key}
    return PydanticCustomError("spec", "{msg}", ctx)


def list_check(
    *,
    n: int | None = None,
    min_n: int | None = None,
    increasing: bool = False,
    decreasing: bool = False,
    first: float | None = None,
) -> AfterValidator:
    """Length / ordering checks for a tuple field, as an ``AfterValidator``."""

    def check(v: Sequence[float]) -> Sequence[float]:
        if n is not None and len(v) != n:
            raise problem(
                f"must have exactly {n} entries, has {len(v)}",
                f"give {{desc}} as a list of exactly {n} numbers",
                got=v,
            )
        if min_n is not None and len(v) < min_n:
            raise problem(
                f"must have at least {min_n} entries, has {len(v)}",
                f"give {{desc}} as a list of at least {min_n} numbers",
                got=v,
            )
        if first is not None and len(v) > 0 and v[0] != first:
            raise problem(
                f"first entry must be {first!r}",
                f"start {{desc}} at {first!r}",
                got=v,
            )
        for i in range(1, len(v)):
            if increasing and not v[i] > v[i - 1]:
                raise problem(
                    f"must be strictly increasing, but entry [{i}] = {fmt_value(v[i])} "
                    f"is not greater than entry [{i - 1}] = {fmt_value(v[i - 1])}",
                    "sort {desc} in strictly increasing order without repeats",
                    got=v,
                )
            if decreasing and not v[i] < v[i - 1]:
                raise problem(
                    f"must be strictly decreasing, but entry [{i}] = {fmt_value(v[i])} "
                    f"is not smaller than entry [{i - 1}] = {fmt_value(v[i - 1])}",
                    "sort {desc} in strictly decreasing order without repeats",
                    got=v,
                )
        return v

    return AfterValidator(check)


_ORDER = {">": operator.gt, "<": operator.lt, "<=": operator.le}


def require_order(model: BaseModel, key: str, op: str, other: str, fix: str) -> None:
    """In a model validator: field ``key`` must be ``op`` (``">"``, ``"<"``, ``"<="``)
    field ``other``; else ``<key>: must be <op> <other> = <value>``."""
    value, bound = getattr(model, key), getattr(model, other)
    if not _ORDER[op](value, bound):
        raise problem(f"must be {op} {other} = {fmt_value(bound)}", fix, got=value, key=key)


def require_same_length(model: BaseModel, key: str, axis: str, fix: str) -> None:
    """In a model validator: the list field ``key`` must have one entry per entry of ``axis``."""
    values, ref = getattr(model, key), getattr(model, axis)
    if len(values) != len(ref):
        raise problem(
            f"must have the same length as {axis} ({len(ref)}), has {len(values)}",
            fix,
            got=values, key=key,
        )


# --------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def fmt_value(v: Any, limit: int = 80) -> str:
    """A short, single-line, TOML-like rendering of a value."""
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
    """``("engine", "friction_torque", 1, 3)`` -> ``engine.friction_torque[1][3]``."""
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
    """Build the one-line :class:`SpecError`."""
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


def _walk(root: type[BaseModel], loc: Sequence[str | int]) -> tuple[list[type[BaseModel]], FieldInfo | None, str | None]:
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
    """(dotted key, what is wrong, fix, got) for one pydantic error."""
    loc = list(err["loc"])
    etype = err["type"]
    ctx = err.get("ctx") or {}
    got = err.get("input")
    in_signal = any(isinstance(p, str) and p == "<number>" for p in loc)

    if etype == "spec":
        extra_key = ctx.get("key")
        if isinstance(extra_key, tuple):
            loc.extend(extra_key)
        elif extra_key:
            loc.append(extra_key)
        key = dotted(loc)
        models, info, name = _walk(root, loc)
        fix = str(ctx["fix"]).replace("{desc}", _desc(info, name))
        return key, str(ctx["msg"]), fix, ctx.get("got")

    key = dotted(loc)
    models, info, name = _walk(root, loc)
    desc = _desc(info, name)
    last = loc[-1] if loc else None
    is_element = isinstance(last, int)
    what_of = f"each entry of {desc}" if is_element else desc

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
    if in_signal and etype in ("float_type", "int_type", "finite_number"):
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
        fix = f"give {what_of} as a number >= 0 (zero allowed)" if ge == 0 else f"give {what_of} as a number >= {_num(ge)}"
        return key, f"must be >= {_num(ge)}", fix, got
    if etype == "less_than":
        return key, f"must be < {_num(ctx.get('lt'))}", f"give {what_of} smaller than {_num(ctx.get('lt'))}", got
    if etype == "less_than_equal":
        return key, f"must be <= {_num(ctx.get('le'))}", f"give {what_of} as a number <= {_num(ctx.get('le'))}", got
    if etype in ("string_type", "string_sub_type"):
        return key, "must be a string", f'give {desc} as text in double quotes, like "..."', got
    if etype == "literal_error":
        exp = ctx.get("expected", "")
        return key, f"must be {exp}", f"use {exp} for {desc}", got
    if etype in ("tuple_type", "list_type"):
        return key, "must be a list", f"give {desc} as a list [a, b, ...]", got
    if etype in ("model_type", "model_attributes_type", "dict_type"):
        return key, "must be a table", f"write {key} as a [{key}] table or an inline table {{ ... }}", got
    return key, str(err.get("msg", "invalid value")), f"check {desc}", got


def validate_model(cls: type[BaseModel], data: Any, file: str | os.PathLike[str]) -> Any:
    """``cls.model_validate(data)``, with any ValidationError turned into a one-line SpecError."""
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        errs = exc.errors(include_url=False)
        # An unknown key is usually a misspelt one: report it before the "missing key" it causes.
        first = next((e for e in errs if e["type"] == "extra_forbidden"), errs[0])
        key, what, fix, got = _describe(first, cls)
        raise spec_error(file, key, what, got, fix) from None


# --------------------------------------------------------------------------
# Whole spec documents (a vehicle, a scenario)
# --------------------------------------------------------------------------


class SpecDocument(SpecModel):
    """Base of a whole spec file: validated content plus where it came from.

    ``source`` is the file it came from (not part of the content); ``spec_hash``
    the sha256 of :meth:`canonical_json`. Equality and ``hash`` go by content.
    """

    _source: str = PrivateAttr(default="<memory>")
    _hash: str | None = PrivateAttr(default=None)

    # -- construction ------------------------------------------------------

    @classmethod
    def from_dict(cls, data: Any, source: str | os.PathLike[str] = "<memory>") -> Self:
        """Validate a parsed TOML document; SpecError on any problem."""
        return cls._validated(data, source, source)

    @classmethod
    def _validated(cls, data: Any, file: str | os.PathLike[str], source: str | os.PathLike[str]) -> Self:
        """Validate ``data`` (errors reported against ``file``) and remember ``source``."""
        doc = validate_model(cls, data, file)
        doc._source = str(source)
        return doc

    # -- identity ----------------------------------------------------------

    @property
    def source(self) -> str:
        return self._source

    def __eq__(self, other: object) -> bool:
        """Equal content (``source`` and caches ignored)."""
        if not isinstance(other, SpecDocument):
            return NotImplemented
        return type(self) is type(other) and self.__dict__ == other.__dict__

    def __hash__(self) -> int:
        return hash(self.spec_hash)

    def canonical_json(self) -> str:
        """The validated content as JSON: sorted keys, no white space, ``source`` excluded."""
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"), allow_nan=False)

    @property
    def spec_hash(self) -> str:
        if self._hash is None:
            self._hash = hashlib.sha256(self.canonical_json().encode("utf-8")).hexdigest()
        return self._hash


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------

_AT_LINE = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_AT_END = re.compile(r"\s*\(at end of document\)\s*$")


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and parse a TOML file; every failure is a one-line SpecError."""
    p = Path(path)
    label = str(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise spec_error(
            label, "(file)", "file not found", _Raw(str(p.absolute())),
            "check the path, or give a bare scenario name that exists in specs/scenarios/",
        ) from None
    except IsADirectoryError:
        raise spec_error(label, "(file)", "is a directory, not a file", _Raw(str(p.absolute())),
                         "give the path of a .toml file") from None
    except OSError as exc:
        raise spec_error(label, "(file)", f"cannot be read: {exc.strerror or exc}", _Raw(str(p.absolute())),
                         "check the file permissions") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise spec_error(label, "(file)", "is not UTF-8 text", _Raw(f"byte {exc.start}"),
                         "save the spec as UTF-8 TOML") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        lines = text.splitlines()
        m = _AT_LINE.search(msg)
        if m:
            line, col = int(m.group(1)), int(m.group(2))
            msg = f"{msg[: m.start()]} at column {col}"
        else:
            line = max(len(lines), 1)
            msg = _AT_END.sub("", msg) + " at the end of the file"
        src = lines[line - 1] if 0 < line <= len(lines) else ""
        raise spec_error(
            label, f"line {line}", f"TOML syntax error: {msg}",
            _Raw(fmt_value(src)),
            f"correct the TOML syntax on line {line} (key = value, strings in double quotes, "
            "lists in [ ], tables as [name])",
        ) from None


# --------------------------------------------------------------------------
# Repository layout
# --------------------------------------------------------------------------

DEFAULT_VEHICLE_REL = Path("specs") / "vehicles" / "default.toml"
SCENARIOS_REL = Path("specs") / "scenarios"


def repo_root() -> Path | None:
    """The repository root: the first parent of this file holding specs/vehicles/default.toml,
    else ``$DRIVESYNTH_ROOT`` if it holds it, else None."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / DEFAULT_VEHICLE_REL).is_file():
            return parent
    env = os.environ.get("DRIVESYNTH_ROOT")
    if env and (Path(env) / DEFAULT_VEHICLE_REL).is_file():
        return Path(env)
    return None


def require_root(what: str) -> Path:
    root = repo_root()
    if root is None:
        raise spec_error(
            str(DEFAULT_VEHICLE_REL), "(file)", f"cannot locate the repository to find {what}",
            _Raw(str(Path(__file__).resolve())),
            "set DRIVESYNTH_ROOT to the drivesynth repository directory (the one holding specs/)",
        )
    return root


def apply_dotted(
    data: dict[str, Any],
    overrides: dict[str, Any],
    root: type[BaseModel],
    file: str,
    key_prefix: str = "",
) -> dict[str, Any]:
    """Replace dotted keys (``"semi_axle.alpha_backlash"``) in a nested dict in place.

    Unknown keys raise SpecError; the result still has to be validated.
    """
    for dkey, value in overrides.items():
        parts = dkey.split(".")
        shown = f"{key_prefix}{_key(dkey) if key_prefix else dkey}"
        node: Any = data
        model: type[BaseModel] | None = root
        for i, part in enumerate(parts):
            fields = model.model_fields if model is not None else {}
            if part not in fields or not isinstance(node, dict):
                allowed = ", ".join(
                    f"{'.'.join(parts[:i] + [k])}" for k in fields
                ) if fields else "(none)"
                raise spec_error(
                    file, shown, "unknown key", value,
                    f"use a dotted key of the spec; allowed here: {allowed}",
                )
            if i == len(parts) - 1:
                if _submodels(fields[part].annotation):
                    sub = _submodels(fields[part].annotation)[0]
                    raise spec_error(
                        file, shown, "names a whole table, not a single value", value,
                        f"override one value, e.g. {dkey}.{next(iter(sub.model_fields))}",
                    )
                old = node.get(part)
                if isinstance(old, int) and not isinstance(old, bool) and isinstance(value, float) and value.is_integer():
                    value = int(value)
                node[part] = value
            else:
                subs = _submodels(fields[part].annotation)
                if not subs:
                    raise spec_error(
                        file, shown, f"{'.'.join(parts[: i + 1])} is a value, not a table", value,
                        f"use {'.'.join(parts[: i + 1])} as the key",
                    )
                model = subs[0]
                node = node.setdefault(part, {})
    return data


__all__ = [
    "Int",
    "NonNeg",
    "Num",
    "Pos",
    "SpecDocument",
    "SpecModel",
    "Str",
    "apply_dotted",
    "dotted",
    "fmt_value",
    "list_check",
    "problem",
    "read_toml",
    "repo_root",
    "require_order",
    "require_same_length",
    "spec_error",
    "validate_model",
]
