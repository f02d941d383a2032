"""The compiled kernels (jointbench.models.kernels) equal their numpy/scipy references."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from jointbench.estimators.noise import NoiseModel
from jointbench.models import fast, kinematics, limits, rotations
from jointbench.models.kernels import kinematics as kinematics_kernels
from jointbench.models.kernels import likelihood as likelihood_kernels
from jointbench.models.kernels import manifold, pose, scalar
from jointbench.models.kernels import matrices as matrix_kernels
from jointbench.models.kernels import points as points_kernels
from jointbench.models.kernels import rom as rom_kernels
from jointbench.models.skeleton import (
    JOINT_SLICES,
    JOINTS,
    N_DOF,
    N_OBS,
    REVOLUTE_AXES,
    REVOLUTE_INDEX,
    SPHERICAL_STARTS,
    Skeleton,
)

TOL = 1e-10


def _unit(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """States whose 3-DOF joints cover the hard cases: 0, tiny, ordinary, near pi, beyond."""
    thetas = np.empty((n, N_DOF))
    kinds = np.array([0.0, 1e-12, 1e-9, 5e-4, 2e-3, np.pi - 1e-7, np.pi - 1e-4, np.pi + 1e-6, 4.0])
    for s in SPHERICAL_STARTS:
        angle = rng.uniform(0.0, np.pi, n)
        special = rng.random(n) < 0.4
        angle[special] = rng.choice(kinds, special.sum())
        thetas[:, s : s + 3] = _unit(rng, n) * angle[:, None]
    thetas[:, REVOLUTE_INDEX] = rng.uniform(-3.5, 3.5, (n, len(REVOLUTE_INDEX)))
    return thetas


def skeleton() -> Skeleton:
    return Skeleton(
        segment_lengths={
            "r_upper_arm": 0.31,
            "r_forearm": 0.26,
            "l_upper_arm": 0.30,
            "l_forearm": 0.27,
            "r_thigh": 0.44,
            "r_shank": 0.40,
            "l_thigh": 0.43,
            "l_shank": 0.41,
        },
        attachments={
            "r_shoulder": [0.01, 0.23, 0.17],
            "l_shoulder": [-0.01, 0.22, -0.18],
            "r_hip": [0.02, -0.26, 0.09],
            "l_hip": [0.0, -0.25, -0.10],
        },
    )


def full_covariance(rng: np.random.Generator) -> np.ndarray:
    """A dense SPD Σy with the paper's scale of SDs (6 to 180 mm) and real correlations."""
    sd = NoiseModel.paper().obs_sd
    a = rng.normal(size=(N_OBS, N_OBS))
    corr = a @ a.T + N_OBS * np.eye(N_OBS)
    d = np.sqrt(np.diag(corr))
    corr = corr / np.outer(d, d)
    return corr * np.outer(sd, sd)


# --- scalar building blocks ----------------------------------------------------------


def test_sincos_matches_libm_within_a_few_ulp():
    xs = np.concatenate(
        [
            np.linspace(-10.0, 10.0, 2001),
            np.array([0.0, -0.0, 1e-300, 1e-8, np.pi / 4, np.pi / 2, np.pi, 1.5 * np.pi]),
            np.random.default_rng(0).uniform(-1e4, 1e4, 500),
        ]
    )
    for x in xs:
        s, c = scalar.sincos(float(x))
        bound = 4e-16 * max(1.0, abs(x) / 10.0)
        assert abs(s - math.sin(x)) <= bound, x
        assert abs(c - math.cos(x)) <= bound, x


def test_atan2_of_non_negative_arguments_matches_libm():
    rng = np.random.default_rng(1)
    pairs = np.concatenate(
        [rng.random((2000, 2)), [[0.0, 1.0], [1.0, 0.0], [1.0, 1.0], [1e-9, 1.0], [1.0, 1e-9]]]
    )
    for y, x in pairs:
        assert abs(scalar.atan2_nonneg(y, x) - math.atan2(y, x)) <= 3e-16


# --- forward kinematics ---------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 7, 64, 65, 4096])
def test_forward_kinematics_equals_the_reference(n):
    rng = np.random.default_rng(n)
    sk = skeleton()
    thetas = random_states(rng, n)
    got = kinematics_kernels.forward_kinematics(sk, thetas)
    assert got.shape == (n, N_OBS)
    np.testing.assert_allclose(got, kinematics.forward_kinematics(sk, thetas), rtol=0, atol=TOL)


def test_forward_kinematics_of_the_null_state_is_the_t_posture_and_out_is_filled():
    sk = Skeleton.default()
    out = np.full((2, N_OBS), np.nan)
    got = kinematics_kernels.forward_kinematics(sk, np.zeros((2, N_DOF)), out=out)
    assert got is out
    np.testing.assert_allclose(got, kinematics.forward_kinematics(sk, np.zeros((2, N_DOF))))


@pytest.mark.parametrize(
    "points",
    [[0, 3, 6, 9], [1, 2], [4, 5], [7, 8], [10, 11], [0, 1, 2, 5], list(range(12))],
)
def test_forward_kinematics_of_some_points_is_the_full_one_bit_for_bit_on_them(points):
    # Partitioned sampling's stages (issue 16): the trunk's four attachments, a limb's
    # middle and distal points; the points not asked for are NaN, never stale values.
    rng = np.random.default_rng(len(points))
    sk = skeleton()
    thetas = random_states(rng, 130)  # two full blocks and a partial one
    levels = kinematics_kernels.limb_levels(np.array(points))
    got = kinematics_kernels.forward_kinematics_some(sk, thetas, levels)
    full = kinematics_kernels.forward_kinematics(sk, thetas).reshape(130, 12, 3)
    got = got.reshape(130, 12, 3)
    asked = np.zeros(12, bool)
    asked[points] = True
    np.testing.assert_array_equal(got[:, asked], full[:, asked])
    # a limb computed whole gives its three points; an attachment alone only itself
    computed = np.repeat(levels == kinematics_kernels.WHOLE, 3)
    computed[0::3] |= levels == kinematics_kernels.ATTACHMENT
    assert np.isnan(got[:, ~computed]).all()
    np.testing.assert_array_equal(got[:, computed], full[:, computed])
    with pytest.raises(ValueError, match="shape"):
        kinematics_kernels.forward_kinematics_some(sk, thetas, levels[:3])
    # the chain constants a caller keeps give the same numbers; a wrong array is refused
    chain = kinematics_kernels.chain_constants(sk)
    kept = kinematics_kernels.forward_kinematics_some(sk, thetas, levels, chain=chain)
    np.testing.assert_array_equal(kept.reshape(130, 12, 3)[:, asked], full[:, asked])
    with pytest.raises(ValueError, match="chain_constants"):
        kinematics_kernels.forward_kinematics_some(sk, thetas, levels, chain=chain[:3])


def test_forward_kinematics_takes_non_contiguous_states_and_rejects_bad_shapes():
    rng = np.random.default_rng(3)
    sk = skeleton()
    thetas = random_states(rng, 40)[::3]
    np.testing.assert_allclose(
        kinematics_kernels.forward_kinematics(sk, thetas),
        kinematics.forward_kinematics(sk, thetas),
        rtol=0,
        atol=TOL,
    )
    with pytest.raises(ValueError, match="shape"):
        kinematics_kernels.forward_kinematics(sk, np.zeros((3, 18)))
    with pytest.raises(ValueError, match="shape"):
        kinematics_kernels.forward_kinematics(sk, np.zeros(N_DOF))


# --- likelihood -----------------------------------------------------------------------


def _reference_logpdf(sk, thetas, y, mask, cov):
    f = kinematics.forward_kinematics(sk, thetas)[:, mask]
    return np.atleast_1d(multivariate_normal(mean=y[mask], cov=cov[np.ix_(mask, mask)]).logpdf(f))


def _masks(rng):
    full = np.ones(N_OBS, bool)
    hands_lost = full.copy()
    hands_lost[[6, 7, 8, 15, 16, 17]] = False
    random_points = np.repeat(rng.random(12) < 0.6, 3)
    one_point = np.zeros(N_OBS, bool)
    one_point[21:24] = True
    return [full, hands_lost, random_points, one_point]


@pytest.mark.parametrize("covariance", ["full", "diagonal"])
@pytest.mark.parametrize("n", [1, 300, 4096])
def test_likelihood_equals_scipy_logpdf_on_the_observed_block(covariance, n):
    rng = np.random.default_rng(10 + n)
    sk = skeleton()
    cov = full_covariance(rng) if covariance == "full" else NoiseModel.paper().obs_cov
    lik = likelihood_kernels.Likelihood(sk, cov)
    assert lik.diagonal == (covariance == "diagonal")
    truth = random_states(rng, 1) * 0.3
    y = kinematics.forward_kinematics(sk, truth)[0] + rng.normal(0.0, 0.02, N_OBS)
    # Particles near the truth (a real filter's) and far from it (log-densities of -1e5).
    thetas = np.concatenate([truth + rng.normal(0.0, 0.05, (n, N_DOF)), random_states(rng, n)])
    for mask in _masks(rng):
        y_missing = np.where(mask, y, np.nan)  # missing coordinates are NaN, never read
        got = lik(thetas, y_missing, mask)
        assert got.shape == (2 * n,)
        ref = _reference_logpdf(sk, thetas, y, mask, cov)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-8)


def test_likelihood_with_nothing_observed_is_zero():
    sk = skeleton()
    lik = likelihood_kernels.Likelihood(sk, NoiseModel.paper().obs_cov)
    got = lik(
        random_states(np.random.default_rng(0), 5), np.full(N_OBS, np.nan), np.zeros(36, bool)
    )
    np.testing.assert_array_equal(got, np.zeros(5))


def test_likelihood_caches_one_factor_per_mask():
    rng = np.random.default_rng(4)
    lik = likelihood_kernels.Likelihood(skeleton(), full_covariance(rng), max_masks=2)
    a, b, c = _masks(rng)[:3]
    first = lik.factor(a)
    assert lik.factor(a.copy()) is first
    lik.factor(b)
    lik.factor(c)  # evicts a, the least recently used
    assert lik.factor(a) is not first
    np.testing.assert_array_equal(lik.factor(a)[1], first[1])


def test_log_likelihood_function_equals_the_class_and_sees_edits_of_a_writeable_cov():
    rng = np.random.default_rng(5)
    sk = skeleton()
    cov = full_covariance(rng)
    thetas = random_states(rng, 50) * 0.2
    y = kinematics.forward_kinematics(sk, thetas[:1])[0]
    mask = np.ones(N_OBS, bool)
    got = likelihood_kernels.log_likelihood(sk, thetas, y, mask, cov)
    np.testing.assert_array_equal(got, likelihood_kernels.Likelihood(sk, cov)(thetas, y, mask))
    cov *= 4.0  # in place: a cached factor of the old Σy must not be served
    np.testing.assert_allclose(
        likelihood_kernels.log_likelihood(sk, thetas, y, mask, cov),
        _reference_logpdf(sk, thetas, y, mask, cov),
        rtol=1e-10,
    )
    readonly = NoiseModel.paper().obs_cov
    np.testing.assert_allclose(
        likelihood_kernels.log_likelihood(sk, thetas, y, mask, readonly),
        _reference_logpdf(sk, thetas, y, mask, readonly),
        rtol=1e-10,
    )


def test_likelihood_rejects_bad_input_with_clear_messages():
    sk = skeleton()
    with pytest.raises(ValueError, match="obs_cov must have shape"):
        likelihood_kernels.Likelihood(sk, np.eye(35))
    bad = np.eye(N_OBS)
    bad[0, 1] = 0.5
    with pytest.raises(ValueError, match="symmetric"):
        likelihood_kernels.Likelihood(sk, bad)
    lik = likelihood_kernels.Likelihood(sk, np.eye(N_OBS))
    with pytest.raises(ValueError, match="observed_mask"):
        lik(np.zeros((2, N_DOF)), np.zeros(N_OBS), np.ones(35, bool))
    with pytest.raises(ValueError, match="y must have"):
        lik(np.zeros((2, N_DOF)), np.zeros(30), np.ones(N_OBS, bool))
    singular = np.zeros((N_OBS, N_OBS))
    singular[3:, 3:] = np.eye(N_OBS - 3)
    with pytest.raises(ValueError, match="positive definite"):
        likelihood_kernels.Likelihood(sk, singular)(
            np.zeros((1, N_DOF)), np.zeros(N_OBS), np.ones(36, bool)
        )


# --- the manifold ---------------------------------------------------------------------


def _same_rotations(a: np.ndarray, b: np.ndarray, atol: float = TOL) -> None:
    """Equal as postures: 3-DOF joints compared as matrices (rotation vectors of pi are ±)."""
    for s in SPHERICAL_STARTS:
        np.testing.assert_allclose(
            rotations.exp(a[..., s : s + 3]), rotations.exp(b[..., s : s + 3]), atol=atol
        )
    np.testing.assert_allclose(a[..., REVOLUTE_INDEX], b[..., REVOLUTE_INDEX], atol=atol)


@pytest.mark.parametrize("n", [1, 64, 4096])
def test_integrate_equals_the_reference(n):
    rng = np.random.default_rng(20 + n)
    thetas = random_states(rng, n)
    for delta_sd in (1e-5, 0.05, 1.0):  # scipy's series branch (<= 1e-3 rad) and beyond
        deltas = rng.normal(0.0, delta_sd, (n, N_DOF))
        got = manifold.integrate(thetas, deltas)
        ref = rotations.integrate(thetas, deltas)
        assert got.shape == (n, N_DOF)
        # Results are canonical (angle <= pi) in both; only a result at pi itself could
        # differ in sign, which these draws do not produce.
        np.testing.assert_allclose(got, ref, rtol=0, atol=TOL)


def test_integrate_near_pi_keeps_the_rotation():
    rng = np.random.default_rng(6)
    n = 500
    thetas = np.zeros((n, N_DOF))
    axis = _unit(rng, n)
    thetas[:, 0:3] = axis * (np.pi - rng.uniform(0.0, 1e-9, n))[:, None]
    deltas = np.zeros((n, N_DOF))
    deltas[:, 0:3] = axis * rng.uniform(0.0, 2e-9, n)[:, None]  # crosses pi
    got = manifold.integrate(thetas, deltas)
    assert np.all(np.linalg.norm(got[:, 0:3], axis=1) <= np.pi + 1e-15)
    _same_rotations(got, rotations.integrate(thetas, deltas), atol=1e-12)


def test_integrate_in_place_and_zero_delta():
    rng = np.random.default_rng(7)
    thetas = rotations.canonical(random_states(rng, 100))
    ref = rotations.integrate(thetas, np.zeros_like(thetas))
    work = thetas.copy()
    assert manifold.integrate(work, np.zeros_like(work), out=work) is work
    np.testing.assert_allclose(work, ref, rtol=0, atol=TOL)


def test_random_walk_draws_what_the_reference_draws():
    thetas = random_states(np.random.default_rng(8), 333)
    step_sd = NoiseModel.paper().step_sd
    ref = rotations.integrate(
        thetas, step_sd * np.random.default_rng(99).standard_normal(thetas.shape)
    )
    got = manifold.random_walk(thetas, step_sd, np.random.default_rng(99))
    np.testing.assert_allclose(got, ref, rtol=0, atol=TOL)
    with pytest.raises(ValueError, match="step_sd"):
        manifold.random_walk(thetas, step_sd[:5], np.random.default_rng(0))


@pytest.mark.parametrize("n", [1, 4096])
def test_difference_equals_the_reference_and_inverts_integrate(n):
    rng = np.random.default_rng(30 + n)
    origin = rotations.canonical(random_states(rng, 1))[0]
    thetas = rotations.integrate(origin, rng.normal(0.0, 0.7, (n, N_DOF)))
    got = manifold.difference(origin, thetas)
    assert got.shape == (n, N_DOF)
    np.testing.assert_allclose(got, rotations.difference(origin, thetas), rtol=0, atol=TOL)
    np.testing.assert_allclose(manifold.integrate(np.tile(origin, (n, 1)), got), thetas, atol=1e-9)


@pytest.mark.parametrize("n", [1, 65, 4096])
def test_weighted_mean_equals_the_reference(n):
    rng = np.random.default_rng(40 + n)
    center = rotations.canonical(random_states(rng, 1) * 0.5)[0]
    thetas = rotations.integrate(center, rng.normal(0.0, 0.2, (n, N_DOF)))
    weights = rng.random(n) * 3.0
    np.testing.assert_allclose(
        manifold.weighted_mean(thetas, weights),
        rotations.weighted_mean(thetas, weights),
        rtol=0,
        atol=TOL,
    )
    np.testing.assert_allclose(
        manifold.weighted_mean(thetas), rotations.weighted_mean(thetas), rtol=0, atol=TOL
    )


def test_weighted_mean_respects_the_wrap_at_pi():
    n = 200
    rng = np.random.default_rng(9)
    thetas = np.zeros((n, N_DOF))
    axis = np.array([0.0, 0.6, 0.8])
    angles = np.where(rng.random(n) < 0.5, 1.0, -1.0) * (np.pi - rng.uniform(0.0, 0.05, n))
    thetas[:, 3:6] = angles[:, None] * axis  # +-179 deg about one axis: mean near 180 deg
    got = manifold.weighted_mean(thetas)
    assert np.linalg.norm(got[3:6]) > np.pi - 0.05
    _same_rotations(got, rotations.weighted_mean(thetas))


def test_tangent_covariance_equals_the_reference():
    rng = np.random.default_rng(11)
    center = rotations.canonical(random_states(rng, 1) * 0.5)[0]
    thetas = rotations.integrate(center, rng.normal(0.0, 0.3, (1000, N_DOF)))
    weights = rng.random(1000)
    mean = manifold.weighted_mean(thetas, weights)
    got = manifold.tangent_covariance(thetas, mean, weights)
    assert got.shape == (N_DOF, N_DOF)
    np.testing.assert_allclose(
        got, rotations.tangent_covariance(thetas, mean, weights), rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        manifold.tangent_covariance(thetas[:1], mean),
        rotations.tangent_covariance(thetas[:1], mean),
    )


def test_within_box_equals_the_range_of_motion_check():
    rng = np.random.default_rng(12)
    rom = limits.RangeOfMotion.healthy_adult()
    thetas = random_states(rng, 3000) * rng.uniform(0.0, 0.4, (3000, 1))
    thetas[:5] = np.nan
    got = manifold.within_box(thetas, rom.lower, rom.upper)
    ref = rom.within(thetas, "attitude")
    assert got.dtype == bool and got.shape == (3000,)
    assert 0.1 < ref.mean() < 0.9  # both outcomes are exercised
    np.testing.assert_array_equal(got, ref)
    assert not got[:5].any()


@pytest.mark.parametrize("joint", [name for name, n in JOINTS])
def test_within_anatomical_equals_the_range_of_motion_check_joint_by_joint(joint):
    # Only ``joint`` moves, over (and beyond) its whole range, so that a wrong sign,
    # mirror or axis order of any one joint's check shows up as mismatches.
    rng = np.random.default_rng(13)
    rom = limits.RangeOfMotion.healthy_adult()
    s = JOINT_SLICES[joint]
    thetas = np.zeros((4000, N_DOF))
    n = s.stop - s.start
    thetas[:, s] = rng.uniform(-1.0, 1.0, (4000, n)) * rng.uniform(0.0, 4.0, (4000, 1))
    thetas[:10, s] = np.nan
    if n == 3:
        thetas[10:20, s] = rng.normal(0.0, 1e-7, (10, 3))  # the small-angle series
        thetas[20:30, s] = 0.0
        thetas[20:25, s.start] = np.pi / 2  # about x: gimbal lock of Z-X'-Y''
        thetas[25:30, s.start] = -np.pi / 2
    got = rom_kernels.within_anatomical(thetas, rom)
    ref = rom.within(thetas, "anatomical")
    assert got.dtype == bool and got.shape == (4000,)
    assert ref.sum() > 50 and (~ref[30:]).sum() > 50  # both outcomes are exercised
    np.testing.assert_array_equal(got, ref)
    assert not got[:10].any()


def test_within_anatomical_equals_the_reference_on_whole_random_postures():
    rng = np.random.default_rng(14)
    rom = limits.RangeOfMotion.healthy_adult()
    thetas = random_states(rng, 20000) * rng.uniform(0.0, 0.5, (20000, 1))
    got = rom_kernels.within_anatomical(thetas, rom)
    ref = rom.within(thetas, "anatomical")
    assert 0.1 < ref.mean() < 0.9
    np.testing.assert_array_equal(got, ref)
    with pytest.raises(ValueError, match="thetas must have shape"):
        rom_kernels.within_anatomical(thetas[:, :18], rom)


# --- one state at a time: the pose solver's kernels ---------------------------------


def test_pose_jacobian_equals_the_reference_kinematics():
    rng = np.random.default_rng(21)
    sk = skeleton()
    thetas = random_states(rng, 300)
    ref_points = kinematics.forward_kinematics(sk, thetas)
    ref_jac = kinematics.jacobian(sk, thetas)
    for theta, points_ref, jac_ref in zip(thetas, ref_points, ref_jac, strict=True):
        points, jac = pose.pose_jacobian(sk, theta)
        assert points.shape == (N_OBS,) and jac.shape == (N_OBS, N_DOF)
        np.testing.assert_allclose(points, points_ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(jac, jac_ref, rtol=0, atol=TOL)


def test_pose_jacobian_matches_central_differences_along_the_tangent():
    rng = np.random.default_rng(22)
    sk = skeleton()
    h = 1e-6
    for theta in rng.normal(0.0, 1.0, (10, N_DOF)):
        _, jac = pose.pose_jacobian(sk, theta)
        for i in range(N_DOF):
            step = np.zeros(N_DOF)
            step[i] = h
            plus = pose.pose_jacobian(sk, rotations.integrate(theta, step))[0]
            minus = pose.pose_jacobian(sk, rotations.integrate(theta, -step))[0]
            np.testing.assert_allclose(jac[:, i], (plus - minus) / (2 * h), atol=1e-8)


def test_clamp_box_equals_the_attitude_clamp_bit_for_bit():
    rng = np.random.default_rng(23)
    rom = limits.RangeOfMotion.healthy_adult()
    # Scaled random states: inside, outside, and angles beyond pi (canonicalised first).
    thetas = random_states(rng, 2000) * rng.uniform(0.0, 1.5, (2000, 1))
    ref = rom.clamp(thetas, "attitude")
    changed = 0
    for theta, expected in zip(thetas, ref, strict=True):
        got = pose.clamp_box(theta, rom.lower, rom.upper)
        np.testing.assert_array_equal(got, expected)
        changed += not np.array_equal(got, theta)
    assert 200 < changed < 1900  # both branches are exercised


def test_spd_solve_equals_lapack_and_falls_back_on_a_singular_system():
    rng = np.random.default_rng(26)
    chol, out = np.zeros((N_DOF, N_DOF)), np.empty(N_DOF)
    for mu, rtol in ((1e-6, 1e-6), (1e-3, 1e-9), (10.0, 1e-12)):
        jac = rng.normal(size=(30, N_DOF))
        jac[:, 4] = jac[:, 5]  # a rank deficiency, as a straight limb's axial rotation
        system = jac.T @ jac + mu * np.eye(N_DOF)
        rhs = rng.normal(size=N_DOF)
        pose.solve_spd(system, rhs, chol, out)
        np.testing.assert_allclose(out, np.linalg.solve(system, rhs), rtol=rtol, atol=0)
    indefinite = np.diag(np.r_[-1.0, np.ones(N_DOF - 1)])
    rhs = rng.normal(size=N_DOF)
    pose.solve_spd(indefinite, rhs, chol, out)  # not SPD: the LU fallback
    np.testing.assert_allclose(out, np.linalg.solve(indefinite, rhs), rtol=1e-14)


def _near_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rotations at the hard angles (0, tiny, near pi), exact, perturbed and float32."""
    v = _unit(rng, n) * rng.uniform(0.0, np.pi, n)[:, None]
    v[:20] *= 1e-9
    v[20:40] = _unit(rng, 20) * (np.pi - rng.uniform(0.0, 1e-6, 20))[:, None]
    matrices = rotations.exp(v)
    third = n // 3
    matrices[third : 2 * third] += rng.normal(0.0, 1e-9, (third, 3, 3))
    matrices[2 * third :] = matrices[2 * third :].astype(np.float32)  # sensor rounding
    return matrices


def test_log_matrices_equals_scipys_from_matrix_as_rotvec():
    rng = np.random.default_rng(24)
    matrices = _near_rotations(rng, 3000)
    got = matrix_kernels.log_matrices(matrices)
    ref = rotations.log(matrices)
    # As rotations (a half-turn's vector may come out with either sign at pi)...
    apart = rotations.log(np.swapaxes(rotations.exp(got), -1, -2) @ rotations.exp(ref))
    np.testing.assert_allclose(apart, 0.0, atol=TOL)
    # ... and as vectors away from pi.
    away = np.linalg.norm(ref, axis=1) < np.pi - 1e-3
    np.testing.assert_allclose(got[away], ref[away], rtol=0, atol=TOL)
    with pytest.raises(ValueError, match="matrices"):
        matrix_kernels.log_matrices(np.eye(3))


def test_twist_angles_equal_the_revolute_angle():
    rng = np.random.default_rng(25)
    matrices = _near_rotations(rng, 1500)
    for joint in ("r_elbow", "l_knee"):
        got = matrix_kernels.twist_angles(matrices, REVOLUTE_AXES[joint])
        ref = rotations.revolute_angle(joint, matrices)
        np.testing.assert_allclose(rotations.wrap_angle(got - ref), 0.0, atol=TOL)


# --- the benchmark --------------------------------------------------------------------


@pytest.fixture
def one_thread_env(monkeypatch):
    """The thread variables set, so that the benchmark runs in this process."""
    from jointbench.evaluation import benchmark as benchmarks

    for var in benchmarks.THREAD_VARIABLES:
        monkeypatch.setenv(var, "1")
    if hasattr(os, "sched_getaffinity"):
        affinity = os.sched_getaffinity(0)
        yield
        os.sched_setaffinity(0, affinity)  # the benchmark pins the process to one CPU
    else:
        yield


def _json_lines(text: str) -> list[dict]:
    return [json.loads(line) for line in text.splitlines() if line.strip()]


def test_benchmark_main_prints_one_json_line_per_case(one_thread_env, capsys):
    from jointbench.evaluation import benchmark as benchmarks

    argv = ["--estimator", "passthrough", "pf", "--particles", "16", "40", "--frames", "12",
            "--warmup", "2", "--kernels", "--kernel-frames", "3"]  # fmt: skip
    assert benchmarks.main(argv) == 0
    lines = _json_lines(capsys.readouterr().out)
    assert [(r["estimator"], r["params"]) for r in lines] == [
        ("passthrough", {}),
        ("pf", {"particles": 16}),
        ("pf", {"particles": 40}),
        ("kernel-loop", {"kernels": "fast", "particles": 16}),
        ("kernel-loop", {"kernels": "numpy", "particles": 16}),
        ("kernel-loop", {"kernels": "fast", "particles": 40}),
        ("kernel-loop", {"kernels": "numpy", "particles": 40}),
    ]
    for r in lines:
        assert set(r) == set(benchmarks.REQUIRED_KEYS)
        assert r["frames"] == (3 if r["estimator"] == "kernel-loop" else 12)
        assert r["seconds"] > 0
        assert r["frames_per_s"] == pytest.approx(r["frames"] / r["seconds"], rel=1e-3)


def test_benchmark_overrides_and_bad_options(one_thread_env, capsys):
    from jointbench.evaluation import benchmark as benchmarks

    argv = ["--estimator", "pf", "--particles", "8", "--frames", "5", "--warmup", "0",
            "--set", "resampling=systematic"]  # fmt: skip
    assert benchmarks.main(argv) == 0
    (line,) = _json_lines(capsys.readouterr().out)
    assert line["params"] == {"resampling": "systematic", "particles": 8}
    assert benchmarks.main(["--estimator", "nope", "--frames", "5"]) == 2
    assert "unknown estimator 'nope'" in capsys.readouterr().err
    assert benchmarks.main(["--estimator", "pf", "--particles", "0"]) == 2
    assert "--particles" in capsys.readouterr().err
    assert benchmarks.main(["--estimator", "passthrough", "--set", "particles=4"]) == 2
    assert "no timed estimator" in capsys.readouterr().err


def test_integrate_broadcasts_like_the_reference_and_checks_out():
    rng = np.random.default_rng(13)
    origin = rotations.canonical(random_states(rng, 1))[0]
    deltas = rng.normal(0.0, 0.3, (50, N_DOF))
    np.testing.assert_allclose(
        manifold.integrate(origin, deltas), rotations.integrate(origin, deltas), atol=TOL
    )
    single = manifold.integrate(origin, deltas[0])
    assert single.shape == (N_DOF,)
    np.testing.assert_allclose(single, rotations.integrate(origin, deltas[0]), atol=TOL)
    with pytest.raises(ValueError, match="broadcast"):
        manifold.integrate(np.zeros((3, N_DOF)), np.zeros((4, N_DOF)))
    with pytest.raises(ValueError, match="out must be"):
        manifold.integrate(deltas, deltas, out=np.empty((50, N_DOF), dtype=np.float32))
    with pytest.raises(ValueError, match="out must be"):
        kinematics_kernels.forward_kinematics(skeleton(), deltas, out=np.empty((N_OBS, 50)).T)


def test_the_former_fast_module_only_re_exports_and_nothing_imports_it() -> None:
    """``models/fast.py`` is a name kept for other branches: the kernels' public API,
    nothing else, and no module of the package or the benchmarks imports it."""
    import ast
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    for name in fast.__all__:
        assert getattr(fast, name).__module__.startswith("jointbench.models.kernels.")
    for path in [*repo.glob("jointbench/**/*.py"), *repo.glob("benchmarks/*.py")]:
        if path.name == "fast.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module == "jointbench.models":
                assert "fast" not in [a.name for a in node.names], path
            if isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module] if isinstance(node, ast.ImportFrom) else []
                names += [a.name for a in node.names]
                assert "jointbench.models.fast" not in names, path


def test_no_module_calls_another_modules_private_kernel() -> None:
    """``module._name`` attribute access on a jointbench module, anywhere in the package."""
    import ast
    from pathlib import Path

    repo = Path(__file__).resolve().parents[1]
    for path in repo.glob("jointbench/**/*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        modules = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("jointbench"):
                modules |= {a.asname or a.name for a in node.names}
            if isinstance(node, ast.Import):
                modules |= {
                    a.asname or a.name for a in node.names if a.name.startswith("jointbench")
                }
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in modules
                and node.attr.startswith("_")
                and not node.attr.startswith("__")
            ):
                raise AssertionError(f"{path}: {node.value.id}.{node.attr}")


@pytest.mark.parametrize("density", ["gaussian", "student-t"])
def test_point_log_g_equals_the_summed_point_terms(density):
    # The partitioned stages' likelihood: the reference's terms summed over a subset.
    from jointbench.estimators.likelihoods import PointLikelihood

    rng = np.random.default_rng(15)
    sk = skeleton()
    pl = PointLikelihood(
        sk, full_covariance(rng), density, 3.5, forward_kinematics=kinematics.forward_kinematics
    )
    thetas = random_states(rng, 300) * 0.3
    fk = kinematics.forward_kinematics(sk, thetas)
    y = fk[0] + rng.normal(0.0, 0.05, N_OBS)
    mask = np.ones(N_OBS, bool)
    mask[3 * 4 : 3 * 4 + 3] = False  # point 4 untracked
    mask[3 * 7] = False  # point 7 partly observed: left out, as the reference does
    terms = pl.point_terms(thetas, y, mask)
    code = points_kernels.GAUSSIAN if density == "gaussian" else points_kernels.STUDENT_T
    for chosen in ([0, 1, 2, 3, 5, 6, 8, 9, 10, 11], [5], [9, 10, 11], []):
        subset = np.array(chosen, dtype=np.int64)
        got = points_kernels.point_log_g(fk, y, subset, pl.whitening, pl.log_norm, code, pl.dof)
        ref = terms[:, subset].sum(axis=1)
        assert got.shape == (300,)
        np.testing.assert_allclose(got, ref, rtol=1e-13, atol=0)
    fk[3, 0] = np.nan  # a NaN posture is impossible, not poison
    got = points_kernels.point_log_g(fk, y, np.array([0]), pl.whitening, pl.log_norm, code, 3.5)
    assert got[3] == -np.inf and np.isfinite(np.delete(got, 3)).all()


def test_random_walk_on_some_joints_draws_only_their_normals():
    # Partitioned sampling's restricted walk (issue 16): the moved joints integrated by
    # normals drawn for them alone, (N, len(dofs)) in dofs' column order, the others
    # untouched bit for bit, and the generator advanced by exactly those draws.
    from jointbench.estimators import motion

    step_sd = NoiseModel.paper().step_sd
    thetas = random_states(np.random.default_rng(16), 200) * 0.5
    for dofs in (np.r_[0:3], np.r_[3:7], np.r_[11:15, 6], np.arange(N_DOF)):
        rng_ref, rng_some = np.random.default_rng(5), np.random.default_rng(5)
        delta = np.zeros_like(thetas)
        delta[:, dofs] = rng_ref.standard_normal((len(thetas), len(dofs))) * step_sd[dofs]
        want = thetas.copy()
        want[:, dofs] = rotations.integrate(thetas, delta)[:, dofs]
        some = manifold.random_walk(thetas, step_sd, rng_some, dofs=dofs)
        np.testing.assert_allclose(some[:, dofs], want[:, dofs], rtol=0, atol=1e-13)
        np.testing.assert_array_equal(np.delete(some, dofs, 1), np.delete(thetas, dofs, 1))
        assert rng_ref.random() == rng_some.random()
        # The numpy backend's restricted walk draws the same normals.
        rng_numpy = np.random.default_rng(5)
        noise = NoiseModel.paper()
        state = motion.ParticleState(thetas)
        params = motion.MotionParams(compiled=False)
        numpy_some = motion.random_walk_some(state, rng_numpy, noise, params, dofs).thetas
        np.testing.assert_array_equal(numpy_some, want)
    with pytest.raises(ValueError, match="whole joints"):
        manifold.random_walk(thetas, step_sd, np.random.default_rng(5), dofs=np.r_[0:2])


@pytest.mark.parametrize("joint", ["trunk", "r_hip", "l_hip"])
def test_within_anatomical_decides_as_the_reference_on_the_bounds(joint):
    # The kernel's polynomial path hands states near a bound to its exact (libm) path;
    # postures a hair (1e-13 rad) inside, on and outside every bound must be decided as
    # the reference decides them.
    rng = np.random.default_rng(17)
    rom = limits.RangeOfMotion.healthy_adult()
    s = JOINT_SLICES[joint]
    side = "left" if joint.startswith("l_") else "right"
    lo, hi = rom.anatomical_lower[s], rom.anatomical_upper[s]
    rows = []
    for col in range(3):
        for bound in (lo[col], hi[col]):
            for nudge in (-1e-13, 0.0, 1e-13, 2e-9):
                angles = rng.uniform(lo + 0.1, hi - 0.1, (20, 3))
                angles[:, col] = bound + nudge
                rows.append(angles)
    angles = np.concatenate(rows)
    thetas = np.zeros((len(angles), N_DOF))
    thetas[:, s] = rotations.log(rotations.from_anatomical(angles, side))
    got = rom_kernels.within_anatomical(thetas, rom)
    ref = rom.within(thetas, "anatomical")
    assert ref.sum() > 50 and (~ref).sum() > 50
    np.testing.assert_array_equal(got, ref)


def test_draws_around_a_fit_equal_the_numpy_steps_bit_for_bit():
    # The fit proposal's redraw (issue 16): rows of the cloud whose stage DOFs are drawn
    # around the fitted posture, as FitMixture's numpy path computes them.
    step_sd = NoiseModel.paper().step_sd
    rng = np.random.default_rng(17)
    thetas = random_states(rng, 300) * 0.5
    centre = random_states(rng, 1)[0] * 0.5
    index = rng.choice(len(thetas), 60, replace=False)
    for dofs in (np.r_[0:3], np.r_[3:7], np.r_[11:15], np.arange(N_DOF)):
        normals = rng.standard_normal((len(index), len(dofs)))
        scale = 1.5 * step_sd
        delta = np.zeros((len(index), N_DOF))
        delta[:, dofs] = normals * scale[dofs]
        drawn = manifold.integrate(np.tile(centre, (len(index), 1)), delta)
        want = thetas[index]
        want[:, dofs] = drawn[:, dofs]
        got = manifold.draws_around(thetas, index, centre, normals, dofs, scale)
        np.testing.assert_array_equal(got, want)
        # and the numpy reference integrate agrees to rounding
        ref = rotations.integrate(np.tile(centre, (len(index), 1)), delta)
        np.testing.assert_allclose(got[:, dofs], ref[:, dofs], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="normals must have shape"):
        manifold.draws_around(thetas, index, centre, normals[:, :2], np.r_[0:3, 6], step_sd)


def test_systematic_index_equals_the_reference_scheme_bit_for_bit():
    # The stages' resampling (issue 16): the same indices as resampling.systematic for
    # the same offset, on spread-out, peaked and partly zero weights of several sizes.
    from jointbench.estimators import resampling
    from jointbench.models.kernels import resampling as resampling_kernels

    rng = np.random.default_rng(18)
    for n in (1, 7, 64, 512, 1000):
        for spread in (0.1, 3.0, 30.0):
            log_w = rng.standard_normal(n) * spread
            log_w[rng.random(n) < 0.2] = -np.inf
            if not np.isfinite(log_w).any():
                log_w[0] = 0.0
            weights = np.exp(log_w - log_w[np.isfinite(log_w)].max())
            seed = int(rng.integers(1 << 30))
            want = resampling.systematic(weights, np.random.default_rng(seed))
            u = np.random.default_rng(seed).random()
            got = resampling_kernels.systematic_index(weights, u)
            np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="shape"):
        resampling_kernels.systematic_index(np.ones((2, 2)), 0.5)
