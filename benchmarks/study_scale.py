"""Wall and CPU time of the UI-PRMD study at N subjects (issue 16: eight subjects in <= 6 min).

The shared UI-PRMD sample holds two subjects (s01, s02). This builds, in a temporary
folder, an N-subject copy of it: s01 and s02 themselves, and s03..sN as **replicas**
(symbolic links to s01's and s02's files, alternately, under the new subject id). The
replicas are copies, not new data: the timing is that of a study with the same number of
units (6 estimators x 3 movements x N subjects x ~10 repetitions) and frames as a real
N-subject study, while its scores say nothing new.

It then runs, as shipped (leave-subject-out training per fold, 2 workers)::

    jointbench study configs/studies/ui-prmd.toml --set data.root=TMP \\
        --set data.subjects=[1,...,N]

(``data.root`` moves the training file's selections too: ``[training] data_root``).

Printed: the study's wall time, the machine's load before and after, the unit count, and
per estimator the units' CPU seconds (``cpu_s``: the worker's process time over each unit,
run and scoring) and ``run_s`` (wall seconds inside the estimator), summed from the
unit files; then the CPU seconds of the whole command (parent and workers).

Run from the repository root::

    python benchmarks/study_scale.py              # N = 8: ~1,440 units, minutes of both cores
    python benchmarks/study_scale.py --subjects 2 --keep /tmp/scale2
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
# The shared sample beside the checkout (../shared, as the configs' relative roots), or
# beside the folder of worktrees.
SHARED = (
    next(
        (p for p in (REPO.parent / "shared", REPO.parent.parent / "shared") if p.is_dir()),
        REPO.parent / "shared",
    )
    / "data"
    / "ui-prmd"
)
FOLDER = "Segmented Movements"
WIDTHS = (5, 6, 7, 8, 8)
NAME = re.compile(r"^(m\d+)_s(\d+)_(e\d+_.*)$")


def build_copy(source: Path, dest: Path, n_subjects: int) -> int:
    """Link ``source``'s files into ``dest`` for subjects 1..n_subjects; returns the count.

    Subject ``s`` is a link to s01's file for odd ``s`` and to s02's for even ``s`` (so s01
    and s02 are themselves), each renamed to its new subject id.
    """
    count = 0
    for path in sorted((source / FOLDER).rglob("*")):
        match = NAME.match(path.name)
        if not path.is_file() or match is None:
            continue
        original = int(match.group(2))
        for s in range(1, n_subjects + 1):
            if (s - 1) % 2 + 1 != original:
                continue
            target = dest / path.relative_to(source).parent
            target.mkdir(parents=True, exist_ok=True)
            (target / f"{match.group(1)}_s{s:02d}_{match.group(3)}").symlink_to(path.resolve())
            count += 1
    return count


def per_estimator(units: Path) -> dict[str, dict[str, float]]:
    """Per estimator: units, CPU seconds and estimator wall seconds, from the unit files."""
    sys.path.insert(0, str(REPO))
    from jointbench.evaluation.studies.units import load_unit

    out: dict[str, dict[str, float]] = collections.defaultdict(lambda: collections.Counter())
    for path in sorted(units.glob("*.npz")):
        unit = load_unit(path)
        row = out[unit.meta["estimator"]]
        row["units"] += 1
        row["failed"] += unit.status != "ok"
        row["cpu_s"] += float(unit.meta.get("cpu_s", float("nan")))
        row["run_s"] += float(unit.meta.get("run_s", 0.0))
        row["frames"] += int(unit.meta.get("n_frames", 0))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--subjects", type=int, default=8, help="N (default 8)")
    parser.add_argument("--data", type=Path, default=SHARED, help="the UI-PRMD sample")
    parser.add_argument("--keep", type=Path, help="write the study here (default: a temp dir)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    if args.subjects < 1:
        parser.error("--subjects must be at least 1")
    if not (args.data / FOLDER).is_dir():
        parser.error(f"{args.data}: no '{FOLDER}' folder (the UI-PRMD sample)")

    with tempfile.TemporaryDirectory(prefix="study-scale-") as tmp:
        tmp = Path(tmp)
        root = tmp / "ui-prmd"
        n_files = build_copy(args.data, root, args.subjects)
        out = args.keep or tmp / "study"
        if args.keep is not None and out.exists():
            shutil.rmtree(out)
        subjects = ",".join(str(s) for s in range(1, args.subjects + 1))
        cmd = [
            sys.executable,
            "-m",
            "jointbench.cli",
            "study",
            str(REPO / "configs" / "studies" / "ui-prmd.toml"),
            "--set",
            f"data.root={root}",
            "--set",
            f"data.subjects=[{subjects}]",
            "--workers",
            str(args.workers),
            "--out",
            str(out),
            "--quiet",
        ]
        env = dict(os.environ, PYTHONPATH=str(REPO))
        print(f"{args.subjects} subjects ({n_files} linked files; s03.. are replicas of s01/s02)")
        print("load before:", os.getloadavg())
        started = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        done = subprocess.run(cmd, env=env, cwd=REPO, check=False)
        wall = time.perf_counter() - started
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        print("load after: ", os.getloadavg())
        if done.returncode != 0:
            print(f"study failed (exit {done.returncode})")
            return done.returncode
        rows = per_estimator(out / "units")
        total_units = sum(int(r["units"]) for r in rows.values())
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        print(f"wall {wall:.1f} s, {total_units} units, command CPU {cpu:.1f} s")
        header = ("units", "failed", "frames", "cpu_s", "run_s")
        print(
            f"{'estimator':12s} "
            + " ".join(f"{h:>{w}s}" for h, w in zip(header, WIDTHS, strict=True))
        )
        for name, r in sorted(rows.items(), key=lambda kv: -kv[1]["cpu_s"]):
            print(
                f"{name:12s} {int(r['units']):5d} {int(r['failed']):6d} {int(r['frames']):7d}"
                f" {r['cpu_s']:8.1f} {r['run_s']:8.1f}"
            )
        print(
            f"{'all units':12s} {total_units:5d} {'':6s} {'':7s} "
            f"{sum(r['cpu_s'] for r in rows.values()):8.1f} "
            f"{sum(r['run_s'] for r in rows.values()):8.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
