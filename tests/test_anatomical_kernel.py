"""The compiled anatomical-angle map equals the scoring's scipy path (issue 16).

``metrics.anatomical_map`` (the compiled kernel of ``models/kernels/anatomical.py``, fed
each joint's convention by ``metrics.anatomical_frame``) against
``metrics.estimated_angles`` (scipy ``Rotation``, the one definition of each joint's
convention): random states, near-gimbal and near-pi rotations, tiny rotations, NaN rows.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from jointbench.evaluation.scoring import metrics
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF

JOINTS = tuple(metrics.SCORABLE_JOINTS)
SPHERICAL = tuple(j for j in JOINTS if JOINT_SLICES[j].stop - JOINT_SLICES[j].start == 3)
TOL = 1e-12


def _reference(states: np.ndarray, joints: tuple[str, ...] = JOINTS) -> np.ndarray:
    with warnings.catch_warnings():
        # scipy warns at gimbal lock (and sets the third angle to zero, as the kernel).
        warnings.simplefilter("ignore", UserWarning)
        return np.stack([metrics.estimated_angles(states, j) for j in joints], axis=1)


def _assert_close(got: np.ndarray, want: np.ndarray) -> None:
    assert got.shape == want.shape
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    ok = ~np.isnan(want)
    # Angles live in [-pi, pi): a value a rounding below pi may come out at -pi instead,
    # which is the same angle; compare on the circle.
    diff = rotations.wrap_angle(got[ok] - want[ok])
    assert np.abs(diff).max(initial=0.0) <= TOL


def _states_with(joint: str, rotvecs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random states whose ``joint`` attitude vector is each of ``rotvecs`` (M, 3)."""
    states = rng.normal(scale=0.5, size=(len(rotvecs), N_DOF))
    states[:, JOINT_SLICES[joint]] = rotvecs
    return states


def test_random_states_match_the_scipy_path():
    rng = np.random.default_rng(0)
    states = rng.normal(scale=1.5, size=(3000, N_DOF))
    _assert_close(metrics.anatomical_map(JOINTS)(states), _reference(states))


def test_a_subset_of_joints_in_any_order():
    joints = ("l_elbow", "r_knee", "l_hip")
    states = np.random.default_rng(1).normal(size=(200, N_DOF))
    _assert_close(metrics.anatomical_map(joints)(states), _reference(states, joints))


@pytest.mark.parametrize("joint", SPHERICAL)
@pytest.mark.parametrize("abduction", [np.pi / 2, -np.pi / 2])
@pytest.mark.parametrize("off", [0.0, 1e-12, -1e-9, 5e-8, -2e-7, 1e-6, 1e-4])
def test_near_gimbal_lock(joint, abduction, off):
    # The Z-X'-Y'' sequence locks when the middle (abduction) angle is +-90 deg: inside
    # scipy's 1e-7 the third angle is set to zero, just outside the others are
    # ill-conditioned. Both sides of the threshold, and exactly on the lock.
    rng = np.random.default_rng(2)
    angles = np.column_stack(
        [rng.uniform(-np.pi, np.pi, 20), np.full(20, abduction + off), rng.uniform(-3, 3, 20)]
    )
    rotvecs = rotations.log(metrics.rotations_from_angles(joint, angles))
    states = _states_with(joint, rotvecs, rng)
    _assert_close(metrics.anatomical_map(JOINTS)(states), _reference(states))


@pytest.mark.parametrize("joint", JOINTS)
def test_near_pi_tiny_and_zero_rotations(joint):
    rng = np.random.default_rng(3)
    sl = JOINT_SLICES[joint]
    width = sl.stop - sl.start
    axes = rng.normal(size=(12, width))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # Near pi (and past it: attitude vectors are not canonical), around scipy's 1e-3 rad
    # series switch, tiny and exactly zero.
    norms = np.array(
        [np.pi, np.pi - 1e-9, np.pi + 1e-9, 2 * np.pi - 1e-6, 1e-3, 1e-3 + 1e-12, 9.99e-4]
        + [1e-8, 1e-15, 0.0, 3 * np.pi, -np.pi]
    )
    states = rng.normal(scale=0.5, size=(12, N_DOF))
    states[:, sl] = axes * norms[:, None]
    _assert_close(metrics.anatomical_map(JOINTS)(states), _reference(states))


def test_non_finite_rows_are_nan_and_others_untouched():
    rng = np.random.default_rng(4)
    states = rng.normal(size=(6, N_DOF))
    states[1, 0] = np.nan  # a joint not scored: the whole row is still missing
    states[3, 12] = np.inf
    states[4] = np.nan
    got = metrics.anatomical_map(JOINTS)(states)
    assert np.isnan(got[[1, 3, 4]]).all()
    assert np.isfinite(got[[0, 2, 5]]).all()
    _assert_close(got, _reference(states))


def test_the_kernel_reads_the_convention_it_is_given():
    # A check that can fail: the right hip's frame used for the left hip gives the
    # right hip's signs, not the left's, so the kernel does take its convention from
    # metrics.anatomical_frame rather than carrying one of its own.
    from jointbench.models.kernels.anatomical import AnatomicalMap

    frame, signs = metrics.anatomical_frame("r_hip")
    wrong = AnatomicalMap(("l_hip",), frame[None], signs[None])
    states = np.random.default_rng(5).normal(size=(50, N_DOF))
    diff = rotations.wrap_angle(wrong(states) - _reference(states, ("l_hip",)))
    assert np.abs(diff[..., 1:]).max() > 0.1


def test_a_single_state_and_bad_shapes():
    imap = metrics.anatomical_map(("r_hip",))
    state = np.random.default_rng(6).normal(size=N_DOF)
    assert imap(state).shape == (1, 1, 3)
    with pytest.raises(ValueError, match="shape"):
        imap(np.zeros((3, 18)))
