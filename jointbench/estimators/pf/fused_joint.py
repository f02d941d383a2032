"""The paper's filter's proposal and weighing without the layers between (issue 16, round 4).

``pf`` (joint sampling, the random walk trimmed by rejection in the attitude box, the
full-Σy Gaussian, :class:`~jointbench.estimators.pf.weighting.OnePass`) spent about as
much of a frame in the Python around its kernels as the reference kernel spends on the
whole frame. :class:`FusedJoint` runs the walk, its redraws, the likelihood and the sum
with the prior log-weights in one call of their two kernels
(:func:`jointbench.models.kernels.joint.walk_weigh`) and normalises in numpy as
``OnePass.weigh`` does: the same particles, weights, clamp count and random stream as
``Bootstrap.propose`` then ``OnePass.weigh``, bit for bit
(``tests/test_pf_frame_kernel.py``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from jointbench.estimators.motion import ParticleState
from jointbench.estimators.pf.backend import CompiledBox
from jointbench.estimators.pf.proposals import Bootstrap
from jointbench.estimators.pf.state import Cloud
from jointbench.estimators.pf.weighting import OnePass, Weighed

if TYPE_CHECKING:
    from jointbench.models.kernels.likelihood import Likelihood


@functools.cache
def _joint_kernels():
    """:mod:`jointbench.models.kernels.joint`, looked up once (numba compiles on use)."""
    from jointbench.models.kernels import joint

    return joint


class JointResult(NamedTuple):
    """A fused frame's proposal and weighing."""

    weighed: Weighed
    clamped: int


@dataclass(frozen=True)
class FusedJoint:
    """The whole-state walk and the full-Σy weighing in one call of their kernels.

    Attributes
    ----------
    proposal : Bootstrap
        With a ``fused_walk`` trimming on a :class:`CompiledBox` in the attitude space.
    log_likelihood : jointbench.models.kernels.likelihood.Likelihood
        The compiled full-Σy Gaussian (``WholeBodyGaussian.log_likelihood``).
    weighting : OnePass
    """

    proposal: Bootstrap
    log_likelihood: Likelihood
    weighting: OnePass
    #: ``(step_sd, lower, upper, redraws, clamp)``, computed once per run.
    _fixed: list = field(default_factory=list, compare=False, repr=False)

    def _arguments(self) -> tuple:
        if not self._fixed:
            trimming = self.proposal.trimming
            box = trimming.rom
            if not isinstance(box, CompiledBox):  # the facade builds this only then
                raise TypeError("FusedJoint needs the compiled attitude box")
            self._fixed.append(
                (
                    np.ascontiguousarray(self.proposal.noise_model.step_sd, dtype=np.float64),
                    np.ascontiguousarray(box.rom.lower, dtype=np.float64),
                    np.ascontiguousarray(box.rom.upper, dtype=np.float64),
                    int(trimming.redraws),
                    functools.partial(box.clamp, space=trimming.space),
                )
            )
        return self._fixed[0]

    def step(
        self, cloud: Cloud, rng: np.random.Generator, y: np.ndarray, mask: np.ndarray
    ) -> JointResult | None:
        """Propose and weigh an observed frame; None when the cloud carries velocities
        (the caller then takes the general path, which gives the same numbers)."""
        particles = cloud.particles
        if particles.velocities is not None:
            return None
        step_sd, lower, upper, redraws, clamp = self._arguments()
        thetas, clamped, unnormalised = _joint_kernels().walk_weigh(
            np.ascontiguousarray(particles.thetas, dtype=np.float64),
            np.ascontiguousarray(cloud.log_weights, dtype=np.float64),
            step_sd, lower, upper, redraws, rng, clamp,
            self.log_likelihood.kernel_arguments(y, mask),
        )  # fmt: skip
        proposed = cloud.with_particles(ParticleState(thetas))
        return JointResult(self.weighting.weighed(proposed, unnormalised), clamped)
