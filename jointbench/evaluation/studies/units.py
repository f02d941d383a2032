"""A study's unit of work (trial × estimator × params × seed), its result and its file.

A :class:`UnitSpec` is plain, picklable data: everything
:func:`jointbench.evaluation.studies.runner.run_unit` needs, so a unit runs the same in any process
or on any machine. Its ``unit_id`` names
its file and ends in a hash of everything that determines its result, so a changed
config never resumes from stale files. A :class:`UnitResult` is saved atomically (a
temporary file, then ``os.replace``) as one ``.npz`` archive: a JSON header and the
per-frame arrays, no pickles.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.scoring.alignment import AlignmentSettings
from jointbench.evaluation.scoring.metrics import JointScore
from jointbench.evaluation.studies.config import (
    CalibrationSettings,
    DataSettings,
    EstimatorEntry,
    NoiseSpec,
)
from jointbench.evaluation.studies.sources import TrialKey

#: Bumped when the unit file layout changes (part of every unit's hash).
FORMAT_VERSION = 1
UNIT_SUFFIX = ".npz"


@dataclass(frozen=True)
class UnitSpec:
    """One unit of a study, fully specified."""

    unit_id: str
    trial: TrialKey
    data: DataSettings
    estimator: EstimatorEntry
    seed: int
    noise: NoiseSpec
    calibration: CalibrationSettings
    alignment: AlignmentSettings
    joints: tuple[str, ...]
    unverified: bool = False

    def seed_words(self) -> tuple[int, ...]:
        """Spawn key of this unit's generator: the trial and the estimator label, hashed."""
        return identity_words(self.trial.id, self.estimator.label)


def identity_words(*names: str) -> tuple[int, ...]:
    """Four 32-bit words from a hash of the names (a ``SeedSequence`` spawn key)."""
    digest = hashlib.sha256("\0".join(names).encode()).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def unit_rng(spec: UnitSpec) -> np.random.Generator:
    """The unit's generator: spawned from its study seed and its identity, nothing else."""
    return np.random.default_rng(np.random.SeedSequence(spec.seed, spawn_key=spec.seed_words()))


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=-]+", "-", text).strip("-") or "x"


def make_unit_id(
    trial: TrialKey,
    trial_identity: dict,
    estimator: EstimatorEntry,
    seed: int,
    noise: NoiseSpec,
    calibration: CalibrationSettings,
    alignment: AlignmentSettings,
    joints: tuple[str, ...],
    unverified: bool = False,
) -> str:
    """``<trial>__<estimator>__s<seed>__<hash>``: readable, and unique to its inputs."""
    content = {
        "format": FORMAT_VERSION,
        "trial": trial_identity,
        "estimator": {
            "name": estimator.name,
            "label": estimator.label,
            "params": {k: _jsonable(v) for k, v in estimator.params.items()},
        },
        "seed": seed,
        "noise": _noise_digest(noise.model),
        "calibration": dataclasses.asdict(calibration),
        "alignment": dataclasses.asdict(alignment),
        "joints": list(joints),
        "unverified": unverified,
    }
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:10]
    return f"{_slug(trial.id)}__{_slug(estimator.label)}__s{seed}__{digest}"


def _noise_digest(model: NoiseModel) -> str:
    """The noise model's numbers and source, hashed (not its TOML text, whose layout may change)."""
    h = hashlib.sha256()
    for array in (model.step_sd, model.obs_cov):
        h.update(np.ascontiguousarray(array, dtype="<f8").tobytes())
    h.update(model.source.encode())
    return h.hexdigest()


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    if isinstance(value, Path):
        return str(value)
    return value


@dataclass
class UnitResult:
    """What one unit produced (``status`` ``"ok"`` or ``"failed"``).

    Attributes
    ----------
    unit_id : str
    status : str
    meta : dict
        Trial and estimator identity (``trial, subject, exercise, repetition, side,
        estimator, family, params, seed``) plus ``error``, ``traceback`` of a failed
        unit, and per-unit numbers (``lag_s``, ``lag_corr``, ``n_frames``, ``n_valid``,
        ``n_partial``, ``run_s``, ``total_s``, ``gold_kind``).
    offsets : dict[str, list of 3 float]
        Per scored joint, the offset applied (radians).
    diagnostics_mean : dict[str, float]
        Mean of each estimator diagnostic over the frames.
    time : array, shape (T,)
    states : array, shape (T, 19)
    valid, partial : array of bool, shape (T,)
    diagnostics : dict[str, array, shape (T,)]
    scores : dict[str, JointScore]
    intervals : dict[str, array, shape (T, 3, 2)]
        Per scored joint, the estimator's per-angle intervals (radians), stored next to
        its scores; empty for estimators that report none (files without them load so).
    """

    unit_id: str
    status: str
    meta: dict[str, Any]
    offsets: dict[str, list[float]] = field(default_factory=dict)
    diagnostics_mean: dict[str, float] = field(default_factory=dict)
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    states: np.ndarray = field(default_factory=lambda: np.zeros((0, 19)))
    valid: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    partial: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    scores: dict[str, JointScore] = field(default_factory=dict)
    intervals: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def unit_path(folder: str | Path, unit_id: str) -> Path:
    return Path(folder) / f"{unit_id}{UNIT_SUFFIX}"


def save_unit(folder: str | Path, result: UnitResult) -> Path:
    """Write a unit's result atomically; returns its path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    header = {
        "format": FORMAT_VERSION,
        "unit_id": result.unit_id,
        "status": result.status,
        "meta": result.meta,
        "offsets": result.offsets,
        "diagnostics_mean": result.diagnostics_mean,
        "diagnostic_keys": sorted(result.diagnostics),
        "joints": list(result.scores),
        "interval_joints": list(result.intervals),
    }
    arrays = {
        "header": np.array(json.dumps(header, default=_json_default)),
        "time": result.time,
        "states": result.states,
        "valid": result.valid,
        "partial": result.partial,
    }
    for k, v in result.diagnostics.items():
        arrays[f"diag.{k}"] = v
    for joint, s in result.scores.items():
        arrays[f"score.{joint}.estimate"] = s.estimate
        arrays[f"score.{joint}.gold"] = s.gold
        arrays[f"score.{joint}.error"] = s.error
    for joint, bounds in result.intervals.items():
        arrays[f"interval.{joint}"] = bounds
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    path = unit_path(folder, result.unit_id)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with tmp.open("wb") as f:
        f.write(buffer.getvalue())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} in a unit header")


def load_unit(path: str | Path) -> UnitResult:
    """Read a unit file written by :func:`save_unit`."""
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(str(z["header"]))
        if header.get("format") != FORMAT_VERSION:
            raise ValueError(
                f"{path}: unit file format {header.get('format')}, expected {FORMAT_VERSION}"
            )
        return UnitResult(
            unit_id=header["unit_id"],
            status=header["status"],
            meta=header["meta"],
            offsets=header["offsets"],
            diagnostics_mean=header["diagnostics_mean"],
            time=z["time"],
            states=z["states"],
            valid=z["valid"],
            partial=z["partial"],
            diagnostics={k: z[f"diag.{k}"] for k in header["diagnostic_keys"]},
            scores={
                j: JointScore(
                    estimate=z[f"score.{j}.estimate"],
                    gold=z[f"score.{j}.gold"],
                    error=z[f"score.{j}.error"],
                )
                for j in header["joints"]
            },
            # Absent from files written before intervals existed: none, not an error.
            intervals={j: z[f"interval.{j}"] for j in header.get("interval_joints", [])},
        )
