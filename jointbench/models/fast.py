"""The compiled kernels' public API under its former name (kept for other branches' imports).

The kernels live in :mod:`jointbench.models.kernels`, split by family; nothing in this
repository imports this module (``tests/test_fast_kernels.py`` checks it).
"""

from jointbench.models.kernels.kinematics import forward_kinematics
from jointbench.models.kernels.likelihood import Likelihood, log_likelihood
from jointbench.models.kernels.manifold import (
    difference,
    integrate,
    random_walk,
    tangent_covariance,
    weighted_mean,
    within_box,
)
from jointbench.models.kernels.matrices import log_matrices, twist_angles
from jointbench.models.kernels.pose import clamp_box, pose_jacobian

__all__ = [
    "Likelihood",
    "clamp_box",
    "difference",
    "forward_kinematics",
    "integrate",
    "log_likelihood",
    "log_matrices",
    "pose_jacobian",
    "random_walk",
    "tangent_covariance",
    "twist_angles",
    "weighted_mean",
    "within_box",
]
