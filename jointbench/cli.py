"""The ``jointbench`` command line.

Exit codes: 0 success; 1 a study finished with failed units (listed in trials.csv and
report.md); 2 bad input (a missing file, a bad config, a recording or calibration that
cannot be used), always one message on stderr and never a traceback; 3 an internal
error (``--debug`` shows its traceback); 130 interrupted (a study resumes with
``--resume``).

An interrupted process exits within :data:`EXIT_GRACE_S` of its one-line message, even
if something in the interpreter's own exit would wait forever (:func:`console_main`).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from jointbench.types.errors import ConfigError, JointbenchError

EXIT_OK, EXIT_FAILED_UNITS, EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
#: Seconds an interrupted process's normal exit may take before it is cut short.
EXIT_GRACE_S = 10.0

DESCRIPTION = """\
Compare joint-angle estimators for Kinect-style skeleton trackers against a
motion-capture gold standard (De Rosario et al. 2014, as a framework).

Start here:
  jointbench study paper-synthetic     the paper's comparison on synthetic trials
  jointbench study ui-prmd             the same on the UI-PRMD sample (real Kinect + Vicon)
  jointbench report results/paper-synthetic
  jointbench COMMAND --help            what a command takes
"""

STUDY_HELP = """\
Run a study: every trial x estimator x params x seed of CONFIG, in parallel, then
write the per-frame table, summary.csv, comparisons.csv, trials.csv, figures and
report.md to the output folder (default results/<study name>).

CONFIG is a study config file or the name of a shipped one (paper-synthetic, ui-prmd;
in jointbench/configs/studies/). Any key can be overridden with --set KEY=VALUE: the
value is read as TOML, or as a plain string where it is not valid TOML.

examples:
  jointbench study paper-synthetic
  jointbench study ui-prmd --set data.root=/data/UI-PRMD --set data.subjects=[1]
  jointbench study paper-synthetic --set data.duration_s=5 --set executor.workers=1
  jointbench study my-study.toml --out results/try2 --resume

Each unit's result is saved in OUT/units/ as it finishes; after an interruption, the
same command with --resume redoes only what is missing (and failed units).
"""

RUN_HELP = """\
Run one estimator on one recording and write its per-frame angles: a CSV (hip and
knee angles in degrees, the 19 state values in radians, validity flags, diagnostics)
and an OpenSim .mot file. With a gold standard, also print the mean absolute errors.

ESTIMATOR is a registered name (pf, ukf, dls-ik, passthrough, geometric), a shipped
config name, or an estimator config file. RECORDING is one of:
  a NITE-style CSV stream            recordings/trial.csv   (gold with --gold FILE)
  a UI-PRMD Kinect positions file    .../Kinect/Positions/m02_s01_e01_positions.txt.gz
  a synthetic exercise               synthetic:back-knee    (see --data-seed, --duration)

examples:
  jointbench run pf synthetic:side-hip --set particles=2048
  jointbench run ukf "data/Segmented Movements/Kinect/Positions/m05_s01_e01_positions.txt.gz"
"""

REPORT_HELP = """\
Redraw the figures and report.md of a study folder from its saved tables
(summary.csv, comparisons.csv, trials.csv, provenance.json and the per-frame
table: frames.csv, frames.csv.gz or frames.parquet, whichever the folder has).
Nothing is re-run.
"""

TRAIN_HELP = """\
Estimate a noise model as in the paper's "Model training": the observation
covariance (full) from static recordings of the sensor and the random-walk step SDs
(diagonal) from the gold standard's frame-to-frame differences of cyclic movements,
both made left-right symmetric. Writes the noise-model file the PF and the UKF read
(a study's noise.model or an estimator entry's noise key).

CONFIG is a TOML file with a [static] and/or a [cyclic] table, each a data selection
with the keys of a study's [data] (source, root, movements, subjects, ...), and an
optional [training] table (n_static, prior, symmetric, min_steps). A study config
works too: its [data] serves as both.

example (train.toml):
  [static]
  source = "ui-prmd"
  root = "/data/UI-PRMD"              # the first 8 frames of every repetition
  [cyclic]
  source = "ui-prmd"
  root = "/data/UI-PRMD"
  movements = [2, 5, 6]               # Vicon angle steps of these movements
  [training]
  prior = "paper"                     # or a noise-model file, for what is not trained
  symmetric = true                    # left-right averaging

  jointbench train train.toml --out configs/noise/ui-prmd.toml
  jointbench train configs/training/ui-prmd.toml --set 'static.subjects=[1]' \
      --set 'cyclic.subjects=[1]' --out noise-s01.toml
"""


def _parser() -> argparse.ArgumentParser:
    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="jointbench", description=DESCRIPTION, formatter_class=fmt
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks of internal errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser(
        "study", help="run a study from a config file", description=STUDY_HELP, formatter_class=fmt
    )
    p.add_argument("config", metavar="CONFIG", help="study config file or shipped config name")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key (repeatable), e.g. data.subjects=[1,2]",
    )
    p.add_argument("--out", metavar="DIR", help="output folder (default: output.dir)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the units already saved in DIR/units and run only the rest",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="write in DIR even if it holds another study or files jointbench did not "
        "write (removes jointbench's outputs there first: tables, report, units, figures)",
    )
    p.add_argument(
        "--executor",
        metavar="NAME",
        help="local (processes, default), serial, or dask (an existing Dask cluster with "
        "--scheduler, else a LocalCluster on this machine)",
    )
    p.add_argument("--workers", type=int, metavar="N", help="worker processes (default 2)")
    p.add_argument(
        "--scheduler", metavar="ADDR", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser(
        "run", help="run one estimator on one recording", description=RUN_HELP, formatter_class=fmt
    )
    p.add_argument("estimator", metavar="ESTIMATOR")
    p.add_argument("recording", metavar="RECORDING")
    p.add_argument("--gold", metavar="FILE", help="gold-standard CSV for a NITE-style stream")
    p.add_argument("--out", metavar="DIR", default=".", help="output folder (default: here)")
    p.add_argument(
        "--set",
        dest="params",
        action="append",
        default=[],
        metavar="PARAM=VALUE",
        help="estimator hyperparameter (repeatable), e.g. particles=2048",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the estimator's generator")
    p.add_argument(
        "--n-static",
        type=int,
        default=None,
        metavar="N",
        help="static frames for calibration (default 8)",
    )
    p.add_argument(
        "--noise", metavar="FILE", help="noise-model file (default: the paper's Table 1)"
    )
    # alignment, as a study's [alignment]
    p.add_argument(
        "--lag",
        metavar="MODE",
        default=None,
        help="none, xcorr or a fixed lag in seconds (gold time minus sensor time); default: "
        "xcorr for a gold standard of angles only, none for full rotations",
    )
    p.add_argument(
        "--max-lag",
        type=float,
        default=None,
        metavar="S",
        help="half-width of the xcorr lag search window, seconds (default 1.5)",
    )
    p.add_argument(
        "--lag-angle",
        default=None,
        metavar="ANGLE",
        help="reference angle of the lag, e.g. r_elbow.flexion (default hip.flexion: the "
        "exercising side's)",
    )
    p.add_argument(
        "--lag-reference",
        default=None,
        choices=("positions", "estimate"),
        help="sensor side of the lag correlation (default positions)",
    )
    p.add_argument(
        "--min-correlation",
        type=float,
        default=None,
        metavar="R",
        help="warn when the lag's correlation is below this (default 0.8)",
    )
    p.add_argument("--data-seed", type=int, default=0, help="seed of a synthetic recording")
    p.add_argument("--duration", type=float, default=None, help="seconds of a synthetic recording")

    p = sub.add_parser(
        "report",
        help="re-render a study's figures and report",
        description=REPORT_HELP,
        formatter_class=fmt,
    )
    p.add_argument("dir", metavar="DIR", help="a study output folder")

    p = sub.add_parser(
        "train",
        help="estimate a noise model from recordings",
        description=TRAIN_HELP,
        formatter_class=fmt,
    )
    p.add_argument("config", metavar="CONFIG", help="training config file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--out", metavar="FILE", required=True, help="noise-model file to write")

    sub.add_parser(
        "estimators",
        help="list the registered estimators, online or offline",
        description="The registered estimators: name, online (stream gives the final "
        "estimates) or offline (a smoother: run revises earlier frames), and a summary.",
    )

    p = sub.add_parser(
        "bench",
        help="measure estimator speed (frames/s)",
        add_help=False,
        description="Benchmarks (jointbench.evaluation.benchmark); --help lists their options.",
    )
    p.add_argument("args", nargs=argparse.REMAINDER)
    return parser


#: What counts as bad input: reported in one line, exit code 2. Every jointbench error
#: derives from JointbenchError; the file-system errors are those a user-given path
#: raises (missing, a folder where a file is expected, no permission, already there).
BAD_INPUT_ERRORS: tuple[type[BaseException], ...] = (
    JointbenchError,
    FileNotFoundError,
    FileExistsError,
    IsADirectoryError,
    NotADirectoryError,
    PermissionError,
)


def _bad_input_message(error: BaseException) -> str:
    """One line for a bad-input error: an OS error names its path."""
    if isinstance(error, OSError) and error.filename:
        return f"{error.filename}: {error.strerror or error}"
    return str(error)


def _stopping() -> None:
    """Issue 17: once an interrupt (Ctrl-C, SIGTERM) is being handled, the process is
    stopping: a second Ctrl-C must not interrupt its clean-up or exit (a traceback, or a
    hang in the interpreter's exit), so further ones are ignored."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _error(message: str) -> None:
    print(f"jointbench: error: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``jointbench`` console script; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["bench"]:
        # Everything after "bench" is the benchmark's own (argparse's REMAINDER would
        # stop at the first option).
        return _bench(argparse.Namespace(args=argv[1:], debug=False))
    parser = _parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    commands = {
        "study": _study,
        "run": _run,
        "report": _report,
        "train": _train,
        "bench": _bench,
        "estimators": _estimators,
    }
    try:
        return commands[args.command](args)
    except KeyboardInterrupt:
        _stopping()
        _error("interrupted")
        return EXIT_INTERRUPTED
    except BAD_INPUT_ERRORS as e:
        _error(_bad_input_message(e))
        return EXIT_BAD_INPUT
    except Exception as e:  # noqa: BLE001 - the last line of defence: no tracebacks
        if args.debug:
            raise
        _error(f"internal error: {type(e).__name__}: {e} (run with --debug for the traceback)")
        return EXIT_INTERNAL


# --- estimators --------------------------------------------------------------------


def _estimators(args: argparse.Namespace) -> int:
    from jointbench.estimators import registry

    rows = registry.describe()
    width = max(len(name) for name, _, _ in rows)
    for name, mode, summary in rows:
        print(f"{name:<{width}}  {mode:<7}  {summary}")
    return EXIT_OK


# --- study -------------------------------------------------------------------------


def _study(args: argparse.Namespace) -> int:
    from concurrent.futures.process import BrokenProcessPool
    from dataclasses import replace

    from jointbench.evaluation.pipeline import run_study
    from jointbench.evaluation.studies.config import load_study
    from jointbench.evaluation.studies.progress import ProgressBar

    config = load_study(args.config, args.overrides, out=args.out)
    executor = config.executor
    if args.executor is not None or args.workers is not None or args.scheduler is not None:
        from jointbench.evaluation.studies import executors

        if args.executor is not None and args.executor not in executors.names():
            raise ConfigError(
                f"--executor {args.executor!r}: unknown; available: {', '.join(executors.names())}"
            )
        if args.workers is not None and args.workers < 1:
            raise ConfigError(f"--workers must be at least 1, got {args.workers}")
        executor = replace(
            executor,
            **{
                k: v
                for k, v in (
                    ("name", args.executor),
                    ("workers", args.workers),
                    ("scheduler", args.scheduler),
                )
                if v is not None
            },
        )
    started = time.monotonic()
    # each worker compiles an estimator's kernels in its first unit of it
    warmup = getattr(executor, "workers", 1) or 1
    bar = None if args.quiet else ProgressBar(label=f"{config.name} ", warmup=warmup)
    resume_hint = _resume_hint(args, config)
    try:
        outcome = run_study(
            config, resume=args.resume, executor=executor, progress=bar, force=args.force
        )
    except KeyboardInterrupt:
        _stopping()
        _error(
            f"interrupted; finished units are saved in {config.output.dir}/units. "
            f"Continue with: {resume_hint}"
        )
        return EXIT_INTERRUPTED
    except BrokenProcessPool as e:
        _error(
            f"a worker process died ({e}); finished units are saved. Continue with: {resume_hint}"
        )
        return EXIT_FAILED_UNITS
    seconds = time.monotonic() - started
    report = outcome.out_dir / "report.md"
    # a doubtful lag is listed in trials.csv; say so here too.
    trials = outcome.tables.trials
    if "warnings" in trials:
        pairs = zip(trials["trial"], trials["warnings"], strict=True)
        warned = sorted({str(t) for t, w in pairs if w})
        if warned:
            print(
                f"jointbench: warning: {len(warned)} trial(s) with a doubtful lag "
                f"({', '.join(warned[:5])}{', ...' if len(warned) > 5 else ''}): see the "
                "warnings column of trials.csv",
                file=sys.stderr,
            )
    done = (
        f"{outcome.total} units ({outcome.skipped} resumed)"
        if outcome.skipped
        else f"{outcome.total} units"
    )
    if outcome.failed:
        print(
            f"study {config.name}: {done}, {outcome.failed} failed (see trials.csv); "
            f"report: {report} ({seconds:.0f} s)",
            file=sys.stderr,
        )
        return EXIT_FAILED_UNITS
    print(
        f"study {config.name}: {done}, none failed; report: {report} ({seconds:.0f} s)",
        file=sys.stderr,
    )
    return EXIT_OK


def _resume_hint(args: argparse.Namespace, config) -> str:
    parts = ["jointbench study", _quote(args.config)]
    parts += [f"--set {_quote(s)}" for s in args.overrides]
    parts += [f"--out {_quote(str(config.output.dir))}", "--resume"]
    return " ".join(parts)


def _quote(text: str) -> str:
    import shlex

    return shlex.quote(text)


# --- run ---------------------------------------------------------------------------------


def _estimator_from_arg(text: str, params: Sequence[str], noise: str | None = None):
    """(name, label, params) of the run command's ESTIMATOR and --set PARAM=VALUE.

    A config file that declares ``noise = "trained"`` is refused without ``--noise``
    (``noise``: the flag's value), as a study refuses it the paper's model.
    """
    from jointbench.estimators import registry
    from jointbench.evaluation.studies.config import (
        CONFIGS_DIR,
        find_estimator_config,
        parse_value,
    )

    path = Path(text)
    shipped = CONFIGS_DIR / "estimators" / f"{text}.toml"
    if text.endswith(".toml") or path.is_file() or shipped.is_file():
        is_file = text.endswith(".toml") or path.is_file()
        file = find_estimator_config(text) if is_file else shipped
        config = registry.read_config(file)
        name, label, base = config.name, config.label, config.params
        if config.noise == registry.TRAINED_NOISE and noise is None:
            raise ConfigError(
                f'{file}: estimator.noise = "trained" but no noise model given (the paper\'s '
                "would be used); give one with --noise FILE (made by jointbench train), "
                "e.g. --noise configs/noise/uiprmd-s01.toml"
            )
    else:
        name, label, base = text, text, {}
        registry.get(name)
    extra = {}
    for item in params:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"--set {item!r}: expected PARAM=VALUE, e.g. particles=2048")
        extra[key.strip()] = parse_value(value.strip())
    return name, label, {**base, **extra}


def _recording(args: argparse.Namespace):
    """The run command's RECORDING as a Trial."""
    from jointbench.evaluation.studies.config import (
        SYNTHETIC_EXERCISES,
        CSVData,
        CSVTrial,
        SyntheticData,
        UIPRMDData,
    )
    from jointbench.evaluation.studies.sources import TrialKey, load_trial

    text = args.recording
    if text.startswith("synthetic:"):
        exercise = text.removeprefix("synthetic:")
        if exercise not in SYNTHETIC_EXERCISES:
            raise ConfigError(
                f"{text}: unknown synthetic exercise; allowed: {', '.join(SYNTHETIC_EXERCISES)}"
            )
        if args.duration is not None and args.duration <= 0:
            raise ConfigError(f"--duration must be positive, got {args.duration}")
        data = SyntheticData(seed=args.data_seed, exercises=(exercise,), duration_s=args.duration)
        return load_trial(data, TrialKey(f"synthetic-{exercise}-01", (exercise, 1)))
    path = Path(text)
    if not path.is_file():
        raise FileNotFoundError(2, "no such recording file", text)
    import re

    match = re.match(r"^m(\d+)_s(\d+)_e(\d+)_positions\.txt(\.gz)?$", path.name)
    if match and path.parent.name == "Positions" and path.parent.parent.name == "Kinect":
        m, s, e = (int(match[i]) for i in (1, 2, 3))
        data = UIPRMDData(root=path.parent.parent.parent)
        return load_trial(data, TrialKey(f"uiprmd-m{m:02d}_s{s:02d}_e{e:02d}", (m, s, e)))
    gold = None
    if args.gold is not None:
        gold = Path(args.gold)
        if not gold.is_file():
            raise FileNotFoundError(2, "no such gold-standard file", args.gold)
    data = CSVData(trials=(CSVTrial(id=path.name.split(".")[0], sensor=path, gold=gold),))
    return load_trial(data, TrialKey(data.trials[0].id, (0,)))


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    from jointbench.estimators import base, registry
    from jointbench.estimators.noise import NoiseModel
    from jointbench.evaluation.data.sanity import check_estimator_inputs
    from jointbench.evaluation.reporting import export
    from jointbench.evaluation.reporting.figures import slug
    from jointbench.evaluation.scoring import metrics
    from jointbench.evaluation.scoring.alignment import lag_warnings
    from jointbench.evaluation.scoring.score import score_trajectory
    from jointbench.evaluation.studies import outdir
    from jointbench.models.calibration import DEFAULT_N_STATIC, calibrate_stream, to_observations

    out = outdir.check_output_dir(args.out)  # before any work
    name, label, params = _estimator_from_arg(args.estimator, args.params, args.noise)
    estimator = registry.build(name, params, where=args.estimator)
    noise = NoiseModel.load(args.noise) if args.noise else NoiseModel.paper()
    trial = _recording(args)
    n_static = args.n_static if args.n_static is not None else DEFAULT_N_STATIC
    if n_static < 1:
        raise ConfigError(f"--n-static must be at least 1, got {n_static}")
    calibration = calibrate_stream(trial.sensor, n_static=n_static)
    observations = to_observations(trial.sensor, calibration)
    check_estimator_inputs(
        label,
        type(estimator).needs_orientations,
        observations.segment_rotations is not None,
        trial.id,
    )
    rng = np.random.default_rng(np.random.SeedSequence(args.seed))
    started = time.perf_counter()
    trajectory = base.run(estimator, observations, calibration, noise, rng)
    seconds = time.perf_counter() - started
    stem = f"{slug(trial.id)}__{slug(label)}"
    csv_path = export.write_angles_csv(
        out / f"{stem}.angles.csv",
        trajectory.time,
        trajectory.states,
        trajectory.valid,
        trajectory.partial,
        extra={f"diag_{k}": v for k, v in trajectory.diagnostics.items()},
    )
    mot_path = export.write_mot(
        out / f"{stem}.mot", trajectory.time, trajectory.states, name=f"{trial.id} {label}"
    )
    print(
        f"{label} on {trial.id}: {len(trajectory)} frames in {seconds:.2f} s "
        f"({len(trajectory) / max(seconds, 1e-9):.0f} frames/s)"
    )
    print(f"wrote {csv_path}\nwrote {mot_path}")
    if trial.gold is not None:
        # Recorded gold standards with angles only (UI-PRMD) are not synchronised: align
        # them as the ui-prmd study does; full rotations (synthetic) share the clock.
        settings = _run_alignment(args, trial.gold)
        scored = score_trajectory(
            trajectory, observations, trial.gold, settings, metrics.DEFAULT_JOINTS, trial.meta.side
        )
        corr = scored.lag.correlation
        print(
            f"lag {scored.lag.lag_s:+.3f} s ({settings.lag}"
            + (f", on {settings.angle}" if settings.lag != "none" else "")
            + (f", correlation {corr:.3f}" if np.isfinite(corr) else "")
            + ")"
        )
        for warning in lag_warnings(scored.lag, settings):
            print(f"jointbench: warning: {warning}", file=sys.stderr)
        print("mean absolute error against the gold standard (deg):")
        for joint, score in scored.scores.items():
            cells = [
                f"{c} {np.nanmean(np.abs(np.rad2deg(score.error[:, k]))):.1f}"
                for k, c in enumerate(metrics.ERROR_COMPONENTS)
                if np.isfinite(score.error[:, k]).any()
            ]
            print(f"  {joint}: " + ", ".join(cells))
    return EXIT_OK


def _run_alignment(args: argparse.Namespace, gold):
    """The run command's alignment settings from its flags.

    Without flags: xcorr on the exercising side's hip flexion within +-1.5 s for a gold
    standard of angles only (recorded, not synchronised), none for full rotations
    (synthetic, same clock). Checked as a study's [alignment] table is.
    """
    import math
    from dataclasses import replace

    from jointbench.estimators.registry import ConfigError
    from jointbench.evaluation.scoring import alignment

    if gold.rotations:
        settings = alignment.AlignmentSettings()
    else:
        settings = alignment.AlignmentSettings(lag="xcorr", angle="hip.flexion", max_lag_s=1.5)
    changes: dict = {}
    if args.lag is not None:
        if args.lag in ("none", "xcorr"):
            changes["lag"] = args.lag
        else:
            try:
                lag_s = float(args.lag)
            except ValueError:
                lag_s = math.nan
            if not math.isfinite(lag_s):
                raise ConfigError(f"--lag {args.lag!r}: expected none, xcorr or seconds")
            changes.update(lag="fixed", lag_s=lag_s)
    elif any(v is not None for v in (args.max_lag, args.lag_angle, args.lag_reference)):
        changes["lag"] = "xcorr"  # asking for a window or an angle means: search
    if args.max_lag is not None:
        if not args.max_lag > 0:
            raise ConfigError(f"--max-lag must be a positive number of seconds, got {args.max_lag}")
        changes["max_lag_s"] = float(args.max_lag)
    if args.lag_angle is not None:
        changes["angle"] = args.lag_angle
    if args.lag_reference is not None:
        changes["reference"] = args.lag_reference
    if args.min_correlation is not None:
        if not -1 <= args.min_correlation <= 1:
            raise ConfigError(f"--min-correlation must be in [-1, 1], got {args.min_correlation}")
        changes["min_correlation"] = float(args.min_correlation)
    settings = replace(settings, **changes)
    sided = alignment.resolve_angle(settings.angle, "right")
    try:
        joint, comp = alignment.parse_angle(sided)
        if joint.endswith("elbow") and comp != 0:
            raise ValueError(f"an elbow has flexion only, got {settings.angle!r}")
    except ValueError as e:
        raise ConfigError(f"--lag-angle: {e}") from None
    if settings.reference == "positions" and sided not in alignment.POSITION_ANGLES:
        raise ConfigError(
            f"--lag-angle {settings.angle!r} cannot be computed from positions; allowed: "
            f"{', '.join(alignment.POSITION_ANGLES)} (or without the side prefix)"
        )
    return settings


# --- report, train, bench ----------------------------------------------------------------


def _report(args: argparse.Namespace) -> int:
    from jointbench.evaluation.pipeline import report_folder
    from jointbench.evaluation.studies import outdir

    with outdir.locked(args.dir, create=False):  # no study writes the folder meanwhile
        path = report_folder(Path(args.dir))
    print(f"wrote {path}")
    return EXIT_OK


def _train(args: argparse.Namespace) -> int:
    from jointbench.evaluation.studies import outdir, sources
    from jointbench.evaluation.studies.config import load_training
    from jointbench.evaluation.training.noise_model import format_comparison, train_noise_model

    out = outdir.check_output_file(args.out)  # before the seconds of training
    config = load_training(args.config, args.overrides)

    def trials(data, require_gold: bool):
        if data is None:
            return []
        return [sources.load_trial(data, k, require_gold) for k in sources.trial_keys(data)]

    static = trials(config.static, require_gold=False)
    cyclic = trials(config.cyclic, require_gold=True)
    model = train_noise_model(
        static,
        cyclic,
        prior=config.prior.model,
        n_static=config.n_static,
        symmetric=config.symmetric,
        min_steps=config.min_steps,
    )
    model.save(out)
    print(format_comparison(model))
    print(f"\n{model.source}\nwritten to {out}")
    return EXIT_OK


def _bench(args: argparse.Namespace) -> int:
    try:
        benchmarks = importlib.import_module("jointbench.evaluation.benchmark")
    except ModuleNotFoundError as e:
        if e.name != "jointbench.evaluation.benchmark":
            raise
        _error("benchmarks are not available in this installation")
        return EXIT_BAD_INPUT
    return int(benchmarks.main(list(args.args)) or 0)


def bounded_exit(code: int, grace_s: float = EXIT_GRACE_S) -> None:
    """End the process with ``code`` after ``grace_s`` seconds if it has not ended by then.

    The interpreter's exit joins the process pool's manager thread and the queues'
    feeder threads without a bound (``concurrent.futures``' and ``multiprocessing``'s
    exit hooks). The executor's abort kills the workers and unblocks the one pipe known
    to wedge, but a stopped study once still hung after its message (1 run in about 12,
    under load): a daemon thread makes the exit bounded whatever else is left waiting.
    Every result was written by then; the exit hooks get ``grace_s`` to run as usual.
    """

    def cut_short() -> None:
        time.sleep(grace_s)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)

    threading.Thread(target=cut_short, name="jointbench-exit-deadline", daemon=True).start()


#: Commands whose successful exit skips the interpreter's teardown (:func:`quick_exit`):
#: every output is written and closed when they return, and they leave no process or
#: service behind that an exit hook would have to stop (a study's Dask cluster would).
QUICK_EXIT_COMMANDS = frozenset({"report"})


def quick_exit(code: int) -> None:
    """End the process now with ``code``, after flushing the standard streams and logging.

    Tearing down the interpreter after ``jointbench report`` costs 0.5-0.9 s (freeing the
    per-frame table's millions of objects and the plotting modules), a twentieth of the
    command (issue 16); nothing it does matters once the report is written.
    """
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    logging.shutdown()
    os._exit(code)


def _command(argv: Sequence[str]) -> str | None:
    """The command word of a ``jointbench`` command line (options before it skipped)."""
    return next((a for a in argv if not a.startswith("-")), None)


def console_main() -> int:
    """The ``jointbench`` console script: :func:`main`, with an interrupted exit bounded
    and a successful :data:`QUICK_EXIT_COMMANDS` exit quick.

    Only here, not in :func:`main`, which tests and other programs call in-process.
    """
    argv = sys.argv[1:]
    code = main(argv)
    if code == EXIT_INTERRUPTED:
        bounded_exit(code)
    elif code == EXIT_OK and _command(argv) in QUICK_EXIT_COMMANDS:
        quick_exit(code)
    return code


if __name__ == "__main__":
    sys.exit(console_main())
