"""Declared schemas of the TOML files, and the one-line message of a validation error.

Every file jointbench reads (study, training, estimator and noise-model files) is
declared as pydantic models deriving from :class:`Schema`: strict types (``true`` is not
a number, ``1`` is not a string), ``extra="forbid"`` (an unknown key fails),
``Literal`` choices and field constraints (``gt=0``...). :func:`validate` checks one
table against its model and turns pydantic's :class:`~pydantic.ValidationError` into
one line that names the file, the key and what is allowed::

    my-study.toml: alignment.offset: 'mean' is not allowed; allowed: none, first-frames, trial-mean
    my-study.toml: executor.workers must be positive, got 0 (set on the command line)
    my-study.toml: unknown key 'study.seed'; allowed in [study]: name, description, seeds

Field metadata the messages use (``Field(json_schema_extra=...)``, see :func:`rule`):
``message``, which replaces the text after the key for any error but a type error
(``{value}`` is the value given), and ``hint``, said when a required key is missing.
Checks that need more than one field, or the file system, stay in the code that builds
the settings from the validated models.
"""

from __future__ import annotations

import types
import typing
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError
from pydantic.fields import FieldInfo
from pydantic_core import PydanticCustomError

from jointbench.types.errors import ConfigError, JointbenchError

__all__ = ["Schema", "ValidationError", "describe", "not_allowed", "one_of", "rule", "validate"]


class Schema(BaseModel):
    """Base of every file schema: strict types, unknown keys forbidden, immutable."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


M = TypeVar("M", bound=Schema)


def rule(message: str | None = None, hint: str | None = None) -> dict[str, str]:
    """Field metadata for the messages: ``Field(json_schema_extra=rule(...))``.

    Parameters
    ----------
    message : str, optional
        Replaces the default text after the key for a value that has the right type but
        breaks a constraint, e.g. ``"must be numbers from 1 (e.g. [2, 5]), got {value}"``.
    hint : str, optional
        What to give, said when the key is required and missing.
    """
    return {k: v for k, v in (("message", message), ("hint", hint)) if v is not None}


def not_allowed(value: Any, allowed: Sequence[Any]) -> PydanticCustomError:
    """The error a validator raises for a value outside a set known only at run time."""
    return PydanticCustomError(
        "not_allowed", "{value!r} is not allowed", {"value": value, "allowed": list(allowed)}
    )


def one_of(allowed: Callable[[], Collection[Any]]) -> Callable[[Any], Any]:
    """An ``AfterValidator`` accepting the values ``allowed()`` returns when it runs.

    For choices that are registered at run time (executors), where ``Literal`` cannot
    be written down at import.
    """

    def check(value: Any) -> Any:
        choices = list(allowed())
        if value not in choices:
            raise not_allowed(value, choices)
        return value

    return check


def describe(value: Any) -> str:
    """A value as messages show it: its TOML kind and (shortened) text."""
    kind = {
        bool: "a boolean",
        int: "an integer",
        float: "a number",
        str: "a string",
        list: "an array",
        dict: "a table",
    }.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{kind} ({text if len(text) <= 60 else text[:57] + '...'})"


def validate(
    model: type[M],
    doc: Any,
    *,
    file: str,
    prefix: str = "",
    table: str | None = None,
    set_keys: Collection[str] = (),
    error: type[JointbenchError] = ConfigError,
    unknown_first: bool = False,
) -> M:
    """``doc`` checked against ``model``; on failure one ``error`` naming file and key.

    Parameters
    ----------
    model : type of Schema
    doc : object
        The parsed TOML table (a dict; anything else is reported as not a table).
    file : str
        Named first in every message.
    prefix : str
        Dotted path of ``doc`` in its file (``"data"``, ``"estimators.0"``); empty for
        the top level.
    table : str, optional
        How the unknown-key message names the table (default ``prefix``).
    set_keys : collection of str
        Dotted keys given with ``--set``: a message about one says so.
    error : type
        The exception raised.
    unknown_first : bool
        Report an unknown key before a bad value (the noise-model file's order).

    Raises
    ------
    JointbenchError
        Of type ``error``, with one line: ``FILE: KEY: what is wrong (allowed: ...)``.
    """
    if not isinstance(doc, dict):
        where = f"'{prefix}' must be a table" if prefix else "the file must hold a table"
        raise error(f"{file}: {where}, got {describe(doc)}")
    try:
        return model.model_validate(doc)
    except ValidationError as e:
        # Wrong values first, then unknown keys, then missing ones: a missing key is often
        # the consequence of a misspelt one (or of a changed ``source``).
        rank = {"extra_forbidden": -1 if unknown_first else 1, "missing": 2}
        errors = sorted(e.errors(), key=lambda d: rank.get(d["type"], 0))
        message, key = message_of(errors[0], model, doc, prefix, table)
        origin = " (set on the command line)" if key in set_keys else ""
        raise error(f"{file}: {message}{origin}") from None


# --- the message of one error ------------------------------------------------------------


def message_of(
    err: Any, model: type[Schema], doc: dict, prefix: str, table: str | None
) -> tuple[str, str]:
    """(message, dotted key) of one pydantic error dict of ``model`` validating ``doc``."""
    kind = err["type"]
    loc = tuple(err["loc"])
    if kind == "extra_forbidden":
        parent, parent_key = _walk_models(model, loc[:-1], prefix)
        full = _join(parent_key, loc[-1])
        name = table if (table is not None and parent_key == prefix) else parent_key
        where = f"in [{name}]" if name else "at the top level"
        allowed = ", ".join(parent.model_fields) if parent is not None else ""
        return f"unknown key '{full}'; allowed {where}: {allowed}", full
    target = _target(model, loc, prefix)
    full, info, annotation = target.key, target.info, target.annotation
    value = _value_at(doc, target.loc)
    extra = _extra(info, annotation)
    if kind == "missing":
        choices = _literal_values(annotation)
        if choices:
            return f"{full} is required; allowed: {_listing(choices)}", full
        hint = f" ({extra['hint'].format(key=full)})" if "hint" in extra else ""
        return f"{full} is required{hint}", full
    if target.is_model:
        return f"'{full}' must be a table, got {describe(value)}", full
    if kind in ("literal_error", "not_allowed"):
        choices = _literal_values(annotation) or err.get("ctx", {}).get("allowed", [])
        item = err["input"]
        if choices and not isinstance(item, type(choices[0])):
            return f"{full} must be {expected(annotation, info)}, got {describe(value)}", full
        return f"{full}: {item!r} is not allowed; allowed: {_listing(choices)}", full
    if _is_type_error(kind):
        return f"{full} must be {expected(annotation, info)}, got {describe(value)}", full
    if "message" in extra:
        return f"{full} {extra['message'].format(value=value)}", full
    ctx = err.get("ctx", {})
    if kind == "greater_than" and ctx.get("gt") == 0:
        return f"{full} must be positive, got {err['input']!r}", full
    if kind == "greater_than_equal" and ctx.get("ge") == 0:
        return f"{full} must be non-negative, got {err['input']!r}", full
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        words = {
            "greater_than": ("greater than", "gt"),
            "greater_than_equal": ("at least", "ge"),
            "less_than": ("less than", "lt"),
            "less_than_equal": ("at most", "le"),
        }[kind]
        bound = ctx[words[1]]
        bound = f"{bound:g}" if isinstance(bound, int | float) else repr(bound)
        return f"{full} must be {words[0]} {bound}, got {err['input']!r}", full
    if kind == "finite_number":
        return f"{full} must be a finite number, got {err['input']!r}", full
    if kind == "too_short" and ctx.get("min_length") == 1:
        return f"{full} must be {expected(annotation, info)}, got {describe(value)}", full
    return f"{full}: {err['msg']}", full


@dataclass(frozen=True)
class _Target:
    """Where an error points: the key it is reported at and what is declared there."""

    key: str  # dotted, with the prefix
    loc: tuple  # the path of the reported value in the validated document
    info: FieldInfo | None  # the model field declared there, if it is one
    annotation: Any  # the type declared there
    is_model: bool  # a table declared as a model


def _target(model: type[Schema], loc: tuple, prefix: str) -> _Target:
    """Follow ``loc`` through the declared models down to the key to report.

    Errors inside an array of plain values are reported at the array (``data.subjects
    must be an array of integers``); arrays of tables and tables of values go deeper.
    """
    current: Any = model
    key, info, annotation = prefix, None, model
    for depth, part in enumerate(loc):
        origin, args = typing.get_origin(current), typing.get_args(current)
        if isinstance(current, type) and issubclass(current, Schema):
            field = current.model_fields.get(str(part))
            if field is None:
                return _Target(key, loc[:depth], info, annotation, False)
            key, info, annotation = _join(key, part), field, field.annotation
            current = _strip_optional(annotation)
        elif origin is list and args:
            item = _strip_optional(args[0])
            if not (isinstance(item, type) and issubclass(item, Schema)):
                # A plain array: report at the array; one of its elements failed.
                return _Target(key, loc[:depth], info, annotation, False)
            key, info, annotation, current = _join(key, part), None, item, item
        elif origin is dict and len(args) == 2:
            key, annotation = _join(key, part), args[1]
            info = _annotated_info(annotation)
            current = _strip_optional(annotation)
        else:
            return _Target(key, loc[:depth], info, annotation, False)
    is_model = isinstance(current, type) and issubclass(current, Schema)
    return _Target(key, loc, info, annotation, is_model)


def _walk_models(model: type[Schema], loc: tuple, prefix: str) -> tuple[type[Schema] | None, str]:
    """The model declared at ``loc`` (a table) and its dotted key."""
    target = _target(model, loc, prefix) if loc else None
    if target is None:
        return model, prefix
    inner = _strip_optional(target.annotation)
    if isinstance(inner, type) and issubclass(inner, Schema):
        return inner, target.key
    return None, target.key


def _is_type_error(kind: str) -> bool:
    return kind.endswith("_type") or kind == "int_from_float"


def _join(prefix: str, part: Any) -> str:
    return f"{prefix}.{part}" if prefix else str(part)


def _value_at(doc: Any, loc: Sequence[Any]) -> Any:
    for part in loc:
        try:
            doc = doc[part]
        except (KeyError, IndexError, TypeError):
            return None
    return doc


def _extra(info: FieldInfo | None, annotation: Any) -> dict[str, str]:
    """The :func:`rule` metadata of a field, also when declared inside ``X | None``."""
    candidates = [info, _annotated_info(annotation)]
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        candidates += [_annotated_info(a) for a in typing.get_args(annotation)]
    for candidate in candidates:
        extra = getattr(candidate, "json_schema_extra", None)
        if isinstance(extra, dict) and extra:
            return extra
    return {}


def _strip_annotated(annotation: Any) -> Any:
    while typing.get_origin(annotation) is typing.Annotated:
        annotation = typing.get_args(annotation)[0]
    return annotation


def _annotated_info(annotation: Any) -> FieldInfo | None:
    if typing.get_origin(annotation) is typing.Annotated:
        for meta in typing.get_args(annotation)[1:]:
            if isinstance(meta, FieldInfo):
                return meta
    return None


def _strip_optional(annotation: Any) -> Any:
    annotation = _strip_annotated(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        if len(args) == 1:
            return _strip_annotated(args[0])
    return annotation


def _literal_values(annotation: Any) -> list[Any]:
    inner = _strip_optional(annotation)
    if typing.get_origin(inner) is list:
        inner = _strip_optional(typing.get_args(inner)[0])
    if typing.get_origin(inner) is typing.Literal:
        return list(typing.get_args(inner))
    return []


def _listing(values: Sequence[Any]) -> str:
    return ", ".join(map(str, values))


def expected(annotation: Any, info: FieldInfo | None = None) -> str:
    """What a declared type accepts, in the words of the messages (``"an integer"``)."""
    meta = _annotated_info(annotation)
    inner = _strip_optional(annotation)
    min_length = _min_length(meta) or _min_length(info)
    if inner is bool:
        return "true or false"
    if inner is int:
        return "an integer"
    if inner is float:
        return "a number"
    if inner is str or typing.get_origin(inner) is typing.Literal:
        return "a string"
    if inner is dict or typing.get_origin(inner) is dict:
        return "a table"
    if isinstance(inner, type) and issubclass(inner, Schema):
        return "a table"
    if inner is list or typing.get_origin(inner) is list:
        args = typing.get_args(inner)
        item = _strip_optional(args[0]) if args else Any
        words = {int: "integers", float: "numbers", str: "strings"}
        if typing.get_origin(item) is typing.Literal:
            of = " of strings"
        elif typing.get_origin(item) is list:
            sub = typing.get_args(item)
            of = f" of arrays of {words.get(_strip_optional(sub[0]), 'values')}" if sub else ""
        else:
            of = f" of {words[item]}" if item in words else ""
        return f"a non-empty array{of}" if min_length == 1 else f"an array{of}"
    return getattr(inner, "__name__", str(inner))


def _min_length(info: FieldInfo | None) -> int | None:
    if info is None:
        return None
    for meta in info.metadata:
        if getattr(meta, "min_length", None) is not None:
            return meta.min_length
    return None
