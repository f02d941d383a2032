"""frames.csv holds every estimated joint angle, scored or not, wrapped to its range of motion.

Estimate-only rows (``scored = false``) are for the user; no statistic may see them, so a
study's summary and comparisons are the same cell for cell as before they existed
(``tests/data/knees_only``, written by the code before this change).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from jointbench.evaluation import pipeline
from jointbench.evaluation.reporting import export
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.scoring.metrics import JointScore
from jointbench.evaluation.studies import analysis, results
from jointbench.evaluation.studies.config import parse_study
from jointbench.evaluation.studies.units import UnitResult, load_unit
from jointbench.evaluation.tables import Table
from jointbench.models import limits, rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF
from jointbench.testing.standins import tiny_study_doc

pytestmark = pytest.mark.usefixtures("standin_estimators")
GOLDEN = Path(__file__).parent / "data" / "knees_only"


@pytest.fixture(scope="module")
def knees_only(tmp_path_factory):
    """The tiny study with the gold scoring knees only."""
    out = tmp_path_factory.mktemp("knees")
    doc = tiny_study_doc(out, scoring={"joints": ["r_knee", "l_knee"]})
    pipeline.run_study(parse_study(doc, "tiny.toml"))
    return out


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("name", ["summary.csv", "comparisons.csv"])
def test_statistics_are_those_from_before_estimate_rows(knees_only, name):
    old, new = _rows(GOLDEN / name), _rows(knees_only / name)
    assert len(new) == len(old) > 0
    assert list(new[0]) == list(old[0])
    for i, (a, b) in enumerate(zip(old, new, strict=True)):
        assert a == b, f"{name} row {i}"
    assert {r["joint"] for r in new} == {"knee"}


def test_frames_csv_has_estimate_rows_of_every_unscored_joint(knees_only):
    frames = Table.read_csv(knees_only / "frames.csv", text=analysis.TEXT_COLUMNS["frames"])
    scored = frames["scored"]
    assert scored.dtype == bool and scored.any() and (~scored).any()
    assert set(frames["joint"][scored]) == {"knee"}
    assert set(frames["joint"][~scored]) == {"hip", "shoulder", "elbow"}
    # Estimate only: a number in estimate, gold and error empty, no module row.
    assert np.isfinite(frames["estimate"][~scored].astype(float)).all()
    for col in ("gold", "error", "lower", "upper"):
        assert np.isnan(frames[col][~scored].astype(float)).all(), col
    assert "module" not in set(frames["component"][~scored])
    # Per unit x frame: 2 knees x 4 components scored, 6 joints x 3 components not.
    assert (~scored).sum() * 8 == scored.sum() * 18


def test_reading_back_for_analysis_drops_estimate_rows(knees_only):
    frames = analysis.read_tables(knees_only)["frames"]
    assert frames is not None and frames["scored"].all()
    assert set(analysis.read_derived(knees_only)["repetitions"]["joint"]) == {"knee"}


def test_estimate_rows_are_the_states_angles(knees_only):
    unit = load_unit(next((knees_only / "units").glob("*passthrough*.npz")))
    rows = results.unit_frames(unit)
    for joint in ("r_elbow", "l_shoulder", "r_hip"):
        side, kind = metrics.joint_kind(joint)
        sel = (rows["side"] == side) & (rows["joint"] == kind)
        assert not rows["scored"][sel].any()
        angles = metrics.joint_angles(joint, metrics.estimated_rotations(unit.states, joint))
        expected = np.rad2deg(limits.wrap_to_range(kind, angles)).T.ravel()
        np.testing.assert_array_equal(rows["estimate"][sel].astype(float), expected)


def test_scored_frames_filter():
    plain = Table({"error": np.array([1.0, 2.0])})
    assert results.scored_frames(plain) is plain  # an old table: all scored
    mixed = Table({"error": np.array([1.0, np.nan]), "scored": np.array([True, False])})
    assert results.scored_frames(mixed)["error"].tolist() == [1.0]
    with pytest.raises(ValueError, match="scored"):
        results.scored_frames(Table({"scored": np.array(["yes", "no"], dtype=object)}))


# --- wrapping to the anatomical range -----------------------------------------------------


def test_wrap_about_keeps_the_rotation_and_lands_in_the_window():
    angles = np.array([-7.0, -np.pi, 0.0, 1.0, np.pi, 3.5, 9.0, np.nan])
    centre = 1.3
    wrapped = rotations.wrap_about(angles, centre)
    ok = np.isfinite(angles)
    assert np.isnan(wrapped[~ok]).all()
    assert ((wrapped[ok] >= centre - np.pi) & (wrapped[ok] < centre + np.pi)).all()
    turns = (wrapped[ok] - angles[ok]) / (2 * np.pi)
    np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
    inside = ok & (angles >= centre - np.pi) & (angles < centre + np.pi)
    assert (wrapped[inside] == angles[inside]).all()  # bit for bit


def test_range_centres_are_the_middle_of_the_table():
    np.testing.assert_allclose(np.rad2deg(limits.range_centre("knee")), [75.0, 0.0, 0.0])
    np.testing.assert_allclose(np.rad2deg(limits.range_centre("hip")), [50.0, -10.0, -5.0])
    with pytest.raises(ValueError, match="wrist"):
        limits.range_centre("wrist")


def _unit(estimate_deg, gold_deg, error_deg, t):
    meta = dict.fromkeys(results.IDENTITY_COLUMNS, "x")
    meta["seed"] = 0
    est, gold = np.deg2rad(estimate_deg), np.deg2rad(gold_deg)
    bounds = np.stack([est - 0.05, est + 0.05], axis=-1)
    score = JointScore(estimate=est, gold=gold, error=np.deg2rad(error_deg))
    states = np.zeros((t, N_DOF))
    return UnitResult(
        unit_id="u",
        status="ok",
        meta=meta,
        time=np.arange(t) / 30.0,
        states=states,
        scores={"r_knee": score},
        intervals={"r_knee": bounds},
    )


def test_knee_past_180_is_wrapped_but_its_error_is_not():
    est = np.array([[179.0, 0, 0], [-179.0, 0, 0], [-177.0, 0, 0]])
    gold = np.array([[178.0, 0, 0], [-178.0, 0, 0], [178.0, 0, 0]])
    error = np.array([[1.0, 0, 0, 1.0], [-1.0, 0, 0, 1.0], [5.0, 0, 0, 5.0]])
    unit = _unit(est, gold, error, 3)
    rows = results.unit_frames(unit)
    sel = (rows["joint"] == "knee") & (rows["component"] == "flexion") & rows["scored"]
    np.testing.assert_allclose(rows["estimate"][sel], [179.0, 181.0, 183.0])
    np.testing.assert_allclose(rows["gold"][sel], [178.0, 182.0, 178.0])
    # Errors are the scoring's shortest differences, exactly as stored.
    np.testing.assert_array_equal(rows["error"][sel], np.rad2deg(np.deg2rad(error[:, 0])))
    # The interval moved with its estimate: still around it, still 2 x 0.05 rad wide.
    lower, upper = rows["lower"][sel], rows["upper"][sel]
    np.testing.assert_allclose(upper - lower, np.rad2deg(0.1))
    np.testing.assert_allclose((upper + lower) / 2, rows["estimate"][sel])


def test_mot_has_every_joint_and_wraps_elbow_flexion(tmp_path):
    states = np.zeros((2, N_DOF))
    states[:, JOINT_SLICES["r_elbow"]] = np.array([[1.0], [3.2]])  # 3.2 rad: past 180 deg
    path = export.write_mot(tmp_path / "a.mot", np.array([0.0, 0.1]), states)
    names, data = export.read_mot(path)
    assert names == ["time", *export.MOT_COORDINATES.values()]
    for joint in metrics.SCORABLE_JOINTS:  # every estimated joint has its columns
        assert any(j == joint for j, _c in export.MOT_COORDINATES), joint
    elbow = data[:, names.index("elbow_flex_r")]
    np.testing.assert_allclose(elbow, np.rad2deg([1.0, 3.2]), atol=1e-5)
    header = path.read_text().split("endheader")[0]
    assert f"nColumns={len(names)}" in header
