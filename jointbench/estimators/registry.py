"""Estimators by name, built from keyword arguments or from a TOML config file.

A new estimator is one module with an :class:`~jointbench.estimators.base.Estimator`
dataclass, one line in ``_BUILTIN`` (or a call to :func:`register`) and one file in
``configs/estimators/``. The conformance suite, the studies and the benchmark then pick
it up by themselves.

Estimator config file format::

    [estimator]
    name = "pf"                 # a registered name
    label = "pf"                # optional: how studies and reports call it
    [params]                    # optional: hyperparameters, checked against the class
    particles = 512
"""

from __future__ import annotations

import dataclasses
import importlib
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from jointbench.estimators.base import Estimator
from jointbench.estimators.params import choices


class ConfigError(ValueError):
    """A config file or value is invalid; the message names the file, key and what is allowed."""


_BUILTIN: dict[str, str] = {
    "pf": "jointbench.estimators.pf:ParticleFilter",
    "ukf": "jointbench.estimators.ukf:UnscentedKalman",
    "dls-ik": "jointbench.estimators.dls_ik:DampedLeastSquaresIK",
    "passthrough": "jointbench.estimators.passthrough:SensorPassthrough",
    "geometric": "jointbench.estimators.geometric:GeometricAngles",
}
_REGISTERED: dict[str, type[Estimator]] = {}


def register(cls: type[Estimator]) -> type[Estimator]:
    """Register an estimator class under ``cls.name`` (usable as a decorator)."""
    if not cls.name:
        raise ValueError(f"{cls.__name__} has no 'name'")
    _REGISTERED[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    """Forget an estimator registered with :func:`register` (built-ins stay available)."""
    _REGISTERED.pop(name, None)


def names() -> list[str]:
    """Every registered estimator name."""
    return sorted(set(_BUILTIN) | set(_REGISTERED))


def get(name: str) -> type[Estimator]:
    """The estimator class registered as ``name``."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    if name not in _BUILTIN:
        raise ConfigError(f"unknown estimator {name!r}; registered: {', '.join(names())}")
    module, _, attr = _BUILTIN[name].partition(":")
    cls = getattr(importlib.import_module(module), attr)
    _REGISTERED[name] = cls
    return cls


def _type_ok(value: Any, annotation: Any) -> bool:
    """Whether a TOML value fits a dataclass field annotation (bool is not an int here)."""
    if isinstance(annotation, str):
        annotation = eval(annotation, vars(typing), {})  # noqa: S307 - our own annotations
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, a) for a in typing.get_args(annotation))
    if origin is typing.Literal:
        return value in typing.get_args(annotation)
    if annotation is type(None):
        return value is None
    if annotation is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if annotation is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if origin in (tuple, list):
        return isinstance(value, list | tuple)
    if isinstance(annotation, type):
        return isinstance(value, annotation)
    return True


def allowed_params(cls: type[Estimator]) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(cls) if f.init}


def build(name: str, params: dict[str, Any] | None = None, where: str = "") -> Estimator:
    """Build estimator ``name`` from hyperparameters, validating names, types and ranges.

    Types come from the class's field annotations and ranges from the same fields'
    declarations (:mod:`jointbench.estimators.params`, through ``check_params``).
    """
    prefix = f"{where}: " if where else ""
    try:
        cls = get(name)
    except ConfigError as e:
        raise ConfigError(f"{prefix}{e}") from None
    params = dict(params or {})
    fields = allowed_params(cls)
    hints = typing.get_type_hints(cls)  # Annotated stripped: the bare declared types
    for key, value in params.items():
        if key not in fields:
            raise ConfigError(
                f"{prefix}unknown parameter {key!r} for estimator {name!r}; "
                f"allowed: {', '.join(sorted(fields))}"
            )
        hint = hints.get(key, fields[key].type)
        # A choice (Literal) is named with its valid values by check_params below.
        if choices(hint) is None and not _type_ok(value, hint):
            raise ConfigError(
                f"{prefix}parameter {key!r} of {name!r} must be {hints.get(key)}, got {value!r}"
            )
        if isinstance(value, list):
            params[key] = tuple(value)
    estimator = cls(**params)
    try:
        estimator.check_params()
    except ValueError as e:
        raise ConfigError(f"{prefix}estimator {name!r}: {e}") from None
    return estimator


def parse_config(doc: dict, where: str) -> tuple[str, str, dict[str, Any]]:
    """(name, label, params) of an estimator config mapping, validated."""
    allowed_top = {"estimator", "params"}
    unknown = set(doc) - allowed_top
    if unknown:
        raise ConfigError(
            f"{where}: unknown table(s) {sorted(unknown)}; allowed: {sorted(allowed_top)}"
        )
    head = doc.get("estimator")
    if not isinstance(head, dict) or "name" not in head:
        raise ConfigError(f"{where}: missing [estimator] table with a 'name' key")
    unknown = set(head) - {"name", "label"}
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)} in [estimator]; allowed: label, name"
        )
    name = head["name"]
    if not isinstance(name, str):
        raise ConfigError(f"{where}: estimator.name must be a string")
    label = head.get("label", name)
    if not isinstance(label, str):
        raise ConfigError(f"{where}: estimator.label must be a string, got {label!r}")
    params = doc.get("params", {})
    if not isinstance(params, dict):
        raise ConfigError(f"{where}: [params] must be a table")
    build(name, params, where)  # validate now, at the edge
    return name, label, dict(params)


def load_config(path: str | Path) -> tuple[str, str, dict[str, Any]]:
    """Read and validate an estimator config file: (name, label, params)."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such estimator config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return parse_config(doc, str(path))


def from_config(path: str | Path) -> Estimator:
    name, _label, params = load_config(path)
    return build(name, params, str(path))


def to_config(estimator: Estimator, label: str | None = None) -> str:
    """TOML text that :func:`from_config` turns back into an equal estimator."""
    lines = ["[estimator]", f'name = "{estimator.name}"']
    if label:
        lines.append(f'label = "{label}"')
    lines.append("[params]")
    for key, value in estimator.get_params().items():
        if value is None:  # TOML has no null: leaving the key out keeps the default
            continue
        lines.append(f"{key} = {toml_value(value)}")
    return "\n".join(lines) + "\n"


def toml_value(value: Any) -> str:
    """A TOML literal for a scalar, string or flat sequence."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")
