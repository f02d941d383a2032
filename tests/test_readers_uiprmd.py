"""The UI-PRMD reader on the real sample (../shared/data/ui-prmd) and on small fixtures."""

from __future__ import annotations

import gzip
import shutil
from pathlib import Path

import numpy as np
import pytest

from jointbench.evaluation.data.markers import GOLD_JOINTS, marker_kinematics
from jointbench.evaluation.data.readers import read_uiprmd, read_uiprmd_trial
from jointbench.evaluation.data.readers.uiprmd import VICON_MARKERS
from jointbench.evaluation.scoring import metrics
from jointbench.types.recordings import RecordingError
from jointbench.types.sensors import KINECT_V2

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO.parent / "shared" / "data" / "ui-prmd"
TINY = Path(__file__).parent / "data" / "uiprmd_tiny"

needs_sample = pytest.mark.skipif(
    not (SAMPLE / "Segmented Movements").is_dir(),
    reason=f"UI-PRMD sample not found at {SAMPLE} (expected next to the repository)",
)


def _j(name: str) -> int:
    return KINECT_V2.index(name)


@pytest.fixture(scope="module")
def squat():
    return read_uiprmd(SAMPLE, movements=[1], subjects=[1], repetitions=[1, 2, 3])


# --- the real sample ----------------------------------------------------------------


@needs_sample
def test_reads_one_trial_with_shapes_rates_and_units() -> None:
    trial = read_uiprmd_trial(SAMPLE, "m05", 1, "e01")
    s, g = trial.sensor, trial.gold
    assert s.layout is KINECT_V2
    assert s.positions.shape == (80, 22, 3) and s.orientations.shape == (80, 22, 3, 3)
    assert s.tracked.all()
    assert s.rate == pytest.approx(30.0)
    assert g.time.shape == (339,) and g.time[1] == pytest.approx(0.01)
    assert g.convention == "plug-in-gait"
    assert set(g.angles) == {"l_hip", "r_hip", "l_knee", "r_knee"}
    assert set(g.markers) == set(VICON_MARKERS) and g.markers["LASI"].shape == (339, 3)
    # Orientations are rotations.
    r = s.orientations.reshape(-1, 3, 3)
    np.testing.assert_allclose(
        r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9
    )
    assert trial.meta.subject == "s01" and trial.meta.exercise == "sit to stand"
    assert trial.meta.repetition == 1 and trial.meta.side == "both"
    assert trial.id == "uiprmd-m05_s01_e01"
    assert trial.meta.source.endswith("m05_s01_e01_positions.txt.gz")


@needs_sample
def test_positions_are_world_metres_with_plausible_bones(squat) -> None:
    for trial in squat:
        p = trial.sensor.positions
        assert np.all(np.abs(p[..., 2] + 2.3) < 0.5)  # ~2.3 m from the camera

        for a, b, lo, hi in [
            ("LUpperLeg", "LLowerLeg", 0.30, 0.55),
            ("RLowerLeg", "RFoot", 0.30, 0.55),
            ("RUpperArm", "RForearm", 0.18, 0.40),
            ("LForearm", "LHand", 0.15, 0.35),
            ("LUpperLeg", "RUpperLeg", 0.10, 0.25),
        ]:
            length = np.linalg.norm(p[:, _j(a)] - p[:, _j(b)], axis=-1)
            assert lo < np.median(length) < hi, (a, b)
        # The waist is above the knees, the head above the chest: y is up.
        assert np.all(p[0, _j("Waist"), 1] > p[0, _j("LLowerLeg"), 1])
        assert np.all(p[:, _j("Head"), 1] > p[:, _j("Chest"), 1])


@needs_sample
def test_rebuilt_feet_stay_still_in_a_deep_squat(squat) -> None:
    for trial in squat:
        p = trial.sensor.positions
        waist_drop = np.ptp(p[:, _j("Waist"), 1])
        assert waist_drop > 0.15  # the squat moves the body a lot...
        for foot in ("LFoot", "RFoot"):
            sd = np.linalg.norm(np.std(p[:, _j(foot)], axis=0))
            assert sd < 0.05, (trial.id, foot, sd)  # ...but not the feet (README: 2.7 cm)


@needs_sample
def test_orientations_carry_the_children_offsets() -> None:
    """p_child - p_parent == R_parent offset: the orientation is the sensor input."""
    trial = read_uiprmd_trial(SAMPLE, 2, 1, 1)
    p, r = trial.sensor.positions, trial.sensor.orientations
    bone = p[:, _j("RLowerLeg")] - p[:, _j("RUpperLeg")]
    local = np.einsum("tji,tj->ti", r[:, _j("RUpperLeg")], bone)
    # In the parent's frame the thigh offset is along local -y, as the files store it.
    assert np.all(local[:, 1] < -0.3) and np.all(np.abs(local[:, [0, 2]]) < 1e-4)


@needs_sample
def test_vicon_knee_flexion_range_of_sit_to_stand() -> None:
    for subject in (1, 2):
        g = read_uiprmd_trial(SAMPLE, 5, subject, 1).gold
        for knee in ("l_knee", "r_knee"):
            flex = np.rad2deg(g.angles[knee][:, 0])
            assert 70 < np.ptp(flex) < 130, (subject, knee)  # sitting: about 90-100 deg
            assert -10 < flex.min() < 30 and flex.max() < 130


@needs_sample
def test_vicon_dropouts_become_nan() -> None:
    g = read_uiprmd_trial(SAMPLE, 3, 1, 1).gold
    lost = np.isnan(g.markers["RTHI"]).all(axis=1)
    assert 50 < lost.sum() < len(g.time)  # RTHI drops out in part of the file
    assert not np.isnan(g.markers["LASI"]).any()
    assert np.isnan(g.angles["r_hip"][lost]).all()  # Plug-in-Gait's (0, 0, 0) there
    assert not np.isnan(g.angles["l_hip"]).any()
    assert np.nanmax(np.abs(g.markers["LASI"])) < 3.0  # metres, not millimetres


@needs_sample
def test_plug_in_gait_second_component_is_adduction() -> None:
    """The reader's documented finding: component 2 = adduction +, checked by markers."""
    g = read_uiprmd_trial(SAMPLE, 4, 1, 1).gold  # side lunge: large hip ab/adduction
    m = g.markers
    right = m["RASI"] - m["LASI"]
    width = np.linalg.norm(right, axis=1, keepdims=True)
    right = right / width
    back = (m["LPSI"] + m["RPSI"] - m["LASI"] - m["RASI"]) / 2
    up = np.cross(back, right)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    forward = np.cross(up, right)
    for side, sign in (("R", 1.0), ("L", -1.0)):
        # Bell's hip centre: 30 % of the ASIS width medial and down, 19 % back.
        hip = m[side + "ASI"] - width * (0.3 * sign * right + 0.3 * up + 0.19 * forward)
        thigh = m[side + "KNE"] - hip
        thigh /= np.linalg.norm(thigh, axis=1, keepdims=True)
        marker_adduction = np.arcsin(-sign * np.sum(thigh * right, axis=1))
        pig = g.angles[("r" if side == "R" else "l") + "_hip"][:, 1]
        assert np.corrcoef(marker_adduction, pig)[0, 1] > 0.9, side
        assert np.ptp(pig) == pytest.approx(np.ptp(marker_adduction), rel=0.35)


@needs_sample
def test_side_is_derived_from_the_data() -> None:
    hurdle = read_uiprmd(SAMPLE, movements="m02", repetitions=[1, 2])
    sides = {(t.meta.subject, t.meta.side) for t in hurdle}
    assert sides == {("s01", "right"), ("s02", "left")}  # as the README says
    assert read_uiprmd_trial(SAMPLE, 7, 1, 1).meta.side == "right"
    assert read_uiprmd_trial(SAMPLE, 1, 2, 1).meta.side == "both"


@needs_sample
def test_subsets_and_identifier_spellings() -> None:
    trials = read_uiprmd(SAMPLE, movements=[2, "m05"], subjects=["s01"], repetitions=[1, "e02"])
    assert [t.id for t in trials] == [
        "uiprmd-m02_s01_e01",
        "uiprmd-m02_s01_e02",
        "uiprmd-m05_s01_e01",
        "uiprmd-m05_s01_e02",
    ]
    assert [t.meta.exercise for t in trials[::2]] == ["hurdle step", "sit to stand"]
    a = read_uiprmd_trial(SAMPLE / "Segmented Movements", "M02", "01", 1)
    np.testing.assert_array_equal(a.sensor.positions, trials[0].sensor.positions)
    with pytest.raises(RecordingError, match=r"no files for subject \[9\]"):
        read_uiprmd(SAMPLE, movements=[2], subjects=[1, 9])


# --- fixtures: plain and gzipped files, errors ------------------------------------------


def test_tiny_fixture_reads_txt_and_gz() -> None:
    trial = read_uiprmd_trial(TINY, 2, 1, 1)
    assert trial.sensor.positions.shape == (4, 22, 3)  # .txt files
    assert trial.gold.time.shape == (12,)  # .txt.gz files
    assert trial.meta.side in ("right", "left")
    # Frame 0 of m02 s01 e01: Waist at (-2.4, 87.0, -231.8) cm in the published file.
    first = (TINY / "Segmented Movements/Kinect/Positions/m02_s01_e01_positions.txt").read_text()
    waist_cm = np.array(first.splitlines()[0].split(",")[:3], float)
    np.testing.assert_allclose(trial.sensor.positions[0, 0], waist_cm / 100.0)
    vicon = TINY / "Segmented Movements/Vicon/Angles/m02_s01_e01_angles.txt.gz"
    with gzip.open(vicon, "rt") as f:
        r_hip_flexion_deg = float(f.readline().split(",")[3 * 16])  # triplet 16
    assert trial.gold.angles["r_hip"][0, 0] == pytest.approx(np.deg2rad(r_hip_flexion_deg))


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    root = tmp_path / "uiprmd"
    shutil.copytree(TINY, root)
    return root


def _kinect_positions(root: Path) -> Path:
    return root / "Segmented Movements/Kinect/Positions/m02_s01_e01_positions.txt"


def test_missing_file_is_named(tree: Path) -> None:
    (tree / "Segmented Movements/Kinect/Angles/m02_s01_e01_angles.txt").unlink()
    with pytest.raises(
        RecordingError, match=r"Kinect/Angles/m02_s01_e01_angles\.txt\[\.gz\]: no such"
    ):
        read_uiprmd_trial(tree, 2, 1, 1)
    with pytest.raises(RecordingError, match=r"m07_s01_e01_positions\.txt\[\.gz\]: no such"):
        read_uiprmd_trial(tree, 7, 1, 1)
    with pytest.raises(RecordingError, match="no such UI-PRMD folder"):
        read_uiprmd(tree / "elsewhere")


def test_missing_gold_is_an_error_unless_allowed(tree: Path) -> None:
    (tree / "Segmented Movements/Vicon/Angles/m02_s01_e01_angles.txt.gz").unlink()
    with pytest.raises(RecordingError, match=r"Vicon/Angles/m02_s01_e01_angles\.txt"):
        read_uiprmd_trial(tree, 2, 1, 1)
    trial = read_uiprmd_trial(tree, 2, 1, 1, require_gold=False)
    assert trial.gold is None and trial.meta.side in ("right", "left")


def test_wrong_column_count_names_file_and_line(tree: Path) -> None:
    path = _kinect_positions(tree)
    lines = path.read_text().splitlines()
    lines[2] = ",".join(lines[2].split(",")[:-3])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=r"positions\.txt, line 3: 63 columns, expected 66"):
        read_uiprmd_trial(tree, 2, 1, 1)


def test_non_numeric_cell_names_file_line_and_column(tree: Path) -> None:
    path = tree / "Segmented Movements/Vicon/Angles/m02_s01_e01_angles.txt.gz"
    with gzip.open(path, "rt") as f:
        lines = f.read().splitlines()
    cells = lines[4].split(",")
    cells[10] = "n/a"
    lines[4] = ",".join(cells)
    with gzip.open(path, "wt") as f:
        f.write("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=r"angles\.txt\.gz, line 5, column 11: 'n/a'"):
        read_uiprmd_trial(tree, 2, 1, 1)


def test_frame_count_mismatch_and_bad_gzip(tree: Path) -> None:
    path = _kinect_positions(tree)
    path.write_text("\n".join(path.read_text().splitlines()[:3]) + "\n")
    with pytest.raises(RecordingError, match=r"has 3 frames but .*angles\.txt has 4"):
        read_uiprmd_trial(tree, 2, 1, 1)
    gz = tree / "Segmented Movements/Vicon/Positions/m02_s01_e01_positions.txt.gz"
    gz.write_bytes(b"not gzip at all")
    shutil.copy(TINY / "Segmented Movements/Kinect/Positions/m02_s01_e01_positions.txt", path)
    with pytest.raises(RecordingError, match=r"positions\.txt\.gz: cannot be read as text"):
        read_uiprmd_trial(tree, 2, 1, 1)


def test_bad_identifiers_are_rejected(tree: Path) -> None:
    for bad in ("x2", 0, True, 2.5):
        with pytest.raises(RecordingError, match="movement"):
            read_uiprmd_trial(tree, bad, 1, 1)


# --- the marker-derived gold standard (issue 13) ------------------------------------------


def test_tiny_fixture_markers_gold_has_every_model_joint() -> None:
    gold = read_uiprmd_trial(TINY, 2, 1, 1, gold="markers").gold
    assert set(gold.rotations) == set(GOLD_JOINTS)
    for joint, r in gold.rotations.items():
        assert r.shape == (12, 3, 3) and np.isfinite(r).all(), joint
        np.testing.assert_allclose(
            r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9
        )
    assert set(gold.angles) == {"l_hip", "r_hip", "l_knee", "r_knee"}  # kept for checks
    default = read_uiprmd_trial(TINY, 2, 1, 1).gold
    assert default.rotations == {} and default.convention == "plug-in-gait"


def test_markers_gold_needs_the_vicon_positions(tree: Path) -> None:
    (tree / "Segmented Movements/Vicon/Positions/m02_s01_e01_positions.txt.gz").unlink()
    read_uiprmd_trial(tree, 2, 1, 1)  # Plug-in-Gait angles alone are enough
    with pytest.raises(RecordingError, match=r"Vicon/Positions/m02_s01_e01_positions\.txt"):
        read_uiprmd_trial(tree, 2, 1, 1, gold="markers")
    with pytest.raises(RecordingError, match="unknown UI-PRMD gold standard 'vicon'"):
        read_uiprmd_trial(tree, 2, 1, 1, gold="vicon")


@pytest.fixture(scope="module")
def pig_agreement():
    """Per side-file of m02/m05/m06 s01-s02: Pearson r and median offset (deg) of the
    markers' pelvis-relative hip flexion and knee flexion against Plug-in-Gait's."""
    out = {"hip": [], "knee": []}
    for trial in read_uiprmd(SAMPLE, movements=[2, 5, 6], subjects=[1, 2]):
        g = trial.gold
        kin = marker_kinematics(g.markers)
        for side in "rl":
            pairs = {
                "hip": (kin.rotations[f"{side}_hip_pelvis"], f"{side}_hip"),
                "knee": (kin.rotations[f"{side}_knee"], f"{side}_knee"),
            }
            for what, (rot, joint) in pairs.items():
                mine = metrics.joint_angles(joint, rot)[:, 0]
                pig = g.angles[joint][:, 0]
                ok = np.isfinite(mine) & np.isfinite(pig)
                r = np.corrcoef(mine[ok], pig[ok])[0, 1]
                out[what].append((r, np.rad2deg(np.median(mine[ok] - pig[ok]))))
    return {k: np.array(v) for k, v in out.items()}


@needs_sample
@pytest.mark.parametrize("what", ["hip", "knee"])
def test_marker_flexion_agrees_with_plug_in_gait(pig_agreement, what) -> None:
    """Issue 13's check: median r >= 0.95 per repetition (measured: 1.000 for both; the
    median offsets -0.2 deg for the hip, -0.1 deg for the knee, see docs/marker-gold.md)."""
    r, offset = pig_agreement[what].T
    assert len(r) == 120  # 60 repetitions x 2 sides
    assert np.median(r) >= 0.95
    assert np.all(np.isfinite(offset))


def test_study_key_data_gold_switches_the_reader(tmp_path: Path) -> None:
    from jointbench.estimators.registry import ConfigError
    from jointbench.evaluation.studies import sources
    from jointbench.evaluation.studies.config import parse_study

    def config(**data):
        doc = {
            "study": {"name": "g"},
            "data": {"source": "ui-prmd", "root": str(TINY), **data},
            "estimators": ["passthrough"],
            "output": {"dir": str(tmp_path)},
        }
        return parse_study(doc, "g.toml")

    assert config().data.gold == "plug-in-gait"
    markers = config(gold="markers").data
    key = sources.trial_keys(markers)[0]
    assert set(sources.load_trial(markers, key).gold.rotations) == set(GOLD_JOINTS)
    # The gold kind is part of the trial's identity (unit hashes), the default adds nothing.
    assert sources.identity(markers, key)["gold"] == "markers"
    assert "gold" not in sources.identity(config().data, key)
    with pytest.raises(ConfigError, match="data.gold: 'vicon' is not allowed"):
        config(gold="vicon")
