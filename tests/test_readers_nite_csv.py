"""The NITE stream and gold-standard CSV formats (docs/formats.md): read, write, reject."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.readers import (
    read_gold_csv,
    read_nite_csv,
    write_gold_csv,
    write_nite_csv,
)
from jointbench.types.recordings import GoldStandard, RecordingError, SensorStream
from jointbench.types.sensors import NITE

DATA = Path(__file__).parent / "data"
STREAM = DATA / "nite_small.csv"
GOLD = DATA / "gold_small.csv"


# --- reading the fixtures -----------------------------------------------------------


def test_stream_fixture_values_units_and_confidence() -> None:
    s = read_nite_csv(STREAM)
    assert s.layout is NITE
    assert s.positions.shape == (3, 15, 3) and s.orientations.shape == (3, 15, 3, 3)
    np.testing.assert_allclose(s.time, [0.0, 0.033, 0.067])
    j = NITE.index("RIGHT_HIP")  # joint 12: (1200, 1120, 2500) mm + frame
    np.testing.assert_allclose(s.positions[1, j], [1.201, 1.121, 2.501])
    knee = NITE.index("LEFT_KNEE")
    assert not s.tracked[1, knee] and np.all(np.isnan(s.positions[1, knee]))
    assert np.all(np.isnan(s.orientations[1, knee]))
    assert s.tracked[2, NITE.index("RIGHT_FOOT")]  # confidence 0.5 counts at the default
    hand = NITE.index("LEFT_HAND")
    assert np.all(np.isnan(s.orientations[:, hand]))  # NITE gives none: empty, conf 0
    torso = NITE.index("TORSO")
    np.testing.assert_allclose(
        s.orientations[2, torso], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12
    )
    np.testing.assert_allclose(s.orientations[0, torso], np.eye(3), atol=1e-12)


def test_min_confidence_makes_low_confidence_untracked() -> None:
    s = read_nite_csv(STREAM, min_confidence=0.75)
    foot = NITE.index("RIGHT_FOOT")
    assert not s.tracked[2, foot] and np.all(np.isnan(s.positions[2, foot]))
    assert s.tracked[1, foot]


def test_gold_fixture_angles_rotations_and_convention() -> None:
    g = read_gold_csv(GOLD)
    assert g.convention == "plug-in-gait"
    assert set(g.angles) == {"r_hip", "r_knee", "l_knee"} and set(g.rotations) == {"trunk"}
    np.testing.assert_allclose(np.rad2deg(g.angles["r_hip"][0]), [10, -5, 2])
    assert np.isnan(g.angles["r_hip"][1, 2])  # "nan" cell
    assert np.isnan(g.angles["l_knee"][1, 0])  # empty cell
    assert np.all(np.isnan(g.angles["r_knee"][:, 1:]))  # components not in the file
    # trunk_ry = 90 deg: rotation about body y.
    np.testing.assert_allclose(
        g.rotations["trunk"][1], [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12
    )
    assert np.all(np.isnan(g.rotations["trunk"][2]))


# --- round trips ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def synthetic_trial():
    artefacts = synthetic.SensorArtefacts(lost_rate_per_min=20.0)
    return synthetic.make_trial("side-hip", 5, duration=3.0, artefacts=artefacts)


def test_stream_round_trip(tmp_path: Path, synthetic_trial) -> None:
    stream = synthetic_trial.sensor
    assert not stream.tracked.all()  # the round trip covers lost joints
    path = tmp_path / "s.csv"
    write_nite_csv(path, stream)
    back = read_nite_csv(path)
    np.testing.assert_array_equal(back.tracked, stream.tracked)
    np.testing.assert_allclose(back.time, stream.time, atol=1e-9)
    np.testing.assert_allclose(back.positions, stream.positions, atol=1e-9)  # NaN == NaN
    np.testing.assert_allclose(back.orientations, stream.orientations, atol=1e-11)


def test_stream_round_trip_without_orientations(tmp_path: Path, synthetic_trial) -> None:
    s = synthetic_trial.sensor
    stream = SensorStream(s.time, s.positions, s.tracked, None, s.layout)
    write_nite_csv(tmp_path / "s.csv", stream)
    header = (tmp_path / "s.csv").read_text().splitlines()[2].split(",")
    assert len(header) == 1 + 4 * 15
    back = read_nite_csv(tmp_path / "s.csv")
    assert back.orientations is None
    np.testing.assert_allclose(back.positions, s.positions, atol=1e-9)


def test_gold_round_trip(tmp_path: Path, synthetic_trial) -> None:
    gold = synthetic_trial.gold
    write_gold_csv(tmp_path / "g.csv", gold)
    back = read_gold_csv(tmp_path / "g.csv")
    assert back.convention == gold.convention and back.joints == gold.joints
    for joint in gold.angles:
        np.testing.assert_allclose(back.angles[joint], gold.angles[joint], atol=1e-11)
    for joint in gold.rotations:
        np.testing.assert_allclose(back.rotations[joint], gold.rotations[joint], atol=1e-11)
    np.testing.assert_allclose(back.time, gold.time, atol=1e-9)


def test_gold_round_trip_keeps_missing_and_convention(tmp_path: Path) -> None:
    g = read_gold_csv(GOLD)
    write_gold_csv(tmp_path / "g.csv", g)
    back = read_gold_csv(tmp_path / "g.csv")
    assert back.convention == "plug-in-gait"
    for joint in g.angles:
        np.testing.assert_array_equal(np.isnan(back.angles[joint]), np.isnan(g.angles[joint]))


def test_writer_refuses_other_layouts(tmp_path: Path) -> None:
    from jointbench.types.sensors import KINECT_V2

    n = len(KINECT_V2.joints)
    stream = SensorStream(np.zeros(1), np.zeros((1, n, 3)), np.ones((1, n), bool), None, KINECT_V2)
    with pytest.raises(RecordingError, match="NITE layout"):
        write_nite_csv(tmp_path / "x.csv", stream)
    with pytest.raises(RecordingError, match="knee_x"):
        write_gold_csv(
            tmp_path / "g.csv", GoldStandard(np.zeros(1), angles={"knee_x": np.zeros((1, 3))})
        )


# --- errors: one RecordingError naming the file and the line or column -----------------


def _edit(tmp_path: Path, src: Path, line: int, new: str | None) -> Path:
    """A copy of ``src`` with 1-based ``line`` replaced (None: removed)."""
    lines = src.read_text().splitlines()
    if new is None:
        del lines[line - 1]
    else:
        lines[line - 1] = new
    out = tmp_path / src.name
    out.write_text("\n".join(lines) + "\n")
    return out


def _cells(src: Path, line: int) -> list[str]:
    return src.read_text().splitlines()[line - 1].split(",")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match=r"nope\.csv: no such file"):
        read_nite_csv(tmp_path / "nope.csv")
    with pytest.raises(RecordingError, match=r"nope\.csv: no such file"):
        read_gold_csv(tmp_path / "nope.csv")


def test_wrong_column_count_names_the_line(tmp_path: Path) -> None:
    path = _edit(tmp_path, STREAM, 5, ",".join(_cells(STREAM, 5)[:-1]))
    with pytest.raises(
        RecordingError, match=r"nite_small\.csv, line 5: 210 columns, the header has 211"
    ):
        read_nite_csv(path)


def test_non_numeric_cell_names_line_and_column(tmp_path: Path) -> None:
    cells = _cells(STREAM, 4)
    cells[16] = "1.2.3"  # column 17: NECK_y_mm
    path = _edit(tmp_path, STREAM, 4, ",".join(cells))
    with pytest.raises(RecordingError, match=r"line 4, column 17 \(NECK_y_mm\): '1\.2\.3'"):
        read_nite_csv(path)
    cells[16] = "inf"
    path = _edit(tmp_path, STREAM, 4, ",".join(cells))
    with pytest.raises(RecordingError, match=r"line 4, column 17"):
        read_nite_csv(path)


def test_non_increasing_time_names_the_line(tmp_path: Path) -> None:
    cells = _cells(STREAM, 6)
    cells[0] = "0.033"  # same as the previous row
    path = _edit(tmp_path, STREAM, 6, ",".join(cells))
    with pytest.raises(RecordingError, match=r"line 6: time 0\.033 s does not increase"):
        read_nite_csv(path)
    path = _edit(tmp_path, GOLD, 6, "0.005,12,-6,2.5,32,6,,,")
    with pytest.raises(RecordingError, match=r"gold_small\.csv, line 6: time 0\.005 s"):
        read_gold_csv(path)


def test_missing_time_names_the_line(tmp_path: Path) -> None:
    path = _edit(tmp_path, GOLD, 4, ",10,-5,2,30,5,0,0,0")
    with pytest.raises(RecordingError, match=r"line 4: time is missing"):
        read_gold_csv(path)


def test_unknown_joint_names_the_column(tmp_path: Path) -> None:
    header = _cells(STREAM, 3)
    header[16] = "LEFT_ANKLE_x_mm"
    path = _edit(tmp_path, STREAM, 3, ",".join(header))
    with pytest.raises(
        RecordingError, match=r"header column 17: unknown joint in 'LEFT_ANKLE_x_mm'"
    ):
        read_nite_csv(path)
    path = _edit(tmp_path, GOLD, 3, _edit_header(GOLD, 5, "r_ankle_flexion_deg"))
    with pytest.raises(
        RecordingError, match=r"header column 6: unknown joint in 'r_ankle_flexion_deg'"
    ):
        read_gold_csv(path)


def _edit_header(src: Path, index: int, name: str) -> str:
    header = _cells(src, 3)
    header[index] = name
    return ",".join(header)


def test_unknown_field_and_duplicate_column(tmp_path: Path) -> None:
    path = _edit(tmp_path, STREAM, 3, _edit_header(STREAM, 1, "HEAD_w_mm"))
    with pytest.raises(RecordingError, match=r"column 2: unknown field in 'HEAD_w_mm'; HEAD has"):
        read_nite_csv(path)
    path = _edit(tmp_path, STREAM, 3, _edit_header(STREAM, 2, "HEAD_x_mm"))
    with pytest.raises(RecordingError, match=r"column 3: duplicate column 'HEAD_x_mm'"):
        read_nite_csv(path)


def test_missing_and_partial_columns(tmp_path: Path) -> None:
    # Without any RIGHT_FOOT columns.
    lines = STREAM.read_text().splitlines()
    keep = [k for k, name in enumerate(lines[2].split(",")) if not name.startswith("RIGHT_FOOT")]
    cut = lines[:2] + [",".join(np.array(line.split(","))[keep]) for line in lines[2:]]
    (tmp_path / "cut.csv").write_text("\n".join(cut) + "\n")
    with pytest.raises(RecordingError, match=r"cut\.csv: missing column\(s\) RIGHT_FOOT_x_mm"):
        read_nite_csv(tmp_path / "cut.csv")
    # Orientation columns for some joints only.
    keep = [
        k
        for k, name in enumerate(lines[2].split(","))
        if not (name.startswith("HEAD_r") or name == "HEAD_ori_conf")
    ]
    cut = lines[:2] + [",".join(np.array(line.split(","))[keep]) for line in lines[2:]]
    (tmp_path / "cut.csv").write_text("\n".join(cut) + "\n")
    with pytest.raises(RecordingError, match=r"every joint or none; missing HEAD_r11"):
        read_nite_csv(tmp_path / "cut.csv")
    path = _edit(tmp_path, GOLD, 3, _edit_header(GOLD, 8, "r_hip_rz_deg"))
    with pytest.raises(
        RecordingError,
        match=r"rotation vector of trunk needs all of .*got \[.trunk_rx_deg., .trunk_ry_deg.\]",
    ):
        read_gold_csv(path)


def test_orientation_that_is_not_a_rotation(tmp_path: Path) -> None:
    cells = _cells(STREAM, 4)
    cells[5:14] = "2,0,0,0,1,0,0,0,1".split(",")  # HEAD's matrix, a scaling
    path = _edit(tmp_path, STREAM, 4, ",".join(cells))
    with pytest.raises(RecordingError, match=r"line 4: orientation of HEAD is not a rotation"):
        read_nite_csv(path)


def test_unknown_convention_and_empty_files(tmp_path: Path) -> None:
    path = _edit(tmp_path, GOLD, 2, "# convention: isb-2002")
    with pytest.raises(RecordingError, match=r"line 2: unknown convention 'isb-2002'"):
        read_gold_csv(path)
    (tmp_path / "empty.csv").write_text("# only a comment\n")
    with pytest.raises(RecordingError, match=r"empty\.csv: no header line"):
        read_nite_csv(tmp_path / "empty.csv")
    (tmp_path / "head.csv").write_text("time_s,r_knee_flexion_deg\n")
    with pytest.raises(RecordingError, match=r"head\.csv: no data rows"):
        read_gold_csv(tmp_path / "head.csv")
    (tmp_path / "notime.csv").write_text("r_knee_flexion_deg\n3\n")
    with pytest.raises(RecordingError, match=r"no 'time_s' column"):
        read_gold_csv(tmp_path / "notime.csv")


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.text(alphabet="0123456789.,-eE nai#:_rtimes\n", max_size=40),
        min_size=0,
        max_size=6,
    )
)
def test_any_text_is_read_or_rejected_cleanly(tmp_path_factory, lines: list[str]) -> None:
    """Whatever a file holds, the readers return or raise RecordingError, nothing else."""
    path = tmp_path_factory.mktemp("fuzz") / "f.csv"
    path.write_text("time_s,r_knee_flexion_deg\n" + "\n".join(lines))
    try:
        read_gold_csv(path)
    except RecordingError as err:
        assert "f.csv" in str(err)
    path.write_text("\n".join(lines))
    try:
        read_nite_csv(path)
    except RecordingError as err:
        assert "f.csv" in str(err)
