"""``pf-ffbsi``: the particle filter with forward filtering–backward simulation (offline).

:class:`FFBSiParticleFilter` is :class:`~jointbench.estimators.pf.facade.ParticleFilter`
(every hyperparameter, the same forward pass draw for draw) with its output stage
replaced by :class:`~jointbench.estimators.pf.ffbsi.BackwardSimulationSmoother`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, ClassVar

import numpy as np

from jointbench.estimators.base import Estimate
from jointbench.estimators.params import Doc, Interval, documented
from jointbench.estimators.pf.facade import ParticleFilter
from jointbench.estimators.pf.ffbsi import BackwardSimulationSmoother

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
            "Backward trajectories M drawn after the last frame; cost O(T · M · particles).\n"
            "Monte Carlo SD of a smoothed mean: posterior SD / sqrt(M)."
        ),
    ] = 64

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
        )
        self.components_ = dataclasses.replace(self.components_, smoother=smoother)

    def revisions(self) -> Mapping[int, Estimate]:
        """Every frame's smoothed estimate (new objects), with intervals if asked for."""
        return self.components_.smoother.smooth(self.interval_map_)
