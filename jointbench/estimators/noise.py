"""The noise model shared by the particle filter and the UKF.

``step_sd`` (19,) is the standard deviation of the random walk's step per frame, per
DOF (radians): the diagonal of the paper's Sigma_theta. ``obs_cov`` (36, 36) is the
full covariance of the observed coordinates (square metres): the paper's Sigma_y.

File format (TOML, read with stdlib ``tomllib``, declared by :class:`NoiseTable`)::

    # jointbench noise model
    [noise]
    step_sd_deg = [19 floats, DOF_NAMES order, degrees]
    obs_sd_mm = [36 floats, POINTS order x/y/z per point, millimetres]
    obs_corr = [[36 floats] x 36]   # optional; identity when absent
    source = "free text"            # optional

Axes are the body frame (x forward, y up, z right).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import tomli_w
from pydantic import Field

from jointbench.models.skeleton import DOF_NAMES, JOINTS, N_DOF, N_OBS, POINTS
from jointbench.types.errors import NoiseModelError
from jointbench.types.schema import Schema, rule, validate

#: Issue 17: smallest eigenvalue of ``obs_corr`` taken as positive definite. Cholesky
#: alone accepts a correlation of exactly 1 (rounding leaves a pivot of ~1e-16).
MIN_CORR_EIGENVALUE = 1e-9


class NoiseTable(Schema):
    """The ``[noise]`` table of a noise-model file (format: the module docstring).

    The shape of ``step_sd_deg`` and of ``obs_corr``, and what makes a covariance valid,
    are checked by :class:`NoiseModel` itself.
    """

    step_sd_deg: list[float]
    obs_sd_mm: Annotated[
        list[Annotated[float, Field(gt=0, allow_inf_nan=False)]],
        Field(
            min_length=N_OBS,
            max_length=N_OBS,
            json_schema_extra=rule(f"must be {N_OBS} positive numbers"),
        ),
    ]
    obs_corr: list[list[float]] | None = None  # identity when absent
    source: str = ""


class NoiseModelFile(Schema):
    """A noise-model file: its ``[noise]`` table (checked by :class:`NoiseTable`)."""

    noise: dict[str, Any]


@dataclass(frozen=True)
class NoiseModel:
    """Random-walk step SDs (19,) in radians and observation covariance (36, 36) in m^2."""

    step_sd: np.ndarray
    obs_cov: np.ndarray
    source: str = ""
    _chol: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        step = np.array(self.step_sd, dtype=float).reshape(-1)
        cov = np.array(self.obs_cov, dtype=float)
        if step.shape != (N_DOF,):
            raise NoiseModelError(f"step_sd must have {N_DOF} values, got {step.shape}")
        if not np.all(np.isfinite(step)) or np.any(step < 0):
            raise NoiseModelError("step_sd must be finite and non-negative")
        if cov.shape != (N_OBS, N_OBS):
            raise NoiseModelError(f"obs_cov must be {N_OBS}x{N_OBS}, got {cov.shape}")
        if not np.all(np.isfinite(cov)) or not np.allclose(cov, cov.T, atol=1e-12):
            raise NoiseModelError("obs_cov must be finite and symmetric")
        try:
            chol = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            raise NoiseModelError("obs_cov must be positive definite") from None
        for a in (step, cov, chol):
            a.setflags(write=False)
        object.__setattr__(self, "step_sd", step)
        object.__setattr__(self, "obs_cov", cov)
        object.__setattr__(self, "_chol", chol)

    @property
    def obs_chol(self) -> np.ndarray:
        """Lower Cholesky factor of ``obs_cov``, (36, 36)."""
        return self._chol

    @property
    def obs_sd(self) -> np.ndarray:
        return np.sqrt(np.diag(self.obs_cov))

    def scaled(self, step: float = 1.0, obs: float = 1.0) -> NoiseModel:
        """The same model with SDs multiplied by ``step`` and ``obs``."""
        return NoiseModel(self.step_sd * step, self.obs_cov * obs**2, self.source)

    # --- the paper's Table 1 ------------------------------------------------------

    @classmethod
    def paper(cls) -> NoiseModel:
        """De Rosario et al. (2014), Table 1: the same SDs left and right, diagonal Sigma_y.

        The paper's x/y/z of Sigma_y are the camera's (x lateral, y up, z depth) with the
        subject facing the camera; they are mapped to body axes as forward <- depth,
        up <- y, right <- lateral. Its Sigma_theta axes are taken as the model's x/y/z
        (the paper does not say which frame they are in).
        """
        step_deg = {
            "trunk": (1.60, 2.44, 1.16),
            "shoulder": (2.88, 5.64, 2.8),
            "elbow": (2.44,),
            "hip": (2.76, 3.28, 3.36),
            "knee": (1.31,),
        }
        obs_mm = {  # camera x, y, z
            "shoulder": (9.1, 6.7, 12.7),
            "elbow": (29.8, 25.2, 20.3),
            "hand": (151.5, 181.7, 14.5),
            "hip": (6.0, 6.5, 10.1),
            "knee": (8.8, 16.8, 35.1),
            "foot": (19.8, 25.2, 38.1),
        }
        step = np.concatenate([step_deg[name.split("_")[-1]] for name, _ in JOINTS])
        sd = np.concatenate(
            [np.array(obs_mm[p.split("_")[-1]])[[2, 1, 0]] for p in POINTS]
        )  # body x <- camera z (depth), body y <- camera y, body z <- camera x
        return cls(
            step_sd=np.deg2rad(step),
            obs_cov=np.diag((sd / 1000.0) ** 2),
            source="De Rosario et al. 2014, Table 1",
        )

    # --- file I/O -----------------------------------------------------------------

    @classmethod
    def load(cls, path: str | Path) -> NoiseModel:
        path = Path(path)
        try:
            with path.open("rb") as f:
                doc = tomllib.load(f)
        except FileNotFoundError:
            raise NoiseModelError(f"{path}: no such noise-model file") from None
        except tomllib.TOMLDecodeError as e:
            raise NoiseModelError(f"{path}: not valid TOML: {e}") from None
        return cls.from_mapping(doc, where=str(path))

    @classmethod
    def from_mapping(cls, doc: dict, where: str = "noise model") -> NoiseModel:
        """A noise model from a parsed noise-model file (:class:`NoiseModelFile`).

        Raises
        ------
        NoiseModelError
            One line naming ``where``, the key and what is allowed.
        """
        if isinstance(doc, dict) and "noise" in doc:
            # The [noise] table, and nothing else beside it.
            validate(NoiseModelFile, doc, file=where, error=NoiseModelError)
            table = doc["noise"]
        else:
            table = doc  # the keys of [noise] at the top level are accepted too
        if not isinstance(table, dict):
            raise NoiseModelError(
                f"{where}: a noise model is a [noise] table, got {type(table).__name__}"
            )
        for key in ("step_sd_deg", "obs_sd_mm"):
            if key not in table:
                raise NoiseModelError(f"{where}: missing key '{key}'")
        noise = validate(
            NoiseTable,
            table,
            file=where,
            table="noise",
            error=NoiseModelError,
            unknown_first=True,
        )
        step = np.deg2rad(np.array(noise.step_sd_deg, dtype=float))
        sd = np.array(noise.obs_sd_mm, dtype=float) / 1000.0
        corr = np.eye(N_OBS) if noise.obs_corr is None else np.array(noise.obs_corr, dtype=float)
        if corr.ndim != 2 or corr.shape != (N_OBS, N_OBS):
            raise NoiseModelError(f"{where}: obs_corr must be {N_OBS}x{N_OBS}")
        if not np.allclose(np.diag(corr), 1.0, atol=1e-9):
            # A correlation matrix has a unit diagonal; anything else would silently
            # rescale obs_sd_mm.
            raise NoiseModelError(f"{where}: obs_corr must have ones on its diagonal")
        # what docs/formats.md promises is rejected, in the file's terms
        if step.shape == (N_DOF,) and not np.all(step > 0):
            bad = int(np.flatnonzero(~(step > 0))[0])
            raise NoiseModelError(
                f"{where}: step_sd_deg must be positive, got {table['step_sd_deg'][bad]!r} "
                f"for {DOF_NAMES[bad]} (a zero step freezes the filters at their start)"
            )
        with np.errstate(over="ignore"):
            variance_finite = np.all(np.isfinite(np.outer(sd, sd)))
        if not variance_finite:  # found by hypothesis: 1e300 mm overflowed, with a warning
            raise NoiseModelError(f"{where}: obs_sd_mm too large: its variances overflow")
        if not np.all(np.isfinite(corr)) or np.any(np.abs(corr) > 1.0 + 1e-9):
            raise NoiseModelError(
                f"{where}: obs_corr values must be finite, within [-1, 1] (a correlation "
                f"matrix; Sigma_y must be positive definite)"
            )
        if not np.allclose(corr, corr.T, atol=1e-12):
            raise NoiseModelError(f"{where}: obs_corr must be symmetric")
        smallest = float(np.linalg.eigvalsh(corr)[0])
        if smallest <= MIN_CORR_EIGENVALUE:
            raise NoiseModelError(
                f"{where}: obs_corr is singular or not positive definite (smallest "
                f"eigenvalue {smallest:.3g}; e.g. a correlation of exactly +-1): Sigma_y "
                f"must be positive definite"
            )
        try:
            return cls(step, corr * np.outer(sd, sd), noise.source)
        except NoiseModelError as e:
            raise NoiseModelError(f"{where}: {e}") from None

    def to_toml(self) -> str:
        """The noise-model file's text (module docstring), written by ``tomli-w``."""
        sd = self.obs_sd
        corr = self.obs_cov / np.outer(sd, sd)
        table = {
            "source": self.source,
            "step_sd_deg": np.rad2deg(self.step_sd).tolist(),
            "obs_sd_mm": (sd * 1000.0).tolist(),
            "obs_corr": corr.tolist(),
        }
        header = [
            "# jointbench noise model (format: jointbench/estimators/noise.py)",
            f"# step_sd_deg order: {', '.join(DOF_NAMES)}",
            "# obs_sd_mm order: x, y, z of " + ", ".join(POINTS) + " (body axes)",
        ]
        return "\n".join(header) + "\n" + tomli_w.dumps({"noise": table})

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_toml())
