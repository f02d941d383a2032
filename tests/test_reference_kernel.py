"""The benchmark's fused reference kernel is a working particle filter, not just a loop."""

import numpy as np

from jointbench.evaluation import reference_kernel as rk
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import Skeleton

# Axial rotations of a nearly straight upper arm or thigh are barely observable from
# positions (the paper's degeneracy): not asked of any filter.
AXIAL = [5, 9, 12, 16]


def test_reference_kernel_tracks_a_random_walk() -> None:
    skeleton = Skeleton.default()
    rng = np.random.default_rng(1)
    truth = np.cumsum(rng.normal(0, 0.01, (200, 19)), axis=0)
    obs = forward_kinematics(skeleton, truth) + rng.normal(0, 0.005, (200, 36))
    est = rk.run_reference(
        skeleton, truth[0], obs, np.full(19, 0.02), np.eye(36) * 0.005**2, 1024, rng
    )
    keep = np.setdiff1d(np.arange(19), AXIAL)
    err = np.sqrt(np.mean((est - truth)[:, keep] ** 2))
    hold = np.sqrt(np.mean((truth - truth[0])[:, keep] ** 2))
    assert np.all(np.isfinite(est))
    assert err < 0.5 * hold, (err, hold)


def test_reference_kernel_walk_is_the_tangent_random_walk() -> None:
    """With a flat likelihood (huge Σy) every particle is the start plus its own walk."""
    skeleton = Skeleton.default()
    rng = np.random.default_rng(2)
    start = rng.normal(0, 0.3, 19)
    obs = np.zeros((1, 36))
    est = rk.run_reference(skeleton, start, obs, np.zeros(19), np.eye(36) * 1e6, 8, rng)
    np.testing.assert_allclose(est[0], start, atol=1e-9)
