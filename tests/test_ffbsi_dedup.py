"""The exact FFBSi backward pass computed once per distinct target (issue 16).

``backward_simulation(deduplicate=True)`` (the default) computes the transition densities
and the backward CDF once per distinct particle the paths go through at t+1, and each
path still draws with its own uniform from its target's CDF. It must give the paths of
``deduplicate=False`` (every path's row on its own) bit for bit:

* with many repeated targets (collapsed paths) and with none (every path distinct);
* compiled and numpy (compiled, the whole exact pass is
  :func:`jointbench.models.kernels.backward.exact_backward_pass`: two kernel calls a
  frame, numpy's ``exp`` between them, every uniform drawn up front);
* when a target no particle reaches falls back on the filtering weights (dead rows,
  compiled);
* for the blocked kernel (whole joints: one row per distinct particle of each block;
  blocks that split a joint are left undeduplicated);
* on a real forward pass of ``pf-ffbsi``.

The backward weights' ``exp`` skips numpy's slow path for underflowing inputs
(:func:`exp_underflowing`): it must be ``np.exp`` bit for bit, at every alignment.
"""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.base import stream
from jointbench.estimators.noise import NoiseModel
from jointbench.estimators.pf.ffbsi import (
    BackwardPaths,
    backward_simulation,
    exp_underflowing,
    joint_block_starts,
)
from jointbench.estimators.pf.ffbsi_filter import FFBSiParticleFilter
from jointbench.models import rotations
from jointbench.models.kernels import backward
from jointbench.models.skeleton import N_DOF
from jointbench.testing.recordings import noiseless_recording


def _forward_record(
    rng: np.random.Generator, n_frames: int, n: int, spread_deg: float
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Clouds of ``n`` particles ``spread_deg`` wide around a drifting posture (rad), and
    random normalised log-weights, frame by frame."""
    centre = rng.normal(0.0, 0.5, N_DOF)
    particles, log_weights = [], []
    for _ in range(n_frames):
        centre = rotations.integrate(centre, rng.normal(0.0, np.deg2rad(2.0), N_DOF))
        steps = rng.normal(0.0, np.deg2rad(spread_deg), (n, N_DOF))
        particles.append(rotations.integrate(np.broadcast_to(centre, (n, N_DOF)), steps))
        logw = rng.normal(0.0, 1.0, n)
        log_weights.append(logw - np.logaddexp.reduce(logw))
    return particles, log_weights


def _both(particles, log_weights, step_sd, m, compiled, block_starts=None):
    """The pass deduplicated and not, from the same seed."""
    return tuple(
        backward_simulation(
            particles,
            log_weights,
            step_sd,
            m,
            np.random.default_rng(99),
            compiled,
            block_starts,
            deduplicate=deduplicate,
        )
        for deduplicate in (True, False)
    )


def _assert_same_bits(got: BackwardPaths, want: BackwardPaths) -> None:
    assert got.paths.shape == want.paths.shape
    # Bits, not values: NaN rows (dead targets below) compare too.
    np.testing.assert_array_equal(got.paths.view(np.uint64), want.paths.view(np.uint64))
    np.testing.assert_array_equal(got.distinct, want.distinct)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_collapsed_paths_many_repeated_targets(compiled) -> None:
    rng = np.random.default_rng(3)
    particles, log_weights = _forward_record(rng, 10, 96, 8.0)
    # Steps much smaller than the cloud: each target's kernel picks out one particle.
    step_sd = np.full(N_DOF, np.deg2rad(1.0))
    got, want = _both(particles, log_weights, step_sd, 40, compiled)
    assert want.distinct[:-1].mean() < 40 / 2  # the premise: most targets repeated
    _assert_same_bits(got, want)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_diverse_paths_no_repeated_target(compiled) -> None:
    rng = np.random.default_rng(4)
    particles, log_weights = _forward_record(rng, 6, 2048, 2.0)
    # A kernel far wider than the cloud, near-flat weights: 6 draws of 2048 all differ.
    step_sd = np.full(N_DOF, 10.0)
    log_weights = [np.full(2048, -np.log(2048.0)) for _ in log_weights]
    got, want = _both(particles, log_weights, step_sd, 6, compiled)
    assert np.all(want.distinct == 6)  # the premise: no target shared
    _assert_same_bits(got, want)


def test_dead_targets_fall_back_on_the_weights_alike() -> None:
    # Compiled only: a finite posture's density is finite (at most π / MIN_STEP_SD
    # steps), so a dead row needs a lost (NaN) particle, which scipy's rotations (the
    # numpy path) refuse.
    compiled = True
    rng = np.random.default_rng(5)
    particles, log_weights = _forward_record(rng, 8, 64, 6.0)
    # Frame 4: particles 40.. lost (NaN) and heavy, every other weight 0 there, so no
    # particle reaches any target at frame 4 (every row dead: the weights alone); at
    # frame 3 only the paths through a NaN particle are dead.
    particles[4][40:, 2] = np.nan
    logw = np.full(64, -np.inf)
    logw[40:] = -np.log(24.0)
    logw[10] = np.log(0.5)
    log_weights[4] = logw - np.logaddexp.reduce(logw)
    step_sd = np.full(N_DOF, np.deg2rad(3.0))
    got, want = _both(particles, log_weights, step_sd, 32, compiled)
    lost = np.isnan(want.paths[4, :, 2])
    # The premise: the fallback drew both kinds (an undrawn fallback would give index 0).
    assert lost.any() and not lost.all()
    assert np.all(want.paths[4, ~lost] == particles[4][10])
    _assert_same_bits(got, want)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "numpy"])
def test_blocked_kernel_deduplicated_per_joint(compiled) -> None:
    rng = np.random.default_rng(6)
    particles, log_weights = _forward_record(rng, 8, 80, 6.0)
    step_sd = np.full(N_DOF, np.deg2rad(2.0))
    got, want = _both(particles, log_weights, step_sd, 24, compiled, joint_block_starts())
    # The premise: blocks share particles, and different blocks different numbers of them.
    per_frame = [len(np.unique(want.paths[3, :, lo])) for lo in joint_block_starts()]
    assert min(per_frame) < 24 and len(set(per_frame)) > 1
    _assert_same_bits(got, want)


def test_blocks_that_split_a_joint_are_not_deduplicated() -> None:
    """A block of part of a spherical joint has a density that depends on the joint's
    other DOFs too, so the per-block rows cannot be assembled from distinct particles."""
    rng = np.random.default_rng(7)
    particles, log_weights = _forward_record(rng, 6, 64, 6.0)
    step_sd = np.full(N_DOF, np.deg2rad(2.0))
    starts = np.array([0, 1, 3, 7, 11, 15], dtype=np.intp)  # splits the trunk at DOF 1
    got, want = _both(particles, log_weights, step_sd, 24, True, starts)
    _assert_same_bits(got, want)


def test_a_real_forward_pass_deduplicated_equals_per_path_rows() -> None:
    obs, cal, _ = noiseless_recording(25)
    est = FFBSiParticleFilter(particles=128, trajectories=32)
    for _ in stream(est, obs.frames(), cal, NoiseModel.paper(), np.random.default_rng(8)):
        pass
    smoother = est.components_.smoother
    particles, log_weights, _ = smoother.forward_record
    got, want = _both(particles, log_weights, smoother.step_sd, 32, True)
    assert want.distinct[:-1].mean() < 16  # the paper's filter: collapsed paths
    _assert_same_bits(got, want)
    # And the smoother's own pass (from its generator as it stands) is the per-path one.
    replay = np.random.Generator(type(smoother.rng.bit_generator)())
    replay.bit_generator.state = smoother.rng.bit_generator.state
    est.revisions()
    reference = backward_simulation(
        particles, log_weights, smoother.step_sd, 32, replay, True, deduplicate=False
    )
    assert smoother.backward_ is not None
    _assert_same_bits(smoother.backward_, reference)


def test_exp_underflowing_is_numpys_exp_bit_for_bit() -> None:
    rng = np.random.default_rng(9)
    x = rng.uniform(-30.0, 0.0, 40_000)
    x[::8] = rng.uniform(-5000.0, -751.0, 5_000)  # an underflowing lane in each vector
    x[3::16] = rng.uniform(-760.0, -700.0, 2_500)  # around the smallest subnormal
    x[5::97] = np.nan
    x[7::101] = -np.inf
    x[11::103] = 0.0
    for offset in range(8):  # every alignment of the SIMD lanes
        y = x[offset:]
        np.testing.assert_array_equal(
            exp_underflowing(y).view(np.uint64), np.exp(y).view(np.uint64)
        )
    grid = x.reshape(400, 100)  # and a 2-D row block, as the backward weights
    np.testing.assert_array_equal(
        exp_underflowing(grid).view(np.uint64), np.exp(grid).view(np.uint64)
    )


def test_the_compiled_deduplicated_pass_is_the_kernels(monkeypatch) -> None:
    """The comparisons above test the kernel only if the compiled deduplicated pass
    takes it; the other passes (numpy, per-path rows, blocks) must not."""
    calls: list[int] = []
    real = backward.exact_backward_pass

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(backward, "exact_backward_pass", counted)
    rng = np.random.default_rng(10)
    particles, log_weights = _forward_record(rng, 5, 64, 6.0)
    step_sd = np.full(N_DOF, np.deg2rad(2.0))
    _both(particles, log_weights, step_sd, 16, True)
    assert calls == [1]
    _both(particles, log_weights, step_sd, 16, False)
    _both(particles, log_weights, step_sd, 16, True, joint_block_starts())
    assert calls == [1]


def test_a_uniform_on_a_running_sum_entry_draws_as_the_count_below_it() -> None:
    """Ties (a scaled uniform equal to a running sum, as with zero weights) resolve as the
    numpy draw's ``(cdf < u).sum()``: the binary search is the left insertion point."""
    n = 6
    weights = np.array([0.0, 0.25, 0.25, 0.0, 0.0, 0.5])
    positions = np.flatnonzero(weights).astype(np.int64)
    cdf = np.cumsum(weights)
    uniforms = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.6])  # the total is 1: u is cdf's scale
    rows = np.zeros(len(uniforms), dtype=np.int64)
    particles = np.arange(n * N_DOF, dtype=float).reshape(n, N_DOF)
    index = np.empty(len(uniforms), dtype=np.int64)
    out = np.empty((len(uniforms), N_DOF))
    distinct = backward._exact_draws(
        weights[positions], positions, 1, rows, uniforms, particles, np.empty(n), index, out
    )
    want = np.minimum((cdf[None, :] < uniforms[:, None]).sum(axis=1), n - 1)
    np.testing.assert_array_equal(index, want)
    assert list(want) == [0, 1, 2, 5, 5, 5]  # the premise: ties at 0.25, 0.5 and 1
    np.testing.assert_array_equal(out, particles[want])
    assert distinct == len(np.unique(want))
