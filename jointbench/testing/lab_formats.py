"""Test helpers: a synthetic trial written in each vendor's format (issue 14).

Each ``write_*`` takes a NITE-layout stream (the synthetic generator's) and writes the
file a lab would have from that tracker, following the vendor's published fields (see
each reader's docstring); ``to_layout`` is the same conversion in memory, so a test can
compare a file read back with the stream it was written from.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from jointbench.evaluation.data.readers._vendor import matrices_to_quaternions
from jointbench.evaluation.data.readers.kinect_sdk_csv import (
    V1_ORIENTATION_FIELDS,
    V2_ORIENTATION_FIELDS,
)
from jointbench.evaluation.data.readers.mediapipe import LANDMARKS
from jointbench.evaluation.scoring import metrics
from jointbench.models import kinematics, rotations
from jointbench.types.layout import MODEL_POINTS, POINTS, SEGMENT_NAMES
from jointbench.types.recordings import GoldStandard, SensorStream, Trial
from jointbench.types.sensors import (
    AZURE_KINECT,
    KINECT_V1,
    KINECT_V1_PARENTS,
    KINECT_V2_SDK,
    MEDIAPIPE_POSE,
    NITE,
    SensorLayout,
)

#: Camera frame of Azure Kinect and MediaPipe (x right, y down, z away from the camera)
#: from NITE's (x to the camera's left, y up, z away): a half turn about z.
HALF_TURN_Z = np.diag([-1.0, -1.0, 1.0])


def to_layout(stream: SensorStream, layout: SensorLayout, frame: np.ndarray | None = None):
    """The NITE stream's model points and segment orientations in another layout.

    Joints that map to no model point are untracked (NaN); a segment orientation moves
    to the joint the new layout names for that segment. ``frame`` (3x3) rotates
    positions and orientations into another camera frame. MediaPipe's ``TORSO`` is the
    mean of shoulders and hips, as its reader computes.
    """
    frame = np.eye(3) if frame is None else frame
    t, nj = len(stream.time), len(layout.joints)
    pos = np.full((t, nj, 3), np.nan)
    tracked = np.zeros((t, nj), bool)
    for point in MODEL_POINTS:
        src, dst = NITE.index(NITE.model_points[point]), layout.index(layout.model_points[point])
        pos[:, dst] = stream.positions[:, src] @ frame.T
        tracked[:, dst] = stream.tracked[:, src]
    if layout is MEDIAPIPE_POSE:
        idx = [
            layout.index(k) for k in ("left_shoulder", "right_shoulder", "left_hip", "right_hip")
        ]
        ok = tracked[:, idx].all(axis=1)
        torso = layout.index("TORSO")
        pos[:, torso] = np.nan
        pos[ok, torso] = pos[ok][:, idx].mean(axis=1)
        tracked[:, torso] = ok
    pos[~tracked] = np.nan
    orient = None
    if stream.orientations is not None and layout.segment_joints:
        orient = np.full((t, nj, 3, 3), np.nan)
        for seg in SEGMENT_NAMES:
            src = NITE.index(NITE.segment_joints[seg])
            dst = layout.index(layout.segment_joints[seg])
            orient[:, dst] = frame @ stream.orientations[:, src]
    return SensorStream(
        time=stream.time, positions=pos, tracked=tracked, orientations=orient, layout=layout
    )


def _csv(path: Path, header: list[str], columns: list[np.ndarray]) -> None:
    data = np.column_stack(columns)
    lines = [",".join(header)]
    for row in data:
        lines.append(",".join("" if not np.isfinite(v) else f"{v:.10g}" for v in row))
    path.write_text("\n".join(lines) + "\n")


def write_kinect_v2_csv(path: Path, stream: SensorStream) -> SensorStream:
    """Kinect v2 SDK CSV (CameraSpacePoint metres, TrackingState, absolute quaternions)."""
    s = to_layout(stream, KINECT_V2_SDK)
    header, cols = ["time_s"], [s.time]
    quats = matrices_to_quaternions(s.orientations) if s.orientations is not None else None
    for j, joint in enumerate(KINECT_V2_SDK.joints):
        header += [f"{joint}_{f}" for f in ("X", "Y", "Z", "TrackingState")]
        # A joint that carries a segment's orientation (SpineShoulder) but no model point
        # is "inferred", with empty position cells.
        oriented = np.isfinite(quats[:, j]).all(axis=-1) if quats is not None else False
        state = np.where(s.tracked[:, j], 2.0, np.where(oriented, 1.0, 0.0))
        cols += [s.positions[:, j, k] for k in range(3)] + [state]
        if quats is not None:
            header += [f"{joint}_{f}" for f in V2_ORIENTATION_FIELDS]
            q = np.where(np.isfinite(quats[:, j]), quats[:, j], 0.0)  # the SDK writes zeros
            cols += [q[:, k] for k in range(4)]
    _csv(path, header, cols)
    return s


def write_kinect_v1_csv(path: Path, stream: SensorStream) -> SensorStream:
    """Kinect v1 SDK CSV with hierarchical bone quaternions (relative to the parent bone).

    Bones without an orientation of their own (HipCenter, Spine, Head, hands, feet) get
    the identity as absolute orientation so that their children can be expressed.
    """
    s = to_layout(stream, KINECT_V1)
    t, nj = len(s.time), len(KINECT_V1.joints)
    absolute = np.tile(np.eye(3), (t, nj, 1, 1))
    if s.orientations is not None:
        given = np.isfinite(s.orientations).all(axis=(-2, -1))
        absolute[given] = s.orientations[given]
    hier = np.empty_like(absolute)
    for j, parent in enumerate(KINECT_V1_PARENTS):
        hier[:, j] = absolute[:, j] if parent < 0 else (
            np.swapaxes(absolute[:, parent], -1, -2) @ absolute[:, j]
        )  # fmt: skip
    quats = matrices_to_quaternions(hier)
    header, cols = ["time_s"], [s.time]
    for j, joint in enumerate(KINECT_V1.joints):
        # Every joint is "tracked" for the orientations' sake; positions of unmapped
        # joints stay empty, which the reader reads as missing.
        header += [f"{joint}_{f}" for f in ("X", "Y", "Z", "TrackingState")]
        state = np.where(s.tracked[:, j], 2.0, 1.0)
        cols += [s.positions[:, j, k] for k in range(3)] + [state]
        if s.orientations is not None:
            header += [f"{joint}_{f}" for f in V1_ORIENTATION_FIELDS]
            cols += [quats[:, j, k] for k in range(4)]
    _csv(path, header, cols)
    # What the reader should give back: absolute orientations at the mapped joints.
    return s


def write_azure_json(path: Path, stream: SensorStream, t0_usec: int = 1_000_000) -> SensorStream:
    """An Azure Kinect offline-processor JSON (mm, depth camera frame, wxyz quaternions)."""
    s = to_layout(stream, AZURE_KINECT, HALF_TURN_Z)
    # Azure writes every joint of a tracked body: unmapped joints sit on the pelvis.
    pos = s.positions.copy()
    trunk = AZURE_KINECT.index("SPINE_NAVEL")
    for j in range(len(AZURE_KINECT.joints)):
        if not np.isfinite(pos[:, j]).all():
            pos[:, j] = pos[:, trunk]
    orient = s.orientations
    quats = matrices_to_quaternions(orient)
    quats = np.where(np.isfinite(quats), quats, np.array([1.0, 0.0, 0.0, 0.0]))
    frames = [
        {
            "frame_id": i,
            "timestamp_usec": int(round(t0_usec + 1e6 * t)),
            "num_bodies": 1,
            "bodies": [
                {
                    "body_id": 1,
                    "joint_positions": (pos[i] * 1000.0).tolist(),
                    "joint_orientations": quats[i].tolist(),
                }
            ],
        }
        for i, t in enumerate(s.time)
    ]
    doc = {
        "k4abt_sdk_version": "1.1.2",
        "source_file": "synthetic.mkv",
        "joint_names": list(AZURE_KINECT.joints),
        "bone_list": [],
        "frames": frames,
    }
    path.write_text(json.dumps(doc))
    full = np.isfinite(quats).all(axis=-1)
    return SensorStream(
        time=np.round(t0_usec + 1e6 * s.time) * 1e-6,
        positions=pos,
        tracked=np.isfinite(pos).all(axis=-1) & full,
        orientations=orient,
        layout=AZURE_KINECT,
    )


def write_mediapipe_csv(path: Path, stream: SensorStream) -> SensorStream:
    """BlazePose world landmarks CSV: metres, origin mid-hips, image axes, visibility."""
    s = to_layout(stream, MEDIAPIPE_POSE, HALF_TURN_Z)
    hips = [MEDIAPIPE_POSE.index("left_hip"), MEDIAPIPE_POSE.index("right_hip")]
    origin = s.positions[:, hips].mean(axis=1, keepdims=True)
    origin = np.where(np.isfinite(origin), origin, 0.0)
    pos = s.positions - origin
    header, cols = ["time_s"], [s.time]
    for lm in LANDMARKS:
        j = MEDIAPIPE_POSE.index(lm)
        header += [f"{lm}_{f}" for f in ("x", "y", "z", "visibility")]
        cols += [pos[:, j, k] for k in range(3)] + [np.where(s.tracked[:, j], 0.99, 0.1)]
    _csv(path, header, cols)
    return SensorStream(
        time=s.time, positions=pos, tracked=s.tracked, orientations=None, layout=MEDIAPIPE_POSE
    )


# --- gold standards --------------------------------------------------------------------


def write_mot(path: Path, gold: GoldStandard, angles: dict[str, np.ndarray]) -> None:
    """An OpenSim .mot of hip (3), knee and elbow (flexion) angles, degrees."""
    from jointbench.evaluation.data.readers.opensim import MOT_ANGLES

    names, cols = ["time"], [gold.time]
    for name, (joint, comp) in MOT_ANGLES.items():
        if joint in angles:
            names.append(name)
            cols.append(np.rad2deg(angles[joint][:, comp]))
    data = np.column_stack(cols)
    header = ["synthetic", "version=1", f"nRows={len(data)}", f"nColumns={len(names)}",
              "inDegrees=yes", "endheader", "\t".join(names)]  # fmt: skip
    body = ["\t".join(f"{v:.10f}" for v in row) for row in data]
    path.write_text("\n".join(header + body) + "\n")


def write_trc(path: Path, time: np.ndarray, markers: dict[str, np.ndarray]) -> None:
    """An OpenSim .trc in millimetres (markers (T, 3) in metres)."""
    names = list(markers)
    lines = [
        f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame"
        "\tOrigNumFrames",
        f"100\t100\t{len(time)}\t{len(names)}\tmm\t100\t1\t{len(time)}",
        "Frame#\tTime\t" + "\t\t\t".join(names) + "\t\t",
        "\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(len(names))),
        "",
    ]
    for i, t in enumerate(time):
        cells = [str(i + 1), f"{t:.6f}"]
        for name in names:
            cells += ["" if not np.isfinite(v) else f"{v * 1000:.6f}" for v in markers[name][i]]
        lines.append("\t".join(cells))
    path.write_text("\n".join(lines) + "\n")


def write_c3d(path: Path, gold: GoldStandard, markers: dict[str, np.ndarray] | None = None):
    """A C3D with Plug-in-Gait angle outputs (degrees) and optional markers (metres -> mm)."""
    import ezc3d

    from jointbench.evaluation.data.readers.c3d import PIG_ANGLES

    rate = 1.0 / float(np.median(np.diff(gold.time)))
    labels, blocks = [], []
    for label, joint in PIG_ANGLES.items():
        if joint in gold.angles:
            labels.append(label)
            blocks.append(np.rad2deg(gold.angles[joint]))
    angle_labels = list(labels)
    for name, xyz in (markers or {}).items():
        labels.append(name)
        blocks.append(xyz * 1000.0)
    points = np.ones((4, len(labels), len(gold.time)))
    for k, b in enumerate(blocks):
        points[:3, k, :] = b.T
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = tuple(labels)
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c.add_parameter("POINT", "ANGLES", angle_labels)
    c["data"]["points"] = points
    c.write(str(path))


def gold_states(gold: GoldStandard) -> np.ndarray:
    """States (Tg, 19) at the gold samples from a synthetic gold's full rotations."""
    from jointbench.types.layout import JOINT_SLICES, JOINTS

    states = np.zeros((len(gold.time), 19))
    for joint, ndof in JOINTS:
        r = gold.rotations[joint]
        if ndof == 3:
            states[:, JOINT_SLICES[joint]] = rotations.log(r)
        else:
            states[:, JOINT_SLICES[joint].start] = rotations.revolute_angle(joint, r)
    return states


def gold_angles(gold: GoldStandard) -> dict[str, np.ndarray]:
    """The gold standard's anatomical angles (T, 3) of the paper's joints, radians."""
    return {j: metrics.joint_angles(j, gold.rotations[j]) for j in metrics.DEFAULT_JOINTS}


def joint_centres_of(trial: Trial) -> dict[str, np.ndarray]:
    """Joint centres (Tg, 3) of the gold standard's own motion, metres, OpenSim-like frame."""
    states = gold_states(trial.gold)
    pts = kinematics.forward_kinematics(trial.truth.skeleton, states).reshape(len(states), 12, 3)
    return {name: pts[:, i] + [0.5, 1.0, 0.2] for i, name in enumerate(POINTS)}
