"""Kinect v1 and v2 SDK skeleton exports as CSV: one row per frame, the SDK's own fields.

Neither SDK defines a file format (they are APIs); labs log the SDK's structures. This
reader takes the fields of those structures, one column each, named after the SDK's
joint enumeration (``KINECT_V1.joints`` = ``NUI_SKELETON_POSITION_INDEX``,
``KINECT_V2_SDK.joints`` = ``JointType``) and field. Columns, per joint ``J``:

``J_X``, ``J_Y``, ``J_Z``
    Position, **metres**, camera space (v1 ``SkeletonPoint``, v2 ``CameraSpacePoint``:
    right-handed, y up, z from the sensor towards the subject).
``J_TrackingState``
    0 not tracked, 1 inferred, 2 tracked (``NUI_SKELETON_POSITION_TRACKING_STATE``,
    ``TrackingState``). A position is tracked when its state is at least ``min_state``
    (default 1: inferred positions are used, as NITE's 0.5 confidence is).
Kinect v2: ``J_OrientationW``, ``J_OrientationX``, ``J_OrientationY``, ``J_OrientationZ``
    *Optional* (every joint or none): ``JointOrientation.Orientation``, the absolute
    orientation (camera space) of the bone from ``J``'s parent to ``J``.
Kinect v1: ``J_HierW``, ``J_HierX``, ``J_HierY``, ``J_HierZ``
    *Optional* (every joint or none): ``NUI_SKELETON_BONE_ORIENTATION.hierarchicalRotation
    .rotationQuaternion`` of the bone ending at ``J``, relative to its parent bone (the
    root ``HipCenter``'s relative to the camera). The reader composes them down the
    hierarchy (``KINECT_V1_PARENTS``) into absolute orientations:
    ``R_abs(J) = R_abs(parent(J)) @ R_hier(J)``.

Plus ``time_s`` (seconds). A zero quaternion, or one of an untracked joint, is missing.
Assumption, documented in docs/own-data.md: the column names above are this reader's,
not the SDK's (which has none); rename a logger's columns to them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.evaluation.data.readers._vendor import Columns, quaternions_to_matrices
from jointbench.types.recordings import RecordingError, SensorStream
from jointbench.types.sensors import KINECT_V1, KINECT_V1_PARENTS, KINECT_V2_SDK, SensorLayout

POSITION_FIELDS = ("X", "Y", "Z")
V2_ORIENTATION_FIELDS = ("OrientationW", "OrientationX", "OrientationY", "OrientationZ")
V1_ORIENTATION_FIELDS = ("HierW", "HierX", "HierY", "HierZ")


def read_kinect_v2_csv(
    path: str | Path, *, min_state: int = 1, checks: bool = True
) -> SensorStream:
    """Read a Kinect v2 SDK skeleton export (module docstring).

    Returns
    -------
    SensorStream
        Layout ``KINECT_V2_SDK``; positions (T, 25, 3) metres; orientations (T, 25, 3, 3)
        absolute, or None without orientation columns.
    """
    return _read(Path(path), KINECT_V2_SDK, V2_ORIENTATION_FIELDS, None, min_state, checks)


def read_kinect_v1_csv(
    path: str | Path, *, min_state: int = 1, checks: bool = True
) -> SensorStream:
    """Read a Kinect v1 SDK skeleton export (module docstring); hierarchical orientations
    are composed into absolute ones.

    Returns
    -------
    SensorStream
        Layout ``KINECT_V1``; positions (T, 20, 3) metres; orientations (T, 20, 3, 3)
        absolute, or None without orientation columns.
    """
    return _read(Path(path), KINECT_V1, V1_ORIENTATION_FIELDS, KINECT_V1_PARENTS, min_state, checks)


def _read(
    path: Path,
    layout: SensorLayout,
    orientation_fields: tuple[str, ...],
    parents: tuple[int, ...] | None,
    min_state: int,
    checks: bool,
) -> SensorStream:
    if min_state not in (1, 2):
        raise RecordingError(f"min_state must be 1 (inferred) or 2 (tracked), got {min_state}")
    cols = Columns(path)
    cols.require([f"{j}_{f}" for j in layout.joints for f in (*POSITION_FIELDS, "TrackingState")])
    with_orient = [j for j in layout.joints if cols.has(f"{j}_{orientation_fields[0]}")]
    if with_orient:
        cols.require([f"{j}_{f}" for j in layout.joints for f in orientation_fields])
    time = cols.time()
    n, nj = len(time), len(layout.joints)
    positions = np.full((n, nj, 3), np.nan)
    tracked = np.zeros((n, nj), bool)
    quats = np.full((n, nj, 4), np.nan)
    for j, joint in enumerate(layout.joints):
        xyz = np.stack([cols.get(f"{joint}_{f}") for f in POSITION_FIELDS], axis=-1)
        state = np.nan_to_num(cols.get(f"{joint}_TrackingState"), nan=0.0)
        ok = (state >= min_state) & np.isfinite(xyz).all(axis=-1)
        positions[ok, j] = xyz[ok]
        tracked[:, j] = ok
        if with_orient:
            q = np.stack([cols.get(f"{joint}_{f}") for f in orientation_fields], axis=-1)
            q[state < 1] = np.nan  # a joint the SDK did not see has no bone orientation
            quats[:, j] = q
    orientations = None
    if with_orient:
        orientations = quaternions_to_matrices(quats)
        if parents is not None:
            orientations = _compose(orientations, parents)
    stream = SensorStream(
        time=time, positions=positions, tracked=tracked, orientations=orientations, layout=layout
    )
    if checks:
        sanity.check_stream(stream, str(path))
    return stream


def _compose(hierarchical: np.ndarray, parents: tuple[int, ...]) -> np.ndarray:
    """Absolute orientations (T, J, 3, 3) from parent-relative ones, parents before children."""
    out = np.full_like(hierarchical, np.nan)
    for j, parent in enumerate(parents):
        # NaN propagates: a missing bone leaves every bone below it unknown.
        out[:, j] = hierarchical[:, j] if parent < 0 else out[:, parent] @ hierarchical[:, j]
    return out
