"""Estimators by name, built from keyword arguments or from a TOML config file.

A new estimator is one module with an :class:`~jointbench.estimators.base.Estimator`
dataclass, one line in ``_BUILTIN`` (or a call to :func:`register`) and one file in
``configs/estimators/``. The conformance suite, the studies and the benchmark then pick
it up by themselves.

Each class says whether it is **online** (``Estimator.online``, default True: what
:func:`~jointbench.estimators.base.stream` yields is final) or **offline** (a smoother:
``pf-ffbsi``, ``ukf-rts``); :func:`is_online` and :func:`describe` (``jointbench
estimators``) say which.

Estimator config file format (declared by :class:`EstimatorFile`)::

    [estimator]
    name = "pf"                 # a registered name
    label = "pf"                # optional: how studies and reports call it
    noise = "trained"           # optional: tuned for a trained noise model (see below)
    [params]                    # optional: hyperparameters, checked against the class
    particles = 512

``noise = "trained"`` declares that the configuration was tuned for a noise model trained
on recordings (``jointbench train``), not the paper's Table 1: a study refuses to run it on
the paper's (:func:`jointbench.evaluation.studies.config.parse_study` names the file, the
key and how to give one), as does ``jointbench run`` without ``--noise``. The word is the
one a study's ``[[estimators]] noise = "trained"`` uses for its leave-subject-out models.
"""

from __future__ import annotations

import dataclasses
import importlib
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import tomli_w
from pydantic import Field

from jointbench.estimators.base import Estimator
from jointbench.estimators.params import choices
from jointbench.types.errors import ConfigError
from jointbench.types.schema import Schema, rule, validate

_BUILTIN: dict[str, str] = {
    "pf": "jointbench.estimators.pf:ParticleFilter",
    "ukf": "jointbench.estimators.ukf:UnscentedKalman",
    "dls-ik": "jointbench.estimators.dls_ik:DampedLeastSquaresIK",
    "passthrough": "jointbench.estimators.passthrough:SensorPassthrough",
    "geometric": "jointbench.estimators.geometric:GeometricAngles",
    # Offline (``online = False``): smoothers whose final estimates come after the last frame.
    "pf-ffbsi": "jointbench.estimators.pf.ffbsi_filter:FFBSiParticleFilter",
    "ukf-rts": "jointbench.estimators.ukf_rts:UnscentedRTS",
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


def is_online(name: str) -> bool:
    """Whether estimator ``name`` is online: :func:`~jointbench.estimators.base.stream`
    yields its final estimates. False for a smoother (``pf-ffbsi``, ``ukf-rts``), whose
    estimates of a frame are revised after the last frame, in
    :func:`~jointbench.estimators.base.run`."""
    return bool(get(name).online)


def describe() -> list[tuple[str, str, str]]:
    """Every registered estimator as ``(name, "online" | "offline", one-line summary)``."""
    rows = []
    for name in names():
        cls = get(name)
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        rows.append((name, "online" if cls.online else "offline", summary))
    return rows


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


#: An estimator file's ``noise = "trained"``: tuned for a trained noise model (the word a
#: study's ``[[estimators]] noise = "trained"`` uses for its leave-subject-out models).
TRAINED_NOISE = "trained"
#: What an estimator config file may declare of the noise model it needs.
NOISE_DECLARATIONS = (TRAINED_NOISE,)


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """An estimator config file, validated.

    Attributes
    ----------
    name, label : str
        Registered name; how tables call it (default: the name).
    params : dict
        Hyperparameters, checked against the class.
    noise : str or None
        ``"trained"`` if the file declares it needs a trained noise model, else None.
    """

    name: str
    label: str
    params: dict[str, Any]
    noise: str | None = None


class EstimatorHead(Schema):
    """The ``[estimator]`` table of an estimator config file."""

    name: Annotated[str, Field(json_schema_extra=rule(hint="a registered estimator name"))]
    label: str | None = None  # default: the name
    # "trained": tuned for a trained noise model; refused with the paper's (module doc).
    noise: Literal[NOISE_DECLARATIONS] | None = None


class EstimatorFile(Schema):
    """An estimator config file (format: the module docstring).

    ``params`` are checked against the estimator's own hyperparameters by :func:`build`.
    """

    estimator: Annotated[
        EstimatorHead, Field(json_schema_extra=rule(hint="a table with a registered 'name'"))
    ]
    params: dict[str, Any] = {}


def parse_config_doc(doc: dict, where: str) -> EstimatorConfig:
    """An estimator config mapping, validated, with its declarations.

    Raises
    ------
    ConfigError
        One line naming ``where``, the key and what is allowed.
    """
    parsed = validate(EstimatorFile, doc, file=where)
    name = parsed.estimator.name
    label = parsed.estimator.label if parsed.estimator.label is not None else name
    params = dict(parsed.params)
    build(name, params, where)  # validate now, at the edge
    return EstimatorConfig(name, label, params, parsed.estimator.noise)


def parse_config(doc: dict, where: str) -> tuple[str, str, dict[str, Any]]:
    """(name, label, params) of an estimator config mapping, validated
    (:func:`parse_config_doc` without the declarations)."""
    c = parse_config_doc(doc, where)
    return c.name, c.label, c.params


def read_config(path: str | Path) -> EstimatorConfig:
    """Read and validate an estimator config file, declarations included."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such estimator config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return parse_config_doc(doc, str(path))


def load_config(path: str | Path) -> tuple[str, str, dict[str, Any]]:
    """Read and validate an estimator config file: (name, label, params)."""
    c = read_config(path)
    return c.name, c.label, c.params


def from_config(path: str | Path) -> Estimator:
    name, _label, params = load_config(path)
    return build(name, params, str(path))


def to_config(estimator: Estimator, label: str | None = None) -> str:
    """TOML text that :func:`from_config` turns back into an equal estimator."""
    head = {"name": estimator.name, **({"label": label} if label else {})}
    # TOML has no null: leaving a None out keeps the default.
    params = {k: v for k, v in estimator.get_params().items() if v is not None}
    return tomli_w.dumps({"estimator": head, "params": params})


def toml_value(value: Any) -> str:
    """A TOML literal for a scalar, string or flat sequence, as shown in labels.

    Studies name swept estimators with it (``pf[particles=512]``); files are written
    by ``tomli-w``.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")
