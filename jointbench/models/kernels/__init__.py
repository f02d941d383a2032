"""Compiled kernels by family (numba, one core, no Python per particle).

:mod:`.scalar` (shared scalar math and block layout), :mod:`.kinematics` (forward
kinematics of many states), :mod:`.likelihood` (the Gaussian fused with the FK),
:mod:`.manifold` (integrate, random walk, mean, difference, covariance, range check),
:mod:`.pose` (one state: FK with Jacobian, box clamp, the pose solver) and
:mod:`.matrices` (rotation matrices to vectors), :mod:`.resampling` (systematic
resampling indices, draws without replacement), :mod:`.weighing` (a stage's weighing
with its resampling),
:mod:`.points` (point-wise likelihoods, with the stage's FK), :mod:`.geometric` (the
posture read off one frame's points), :mod:`.estimate` (the PF's weighted mean and
tangent covariance in one call), :mod:`.draws` (a Generator handed to kernels that draw
inside), :mod:`.proposal` (the PF's proposal: walk, range check, redraws, fit draws, one
call each) and :mod:`.stage` (a whole partitioned stage in one call). The passthrough
estimator's per-frame
kernel sits beside it (:mod:`jointbench.estimators.passthrough_kernels`).

Every kernel computes the math of its numpy reference and is tested equal to it
(``tests/test_fast_kernels.py``, to 1e-10 or better on random states, near-pi included;
issue 16's in ``tests/test_pf_fused_kernels.py``):

=============================  ===========================================================
kernel                         reference
=============================  ===========================================================
:func:`forward_kinematics`     :func:`jointbench.models.kinematics.forward_kinematics`
:class:`Likelihood`,           ``scipy.stats.multivariate_normal.logpdf`` of the observed
:func:`log_likelihood`         coordinates under Σy's observed sub-block, around the FK
:func:`integrate`              :func:`jointbench.models.rotations.integrate`
:func:`random_walk`            ``rotations.integrate(θ, step_sd * rng.standard_normal(θ.shape))``
:func:`draws_around`           the fit proposal's numpy redraw around a posture, bit for bit
:func:`systematic_index`       ``estimators.resampling.systematic``, bit for bit
``weighing.weigh``             ``pf.weighting.OnePass`` then systematic resampling (to
                               rounding; the same ancestors on the reference trials)
``points.fk_point_log_g``      ``point_log_g`` of ``forward_kinematics_some``, bit for bit
``within_anatomical_joints``   ``RangeOfMotion.inside_dof(θ, "anatomical")`` on some
                               joints (a partitioned stage's), decision for decision
``geometric.geometric_state``  ``fitting.geometric_pose(...).state`` (to 1e-12 rad)
``transition_log_density``     FFBSi's transition density (numpy steps), bit for bit
:func:`difference`             :func:`jointbench.models.rotations.difference` (one origin)
:func:`weighted_mean`          :func:`jointbench.models.rotations.weighted_mean`
:func:`tangent_covariance`     :func:`jointbench.models.rotations.tangent_covariance`
``estimate.weighted_mean_``    the two above in one call (the PF's estimate; bit for bit
``covariance``                 as them, 1e-12 of the numpy references)
``without_replacement``        its numpy reference (a partial Fisher–Yates shuffle),
                               index for index
``draws.generator``            the Generator's own draws: numpy's values and state after
``proposal.walk_reject_box``   ``motion.trim_reject`` of the compiled walk in the attitude
                               box, numpy-drawn, bit for bit (the clamp left to numpy)
``proposal.stage_walk_``       the same for a partitioned stage's restricted walk judged
``reject``                     on its joints in anatomical angles, bit for bit
``proposal.fit_draws``         ``FitMixture.propose``'s rows, draws and check, bit for bit
``stage.stage_step``           a partitioned stage's proposal, ``fk_point_log_g`` and
                               ``weighing.weigh``, the unfused steps bit for bit
:func:`within_box`             ``RangeOfMotion.within(θ, "attitude")`` (``models.limits``)
:func:`pose_jacobian`          ``kinematics.forward_kinematics`` and ``kinematics.jacobian``
                               of one state (and central differences)
:func:`clamp_box`              ``RangeOfMotion.clamp(θ, "attitude")``, bit for bit
``pose.fit_pose_kernel``       ``fitting.fit_pose`` with that clamp as ``project``
                               (through ``fitting.fit_pose_box``; same states, same
                               iterations at the tolerances in use)
:func:`log_matrices`           :func:`jointbench.models.rotations.log` (scipy's
                               ``from_matrix``, its orthonormalisation included)
:func:`twist_angles`           :func:`jointbench.models.rotations.revolute_angle`
``passthrough_kernel``         the numpy step ``reference_step`` in tests/test_passthrough.py
=============================  ===========================================================

The single-state kernels at the end of the module (IK, passthrough) are plain compiled
loops: there one call per frame replaces dozens of numpy/scipy calls, and it is the
Python overhead, not the arithmetic, that they remove.

The likelihood fuses, per particle, the forward kinematics (Rodrigues' formula down the
chain in ``skeleton.LIMBS`` order, as :mod:`jointbench.models.kinematics`) with the
Gaussian log-density of the observed coordinates under the full Σy::

    log g(y | θ) = -1/2 |W (y_o - f_o(θ))|^2 - sum(log diag L) - m/2 log(2 pi)

where ``o`` are the ``m`` observed coordinates, ``L`` the lower Cholesky factor of
``Σy[o, o]`` and ``W = L^-1``. ``W`` depends only on the mask, so :class:`Likelihood`
caches it per mask; a diagonal Σy takes a diagonal path (m instead of m(m+1)/2 products).

Why it is fast: particles are processed in blocks of 64 laid out as structures of arrays,
and every per-particle body is free of branches and of libm calls (sin/cos/atan are
polynomials here, conditionals are selects), so LLVM vectorises it across particles
(8 at a time with AVX-512). Compilation alone, per particle with libm, was 4-5x slower.

Kernels compile on first use and are cached on disk (``cache=True``; set
``JOINTBENCH_NO_CACHE`` to disable), so only the first run on a machine pays the compile
time. ``fastmath`` is off and ``error_model="numpy"`` (IEEE division, no Python
exceptions in the loops): the results must equal the references, not approximately.
The kernels release the GIL (threaded executors can run filters side by side); none is
parallel (one core per filter).
"""

from jointbench.models.kernels import cache as _cache

# Before any kernel loads from numba's cache: a kernel compiled from older sources of
# this package (or the skeleton) is dropped, not run (see :mod:`.cache`).
_cache.drop_stale_package()
