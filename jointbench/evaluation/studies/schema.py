"""The declared schemas of study and training config files (pydantic, strict).

One model per table, fields in the order the messages list them. Each constraint that
concerns one key is declared here, next to its field; :mod:`.config` validates each table
with :func:`jointbench.types.schema.validate`, then checks what involves several keys,
other files or the file system, and builds the frozen settings the rest of the code
reads. The format is documented in :mod:`.config`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field

from jointbench.evaluation.data.readers import uiprmd
from jointbench.evaluation.data.synthetic import EXERCISES, MAX_AMPLITUDE_SCALE, STATIC
from jointbench.evaluation.scoring import alignment, metrics
from jointbench.evaluation.studies import executors, frames_io
from jointbench.models.calibration import DEFAULT_N_STATIC
from jointbench.types.schema import Schema, one_of, rule

#: The synthetic generator's exercises and "static", the T-posture held throughout (for
#: training Σy).
SYNTHETIC_EXERCISES: tuple[str, ...] = (*EXERCISES, STATIC)
DATA_SOURCES = ("synthetic", "ui-prmd", "csv")
THETA0_MODES = ("fit", "null")
TRIAL_SIDES = ("right", "left", "both")

Positive = Annotated[int, Field(gt=0)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
AmplitudeScale = Annotated[float, Field(gt=0, le=MAX_AMPLITUDE_SCALE, allow_inf_nan=False)]
#: Dataset numbers (UI-PRMD movements, subjects, repetitions), from 1.
_NUMBERS_RULE = rule("must be numbers from 1 (e.g. [2, 5]), got {value}")
Numbers = Annotated[
    list[Annotated[int, Field(ge=1)]], Field(min_length=1, json_schema_extra=_NUMBERS_RULE)
]


class StudyFile(Schema):
    """The top level of a study file: its tables (checked one by one after this)."""

    study: dict[str, Any] = {}
    data: dict[str, Any] = {}
    calibration: dict[str, Any] = {}
    noise: dict[str, Any] = {}
    comparisons: dict[str, Any] = {}
    alignment: dict[str, Any] = {}
    scoring: dict[str, Any] = {}
    executor: dict[str, Any] = {}
    output: dict[str, Any] = {}
    training: dict[str, Any] = {}
    estimators: list[Any] | None = None


class StudySection(Schema):
    """``[study]``."""

    name: str | None = None  # default: the file's stem
    description: str = ""
    seeds: list[int] = [0]


class DataHead(Schema, extra="allow"):
    """``[data]``'s ``source``, read first: it says which other keys the table takes."""

    source: Literal[DATA_SOURCES]


class SyntheticSection(Schema):
    """``[data]`` with ``source = "synthetic"`` (jointbench.evaluation.data.synthetic)."""

    source: Literal["synthetic"]
    seed: int = 0
    exercises: list[Literal[SYNTHETIC_EXERCISES]] = list(SYNTHETIC_EXERCISES)
    duration_s: PositiveFloat | None = None  # default: the generator's own
    repetitions: Positive = 1
    gold_lag_s: Finite = 0.0
    # Issue 15's sweeps: a number, or a list (every exercise x repetition at each value).
    speed_scale: PositiveFloat | Annotated[list[PositiveFloat], Field(min_length=1)] = 1.0
    amplitude_scale: AmplitudeScale | Annotated[list[AmplitudeScale], Field(min_length=1)] = 1.0


_ROOT_RULE = rule(hint="the folder of a UI-PRMD copy, e.g. --set {key}=PATH")


class UIPRMDSection(Schema):
    """``[data]`` with ``source = "ui-prmd"``: a copy of UI-PRMD in its folder layout."""

    source: Literal["ui-prmd"]
    # Required: no default path, as one would exist only in a development checkout.
    root: Annotated[str, Field(json_schema_extra=_ROOT_RULE)]
    movements: Numbers | None = None
    subjects: Numbers | None = None
    repetitions: Numbers | None = None
    gold: Literal[uiprmd.GOLD_KINDS] = "plug-in-gait"


class CSVTrialSection(Schema):
    """One ``[[data.trials]]`` of a ``source = "csv"`` selection."""

    sensor: Annotated[str, Field(json_schema_extra=rule(hint="a NITE-style CSV file"))]
    gold: str | None = None
    id: str | None = None  # default: the sensor file's stem
    subject: str = ""
    exercise: str = ""
    side: Literal[TRIAL_SIDES] = "right"


class CSVSection(Schema):
    """``[data]`` with ``source = "csv"``: NITE-style CSV recordings."""

    source: Literal["csv"]
    trials: list[CSVTrialSection] = []


DATA_SECTIONS: dict[str, type[Schema]] = {
    "synthetic": SyntheticSection,
    "ui-prmd": UIPRMDSection,
    "csv": CSVSection,
}


class CalibrationSection(Schema):
    """``[calibration]``."""

    n_static: Positive = DEFAULT_N_STATIC
    theta0: Literal[THETA0_MODES] = "fit"


class NoiseSection(Schema):
    """``[noise]``: ``"paper"`` (Table 1) or a noise-model file."""

    model: str = "paper"


class EstimatorSection(Schema):
    """One ``[[estimators]]`` entry: a config file or a registered name."""

    config: str | None = None
    name: str | None = None
    label: str | None = None
    params: dict[str, Any] = {}
    sweep: dict[str, Annotated[list[Any], Field(min_length=1)]] = {}
    # "paper", a noise-model file, or "trained": the model of the held-out subject's fold
    # (needs [training] scheme = "leave-subject-out").
    noise: str | None = None


class ComparisonsSection(Schema):
    """``[comparisons]``: labels or families (checked against the estimators later)."""

    baselines: list[str] | None = None  # default: passthrough, if there is one
    estimators: list[str] = []
    correction: Literal["holm", "fdr_bh"] = "holm"  # multiplicity, across the verdict's tests


class AlignmentSection(Schema):
    """``[alignment]`` (jointbench.evaluation.scoring.alignment)."""

    lag: Literal[alignment.LAG_METHODS] = "none"
    angle: str = "r_knee.flexion"
    reference: Literal[alignment.LAG_REFERENCES] = "positions"
    max_lag_s: PositiveFloat = 2.0
    offset: Literal[(*alignment.OFFSET_POLICIES, *alignment.DEPRECATED_OFFSET_POLICIES)] = "none"
    offset_frames: Positive = 15
    min_overlap: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.5
    calibration_repetition: Positive = 1
    static_exercise: str = "static"
    calibration_frames: Annotated[int, Field(ge=0, strict=True)] = 0  # 0: all frames
    lag_s: Annotated[float, Field(allow_inf_nan=False)] = 0.0  # lag = "fixed"
    lag_file: str | None = None  # lag = "file": a CSV of trial,lag_s
    min_correlation: Annotated[float, Field(ge=-1, le=1, allow_inf_nan=False)] = (
        alignment.DEFAULT_MIN_CORRELATION
    )


class ScoringSection(Schema):
    """``[scoring]``."""

    joints: list[Literal[tuple(metrics.SCORABLE_JOINTS)]] = list(metrics.DEFAULT_JOINTS)
    unverified: bool = False


class ExecutorSection(Schema):
    """``[executor]``: the names are the executors registered when the file is read."""

    name: Annotated[str, AfterValidator(one_of(executors.names))] = "local"
    workers: Positive = 2
    scheduler: str = ""


class OutputSection(Schema):
    """``[output]``."""

    dir: str | None = None  # default: results/<study name>
    frames: bool = True
    frames_format: Literal[frames_io.FRAMES_FORMATS] = frames_io.DEFAULT_FORMAT
    figures: bool = True
    timeseries: Annotated[int, Field(ge=0)] = 12
    mot: bool = False


#: Cross-validation schemes of a study's ``[training]``.
TRAINING_SCHEMES = ("none", "leave-subject-out")
#: What trains Σy: static frames (the paper) or motion residuals against the marker gold.
OBS_SOURCES = ("static", "motion-markers")
TRAINING_DATA_ROOTS = ("study", "file")


class TrainingFile(Schema):
    """The top level of a training file."""

    static: dict[str, Any] | None = None
    cyclic: dict[str, Any] | None = None
    training: dict[str, Any] = {}


class TrainingSection(Schema):
    """``[training]``."""

    n_static: Positive | None = None  # default: 8 for UI-PRMD, else every frame
    prior: str = "paper"
    symmetric: bool = True
    min_steps: Positive = 10
    obs_source: Literal[OBS_SOURCES] = "static"


class StudyTrainingSection(Schema):
    """A study's ``[training]``: what is trained per fold, and from which file."""

    scheme: Literal[TRAINING_SCHEMES] = "none"
    # A training file (configs/training/) whose data selections are restricted per fold to
    # the training subjects; default: the study's own [data] serves as both selections.
    config: str | None = None
    obs_source: Literal[OBS_SOURCES] | None = None  # default: the training file's
    # Where the training file's selections of the study's own source read their files:
    # "study" (the study's data.root, so that --set data.root moves training and scoring
    # together) or "file" (the roots the training file gives).
    data_root: Literal[TRAINING_DATA_ROOTS] = "study"
