"""Reference outputs of every shipped estimator config and of the PF's variants.

Issue 11 reorganises the estimators' internals without changing their numbers. This
script runs each ``jointbench/configs/estimators/*.toml`` (``pf-real.toml`` with the
trained noise model ``configs/noise/uiprmd-s01.toml``, the others with the synthetic
generator's full ``Σy``) and a set of particle-filter variants (every code path of the
filter: annealing, Student t, fit proposals, smoothing, constant velocity, the numpy
backend) on two seeded synthetic trials through :func:`jointbench.estimators.base.run`,
and saves or checks the trajectories.

Usage::

    python benchmarks/estimator_reference.py --save /tmp/pf-ref
    python benchmarks/estimator_reference.py --check /tmp/pf-ref
    python benchmarks/estimator_reference.py --update-head pf-real pf-partitioned

``--update-head CASE ...`` recomputes those cases' arrays in
``tests/data/estimator_reference_head.npz`` and keeps every other array as stored: for
a deliberate change of some cases' numbers (issue 16 changed the partitioned random
walk's streams: ``pf-partitioned``, ``pf-real`` and ``pf-anneal-partitioned``).

``tests/test_pf_variants.py`` checks the first frames of the first trial against
``tests/data/estimator_reference_head.npz``, cut from the full reference recorded before
issue 11's changes (:func:`head_of_reference`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import Observations, run
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.models.calibration import calibrate_stream, to_observations

REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "jointbench" / "configs"

#: (exercise, seed) of the two synthetic trials, 2.5 s at 30 Hz each.
TRIALS = (("sit-front-knee", 1), ("side-hip", 2))
DURATION_S = 2.5

#: PF variants beyond the shipped configs: one per code path, few particles.
PF_VARIANTS: dict[str, dict] = {
    "pf-numpy": {"particles": 64, "compiled": False},
    "pf-numpy-covariance": {"particles": 64, "compiled": False, "resampling": "stratified"},
    "pf-anneal": {"particles": 64, "anneal_layers": 3},
    "pf-anneal-partitioned": {"particles": 64, "anneal_layers": 2, "sampling": "partitioned"},
    "pf-student-t": {"particles": 64, "likelihood": "student-t", "dof": 4.0},
    "pf-fit-dls": {"particles": 64, "fit_fraction": 0.2, "fit_iterations": 3},
    "pf-smoothing": {"particles": 64, "smoothing_lag": 4, "trigger": "ess"},
    "pf-smoothing-numpy": {"particles": 64, "smoothing_lag": 3, "compiled": False},
    "pf-cv": {"particles": 64, "motion": "constant-velocity", "damping": 0.8},
    "pf-clamp-residual": {"particles": 64, "rom_trimming": "clamp", "resampling": "residual"},
    "pf-none": {"particles": 64, "rom_trimming": "none"},
    "pf-everything-numpy": {
        "particles": 48,
        "sampling": "partitioned",
        "anneal_layers": 2,
        "likelihood": "student-t",
        "fit_fraction": 0.1,
        "fit_source": "geometric",
        "smoothing_lag": 3,
        "motion": "constant-velocity",
        "rom_space": "anatomical",
        "trigger": "ess",
        "compiled": False,
        "obs_scale": 2.0,
    },
}

#: Smaller particle counts for the shipped PF configs (512 is too slow for a test).
PF_PARTICLES = 128


def cases() -> list[tuple[str, str, dict, str]]:
    """(case name, estimator name, params, noise) of every case."""
    out = []
    for path in sorted((CONFIGS / "estimators").glob("*.toml")):
        name, _label, params = registry.load_config(path)
        if name == "pf":
            params = {**params, "particles": PF_PARTICLES}
        noise = "uiprmd-s01" if path.stem == "pf-real" else "synthetic"
        out.append((path.stem, name, params, noise))
    for case, params in PF_VARIANTS.items():
        out.append((case, "pf", params, "synthetic"))
    return out


def head(observations: Observations, frames: int | None) -> Observations:
    """The first ``frames`` frames of ``observations`` (all of them when None)."""
    if frames is None:
        return observations
    rots = observations.segment_rotations
    return Observations(
        observations.time[:frames],
        observations.points[:frames],
        observations.tracked[:frames],
        None if rots is None else rots[:frames],
    )


def compute(
    frames: int | None = None, trials: tuple[tuple[str, int], ...] = TRIALS
) -> dict[str, np.ndarray]:
    """Every case's states, covariances (when reported), valid flags and diagnostics.

    Parameters
    ----------
    frames : int, optional
        Run only the first ``frames`` frames of each trial (the estimators are causal, so
        those equal the full run's first frames, but for the last ``smoothing_lag``
        frames of a smoothed run).
    trials : tuple of (exercise, seed)
    """
    noises = {
        "synthetic": synthetic.default_noise_model(),
        "uiprmd-s01": NoiseModel.load(CONFIGS / "noise" / "uiprmd-s01.toml"),
    }
    recordings = []
    for exercise, seed in trials:
        trial = synthetic.make_trial(exercise, seed, duration=DURATION_S, hold=0.5)
        calibration = calibrate_stream(trial.sensor)
        observations = head(to_observations(trial.sensor, calibration), frames)
        recordings.append((f"{exercise}-{seed}", observations, calibration))
    out: dict[str, np.ndarray] = {}
    for case, name, params, noise in cases():
        for label, observations, calibration in recordings:
            estimator = registry.build(name, params)
            traj = run(
                estimator, observations, calibration, noises[noise], np.random.default_rng(7)
            )
            key = f"{case}/{label}"
            out[f"{key}/states"] = traj.states
            out[f"{key}/valid"] = traj.valid
            if traj.covariances is not None:
                out[f"{key}/covariances"] = traj.covariances
            for diag, values in traj.diagnostics.items():
                out[f"{key}/diag/{diag}"] = np.asarray(values)
    return out


#: Frames of the first trial kept in ``tests/data/estimator_reference_head.npz``.
HEAD_FRAMES = 20


def head_of_reference(reference: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The first trial's first :data:`HEAD_FRAMES` frames of a full reference, but for
    the frames a smoother would still revise after them (``smoothing_lag`` before the
    end), which are left out."""
    label = f"{TRIALS[0][0]}-{TRIALS[0][1]}"
    lags = {case: params.get("smoothing_lag", 0) for case, _n, params, _ in cases()}
    out = {}
    for key, value in reference.items():
        case, trial, _rest = key.split("/", 2)
        # The covariances are left out to keep the file small (they follow the states).
        if trial == label and not key.endswith("/covariances"):
            out[key] = value[: HEAD_FRAMES - lags.get(case, 0)]
    return out


def compare(
    got: dict[str, np.ndarray], want: dict[str, np.ndarray], rtol: float = 1e-12
) -> tuple[list[str], list[str]]:
    """(problems, rounding): keys that differ beyond ``rtol`` (or are missing, extra or
    reshaped), and keys that differ only within it (floating-point order changed)."""
    problems = [f"missing {k}" for k in sorted(set(want) - set(got))]
    problems += [f"extra {k}" for k in sorted(set(got) - set(want))]
    rounding = []
    for key in sorted(set(got) & set(want)):
        a, b = np.asarray(got[key]), np.asarray(want[key])
        if a.shape != b.shape:
            problems.append(f"{key}: shape {a.shape} != {b.shape}")
            continue
        if np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
            continue
        a, b = a.astype(float), b.astype(float)
        gap = float(np.nanmax(np.abs(a - b)))
        scale = float(np.nanmax(np.abs(b))) or 1.0
        line = f"{key}: largest gap {gap:.3g} (relative {gap / scale:.3g})"
        same_nan = np.array_equal(np.isnan(a), np.isnan(b))
        if same_nan and np.allclose(a, b, rtol=rtol, atol=rtol * scale, equal_nan=True):
            rounding.append(line)
        else:
            problems.append(line)
    return problems, rounding


#: The stored head of the reference (``tests/test_pf_variants.py``).
HEAD = REPO / "tests" / "data" / "estimator_reference_head.npz"


def update_head(changed: list[str]) -> int:
    """Recompute the ``changed`` cases' arrays in :data:`HEAD`, keep the others; 0 or 2."""
    known = {case for case, _n, _p, _noise in cases()}
    unknown = sorted(set(changed) - known)
    if unknown:
        print(f"--update-head: unknown case(s) {unknown}; known: {sorted(known)}")
        return 2
    with np.load(HEAD) as f:
        stored = dict(f)
    fresh = head_of_reference(compute(frames=HEAD_FRAMES, trials=TRIALS[:1]))
    replaced = 0
    for key, value in fresh.items():
        if key.split("/", 1)[0] in changed:
            stored[key] = value
            replaced += 1
    np.savez_compressed(HEAD, **stored)
    print(f"replaced {replaced} arrays of {sorted(changed)} in {HEAD}; kept the others")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, help="directory to write reference.npz into")
    group.add_argument("--check", type=Path, help="directory holding reference.npz")
    group.add_argument(
        "--update-head", nargs="+", metavar="CASE", help=f"recompute these cases in {HEAD}"
    )
    args = parser.parse_args(argv)
    if args.update_head:
        return update_head(args.update_head)
    got = compute()
    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(args.save / "reference.npz", **got)
        for key, value in got.items():
            if key.endswith("/states"):
                target = args.save / (key.replace("/", "__") + ".npy")
                np.save(target, value)
        print(f"saved {len(got)} arrays to {args.save}")
        return 0
    with np.load(args.check / "reference.npz") as ref:
        want = dict(ref)
    problems, rounding = compare(got, want)
    for line in rounding:
        print("within 1e-12:", line)
    for line in problems:
        print("DIFFERS:", line)
    identical = len(got) - len(problems) - len(rounding)
    print(
        f"{len(got)} arrays: {identical} bit-identical, {len(rounding)} within 1e-12 "
        f"(relative to the array's largest value), {len(problems)} beyond"
    )
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
