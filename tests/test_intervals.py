"""Per-angle intervals: the filters report them without changing their states, and the
harness scores their coverage (issue 15, honest uncertainty)."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import intervals, registry
from jointbench.estimators.base import run
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.scoring import coverage, metrics
from jointbench.evaluation.scoring.score import interval_map
from jointbench.evaluation.studies.units import UnitResult, load_unit, save_unit
from jointbench.evaluation.tables import Table
from jointbench.testing.recordings import noiseless_recording
from jointbench.types.contract import INTERVAL_LEVEL, IntervalMap

JOINTS = ("r_hip", "r_knee")


def _noisy(n_frames: int = 25, sd: float = 0.02, seed: int = 3):
    obs, cal, truth = noiseless_recording(n_frames)
    rng = np.random.default_rng(seed)
    noisy = type(obs)(
        time=obs.time,
        points=obs.points + rng.normal(0.0, sd, obs.points.shape),
        tracked=obs.tracked,
        segment_rotations=obs.segment_rotations,
    )
    return noisy, cal, truth


def _run(name: str, params: dict, imap: IntervalMap | None, seed: int = 0):
    obs, cal, truth = _noisy()
    est = registry.build(name, params)
    return run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(seed), imap), truth


FILTERS = [("pf", {"particles": 128}), ("ukf", {})]


@pytest.mark.parametrize(("name", "params"), FILTERS)
def test_intervals_are_additions_the_states_do_not_change(name, params):
    with_iv, _ = _run(name, params, interval_map(JOINTS))
    without, _ = _run(name, params, None)
    np.testing.assert_array_equal(with_iv.states, without.states)
    assert without.intervals is None
    assert with_iv.interval_joints == JOINTS
    assert with_iv.intervals.shape == (len(with_iv), len(JOINTS), 3, 2)


@pytest.mark.parametrize(("name", "params"), FILTERS)
def test_filter_intervals_are_ordered_and_hold_the_filter_estimate(name, params):
    traj, _ = _run(name, params, interval_map(JOINTS))
    bounds = traj.intervals
    assert np.isfinite(bounds).all()
    width = bounds[..., 1] - bounds[..., 0]
    assert (width >= 0).all() and (width < 2 * np.pi).all()
    # The knee is a 1-DOF joint: its abduction and rotation are certain (zero width).
    np.testing.assert_array_equal(width[:, 1, 1:], 0.0)
    moving = width[:, [0, 0, 0, 1], [0, 1, 2, 0]]
    if name == "ukf":
        assert (moving > 0).all()  # a Gaussian belief is never a point
    else:
        # The PF collapses to one particle at some frames (ESS about 1 under this noise:
        # an honest zero width), but not at all of them.
        assert (moving > 0).mean() > 0.3
    # The estimate's own angles sit inside its interval (the mean of a unimodal belief),
    # up to 0.5°: when one particle holds over 95% of the weight the equal-tailed interval
    # is that particle alone and the weighted mean sits a fraction of a degree off it.
    # A wrong sign or joint would put it tens of degrees out.
    for j, joint in enumerate(JOINTS):
        est = metrics.joint_angles(joint, metrics.estimated_rotations(traj.states, joint))
        padded = bounds[:, j] + np.deg2rad([-0.5, 0.5])
        inside, counted = coverage.interval_hits(est, padded)
        assert counted.all()
        assert inside.all(), (joint, inside.mean())


def test_deterministic_estimators_report_no_interval():
    traj, _ = _run("geometric", {}, interval_map(JOINTS))
    assert traj.intervals is None


def test_covariance_interval_is_mean_plus_minus_z_sd_for_a_linear_map():
    # At the zero state the tangent step is the state change: the Jacobian of the first
    # three coordinates is the identity, so the interval is x ± z·sqrt(diag P).
    imap = IntervalMap(joints=("a",), angles=lambda s: np.asarray(s)[:, None, :3])
    rng = np.random.default_rng(0)
    a = rng.normal(size=(19, 19))
    cov = a @ a.T * 1e-3
    out = intervals.covariance_interval(np.zeros(19), cov, imap)
    half = 1.6448536 * np.sqrt(np.diag(cov)[:3])
    np.testing.assert_allclose(out[0, :, 0], -half, rtol=1e-5)
    np.testing.assert_allclose(out[0, :, 1], half, rtol=1e-5)


def test_particle_intervals_are_weighted_quantiles():
    values = np.linspace(0.0, 1.0, 1001)[:, None]
    out = intervals.particle_intervals(values, np.ones(1001))
    np.testing.assert_allclose(out[0], [0.05, 0.95], atol=2e-3)
    # Weight on the upper half only: the interval moves there.
    out = intervals.particle_intervals(values, (values[:, 0] >= 0.5).astype(float))
    np.testing.assert_allclose(out[0], [0.525, 0.975], atol=2e-3)


def _searchsorted_bounds(angles, weights, level):
    """The weighted quantile bounds column by column with np.searchsorted (the definition)."""
    w = weights / weights.sum()
    centre = np.angle(w @ np.exp(1j * angles))
    diff = np.angle(np.exp(1j * (angles - centre)))
    order = np.argsort(diff, axis=0)
    sorted_diff = np.take_along_axis(diff, order, axis=0)
    cdf = np.cumsum(w[order], axis=0)
    tail, last = (1.0 - level) / 2.0, len(w) - 1
    out = np.empty((angles.shape[1], 2))
    for k in range(angles.shape[1]):
        lo = min(int(np.searchsorted(cdf[:, k], tail, side="left")), last)
        hi = min(int(np.searchsorted(cdf[:, k], 1.0 - tail, side="left")), last)
        out[k] = (sorted_diff[lo, k], sorted_diff[hi, k])
    return out, centre


@pytest.mark.parametrize("seed", range(6))
def test_particle_intervals_pick_the_searchsorted_quantiles(seed):
    # The vectorised bound search picks the same particles as a per-column searchsorted,
    # on clouds from spread to collapsed (a few particles carry all the weight).
    rng = np.random.default_rng(seed)
    n, k = int(rng.integers(2, 600)), int(rng.integers(1, 30))
    angles = rng.normal(0.0, rng.uniform(0.01, 3.0), (n, k))
    weights = rng.random(n) ** (1 + 10 * seed)
    level = float(rng.uniform(0.05, 0.99))
    offsets, centre = _searchsorted_bounds(angles, weights, level)
    got = intervals.particle_intervals(angles, weights, level)
    np.testing.assert_allclose(got - centre[:, None], offsets, atol=1e-12)


def test_particle_intervals_span_the_wrap_the_short_way():
    rng = np.random.default_rng(1)
    angles = np.angle(np.exp(1j * (np.pi + rng.normal(0.0, 0.05, (500, 1)))))
    lo, hi = intervals.particle_intervals(angles, np.ones(500))[0]
    assert hi - lo < 0.3  # not the whole circle the long way round
    inside, _ = coverage.interval_hits(
        np.array([[-np.pi + 0.01], [0.0]]), np.array([[[lo, hi]]] * 2)
    )
    assert inside[:, 0].tolist() == [True, False]


def test_unit_files_store_the_intervals(tmp_path):
    bounds = np.arange(5 * 3 * 2, dtype=float).reshape(5, 3, 2)
    result = UnitResult(unit_id="u", status="ok", meta={}, intervals={"r_knee": bounds})
    back = load_unit(save_unit(tmp_path, result))
    np.testing.assert_array_equal(back.intervals["r_knee"], bounds)
    assert load_unit(save_unit(tmp_path, UnitResult("v", "ok", {}))).intervals == {}


def _frames(
    subject: str, estimator: str, inside: list[bool], component: str = "flexion", width=10.0
) -> Table:
    n = len(inside)
    gold = np.where(inside, 5.0, 50.0)
    has = estimator != "geometric"
    return Table(
        {
            "subject": np.full(n, subject, dtype=object),
            "estimator": np.full(n, estimator, dtype=object),
            "side": np.full(n, "right", dtype=object),
            "joint": np.full(n, "knee", dtype=object),
            "component": np.full(n, component, dtype=object),
            "gold": gold,
            "lower": np.full(n, 0.0 if has else np.nan),
            "upper": np.full(n, width if has else np.nan),
        }
    )


def test_coverage_from_frames_weighs_subjects_equally():
    frames = Table.concat(
        [
            _frames("s1", "pf", [True] * 9 + [False]),
            _frames("s2", "pf", [True] * 15 + [False] * 15),
            _frames("s1", "geometric", [True] * 4),
            # the knee's abduction is fixed by the model: zero width, no coverage row
            _frames("s1", "pf", [False] * 5, component="abduction", width=0.0),
        ]
    )
    table = coverage.coverage_from_frames(frames)
    assert set(table["estimator"].tolist()) == {"pf"}  # no interval, no coverage row
    assert set(table["component"].tolist()) == {"flexion"}
    rows = {s: i for i, s in enumerate(table["subject"].tolist())}
    assert table["coverage"][rows["s1"]] == pytest.approx(0.9)
    assert table["coverage"][rows["s2"]] == pytest.approx(0.5)
    assert table["coverage"][rows["all"]] == pytest.approx(0.7)
    assert table["coverage_frames"][rows["all"]] == pytest.approx(24 / 40)
    assert table["width_deg"][rows["all"]] == pytest.approx(10.0)
    assert table["nominal"][0] == INTERVAL_LEVEL


def test_report_section_flags_an_overconfident_filter():
    from jointbench.evaluation.reporting.coverage_md import coverage_md

    frames = Table.concat(
        [_frames("s1", "pf", [True] * 6 + [False] * 4), _frames("s1", "ukf", [True] * 10)]
    )
    lines = coverage_md({"coverage": coverage.coverage_from_frames(frames)})
    text = "\n".join(lines)
    assert "| pf | knee | flexion | 60% | 10 | 10.0 |" in text
    assert "| ukf | knee | flexion | 100% | 10 | 10.0 |" in text
    flagged = [line for line in lines if line.startswith("Overconfident")]
    assert flagged == ["Overconfident (coverage below 80%): pf knee flexion (60%)."]
    assert coverage_md({}) == []
