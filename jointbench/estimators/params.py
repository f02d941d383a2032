"""Declared hyperparameters: each constraint once, next to its field, checked generically.

An estimator's field is annotated ``Annotated[type, constraint, ...]``; ``Literal[...]``
types list the choices. :func:`check_params` reads the declarations and raises one
``ValueError`` naming the parameter, its value and what is allowed;
:func:`jointbench.estimators.registry.build` reads the same annotations for its type
checks, so there is no second copy of the constraints.

Constraints
-----------
:class:`Interval`
    A number in a range (optionally an integer, bool excluded).
:class:`AppliesWhen`
    The field means something only when another has one of some values: a value other
    than the default under any other setting is an error (the default always loads, so
    configs that spell it out stay valid).
:class:`Doc`
    The field's documentation (rendered into the class docstring's Parameters).
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal


@dataclass(frozen=True)
class Interval:
    """``low <= value <= high`` (each end open or closed; None: unbounded).

    Attributes
    ----------
    low, high : float or None
    closed : {"both", "left", "right", "neither"}
    integer : bool
        The value must be an int (not a bool).
    """

    low: float | None = None
    high: float | None = None
    closed: Literal["both", "left", "right", "neither"] = "both"
    integer: bool = False

    def describe(self) -> str:
        """The allowed range in words, e.g. ``"a finite number in (0, 1]"``."""
        kind = "an integer" if self.integer else "a finite number"
        if self.low is not None and self.high is not None:
            left = "[" if self.closed in ("both", "left") else "("
            right = "]" if self.closed in ("both", "right") else ")"
            return f"{kind} in {left}{self.low:g}, {self.high:g}{right}"
        if self.low is not None:
            op = ">=" if self.closed in ("both", "left") else ">"
            return f"{kind} {op} {self.low:g}"
        if self.high is not None:
            op = "<=" if self.closed in ("both", "right") else "<"
            return f"{kind} {op} {self.high:g}"
        return kind

    def admits(self, value: Any) -> bool:
        """Whether ``value`` is of the kind and in the range."""
        if isinstance(value, bool):
            return False
        if self.integer:
            if not isinstance(value, int) and not _is_numpy_integer(value):
                return False
        elif not isinstance(value, int | float) or not math.isfinite(value):
            return False
        if self.low is not None:
            if value < self.low or (value == self.low and self.closed in ("right", "neither")):
                return False
        if self.high is not None:
            if value > self.high or (value == self.high and self.closed in ("left", "neither")):
                return False
        return True


def _is_numpy_integer(value: Any) -> bool:
    import numpy as np

    return isinstance(value, np.integer)


@dataclass(frozen=True)
class AppliesWhen:
    """The field applies only when ``param`` is in ``values`` (see the module docstring)."""

    param: str
    values: tuple[Any, ...]

    def holds(self, estimator: Any) -> bool:
        """Whether the condition is met by ``estimator``'s current values."""
        return getattr(estimator, self.param) in self.values


@dataclass(frozen=True)
class AppliesAbove:
    """The field applies only when the number ``param`` exceeds ``threshold``."""

    param: str
    threshold: float

    def holds(self, estimator: Any) -> bool:
        """Whether ``estimator.param > threshold``."""
        return getattr(estimator, self.param) > self.threshold

    @property
    def values(self) -> str:
        return f"> {self.threshold:g}"


@dataclass(frozen=True)
class Doc:
    """The field's documentation: its meaning and units (numpydoc text)."""

    text: str


def declarations(cls: type) -> dict[str, tuple[Any, tuple[Any, ...]]]:
    """``{field: (bare type, metadata)}`` of a dataclass's init fields (empty otherwise).

    An annotation that cannot be resolved (a name local to where a stand-in class was
    defined) is kept as written, with no constraints.
    """
    if not dataclasses.is_dataclass(cls):
        return {}
    try:
        hints = typing.get_type_hints(cls, include_extras=True)
    except (NameError, TypeError):
        hints = {}
    out = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        hint = hints.get(f.name, f.type)
        meta: tuple[Any, ...] = ()
        if typing.get_origin(hint) is typing.Annotated:
            hint, *rest = typing.get_args(hint)
            meta = tuple(rest)
        out[f.name] = (hint, meta)
    return out


def choices(hint: Any) -> tuple[Any, ...] | None:
    """The values of a ``Literal[...]`` type, else None."""
    if typing.get_origin(hint) is Literal:
        return typing.get_args(hint)
    return None


def check_params(estimator: Any) -> None:
    """Raise ``ValueError`` naming the first hyperparameter that breaks its declaration.

    Checks, for every field: a ``Literal`` choice, each :class:`Interval`, then each
    :class:`AppliesWhen`/:class:`AppliesAbove` (a non-default value of a field whose
    condition fails).
    """
    cls = type(estimator)
    decl = declarations(cls)
    if not decl:
        return
    defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.init}
    for name, (hint, meta) in decl.items():
        value = getattr(estimator, name)
        valid = choices(hint)
        if valid is not None and (isinstance(value, bool) or value not in valid):
            raise ValueError(
                f"{name}: unknown value {value!r}; valid: " + ", ".join(repr(v) for v in valid)
            )
        for m in meta:
            if isinstance(m, Interval) and not m.admits(value):
                raise ValueError(f"{name} must be {m.describe()}, got {value!r}")
    for name, (_hint, meta) in decl.items():
        value = getattr(estimator, name)
        for m in meta:
            if isinstance(m, AppliesWhen | AppliesAbove) and not m.holds(estimator):
                if value != defaults[name]:
                    wanted = (
                        m.values
                        if isinstance(m, AppliesAbove)
                        else " or ".join(repr(v) for v in m.values)
                    )
                    raise ValueError(
                        f"{name}={value!r} does not apply with "
                        f"{m.param}={getattr(estimator, m.param)!r} "
                        f"(only with {m.param} {wanted}); leave it at its default "
                        f"{defaults[name]!r}"
                    )


def render_parameters(cls: type) -> str:
    """The numpydoc ``Parameters`` section of ``cls``'s declared fields."""
    lines = ["Parameters", "----------"]
    defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.init}
    for name, (hint, meta) in declarations(cls).items():
        valid = choices(hint)
        if valid is not None:
            kind = "{" + ", ".join(repr(v) for v in valid) + "}"
        else:
            kind = getattr(hint, "__name__", str(hint))
        lines.append(f"{name} : {kind}, default {defaults[name]!r}")
        for m in meta:  # the meaning first, then the declared constraints
            if isinstance(m, Doc):
                lines.extend("    " + line for line in m.text.strip().splitlines())
        for m in meta:
            if isinstance(m, Interval):
                lines.append(f"    Must be {m.describe()}.")
            elif isinstance(m, AppliesWhen):
                wanted = " or ".join(repr(v) for v in m.values)
                lines.append(f"    Applies only with ``{m.param}`` {wanted}.")
            elif isinstance(m, AppliesAbove):
                lines.append(f"    Applies only with ``{m.param}`` {m.values}.")
    return "\n".join(lines)


#: The line of a class docstring that :func:`documented` replaces by the Parameters section.
PARAMETERS_MARKER = "{parameters}"


def documented(cls: type) -> type:
    """Class decorator: render the declared fields into the docstring's Parameters section.

    The docstring holds a line ``{parameters}`` (indented as the docstring) where the
    section goes; without it the docstring is left alone (e.g. under ``python -OO``).
    """
    doc = cls.__doc__
    if not doc or PARAMETERS_MARKER not in doc:
        return cls
    lines = doc.splitlines()
    out = []
    for line in lines:
        if line.strip() == PARAMETERS_MARKER:
            indent = line[: len(line) - len(line.lstrip())]
            out.extend(indent + r if r else "" for r in render_parameters(cls).splitlines())
        else:
            out.append(line)
    cls.__doc__ = "\n".join(out)
    return cls
