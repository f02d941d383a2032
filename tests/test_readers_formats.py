"""Readers of the trackers and motion-capture exports labs have (issue 14).

Each test writes a small file in the vendor's published layout (tests/lab_formats.py)
from a synthetic trial, reads it back and compares with the stream or gold standard it
was written from; each reader's malformed input gives one RecordingError.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.joint_centres import angles_from_joint_centres
from jointbench.evaluation.data.readers import detect
from jointbench.evaluation.data.readers._vendor import quaternions_to_matrices
from jointbench.evaluation.data.readers.azure_kinect import read_azure_kinect_json
from jointbench.evaluation.data.readers.c3d import read_c3d_gold
from jointbench.evaluation.data.readers.kinect_sdk_csv import (
    read_kinect_v1_csv,
    read_kinect_v2_csv,
)
from jointbench.evaluation.data.readers.mediapipe import read_mediapipe_csv
from jointbench.evaluation.data.readers.opensim import POSE2SIM_NAMES, read_mot, read_trc_gold
from jointbench.models.sensors import model_points, sensor_segment_rotations
from jointbench.testing import lab_formats as lf
from jointbench.types.recordings import RecordingError


@pytest.fixture(scope="module")
def trial():
    # No lost joints: the Kinect v1 SDK always reports (infers) every bone orientation.
    artefacts = synthetic.SensorArtefacts(lost_rate_per_min=0.0)
    return synthetic.make_trial("step", 11, duration=3.0, artefacts=artefacts)


def assert_same_stream(read, expected) -> None:
    assert read.layout is expected.layout
    np.testing.assert_allclose(read.time, expected.time, atol=1e-9)
    p_read, t_read = model_points(read)
    p_exp, t_exp = model_points(expected)
    np.testing.assert_array_equal(t_read, t_exp)
    np.testing.assert_allclose(p_read, p_exp, atol=1e-7, equal_nan=True)
    r_read, r_exp = sensor_segment_rotations(read), sensor_segment_rotations(expected)
    if r_exp is None:
        assert r_read is None
    else:
        np.testing.assert_allclose(r_read, r_exp, atol=1e-7, equal_nan=True)


@pytest.mark.parametrize(
    "writer, reader, suffix, fmt",
    [
        (lf.write_kinect_v2_csv, read_kinect_v2_csv, ".csv", "kinect-v2-csv"),
        (lf.write_kinect_v1_csv, read_kinect_v1_csv, ".csv", "kinect-v1-csv"),
        (lf.write_azure_json, read_azure_kinect_json, ".json", "azure-kinect-json"),
        (lf.write_mediapipe_csv, read_mediapipe_csv, ".csv", "mediapipe-csv"),
    ],
    ids=["kinect-v2", "kinect-v1", "azure-kinect", "mediapipe"],
)
def test_vendor_stream_round_trip(tmp_path, trial, writer, reader, suffix, fmt):
    path = tmp_path / f"s{suffix}"
    expected = writer(path, trial.sensor)
    assert detect.sensor_format(path) == fmt
    assert_same_stream(reader(path), expected)
    assert_same_stream(detect.read_sensor(path), expected)


def test_kinect_v1_hierarchical_orientations_are_composed(tmp_path, trial):
    # The file holds parent-relative quaternions; the stream must hold the absolute ones.
    path = tmp_path / "v1.csv"
    expected = lf.write_kinect_v1_csv(path, trial.sensor)
    text = path.read_text().splitlines()
    header = text[0].split(",")
    cols = [header.index(f"WristRight_Hier{c}") for c in "WXYZ"]
    hier = quaternions_to_matrices(
        np.array([[float(line.split(",")[k]) for k in cols] for line in text[1:]])
    )
    stream = read_kinect_v1_csv(path)
    wrist = stream.layout.index("WristRight")
    absolute = stream.orientations[:, wrist]
    # The forearm's bone (ending at WristRight) is stored relative to the upper arm's,
    # which is not the identity: a reader that skipped the composition would differ.
    assert np.max(np.abs(hier - absolute)) > 0.05
    np.testing.assert_allclose(absolute, expected.orientations[:, wrist], atol=1e-7)


def test_kinect_v2_tracking_states(tmp_path, trial):
    path = tmp_path / "v2.csv"
    lf.write_kinect_v2_csv(path, trial.sensor)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    k = header.index("KneeRight_TrackingState")
    cells = lines[1].split(",")
    cells[k] = "1"  # inferred
    lines[1] = ",".join(cells)
    path.write_text("\n".join(lines) + "\n")
    knee = read_kinect_v2_csv(path).layout.index("KneeRight")
    assert read_kinect_v2_csv(path).tracked[0, knee]
    assert not read_kinect_v2_csv(path, min_state=2).tracked[0, knee]


def test_mediapipe_has_no_orientations_and_the_passthrough_says_so(tmp_path, trial, capsys):
    from jointbench import cli

    path = tmp_path / "mp.csv"
    lf.write_mediapipe_csv(path, trial.sensor)
    assert read_mediapipe_csv(path).orientations is None
    code = cli.main(["run", "passthrough", str(path), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 2 and "needs the sensor's joint orientations" in err
    assert cli.main(["run", "geometric", str(path), "--out", str(tmp_path)]) == 0


def test_mediapipe_mirrored_video_is_refused(tmp_path, trial):
    path = tmp_path / "mp.csv"
    lf.write_mediapipe_csv(path, trial.sensor)
    text = path.read_text().replace("left_", "@").replace("right_", "left_").replace("@", "right_")
    path.write_text(text)  # a selfie video: sides swapped
    with pytest.raises(RecordingError, match="mirrored"):
        read_mediapipe_csv(path)


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda d: d.pop("frames"), "no 'frames'"),
        (lambda d: d.update(joint_names=d["joint_names"][:-1]), "joint_names"),
        (lambda d: d["frames"][1].update(timestamp_usec=0), "does not increase"),
        (lambda d: d["frames"][2]["bodies"][0].pop("joint_positions"), "frame 2"),
    ],
)
def test_azure_json_errors(tmp_path, trial, edit, fragment):
    path = tmp_path / "a.json"
    lf.write_azure_json(path, trial.sensor)
    doc = json.loads(path.read_text())
    edit(doc)
    path.write_text(json.dumps(doc))
    with pytest.raises(RecordingError, match=fragment):
        read_azure_kinect_json(path)


def test_kinect_csv_missing_column_is_named(tmp_path, trial):
    path = tmp_path / "v2.csv"
    lf.write_kinect_v2_csv(path, trial.sensor)
    text = path.read_text().replace("KneeLeft_Y,", "KneeLeft_Q,", 1)
    path.write_text(text)
    with pytest.raises(RecordingError, match="KneeLeft_Y"):
        read_kinect_v2_csv(path)


def test_unknown_csv_is_refused_naming_the_formats(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("time_s,foo\n0,1\n")
    with pytest.raises(RecordingError, match="not a known sensor stream"):
        detect.read_sensor(path)


# --- gold standards -----------------------------------------------------------------------


def test_mot_round_trip(tmp_path, trial):
    angles = lf.gold_angles(trial.gold)
    path = tmp_path / "g.mot"
    lf.write_mot(path, trial.gold, angles)
    gold = read_mot(path)
    assert detect.read_gold(path).angles.keys() == gold.angles.keys()
    np.testing.assert_allclose(gold.time, trial.gold.time)
    for joint in ("r_hip", "l_hip"):
        np.testing.assert_allclose(gold.angles[joint], angles[joint], atol=1e-9)
    np.testing.assert_allclose(gold.angles["r_knee"][:, 0], angles["r_knee"][:, 0], atol=1e-9)
    assert np.isnan(gold.angles["r_knee"][:, 1:]).all()
    flipped = read_mot(path, knee_sign=-1.0)
    np.testing.assert_allclose(flipped.angles["r_knee"][:, 0], -angles["r_knee"][:, 0], atol=1e-9)


def test_mot_errors(tmp_path):
    path = tmp_path / "g.mot"
    path.write_text("name\ninDegrees=yes\ntime\thip_flexion_r\n0\t1\n")
    with pytest.raises(RecordingError, match="endheader"):
        read_mot(path)
    path.write_text("name\nendheader\ntime\tfoo\n0\t1\n")
    with pytest.raises(RecordingError, match="none of the angle columns"):
        read_mot(path)


def test_joint_centres_give_the_gold_angles(trial):
    # Against the angles of the gold's own rotations: hip flexion and adduction (as the
    # Z-X'-Y'' angles), knee and elbow flexion. Tolerance: the trunk frame from points
    # equals the model's only up to its attachments' asymmetry.
    result = angles_from_joint_centres(trial.gold.time, lf.joint_centres_of(trial))
    ref = lf.gold_angles(trial.gold)
    attach = trial.truth.skeleton.attachments
    tilt = abs(
        np.arctan2(
            0.5 * (attach["r_shoulder"][0] + attach["l_shoulder"][0])
            - 0.5 * (attach["r_hip"][0] + attach["l_hip"][0]),
            0.5 * (attach["r_shoulder"][1] + attach["l_shoulder"][1]),
        )
    )
    for joint in ("r_hip", "l_hip"):
        err = np.rad2deg(np.abs(result.gold.angles[joint][:, :2] - ref[joint][:, :2]))
        assert np.nanmax(err) < np.rad2deg(tilt) + 0.5, (joint, np.nanmax(err))
        assert np.isnan(result.gold.angles[joint][:, 2]).all()
    for joint in ("r_knee", "l_knee"):
        np.testing.assert_allclose(
            result.gold.angles[joint][:, 0], np.abs(ref[joint][:, 0]), atol=1e-9
        )
    elbow = lf.gold_states(trial.gold)[:, 6]
    np.testing.assert_allclose(result.gold.angles["r_elbow"][:, 0], np.abs(elbow), atol=1e-9)
    assert not any(g.any() for g in result.glitches.values())


def test_joint_centres_mask_a_glitch(trial):
    centres = lf.joint_centres_of(trial)
    centres["r_knee"] = centres["r_knee"].copy()
    centres["r_knee"][40] += [0.0, 0.15, 0.0]  # the knee jumps 15 cm for one frame
    result = angles_from_joint_centres(trial.gold.time, centres)
    assert result.glitches["r_thigh"][40] and result.glitches["r_thigh"].sum() == 1
    assert np.isnan(result.gold.angles["r_hip"][40, :2]).all()
    assert np.isnan(result.gold.angles["r_knee"][40, 0])
    assert np.isfinite(result.gold.angles["l_knee"][40, 0])


def test_trc_joint_centres_round_trip(tmp_path, trial):
    centres = lf.joint_centres_of(trial)
    markers = {POSE2SIM_NAMES[k]: v for k, v in centres.items()}
    markers["RHeel"] = centres["r_foot"] + 0.05  # an extra marker is kept, not used
    path = tmp_path / "g.trc"
    lf.write_trc(path, trial.gold.time, markers)
    gold = read_trc_gold(path)
    expected = angles_from_joint_centres(trial.gold.time, centres).gold
    assert set(gold.angles) == set(expected.angles)
    for joint in expected.angles:
        np.testing.assert_allclose(gold.angles[joint], expected.angles[joint], atol=1e-6)
    np.testing.assert_allclose(gold.markers["RHeel"], markers["RHeel"], atol=1e-9)


def test_trc_without_the_trunk_centres_says_which(tmp_path, trial):
    centres = lf.joint_centres_of(trial)
    markers = {POSE2SIM_NAMES[k]: v for k, v in centres.items() if k != "l_hip"}
    path = tmp_path / "g.trc"
    lf.write_trc(path, trial.gold.time, markers)
    with pytest.raises(RecordingError, match="l_hip"):
        read_trc_gold(path)


def test_c3d_round_trip_written_by_ezc3d(tmp_path, trial):
    angles = lf.gold_angles(trial.gold)
    gold_in = replace(trial.gold, rotations={}, angles=angles, convention="plug-in-gait")
    markers = {"RASI": lf.joint_centres_of(trial)["r_hip"] + 0.1}
    path = tmp_path / "g.c3d"
    lf.write_c3d(path, gold_in, markers)
    gold = read_c3d_gold(path)
    assert gold.convention == "plug-in-gait"
    np.testing.assert_allclose(gold.time - gold.time[0], trial.gold.time - trial.gold.time[0])
    for joint, a in angles.items():
        # C3D stores float32: degrees to ~1e-5.
        np.testing.assert_allclose(gold.angles[joint], a, atol=1e-6, equal_nan=True)
    np.testing.assert_allclose(gold.markers["RASI"], markers["RASI"], atol=1e-6)
    assert "RHipAngles" not in gold.markers


def test_c3d_bad_file(tmp_path):
    path = tmp_path / "bad.c3d"
    path.write_bytes(b"not a c3d file at all")
    with pytest.raises(RecordingError, match="bad.c3d"):
        read_c3d_gold(path)
