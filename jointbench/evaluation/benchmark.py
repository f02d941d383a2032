"""Benchmarks: frames per second of every estimator, of the PF's kernels and of a study.

``jointbench bench`` (and ``python benchmarks/bench.py``) runs, on one core, a fixed
seeded synthetic recording (:func:`jointbench.evaluation.data.synthetic.make_trial`, at least
2,000 frames by default) through :func:`jointbench.estimators.base.run` for every
registered estimator, and for the particle filter at 128, 512, 2048 and 8192 particles.
It prints one JSON object per case on its own line::

    {"estimator": "pf", "params": {"particles": 512}, "frames": 2000,
     "seconds": 1.12, "frames_per_s": 1786.0}

``params`` holds the hyperparameters that differ from the estimator's defaults.
Warm-up (numba compilation, caches) is not counted: each case first runs
``--warmup`` frames of the same recording with the same settings.

Also, on request:

``--config FILE [FILE ...]``
    Shipped (or your own) estimator config files, timed as configured
    (``"estimator"`` is the file's label). ``--noise-model FILE`` gives them a trained
    noise model instead of the recording's own.
``--reference``
    The independent fused reference kernel (:mod:`jointbench.evaluation.reference_kernel`:
    random walk, forward kinematics, full-covariance Gaussian likelihood, systematic
    resampling, nothing else) at each ``--particles`` count, on the same recording and
    noise model, in the same run: ``"estimator": "reference"``. Every ``pf`` case then
    also prints its frames/s over the reference's at its particle count, paired in time:
    ``--repeat`` rounds each time the reference and then ``pf`` back to back on the same
    recording, so that a change of machine load between them moves both.
    ``"vs_reference"`` is the median of the rounds' ratios, ``"vs_reference_rounds"`` all
    of them, and ``"vs_reference_best"`` the ratio of the two best-of-``--repeat`` figures.

``--kernels``
    A particle-filter-like step loop (random walk, range-of-motion check, likelihood,
    normalisation, manifold mean, systematic resampling) with the compiled kernels of
    :mod:`jointbench.models.kernels` and with their numpy/scipy references, per particle
    count (``"estimator": "kernel-loop"``, ``"params": {"kernels": "fast", ...}``).
``--study [CONFIG]``
    A study config (default ``paper-synthetic``) end to end through the harness
    (plan, units on the config's executor, tables, figures, report) into a temporary
    folder; ``frames`` counts estimator frames over all units. This case uses the
    config's workers (all cores), not one core.

One core: the process pins itself to one CPU (``--cpu``) and runs with the BLAS
thread pools at 1 thread (it restarts itself with ``OPENBLAS_NUM_THREADS=1`` etc. when
they are not set, since they must be set before numpy starts).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from jointbench.types.errors import BenchmarkError

#: Environment variables that size the BLAS/OpenMP thread pools.
THREAD_VARIABLES = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
)
PF_PARTICLES = (128, 512, 2048, 8192)
DEFAULT_FRAMES = 2000
DEFAULT_KERNEL_FRAMES = 300
REQUIRED_KEYS = ("estimator", "params", "frames", "seconds", "frames_per_s")

HELP = """\
Measure estimator speed (frames/s) on one core, one JSON line per case.

examples:
  jointbench bench                               every estimator; pf at 128..8192 particles
  jointbench bench --estimator pf --particles 512 2048
  jointbench bench --estimator pf --set compiled=true
  jointbench bench --estimator none --kernels    compiled kernels vs numpy, PF-like loop
  jointbench bench --estimator none --study      paper-synthetic end to end
  jointbench bench --estimator none --config configs/estimators/pf-real.toml \
      --noise-model configs/noise/uiprmd-s01.toml  a shipped configuration
  jointbench bench --estimator none --config configs/estimators/pf-real.toml \
      --set particles=2048                         ... with a hyperparameter changed
  jointbench bench --estimator pf --particles 512 --reference   pf vs the fused reference
"""


# --- command line ---------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jointbench bench",
        description=HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--estimator",
        nargs="+",
        metavar="NAME",
        default=None,
        help="registered estimators to time (default: all; 'none' for only --kernels/--study)",
    )
    p.add_argument(
        "--particles",
        nargs="+",
        type=int,
        metavar="N",
        default=list(PF_PARTICLES),
        help=f"particle counts for pf and --kernels (default: {' '.join(map(str, PF_PARTICLES))})",
    )
    p.add_argument(
        "--frames",
        type=int,
        default=DEFAULT_FRAMES,
        help=f"frames of the synthetic recording (default {DEFAULT_FRAMES})",
    )
    p.add_argument(
        "--warmup", type=int, default=30, help="untimed frames before each case (default 30)"
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=1,
        help=(
            "timed runs per case; the fastest is reported, and with --reference as "
            "many paired rounds against it (default 1)"
        ),
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a hyperparameter for every timed estimator (registered or --config) that has "
        "it (TOML value)",
    )
    p.add_argument("--exercise", default="side-hip", help="synthetic exercise (default side-hip)")
    p.add_argument("--seed", type=int, default=2014, help="recording and filter seed")
    p.add_argument(
        "--noise",
        choices=("synthetic", "paper"),
        default="synthetic",
        help="the estimators' noise model: the recording's own full Σy (default) or Table 1's "
        "diagonal one",
    )
    p.add_argument(
        "--config",
        nargs="+",
        default=[],
        metavar="FILE",
        help="estimator config files to time as configured (e.g. configs/estimators/pf-real.toml)",
    )
    p.add_argument(
        "--noise-model",
        default=None,
        metavar="FILE",
        help="a noise-model file for the --config cases (default: the recording's own)",
    )
    p.add_argument(
        "--reference",
        action="store_true",
        help="also time the independent fused reference PF kernel at each --particles count",
    )
    p.add_argument("--kernels", action="store_true", help="also time the PF-like kernel loop")
    p.add_argument(
        "--kernel-frames",
        type=int,
        default=DEFAULT_KERNEL_FRAMES,
        help=f"frames of the kernel loop (default {DEFAULT_KERNEL_FRAMES})",
    )
    p.add_argument(
        "--study",
        nargs="?",
        const="paper-synthetic",
        default=None,
        metavar="CONFIG",
        help="also time a study end to end (default config: paper-synthetic)",
    )
    p.add_argument(
        "--study-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override of the study config (as 'jointbench study --set')",
    )
    p.add_argument("--cpu", type=int, default=None, help="CPU to pin to (default: the first)")
    return p


def _check_options(args: argparse.Namespace) -> None:
    if args.frames < 2:
        raise BenchmarkError(f"--frames must be at least 2, got {args.frames}")
    if args.warmup < 0:
        raise BenchmarkError(f"--warmup must be >= 0, got {args.warmup}")
    if args.repeat < 1:
        raise BenchmarkError(f"--repeat must be at least 1, got {args.repeat}")
    if args.kernel_frames < 1:
        raise BenchmarkError(f"--kernel-frames must be at least 1, got {args.kernel_frames}")
    bad = [n for n in args.particles if n < 1]
    if bad:
        raise BenchmarkError(f"--particles must be positive integers, got {bad}")


def _parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    params: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise BenchmarkError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            params[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            params[key] = text
    return params


# --- one core -------------------------------------------------------------------------


def _single_threaded_env() -> bool:
    return all(os.environ.get(v) == "1" for v in THREAD_VARIABLES[:3])


def _relaunch(argv: Sequence[str]) -> int:
    """Run this benchmark again in a child whose BLAS pools start with one thread."""
    env = dict(os.environ)
    env.update({v: "1" for v in THREAD_VARIABLES})
    cmd = [sys.executable, "-m", "jointbench.evaluation.benchmark", *argv]
    return subprocess.call(cmd, env=env)


def _pin(cpu: int | None) -> tuple[set[int] | None, int | None]:
    """Pin this process to one CPU; returns (previous affinity, the CPU) or (None, None)."""
    if not hasattr(os, "sched_getaffinity"):
        return None, None
    allowed = os.sched_getaffinity(0)
    if cpu is None:
        cpu = min(allowed)
    if cpu not in allowed:
        raise BenchmarkError(f"--cpu {cpu} is not available; allowed: {sorted(allowed)}")
    os.sched_setaffinity(0, {cpu})
    return allowed, cpu


# --- the recording --------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Recording:
    """A calibrated synthetic recording and the noise model the estimators get."""

    observations: Any  # base.Observations
    calibration: Any  # calibration.Calibration
    noise_model: Any  # noise.NoiseModel
    description: str

    def head(self, frames: int):
        """The first ``frames`` frames, as Observations."""
        from jointbench.estimators.base import Observations

        o = self.observations
        rots = None if o.segment_rotations is None else o.segment_rotations[:frames]
        return Observations(o.time[:frames], o.points[:frames], o.tracked[:frames], rots)


def make_recording(
    frames: int, seed: int, exercise: str = "side-hip", noise: str = "synthetic"
) -> Recording:
    """The benchmark's recording: ``frames`` frames of a seeded synthetic trial at 30 Hz.

    Parameters
    ----------
    frames : int
    seed : int
    exercise : str
        One of ``synthetic.EXERCISES``.
    noise : {"synthetic", "paper"}
        The estimators' noise model: the generator's own (full Σy, correlated) or the
        paper's Table 1 (diagonal Σy).
    """
    from jointbench.estimators.noise import NoiseModel
    from jointbench.evaluation.data import synthetic
    from jointbench.models.calibration import DEFAULT_N_STATIC, calibrate_stream, to_observations

    rate = 30.0
    duration = frames / rate
    try:
        # The T-posture hold of 1 s (calibration's static frames) fits short recordings too.
        trial = synthetic.make_trial(
            exercise, seed, duration=duration, rate=rate, hold=min(1.0, 0.25 * duration)
        )
    except synthetic.SyntheticError as e:
        raise BenchmarkError(f"--exercise: {e}") from None
    # A recording shorter than the default static window calibrates on all of its frames
    # (the synthetic T-posture hold above covers them).
    calibration = calibrate_stream(trial.sensor, n_static=min(DEFAULT_N_STATIC, frames))
    observations = to_observations(trial.sensor, calibration)
    model = synthetic.default_noise_model() if noise == "synthetic" else NoiseModel.paper()
    return Recording(observations, calibration, model, f"synthetic {exercise}, seed {seed}")


# --- cases ----------------------------------------------------------------------------


def _result(estimator: str, params: dict, frames: int, seconds: float) -> dict[str, Any]:
    return {
        "estimator": estimator,
        "params": params,
        "frames": int(frames),
        "seconds": float(seconds),
        "frames_per_s": round(frames / seconds, 2) if seconds > 0 else float("inf"),
    }


def _emit(result: dict[str, Any]) -> None:
    print(json.dumps(result), flush=True)


def _cases(names: Sequence[str], particles: Sequence[int], overrides: dict[str, Any]):
    """(name, params) of every estimator case: pf once per particle count."""
    from jointbench.estimators import registry

    for name in names:
        fields = registry.allowed_params(registry.get(name))
        params = {k: v for k, v in overrides.items() if k in fields}
        if name == "pf" and "particles" not in overrides:
            for n in particles:
                yield name, {**params, "particles": int(n)}
        else:
            yield name, params


def time_estimator(
    name: str,
    params: dict[str, Any],
    recording: Recording,
    warmup: int,
    repeat: int,
    seed: int,
    label: str | None = None,
    where: str = "--set",
) -> dict[str, Any]:
    """Time one estimator over the recording through ``base.run``; warm-up excluded.

    ``label`` names the case in the output (default: the registry name).
    """
    import numpy as np

    from jointbench.estimators import base, registry

    def fresh():
        return registry.build(name, params, where=where), np.random.default_rng(seed)

    if warmup > 0:
        estimator, rng = fresh()
        base.run(estimator, recording.head(min(warmup, len(recording.observations))),
                 recording.calibration, recording.noise_model, rng)  # fmt: skip
    best = float("inf")
    for _ in range(repeat):
        estimator, rng = fresh()
        started = time.perf_counter()
        base.run(estimator, recording.observations, recording.calibration,
                 recording.noise_model, rng)  # fmt: skip
        best = min(best, time.perf_counter() - started)
    return _result(label or name, params, len(recording.observations), best)


def time_reference(recording: Recording, particles: int, repeat: int, seed: int) -> dict:
    """Time the fused reference kernel on the recording's first frame's fit and noise model.

    The reference needs every point observed: frames with a missing point are dropped
    (the synthetic recording loses a few), and ``frames`` counts those it ran.
    """
    import numpy as np

    from jointbench.evaluation import reference_kernel

    o = recording.observations
    complete = np.all(o.tracked, axis=1)
    y = o.points[complete].reshape(int(complete.sum()), -1)
    fps = reference_kernel.time_reference(
        recording.calibration.skeleton,
        recording.calibration.theta0,
        y,
        recording.noise_model.step_sd,
        recording.noise_model.obs_cov,
        particles,
        repeats=repeat,
        seed=seed,
    )
    return _result("reference", {"particles": int(particles)}, len(y), len(y) / fps)


def paired_ratios(
    name: str,
    params: dict[str, Any],
    recording: Recording,
    particles: int,
    rounds: int,
    seed: int,
    where: str = "--set",
) -> list[float]:
    """Per round, an estimator's frames/s over the reference kernel's, timed back to back.

    On a shared machine the load drifts over a run; timing the two in separate blocks
    lets the drift land on one of them only (last session's ratio swung 0.91-1.45 while
    ``pf``'s own frames/s moved by 3%). Each round times one reference run and then one
    estimator run (both already compiled by the caller's warm-up) on the same recording.
    """
    ratios = []
    for _ in range(rounds):
        ref = time_reference(recording, particles, 1, seed)["frames_per_s"]
        est = time_estimator(name, params, recording, 0, 1, seed, where=where)["frames_per_s"]
        ratios.append(est / ref)
    return ratios


def _config_cases(paths: Sequence[str]) -> list[tuple[str, str, dict[str, Any]]]:
    """(label, registry name, params) of each estimator config file."""
    from jointbench.estimators import registry

    out = []
    for path in paths:
        name, label, params = registry.load_config(path)
        # A file without a label of its own would print as its registry name ("pf" for
        # pf-partitioned.toml): name it by its file instead.
        out.append((label if label != name else Path(path).stem, name, params))
    return out


def _with_overrides(
    label: str, name: str, params: dict[str, Any], overrides: dict[str, Any]
) -> dict[str, Any]:
    """A config case's params with the --set values its estimator has (the others are
    for other cases), checked now, before anything is timed, naming the case."""
    from jointbench.estimators import registry

    fields = registry.allowed_params(registry.get(name))
    merged = {**params, **{k: v for k, v in overrides.items() if k in fields}}
    if merged != params:
        registry.build(name, merged, where=f"{label} with --set")
    return merged


# --- the PF-like kernel loop ----------------------------------------------------------


def _numpy_log_likelihood(skeleton, obs_cov) -> Callable:
    """The reference likelihood: numpy FK, whitening by the observed block's Cholesky."""
    import numpy as np
    import scipy.linalg

    from jointbench.models.kinematics import forward_kinematics

    cache: dict[bytes, tuple[np.ndarray, float]] = {}

    def log_likelihood(particles, y, mask):
        key = mask.tobytes()
        if key not in cache:
            chol = np.linalg.cholesky(obs_cov[np.ix_(mask, mask)])
            white = scipy.linalg.solve_triangular(chol, np.eye(len(chol)), lower=True)
            const = -np.sum(np.log(np.diag(chol))) - 0.5 * len(chol) * np.log(2 * np.pi)
            cache[key] = (white, float(const))
        white, const = cache[key]
        z = (y[mask] - forward_kinematics(skeleton, particles)[:, mask]) @ white.T
        return const - 0.5 * np.einsum("ij,ij->i", z, z)

    return log_likelihood


def kernel_loop(
    recording: Recording, particles: int, frames: int, kernels: str, seed: int
) -> Iterator[None]:
    """A PF-like filter over the recording, one frame per ``next()``.

    Per frame: random walk (the noise model's step SDs), range-of-motion check (the
    out-of-range particles are counted, as a trimming step must), likelihood of the
    tracked points under the full Σy, log-weights normalised, the weighted mean on the
    manifold, systematic resampling. ``kernels`` is ``"fast"``
    (:mod:`jointbench.models.kernels`) or ``"numpy"`` (the references).
    """
    import numpy as np

    from jointbench.estimators import resampling
    from jointbench.models import limits, rotations
    from jointbench.models.kernels import likelihood as fast_likelihood
    from jointbench.models.kernels import manifold

    rng = np.random.default_rng(seed)
    skeleton = recording.calibration.skeleton
    noise = recording.noise_model
    rom = limits.RangeOfMotion.healthy_adult()
    if kernels == "fast":
        likelihood = fast_likelihood.Likelihood(skeleton, noise.obs_cov)

        def walk(thetas):
            return manifold.random_walk(thetas, noise.step_sd, rng)

        def within(thetas):
            return manifold.within_box(thetas, rom.lower, rom.upper)

        mean_of = manifold.weighted_mean
    elif kernels == "numpy":
        likelihood = _numpy_log_likelihood(skeleton, noise.obs_cov)

        def walk(thetas):
            return rotations.integrate(thetas, rng.standard_normal(thetas.shape) * noise.step_sd)

        def within(thetas):
            return rom.within(thetas, "attitude")

        mean_of = rotations.weighted_mean
    else:
        raise BenchmarkError(f"kernels must be 'fast' or 'numpy', got {kernels!r}")
    thetas = np.tile(recording.calibration.theta0, (particles, 1))
    obs = recording.observations
    for t in range(frames):
        k = t % len(obs)
        y = obs.points[k].reshape(-1)
        mask = np.repeat(obs.tracked[k], 3)
        thetas = walk(thetas)
        _outside = int(np.count_nonzero(~within(thetas)))
        log_w = likelihood(thetas, y, mask) if mask.any() else np.zeros(particles)
        log_w = log_w - np.max(log_w)
        weights = np.exp(log_w)
        weights /= weights.sum()
        _estimate = mean_of(thetas, weights)
        thetas = thetas[resampling.systematic(weights, rng)]
        yield None


def time_kernel_loop(
    recording: Recording, particles: int, frames: int, kernels: str, warmup: int, seed: int
) -> dict[str, Any]:
    """Frames per second of :func:`kernel_loop`; warm-up frames excluded."""
    loop = kernel_loop(recording, particles, frames + warmup, kernels, seed)
    for _ in range(warmup):
        next(loop)
    started = time.perf_counter()
    for _ in loop:
        pass
    seconds = time.perf_counter() - started
    return _result("kernel-loop", {"kernels": kernels, "particles": particles}, frames, seconds)


# --- study throughput -----------------------------------------------------------------


def time_study(config: str, overrides: Sequence[str], affinity: set[int] | None) -> dict:
    """A study end to end (plan, units, tables, figures, report) into a temporary folder."""
    from jointbench.evaluation.pipeline import run_study
    from jointbench.evaluation.studies.config import load_study

    if affinity is not None:  # the study's workers use every core, as `jointbench study`
        os.sched_setaffinity(0, affinity)
    frames = 0

    def count(progress) -> None:
        nonlocal frames
        if progress.result is not None and progress.result.ok:
            frames += int(progress.result.meta.get("n_frames", 0))

    with tempfile.TemporaryDirectory(prefix="jointbench-bench-") as out:
        cfg = load_study(config, overrides, out=out)
        started = time.perf_counter()
        outcome = run_study(cfg, progress=count)
        seconds = time.perf_counter() - started
    params = {
        "config": cfg.name,
        "units": outcome.total,
        "failed": outcome.failed,
        "executor": cfg.executor.name,
        "workers": cfg.executor.workers,
    }
    return _result("study", params, frames, seconds)


# --- entry point ----------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    """Run the cases ``args`` selects, printing one JSON line per case."""
    from jointbench.estimators import registry

    _check_options(args)
    overrides = _parse_overrides(args.overrides)
    if args.estimator is None:
        names = registry.names()
    elif args.estimator == ["none"]:
        names = []
    else:
        names = list(dict.fromkeys(args.estimator))
        for name in names:
            registry.get(name)  # ConfigError naming the registered ones
    configs = _config_cases(args.config)
    timed = [*names, *(label for label, _, _ in configs)]
    allowed = [registry.allowed_params(registry.get(n)) for n in names]
    allowed += [registry.allowed_params(registry.get(name)) for _, name, _ in configs]
    for key in overrides:
        if not any(key in fields for fields in allowed):
            raise BenchmarkError(
                f"--set {key}: no timed estimator ({', '.join(timed) or 'none'}) has it"
            )
    configs = [(label, name, _with_overrides(label, name, params, overrides))
               for label, name, params in configs]  # fmt: skip
    affinity, cpu = _pin(args.cpu)
    recording = None
    if names or args.kernels or configs or args.reference:
        recording = make_recording(args.frames, args.seed, args.exercise, args.noise)
        print(
            f"# jointbench bench: cpu {cpu}, BLAS threads "
            f"{os.environ.get('OPENBLAS_NUM_THREADS', '?')}, {recording.description}, "
            f"{args.frames} frames, noise model {args.noise!r}",
            file=sys.stderr,
            flush=True,
        )
    reference: dict[int, float] = {}
    if args.reference:
        for n in args.particles:
            result = time_reference(recording, n, args.repeat, args.seed)
            reference[int(n)] = result["frames_per_s"]
            _emit(result)

    def emit_vs_reference(
        result: dict[str, Any], name: str, params: dict[str, Any], rec: Recording, where: str
    ) -> None:
        n = result["params"].get("particles")
        if name == "pf" and reference:
            n = 512 if n is None else int(n)  # the registered default
            if n in reference:
                ratios = paired_ratios(name, params, rec, n, args.repeat, args.seed, where)
                result["vs_reference"] = round(float(statistics.median(ratios)), 3)
                result["vs_reference_rounds"] = [round(r, 3) for r in ratios]
                result["vs_reference_best"] = round(result["frames_per_s"] / reference[n], 3)
        _emit(result)

    for name, params in _cases(names, args.particles, overrides):
        result = time_estimator(name, params, recording, args.warmup, args.repeat, args.seed)
        emit_vs_reference(result, name, params, recording, "--set")
    if configs:
        from dataclasses import replace

        from jointbench.estimators.noise import NoiseModel

        config_recording = recording
        if args.noise_model is not None:
            config_recording = replace(recording, noise_model=NoiseModel.load(args.noise_model))
        for label, name, params in configs:
            result = time_estimator(name, params, config_recording, args.warmup, args.repeat,
                                    args.seed, label=label, where=label)  # fmt: skip
            emit_vs_reference(result, name, params, config_recording, label)
    if args.kernels:
        for n in args.particles:
            for kernels in ("fast", "numpy"):
                _emit(time_kernel_loop(recording, n, args.kernel_frames, kernels,
                                       min(args.warmup, 10), args.seed))  # fmt: skip
    if args.study is not None:
        _emit(time_study(args.study, args.study_set, affinity))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``jointbench bench`` and ``benchmarks/bench.py``; returns the exit code.

    Bad options give one message on stderr and exit code 2.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if not _single_threaded_env():
        try:
            import threadpoolctl  # noqa: F401 - optional
        except ImportError:
            return _relaunch(argv)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            return _main_checked(args)
    return _main_checked(args)


def _main_checked(args: argparse.Namespace) -> int:
    from jointbench.estimators.registry import ConfigError

    try:
        return run(args)
    except (BenchmarkError, ConfigError) as e:
        print(f"jointbench bench: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
