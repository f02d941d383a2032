"""Two trees' particle filters timed in one process, alternating (issue 16, round 5).

Both trees (each a ``git archive`` extraction, e.g. main's and this branch's) are
imported into this one process: each tree's ``jointbench`` modules are imported with its
root first on ``sys.path`` and kept aside, and before a tree's runs its modules are put
back into ``sys.modules`` (so its late, function-level imports resolve to it as well).
Every round runs each case on each tree, the first tree alternating from round to
round, and keeps the best of ``--repeat`` runs by CPU time (``time.process_time``) of
the bench's recording (``make_recording(frames, 2014)``); ``pf-real`` and
``pf-real-ffbsi`` on the trained noise model, ``pf`` on the recording's, as ``jointbench
bench``'s cases. Prints one JSON line per round (ms a frame, with ``os.getloadavg``) and
the medians of the rounds' before/after ratios. Run from any directory::

    python docs/issue-16/pf-round5-paired.py /tmp/before /tmp/after --rounds 5
"""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

CASES = {
    "pf": ("configs/estimators/pf.toml", None),
    "pf-real": ("configs/estimators/pf-real.toml", "configs/noise/uiprmd-s01.toml"),
    "pf-real-ffbsi": ("configs/estimators/pf-real-ffbsi.toml", "configs/noise/uiprmd-s01.toml"),
}


def _ours(name: str) -> bool:
    return name == "jointbench" or name.startswith("jointbench.")


def _activate(modules: dict) -> None:
    for name in [n for n in sys.modules if _ours(n)]:
        del sys.modules[name]
    sys.modules.update(modules)


def _load(root: str, frames: int) -> dict:
    """Import ``root``'s jointbench (the modules a run needs) and return its runner."""
    _activate({})
    sys.path.insert(0, root)
    try:
        from jointbench.estimators import base, registry
        from jointbench.estimators.noise import NoiseModel
        from jointbench.evaluation.benchmark import make_recording
    finally:
        sys.path.remove(root)
    recording = make_recording(frames, 2014)
    runs = {}
    for label, (config, noise_file) in CASES.items():
        name, _label, params = registry.load_config(os.path.join(root, config))
        noise = NoiseModel.load(os.path.join(root, noise_file)) if noise_file else None
        noise = recording.noise_model if noise is None else noise

        def once(name=name, params=params, noise=noise) -> None:
            estimator = registry.build(name, params)
            base.run(estimator, recording.observations, recording.calibration, noise,
                     np.random.default_rng(0))  # fmt: skip

        once()  # numba compiles or loads its cache, the caches fill
        runs[label] = once
    modules = {n: m for n, m in sys.modules.items() if _ours(n)}
    return {"modules": modules, "runs": runs, "root": root}


def _time(tree: dict, repeat: int, frames: int) -> dict:
    _activate(tree["modules"])
    out = {}
    for label, once in tree["runs"].items():
        best = np.inf
        for _ in range(repeat):
            t0 = time.process_time()
            once()
            best = min(best, time.process_time() - t0)
        out[label] = best / frames * 1e3  # ms a frame
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before")
    parser.add_argument("after")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--frames", type=int, default=600)
    args = parser.parse_args()
    warnings.simplefilter("ignore", UserWarning)
    trees = {"before": _load(args.before, args.frames), "after": _load(args.after, args.frames)}
    ratios: dict[str, list[float]] = {label: [] for label in CASES}
    for r in range(args.rounds):
        order = ("before", "after") if r % 2 == 0 else ("after", "before")
        row = {"round": r + 1, "first": order[0], "load": round(os.getloadavg()[0], 2)}
        timed = {key: _time(trees[key], args.repeat, args.frames) for key in order}
        row["load_end"] = round(os.getloadavg()[0], 2)
        for label in CASES:
            before, after = timed["before"][label], timed["after"][label]
            row[label] = {"before_ms": round(before, 3), "after_ms": round(after, 3),
                          "after/before": round(after / before, 3)}  # fmt: skip
            ratios[label].append(after / before)
        print(json.dumps(row), flush=True)
    medians = {label: round(statistics.median(v), 3) for label, v in ratios.items()}
    print(json.dumps({"median after/before (CPU ms a frame)": medians}), flush=True)


if __name__ == "__main__":
    main()
