"""Does a posture-dependent systematic error learned on one subject transfer to another?

Issue 15 proposes learning Kinect's systematic error as a function of posture on the
training subjects and using it inside the likelihood. Before building that into the
observation model, this checks whether such an error transfers at all: for each
estimator, the knee-flexion error of a marker-gold study (``frames.csv``) is regressed
per subject on the estimator's own knee and hip flexion (``1, q_knee, q_hip, q_knee^2``,
radians), and each subject's error is corrected with (a) its own fit (an upper bound
that uses the scored data) and (b) the other subjects' pooled fit (what a learned
correction could do for a held-out subject). Frame-pooled MAE, degrees; the unit of any
conclusion is the subject, and with two subjects this is a description, not a test.

    python docs/issue-15/systematic_error_transfer.py FOLDER [--estimators geometric pf-real]

e.g. on ``jointbench study configs/studies/ui-prmd-markers.toml --set alignment.offset=none``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

KEYS = ["trial", "subject", "estimator", "side", "frame"]


def design(frame: pd.DataFrame) -> np.ndarray:
    """Posture features: 1, knee and hip flexion (rad), knee flexion squared."""
    knee, hip = np.deg2rad(frame["estimate"]), np.deg2rad(frame["hip"])
    return np.column_stack([np.ones(len(frame)), knee, hip, knee**2])


def knee_table(folder: Path) -> pd.DataFrame:
    """Scored knee-flexion rows with the same frame's hip-flexion estimate."""
    columns = [*KEYS, "joint", "component", "estimate", "error"]
    frames = pd.read_csv(folder / "frames.csv", usecols=columns)
    flexion = frames[frames["component"] == "flexion"]
    knee = flexion[flexion["joint"] == "knee"].set_index(KEYS)[["estimate", "error"]]
    hip = flexion[flexion["joint"] == "hip"].set_index(KEYS)[["estimate"]]
    joined = knee.join(hip.rename(columns={"estimate": "hip"}), how="inner")
    return joined.reset_index().dropna()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--estimators", nargs="+", default=["geometric", "pf-real"])
    args = parser.parse_args()
    table = knee_table(args.folder)
    print("estimator subject n MAE own_fit_MAE other_subjects_fit_MAE")
    for estimator in args.estimators:
        rows = table[table["estimator"] == estimator]
        for subject, own in rows.groupby("subject"):
            others = rows[rows["subject"] != subject]
            fit_own = np.linalg.lstsq(design(own), own["error"], rcond=None)[0]
            fit_other = np.linalg.lstsq(design(others), others["error"], rcond=None)[0]
            mae = np.abs(own["error"]).mean()
            own_mae = np.abs(own["error"] - design(own) @ fit_own).mean()
            other_mae = np.abs(own["error"] - design(own) @ fit_other).mean()
            print(f"{estimator} {subject} {len(own)} {mae:.2f} {own_mae:.2f} {other_mae:.2f}")


if __name__ == "__main__":
    main()
