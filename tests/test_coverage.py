"""Interval coverage against a gold standard (issue 15): closed forms and simulations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from jointbench.evaluation.scoring import coverage, metrics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF


def _hip_angles(states: np.ndarray) -> np.ndarray:
    return metrics.joint_angles("r_hip", metrics.estimated_rotations(states, "r_hip"))


def test_a_calibrated_gaussian_interval_covers_its_level() -> None:
    rng = np.random.default_rng(1)
    t, sd = 20_000, np.deg2rad([3.0, 5.0, 8.0])
    gold = rng.uniform(-1, 1, (t, 3))
    estimate = gold + rng.normal(0.0, sd, (t, 3))
    inside, counted = coverage.interval_hits(
        gold, coverage.gaussian_intervals(estimate, sd + 0 * estimate)
    )
    frac = inside.sum(0) / counted.sum(0)
    # Binomial SE at n = 20000 is 0.0021: 0.01 is about 5 SE.
    np.testing.assert_allclose(frac, 0.90, atol=0.01)
    # An interval half as wide as it should be is ~59% sure where it says 90%.
    inside, counted = coverage.interval_hits(
        gold, coverage.gaussian_intervals(estimate, 0.5 * sd + 0 * estimate)
    )
    expected = 2 * stats.norm.cdf(0.5 * stats.norm.ppf(0.95)) - 1
    np.testing.assert_allclose(inside.sum(0) / counted.sum(0), expected, atol=0.015)


def test_wrap_and_missing_values() -> None:
    d = np.deg2rad
    gold = d(np.array([[-175.0], [180.0], [0.0], [np.nan]]))
    intervals = d(np.array([[[170.0, 190.0]], [[-10.0, 10.0]], [[-10.0, 10.0]], [[0.0, 1.0]]]))
    inside, counted = coverage.interval_hits(gold, intervals)
    assert inside[:, 0].tolist() == [True, False, True, False]
    assert counted[:, 0].tolist() == [True, True, True, False]
    scored = np.array([True, True, False, True])
    inside, counted = coverage.interval_hits(gold, intervals, scored)
    assert counted[:, 0].tolist() == [True, True, False, False]
    with pytest.raises(ValueError, match="shape"):
        coverage.interval_hits(gold, intervals[:, :, :1])


def test_covariance_intervals_match_monte_carlo_through_the_angle_map() -> None:
    rng = np.random.default_rng(2)
    state = np.zeros(N_DOF)
    state[JOINT_SLICES["r_hip"]] = [0.2, -0.1, 0.6]  # a flexed, rotated hip
    a = rng.normal(size=(N_DOF, N_DOF))
    cov = np.deg2rad(2.0) ** 2 * (a @ a.T / N_DOF + np.eye(N_DOF))
    intervals = coverage.covariance_intervals(state[None], cov[None], _hip_angles)
    # Sample the state's tangent space and push the samples through the same map.
    deltas = rng.multivariate_normal(np.zeros(N_DOF), cov, size=40_000)
    from jointbench.models import rotations

    samples = _hip_angles(rotations.integrate(np.broadcast_to(state, deltas.shape), deltas))
    mc_sd = samples.std(axis=0)
    fd_sd = (intervals[0, :, 1] - intervals[0, :, 0]) / (2 * stats.norm.ppf(0.95))
    np.testing.assert_allclose(fd_sd, mc_sd, rtol=0.05)
    inside, counted = coverage.interval_hits(
        samples, np.broadcast_to(intervals, (len(samples), 3, 2))
    )
    np.testing.assert_allclose(inside.mean(0), 0.90, atol=0.01)
    # A NaN covariance leaves the frame without an interval.
    nan_rows = coverage.covariance_intervals(
        state[None], np.full_like(cov, np.nan)[None], _hip_angles
    )
    assert np.isnan(nan_rows).all()


def test_particle_intervals_are_weighted_quantiles_even_across_the_wrap() -> None:
    rng = np.random.default_rng(3)
    n = 50_000
    angles = rng.normal(0.0, 0.1, (n, 2))
    angles[:, 1] = np.angle(np.exp(1j * (np.pi + angles[:, 1])))  # around ±180°
    got = coverage.particle_intervals(angles, np.ones(n))
    half = stats.norm.ppf(0.95) * 0.1
    np.testing.assert_allclose(got[0], [-half, half], atol=0.005)
    # The centre may come out as +π or -π: compare modulo 2π, and the width as is.
    np.testing.assert_allclose(np.angle(np.exp(1j * (got[1] - np.pi))), [-half, half], atol=0.005)
    assert got[1, 1] - got[1, 0] == pytest.approx(2 * half, abs=0.005)
    # Weights count: two particles, the heavy one holds 95% of the mass.
    got = coverage.particle_intervals(np.array([[0.0], [1.0]]), np.array([0.95, 0.05]))
    np.testing.assert_allclose(got[0], [0.0, 0.0], atol=1e-12)  # unweighted: [0, 1]


def test_coverage_table_weighs_subjects_equally_and_also_pools_frames() -> None:
    def record(subject: str, hits: int, n: int) -> coverage.CoverageRecord:
        inside = np.zeros((n, 1), bool)
        inside[:hits] = True
        return coverage.CoverageRecord(subject, "pf", "r_knee", inside, np.ones((n, 1), bool))

    table = coverage.coverage_table([record("s01", 9, 10), record("s02", 50, 100)])
    subjects = list(table["subject"])
    cov = dict(zip(subjects, table["coverage"], strict=True))
    assert cov["s01"] == pytest.approx(0.9) and cov["s02"] == pytest.approx(0.5)
    i = subjects.index("all")
    assert table["coverage"][i] == pytest.approx(0.7)  # mean of the subjects
    assert table["coverage_frames"][i] == pytest.approx(59 / 110)
    assert table["n_frames"][i] == 110
    assert set(table["component"]) == {"flexion"}
