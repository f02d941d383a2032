"""How fast the synthetic exercises move, against the paper's random-walk step SDs.

Issue 15 asks whether the default synthetic exercises match De Rosario et al.'s (2014)
slow balance exercises. The paper states no exercise speed; the only rate it gives is
Table 1's random-walk step SD (deg per frame at 30 Hz), trained on separate 10-s cyclic
rotations about each joint axis in the T-posture. This prints, per exercise and speed
scale, the RMS per-frame change of the true right-knee flexion and of the right hip's
three coordinates (deg/frame, moving part: after the first second), beside Table 1's.

    python benchmarks/synthetic_speed.py [--seeds 3] [--duration 8] [--scales 1 0.75 0.5]
"""

from __future__ import annotations

import argparse

import numpy as np

from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data.synthetic import EXERCISES, make_trial, true_states
from jointbench.models.skeleton import JOINTS


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.75, 0.5])
    args = parser.parse_args()
    names = [name for name, _ in JOINTS]
    start = np.cumsum([0] + [dof for _, dof in JOINTS])
    knee, hip = start[names.index("r_knee")], start[names.index("r_hip")]
    table1 = np.rad2deg(NoiseModel.paper().step_sd)
    print(f"Table 1 step SD: knee {table1[knee]:.2f}, hip {table1[hip : hip + 3].round(2)}")
    print("speed_scale exercise knee_rms hip_rms (deg/frame)")
    for scale in args.scales:
        for exercise in EXERCISES:
            knee_rms, hip_rms = [], []
            for seed in range(args.seeds):
                trial = make_trial(exercise, seed, duration=args.duration, speed_scale=scale)
                step = np.diff(true_states(trial), axis=0)[30:]
                knee_rms.append(np.sqrt(np.mean(step[:, knee] ** 2)))
                hip_rms.append(np.sqrt(np.mean(step[:, hip : hip + 3] ** 2)))
            print(
                f"{scale:g} {exercise} {np.rad2deg(np.mean(knee_rms)):.2f} "
                f"{np.rad2deg(np.mean(hip_rms)):.2f}"
            )


if __name__ == "__main__":
    main()
