"""The MCMC backward kernel of ``pf-ffbsi`` (``backward = "mcmc"``; Bunch & Godsill 2013,
Dau & Chopin 2022).

* Its MH transition matrix, read off the compiled kernel's accept/reject decisions,
  leaves the exact backward probabilities ``∝ w_i f(x̃ | x_i)`` invariant.
* On a linear-Gaussian random walk (one revolute DOF) its smoothed means are the exact
  RTS smoother's (``jointbench.testing.linear_gaussian``) within Monte Carlo error.
* The compiled kernel makes the numpy reference's decisions; runs are reproducible from
  the seed; the ancestors are found; bad hyperparameters name their key.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators import registry
from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf.ffbsi import (
    ACCEPTED_KEY,
    ancestor_index,
    backward_simulation,
    mcmc_backward_indices,
    transition_log_density,
)
from jointbench.estimators.pf.ffbsi_filter import FFBSiParticleFilter
from jointbench.models import rotations
from jointbench.models.skeleton import JOINT_SLICES, N_DOF
from jointbench.testing.linear_gaussian import LinearGaussian, kalman_filter, rts_smoother
from jointbench.testing.recordings import noiseless_recording


def _cloud_near(rng: np.random.Generator, n: int, spread: float):
    """A target and ``n`` particles ``spread`` random-walk steps from it (19 DOF, rad)."""
    sd = np.deg2rad(rng.uniform(1.0, 4.0, N_DOF))
    target = rng.normal(0.0, 0.6, N_DOF)
    steps = rng.standard_normal((n, N_DOF)) * sd * spread
    particles = rotations.integrate(np.broadcast_to(target, (n, N_DOF)), steps)
    return target, particles, sd


def _acceptance_threshold(target, particles, inv_sd, c: int, p: int, compiled: bool) -> float:
    """The ``log u`` below which the kernel moves from ``c`` to ``p`` (bisection on its
    decisions; +60 when it always moves)."""
    lo, hi = -60.0, 60.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        index, _ = mcmc_backward_indices(
            target[None],
            particles,
            inv_sd,
            np.array([c]),
            np.array([[p]]),
            np.array([[mid]]),
            compiled,
        )
        lo, hi = (mid, hi) if index[0] == p else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_the_mh_kernel_leaves_the_exact_backward_probabilities_invariant(compiled) -> None:
    rng = np.random.default_rng(5)
    n = 6
    target, particles, sd = _cloud_near(rng, n, 1.0)
    w = rng.dirichlet(np.ones(n))
    # The exact backward kernel, from FFBSi's own (independent) transition density.
    log_f = transition_log_density(target[None], particles, sd)[0]
    pi = w * np.exp(log_f - log_f.max())
    pi /= pi.sum()
    # The kernel's transition matrix: propose p ~ w, move if log u < threshold(c, p),
    # so P[c, p] = w_p P(log U < threshold) = w_p min(1, e^threshold).
    inv_sd = 1.0 / sd
    kernel = np.zeros((n, n))
    for c in range(n):
        for p in range(n):
            if p != c:
                threshold = _acceptance_threshold(target, particles, inv_sd, c, p, compiled)
                kernel[c, p] = w[p] * min(1.0, np.exp(threshold))
        kernel[c, c] = 1.0 - kernel[c].sum()
    # Far from uniform acceptance (the densities differ): the test has something to see.
    assert np.ptp(log_f) > 1.0
    np.testing.assert_allclose(pi @ kernel, pi, rtol=1e-9, atol=1e-12)
    # The filtering weights alone (the kernel accepting everything) are not invariant.
    assert np.max(np.abs(w @ kernel - w)) > 1e-3


def test_the_compiled_kernel_decides_as_its_numpy_reference() -> None:
    rng = np.random.default_rng(8)
    n, m, k = 50, 40, 3
    target, particles, sd = _cloud_near(rng, n, 0.35)
    targets = rotations.integrate(
        np.broadcast_to(target, (m, N_DOF)), rng.standard_normal((m, N_DOF)) * sd * 0.3
    )
    start = rng.integers(0, n, m)
    proposals = rng.integers(0, n, (m, k))
    log_u = np.log(rng.random((m, k)))
    compiled = mcmc_backward_indices(targets, particles, 1 / sd, start, proposals, log_u, True)
    numpy = mcmc_backward_indices(targets, particles, 1 / sd, start, proposals, log_u, False)
    np.testing.assert_array_equal(compiled[0], numpy[0])
    assert compiled[1] == numpy[1] and 0 < compiled[1] < m * k


def _bootstrap_pf_1d_with_ancestors(ys, q, r, n, rng):
    """A bootstrap filter of x_t = x_{t-1} + N(0, q), y_t = x_t + N(0, r), x_{-1} = 0: per
    frame the propagated particles, normalised log-weights and ancestors (indices into
    the previous frame's particles)."""
    x = np.zeros(n)
    particles, log_weights, ancestors = [], [], []
    parent = np.full(n, -1)
    for y in ys:
        x = x + rng.normal(0.0, np.sqrt(q), n)
        logw = -0.5 * (y - x) ** 2 / r
        logw -= np.log(np.sum(np.exp(logw - logw.max()))) + logw.max()
        particles.append(x.copy())
        log_weights.append(logw)
        ancestors.append(parent)
        parent = rng.choice(n, n, p=np.exp(logw))
        x = x[parent]
    return particles, log_weights, ancestors


@pytest.mark.parametrize("steps_k", [1, 3])
def test_mcmc_ffbsi_gives_the_rts_smoother_on_a_linear_gaussian_random_walk(steps_k) -> None:
    """One revolute DOF (the right elbow: the manifold is the real line there)."""
    rng = np.random.default_rng(11)
    q, r, steps, n, m = 0.04, 0.25, 25, 1000, 300
    truth = np.cumsum(rng.normal(0.0, np.sqrt(q), steps))
    ys = truth + rng.normal(0.0, np.sqrt(r), steps)
    xs, logws, ancestors = _bootstrap_pf_1d_with_ancestors(ys, q, r, n, rng)
    dof = JOINT_SLICES["r_elbow"].start
    particles = []
    for x in xs:  # every other DOF still: it adds nothing to the transition density
        state = np.zeros((n, N_DOF))
        state[:, dof] = x
        particles.append(state)
    sd = np.ones(N_DOF)
    sd[dof] = np.sqrt(q)
    drawn = backward_simulation(
        particles,
        logws,
        sd,
        m,
        np.random.default_rng(0),
        ancestors=ancestors,
        mcmc_steps=steps_k,
    )
    paths = drawn.paths[:, :, dof]
    one = np.ones((1, 1))
    problem = LinearGaussian(
        one,
        one,
        q * one,
        r * one,
        np.zeros(1),
        np.zeros((1, 1)),
        ys[:, None],
        np.ones((steps, 1), bool),
    )
    run = kalman_filter(problem)
    mean, cov = rts_smoother(problem, run)
    mean, var, filtered = mean[:, 0], cov[:, 0, 0], run.filtered_x[:, 0]
    # The tolerance of the exact FFBSi test (tests/test_smoothers.py), doubled for the
    # MCMC kernel: its chains start at the genealogy's ancestors, so the M paths are
    # more dependent than independent exact draws.
    tolerance_sd = 2.0 * np.sqrt(var / m + var / (n / 4))
    z = (paths.mean(axis=1) - mean) / tolerance_sd
    assert np.max(np.abs(z)) < 4.0, z
    assert np.mean(np.abs(z)) < 1.5, z
    # The same tolerance sets the filter apart: it is far from the smoothed means.
    assert np.mean(np.abs((filtered - mean) / tolerance_sd)) > 1.5
    # The paths' spread is the smoothing variance (the exact test's bound, doubled).
    rel = np.abs(paths.var(axis=1) / var - 1.0)
    sd_rel = 2.0 * np.sqrt(2 / m + 2 / (n / 4))
    assert rel.max() < 4.5 * sd_rel and rel.mean() < 1.7 * sd_rel, (rel, sd_rel)
    # Moves were made (a kernel that never moves keeps the ancestry's degenerate paths).
    assert np.nanmin(drawn.accepted) > 0.1


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_the_ancestors_are_found_by_their_bits(compiled: bool) -> None:
    rng = np.random.default_rng(2)
    previous = rng.normal(size=(30, N_DOF))
    previous[7] = previous[3]  # a duplicate row: either index has the same posture
    parents = rng.integers(0, 30, 40)
    found = ancestor_index(previous[parents], previous, compiled)
    np.testing.assert_array_equal(previous[found], previous[parents])
    # The compiled kernel chooses the numpy steps' index among equal rows too.
    np.testing.assert_array_equal(found, ancestor_index(previous[parents], previous, False))
    strangers = np.nextafter(previous[parents], np.inf)  # one ulp away: not a copy
    assert np.all(ancestor_index(strangers, previous, compiled) == -1)


def _smoothed(params: dict, seed: int):
    obs, cal, _ = noiseless_recording(15)
    est = FFBSiParticleFilter(particles=64, trajectories=8, **params)
    filtered = [
        e.state
        for e in stream(est, obs.frames(), cal, NoiseModel.paper(), np.random.default_rng(seed))
    ]
    revised = est.revisions()
    return est, np.array(filtered), np.array([revised[t].state for t in sorted(revised)])


def test_the_mcmc_smoother_is_reproducible_from_the_seed_and_keeps_the_forward_pass() -> None:
    est, filtered, smoothed = _smoothed({"backward": "mcmc", "mcmc_steps": 2}, 4)
    _, filtered_again, smoothed_again = _smoothed({"backward": "mcmc", "mcmc_steps": 2}, 4)
    np.testing.assert_array_equal(smoothed, smoothed_again)
    _, _, smoothed_other = _smoothed({"backward": "mcmc", "mcmc_steps": 2}, 5)
    assert not np.array_equal(smoothed, smoothed_other)
    # The forward pass is the exact smoother's, draw for draw (ancestry is only copies).
    _, filtered_exact, smoothed_exact = _smoothed({}, 4)
    np.testing.assert_array_equal(filtered, filtered_exact)
    assert not np.array_equal(smoothed, smoothed_exact)
    # Every ancestor was found, and the diagnostics carry the acceptance.
    smoother = est.components_.smoother
    assert all(np.all(a >= 0) for a in smoother.forward_record[2][1:])
    revised = est.revisions()
    assert 0.0 <= revised[3].diagnostics[ACCEPTED_KEY] <= 1.0


@pytest.mark.parametrize(
    ("params", "named"),
    [
        ({"backward": "mcmc", "mcmc_steps": 0}, "mcmc_steps"),
        ({"backward": "mcmc", "backward_blocks": "joints"}, "backward"),
    ],
)
def test_ffbsi_refuses_bad_mcmc_settings(params, named) -> None:
    with pytest.raises(ValueError, match=named):
        FFBSiParticleFilter(**params).check_params()


def test_an_unknown_backward_kernel_is_refused_with_its_key() -> None:
    with pytest.raises(Exception, match="backward"):
        registry.build("pf-ffbsi", {"backward": "rejection"})


def test_the_compiled_backward_pass_is_the_numpy_loop() -> None:
    """The whole MCMC pass in one compiled call draws what the per-frame numpy loop does
    (the same uniforms, CDFs and decisions), unknown ancestors included."""
    rng = np.random.default_rng(21)
    n, frames, m = 40, 12, 16
    target, first, sd = _cloud_near(rng, n, 1.0)
    particles, logws, ancestors = [first], [], []
    for _ in range(frames - 1):
        parents = rng.integers(0, n, n)
        ancestors.append(parents)
        steps = rng.standard_normal((n, N_DOF)) * sd
        particles.append(rotations.integrate(particles[-1][parents], steps))
    ancestors = [np.full(n, -1), *ancestors]
    ancestors[5][:10] = -1  # chains that must start from the weights
    for _ in range(frames):
        logw = rng.normal(0.0, 1.0, n)
        logws.append(logw - np.log(np.sum(np.exp(logw))))
    runs = [
        backward_simulation(
            particles,
            logws,
            sd,
            m,
            np.random.default_rng(3),
            compiled,
            ancestors=ancestors,
            mcmc_steps=3,
        )
        for compiled in (True, False)
    ]
    np.testing.assert_array_equal(runs[0].paths, runs[1].paths)
    np.testing.assert_array_equal(runs[0].accepted, runs[1].accepted)
    np.testing.assert_array_equal(runs[0].distinct, runs[1].distinct)
    assert np.nansum(runs[0].accepted) > 0.0  # some moves: the decisions were compared
