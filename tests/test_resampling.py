"""Resampling schemes and triggers: filterpy's indexes from the same uniforms, no global RNG."""

from __future__ import annotations

import filterpy.monte_carlo.resampling as fp
import numpy as np
import pytest

from jointbench.estimators import resampling


def _weights(n: int, seed: int = 0, concentration: float = 1.0) -> np.ndarray:
    w = np.random.default_rng(seed).gamma(concentration, size=n)
    return w / w.sum()


@pytest.fixture
def filterpy_uniforms(monkeypatch):
    """Make filterpy draw its uniforms from a Generator instead of the global np.random."""

    def use(rng: np.random.Generator) -> None:
        monkeypatch.setattr(fp, "random", rng.random)

    return use


@pytest.mark.parametrize(
    ("name", "reference"),
    [
        ("multinomial", fp.multinomial_resample),
        ("systematic", fp.systematic_resample),
        ("stratified", fp.stratified_resample),
    ],
)
@pytest.mark.parametrize("concentration", [0.05, 1.0, 50.0])
def test_same_indexes_as_filterpy_given_the_same_uniforms(
    name, reference, concentration, filterpy_uniforms
) -> None:
    weights = _weights(300, seed=3, concentration=concentration)
    filterpy_uniforms(np.random.default_rng(11))
    expected = reference(weights)
    got = resampling.get_scheme(name)(weights, np.random.default_rng(11))
    np.testing.assert_array_equal(got, expected)


def test_residual_copies_match_filterpy_and_remainder_uses_the_true_residuals(
    filterpy_uniforms,
) -> None:
    weights = _weights(200, seed=5, concentration=0.3)
    n = len(weights)
    copies = np.floor(n * weights).astype(int)
    k = int(copies.sum())
    assert 0 < k < n
    filterpy_uniforms(np.random.default_rng(2))
    theirs = fp.residual_resample(weights)
    ours = resampling.residual(weights, np.random.default_rng(2))
    # The deterministic part is the same.
    np.testing.assert_array_equal(ours[:k], theirs[:k])
    # The rest: multinomial on N w - floor(N w) (Liu & Chen 1998) from the same uniforms;
    # filterpy 2.0 uses w - floor(N w) there (rlabbe/filterpy#290).
    remainder = n * weights - copies
    cumulative = np.cumsum(remainder / remainder.sum())
    cumulative[-1] = 1.0
    u = np.random.default_rng(2).random(n - k)
    np.testing.assert_array_equal(ours[k:], np.searchsorted(cumulative, u))


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_scheme_is_unbiased(name: str) -> None:
    # E[number of copies of i] = N w_i for every scheme.
    weights = _weights(20, seed=1, concentration=0.5)
    rng = np.random.default_rng(0)
    repeats = 4000
    counts = np.zeros(len(weights))
    for _ in range(repeats):
        counts += np.bincount(resampling.get_scheme(name)(weights, rng), minlength=len(weights))
    mean = counts / repeats
    expected = len(weights) * weights
    # Multinomial's per-particle SD is sqrt(N w (1 - w) / repeats) < 0.04 here.
    np.testing.assert_allclose(mean, expected, atol=0.12)


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_scheme_returns_n_valid_indexes_and_never_touches_global_random(name: str) -> None:
    state = np.random.get_state()  # noqa: NPY002 - checking the legacy global state is the point
    weights = _weights(4096, seed=2, concentration=0.01)
    idx = resampling.get_scheme(name)(weights, np.random.default_rng(9))
    assert idx.shape == (4096,)
    assert idx.min() >= 0 and idx.max() < 4096
    assert np.all(weights[idx] > 0)
    after = np.random.get_state()  # noqa: NPY002
    assert after[0] == state[0] and np.array_equal(after[1], state[1]) and after[2] == state[2]


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_scheme_same_seed_same_indexes_and_unnormalised_weights(name: str) -> None:
    weights = _weights(64, seed=4)
    a = resampling.get_scheme(name)(weights, np.random.default_rng(1))
    b = resampling.get_scheme(name)(weights * 1e-300, np.random.default_rng(1))
    c = resampling.get_scheme(name)(weights, np.random.default_rng(2))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("name", sorted(resampling.SCHEMES))
def test_scheme_with_one_particle_carrying_all_weight(name: str) -> None:
    weights = np.zeros(50)
    weights[17] = 1.0
    idx = resampling.get_scheme(name)(weights, np.random.default_rng(0))
    np.testing.assert_array_equal(idx, np.full(50, 17))


def test_round_off_in_the_cumulative_sum_cannot_index_past_the_end() -> None:
    class AlmostOne:
        def random(self, size=None):
            return np.full(size, 1.0 - 1e-17) if size is not None else 1.0 - 1e-17

    weights = np.full(3, 0.1)  # cumsum of the normalised weights may end below 1
    for name in resampling.SCHEMES:
        idx = resampling.get_scheme(name)(weights, AlmostOne())
        assert idx.max() <= 2


def test_unknown_scheme_and_trigger_names_list_the_valid_ones() -> None:
    with pytest.raises(resampling.UnknownNameError, match="resampling scheme 'bogus'") as e:
        resampling.get_scheme("bogus")
    for name in ("multinomial", "systematic", "stratified", "residual"):
        assert repr(name) in str(e.value)
    with pytest.raises(ValueError, match="'always', 'ess'"):
        resampling.get_trigger("never")


def test_effective_sample_size_bounds() -> None:
    assert resampling.effective_sample_size(np.ones(100)) == pytest.approx(100)
    one_hot = np.zeros(100)
    one_hot[3] = 5.0
    assert resampling.effective_sample_size(one_hot) == pytest.approx(1.0)
    half = np.r_[np.ones(50), np.zeros(50)]
    assert resampling.effective_sample_size(half) == pytest.approx(50)


def test_triggers() -> None:
    always = resampling.get_trigger("always")
    ess = resampling.get_trigger("ess")
    uniform = np.ones(100)
    half = np.r_[np.ones(50), np.zeros(50)]
    assert always(uniform, 0.5)
    assert not ess(uniform, 0.5)
    assert not ess(half, 0.49)  # ESS 50
    assert ess(half, 0.51)
