"""Shared machinery for the TOML spec loaders: scalar types, models, validator checks, files.

pydantic does the validation (strict scalar types, ``extra='forbid'``,
frozen models); every problem ends up as one
:class:`drivesynth.base.errors.SpecError` whose message is a single line::

    <file>: <dotted.key>: <what is wrong> (got <value>); fix: <how to fix>

built by :mod:`drivesynth.spec.messages` (:func:`spec_error`,
:func:`validate_model`, re-exported here). Field descriptions
(``Field(description=...)``) say what a value is and in which unit; the fix
hints are built from them.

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
)
from pydantic_core import PydanticCustomError

from drivesynth.spec.messages import (
    NOTHING,
    TAG_PREFIX,
    _count,
    _key,
    _Raw,
    _submodels,
    dotted,
    fmt_value,
    spec_error,
    validate_model,
)

# --------------------------------------------------------------------------
# Scalar types. Strict: no str -> number coercion, bools are not numbers,
# ints are accepted where a float is expected, nan / inf are rejected.
# --------------------------------------------------------------------------

Num = Annotated[float, Strict(), AllowInfNan(False)]
#: true or false only (pydantic's lax bool would take "yes", "off", 1 or 0 for a boolean)
Bool = Annotated[bool, Strict()]
Pos = Annotated[Num, Field(gt=0)]
NonNeg = Annotated[Num, Field(ge=0)]
Int = Annotated[int, Strict()]
Str = Annotated[str, Strict()]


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

    Parameters
    ----------
    msg : str
        What is wrong, e.g. ``"must be > idle_speed = 73.41"``.
    fix : str
        How to fix it; may contain ``{desc}``, replaced by the field description.
    got : Any, optional
        The offending value, shown in the message (a ``_Raw`` text as is).
    key : str or tuple of (str or int), optional
        Appended to the error location, relative to where it is raised (e.g. ``"mu_s"``
        from a section-level check, or ``("friction_torque", 2)``).

    Returns
    -------
    PydanticCustomError
        To be raised inside a validator; :func:`validate_model` turns it into the one-line message.
    """
    ctx = {"msg": msg, "fix": fix, "got": got, "key": key}
    return PydanticCustomError("spec", "{msg}", ctx)


def forbid_unknown(v: Any, model: type[SpecModel], table: str) -> None:
    """An unknown key in an inline table, reported with the allowed keys (before validation).

    Parameters
    ----------
    v : Any
        The raw value of the table (anything but a dict passes).
    model : type of SpecModel
        The model the table is validated as; its field names and aliases are the allowed keys.
    table : str
        How the table is named in the fix hint, e.g. ``"a distribution"``.

    Raises
    ------
    PydanticCustomError
        A :func:`problem` naming the first unknown key, with the closest allowed key if there is one.
    """
    if isinstance(v, dict):
        for k in v:
            if k not in model.model_fields and not any(f.alias == k for f in model.model_fields.values()):
                allowed = [f.alias or n for n, f in model.model_fields.items()]
                close = difflib.get_close_matches(str(k), allowed, n=1)
                hint = f"did you mean {close[0]}? " if close else ""
                raise problem("unknown key", f"{hint}remove it or rename it; allowed keys in {table}: "
                              f"{', '.join(allowed)}", got=v[k], key=str(k))


def list_check(
    *,
    n: int | None = None,
    min_n: int | None = None,
    increasing: bool = False,
    decreasing: bool = False,
    first: float | None = None,
) -> AfterValidator:
    """Length / ordering checks for a tuple field, as an ``AfterValidator``.

    Parameters
    ----------
    n : int, optional
        The exact number of entries.
    min_n : int, optional
        The least number of entries.
    increasing, decreasing : bool, optional
        The entries must be strictly increasing / decreasing.
    first : float, optional
        The value the first entry must have (in the unit of the field).

    Returns
    -------
    AfterValidator
        For ``Annotated[tuple[...], list_check(...)]``.
    """

    def check(v: Sequence[float]) -> Sequence[float]:
        if n is not None and len(v) != n:
            raise problem(
                f"must have exactly {_count(n)}, has {len(v) or 'none'}",
                f"give {{desc}} as a list of exactly {_count(n, 'number')}",
                got=v,
            )
        if min_n is not None and len(v) < min_n:
            raise problem(
                f"must have at least {_count(min_n)}, has {len(v) or 'none'}",
                f"give {{desc}} as a list of at least {_count(min_n, 'number')}",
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
    """In a model validator: field ``key`` must be ``op`` field ``other``.

    Parameters
    ----------
    model : BaseModel
        The model being validated.
    key, other : str
        The two field names (values in the same unit).
    op : {">", "<", "<="}
        The required order.
    fix : str
        The fix hint.

    Raises
    ------
    PydanticCustomError
        ``<key>: must be <op> <other> = <value>``.
    """
    value, bound = getattr(model, key), getattr(model, other)
    if not _ORDER[op](value, bound):
        raise problem(f"must be {op} {other} = {fmt_value(bound)}", fix, got=value, key=key)


def require_same_length(model: BaseModel, key: str, axis: str, fix: str) -> None:
    """In a model validator: the list field ``key`` must have one entry per entry of ``axis``.

    Parameters
    ----------
    model : BaseModel
        The model being validated.
    key, axis : str
        The list field and the axis it is tabulated over.
    fix : str
        The fix hint.

    Raises
    ------
    PydanticCustomError
        If the lengths differ.
    """
    values, ref = getattr(model, key), getattr(model, axis)
    if len(values) != len(ref):
        raise problem(
            f"must have the same length as {axis} ({len(ref)}), has {len(values)}",
            fix,
            got=values, key=key,
        )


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
        """Validate a parsed TOML document.

        Parameters
        ----------
        data : Any
            The parsed TOML document.
        source : str or path, optional
            The file it came from (errors name it).

        Returns
        -------
        SpecDocument
            The validated, immutable document.

        Raises
        ------
        SpecError
            On any problem.
        """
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
        """The file the document came from (``"<memory>"`` if none)."""
        return self._source

    def __eq__(self, other: object) -> bool:
        """Equal content (``source`` and caches ignored)."""
        if not isinstance(other, SpecDocument):
            return NotImplemented
        return type(self) is type(other) and self.__dict__ == other.__dict__

    def __hash__(self) -> int:
        """The hash of :attr:`spec_hash` (content only)."""
        return hash(self.spec_hash)

    def canonical_json(self) -> str:
        """The validated content as JSON: sorted keys, no white space, ``source`` excluded."""
        return json.dumps(self.model_dump(mode="json"), sort_keys=True, separators=(",", ":"), allow_nan=False)

    @property
    def spec_hash(self) -> str:
        """The sha256 of :meth:`canonical_json`, as 64 hex digits."""
        if self._hash is None:
            self._hash = hashlib.sha256(self.canonical_json().encode("utf-8")).hexdigest()
        return self._hash


# --------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------

_AT_LINE = re.compile(r"\s*\(at line (\d+), column (\d+)\)\s*$")
_AT_END = re.compile(r"\s*\(at end of document\)\s*$")


#: The byte order mark some editors put at the start of a UTF-8 file; TOML does not allow it, so it is dropped.
BOM = "\ufeff"

_LIST_AT_MOST = 40


def listing(folder: str | os.PathLike[str], suffix: str = ".toml", *, stems: bool = False) -> str:
    """What a folder holds, for a "not found" message.

    Parameters
    ----------
    folder : str or path
        The folder that was looked in.
    suffix : str, optional
        The kind of file that was looked for (``".toml"``, ``".json"``).
    stems : bool, optional
        Name the files without their suffix (names a bare-name lookup accepts).

    Returns
    -------
    str
        ``"folder F holds a, b, c"``, ``"folder F holds no .toml file"`` or ``"folder F does not exist"``
        (F absolute; at most 40 names, then how many more).
    """
    d = Path(folder).absolute()
    if not d.is_dir():
        return f"folder {d} does not exist" if not d.exists() else f"{d} is a file, not a folder"
    names = sorted((q.stem if stems else q.name) for q in d.iterdir() if q.is_file() and q.suffix == suffix)
    if not names:
        return f"folder {d} holds no {suffix} file"
    more = f" and {len(names) - _LIST_AT_MOST} more" if len(names) > _LIST_AT_MOST else ""
    return f"folder {d} holds {', '.join(names[:_LIST_AT_MOST])}{more}"


def closest(name: str, folder: str | os.PathLike[str], suffix: str = ".toml", *, stems: bool = False) -> str:
    """``"did you mean X? "`` for the file of ``folder`` whose name is closest to ``name``, else ``""``.

    Parameters
    ----------
    name : str
        The name that was not found.
    folder : str or path
        The folder to look in.
    suffix : str, optional
        The kind of file.
    stems : bool, optional
        Compare and name without the suffix.

    Returns
    -------
    str
        The hint, ending in a space, or the empty string.
    """
    d = Path(folder)
    if not d.is_dir():
        return ""
    files = {q.stem: q for q in d.iterdir() if q.is_file() and q.suffix == suffix}
    close = difflib.get_close_matches(Path(name).stem, list(files), n=1)   # by stem: every name ends alike
    if not close:
        return ""
    return f"did you mean {close[0] if stems else files[close[0]].name}? "


def read_text(path: str | os.PathLike[str], what: str = "spec") -> str:
    """Read a UTF-8 text file, without a leading byte order mark.

    Parameters
    ----------
    path : str or path
        The file.
    what : str, optional
        What the file is, for the fix hints (``"spec"``, ``"gain file"``).

    Returns
    -------
    str
        The text (a UTF-8 byte order mark at its start dropped).

    Raises
    ------
    SpecError
        One line for every failure: missing (naming the folder looked in and what it holds), a folder,
        unreadable, not UTF-8.
    """
    p = Path(path)
    label = str(path)
    suffix = p.suffix or ".toml"
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise spec_error(
            label, "(file)", "file not found", _Raw(str(p.absolute())),
            f"{closest(p.name, p.parent, suffix)}check the path ({listing(p.parent, suffix)})",
        ) from None
    except IsADirectoryError:
        raise spec_error(label, "(file)", "is a folder, not a file", _Raw(str(p.absolute())),
                         f"give the path of a {suffix} file ({listing(p, suffix)})") from None
    except OSError as exc:
        raise spec_error(label, "(file)", f"cannot be read: {exc.strerror or exc}", _Raw(str(p.absolute())),
                         "check the file permissions") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise spec_error(label, "(file)", "is not UTF-8 text", _Raw(f"byte {exc.start}"),
                         f"save the {what} as UTF-8 text") from None
    return text[1:] if text.startswith(BOM) else text


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and parse a TOML file: the one place where the product parses TOML.

    A UTF-8 byte order mark at the start of the file is dropped (some editors write one; TOML itself
    does not allow it).

    Parameters
    ----------
    path : str or path
        The TOML file.

    Returns
    -------
    dict
        The parsed document.

    Raises
    ------
    SpecError
        One line for every failure: missing, unreadable, not UTF-8 (:func:`read_text`), a TOML syntax
        error (with its line).
    """
    label = str(path)
    text = read_text(path)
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


DEFAULT_VEHICLE_REL = Path("specs") / "vehicles" / "default.toml"


def apply_dotted(
    data: dict[str, Any],
    overrides: dict[str, Any],
    root: type[BaseModel],
    file: str,
    key_prefix: str = "",
) -> dict[str, Any]:
    """Replace dotted keys (``"semi_axle.alpha_backlash"``) in a nested dict in place.

    Parameters
    ----------
    data : dict
        The nested dict (a ``model_dump(mode="json")``), changed in place.
    overrides : dict
        Dotted keys and their new values (in the SI unit of each key).
    root : type of BaseModel
        The model ``data`` is a dump of; its fields are the allowed keys.
    file : str
        The label errors name.
    key_prefix : str, optional
        Prepended to the dotted key in the messages (e.g. ``"plant.overrides."``).

    Returns
    -------
    dict
        ``data``; it still has to be validated.

    Raises
    ------
    SpecError
        For an unknown key, a key naming a whole table or a key below a value.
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
                if (isinstance(old, int) and not isinstance(old, bool)
                        and isinstance(value, float) and value.is_integer()):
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
    "toml_key",
    "toml_value",
    "DEFAULT_VEHICLE_REL",
    "NOTHING",
    "TAG_PREFIX",
    "Bool",
    "Int",
    "NonNeg",
    "Num",
    "Pos",
    "SpecDocument",
    "SpecModel",
    "Str",
    "BOM",
    "apply_dotted",
    "closest",
    "dotted",
    "fmt_value",
    "forbid_unknown",
    "list_check",
    "listing",
    "problem",
    "read_text",
    "read_toml",
    "require_order",
    "require_same_length",
    "spec_error",
    "validate_model",
]


_TOML_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def toml_key(k: str) -> str:
    """A TOML key: bare when it may be, quoted otherwise (dotted parameter keys)."""
    return k if _TOML_BARE_KEY.match(k) else toml_value(k)


def toml_value(v: Any) -> str:
    """One TOML value: boolean, string, inline table, array or number (floats with ``repr``: exact)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{toml_key(str(k))} = {toml_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, int):
        return repr(int(v))
    f = float(v)
    if math.isnan(f):
        return "nan"
    if math.isinf(f):
        return "inf" if f > 0 else "-inf"
    return repr(f)
