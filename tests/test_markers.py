"""The marker model on hand-built marker sets whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.evaluation.data import markers as mk
from jointbench.models import rotations
from jointbench.models.skeleton import BONE_DIRECTIONS

X, Y, Z = np.eye(3)
MODEL = mk.MarkerModel(leg_length=0.90, asis_distance=0.24)
L_THIGH, L_SHANK, L_UPPER, L_FORE = 0.42, 0.40, 0.28, 0.25


def _pelvis_markers(tilt: float) -> dict[str, np.ndarray]:
    """ASIS/PSIS in trunk coordinates, the pelvis rotated by ``tilt`` about +z."""
    tilt_r = rotations.axis_angle(Z, np.array(tilt))
    local = {
        "LASI": np.array([0.06, 0.0, -0.12]),
        "RASI": np.array([0.06, 0.0, 0.12]),
        "LPSI": np.array([-0.10, 0.0, -0.045]),
        "RPSI": np.array([-0.10, 0.0, 0.045]),
    }
    return {k: tilt_r @ v for k, v in local.items()}


def build_markers(joints: dict[str, np.ndarray], lab: np.ndarray, tilt: float = 0.0):
    """Plug-in-Gait markers of a posture: joint rotations (T, 3, 3) and trunk-in-lab (T, 3, 3).

    Placed with the module's own definitions (knee marker on the flexion axis, THI in
    the thigh's coronal plane, ELB on the elbow axis...), from hip centres that the
    Davis regression gives for the pelvis markers.
    """
    t = len(lab)
    pelvis = _pelvis_markers(tilt)
    origin = 0.5 * (pelvis["LASI"] + pelvis["RASI"])
    lab_R_pelvis = rotations.axis_angle(Z, np.array(tilt))[None]
    r_hjc, l_hjc = (
        c[0] for c in mk.davis_hip_centres(origin[None], lab_R_pelvis, 0.90, 0.24, 0.007)
    )
    mid = 0.5 * (r_hjc + l_hjc)
    trunk = {  # trunk coordinates
        **pelvis,
        "CLAV": mid + [0.08, 0.45, 0.0],
        "C7": mid + [-0.08, 0.50, 0.0],
        "STRN": mid + [0.10, 0.30, 0.0],
        "T10": mid + [-0.10, 0.25, 0.0],
    }
    out = {k: np.broadcast_to(v, (t, 3)).copy() for k, v in trunk.items()}
    r = MODEL.marker_radius
    for s, p, hjc, lat in (("R", "r_", r_hjc, Z), ("L", "l_", l_hjc, -Z)):
        sjc = mid + [0.0, 0.50, 0.18 if s == "R" else -0.18]
        out[s + "SHO"] = np.broadcast_to(sjc + 0.17 * 0.36 * Y, (t, 3)).copy()
        upper = joints[p + "shoulder"]
        ejc = sjc + upper @ (BONE_DIRECTIONS[p + "upper_arm"] * L_UPPER)
        out[s + "ELB"] = ejc + upper @ (Y * (MODEL.elbow_width / 2 + r))
        fore = upper @ joints[p + "elbow"]
        wjc = ejc + fore @ (BONE_DIRECTIONS[p + "forearm"] * L_FORE)
        out[s + "WRA"] = wjc + fore @ (0.03 * X)
        out[s + "WRB"] = wjc - fore @ (0.03 * X)
        thigh = joints[p + "hip"]
        kjc = hjc + thigh @ (-Y * L_THIGH)
        out[s + "KNE"] = kjc + thigh @ (lat * (MODEL.knee_width / 2 + r))
        out[s + "THI"] = hjc + thigh @ (-0.5 * L_THIGH * Y + 0.08 * lat)
        shank = thigh @ joints[p + "knee"]
        ajc = kjc + shank @ (-Y * L_SHANK)
        out[s + "ANK"] = ajc + shank @ (lat * (MODEL.ankle_width / 2 + r))
        out[s + "TIB"] = kjc + shank @ (-0.5 * L_SHANK * Y + 0.07 * lat)
    shift = np.array([1.2, -0.4, 0.9])
    return {k: np.einsum("tij,tj->ti", lab, v) + shift for k, v in out.items()}


def _posture(rng: np.random.Generator, t: int) -> dict[str, np.ndarray]:
    def sph(scale: float) -> np.ndarray:
        return rotations.exp(rng.normal(scale=scale, size=(t, 3)))

    return {
        "r_shoulder": sph(0.6),
        "l_shoulder": sph(0.6),
        "r_hip": sph(0.5),
        "l_hip": sph(0.5),
        "r_elbow": rotations.axis_angle(Y, rng.uniform(0.1, 2.0, t)),
        "l_elbow": rotations.axis_angle(-Y, rng.uniform(0.1, 2.0, t)),
        "r_knee": rotations.axis_angle(-Z, rng.uniform(0.1, 2.0, t)),
        "l_knee": rotations.axis_angle(-Z, rng.uniform(0.1, 2.0, t)),
    }


def test_t_pose_gives_identity_for_every_joint() -> None:
    eye = np.broadcast_to(np.eye(3), (1, 3, 3))
    joints = {j: eye for j in mk.GOLD_JOINTS}
    kin = mk.marker_kinematics(
        build_markers(joints, rotations.exp(np.array([[0.3, -1.0, 0.2]]))), MODEL
    )
    for j in (*mk.GOLD_JOINTS, *mk.PELVIS_HIPS):
        # 1e-7: a straight arm puts the elbow solution at a double root (sqrt of rounding).
        np.testing.assert_allclose(kin.rotations[j], eye, atol=1e-7, err_msg=j)


def test_known_rotations_are_recovered_in_any_lab_frame() -> None:
    rng = np.random.default_rng(3)
    t = 20
    joints = _posture(rng, t)
    lab = rotations.exp(rng.normal(size=(t, 3)))
    kin = mk.marker_kinematics(build_markers(joints, lab), MODEL)
    for j in mk.GOLD_JOINTS:
        np.testing.assert_allclose(kin.rotations[j], joints[j], atol=1e-9, err_msg=j)
    assert not kin.missing.any()


def test_hip_flexion_of_known_angle_and_its_sign() -> None:
    """30 deg hip flexion (thigh forward) reads +30 deg with the model's sign rule."""
    eye = np.broadcast_to(np.eye(3), (1, 3, 3))
    joints = {j: eye for j in mk.GOLD_JOINTS}
    joints["r_hip"] = rotations.axis_angle(Z, np.array([np.deg2rad(30.0)]))
    kin = mk.marker_kinematics(build_markers(joints, eye), MODEL)
    thigh_dir = kin.centres["r_knee"][0] - kin.centres["r_hip"][0]
    assert thigh_dir[0] > 0.1  # the knee went forward
    angles = rotations.anatomical_angles(kin.rotations["r_hip"], "right")
    np.testing.assert_allclose(np.rad2deg(angles[0]), [30.0, 0.0, 0.0], atol=1e-9)


def test_pelvis_relative_hips_differ_by_the_pelvic_tilt() -> None:
    rng = np.random.default_rng(5)
    t, tilt = 6, np.deg2rad(-12.0)
    joints = _posture(rng, t)
    kin = mk.marker_kinematics(
        build_markers(joints, np.broadcast_to(np.eye(3), (t, 3, 3)), tilt), MODEL
    )
    pelvis_R_trunk = rotations.axis_angle(Z, np.array(-tilt))
    for side in ("r", "l"):
        np.testing.assert_allclose(
            kin.rotations[f"{side}_hip_pelvis"], pelvis_R_trunk @ joints[f"{side}_hip"], atol=1e-9
        )


def test_davis_hip_centre_at_the_published_place() -> None:
    """L = 900 mm, inter-ASIS 240 mm, 7 mm markers, level pelvis at the origin:
    C = 88.2 mm, ASIS-trochanter 67.36 mm, so the right hip centre is 46.7 mm posterior,
    96.8 mm inferior of the mid-ASIS and 78.0 mm right of the midline, 42.0 mm medial of
    the ASIS (hand computation)."""
    origin = np.zeros((1, 3))
    right, left = mk.davis_hip_centres(origin, np.eye(3)[None], 0.90, 0.24, 0.007)
    np.testing.assert_allclose(right[0] * 1000, [-46.75, -96.77, 78.05], atol=0.05)
    np.testing.assert_allclose(left[0] * 1000, [-46.75, -96.77, -78.05], atol=0.05)


def test_leg_length_from_markers_ignores_knee_flexion() -> None:
    rng = np.random.default_rng(1)
    t = 10
    joints = _posture(rng, t)
    joints["r_hip"] = joints["l_hip"] = np.broadcast_to(np.eye(3), (t, 3, 3))
    m = build_markers(joints, np.broadcast_to(np.eye(3), (t, 3, 3)))
    expected = np.mean(
        [
            np.linalg.norm(m[s + "ASI"][0] - m[s + "KNE"][0])
            + np.linalg.norm(m[s + "KNE"][0] - m[s + "ANK"][0])
            for s in "LR"
        ]
    )
    assert mk.leg_length_from_markers(m) == pytest.approx(expected, abs=1e-12)


def test_chord_centre_is_medial_and_at_the_offset() -> None:
    hip = np.array([[0.0, 0.0, 0.0]])
    kne = np.array([[0.0, -0.45, 0.057]])
    thi = np.array([[0.0, -0.22, 0.09]])
    j = mk.chord_centre(hip, kne, thi, 0.057)
    np.testing.assert_allclose(j, [[0.0, -0.45, 0.0]], atol=1e-12)


def test_gaps_short_filled_long_and_edge_missing() -> None:
    t = np.arange(200)
    truth = np.stack([np.sin(t / 20), np.cos(t / 30), 0.01 * t], axis=1)
    x = truth.copy()
    x[50:58] = np.nan  # 8 frames: filled
    x[100:115] = np.nan  # 15 frames: stays missing
    x[:3] = np.nan  # at the start: never extrapolated
    filled, missing = mk.fill_gaps(x, 10)
    np.testing.assert_allclose(filled[50:58], truth[50:58], atol=5e-3)  # 0.5 % of the amplitude
    assert missing[100:115].all() and missing[:3].all()
    assert missing.sum() == 18 and np.isnan(filled[missing]).all()


def test_missing_marker_makes_only_its_joints_missing() -> None:
    rng = np.random.default_rng(2)
    t = 40
    m = build_markers(_posture(rng, t), rotations.exp(rng.normal(size=(t, 3))))
    m["RANK"] = m["RANK"].copy()
    m["RANK"][10:30] = np.nan  # longer than the gap rule
    kin = mk.marker_kinematics(m, MODEL)
    assert np.isnan(kin.rotations["r_knee"][10:30]).all()
    assert np.isfinite(kin.rotations["r_knee"][:10]).all()
    assert np.isfinite(kin.rotations["l_knee"]).all() and np.isfinite(kin.rotations["r_hip"]).all()


def test_absent_marker_is_one_clear_error() -> None:
    m = build_markers({j: np.eye(3)[None] for j in mk.GOLD_JOINTS}, np.eye(3)[None])
    del m["LTIB"]
    with pytest.raises(mk.MarkerError, match="LTIB"):
        mk.marker_kinematics(m)
