"""Issue 15: a smoother against its own filter on the synthetic default, paired draw for draw.

One forward pass per exercise: ``stream`` gives the filter's estimates, ``revisions`` the
smoothed ones. Prints each joint's flexion MAE and |eps| (deg), mean over the five
exercises (8 s each), and the median ``backward_distinct`` of FFBSi.

    python docs/issue-15/smoother_vs_filter.py SEED ESTIMATOR_OR_CONFIG ['{"param": value}']
"""

import json
import sys

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.scoring import metrics
from jointbench.models.calibration import calibrate_stream, to_observations

seed, what = int(sys.argv[1]), sys.argv[2]
extra = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
if what.endswith(".toml"):
    name, _label, params = registry.load_config(what)
else:
    name, params = what, {}
exercises = ["back-knee", "sit-front-knee", "side-hip", "step", "tandem"]
joints = ("r_hip", "r_knee", "l_hip", "l_knee")
rows: dict = {}
for i, exercise in enumerate(exercises):
    trial = synthetic.make_trial(exercise, seed * 100 + i, duration=8.0)
    cal = calibrate_stream(trial.sensor)
    obs = to_observations(trial.sensor, cal)
    truth = synthetic.true_states(trial)
    est = registry.build(name, {**params, **extra})
    rng = np.random.default_rng(seed)
    filtered = np.array([e.state for e in stream(est, obs.frames(), cal, NoiseModel.paper(), rng)])
    revised = est.revisions()
    smoothed = np.array([revised[t].state for t in range(len(filtered))])
    distinct = [
        r.diagnostics["backward_distinct"]
        for r in revised.values()
        if "backward_distinct" in r.diagnostics
    ]
    if distinct:
        print(f"# {exercise}: median backward_distinct {np.median(distinct)}")
    for joint in joints:
        gold = metrics.estimated_rotations(truth, joint)
        for kind, states in (("filter", filtered), ("smoothed", smoothed)):
            err = metrics.error_components(joint, metrics.estimated_rotations(states, joint), gold)
            rows.setdefault((joint, kind), []).append(
                (np.nanmean(np.abs(err[:, 0])), np.nanmean(err[:, 3]))
            )
print(f"seed {seed} {what} {extra}: mean over 5 exercises, deg: flexion MAE / |eps|")
for joint in joints:
    f = np.rad2deg(np.mean(rows[(joint, "filter")], axis=0))
    s = np.rad2deg(np.mean(rows[(joint, "smoothed")], axis=0))
    print(f"{joint:8s} filter {f[0]:6.2f} / {f[1]:6.2f}   smoothed {s[0]:6.2f} / {s[1]:6.2f}")
