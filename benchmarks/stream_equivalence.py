"""Monte-Carlo spread of a particle filter config's errors on synthetic trials.

A change of the random streams (issue 16: the partitioned stages draw only their own
DOFs' normals) changes every trajectory, so it is judged statistically: run this on the
tree before and after, and compare each config's mean error with the spread over the
filter seeds. Prints one JSON line per (config, exercise, seed) and a summary per config.

Run from the repository root, e.g.::

    python benchmarks/stream_equivalence.py --seeds 1 2 3 4 5 6
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402 - after the environment above
import json  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from jointbench.estimators import registry  # noqa: E402
from jointbench.estimators.base import run  # noqa: E402
from jointbench.estimators.noise import NoiseModel  # noqa: E402
from jointbench.evaluation.data import synthetic  # noqa: E402
from jointbench.models import rotations  # noqa: E402
from jointbench.models.calibration import calibrate_stream, to_observations  # noqa: E402
from jointbench.models.skeleton import JOINT_SLICES  # noqa: E402

#: Columns of :func:`joint_errors_deg` of r_hip, r_knee, l_hip, l_knee.
LEG_JOINTS = [list(JOINT_SLICES).index(j) for j in ("r_hip", "r_knee", "l_hip", "l_knee")]
CONFIGS = Path(__file__).resolve().parents[1] / "jointbench" / "configs"


def joint_errors_deg(truth: np.ndarray, states: np.ndarray) -> np.ndarray:
    """Module of each joint's error attitude vector, degrees, (T, 9): ``|truth ⊖ state|``
    per joint (CONVENTIONS.md, error attitude vector)."""
    delta = rotations.difference(truth, states)
    return np.degrees(
        np.stack([np.linalg.norm(delta[:, s], axis=1) for s in JOINT_SLICES.values()], axis=1)
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--configs", nargs="+", default=["pf-partitioned", "pf-real"])
    parser.add_argument("--exercises", nargs="+", default=["side-hip", "sit-front-knee"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5, 6])
    parser.add_argument("--duration", type=float, default=10.0, help="seconds per trial")
    args = parser.parse_args(argv)
    noises = {
        "synthetic": synthetic.default_noise_model(),
        "uiprmd-s01": NoiseModel.load(CONFIGS / "noise" / "uiprmd-s01.toml"),
    }
    summary: dict[str, list[float]] = {}
    for config in args.configs:
        name, label, params = registry.load_config(CONFIGS / "estimators" / f"{config}.toml")
        # as benchmarks/estimator_reference.py: pf-real on its trained noise model
        noise = noises["uiprmd-s01" if config == "pf-real" else "synthetic"]
        for exercise in args.exercises:
            trial = synthetic.make_trial(exercise, 1, duration=args.duration)
            calibration = calibrate_stream(trial.sensor)
            observations = to_observations(trial.sensor, calibration)
            for seed in args.seeds:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    estimator = registry.build(name, params, where=label)
                    traj = run(
                        estimator, observations, calibration, noise, np.random.default_rng(seed)
                    )
                errors = joint_errors_deg(trial.truth.states, traj.states)
                mean = float(np.nanmean(errors))
                # hips and knees: the joints the studies report (no unobservable axial
                # rotation of a straight limb in them)
                legs = float(np.nanmean(errors[:, LEG_JOINTS]))
                summary.setdefault(config, []).append(mean)
                summary.setdefault(f"{config} (hips, knees)", []).append(legs)
                line = {"config": config, "exercise": exercise, "seed": seed}
                line |= {"mean_joint_error_deg": round(mean, 4), "legs_deg": round(legs, 4)}
                print(json.dumps(line), flush=True)
    for config, means in summary.items():
        m = np.asarray(means)
        # the spread of one run's mean error over seeds, and of the mean of all runs
        sd = float(m.std(ddof=1)) if len(m) > 1 else float("nan")
        print(
            f"# {config}: mean {m.mean():.3f} deg over {len(m)} runs, "
            f"SD over runs {sd:.3f}, SE of the mean {sd / np.sqrt(len(m)):.3f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
