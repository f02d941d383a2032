"""Where the particle filter's arithmetic runs: the numba kernels or plain numpy.

A :class:`Backend` is the set of array kernels the filter's components call. The two
compute the same math (``tests/test_fast_kernels.py`` checks the kernels against their
numpy references to rounding); ``"numpy"`` imports and calls nothing compiled
(``tests/test_pf_variants.py`` checks it with every compiled kernel made to raise), so
it is the reference the compiled path is compared with.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from jointbench.estimators.likelihoods import GaussianLikelihood
from jointbench.estimators.motion import RangeOfMotionLike
from jointbench.models import kinematics, limits, rotations
from jointbench.models.skeleton import Skeleton

LogLikelihood = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Backend:
    """The kernels of one backend.

    Attributes
    ----------
    name : {"numba", "numpy"}
    compiled : bool
        Whether the kernels are the compiled ones (passed on to the motion models and
        the geometric fit, which choose their own kernels by it).
    integrate : callable
        ``(thetas (N, 19), deltas (N, 19)) -> (N, 19)``: ``θ ⊕ δ``.
    weighted_mean : callable
        ``(thetas (N, 19), weights (N,)) -> (19,)``: the chordal mean on the manifold.
    tangent_covariance : callable
        ``(thetas (N, 19), mean (19,), weights (N,)) -> (19, 19)``, rad².
    estimate : callable
        ``(thetas (N, 19), weights (N,), covariance bool) -> (mean (19,), cov (19, 19) or
        None)``: ``weighted_mean`` then, if asked, ``tangent_covariance`` around it (the
        filter's per-frame output; one compiled call on the numba backend, issue 16).
    forward_kinematics : callable
        ``(skeleton, thetas (N, 19)) -> (N, 36)``, metres.
    full_gaussian : callable
        ``(skeleton, obs_cov (36, 36)) -> log_likelihood``: the Gaussian with the full
        ``Σy`` (:class:`jointbench.estimators.likelihoods.GaussianLikelihood`, or the
        compiled FK fused with the whitened residual).
    attitude_box : callable
        ``(rom) -> RangeOfMotionLike`` whose ``within`` (attitude or anatomical space)
        may be compiled.
    """

    name: str
    compiled: bool
    integrate: Callable[[np.ndarray, np.ndarray], np.ndarray]
    weighted_mean: Callable[[np.ndarray, np.ndarray], np.ndarray]
    tangent_covariance: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
    estimate: Callable[[np.ndarray, np.ndarray, bool], tuple[np.ndarray, np.ndarray | None]]
    forward_kinematics: Callable[[Skeleton, np.ndarray], np.ndarray]
    full_gaussian: Callable[[Skeleton, np.ndarray], LogLikelihood]
    attitude_box: Callable[[limits.RangeOfMotion], RangeOfMotionLike]


class CompiledBox:
    """A range of motion whose ``within`` runs compiled in either space (same answers)."""

    def __init__(self, rom: limits.RangeOfMotion) -> None:
        # only the numba backend gets here
        from jointbench.models.kernels import manifold
        from jointbench.models.kernels import rom as rom_kernels

        self.rom = rom
        self._within_box = manifold.within_box
        self._within_anatomical = rom_kernels.within_anatomical
        self._restricted: dict[bytes, StageBox] = {}

    def within(self, thetas: np.ndarray, space: str) -> np.ndarray:
        """``rom.within(thetas, space)``, shape (N,) bool."""
        if space == "anatomical":
            return self._within_anatomical(thetas, self.rom)
        if space != "attitude":
            return self.rom.within(thetas, space)  # its error for an unknown space
        return self._within_box(np.ascontiguousarray(thetas), self.rom.lower, self.rom.upper)

    def clamp(self, thetas: np.ndarray, space: str) -> np.ndarray:
        """``rom.clamp(thetas, space)``, shape (N, 19)."""
        return self.rom.clamp(thetas, space)

    def restricted(self, dofs: np.ndarray) -> StageBox:
        """This range of motion judging only the joints of ``dofs`` (a partitioned stage)."""
        key = np.asarray(dofs, dtype=np.int64).tobytes()
        box = self._restricted.get(key)
        if box is None:  # a run has a handful of partitions
            box = StageBox(self, dofs)
            self._restricted[key] = box
        return box


class StageBox:
    """A :class:`CompiledBox` whose anatomical ``within`` judges only some joints.

    A partitioned stage moves only its own joints, and every other joint was trimmed by
    its own stage, so the stage's joints alone decide whether a proposal is inside
    (issue 16: the whole-state check cost a limb stage four times its own joints'). The
    answer is the whole-state check's whenever the unmoved joints are inside; a state
    whose unmoved joint is outside (only possible if a clamp left it a rounding outside
    its bound; none in 2.3 million stage proposals of pf-real and pf-partitioned on the
    benchmark recording) is judged on the stage's joints, where the whole-state check
    would have redrawn the stage's joints for nothing and clamped again. ``clamp`` clamps
    the stage's joints only (``limits.RangeOfMotion.clamp(..., dofs=...)``), the others
    copied: the stage's motion keeps only its own DOFs of a clamped state (the restricted
    ``moved_to``), and each joint's clamp is its own, so the particles are those of the
    whole-state clamp bit for bit, without rebuilding the other joints (issue 16: most of
    the anatomical clamp's 0.3-0.5 ms). The attitude space (a cheap box) is checked whole.
    """

    def __init__(self, box: CompiledBox, dofs: np.ndarray) -> None:
        from jointbench.models.kernels import rom as rom_kernels

        self.box = box
        self.rom = box.rom
        self.dofs = np.asarray(dofs, dtype=np.int64)
        self._joints = rom_kernels.joint_flags(dofs)
        self._within_joints = rom_kernels.within_anatomical_joints
        self._decide_joints = rom_kernels.decide_joints

    @property
    def joints(self) -> np.ndarray:
        """The joints judged, ``rom_kernels.joint_flags(dofs)``, shape (9,) int."""
        return self._joints

    def decide(self, thetas: np.ndarray) -> np.ndarray:
        """The numpy reference's anatomical decision on the stage's joints, (M,) bool
        (for the states the compiled check leaves undecided)."""
        return self._decide_joints(thetas, self.rom, self._joints)

    def within(self, thetas: np.ndarray, space: str) -> np.ndarray:
        """Whether each state's stage joints are inside (``space`` "anatomical"), (N,) bool."""
        if space == "anatomical":
            return self._within_joints(thetas, self.rom, self._joints)
        return self.box.within(thetas, space)

    def clamp(self, thetas: np.ndarray, space: str) -> np.ndarray:
        """``rom.clamp(thetas, space)`` on the stage's joints, the others as given, (N, 19)."""
        return self.rom.clamp(thetas, space, dofs=self.dofs)


def numpy_estimate(
    thetas: np.ndarray, weights: np.ndarray, covariance: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """``rotations.weighted_mean`` and, with ``covariance``, ``rotations.tangent_covariance``.

    Parameters
    ----------
    thetas : array, shape (N, 19)
        Radians.
    weights : array, shape (N,)
        Non-negative, any positive total.
    covariance : bool

    Returns
    -------
    mean : array, shape (19,)
        Radians.
    cov : array, shape (19, 19), or None without ``covariance``
        Rad².
    """
    mean = rotations.weighted_mean(thetas, weights)
    cov = rotations.tangent_covariance(thetas, mean, weights) if covariance else None
    return mean, cov


def numpy_backend() -> Backend:
    """The numpy references (:mod:`jointbench.models.rotations`, ``kinematics``)."""
    return Backend(
        name="numpy",
        compiled=False,
        integrate=rotations.integrate,
        weighted_mean=rotations.weighted_mean,
        tangent_covariance=rotations.tangent_covariance,
        estimate=numpy_estimate,
        forward_kinematics=kinematics.forward_kinematics,
        full_gaussian=GaussianLikelihood,
        attitude_box=lambda rom: rom,
    )


def numba_backend() -> Backend:
    """The compiled kernels of :mod:`jointbench.models.kernels`."""
    # late: numba compiles on first use
    from jointbench.models.kernels import estimate, kinematics, likelihood, manifold

    return Backend(
        name="numba",
        compiled=True,
        integrate=manifold.integrate,
        weighted_mean=manifold.weighted_mean,
        tangent_covariance=manifold.tangent_covariance,
        estimate=estimate.weighted_mean_covariance,
        forward_kinematics=kinematics.forward_kinematics,
        full_gaussian=likelihood.Likelihood,
        attitude_box=CompiledBox,
    )


#: Backends by name.
BACKENDS: dict[str, Callable[[], Backend]] = {"numba": numba_backend, "numpy": numpy_backend}
