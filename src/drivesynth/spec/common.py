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


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and parse a TOML file.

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
        One line for every failure: missing, unreadable, not UTF-8, a TOML syntax error (with its line).
    """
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
    """The repository root.

    Returns
    -------
    Path or None
        The first parent of this file holding specs/vehicles/default.toml, else ``$DRIVESYNTH_ROOT``
        if it holds it, else None.
    """
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / DEFAULT_VEHICLE_REL).is_file():
            return parent
    env = os.environ.get("DRIVESYNTH_ROOT")
    if env and (Path(env) / DEFAULT_VEHICLE_REL).is_file():
        return Path(env)
    return None


def require_root(what: str) -> Path:
    """The repository root, or a SpecError saying it cannot be found.

    Parameters
    ----------
    what : str
        What the root is needed for, for the message (e.g. ``"specs/vehicles/default.toml"``).

    Returns
    -------
    Path
        The repository root (see :func:`repo_root`).

    Raises
    ------
    SpecError
        If there is none; the fix is to set ``DRIVESYNTH_ROOT``.
    """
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
    "DEFAULT_VEHICLE_REL",
    "NOTHING",
    "SCENARIOS_REL",
    "TAG_PREFIX",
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
    "forbid_unknown",
    "list_check",
    "problem",
    "read_toml",
    "repo_root",
    "require_order",
    "require_root",
    "require_same_length",
    "spec_error",
    "validate_model",
]
