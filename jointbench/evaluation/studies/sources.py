"""Where a study's trials come from: listed at the edge, loaded one by one inside units.

:func:`trial_keys` lists the trials a study's data settings select, cheaply and before
anything runs (a missing folder or an empty selection is a config error, exit code 2);
:func:`load_trial` reads or generates one of them inside a unit, so that a file a reader
rejects fails only the units of that trial. Loads are cached per process, since the
units of one trial (one per estimator and seed) often land on the same worker.
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path

from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.studies.config import CSVData, DataSettings, SyntheticData, UIPRMDData
from jointbench.types.recordings import Trial, TrialMeta

_UIPRMD_NAME = re.compile(r"^m(\d+)_s(\d+)_e(\d+)_positions\.txt(\.gz)?$")
_UIPRMD_FOLDER = "Segmented Movements"


@dataclass(frozen=True)
class TrialKey:
    """One trial of a study, before it is loaded.

    Attributes
    ----------
    id : str
        Its name in every table (``uiprmd-m02_s01_e01``, ``synthetic-back-knee``...).
    locator : tuple
        What the source needs to load it: ``(exercise,)`` for synthetic trials,
        ``(movement, subject, repetition)`` for UI-PRMD, ``(index,)`` for CSV files.
    """

    id: str
    locator: tuple


def trial_keys(data: DataSettings) -> list[TrialKey]:
    """Every trial the data settings select, in a stable order.

    Raises
    ------
    ConfigError
        The selection is empty or names something that does not exist.
    """
    if isinstance(data, SyntheticData):
        if not data.swept:
            return [
                TrialKey(f"synthetic-{ex}-{rep:02d}", (ex, rep))
                for ex in data.exercises
                for rep in range(1, data.repetitions + 1)
            ]
        return [
            TrialKey(f"synthetic-{condition_label(ex, v, a)}-{rep:02d}", (ex, rep, v, a))
            for v in data.speed_scales
            for a in data.amplitude_scales
            for ex in data.exercises
            for rep in range(1, data.repetitions + 1)
        ]
    if isinstance(data, UIPRMDData):
        return _uiprmd_keys(data)
    if isinstance(data, CSVData):
        return [TrialKey(t.id, (i,)) for i, t in enumerate(data.trials)]
    raise TypeError(f"unknown data settings {data!r}")


def condition_label(exercise: str, speed: float, amplitude: float) -> str:
    """``back-knee@v0.5a1``: an exercise at a speed and amplitude scale of a sweep."""
    return f"{exercise}@v{speed:g}a{amplitude:g}"


def _uiprmd_folder(root: Path) -> Path:
    if (root / _UIPRMD_FOLDER).is_dir():
        return root / _UIPRMD_FOLDER
    if root.name == _UIPRMD_FOLDER and root.is_dir():
        return root
    raise ConfigError(
        f"data.root {str(root)!r}: no '{_UIPRMD_FOLDER}' folder (not a UI-PRMD copy?)"
    )


def _uiprmd_keys(data: UIPRMDData) -> list[TrialKey]:
    positions = _uiprmd_folder(data.root) / "Kinect" / "Positions"
    if not positions.is_dir():
        raise ConfigError(f"data.root {str(data.root)!r}: no 'Kinect/Positions' folder")
    found = set()
    for path in positions.iterdir():
        match = _UIPRMD_NAME.match(path.name)
        if match:
            found.add((int(match[1]), int(match[2]), int(match[3])))
    wanted = (data.movements, data.subjects, data.repetitions)
    for i, (name, values) in enumerate(
        zip(("movements", "subjects", "repetitions"), wanted, strict=True)
    ):
        if values is None:
            continue
        missing = sorted(set(values) - {k[i] for k in found})
        if missing:
            available = sorted({k[i] for k in found})
            raise ConfigError(
                f"data.{name}: no UI-PRMD files for {missing} under {positions}; "
                f"available: {available}"
            )
    keys = sorted(k for k in found if all(w is None or k[i] in w for i, w in enumerate(wanted)))
    if not keys:
        raise ConfigError(f"data: no UI-PRMD trial under {positions} matches the selection")
    return [TrialKey(f"uiprmd-m{m:02d}_s{s:02d}_e{e:02d}", (m, s, e)) for m, s, e in keys]


def identity(data: DataSettings, key: TrialKey) -> dict:
    """What determines a trial's content, for unit hashes (not where the files sit)."""
    if isinstance(data, SyntheticData):
        # make_trials spawns one generator per trial of the whole set: a trial depends on
        # the exercise list, not only on its own exercise.
        return {
            "source": "synthetic",
            "seed": data.seed,
            "duration_s": data.duration_s,
            "exercises": list(data.exercises),
            "repetitions": data.repetitions,
            "gold_lag_s": data.gold_lag_s,
            "trial": list(key.locator),  # a sweep's locator holds its speed and amplitude
        }
    if isinstance(data, UIPRMDData):
        out = {"source": "ui-prmd", "trial": list(key.locator)}
        if data.gold != "plug-in-gait":  # the default keeps existing unit hashes
            out["gold"] = data.gold
        return out
    t = data.trials[key.locator[0]]
    return {"source": "csv", "sensor": str(t.sensor), "gold": str(t.gold), "id": t.id}


@functools.lru_cache(maxsize=8)
def load_trial(data: DataSettings, key: TrialKey, require_gold: bool = True) -> Trial:
    """Read or generate one trial (cached per process).

    Parameters
    ----------
    data : DataSettings
    key : TrialKey
        One of ``trial_keys(data)``.
    require_gold : bool
        False reads UI-PRMD trials without Vicon files (gold None), for training.

    Raises
    ------
    RecordingError
        A reader rejected a file.
    """
    if isinstance(data, SyntheticData):
        return _synthetic_trial(data, key)
    if isinstance(data, UIPRMDData):
        from jointbench.evaluation.data.readers.uiprmd import read_uiprmd_trial

        m, s, e = key.locator
        return read_uiprmd_trial(data.root, m, s, e, require_gold=require_gold, gold=data.gold)
    # any supported format, chosen from the file (readers.detect).
    from jointbench.evaluation.data.readers.detect import read_gold, read_sensor

    t = data.trials[key.locator[0]]
    sensor = read_sensor(t.sensor)
    gold = read_gold(t.gold) if t.gold is not None else None
    meta = TrialMeta(subject=t.subject, exercise=t.exercise, side=t.side, source=str(t.sensor))
    return Trial(id=t.id, sensor=sensor, gold=gold, meta=meta)


def _synthetic_trial(data: SyntheticData, key: TrialKey) -> Trial:
    """The trial of ``synthetic.make_trials`` over the whole exercise list that ``key`` names.

    Generating a trial takes milliseconds, so the set is made and one trial picked: the
    trials are exactly those of ``make_trials(data.exercises, data.seed, ...)``.
    """
    from jointbench.evaluation.data import synthetic

    kwargs = {"gold_lag": data.gold_lag_s}
    if data.duration_s is not None:
        kwargs["duration"] = data.duration_s
    exercise, rep = key.locator[:2]
    if len(key.locator) == 4:
        # A sweep's condition: the same set (same seed, same draws) at its speed and
        # amplitude, and the condition in the exercise column so tables keep them apart.
        speed, amplitude = key.locator[2:]
        return _synthetic_condition(data, exercise, rep, speed, amplitude, kwargs)
    trials = synthetic.make_trials(
        list(data.exercises), seed=data.seed, repetitions=data.repetitions, **kwargs
    )
    return trials[data.exercises.index(exercise) * data.repetitions + rep - 1]


def _synthetic_condition(
    data: SyntheticData, exercise: str, rep: int, speed: float, amplitude: float, kwargs: dict
) -> Trial:
    from dataclasses import replace

    from jointbench.evaluation.data import synthetic

    trials = synthetic.make_trials(
        list(data.exercises),
        seed=data.seed,
        repetitions=data.repetitions,
        speed_scale=speed,
        amplitude_scale=amplitude,
        **kwargs,
    )
    trial = trials[data.exercises.index(exercise) * data.repetitions + rep - 1]
    meta = replace(trial.meta, exercise=condition_label(exercise, speed, amplitude))
    return replace(trial, id=f"synthetic-{meta.exercise}-{rep:02d}", meta=meta)
