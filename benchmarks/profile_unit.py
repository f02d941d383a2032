"""cProfile of whole study units (run, intervals, scoring, writing the unit file), in-process.

What a worker does for one unit, measured: :func:`jointbench.evaluation.studies.runner.
run_unit` on a unit of the planned study, then :func:`~jointbench.evaluation.studies.units.
save_unit` of its result. One unit of each estimator is run first, unprofiled, so that
numba's kernels are loaded (or compiled), as in a worker after its first units; the
profiled unit pays its trial's reading and calibration unless ``--cached``. Planning
(training the leave-subject-out folds) is timed apart.

Run from the repository root::

    python benchmarks/profile_unit.py configs/studies/ui-prmd.toml --estimator pf \\
        --trial m02_s01_e01 [--set KEY=VALUE ...] [--top 25]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from jointbench.evaluation.studies import runner  # noqa: E402
from jointbench.evaluation.studies.config import load_study  # noqa: E402
from jointbench.evaluation.studies.units import save_unit  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("config")
    parser.add_argument("--estimator", action="append", required=True, help="label; repeatable")
    parser.add_argument("--trial", default="", help="a substring of the trial id")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--sort", default="tottime", choices=["tottime", "cumulative"])
    parser.add_argument(
        "--cached",
        action="store_true",
        help="run another unit of the same trial first, so its calibration is cached (a "
        "worker's later units of a trial); default: the unit pays it (its first unit)",
    )
    args = parser.parse_args(argv)

    config = load_study(args.config, args.overrides)
    started = time.perf_counter()
    specs = runner.plan(config)
    print(f"plan (incl. fold training): {time.perf_counter() - started:.2f} s wall")
    with tempfile.TemporaryDirectory() as tmp:
        for label in args.estimator:
            chosen = [s for s in specs if s.estimator.label == label and args.trial in s.trial.id]
            if len(chosen) < 2:
                print(f"{label}: fewer than two units match --trial {args.trial!r}")
                return 2
            warm, unit = chosen[-1], chosen[0]
            runner.run_unit(warm)  # kernels loaded, caches filled
            if args.cached:
                other = next(s for s in specs if s.trial == unit.trial and s is not unit)
                runner.run_unit(other)
            profile = cProfile.Profile()
            cpu, wall = time.process_time(), time.perf_counter()
            profile.enable()
            result = runner.run_unit(unit)
            save_unit(tmp, result)
            profile.disable()
            cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
            meta = result.meta
            print(
                f"\n== {label} {unit.trial.id}: {result.status}, {meta.get('n_frames')} frames,"
                f" profiled {wall:.3f} s wall / {cpu:.3f} s CPU"
                f" (run_s {meta.get('run_s', float('nan')):.3f})"
            )
            if result.status != "ok":
                print(meta.get("error"))
            pstats.Stats(profile).sort_stats(args.sort).print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
