"""``ukf-rts``: the unscented Rauch–Tung–Striebel smoother on the joint-attitude manifold.

filterpy's ``UnscentedKalmanFilter.rts_smoother`` (Särkkä 2008, "Unscented
Rauch–Tung–Striebel smoother", IEEE TAC 53(3)) honours the UKF's hooks in most of its
steps: the sigma points come from ``points_fn`` (so through ``state_add``), the predicted
mean and covariance from the unscented transform with ``x_mean_fn`` and ``residual_x``,
and the cross covariance from ``residual_x``. Two lines do not (filterpy 1.4.5):

* the smoothed mean is ``xs[k] += K @ residual_x(xs[k+1], xb)``: a Euclidean ``+`` on
  the state, where the manifold needs ``state_add(xs[k], K @ ...)`` (on the 3-DOF joints
  adding a tangent step to a rotation vector is not composing the rotations);
* the process noise is always ``self.Q`` (its ``Qs`` argument is never read).

:func:`rts_smooth` is filterpy's loop with the mean update through ``state_add`` (every
other line is filterpy's, through the same hooks); on a Euclidean model (``state_add =
np.add``) it is filterpy's smoother, which the tests check to 1e-9. As in filterpy, the
covariance update ``P_k + K (P_{k+1}^s - P⁻_{k+1}) Kᵀ`` mixes the tangent spaces at
``xs[k+1]`` and at the prediction ``xb`` without transporting one to the other: a
second-order approximation in the smoothing correction. The smoothed state is projected
onto the ranges of motion, as the filter's after each update.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, ClassVar, NamedTuple

import numpy as np

from jointbench.estimators.base import Estimate, Frame
from jointbench.estimators.intervals import covariance_interval
from jointbench.estimators.params import documented
from jointbench.estimators.ukf import (
    BatchedUnscentedKalmanFilter,
    StateSpaceModel,
    UnscentedKalman,
    batched_unscented_transform,
    repair_covariance,
)

if TYPE_CHECKING:
    from jointbench.estimators.noise import NoiseModel
    from jointbench.models.calibration import Calibration
    from jointbench.models.skeleton import Skeleton


class SmoothedSeries(NamedTuple):
    """The RTS smoother's output.

    Attributes
    ----------
    states : array, shape (T, dim_x)
    covariances : array, shape (T, dim_x, dim_x)
        In the tangent space at each smoothed state.
    gains : array, shape (T, dim_x, dim_x)
        The smoother gains (the last frame's is zero).
    repaired : int
        Smoothed covariances that had to be repaired (symmetrised, eigenvalues floored).
    """

    states: np.ndarray
    covariances: np.ndarray
    gains: np.ndarray
    repaired: int


def rts_smooth(
    kf: BatchedUnscentedKalmanFilter,
    model: StateSpaceModel,
    states: np.ndarray,
    covariances: np.ndarray,
) -> SmoothedSeries:
    """The unscented RTS smoother over a filtered series, through the model's hooks.

    Parameters
    ----------
    kf : BatchedUnscentedKalmanFilter
        The filter that produced the series (its sigma points, weights and ``inv``).
    model : StateSpaceModel
        Its model (``transition``, ``process_cov``, ``state_add``, ``state_residual``,
        ``state_mean``, ``project``).
    states : array, shape (T, dim_x)
        Filtered means (after each update).
    covariances : array, shape (T, dim_x, dim_x)
        Filtered covariances.

    Returns
    -------
    SmoothedSeries
    """
    xf = np.asarray(states, float)
    pf = np.asarray(covariances, float)
    if len(xf) != len(pf):
        raise ValueError(f"{len(xf)} states but {len(pf)} covariances")
    n, dim_x = xf.shape
    xs, ps = xf.copy(), pf.copy()
    gains = np.zeros((n, dim_x, dim_x))
    repaired = 0
    for k in reversed(range(n - 1)):
        # filterpy's rts_smoother, line for line, with its loops over sigma points batched.
        sigmas = kf.points_fn.sigma_points(xf[k], pf[k])
        sigmas_f = model.transition(sigmas)
        xb, pb = batched_unscented_transform(
            sigmas_f, kf.Wm, kf.Wc, model.process_cov, model.state_mean, model.state_residual
        )
        dy = model.state_residual(sigmas_f, xb[None, :])
        dz = model.state_residual(sigmas, xf[k][None, :])
        pxb = (dz.T * kf.Wc) @ dy
        gain = pxb @ kf.inv(pb)
        # The one change from filterpy: the correction is a tangent step at x_k, added on
        # the manifold (filterpy: xs[k] += K @ residual).
        step = gain @ model.state_residual(xs[k + 1], xb)
        xs[k] = model.project(model.state_add(xf[k], step))
        ps[k], fixed = repair_covariance(pf[k] + gain @ (ps[k + 1] - pb) @ gain.T)
        repaired += fixed
        gains[k] = gain
    return SmoothedSeries(xs, ps, gains, repaired)


@documented
@dataclass(kw_only=True)
class UnscentedRTS(UnscentedKalman):
    """The UKF smoothed by the unscented Rauch–Tung–Striebel smoother (offline).

    Särkkä (2008), IEEE TAC 53(3); filterpy's ``rts_smoother`` with the mean update on
    the manifold (:func:`rts_smooth`; module docstring for what filterpy's misses). The
    forward pass is :class:`~jointbench.estimators.ukf.UnscentedKalman` with the same
    hyperparameters; after the last frame the filtered means and covariances are
    smoothed backwards. Each frame's estimate is the smoothed mean and covariance, its
    90% intervals that covariance mapped to anatomical angles by the same
    finite-difference Jacobian as the UKF's
    (:func:`jointbench.estimators.intervals.covariance_interval`).

    **Offline** (``online = False``): :func:`jointbench.estimators.base.stream` yields the
    filter's estimates; :func:`jointbench.estimators.base.run` puts the smoothed ones
    (new objects, from :meth:`revisions`) in their place. Diagnostics stay the filter's.

    {parameters}
    """

    name: ClassVar[str] = "ukf-rts"
    online: ClassVar[bool] = False

    def reset(
        self,
        model: Skeleton,
        calibration: Calibration,
        noise_model: NoiseModel,
        rng: np.random.Generator,
    ) -> None:
        super().reset(model, calibration, noise_model, rng)
        self.filtered_: list[Estimate] = []
        self.smoothed_: SmoothedSeries | None = None

    def step(self, frame: Frame) -> Estimate:
        estimate = super().step(frame)
        self.filtered_.append(estimate)
        self.smoothed_ = None
        return estimate

    def smooth(self) -> SmoothedSeries:
        """The RTS smoother over the frames so far (run once, then kept)."""
        if self.smoothed_ is None:
            states = np.array([e.state for e in self.filtered_]).reshape(-1, self.model_.dim_x)
            covs = np.array([e.covariance for e in self.filtered_]).reshape(
                -1, self.model_.dim_x, self.model_.dim_x
            )
            self.smoothed_ = rts_smooth(self.filter_, self.model_, states, covs)
        return self.smoothed_

    def revisions(self) -> Mapping[int, Estimate]:
        """Every frame's smoothed estimate (new objects), with intervals if asked for."""
        if not self.filtered_:
            return {}
        smoothed = self.smooth()
        imap = self.interval_map_
        out: dict[int, Estimate] = {}
        for t, filtered in enumerate(self.filtered_):
            state, cov = smoothed.states[t].copy(), smoothed.covariances[t].copy()
            out[t] = replace(
                filtered,
                state=state,
                covariance=cov,
                valid=bool(np.all(np.isfinite(state))),
                intervals=None if imap is None else covariance_interval(state, cov, imap),
            )
        return out
