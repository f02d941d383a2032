"""Study configs: TOML files parsed and validated once, at the edge, into typed settings.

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
    # ui-prmd: a copy of UI-PRMD in the dataset's folder layout
    root = "../shared/data/ui-prmd"
    movements = [2, 5, 6]             # numbers; default all found
    subjects = [1, 2]
    repetitions = [1, 2]
    # csv: NITE-style CSV recordings (jointbench.evaluation.data.readers.nite_csv)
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
    lag = "none"                      # none | xcorr
    angle = "r_knee.flexion"          # reference angle of the lag ("hip.flexion": the
                                      # side doing the exercise)
    reference = "positions"           # positions | estimate
    max_lag_s = 2.0
    offset = "none"                   # none | first-frames | trial-mean
    offset_frames = 15
    min_overlap = 0.5

    [scoring]
    joints = ["r_hip", "l_hip", "r_knee", "l_knee"]
    unverified = false                # also compare gold angle components whose
                                      # convention is unverified (metrics.GOLD_CONVENTIONS)

    [executor]
    name = "local"                    # local | serial (| dask, when installed)
    workers = 2
    scheduler = ""                    # address, for executors that connect to one

    [output]
    dir = "results/<name>"
    frames = true                     # the per-frame long-form CSV
    figures = true
    timeseries = 12                   # trials with a time-series figure (0: none)
    mot = false                       # OpenSim .mot files of every unit's angles
"""

from __future__ import annotations

import itertools
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from jointbench.estimators import registry
from jointbench.estimators.noise import NoiseModel, NoiseModelError
from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.scoring import alignment as alignment_mod
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.scoring.alignment import AlignmentSettings
from jointbench.evaluation.studies import executors
from jointbench.evaluation.studies.executors import ExecutorSettings

#: The configs folder shipped with the package (the repository's ``configs`` symlink).
CONFIGS_DIR = Path(__file__).resolve().parents[2] / "configs"
STUDIES_DIR = CONFIGS_DIR / "studies"
DATA_SOURCES = ("synthetic", "ui-prmd", "csv")
#: The synthetic generator's exercises (jointbench.evaluation.data.synthetic.EXERCISES) and
#: "static", the T-posture held throughout (for training Σy).
SYNTHETIC_EXERCISES = ("back-knee", "sit-front-knee", "side-hip", "step", "tandem", "static")
THETA0_MODES = ("fit", "null")
DEFAULT_N_STATIC = 8  # jointbench.models.calibration.DEFAULT_N_STATIC


# --- the typed settings ----------------------------------------------------------------


@dataclass(frozen=True)
class SyntheticData:
    seed: int
    exercises: tuple[str, ...]
    duration_s: float | None = None
    repetitions: int = 1
    gold_lag_s: float = 0.0


@dataclass(frozen=True)
class UIPRMDData:
    root: Path
    movements: tuple[int, ...] | None = None
    subjects: tuple[int, ...] | None = None
    repetitions: tuple[int, ...] | None = None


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
    def params_text(self) -> str:
        """The swept values as ``particles=512`` (empty without a sweep)."""
        return ",".join(f"{k}={_short_value(v)}" for k, v in self.swept.items())


@dataclass(frozen=True)
class OutputSettings:
    dir: Path
    frames: bool = True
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


class _Section:
    """Typed access to one table of the config, remembering which keys were read."""

    def __init__(self, doc: Any, name: str, file: str, set_keys: set[str]) -> None:
        self.name, self.file, self.set_keys = name, file, set_keys
        if doc is None:
            doc = {}
        if not isinstance(doc, dict):
            raise self.error(f"'{name}' must be a table, got {_describe(doc)}")
        self.doc = doc
        self.known: list[str] = []

    def key(self, k: str) -> str:
        return f"{self.name}.{k}" if self.name else k

    def error(self, message: str, key: str | None = None) -> ConfigError:
        origin = " (set on the command line)" if key and key in self.set_keys else ""
        return ConfigError(f"{self.file}: {message}{origin}")

    def get(self, k: str, kind: str, default: Any = None, allowed: Sequence | None = None):
        """The value of key ``k`` checked against ``kind`` (and ``allowed``), or ``default``."""
        self.known.append(k)
        if k not in self.doc:
            return default
        value = self.doc[k]
        full = self.key(k)
        ok, expected = _check_kind(value, kind)
        if not ok:
            raise self.error(f"{full} must be {expected}, got {_describe(value)}", full)
        if allowed is not None:
            values = value if isinstance(value, list) else [value]
            bad = [v for v in values if v not in allowed]
            if bad:
                raise self.error(
                    f"{full}: {bad[0]!r} is not allowed; allowed: {', '.join(map(str, allowed))}",
                    full,
                )
        return value

    def positive(self, k: str, kind: str, default: Any, strict: bool = True):
        value = self.get(k, kind, default)
        if value is not None and (value <= 0 if strict else value < 0):
            full = self.key(k)
            raise self.error(
                f"{full} must be {'positive' if strict else 'non-negative'}, got {value!r}", full
            )
        return value

    def done(self) -> None:
        unknown = [k for k in self.doc if k not in self.known]
        if unknown:
            full = self.key(unknown[0])
            where = f"in [{self.name}]" if self.name else "at the top level"
            raise self.error(
                f"unknown key '{full}'; allowed {where}: {', '.join(self.known)}", full
            )


def _check_kind(value: Any, kind: str) -> tuple[bool, str]:
    def is_int(v):
        return isinstance(v, int) and not isinstance(v, bool)

    def is_number(v):
        return isinstance(v, int | float) and not isinstance(v, bool)

    checks = {
        "str": (lambda v: isinstance(v, str), "a string"),
        "int": (is_int, "an integer"),
        "float": (is_number, "a number"),
        "bool": (lambda v: isinstance(v, bool), "true or false"),
        "table": (lambda v: isinstance(v, dict), "a table"),
        "list[int]": (
            lambda v: isinstance(v, list) and all(is_int(x) for x in v),
            "an array of integers",
        ),
        "list[str]": (
            lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v),
            "an array of strings",
        ),
        "list": (lambda v: isinstance(v, list), "an array"),
    }
    check, expected = checks[kind]
    return check(value), expected


def _describe(value: Any) -> str:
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


def _short_value(value: Any) -> str:
    return registry.toml_value(value) if not isinstance(value, str) else value


def parse_study(doc: dict[str, Any], file: str, set_keys: set[str] | None = None) -> StudyConfig:
    """Validate a parsed study document (see the module docstring for the format)."""
    set_keys = set_keys or set()
    top = _Section(doc, "", file, set_keys)
    sections = {
        k: top.get(k, "table", {})
        for k in (
            "study",
            "data",
            "calibration",
            "noise",
            "comparisons",
            "alignment",
            "scoring",
            "executor",
            "output",
        )
    }
    top.get("estimators", "list")
    top.done()

    study = _Section(sections["study"], "study", file, set_keys)
    name = study.get("name", "str", Path(file).stem)
    description = study.get("description", "str", "")
    seeds = study.get("seeds", "list[int]", [0])
    study.done()
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise study.error("study.seeds must be distinct non-negative integers, at least one")

    data = _parse_data(_Section(sections["data"], "data", file, set_keys))
    calibration = _parse_calibration(
        _Section(sections["calibration"], "calibration", file, set_keys)
    )
    noise_sec = _Section(sections["noise"], "noise", file, set_keys)
    noise = _load_noise(noise_sec, noise_sec.get("model", "str", "paper"), "noise.model")
    noise_sec.done()
    estimators = _parse_estimators(doc.get("estimators"), file, set_keys)
    comparisons, comp_resolved = _parse_comparisons(
        _Section(sections["comparisons"], "comparisons", file, set_keys), estimators
    )
    align = _parse_alignment(_Section(sections["alignment"], "alignment", file, set_keys))
    scoring = _Section(sections["scoring"], "scoring", file, set_keys)
    joints = scoring.get(
        "joints", "list[str]", list(metrics.DEFAULT_JOINTS), allowed=tuple(metrics.SCORABLE_JOINTS)
    )
    unverified = scoring.get("unverified", "bool", False)
    scoring.done()
    if not joints or len(set(joints)) != len(joints):
        raise scoring.error("scoring.joints must list distinct joints, at least one")
    executor = _parse_executor(_Section(sections["executor"], "executor", file, set_keys))
    output = _parse_output(_Section(sections["output"], "output", file, set_keys), name)

    resolved = {
        "study": {"name": name, "description": description, "seeds": list(seeds)},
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
            )
        },
        "scoring": {"joints": list(joints), "unverified": unverified},
        "executor": {
            "name": executor.name,
            "workers": executor.workers,
            "scheduler": executor.scheduler,
        },
        "output": {
            "dir": str(output.dir),
            "frames": output.frames,
            "figures": output.figures,
            "timeseries": output.timeseries,
            "mot": output.mot,
        },
    }
    return StudyConfig(
        name=name,
        description=description,
        path=file,
        seeds=tuple(seeds),
        data=data,
        calibration=calibration,
        noise=noise,
        estimators=tuple(estimators),
        comparisons=tuple(comparisons),
        alignment=align,
        joints=tuple(joints),
        unverified=unverified,
        executor=executor,
        output=output,
        resolved=resolved,
    )


def _parse_data(sec: _Section) -> DataSettings:
    if "source" not in sec.doc:
        raise sec.error(f"data.source is required; allowed: {', '.join(DATA_SOURCES)}")
    source = sec.get("source", "str", allowed=DATA_SOURCES)
    if source == "synthetic":
        seed = sec.get("seed", "int", 0)
        exercises = sec.get(
            "exercises", "list[str]", list(SYNTHETIC_EXERCISES), allowed=SYNTHETIC_EXERCISES
        )
        duration = sec.positive("duration_s", "float", None)
        hold = _synthetic_hold()
        if duration is not None and duration <= hold:
            raise sec.error(
                f"data.duration_s must exceed the generator's {hold:g} s of T-posture, "
                f"got {duration!r}",
                "data.duration_s",
            )
        repetitions = sec.positive("repetitions", "int", 1)
        gold_lag = sec.get("gold_lag_s", "float", 0.0)
        sec.done()
        if not exercises:
            raise sec.error("data.exercises must name at least one exercise")
        return SyntheticData(
            seed=seed,
            exercises=tuple(dict.fromkeys(exercises)),
            duration_s=None if duration is None else float(duration),
            repetitions=repetitions,
            gold_lag_s=float(gold_lag),
        )
    if source == "ui-prmd":
        root = Path(sec.get("root", "str", "../shared/data/ui-prmd")).expanduser()
        ids = {}
        for k in ("movements", "subjects", "repetitions"):
            values = sec.get(k, "list[int]", None)
            if values is not None and (not values or min(values) < 1):
                raise sec.error(
                    f"data.{k} must be numbers from 1 (e.g. [2, 5]), got {values}", f"data.{k}"
                )
            ids[k] = None if values is None else tuple(sorted(set(values)))
        sec.done()
        if not root.is_dir():
            raise sec.error(
                f"data.root: no such folder {str(root)!r} (relative to {Path.cwd()}); "
                "point it at a UI-PRMD copy with --set data.root=PATH",
                "data.root",
            )
        return UIPRMDData(root=root.resolve(), **ids)
    trials_doc = sec.get("trials", "list", None)
    sec.done()
    if not trials_doc:
        raise sec.error("data.trials must list at least one [[data.trials]] table for source csv")
    trials = []
    for i, item in enumerate(trials_doc):
        t = _Section(item, f"data.trials.{i}", sec.file, sec.set_keys)
        if "sensor" not in t.doc:
            raise t.error(f"data.trials.{i}.sensor is required (a NITE-style CSV file)")
        sensor = Path(t.get("sensor", "str"))
        gold = t.get("gold", "str", None)
        trial = CSVTrial(
            id=t.get("id", "str", sensor.name.split(".")[0]),
            sensor=sensor,
            gold=None if gold is None else Path(gold),
            subject=t.get("subject", "str", ""),
            exercise=t.get("exercise", "str", ""),
            side=t.get("side", "str", "right", allowed=("right", "left", "both")),
        )
        t.done()
        for label, p in (("sensor", trial.sensor), ("gold", trial.gold)):
            if p is not None and not p.is_file():
                raise t.error(f"data.trials.{i}.{label}: no such file {str(p)!r}")
        trials.append(trial)
    ids = [t.id for t in trials]
    if len(set(ids)) != len(ids):
        raise sec.error(f"data.trials: trial ids must be distinct, got {ids}")
    return CSVData(trials=tuple(trials))


def _synthetic_hold() -> float:
    """Seconds of T-posture the synthetic generator holds at the start (its default)."""
    import inspect

    from jointbench.evaluation.data import synthetic

    return float(inspect.signature(synthetic.make_trial).parameters["hold"].default)


def _resolved_data(data: DataSettings) -> dict[str, Any]:
    if isinstance(data, SyntheticData):
        out = {"source": "synthetic", "seed": data.seed, "exercises": list(data.exercises)}
        if data.duration_s is not None:
            out["duration_s"] = data.duration_s
        out["repetitions"] = data.repetitions
        out["gold_lag_s"] = data.gold_lag_s
        return out
    if isinstance(data, UIPRMDData):
        out = {"source": "ui-prmd", "root": str(data.root)}
        for k in ("movements", "subjects", "repetitions"):
            if getattr(data, k) is not None:
                out[k] = list(getattr(data, k))
        return out
    trials = []
    for t in data.trials:
        d = {"id": t.id, "sensor": str(t.sensor), "subject": t.subject, "exercise": t.exercise}
        if t.gold is not None:
            d["gold"] = str(t.gold)
        d["side"] = t.side
        trials.append(d)
    return {"source": "csv", "trials": trials}


def _parse_calibration(sec: _Section) -> CalibrationSettings:
    n_static = sec.positive("n_static", "int", DEFAULT_N_STATIC)
    theta0 = sec.get("theta0", "str", "fit", allowed=THETA0_MODES)
    sec.done()
    return CalibrationSettings(n_static=n_static, theta0=theta0)


def _load_noise(sec: _Section, source: str, key: str) -> NoiseSpec:
    if source == "paper":
        return NoiseSpec("paper", NoiseModel.paper())
    path = _find_file(source)
    try:
        model = NoiseModel.load(path)
    except NoiseModelError as e:
        raise sec.error(f"{key}: {e}", key) from None
    return NoiseSpec(str(path), model)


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


def _parse_estimators(items: Any, file: str, set_keys: set[str]) -> list[EstimatorEntry]:
    if not items:
        raise ConfigError(
            f"{file}: 'estimators' is required: an array of estimator tables or names, "
            f'e.g. estimators = ["passthrough", "estimators/pf.toml"]; registered: '
            f"{', '.join(registry.names())}"
        )
    entries: list[EstimatorEntry] = []
    for i, item in enumerate(items):
        where = f"estimators.{i}"
        if isinstance(item, str):
            item = _shorthand(item)
        sec = _Section(item, where, file, set_keys)
        config = sec.get("config", "str", None)
        name = sec.get("name", "str", None)
        label = sec.get("label", "str", None)
        params = dict(sec.get("params", "table", {}))
        sweep = sec.get("sweep", "table", {})
        noise_src = sec.get("noise", "str", None)
        sec.done()
        if (config is None) == (name is None):
            raise sec.error(
                f"{where} needs exactly one of 'config' (a file) or 'name' (registered)"
            )
        source = "inline"
        if config is not None:
            path = find_estimator_config(config)
            file_name, file_label, file_params = _load_estimator_config(path, sec, where)
            name, source = file_name, str(path)
            label = label or file_label
            params = {**file_params, **params}
        else:
            _check_registered(name, sec, where)
        family = label or name
        for k, values in sweep.items():
            if not isinstance(values, list) or not values:
                raise sec.error(
                    f"{where}.sweep.{k} must be a non-empty array, got {_describe(values)}",
                    f"{where}.sweep.{k}",
                )
        noise = None if noise_src is None else _load_noise(sec, noise_src, f"{where}.noise")
        keys = list(sweep)
        for combo in itertools.product(*(sweep[k] for k in keys)) if keys else [()]:
            swept = dict(zip(keys, combo, strict=True))
            full = {**params, **swept}
            try:
                registry.build(name, full, f"{file}: {where}")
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
        raise ConfigError(f"{file}: two estimators are labelled {dup!r}; give one a 'label'")
    return entries


def _shorthand(item: str) -> dict[str, Any]:
    """``"estimators/pf.toml"`` or ``"pf"`` (a shipped config if there is one, else a name)."""
    if item.endswith(".toml"):
        return {"config": item}
    if (CONFIGS_DIR / "estimators" / f"{item}.toml").is_file():
        return {"config": f"estimators/{item}.toml"}
    return {"name": item}


def _check_registered(name: str, sec: _Section, where: str) -> None:
    try:
        registry.get(name)
    except ConfigError as e:
        raise sec.error(f"{where}.name: {e}", f"{where}.name") from None
    except ImportError as e:
        raise sec.error(f"{where}.name: estimator {name!r} cannot be imported ({e})") from None


def _load_estimator_config(path: Path, sec: _Section, where: str) -> tuple[str, str, dict]:
    if not path.is_file():
        shipped = ", ".join(
            sorted(f"estimators/{p.name}" for p in (CONFIGS_DIR / "estimators").glob("*.toml"))
        )
        raise sec.error(
            f"{where}.config: no such estimator config {str(path)!r} (paths are relative to "
            f"{CONFIGS_DIR}; shipped: {shipped or 'none'})",
            f"{where}.config",
        )
    try:
        return registry.load_config(path)
    except ImportError as e:
        raise sec.error(f"{where}.config: {path}: estimator cannot be imported ({e})") from None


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
    sec: _Section, estimators: Sequence[EstimatorEntry]
) -> tuple[list[tuple[str, str]], dict[str, Any]]:
    labels = [e.label for e in estimators]
    families = {e.family for e in estimators}
    allowed = list(dict.fromkeys([*labels, *sorted(families)]))
    default = ["passthrough"] if "passthrough" in allowed else []
    baselines = sec.get("baselines", "list[str]", default, allowed=allowed)
    others = sec.get("estimators", "list[str]", [], allowed=allowed)
    # --- stats (issue 12): multiplicity correction of the verdict across comparisons
    correction = sec.get("correction", "str", "holm", allowed=("holm", "fdr_bh"))
    # --- end stats
    sec.done()

    def expand(names: Sequence[str]) -> list[str]:
        out = []
        for n in names:
            out += [e.label for e in estimators if n in (e.label, e.family)]
        return list(dict.fromkeys(out))

    base = expand(baselines)
    compared = expand(others) if others else labels
    pairs = [(b, e) for b in base for e in compared if e != b]
    resolved = {"baselines": list(baselines), "estimators": list(others)}
    return pairs, {**resolved, "correction": correction}


def _parse_alignment(sec: _Section) -> AlignmentSettings:
    lag = sec.get("lag", "str", "none", allowed=alignment_mod.LAG_METHODS)
    angle = sec.get("angle", "str", "r_knee.flexion")
    reference = sec.get("reference", "str", "positions", allowed=alignment_mod.LAG_REFERENCES)
    max_lag = sec.positive("max_lag_s", "float", 2.0)
    offset = sec.get("offset", "str", "none", allowed=alignment_mod.OFFSET_POLICIES)
    offset_frames = sec.positive("offset_frames", "int", 15)
    min_overlap = sec.positive("min_overlap", "float", 0.5)
    sec.done()
    sided = alignment_mod.resolve_angle(angle, "right")
    try:
        joint, _ = alignment_mod.parse_angle(sided)
        metrics.joint_kind(joint)
    except ValueError as e:
        raise sec.error(f"alignment.angle: {e}", "alignment.angle") from None
    if reference == "positions" and sided not in alignment_mod.POSITION_ANGLES:
        allowed = [*alignment_mod.POSITION_ANGLES, "or any of them without the side prefix"]
        raise sec.error(
            f"alignment.angle {angle!r} cannot be computed from positions; allowed with "
            f"reference = 'positions': {', '.join(allowed)}",
            "alignment.angle",
        )
    if min_overlap > 1:
        raise sec.error(f"alignment.min_overlap must be at most 1, got {min_overlap}")
    return AlignmentSettings(
        lag=lag,
        angle=angle,
        reference=reference,
        max_lag_s=float(max_lag),
        offset=offset,
        offset_frames=offset_frames,
        min_overlap=float(min_overlap),
    )


def _parse_executor(sec: _Section) -> ExecutorSettings:
    name = sec.get("name", "str", "local", allowed=executors.names())
    workers = sec.positive("workers", "int", 2)
    scheduler = sec.get("scheduler", "str", "")
    sec.done()
    return ExecutorSettings(name=name, workers=workers, scheduler=scheduler)


def _parse_output(sec: _Section, name: str) -> OutputSettings:
    out = OutputSettings(
        dir=Path(sec.get("dir", "str", f"results/{name}")).expanduser(),
        frames=sec.get("frames", "bool", True),
        figures=sec.get("figures", "bool", True),
        timeseries=sec.positive("timeseries", "int", 12, strict=False),
        mot=sec.get("mot", "bool", False),
    )
    sec.done()
    return out


# --- writing back --------------------------------------------------------------------


def to_toml(doc: dict[str, Any]) -> str:
    """TOML text for a resolved config (tables, arrays of tables, inline parameter tables)."""
    lines: list[str] = []

    def value(v: Any) -> str:
        if isinstance(v, dict):
            return "{ " + ", ".join(f"{_key(k)} = {value(x)}" for k, x in v.items()) + " }"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return registry.toml_value(v)

    def table(prefix: str, d: dict[str, Any], array: bool = False) -> None:
        scalars = {k: v for k, v in d.items() if not _is_table_array(v) and not isinstance(v, dict)}
        inline = {k: v for k, v in d.items() if isinstance(v, dict) and array}
        lines.append(f"[[{prefix}]]" if array else f"[{prefix}]")
        for k, v in {**scalars, **inline}.items():
            lines.append(f"{_key(k)} = {value(v)}")
        for k, v in d.items():
            if isinstance(v, dict) and not array:
                lines.append("")
                table(f"{prefix}.{_key(k)}", v)
            elif _is_table_array(v):
                for item in v:
                    lines.append("")
                    table(f"{prefix}.{_key(k)}", item, array=True)

    for k, v in doc.items():
        if _is_table_array(v):
            for item in v:
                table(_key(k), item, array=True)
                lines.append("")
        elif isinstance(v, dict):
            table(_key(k), v)
            lines.append("")
        else:
            lines.insert(0, f"{_key(k)} = {value(v)}")
    return "\n".join(lines).rstrip() + "\n"


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() else registry.toml_value(k)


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
    """

    path: str
    static: DataSettings | None
    cyclic: DataSettings | None
    n_static: int | None
    prior: NoiseSpec
    symmetric: bool
    min_steps: int


def load_training(path: str | Path, overrides: Sequence[str] = ()) -> TrainingConfig:
    """Read and validate a training config.

    Format: ``[static]`` and ``[cyclic]`` tables, each a data selection with the keys of
    a study's ``[data]`` (``source``, ``root``, ``movements``, ``subjects``...), and an
    optional ``[training]`` table (``n_static``, ``prior``, ``symmetric``, ``min_steps``).
    A study config also works: its ``[data]`` serves as both.
    """
    file = find_study_config(path)
    doc = read_toml(file)
    set_keys = apply_overrides(doc, overrides)
    where = str(file)
    if "data" in doc and "estimators" in doc:
        study = parse_study(doc, where, set_keys)
        n_static = study.calibration.n_static
        return TrainingConfig(where, study.data, study.data, n_static, study.noise, True, 10)
    top = _Section(doc, "", where, set_keys)
    static_doc = top.get("static", "table", None)
    cyclic_doc = top.get("cyclic", "table", None)
    training_doc = top.get("training", "table", {})
    top.done()
    if static_doc is None and cyclic_doc is None:
        raise ConfigError(f"{where}: a training config needs a [static] or a [cyclic] table")
    static = _parse_data(_Section(static_doc, "static", where, set_keys)) if static_doc else None
    cyclic = _parse_data(_Section(cyclic_doc, "cyclic", where, set_keys)) if cyclic_doc else None
    sec = _Section(training_doc, "training", where, set_keys)
    default_n = DEFAULT_N_STATIC if isinstance(static, UIPRMDData) else None
    n_static = sec.positive("n_static", "int", default_n)
    prior = _load_noise(sec, sec.get("prior", "str", "paper"), "training.prior")
    symmetric = sec.get("symmetric", "bool", True)
    min_steps = sec.positive("min_steps", "int", 10)
    sec.done()
    return TrainingConfig(where, static, cyclic, n_static, prior, symmetric, min_steps)
