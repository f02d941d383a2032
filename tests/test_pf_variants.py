"""The particle filter's variants (issue 8): each runs, is seeded, recovers synthetic motion,
and reduces to the paper's filter where it should; the shipped pf-real config runs on data."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from jointbench.estimators import motion, registry
from jointbench.estimators.base import Observations, run, stream
from jointbench.estimators.likelihoods import PointLikelihood, body_partitions
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf import GaussianLikelihood, ParticleFilter, tempering_increment
from jointbench.models import rotations
from jointbench.models.calibration import Calibration
from jointbench.models.kinematics import forward_kinematics
from jointbench.models.skeleton import JOINT_SLICES, N_DOF, N_OBS, N_POINTS, Skeleton
from jointbench.testing.recordings import noiseless_recording, rms_deg, smooth_states

RATE_HZ = 30.0
REPO = Path(__file__).resolve().parents[1]
CONFIGS = REPO / "jointbench" / "configs"
SAMPLE = REPO.parent / "shared" / "data" / "ui-prmd"

#: Every variant on its own (and all together), with few particles to stay fast.
VARIANTS = {
    "partitioned": {"sampling": "partitioned"},
    "anneal": {"anneal_layers": 3},
    "student-t": {"likelihood": "student-t", "dof": 4.0},
    "fit-dls": {"fit_fraction": 0.2, "fit_source": "dls", "fit_iterations": 3},
    "fit-geometric": {"fit_fraction": 0.2, "fit_source": "geometric"},
    "smoothing": {"smoothing_lag": 4},
    "constant-velocity": {"motion": "constant-velocity", "damping": 0.8},
    "anatomical-ess": {"rom_space": "anatomical", "trigger": "ess"},
    "blockdiag": {"likelihood": "gaussian-blockdiag"},
    "numpy-backend": {"compiled": False},
    "everything": {
        "sampling": "partitioned",
        "anneal_layers": 2,
        "likelihood": "student-t",
        "fit_fraction": 0.1,
        "smoothing_lag": 3,
        "motion": "constant-velocity",
        "rom_space": "anatomical",
        "trigger": "ess",
        "obs_scale": 2.0,
    },
}

#: Recovery tolerances (rad, RMS over the 19 DOF), where one differs from the paper
#: filter's ``ParticleFilter.recovery_tolerance``. Constant velocity on Table 1's noise
#: and 96 particles: the cloud is degenerate (ESS 1-5) and a resampled velocity carries
#: its error on for ~1/(1-d) frames; measured 9-14 deg over seeds 5-7 (hips and knees
#: 6-13 deg).
TOLERANCES = {"constant-velocity": 0.3}


def recording(truth: np.ndarray, noise_sd: float = 0.0, seed: int = 0):
    """Observations of ``truth`` (with isotropic noise of ``noise_sd`` metres) and a
    calibration at its first frame."""
    skeleton = Skeleton.default()
    n = len(truth)
    points = forward_kinematics(skeleton, truth).reshape(n, N_POINTS, 3)
    if noise_sd > 0:
        points = points + np.random.default_rng(seed).normal(0.0, noise_sd, points.shape)
    obs = Observations(np.arange(n) / RATE_HZ, points, np.ones((n, N_POINTS), bool))
    cal = Calibration(skeleton=skeleton, theta0=truth[0].copy(), body_R_sensor=np.eye(3))
    return obs, cal


@pytest.fixture(scope="module")
def noiseless():
    truth = smooth_states(30)
    obs, cal = recording(truth)
    return obs, cal, truth


def _run(est, obs, cal, seed=0, noise=None):
    return run(est, obs, cal, noise or NoiseModel.paper(), np.random.default_rng(seed))


# --- every variant ------------------------------------------------------------------


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_variant_is_seeded_and_recovers_noiseless_motion(noiseless, variant) -> None:
    obs, cal, truth = noiseless
    params = VARIANTS[variant]
    a = _run(ParticleFilter(particles=96, **params), obs, cal, seed=5)
    b = _run(ParticleFilter(particles=96, **params), obs, cal, seed=5)
    c = _run(ParticleFilter(particles=96, **params), obs, cal, seed=6)
    np.testing.assert_array_equal(a.states, b.states)
    assert not np.array_equal(a.states, c.states)
    assert np.all(np.isfinite(a.states))
    keys = {k for k, v in a.diagnostics.items() if np.all(np.isfinite(v))}
    assert {"ess", "log_likelihood", "resampled", "clamped"} <= set(a.diagnostics)
    assert "ess" in keys
    tolerance = TOLERANCES.get(variant, ParticleFilter.recovery_tolerance)
    assert rms_deg(a.states, truth) < np.rad2deg(tolerance)


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"sampling": "hierarchical-ish"}, "sampling"),
        ({"likelihood": "cauchy"}, "likelihood"),
        ({"dof": 0.0}, "dof"),
        ({"obs_scale": -1.0}, "obs_scale"),
        ({"step_scale": 0}, "step_scale"),
        ({"anneal_layers": 0}, "anneal_layers"),
        ({"anneal_ess": 1.0}, "anneal_ess"),
        ({"anneal_jitter": -0.1}, "anneal_jitter"),
        ({"fit_fraction": 1.0}, "fit_fraction"),
        ({"fit_source": "vicon"}, "fit_source"),
        ({"fit_spread": -1.0}, "fit_spread"),
        ({"fit_iterations": 0}, "fit_iterations"),
        ({"smoothing_lag": -2}, "smoothing_lag"),
    ],
)
def test_check_params_names_the_new_parameters(params, named) -> None:
    with pytest.raises(ValueError, match=named):
        ParticleFilter(**params).check_params()


@pytest.mark.parametrize(
    ("params", "named", "setting"),
    [
        ({"ess_threshold": 0.3}, "ess_threshold", "trigger='always'"),
        ({"rom_redraws": 2, "rom_trimming": "clamp"}, "rom_redraws", "rom_trimming='clamp'"),
        ({"rom_space": "anatomical", "rom_trimming": "none"}, "rom_space", "rom_trimming='none'"),
        ({"damping": 0.5}, "damping", "motion='random-walk'"),
        ({"dof": 8.0}, "dof", "likelihood='gaussian'"),
        ({"anneal_ess": 0.3}, "anneal_ess", "anneal_layers=1"),
        ({"anneal_jitter": 3.0}, "anneal_jitter", "anneal_layers=1"),
        ({"fit_source": "geometric"}, "fit_source", "fit_fraction=0.0"),
        ({"fit_spread": 2.0}, "fit_spread", "fit_fraction=0.0"),
        ({"fit_iterations": 3}, "fit_iterations", "fit_fraction=0.0"),
    ],
)
def test_a_parameter_that_does_not_apply_is_an_error(params, named, setting) -> None:
    with pytest.raises(ValueError, match=f"^{named}=.* does not apply with {setting}"):
        ParticleFilter(**params).check_params()
    with pytest.raises(registry.ConfigError, match=named):
        registry.build("pf", params)


def test_inapplicable_parameters_at_their_defaults_still_load() -> None:
    """Spelling out a default that does not apply is allowed (``to_config`` writes every
    parameter, and the written config must load)."""
    pf = ParticleFilter(damping=0.9, dof=4.0, ess_threshold=0.5, fit_iterations=10)
    pf.check_params()
    assert registry.build("pf", pf.get_params()).get_params() == pf.get_params()


@pytest.mark.parametrize("path", sorted((CONFIGS / "estimators").glob("pf*.toml")), ids=str)
def test_shipped_pf_configs_load_and_build(path) -> None:
    """Each shipped config loads without a warning: the partitioned ones name the
    point-wise likelihood they use (``"gaussian-blockdiag"``) rather than imply it."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est = registry.from_config(path)
    assert isinstance(est, ParticleFilter)
    assert [str(w.message) for w in caught] == []
    if est.sampling == "partitioned":
        assert est.likelihood == "gaussian-blockdiag"


def test_gaussian_under_partitioned_sampling_is_the_blockdiag_likelihood_said_aloud(
    noiseless,
) -> None:
    """The point-wise Gaussian is never chosen silently: under partitioned sampling
    ``"gaussian"`` warns, and gives exactly the explicit ``"gaussian-blockdiag"``."""
    obs, cal, _ = noiseless
    with pytest.warns(UserWarning, match="covariances between points dropped"):
        implicit = _run(ParticleFilter(particles=48, sampling="partitioned"), obs, cal, seed=1)
    explicit = _run(
        ParticleFilter(particles=48, sampling="partitioned", likelihood="gaussian-blockdiag"),
        obs,
        cal,
        seed=1,
    )
    np.testing.assert_array_equal(implicit.states, explicit.states)


def test_blockdiag_differs_from_the_full_gaussian_on_a_correlated_sigma(noiseless) -> None:
    """With cross-point covariances the two Gaussians are different models."""
    obs, cal, _ = noiseless
    rng = np.random.default_rng(0)
    a = rng.normal(size=(N_OBS, N_OBS)) * 0.02
    noise = NoiseModel(NoiseModel.paper().step_sd, a @ a.T + np.eye(N_OBS) * 1e-3)
    full = _run(ParticleFilter(particles=48), obs, cal, seed=1, noise=noise)
    blocks = _run(
        ParticleFilter(particles=48, likelihood="gaussian-blockdiag"), obs, cal, seed=1, noise=noise
    )
    assert not np.allclose(full.diagnostics["log_likelihood"], blocks.diagnostics["log_likelihood"])


def test_the_new_hyperparameters_default_to_the_papers_filter() -> None:
    pf = ParticleFilter()
    assert (pf.sampling, pf.anneal_layers, pf.likelihood) == ("joint", 1, "gaussian")
    assert (pf.fit_fraction, pf.smoothing_lag) == (0.0, 0)
    # The compiled kernels are the default implementation, not a different model.
    assert pf.compiled is True
    assert (pf.step_scale, pf.obs_scale) == (1.0, 1.0)


# --- reductions to the paper's filter -------------------------------------------------


def test_partitioned_likelihood_terms_multiply_to_the_plain_likelihood() -> None:
    """With a Σy block-diagonal by point (Table 1 is diagonal), the partitions' terms sum
    (their likelihoods multiply) to the paper's full Gaussian, missing points included."""
    skeleton = Skeleton.default()
    cov = NoiseModel.paper().obs_cov
    rng = np.random.default_rng(1)
    particles = rotations.integrate(
        np.tile(smooth_states(1)[0], (50, 1)), rng.normal(0, 0.2, (50, N_DOF))
    )
    y = forward_kinematics(skeleton, smooth_states(1))[0] + rng.normal(0, 0.03, N_OBS)
    mask = np.ones(N_OBS, bool)
    mask[3 * 4 : 3 * 5] = False  # l_elbow missing
    terms = PointLikelihood(skeleton, cov).point_terms(particles, y, mask)
    parts = body_partitions()
    by_partition = np.stack([terms[:, p.points].sum(axis=1) for p in parts], axis=1)
    full = GaussianLikelihood(skeleton, cov)(particles, y, mask)
    np.testing.assert_allclose(by_partition.sum(axis=1), full, rtol=1e-10, atol=1e-9)
    # The partitions cover every DOF and every point exactly once.
    assert sorted(np.concatenate([p.dofs for p in parts]).tolist()) == list(range(N_DOF))
    assert sorted(np.concatenate([p.points for p in parts]).tolist()) == list(range(N_POINTS))


def test_point_likelihood_is_the_product_of_the_points_marginals() -> None:
    """On a full Σy, the point-wise Gaussian is the full Gaussian of the block-diagonal Σy."""
    skeleton = Skeleton.default()
    rng = np.random.default_rng(2)
    a = rng.normal(size=(N_OBS, N_OBS)) * 0.01
    cov = a @ a.T + np.eye(N_OBS) * 1e-4
    blocks = np.zeros_like(cov)
    for k in range(N_POINTS):
        s = slice(3 * k, 3 * k + 3)
        blocks[s, s] = cov[s, s]
    particles = rng.normal(0, 0.3, (20, N_DOF))
    y = rng.normal(0, 0.3, N_OBS)
    mask = np.ones(N_OBS, bool)
    got = PointLikelihood(skeleton, cov)(particles, y, mask)
    want = GaussianLikelihood(skeleton, blocks)(particles, y, mask)
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_one_annealing_layer_at_exponent_one_is_the_plain_filter(noiseless) -> None:
    obs, cal, _ = noiseless
    plain = _run(ParticleFilter(particles=64), obs, cal, seed=3)
    one = _run(ParticleFilter(particles=64, anneal_layers=1), obs, cal, seed=3)
    np.testing.assert_array_equal(plain.states, one.states)
    # Five layers allowed, but a target ESS below one particle is met at once: the
    # adaptive schedule takes the whole exponent in its first layer.
    collapsed = _run(
        ParticleFilter(particles=64, anneal_layers=5, anneal_ess=1e-6), obs, cal, seed=3
    )
    np.testing.assert_array_equal(plain.states, collapsed.states)
    assert np.all(collapsed.diagnostics["layers"] == 1)


def test_annealing_keeps_more_particles_alive_than_one_layer(noiseless) -> None:
    obs, cal, _ = noiseless
    plain = _run(ParticleFilter(particles=128, sampling="partitioned"), obs, cal, seed=4)
    annealed = _run(
        ParticleFilter(particles=128, sampling="partitioned", anneal_layers=4, anneal_ess=0.5),
        obs,
        cal,
        seed=4,
    )
    assert np.mean(annealed.diagnostics["layers"]) > 5  # more than one layer per stage
    assert np.mean(annealed.diagnostics["ess"]) > np.mean(plain.diagnostics["ess"])


def test_tempering_increment_meets_the_target_ess() -> None:
    rng = np.random.default_rng(0)
    n = 500
    log_w = np.full(n, -np.log(n))
    log_g = rng.normal(0, 30.0, n)
    step = tempering_increment(log_w, log_g, 1.0, 0.5 * n)
    w = np.exp(step * log_g - np.max(step * log_g))
    assert 0 < step < 1
    assert (w.sum() ** 2 / (w @ w)) == pytest.approx(0.5 * n, rel=1e-3)
    assert tempering_increment(log_w, np.zeros(n), 0.7, 0.5 * n) == 0.7


def test_student_t_tends_to_the_gaussian_as_its_dof_grows() -> None:
    skeleton = Skeleton.default()
    cov = NoiseModel.paper().obs_cov
    rng = np.random.default_rng(3)
    particles = rng.normal(0, 0.2, (30, N_DOF))
    y = forward_kinematics(skeleton, np.zeros((1, N_DOF)))[0] + rng.normal(0, 0.02, N_OBS)
    mask = np.ones(N_OBS, bool)
    gauss = PointLikelihood(skeleton, cov, "gaussian")(particles, y, mask)
    gaps = [
        np.max(np.abs(PointLikelihood(skeleton, cov, "student-t", nu)(particles, y, mask) - gauss))
        for nu in (3.0, 30.0, 300.0, 3e5)
    ]
    assert all(a > b for a, b in zip(gaps, gaps[1:], strict=False))
    np.testing.assert_allclose(
        PointLikelihood(skeleton, cov, "student-t", 1e9)(particles, y, mask), gauss, rtol=1e-5
    )


def test_student_t_bounds_the_cost_of_one_glitching_point() -> None:
    skeleton = Skeleton.default()
    cov = NoiseModel.paper().obs_cov
    theta = np.zeros((1, N_DOF))
    y = forward_kinematics(skeleton, theta)[0]
    glitch = y.copy()
    glitch[3 * 8 : 3 * 9] += 0.5  # the right foot 87 cm off
    mask = np.ones(N_OBS, bool)
    drop = {}
    for density in ("gaussian", "student-t"):
        lik = PointLikelihood(skeleton, cov, density, 4.0)
        drop[density] = float(lik(theta, y, mask)[0] - lik(theta, glitch, mask)[0])
    assert drop["student-t"] < 30 < drop["gaussian"]


def test_restricted_motion_moves_only_its_dofs() -> None:
    rng = np.random.default_rng(0)
    state = motion.ParticleState(rng.normal(0, 0.2, (40, N_DOF)), rng.normal(0, 0.01, (40, N_DOF)))
    dofs = body_partitions()[3].dofs
    moved = motion.restricted(motion.MOTION_MODELS["constant-velocity"], dofs).propagate(
        state, rng, NoiseModel.paper(), motion.MotionParams(damping=0.5)
    )
    others = np.setdiff1d(np.arange(N_DOF), dofs)
    np.testing.assert_array_equal(moved.thetas[:, others], state.thetas[:, others])
    np.testing.assert_array_equal(moved.velocities[:, others], state.velocities[:, others])
    assert np.all(moved.thetas[:, dofs] != state.thetas[:, dofs])


@pytest.mark.parametrize("variant", sorted(set(VARIANTS) - {"numpy-backend"}))
def test_numba_and_numpy_backends_agree_on_every_variant(noiseless, variant) -> None:
    """Same seed, same draws: the compiled kernels give the numpy backend's filter to
    rounding, on every variant (resampling indexes included: the states would jump
    otherwise)."""
    obs, cal, _ = noiseless
    params = {**VARIANTS[variant], "particles": 64}
    numba = _run(ParticleFilter(compiled=True, **params), obs, cal, seed=2)
    numpy = _run(ParticleFilter(compiled=False, **params), obs, cal, seed=2)
    np.testing.assert_allclose(numba.states, numpy.states, rtol=0, atol=1e-8)
    np.testing.assert_array_equal(numba.diagnostics["resampled"], numpy.diagnostics["resampled"])
    np.testing.assert_allclose(
        numba.diagnostics["log_likelihood"], numpy.diagnostics["log_likelihood"], rtol=1e-9
    )


def _compiled_modules():
    """Every module holding numba kernels the particle filter could call."""
    from jointbench.models.kernels import (
        estimate,
        kinematics,
        likelihood,
        manifold,
        matrices,
        pose,
        resampling,
        scalar,
    )

    return [estimate, kinematics, likelihood, manifold, matrices, pose, resampling, scalar]


@pytest.mark.parametrize("variant", ["numpy-backend", "everything", "fit-geometric", "student-t"])
def test_the_numpy_backend_calls_nothing_compiled(noiseless, monkeypatch, variant) -> None:
    """Every public and private callable of the compiled modules made to raise: the
    numpy backend still runs (and the compiled one does not, so the trap works)."""
    obs, cal, _ = noiseless

    def trap(*args, **kwargs):
        raise AssertionError("a compiled kernel was called on the numpy backend")

    for module in _compiled_modules():
        for name in dir(module):
            value = getattr(module, name)
            if callable(value) and not name.startswith("__"):
                if getattr(value, "__module__", "").startswith("jointbench.models.kernels"):
                    monkeypatch.setattr(module, name, trap)
    params = {**VARIANTS[variant], "particles": 32, "compiled": False}
    traj = _run(ParticleFilter(**params), obs, cal, seed=0)
    assert np.all(np.isfinite(traj.states))
    with pytest.raises(AssertionError, match="compiled kernel"):
        _run(ParticleFilter(**{**params, "compiled": True}), obs, cal, seed=0)


# --- smoothing and the fit proposal ---------------------------------------------------


def test_fixed_lag_smoothing_reduces_the_error_of_a_noisy_recording() -> None:
    """Kitagawa's fixed-lag smoother on a recording with 5 cm noise and a matched Σy.

    Only where the ancestry survives the lag: with the ESS trigger, one stage and a
    cloud that is not degenerate. (With partitioned sampling the five resamplings per
    frame leave ~5 distinct ancestors 8 frames back, and the smoothed estimate is then
    no better than the filter's: measured, see the issue-8 report.)
    """
    truth = smooth_states(60)
    obs, cal = recording(truth, noise_sd=0.05, seed=7)
    noise = NoiseModel(NoiseModel.paper().step_sd * 0.3, np.eye(N_OBS) * 0.05**2)
    errors = {}
    for lag in (0, 10):
        est = ParticleFilter(
            particles=512,
            resampling="systematic",
            trigger="ess",
            ess_threshold=0.3,
            smoothing_lag=lag,
            compiled=True,
            covariance=False,
        )
        errors[lag] = np.mean(
            [rms_deg(_run(est, obs, cal, seed=s, noise=noise).states, truth) for s in (0, 1)]
        )
    assert errors[10] < errors[0]


def test_smoothing_revises_only_the_last_frames_estimates(noiseless) -> None:
    obs, cal, _ = noiseless
    filtered = _run(ParticleFilter(particles=64), obs, cal, seed=1)
    smoothed = _run(ParticleFilter(particles=64, smoothing_lag=3), obs, cal, seed=1)
    # Smoothing draws nothing: the filter's last frame (nothing after it) is unchanged,
    # every earlier frame is revised.
    np.testing.assert_array_equal(smoothed.states[-1], filtered.states[-1])
    assert not np.array_equal(smoothed.states[:-1], filtered.states[:-1])
    np.testing.assert_array_equal(smoothed.diagnostics["ess"], filtered.diagnostics["ess"])


def test_smoothing_never_mutates_a_returned_estimate(noiseless) -> None:
    """The streamed estimates stay the filtered ones; run() assembles the smoothed
    trajectory from the smoother's own new estimates."""
    obs, cal, _ = noiseless
    est = ParticleFilter(particles=64, smoothing_lag=3)
    streamed, copies = [], []
    for e in stream(est, obs.frames(), cal, NoiseModel.paper(), np.random.default_rng(1)):
        streamed.append(e)
        copies.append(e.state.copy())
    for e, c in zip(streamed, copies, strict=True):
        np.testing.assert_array_equal(e.state, c)
    filtered = _run(ParticleFilter(particles=64), obs, cal, seed=1)
    np.testing.assert_array_equal(np.stack(copies), filtered.states)
    revised = est.revisions()
    assert sorted(revised) == list(range(len(obs) - 1))
    assert all(revised[i] is not streamed[i] for i in revised)
    smoothed = _run(ParticleFilter(particles=64, smoothing_lag=3), obs, cal, seed=1)
    np.testing.assert_array_equal(smoothed.states[:-1], [revised[i].state for i in sorted(revised)])


def test_fit_proposal_follows_a_fast_movement_the_random_walk_cannot() -> None:
    """A knee moving 90 deg in a second (3 deg a frame against Table 1's 1.3 deg steps)."""
    truth = smooth_states(30)
    truth[:, JOINT_SLICES["r_knee"].start] = np.deg2rad(10 + 90 * np.arange(30) / 30)
    obs, cal = recording(truth)
    knee = [JOINT_SLICES["r_knee"].start]
    plain = _run(ParticleFilter(particles=128), obs, cal, seed=0)
    fit = _run(ParticleFilter(particles=128, fit_fraction=0.2, fit_iterations=5), obs, cal, seed=0)
    assert rms_deg(fit.states, truth, knee) < 0.5 * rms_deg(plain.states, truth, knee)
    assert np.all(fit.diagnostics["fit_injected"] == round(0.2 * 128))


# --- the shipped configuration ----------------------------------------------------------


def test_pf_real_config_loads_and_keeps_pf_toml_paper_faithful() -> None:
    name, _label, params = registry.load_config(CONFIGS / "estimators" / "pf-real.toml")
    est = registry.build(name, params)
    assert isinstance(est, ParticleFilter)
    est.check_params()
    _, _, paper = registry.load_config(CONFIGS / "estimators" / "pf.toml")
    assert paper == {
        "particles": 512,
        "resampling": "multinomial",
        "trigger": "always",
        "rom_trimming": "reject",
        "rom_space": "attitude",
        "motion": "random-walk",
        "likelihood": "gaussian",
    }


@pytest.mark.skipif(not SAMPLE.is_dir(), reason=f"UI-PRMD sample not found at {SAMPLE}")
def test_pf_real_runs_on_one_real_uiprmd_repetition() -> None:
    from jointbench.evaluation.data.readers.uiprmd import read_uiprmd
    from jointbench.models.calibration import calibrate_stream, to_observations

    trial = read_uiprmd(SAMPLE, ["m05"], ["s01"], [1])[0]
    calibration = calibrate_stream(trial.sensor, n_static=8)
    observations = to_observations(trial.sensor, calibration)
    name, _label, params = registry.load_config(CONFIGS / "estimators" / "pf-real.toml")
    params = {**params, "particles": 64}
    noise = NoiseModel.load(CONFIGS / "noise" / "uiprmd-s01.toml")
    traj = run(
        registry.build(name, params), observations, calibration, noise, np.random.default_rng(0)
    )
    assert len(traj) == len(observations) > 20
    assert np.all(np.isfinite(traj.states)) and traj.valid.all()
    # Sit to stand: the knees bend far from the straight standing posture at some point.
    knee = traj.states[:, JOINT_SLICES["r_knee"].start]
    assert np.rad2deg(np.ptp(knee)) > 30


def test_compiled_and_reference_paths_of_the_papers_filter_agree() -> None:
    """Same seed, same draws: the compiled hot path equals the numpy reference."""
    obs, cal, _truth = noiseless_recording(40)
    runs = [
        run(
            ParticleFilter(particles=256, compiled=c),
            obs,
            cal,
            NoiseModel.paper(),
            np.random.default_rng(11),
        )
        for c in (True, False)
    ]
    np.testing.assert_allclose(runs[0].states, runs[1].states, atol=1e-7)
    np.testing.assert_allclose(
        runs[0].diagnostics["log_likelihood"], runs[1].diagnostics["log_likelihood"], rtol=1e-9
    )


# --- issue 11: the same numbers as before the reorganisation ----------------------------


def test_every_shipped_config_and_variant_gives_the_recorded_trajectories() -> None:
    """The first frames of benchmarks/estimator_reference.py's first trial, against the
    outputs recorded before issue 11 (tests/data/estimator_reference_head.npz, cut from
    the full reference). Bit-identical but where the merged ESS formula or the numpy
    backend's own kernels change the rounding: those agree to 1e-12 of the array's
    largest value."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "estimator_reference", REPO / "benchmarks" / "estimator_reference.py"
    )
    reference = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(reference)
    with np.load(REPO / "tests" / "data" / "estimator_reference_head.npz") as f:
        want = dict(f)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the partitioned configs' warning
        got = reference.compute(frames=reference.HEAD_FRAMES, trials=reference.TRIALS[:1])
    got = {k: v[: len(want[k])] for k, v in got.items() if k in want}
    problems, _rounding = reference.compare(got, want)
    assert problems == []
    assert len(got) == len(want) > 100
    # The compiled paths' states did not change by a bit, but for the point-wise
    # likelihoods (partitioned sampling's "gaussian", Student t): their
    # compiled sum (models.kernels.points) adds the terms in another order than numpy's
    # matmul and reductions, so those agree to rounding (compare's 1e-12 above).
    # Issue 16: the partitioned random walk draws only each stage's DOFs, so the three
    # partitioned random-walk cases were recorded anew (estimator_reference.py
    # --update-head); the UKF's residuals about its mean run on the compiled
    # difference instead of scipy's rotations, equal to rounding (1e-12 above).
    pointwise = ("pf-partitioned/", "pf-real/", "pf-anneal-partitioned/", "pf-student-t/")
    rounded = (*pointwise, "ukf/")
    for key in want:
        if key.endswith("/states") and "numpy" not in key and not key.startswith(rounded):
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)


def test_resampler_due_for_a_cloud_is_due_on_its_weights() -> None:
    # The stages ask after every stage (issue 16): "always" skips the weights, the ESS
    # trigger reads them as `due` does.
    from jointbench.estimators import resampling
    from jointbench.estimators.pf.resampler import Resampler
    from jointbench.estimators.pf.state import Cloud

    log_w = np.log(np.r_[0.97, np.full(9, 0.03 / 9)])
    cloud = Cloud(motion.ParticleState(np.zeros((10, N_DOF))), log_w)
    scheme = resampling.get_scheme("systematic")
    ess = Resampler(scheme, resampling.get_trigger("ess"), 0.5)
    assert ess.due_for(cloud) is ess.due(cloud.weights()) is True
    assert ess.due_for(Cloud.uniform(cloud.particles)) is False
    assert Resampler(scheme, resampling.get_trigger("always"), 0.5).due_for(cloud) is True
