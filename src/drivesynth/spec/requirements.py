"""Requirements spec: thresholds on driveability indices per scenario class.

A requirements file (``specs/requirements/*.toml``)::

    [requirements]
    name = "default"
    description = "..."

    [[requirement]]
    id = "shuffle_damping"
    description = "shuffle damping ratio after a pedal step"
    index = "damping_ratio"          # a column of indices.csv
    min = 0.1                        # or max = ...
    classes = ["tip_in", "tip_out"]  # default: every class
    controllers = "closed_loop"      # "all" | "open_loop" | "closed_loop" | ["name", ...]
    nan = "pass"                     # an undefined index: "fail" (default) or "pass"
    rationale = "why this threshold"

Validation as for the other specs (one-line SpecError naming the key). Index
names are checked against the verification's columns by
:meth:`Requirements.check_indices`, called by :mod:`drivesynth.verify`
(the spec layer does not import the verification).
"""

from __future__ import annotations

import difflib
import os
import re
from collections.abc import Callable, Iterable
from typing import Annotated, Literal

from pydantic import Discriminator, Field, Tag, model_validator

from drivesynth.spec.campaign import SCENARIO_CLASSES, ScenarioClass
from drivesynth.spec.common import Num, SpecDocument, SpecModel, Str, _Raw, problem, read_toml, spec_error

_ID = re.compile(r"^[A-Za-z0-9_.-]+$")


class RequirementsMeta(SpecModel):
    """[requirements]"""

    name: Str = Field(description="a short name of the requirement set")
    description: Str = Field(description="a one-line description of the requirement set")


class Requirement(SpecModel):
    """[[requirement]]: one threshold on one index."""

    id: Str = Field(description="a unique id of the requirement (letters, digits, _ . -)")
    description: Str = Field(description="a one-line description of what is required")
    index: Str = Field(description="the index (a column of indices.csv) the threshold applies to")
    max: Num | None = Field(default=None, description="the largest value allowed (exactly one of max / min)")
    min: Num | None = Field(default=None, description="the smallest value allowed (exactly one of max / min)")
    classes: Annotated[tuple[ScenarioClass, ...], Field(min_length=1)] | None = Field(
        default=None, description=f"the scenario classes it applies to ({', '.join(SCENARIO_CLASSES)}); default all")
    controllers: Annotated[
        Annotated[Literal["all", "open_loop", "closed_loop"], Tag("<group>")]
        | Annotated[tuple[Str, ...], Field(min_length=1), Tag("<list>")],
        Discriminator(lambda v: "<list>" if isinstance(v, (list, tuple)) else "<group>"),
    ] = Field(default="all",
              description='the controllers it applies to: "all", "open_loop", "closed_loop" or a list of names')
    nan: Literal["fail", "pass"] = Field(
        default="fail", description='the verdict on a case whose index is undefined (NaN): "fail" or "pass"')
    rationale: Str = Field(default="", description="why the threshold has this value")

    @model_validator(mode="after")
    def _cross(self) -> Requirement:
        if not _ID.match(self.id):
            raise problem("must be a plain id (letters, digits, _ . -)", "rename the requirement id",
                          got=self.id, key="id")
        if (self.max is None) == (self.min is None):
            raise problem("needs exactly one of max and min",
                          "give max = <largest value allowed> or min = <smallest value allowed>",
                          got=_Raw("both" if self.max is not None else "neither"), key="max")
        return self

    @property
    def sense(self) -> str:
        """``"max"`` or ``"min"``: which side of the threshold passes."""
        return "max" if self.max is not None else "min"

    @property
    def threshold(self) -> float:
        """The threshold, in the unit of the index (:data:`drivesynth.verify.catalogue.INDEX_UNITS`)."""
        return float(self.max if self.max is not None else self.min)  # type: ignore[arg-type]

    def applies_to(self, scenario_class: str, controller: str, controller_kind: str) -> bool:
        """Whether the requirement judges a case.

        Parameters
        ----------
        scenario_class : str
            The case's scenario class (one of ``SCENARIO_CLASSES``).
        controller : str
            The case's controller name.
        controller_kind : str
            Its kind (``"open_loop"`` or any closed-loop kind).

        Returns
        -------
        bool
            True if both the class and the controller are selected.
        """
        if self.classes is not None and scenario_class not in self.classes:
            return False
        c = self.controllers
        if c == "all":
            return True
        if c == "open_loop":
            return controller_kind == "open_loop"
        if c == "closed_loop":
            return controller_kind != "open_loop"
        return controller in c


class Requirements(SpecDocument):
    """A validated, immutable set of requirements."""

    requirements: RequirementsMeta = Field(description="the [requirements] table (name, description)")
    requirement: Annotated[tuple[Requirement, ...], Field(min_length=1)] = Field(
        description="the [[requirement]] entries")

    @model_validator(mode="after")
    def _cross(self) -> Requirements:
        seen: set[str] = set()
        for i, r in enumerate(self.requirement):
            if r.id in seen:
                raise problem("repeats an earlier requirement id", "give every requirement its own id",
                              got=r.id, key=("requirement", i, "id"))
            seen.add(r.id)
        return self

    @property
    def name(self) -> str:
        """The name of the requirement set."""
        return self.requirements.name

    def check_indices(self, known: Iterable[str], is_known: Callable[[str], bool] | None = None) -> None:
        """Check that every requirement's index is a known column.

        Parameters
        ----------
        known : iterable of str
            The known index names (the columns of indices.csv).
        is_known : callable, optional
            Accepts further names (e.g. the per-event columns ``e<k>.<key>``).

        Raises
        ------
        SpecError
            Naming ``requirement[i].index``, with the closest known name if there is one.
        """
        known = list(known)
        for i, r in enumerate(self.requirement):
            ok = r.index in known or (is_known is not None and is_known(r.index))
            if not ok:
                close = difflib.get_close_matches(r.index, known, n=1)
                hint = f"did you mean {close[0]}? " if close else ""
                raise spec_error(self.source, f"requirement[{i}].index", "unknown index", r.index,
                                 f"{hint}use a column of indices.csv, e.g. {', '.join(known[:8])} "
                                 "(docs/verification.md)")

    def check_controllers(self, names: Iterable[str], file_for_error: str | None = None) -> None:
        """Check that every controller a requirement names is one of the campaign's.

        Parameters
        ----------
        names : iterable of str
            The campaign's controller names.
        file_for_error : str, optional
            The campaign file, named in the message.

        Raises
        ------
        SpecError
            Naming ``requirement[i].controllers[j]``.
        """
        names = list(names)
        for i, r in enumerate(self.requirement):
            if isinstance(r.controllers, tuple):
                for j, c in enumerate(r.controllers):
                    if c not in names:
                        raise spec_error(self.source, f"requirement[{i}].controllers[{j}]",
                                         "is not a controller of the campaign" +
                                         (f" {file_for_error}" if file_for_error else ""), c,
                                         f'use "all", "open_loop", "closed_loop" or one of {", ".join(names)}')


def load_requirements(path: str | os.PathLike[str]) -> Requirements:
    """Load and validate a requirements TOML file.

    Parameters
    ----------
    path : str or path
        The requirements ``.toml`` file.

    Returns
    -------
    Requirements
        The validated requirements (index names are checked later, by the verification).

    Raises
    ------
    SpecError
        A one-line message naming the file and key of the first problem.
    """
    data = read_toml(path)
    if "requirements" not in data:
        raise spec_error(path, "requirements", "missing key: not a requirements spec", _Raw("no [requirements] table"),
                         "pass a requirements spec with a [requirements] table and [[requirement]] entries, "
                         "e.g. specs/requirements/default.toml")
    return Requirements.from_dict(data, source=path)


__all__ = ["Requirement", "Requirements", "RequirementsMeta", "load_requirements"]
