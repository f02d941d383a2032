"""``pf-ffbsi``: the particle filter with forward filtering–backward simulation (offline).

:class:`FFBSiParticleFilter` is :class:`~jointbench.estimators.pf.facade.ParticleFilter`
(every hyperparameter, the same forward pass draw for draw) with its output stage
replaced by :class:`~jointbench.estimators.pf.ffbsi.BackwardSimulationSmoother`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal

import numpy as np

from jointbench.estimators.base import Estimate, Frame
from jointbench.estimators.params import AppliesWhen, Doc, Interval, documented
from jointbench.estimators.pf.facade import ParticleFilter
from jointbench.estimators.pf.ffbsi import (
    ACCEPTED_KEY,
    DISTINCT_KEY,
    BackwardSimulationSmoother,
    joint_block_starts,
)

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration
    from jointbench.models.skeleton import Skeleton


def _smoothing_rng(rng: np.random.Generator) -> np.random.Generator:
    """A generator for the backward pass that leaves ``rng``'s stream untouched.

    Spawned from ``rng``'s seed sequence (the run's seed decides it, and the forward
    pass draws exactly what the filter alone would); a generator without one (built
    from a bare bit generator state) gives one draw of its stream as the seed instead.
    """
    try:
        return rng.spawn(1)[0]
    except (TypeError, ValueError, AttributeError):
        return np.random.default_rng(int(rng.integers(2**63)))


@documented
@dataclass(kw_only=True)
class FFBSiParticleFilter(ParticleFilter):
    """The particle filter smoothed by forward filtering–backward simulation (offline).

    Godsill, Doucet & West (2004), "Monte Carlo smoothing for nonlinear time series",
    JASA 99(465). The forward pass is :class:`ParticleFilter` with the same
    hyperparameters (and, for one seed, the same draws). Every frame's weighted
    particles are kept; after the last frame ``trajectories`` paths are drawn backwards
    through the random walk's transition density on the joint-attitude manifold
    (:mod:`jointbench.estimators.pf.ffbsi`). Each frame's estimate is then the manifold
    mean of the paths, its covariance their tangent covariance, and its 90% intervals
    the equal-weight quantiles of the paths' anatomical angles.

    In 19 dimensions the exact backward kernel ``w_t^i f(x̃_{t+1} | x_t^i)`` is dominated
    by one particle (the draw's own ancestor, a step away, against particles spread
    over the posterior): the paths collapse onto a few particles, as the ancestry does.
    ``backward_blocks = "joints"`` draws each joint's particle on its own (the random
    walk's density factorises over joints), which keeps the paths diverse at the cost of
    a bias; the diagnostics' ``backward_distinct`` says how many particles the paths go
    through at each frame (NaN in the streamed estimates, which precede the pass).

    ``backward = "mcmc"`` replaces the exact backward draw (``O(K · particles)``
    transition densities a frame, with K <= M the distinct particles the paths pass
    through at the next frame: computed once per distinct target) by the MCMC backward
    kernel of Bunch & Godsill (2013) and Dau & Chopin (2022): each path's particle
    starts at the forward genealogy's ancestor and takes ``mcmc_steps``
    Metropolis–Hastings steps proposing from the filtering weights
    (``O(M · mcmc_steps)``). Its target is the same; the diagnostics add
    ``backward_accepted`` (the fraction of accepted moves at the frame).

    **Offline** (``online = False``): the estimates streamed by
    :func:`jointbench.estimators.base.stream` are the filter's;
    :func:`jointbench.estimators.base.run` puts the smoothed ones (new objects, from
    :meth:`revisions`) in their place. Diagnostics stay the filter's.

    Needs ``motion = "random-walk"`` (the constant-velocity model's transition is over
    postures and velocities) and ``smoothing_lag = 0`` (one smoother at a time).
    Memory: T × particles × 19 floats (19 MB for 240 frames of 512 particles).

    {parameters}
    """

    name: ClassVar[str] = "pf-ffbsi"
    online: ClassVar[bool] = False

    trajectories: Annotated[
        int,
        Interval(1, None, integer=True),
        Doc(
            "Backward trajectories M drawn after the last frame; cost O(T · K · particles)\n"
            "for K <= M distinct particles the paths pass through a frame.\n"
            "Monte Carlo SD of a smoothed mean: posterior SD / sqrt(M)."
        ),
    ] = 64
    backward_blocks: Annotated[
        Literal["state", "joints"],
        Doc(
            "Backward kernel over the whole state (Godsill et al. 2004, exact) or joint by\n"
            "joint (Finke & Singh 2017, blocked: biased, but its weights do not degenerate\n"
            "with the 19 dimensions)."
        ),
    ] = "state"
    backward: Annotated[
        Literal["exact", "mcmc"],
        Doc(
            "Backward kernel: the exact draw over all particles (Godsill et al. 2004,\n"
            "O(K · particles) a frame) or the MCMC one (Bunch & Godsill 2013; Dau & Chopin\n"
            "2022: from the ancestor, mcmc_steps MH steps proposing from the filter's\n"
            "weights; the same target, O(M · mcmc_steps) a frame)."
        ),
    ] = "exact"
    mcmc_steps: Annotated[
        int,
        Interval(1, None, integer=True),
        AppliesWhen("backward", ("mcmc",)),
        Doc("Metropolis–Hastings steps per path and frame of the MCMC backward kernel."),
    ] = 2

    def check_params(self) -> None:
        """As :meth:`ParticleFilter.check_params`, and the smoother's own constraints."""
        super().check_params()
        if self.motion != "random-walk":
            raise ValueError(
                f"motion={self.motion!r}: pf-ffbsi needs motion='random-walk' (its transition "
                "density is the random walk's)"
            )
        if self.smoothing_lag != 0:
            raise ValueError(
                f"smoothing_lag={self.smoothing_lag} does not apply to pf-ffbsi (it smooths "
                "by backward simulation; leave smoothing_lag at 0)"
            )
        if self.backward == "mcmc" and self.backward_blocks != "state":
            raise ValueError(
                f"backward='mcmc' with backward_blocks={self.backward_blocks!r}: the MCMC "
                "backward kernel moves whole states (use backward_blocks='state')"
            )

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        # The smoother's generator first: spawning leaves ``rng``'s stream as it was,
        # so the forward pass below draws what ParticleFilter's does.
        smoothing_rng = _smoothing_rng(rng)
        super().reset(model, calibration, noise_model, rng)
        if self.step_scale != 1.0 or self.obs_scale != 1.0:
            noise_model = noise_model.scaled(self.step_scale, self.obs_scale)
        backend = self.components_.backend
        smoother = BackwardSimulationSmoother(
            self.trajectories,
            noise_model.step_sd,
            backend.weighted_mean,
            backend.tangent_covariance if self.covariance else None,
            smoothing_rng,
            compiled=backend.compiled,
            block_starts=joint_block_starts() if self.backward_blocks == "joints" else None,
            mcmc_steps=self.mcmc_steps if self.backward == "mcmc" else 0,
        )
        self.components_ = dataclasses.replace(self.components_, smoother=smoother)

    def step(self, frame: Frame) -> Estimate:
        estimate = super().step(frame)
        # The same diagnostics keys as the revisions: unknown until the backward pass.
        unknown = {DISTINCT_KEY: float("nan")}
        if self.backward == "mcmc":
            unknown[ACCEPTED_KEY] = float("nan")
        return dataclasses.replace(estimate, diagnostics={**estimate.diagnostics, **unknown})

    def revisions(self) -> Mapping[int, Estimate]:
        """Every frame's smoothed estimate (new objects), with intervals if asked for."""
        return self.components_.smoother.smooth(self.interval_map_)
