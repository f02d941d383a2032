"""Study configs: TOML files parsed and validated once, at the edge, into typed settings.

Each table is declared in :mod:`.schema` (pydantic) and validated with
:func:`jointbench.types.schema.validate`; this module adds the checks that involve
several keys, other files or the file system, and builds the frozen settings below.

A study config (``configs/studies/*.toml``) says what to compare on what. Every key is
optional unless marked; an unknown key or a bad value fails with a message naming the
file, the key and what is allowed. Any key can be overridden with ``--set KEY=VALUE``
(:func:`apply_overrides`): the value is read as TOML, or as a plain string where it is not
valid TOML (``--set data.root=/data/ui-prmd --set data.subjects=[3,4]``). Paths of data
and noise files are relative to the current directory; estimator config files are
relative to the configs folder (``jointbench/configs``; then the current directory).

.. code-block:: toml

    [study]
    name = "paper-synthetic"          # default: the file's stem
    description = "free text"
    seeds = [0]                       # replicate seeds; each unit seeds its own generator
                                      # from one of these and its identity
    [data]
    source = "synthetic"              # required: synthetic | ui-prmd | csv
    # synthetic: the seeded generator (jointbench.evaluation.data.synthetic)
    seed = 2014
    exercises = ["back-knee", "sit-front-knee", "side-hip", "step", "tandem"]
    duration_s = 12.0                 # per trial; default: the generator's own (10 s)
    repetitions = 1                   # trials per exercise
    gold_lag_s = 0.0                  # the gold standard's clock runs ahead by this
    speed_scale = 1.0                 # divides the cycle durations; a list sweeps (issue 15)
    amplitude_scale = 1.0             # multiplies the cycle excursions (<= 1.2); a list sweeps
    # ui-prmd: a copy of UI-PRMD in the dataset's folder layout
    root = "/data/UI-PRMD"            # required (relative paths: to the current directory)
    movements = [2, 5, 6]             # numbers; default all found
    subjects = [1, 2]
    repetitions = [1, 2]
    gold = "plug-in-gait"             # plug-in-gait | markers (the model's joint rotations
                                      # from the Vicon markers)
    # csv: a lab's own files, any format readers.detect knows (docs/own-data.md): NITE,
    # Kinect v1/v2 SDK CSV, Azure Kinect JSON, MediaPipe CSV; gold .csv, .trc, .mot, .c3d
    [[data.trials]]
    sensor = "recordings/a.csv"       # required
    gold = "recordings/a_gold.csv"
    id = "a"                          # default: the sensor file's stem
    subject = "s1"
    exercise = "back-knee"
    side = "right"

    [calibration]
    n_static = 8                      # first frames used to calibrate
    theta0 = "fit"                    # fit | null (the T-posture)

    [noise]
    model = "paper"                   # "paper" (Table 1) or a noise-model file

    [[estimators]]                    # required, at least one; or plain strings:
    config = "estimators/pf.toml"     #   estimators = ["passthrough", "estimators/ukf.toml"]
    label = "pf"                      # default: the config file's label or the name
    params = { particles = 512 }      # override the file's hyperparameters
    sweep = { particles = [128, 512, 2048] }  # one estimator per value: pf[particles=128]...
    noise = "noise/trained.toml"      # this estimator's own noise model
    [[estimators]]
    name = "ukf"                      # inline: a registered name (instead of config)

    [comparisons]
    baselines = ["passthrough"]       # labels or families (pf = every pf[...])
    estimators = []                   # compared with each baseline; default all others
    correction = "holm"               # holm | fdr_bh: across the verdict's comparisons

    [alignment]                       # jointbench.evaluation.scoring.alignment
    lag = "none"                      # none | xcorr | fixed | file
    angle = "r_knee.flexion"          # reference angle of the lag ("hip.flexion": the
                                      # side doing the exercise)
    reference = "positions"           # positions | estimate
    max_lag_s = 2.0
    offset = "none"                   # none | first-frames | scored-mean-shape-only |
                                      # calibration-repetition | static-trial
                                      # (trial-mean: deprecated name of scored-mean-shape-only)
    offset_frames = 15
    calibration_repetition = 1        # calibration-repetition: the repetition that calibrates
    static_exercise = "static"        # static-trial: exercise name of the static recordings
    calibration_frames = 0            # both: first frames of the calibration trial used (0: all)
    min_overlap = 0.5
    lag_s = 0.0                       # lag = "fixed": gold time minus sensor time, s
    lag_file = "lags.csv"             # lag = "file": CSV 'trial,lag_s', one line per trial
    min_correlation = 0.8             # a lag correlating less gets a warning

    [scoring]
    joints = ["r_hip", "l_hip", "r_knee", "l_knee"]
    unverified = false                # also compare gold angle components whose
                                      # convention is unverified (metrics.GOLD_CONVENTIONS)

    [training]                        # cross-validated training (issue 15)
    scheme = "none"                   # none | leave-subject-out: each subject's trials are
                                      # scored with a model trained on the other subjects
    config = "training/ui-prmd.toml"  # its [static]/[cyclic] selections, cut per fold
                                      # (default: the study's [data] for both)
    data_root = "study"               # study | file: the file's selections of the study's
                                      # source read from the study's data.root, or from
                                      # the roots the file gives
    obs_source = "static"             # static | motion-markers (Σy from Kinect-minus-marker
                                      # joint-centre residuals in motion); default: the file's
    # an estimator takes its fold's model with noise = "trained"; the models are written
    # to OUT/training/fold-<subject>/noise.toml with trials.json (its training trials)

    [executor]
    name = "local"                    # local | serial (| dask, when installed)
    workers = 2
    scheduler = ""                    # address, for executors that connect to one

    [output]
    dir = "results/<name>"
    frames = true                     # the per-frame long-form table
    frames_format = "csv"             # its file: "csv", "csv.gz" or "parquet" (pyarrow:
                                      # pip install 'jointbench[parquet]'); docs/formats.md
    figures = true
    timeseries = 12                   # trials with a time-series figure (0: none)
    mot = false                       # OpenSim .mot files of every unit's angles
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import tomllib
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w

from jointbench.estimators import registry
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.scoring import alignment as alignment_mod
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.scoring.alignment import AlignmentSettings
from jointbench.evaluation.studies import frames_io, schema
from jointbench.evaluation.studies.executors import ExecutorSettings
from jointbench.evaluation.studies.schema import (  # noqa: F401 - re-exported, callers read them here
    DATA_SOURCES,
    SYNTHETIC_EXERCISES,
    THETA0_MODES,
)
from jointbench.models.calibration import DEFAULT_N_STATIC
from jointbench.types.errors import ConfigError, NoiseModelError
from jointbench.types.schema import M, validate

#: The configs folder shipped with the package (the repository's ``configs`` symlink).
CONFIGS_DIR = Path(__file__).resolve().parents[2] / "configs"
STUDIES_DIR = CONFIGS_DIR / "studies"


# --- the typed settings ----------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticData:
    seed: int
    exercises: tuple[str, ...]
    duration_s: float | None = None
    repetitions: int = 1
    gold_lag_s: float = 0.0
    #: Cycle speed and amplitude multipliers; more than one value: a sweep (issue 15).
    speed_scales: tuple[float, ...] = (1.0,)
    amplitude_scales: tuple[float, ...] = (1.0,)

    @property
    def swept(self) -> bool:
        """Whether trials differ in speed or amplitude (their ids then say which)."""
        return self.speed_scales != (1.0,) or self.amplitude_scales != (1.0,)


@dataclass(frozen=True)
class UIPRMDData:
    root: Path
    movements: tuple[int, ...] | None = None
    subjects: tuple[int, ...] | None = None
    repetitions: tuple[int, ...] | None = None
    gold: str = "plug-in-gait"  # one of readers.uiprmd.GOLD_KINDS


@dataclass(frozen=True)
class CSVTrial:
    id: str
    sensor: Path
    gold: Path | None = None
    subject: str = ""
    exercise: str = ""
    side: str = "right"


@dataclass(frozen=True)
class CSVData:
    trials: tuple[CSVTrial, ...]


DataSettings = SyntheticData | UIPRMDData | CSVData


@dataclass(frozen=True)
class CalibrationSettings:
    n_static: int = DEFAULT_N_STATIC
    theta0: str = "fit"


@dataclass(frozen=True)
class NoiseSpec:
    """A noise model and where it came from (``"paper"`` or a file path)."""

    source: str
    model: NoiseModel = field(compare=False, repr=False)


@dataclass(frozen=True)
class EstimatorEntry:
    """One estimator of a study, sweeps expanded.

    Attributes
    ----------
    label : str
        How tables name it: ``pf`` or, for a sweep, ``pf[particles=512]``.
    family : str
        The label before any sweep (``pf``).
    name : str
        Registry name.
    params : dict
        Every hyperparameter given (config file, overrides, sweep value).
    swept : dict
        The sweep's values for this entry only (``{"particles": 512}``), empty otherwise.
    noise : NoiseSpec or None
        Its own noise model; None for the study's.
    source : str
        The estimator config file, or ``"inline"``.
    """

    label: str
    family: str
    name: str
    params: dict[str, Any]
    swept: dict[str, Any]
    noise: NoiseSpec | None
    source: str

    @property
    def trained(self) -> bool:
        """Whether it asks for its fold's trained noise model (``noise = "trained"``)."""
        return self.noise is not None and self.noise.source == TRAINED_NOISE

    @property
    def params_text(self) -> str:
        """The swept values as ``particles=512`` (empty without a sweep)."""
        return ",".join(f"{k}={_short_value(v)}" for k, v in self.swept.items())


@dataclass(frozen=True)
class StudyTraining:
    """A study's ``[training]``: cross-validated training of what estimators learn.

    Attributes
    ----------
    scheme : str
        ``"none"`` or ``"leave-subject-out"``: for each subject of the study's data, the
        estimators whose ``noise = "trained"`` are run on that subject's trials with a
        noise model trained on the other subjects' recordings only.
    config : TrainingConfig or None
        The training selections and options (a training file, or the study's own data
        for both selections); None when ``scheme = "none"``. Its selections are
        restricted per fold (:mod:`jointbench.evaluation.studies.crossval`).
    """

    scheme: str = "none"
    config: TrainingConfig | None = None
    #: The training file it came from (None: the study's own data).
    config_file: str | None = None
    #: ``"study"``: the file's selections of the study's source read the study's root.
    data_root: str = "study"


#: ``[[estimators]] noise = "trained"``: the entry gets its fold's trained model. The same
#: word an estimator file declares (``[estimator] noise = "trained"``) to ask for one.
TRAINED_NOISE = registry.TRAINED_NOISE


@dataclass(frozen=True)
class OutputSettings:
    dir: Path
    frames: bool = True
    frames_format: str = "csv"  # one of frames_io.FRAMES_FORMATS
    figures: bool = True
    timeseries: int = 12
    mot: bool = False


@dataclass(frozen=True)
class StudyConfig:
    """A validated study: everything the runner needs, nothing it has to check again."""

    name: str
    description: str
    path: str
    seeds: tuple[int, ...]
    data: DataSettings
    calibration: CalibrationSettings
    noise: NoiseSpec
    estimators: tuple[EstimatorEntry, ...]
    comparisons: tuple[tuple[str, str], ...]
    alignment: AlignmentSettings
    joints: tuple[str, ...]
    unverified: bool
    executor: ExecutorSettings
    output: OutputSettings
    resolved: dict[str, Any] = field(compare=False, repr=False)
    training: StudyTraining = StudyTraining()

    def estimator(self, label: str) -> EstimatorEntry:
        return next(e for e in self.estimators if e.label == label)


# --- loading -----------------------------------------------------------------------


def find_study_config(name: str | Path) -> Path:
    """A study config path: ``name`` itself if it exists, else a shipped config's name."""
    path = Path(name)
    if path.is_file():
        return path
    for candidate in (STUDIES_DIR / f"{name}.toml", STUDIES_DIR / str(name)):
        if candidate.is_file():
            return candidate
    shipped = ", ".join(sorted(p.stem for p in STUDIES_DIR.glob("*.toml")))
    raise ConfigError(f"{name}: no such study config file (shipped configs: {shipped})")


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a folder, not a config file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None


def load_study(
    path: str | Path, overrides: Sequence[str] = (), out: str | Path | None = None
) -> StudyConfig:
    """Read, override and validate a study config file.

    Parameters
    ----------
    path : path or str
        A file, or the name of a shipped config (``"paper-synthetic"``).
    overrides : sequence of str
        ``KEY=VALUE`` strings (:func:`apply_overrides`).
    out : path, optional
        Output folder, overriding ``output.dir``.

    Raises
    ------
    ConfigError
        Naming the file, the key and what is allowed.
    """
    file = find_study_config(path)
    doc = read_toml(file)
    set_keys = apply_overrides(doc, overrides)
    if out is not None:
        doc.setdefault("output", {})
        if not isinstance(doc["output"], dict):
            raise ConfigError(f"{file}: 'output' must be a table")
        doc["output"]["dir"] = str(out)
    return parse_study(doc, str(file), set_keys)


def parse_value(text: str) -> Any:
    """A ``--set`` value: TOML if it parses as a TOML value, else the plain string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(doc: dict[str, Any], overrides: Sequence[str]) -> set[str]:
    """Apply ``KEY=VALUE`` overrides to a parsed TOML document, in place.

    ``KEY`` is a dotted path; a number selects an element of an array
    (``estimators.0.params.particles=64``); missing tables are created.

    Returns
    -------
    set of str
        The dotted keys set, so that messages about them can say where they came from.
    """
    set_keys = set()
    for item in overrides:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. data.subjects=[1,2]")
        parts = key.split(".")
        node: Any = doc
        for depth, part in enumerate(parts[:-1]):
            where = ".".join(parts[: depth + 1])
            if isinstance(node, list):
                node = node[_list_index(node, part, where, item)]
            elif isinstance(node, dict):
                node = node.setdefault(part, {})
            else:
                raise ConfigError(f"--set {item!r}: '{where}' is not a table")
        last = parts[-1]
        value = parse_value(text.strip())
        if isinstance(node, list):
            node[_list_index(node, last, key, item)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ConfigError(f"--set {item!r}: '{'.'.join(parts[:-1])}' is not a table")
        set_keys.add(key)
    return set_keys


def _list_index(node: list, part: str, where: str, item: str) -> int:
    if not part.isdigit() or int(part) >= len(node):
        raise ConfigError(
            f"--set {item!r}: '{where}' must be an index below {len(node)} (the array's length)"
        )
    return int(part)


# --- validation ----------------------------------------------------------------------


class _Reader:
    """Validates the tables of one file and words the errors of the checks after it."""

    def __init__(self, file: str, set_keys: set[str]) -> None:
        self.file, self.set_keys = file, set_keys

    def table(self, model: type[M], doc: Any, prefix: str) -> M:
        """``doc`` (the table at ``prefix``) validated against its declared ``model``."""
        return validate(model, doc, file=self.file, prefix=prefix, set_keys=self.set_keys)

    def error(self, message: str, key: str | None = None) -> ConfigError:
        origin = " (set on the command line)" if key and key in self.set_keys else ""
        return ConfigError(f"{self.file}: {message}{origin}")

    def not_allowed(self, key: str, value: Any, allowed: Sequence[Any]) -> ConfigError:
        return self.error(
            f"{key}: {value!r} is not allowed; allowed: {', '.join(map(str, allowed))}", key
        )


def _short_value(value: Any) -> str:
    return registry.toml_value(value) if not isinstance(value, str) else value


def parse_study(doc: dict[str, Any], file: str, set_keys: set[str] | None = None) -> StudyConfig:
    """Validate a parsed study document (see the module docstring for the format)."""
    reader = _Reader(file, set_keys or set())
    top = reader.table(schema.StudyFile, doc, "")

    study = reader.table(schema.StudySection, top.study, "study")
    name = study.name if study.name is not None else Path(file).stem
    seeds = study.seeds
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise reader.error(
            "study.seeds must be distinct non-negative integers, at least one", "study.seeds"
        )

    data = _parse_data(reader, top.data, "data")
    cal = reader.table(schema.CalibrationSection, top.calibration, "calibration")
    calibration = CalibrationSettings(n_static=cal.n_static, theta0=cal.theta0)
    noise_sec = reader.table(schema.NoiseSection, top.noise, "noise")
    noise = _load_noise(reader, noise_sec.model, "noise.model")
    estimators = _parse_estimators(reader, top.estimators, noise)
    comparisons, comp_resolved = _parse_comparisons(reader, top.comparisons, estimators)
    align = _parse_alignment(reader, top.alignment)
    scoring = reader.table(schema.ScoringSection, top.scoring, "scoring")
    joints = scoring.joints
    if not joints or len(set(joints)) != len(joints):
        raise reader.error(
            "scoring.joints must list distinct joints, at least one", "scoring.joints"
        )
    ex = reader.table(schema.ExecutorSection, top.executor, "executor")
    executor = ExecutorSettings(name=ex.name, workers=ex.workers, scheduler=ex.scheduler)
    training = _parse_study_training(reader, top.training, data, calibration, noise, estimators)
    out = reader.table(schema.OutputSection, top.output, "output")
    if out.frames and out.frames_format == "parquet" and not frames_io.parquet_available():
        # Now, before any unit runs: not at the study's last step, its tables.
        raise reader.error(
            "output.frames_format: 'parquet' needs pyarrow, which is not installed: "
            f"{frames_io.PARQUET_INSTALL}",
            "output.frames_format",
        )
    output = OutputSettings(
        dir=Path(out.dir if out.dir is not None else f"results/{name}").expanduser(),
        frames=out.frames,
        frames_format=out.frames_format,
        figures=out.figures,
        timeseries=out.timeseries,
        mot=out.mot,
    )

    resolved = {
        "study": {"name": name, "description": study.description, "seeds": list(seeds)},
        "data": _resolved_data(data),
        "calibration": {"n_static": calibration.n_static, "theta0": calibration.theta0},
        "noise": {"model": noise.source},
        "estimators": [_resolved_entry(g) for g in _families(estimators)],
        "comparisons": comp_resolved,
        "alignment": {
            k: getattr(align, k)
            for k in (
                "lag",
                "angle",
                "reference",
                "max_lag_s",
                "offset",
                "offset_frames",
                "min_overlap",
                "calibration_repetition",
                "static_exercise",
                "calibration_frames",
                "lag_s",
                "min_correlation",
            )
        }
        | ({"lag_file": align.lag_file} if align.lag_file else {}),
        "scoring": {"joints": list(joints), "unverified": scoring.unverified},
        "training": _resolved_training(training),
        "executor": {
            "name": executor.name,
            "workers": executor.workers,
            "scheduler": executor.scheduler,
        },
        "output": {
            "dir": str(output.dir),
            "frames": output.frames,
            "frames_format": output.frames_format,
            "figures": output.figures,
            "timeseries": output.timeseries,
            "mot": output.mot,
        },
    }
    return StudyConfig(
        name=name,
        description=study.description,
        path=file,
        seeds=tuple(seeds),
        data=data,
        calibration=calibration,
        noise=noise,
        estimators=tuple(estimators),
        comparisons=tuple(comparisons),
        alignment=align,
        joints=tuple(joints),
        unverified=scoring.unverified,
        executor=executor,
        output=output,
        resolved=resolved,
        training=training,
    )


def _parse_data(reader: _Reader, doc: Any, prefix: str) -> DataSettings:
    """A data selection (a study's ``[data]``, a training file's ``[static]``...)."""
    head = reader.table(schema.DataHead, doc, prefix)
    section = reader.table(schema.DATA_SECTIONS[head.source], doc, prefix)
    if isinstance(section, schema.SyntheticSection):
        hold = _synthetic_hold()
        if section.duration_s is not None and section.duration_s <= hold:
            key = f"{prefix}.duration_s"
            raise reader.error(
                f"{key} must exceed the generator's {hold:g} s of T-posture, "
                f"got {section.duration_s!r}",
                key,
            )
        if not section.exercises:
            raise reader.error(
                f"{prefix}.exercises must name at least one exercise", f"{prefix}.exercises"
            )
        return SyntheticData(
            seed=section.seed,
            exercises=tuple(dict.fromkeys(section.exercises)),
            duration_s=section.duration_s,
            repetitions=section.repetitions,
            gold_lag_s=section.gold_lag_s,
            speed_scales=_scales(section.speed_scale),
            amplitude_scales=_scales(section.amplitude_scale),
        )
    if isinstance(section, schema.UIPRMDSection):
        root = Path(section.root).expanduser()
        if not root.is_dir():
            key = f"{prefix}.root"
            raise reader.error(
                f"{key}: no such folder {str(root)!r} (relative to {Path.cwd()}); "
                f"point it at a UI-PRMD copy with --set {key}=PATH",
                key,
            )
        ids = {
            k: None if v is None else tuple(sorted(set(v)))
            for k, v in (
                ("movements", section.movements),
                ("subjects", section.subjects),
                ("repetitions", section.repetitions),
            )
        }
        return UIPRMDData(root=root.resolve(), **ids, gold=section.gold)
    if not section.trials:
        raise reader.error(
            f"{prefix}.trials must list at least one [[{prefix}.trials]] table for source csv",
            f"{prefix}.trials",
        )
    trials = []
    for i, t in enumerate(section.trials):
        sensor = Path(t.sensor)
        trial = CSVTrial(
            id=t.id if t.id is not None else sensor.name.split(".")[0],
            sensor=sensor,
            gold=None if t.gold is None else Path(t.gold),
            subject=t.subject,
            exercise=t.exercise,
            side=t.side,
        )
        for label, p in (("sensor", trial.sensor), ("gold", trial.gold)):
            if p is not None and not p.is_file():
                key = f"{prefix}.trials.{i}.{label}"
                raise reader.error(f"{key}: no such file {str(p)!r}", key)
        trials.append(trial)
    ids = [t.id for t in trials]
    if len(set(ids)) != len(ids):
        raise reader.error(f"{prefix}.trials: trial ids must be distinct, got {ids}")
    return CSVData(trials=tuple(trials))


def _synthetic_hold() -> float:
    """Seconds of T-posture the synthetic generator holds at the start (its default)."""
    return float(inspect.signature(synthetic.make_trial).parameters["hold"].default)


def _scales(value: float | list[float]) -> tuple[float, ...]:
    values = [value] if isinstance(value, int | float) else value
    return tuple(dict.fromkeys(float(v) for v in values))


def _resolved_data(data: DataSettings) -> dict[str, Any]:
    if isinstance(data, SyntheticData):
        out = {"source": "synthetic", "seed": data.seed, "exercises": list(data.exercises)}
        if data.duration_s is not None:
            out["duration_s"] = data.duration_s
        out["repetitions"] = data.repetitions
        out["gold_lag_s"] = data.gold_lag_s
        if data.swept:
            out["speed_scale"] = list(data.speed_scales)
            out["amplitude_scale"] = list(data.amplitude_scales)
        return out
    if isinstance(data, UIPRMDData):
        out = {"source": "ui-prmd", "root": str(data.root)}
        for k in ("movements", "subjects", "repetitions"):
            if getattr(data, k) is not None:
                out[k] = list(getattr(data, k))
        out["gold"] = data.gold
        return out
    trials = []
    for t in data.trials:
        d = {"id": t.id, "sensor": str(t.sensor), "subject": t.subject, "exercise": t.exercise}
        if t.gold is not None:
            d["gold"] = str(t.gold)
        d["side"] = t.side
        trials.append(d)
    return {"source": "csv", "trials": trials}


def _find_file(name: str) -> Path:
    """A file relative to the current directory, else to the configs folder."""
    path = Path(name).expanduser()
    if not path.is_absolute() and not path.exists() and (CONFIGS_DIR / path).exists():
        return CONFIGS_DIR / path
    return path


def find_estimator_config(name: str) -> Path:
    """An estimator config path: relative to the configs folder, else to the current one."""
    path = Path(name).expanduser()
    if path.is_absolute():
        return path
    for candidate in (CONFIGS_DIR / path, path):
        if candidate.is_file():
            return candidate
    return CONFIGS_DIR / path


def _load_noise(reader: _Reader, source: str, key: str, allow_trained: bool = False) -> NoiseSpec:
    if source == "paper":
        return NoiseSpec("paper", NoiseModel.paper())
    if allow_trained and source == TRAINED_NOISE:
        # A placeholder: the planner gives each unit its fold's model (studies/crossval.py).
        return NoiseSpec(TRAINED_NOISE, NoiseModel.paper())
    path = _find_file(source)
    try:
        model = NoiseModel.load(path)
    except NoiseModelError as e:
        raise reader.error(f"{key}: {e}", key) from None
    return NoiseSpec(str(path), model)


def _check_declared_noise(
    reader: _Reader, declared: str | None, path: Path, where: str, noise: NoiseSpec
) -> None:
    """Refuse the paper's noise model for an estimator file that declares ``noise = "trained"``.

    ``noise`` is what the entry gets from the study's ``[noise]``; only called when the
    entry has no ``noise`` key of its own (an entry's ``noise = "paper"`` is a choice made
    on purpose and stands).
    """
    if declared != TRAINED_NOISE or noise.source != "paper":
        return
    raise reader.error(
        f'{where}: {path} declares estimator.noise = "trained" but would get the paper\'s '
        'noise model (noise.model = "paper"); give it a trained one: noise.model = FILE '
        f"or {where}.noise = FILE (made by jointbench train), or {where}.noise = "
        '"trained" with [training] scheme = "leave-subject-out"; '
        f'{where}.noise = "paper" uses the paper\'s on purpose',
        "noise.model",
    )


def _parse_estimators(
    reader: _Reader, items: list[Any] | None, study_noise: NoiseSpec
) -> list[EstimatorEntry]:
    if not items:
        raise reader.error(
            "'estimators' is required: an array of estimator tables or names, "
            'e.g. estimators = ["passthrough", "estimators/pf.toml"]; registered: '
            f"{', '.join(registry.names())}",
            "estimators",
        )
    entries: list[EstimatorEntry] = []
    for i, item in enumerate(items):
        where = f"estimators.{i}"
        if isinstance(item, str):
            item = _shorthand(item)
        sec = reader.table(schema.EstimatorSection, item, where)
        name, label, params = sec.name, sec.label, dict(sec.params)
        if (sec.config is None) == (name is None):
            raise reader.error(
                f"{where} needs exactly one of 'config' (a file) or 'name' (registered)"
            )
        source = "inline"
        if sec.config is not None:
            path = find_estimator_config(sec.config)
            file = _load_estimator_config(reader, path, where)
            name, source = file.name, str(path)
            label = label or file.label
            params = {**file.params, **params}
            if sec.noise is None:
                _check_declared_noise(reader, file.noise, path, where, study_noise)
        else:
            _check_registered(reader, name, where)
        family = label or name
        noise = (
            None
            if sec.noise is None
            else _load_noise(reader, sec.noise, f"{where}.noise", allow_trained=True)
        )
        keys = list(sec.sweep)
        for combo in itertools.product(*(sec.sweep[k] for k in keys)) if keys else [()]:
            swept = dict(zip(keys, combo, strict=True))
            full = {**params, **swept}
            try:
                registry.build(name, full, f"{reader.file}: {where}")
            except ConfigError as e:
                hint = ""
                if any(isinstance(v, list) for v in params.values()):
                    hint = " (to sweep a parameter, give its values under 'sweep')"
                raise ConfigError(f"{e}{hint}") from None
            text = ",".join(f"{k}={_short_value(v)}" for k, v in swept.items())
            entries.append(
                EstimatorEntry(
                    label=f"{family}[{text}]" if keys else family,
                    family=family,
                    name=name,
                    params=full,
                    swept=swept,
                    noise=noise,
                    source=source,
                )
            )
    labels = [e.label for e in entries]
    dup = next((lab for lab in labels if labels.count(lab) > 1), None)
    if dup:
        raise reader.error(f"two estimators are labelled {dup!r}; give one a 'label'")
    return entries


def _shorthand(item: str) -> dict[str, Any]:
    """``"estimators/pf.toml"`` or ``"pf"`` (a shipped config if there is one, else a name)."""
    if item.endswith(".toml"):
        return {"config": item}
    if (CONFIGS_DIR / "estimators" / f"{item}.toml").is_file():
        return {"config": f"estimators/{item}.toml"}
    return {"name": item}


def _check_registered(reader: _Reader, name: str, where: str) -> None:
    try:
        registry.get(name)
    except ConfigError as e:
        raise reader.error(f"{where}.name: {e}", f"{where}.name") from None
    except ImportError as e:
        raise reader.error(f"{where}.name: estimator {name!r} cannot be imported ({e})") from None


def _load_estimator_config(reader: _Reader, path: Path, where: str) -> registry.EstimatorConfig:
    if not path.is_file():
        shipped = ", ".join(
            sorted(f"estimators/{p.name}" for p in (CONFIGS_DIR / "estimators").glob("*.toml"))
        )
        raise reader.error(
            f"{where}.config: no such estimator config {str(path)!r} (paths are relative to "
            f"{CONFIGS_DIR}; shipped: {shipped or 'none'})",
            f"{where}.config",
        )
    try:
        return registry.read_config(path)
    except ImportError as e:
        raise reader.error(f"{where}.config: {path}: estimator cannot be imported ({e})") from None


def _families(entries: Sequence[EstimatorEntry]) -> list[list[EstimatorEntry]]:
    """Entries grouped by family, in order of first appearance."""
    groups: dict[str, list[EstimatorEntry]] = {}
    for e in entries:
        groups.setdefault(e.family, []).append(e)
    return list(groups.values())


def _resolved_entry(group: Sequence[EstimatorEntry]) -> dict[str, Any]:
    """One family written back inline, its sweep unexpanded."""
    first = group[0]
    sweep: dict[str, list] = {}
    for e in group:
        for k, v in e.swept.items():
            values = sweep.setdefault(k, [])
            if v not in values:
                values.append(v)
    params = {k: v for k, v in first.params.items() if k not in sweep}
    out: dict[str, Any] = {"name": first.name, "label": first.family}
    if params:
        out["params"] = {k: list(v) if isinstance(v, tuple) else v for k, v in params.items()}
    if sweep:
        out["sweep"] = sweep
    if first.noise is not None:
        out["noise"] = first.noise.source
    return out


def _parse_comparisons(
    reader: _Reader, doc: Any, estimators: Sequence[EstimatorEntry]
) -> tuple[list[tuple[str, str]], dict[str, Any]]:
    sec = reader.table(schema.ComparisonsSection, doc, "comparisons")
    labels = [e.label for e in estimators]
    families = {e.family for e in estimators}
    # The allowed names depend on the estimators, so they are checked here, not declared.
    allowed = list(dict.fromkeys([*labels, *sorted(families)]))
    default = ["passthrough"] if "passthrough" in allowed else []
    baselines = sec.baselines if sec.baselines is not None else default
    for key, names in (("baselines", baselines), ("estimators", sec.estimators)):
        bad = [n for n in names if n not in allowed]
        if bad:
            raise reader.not_allowed(f"comparisons.{key}", bad[0], allowed)

    def expand(names: Sequence[str]) -> list[str]:
        out = []
        for n in names:
            out += [e.label for e in estimators if n in (e.label, e.family)]
        return list(dict.fromkeys(out))

    base = expand(baselines)
    compared = expand(sec.estimators) if sec.estimators else labels
    pairs = [(b, e) for b in base for e in compared if e != b]
    return pairs, {
        "baselines": list(baselines),
        "estimators": list(sec.estimators),
        "correction": sec.correction,
    }


def _parse_alignment(reader: _Reader, doc: Any) -> AlignmentSettings:
    sec = reader.table(schema.AlignmentSection, doc, "alignment")
    offset = sec.offset
    if offset in alignment_mod.DEPRECATED_OFFSET_POLICIES:
        new = alignment_mod.DEPRECATED_OFFSET_POLICIES[offset]
        warnings.warn(
            f"{reader.file}: alignment.offset = {offset!r} is deprecated; it is now {new!r} "
            "(it uses the scored data: it compares shapes only)",
            FutureWarning,
            stacklevel=2,
        )
        offset = new
    sided = alignment_mod.resolve_angle(sec.angle, "right")
    if sec.lag == "file" and sec.lag_file is None:
        raise reader.error(
            "alignment.lag = 'file' needs alignment.lag_file (CSV: trial,lag_s)",
            "alignment.lag_file",
        )
    if sec.lag_file is not None and sec.lag != "file":
        raise reader.error(
            "alignment.lag_file is read only with alignment.lag = 'file'", "alignment.lag_file"
        )
    lags: tuple[tuple[str, float], ...] = ()
    if sec.lag_file is not None:
        try:
            lags = alignment_mod.read_lag_file(sec.lag_file)
        except ValueError as e:
            raise reader.error(f"alignment.lag_file: {e}", "alignment.lag_file") from None
    try:
        joint, comp = alignment_mod.parse_angle(sided)
        if joint.endswith("elbow"):  # elbows are lag references too (1 DOF)
            if comp != 0:
                raise ValueError(f"an elbow has flexion only, got {sec.angle!r}")
        else:
            metrics.joint_kind(joint)
    except ValueError as e:
        raise reader.error(f"alignment.angle: {e}", "alignment.angle") from None
    if sec.reference == "positions" and sided not in alignment_mod.POSITION_ANGLES:
        allowed = [*alignment_mod.POSITION_ANGLES, "or any of them without the side prefix"]
        raise reader.error(
            f"alignment.angle {sec.angle!r} cannot be computed from positions; allowed with "
            f"reference = 'positions': {', '.join(allowed)}",
            "alignment.angle",
        )
    return AlignmentSettings(
        lag=sec.lag,
        angle=sec.angle,
        reference=sec.reference,
        max_lag_s=sec.max_lag_s,
        offset=offset,
        offset_frames=sec.offset_frames,
        min_overlap=sec.min_overlap,
        calibration_repetition=sec.calibration_repetition,
        static_exercise=sec.static_exercise,
        calibration_frames=sec.calibration_frames,
        lag_s=sec.lag_s,
        lags=lags,
        lag_file="" if sec.lag_file is None else sec.lag_file,
        min_correlation=sec.min_correlation,
    )


# --- writing back --------------------------------------------------------------------


def to_toml(doc: dict[str, Any]) -> str:
    """TOML text for a resolved config, written by ``tomli-w`` (any string survives).

    Parameters
    ----------
    doc : dict
        A resolved config (:attr:`StudyConfig.resolved`): tables, arrays, strings,
        numbers and booleans only.

    Returns
    -------
    str
        Text that ``tomllib.loads`` reads back to ``doc``.
    """
    return tomli_w.dumps(doc, multiline_strings=True)


# --- training configs ------------------------------------------------------------------


@dataclass(frozen=True)
class TrainingConfig:
    """What ``jointbench train`` reads: the trials that train Σy and Σθ, and how.

    Attributes
    ----------
    path : str
    static, cyclic : DataSettings or None
        Trials whose first ``n_static`` frames train Σy; trials whose gold standard's
        frame-to-frame differences train Σθ (None: keep the prior's).
    n_static : int or None
        Frames of each static trial (None: all of them).
    prior : NoiseSpec
        Supplies what the recordings do not inform.
    symmetric : bool
    min_steps : int
    obs_source : str
        ``"static"`` (Σy from static frames, the paper) or ``"motion-markers"`` (Σy from
        the Kinect-minus-marker joint-centre residuals of the cyclic trials,
        :mod:`jointbench.evaluation.training.motion_noise`).
    """

    path: str
    static: DataSettings | None
    cyclic: DataSettings | None
    n_static: int | None
    prior: NoiseSpec
    symmetric: bool
    min_steps: int
    obs_source: str = "static"


def load_training(path: str | Path, overrides: Sequence[str] = ()) -> TrainingConfig:
    """Read and validate a training config.

    Format: ``[static]`` and ``[cyclic]`` tables, each a data selection with the keys of
    a study's ``[data]`` (``source``, ``root``, ``movements``, ``subjects``...), and an
    optional ``[training]`` table (``n_static``, ``prior``, ``symmetric``, ``min_steps``).
    A study config also works: its ``[data]`` serves as both.

    Raises
    ------
    ConfigError
        Naming the file, the key and what is allowed.
    """
    file = find_study_config(path)
    doc = read_toml(file)
    set_keys = apply_overrides(doc, overrides)
    where = str(file)
    if "data" in doc and "estimators" in doc:
        study = parse_study(doc, where, set_keys)
        n_static = study.calibration.n_static
        return TrainingConfig(where, study.data, study.data, n_static, study.noise, True, 10)
    reader = _Reader(where, set_keys)
    top = reader.table(schema.TrainingFile, doc, "")
    if top.static is None and top.cyclic is None:
        raise ConfigError(f"{where}: a training config needs a [static] or a [cyclic] table")
    static = _parse_data(reader, top.static, "static") if top.static else None
    cyclic = _parse_data(reader, top.cyclic, "cyclic") if top.cyclic else None
    sec = reader.table(schema.TrainingSection, top.training, "training")
    n_static = sec.n_static
    if n_static is None and isinstance(static, UIPRMDData):
        n_static = DEFAULT_N_STATIC
    prior = _load_noise(reader, sec.prior, "training.prior")
    return TrainingConfig(
        where, static, cyclic, n_static, prior, sec.symmetric, sec.min_steps, sec.obs_source
    )


def _parse_study_training(
    reader: _Reader,
    doc: Any,
    data: DataSettings,
    calibration: CalibrationSettings,
    noise: NoiseSpec,
    estimators: Sequence[EstimatorEntry],
) -> StudyTraining:
    """A study's ``[training]``, checked against the estimators that ask for a model."""
    sec = reader.table(schema.StudyTrainingSection, doc, "training")
    asking = [e.label for e in estimators if e.trained]
    if sec.scheme == "none":
        if asking:
            raise reader.error(
                f"estimator(s) {', '.join(asking)} ask for noise = {TRAINED_NOISE!r}, which "
                'needs [training] scheme = "leave-subject-out"',
                "training.scheme",
            )
        return StudyTraining()
    if not asking:
        raise reader.error(
            f"[training] scheme = {sec.scheme!r} but no estimator asks for the trained model "
            f"(give one noise = {TRAINED_NOISE!r})",
            "training.scheme",
        )
    if isinstance(data, SyntheticData):
        raise reader.error(
            f"[training] scheme = {sec.scheme!r} needs subjects; synthetic data have none",
            "training.scheme",
        )
    if sec.config is not None:
        tcfg = load_training(_find_file(sec.config))
    else:
        # The study's own selection for both, as `jointbench train STUDY` does.
        tcfg = TrainingConfig(
            reader.file, data, data, calibration.n_static, noise, True, 10, "static"
        )
    if sec.obs_source is not None:
        tcfg = dataclasses.replace(tcfg, obs_source=sec.obs_source)
    if sec.config is not None and sec.data_root == "study":
        tcfg = dataclasses.replace(
            tcfg,
            static=_on_study_root(tcfg.static, data),
            cyclic=_on_study_root(tcfg.cyclic, data),
        )
    file = None if sec.config is None else tcfg.path
    return StudyTraining(scheme=sec.scheme, config=tcfg, config_file=file, data_root=sec.data_root)


def _on_study_root(selection: DataSettings | None, data: DataSettings) -> DataSettings | None:
    """A training selection of the study's own source, read from the study's root.

    A study pointed at a full copy of its data (``--set data.root=...``) must not train
    on the sample its training file names, silently; a selection of another source is
    left as it is.
    """
    if (
        selection is not None
        and type(selection) is type(data)
        and hasattr(selection, "root")
        and hasattr(data, "root")
    ):
        return dataclasses.replace(selection, root=data.root)
    return selection


def _resolved_training(training: StudyTraining) -> dict[str, Any]:
    if training.config is None:
        return {"scheme": training.scheme}
    # The keys of the schema only, so the resolved file reads back as the same study.
    out = {"scheme": training.scheme, "obs_source": training.config.obs_source}
    if training.config_file is not None:
        out["config"] = training.config_file
        out["data_root"] = training.data_root
    return out
