"""The subject-level verdict: error rates by simulation, recovery of known effects, and the
table it writes (multiplicity, one direction per pair, seeds, below 5 subjects)."""

from __future__ import annotations

import numpy as np
import pytest
from statsmodels.stats.multitest import multipletests

from jointbench.evaluation.scoring import stats, verdict
from jointbench.evaluation.tables import Table

N_SUBJECTS, N_REPS, N_FRAMES = 8, 10, 100
PHI = 0.77  # lag-1 autocorrelation of the within-repetition error (issue 12)


def _ar1(rng: np.random.Generator, shape: tuple[int, ...], phi: float, sd: float) -> np.ndarray:
    """Stationary AR(1) series along the last axis, marginal SD ``sd``."""
    innov = rng.normal(0.0, sd * np.sqrt(1 - phi**2), shape)
    out = np.empty(shape)
    out[..., 0] = rng.normal(0.0, sd, shape[:-1])
    for t in range(1, shape[-1]):
        out[..., t] = phi * out[..., t - 1] + innov[..., t]
    return out


def _null_errors(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Errors (subjects, reps, frames) of two estimators with no true difference.

    Each estimator has its own offset per subject (drawn from the same distribution for
    both: a subject × estimator interaction, no population difference) and per
    repetition, plus AR(1) noise within the repetition.
    """
    shape = (N_SUBJECTS, N_REPS, N_FRAMES)
    out = []
    for _ in range(2):
        subject = rng.normal(6.0, 2.0, (N_SUBJECTS, 1, 1))
        repetition = rng.normal(0.0, 1.0, (N_SUBJECTS, N_REPS, 1))
        out.append(subject + repetition + _ar1(rng, shape, PHI, 2.0))
    return out[0], out[1]


@pytest.mark.slow
def test_null_simulation_subject_level_tests_hold_their_size_per_frame_does_not():
    """8 subjects × 10 repetitions × 100 AR(1) frames, no true difference, 200 times.

    Measured (this seed, 200 replications): paired t on subject means 4.5%, Wilcoxon on
    subject means 4.5% (its exact null distribution with 8 pairs is discrete), mixed
    model 4.5%; the per-frame Wilcoxon (the paper's, 8,000 "independent" frames) 92%.
    The bounds are ± about 3 binomial SDs around 5%. About 13 s: marked slow.
    """
    rng = np.random.default_rng(12)
    n_sim = 200
    subjects = np.repeat(np.arange(N_SUBJECTS), N_REPS)
    rejected = {"paired t": 0, "wilcoxon": 0, "mixedlm": 0, "per-frame": 0}
    for _ in range(n_sim):
        eb, ee = _null_errors(rng)
        d = (np.abs(eb).mean(axis=2) - np.abs(ee).mean(axis=2)).ravel()
        per_subject = d.reshape(N_SUBJECTS, N_REPS).mean(axis=1)
        rejected["paired t"] += verdict.paired_t(per_subject)[1] < 0.05
        rejected["wilcoxon"] += verdict.signed_rank(per_subject)[1] < 0.05
        rejected["mixedlm"] += verdict.mixed_model(d, subjects).p < 0.05
        per_frame = stats.delta_epsilon(eb, ee).ravel()
        rejected["per-frame"] += stats.wilcoxon(per_frame).p_value < 0.05
    rates = {k: v / n_sim for k, v in rejected.items()}
    print("rejection rates at alpha 0.05 over", n_sim, "null replications:", rates)
    for method in ("paired t", "wilcoxon", "mixedlm"):
        assert 0.01 <= rates[method] <= 0.10, (method, rates)
    assert rates["per-frame"] >= 0.5, rates


def test_known_difference_and_variance_components_are_recovered():
    """d = 1.5 + u_subject + e, var(u) = 1, var(e) = 0.25: MixedLM's estimate, its
    variance components and CI coverage, and the subject bootstrap's coverage."""
    rng = np.random.default_rng(3)
    mu, var_u, var_e = 1.5, 1.0, 0.25
    subjects = np.repeat(np.arange(N_SUBJECTS), N_REPS)
    est, vg, vr, covered_mm, covered_boot = [], [], [], 0, 0
    n_sim = 60
    crit = float(__import__("scipy.stats").stats.t.ppf(0.975, N_SUBJECTS - 1))
    for _ in range(n_sim):
        u = rng.normal(0, np.sqrt(var_u), N_SUBJECTS)
        d = mu + u[subjects] + rng.normal(0, np.sqrt(var_e), len(subjects))
        fit = verdict.mixed_model(d, subjects)
        assert not fit.fallback
        est.append(fit.estimate)
        vg.append(fit.var_group)
        vr.append(fit.var_residual)
        covered_mm += abs(fit.estimate - mu) <= crit * fit.se
        low, high = verdict.subject_bootstrap(
            d.reshape(N_SUBJECTS, N_REPS).mean(axis=1), rng, n_boot=1000
        )
        covered_boot += low <= mu <= high
    # Sampling SD of the estimate ≈ sqrt((1 + 0.25/10) / 8) ≈ 0.36; of the mean of 60, 0.05.
    assert np.mean(est) == pytest.approx(mu, abs=0.15)
    assert np.mean(vg) == pytest.approx(var_u, abs=0.3)
    assert np.mean(vr) == pytest.approx(var_e, abs=0.03)
    assert covered_mm / n_sim >= 0.85
    # A percentile bootstrap over 8 clusters under-covers a little; not below 80%.
    assert 0.8 <= covered_boot / n_sim <= 1.0


def test_effect_sizes_closed_forms():
    d = np.array([1.0, 2.0, 3.0, -1.0])
    assert verdict.cohen_dz(d) == pytest.approx(d.mean() / d.std(ddof=1))
    # Ranks of |d|: 1 -> 1.5, 1 -> 1.5, 2 -> 3, 3 -> 4; R+ = 1.5 + 3 + 4, R- = 1.5.
    assert verdict.rank_biserial(d) == pytest.approx((8.5 - 1.5) / 10.0)
    assert verdict.rank_biserial(np.array([1.0, 2.0])) == 1.0


def test_one_direction_per_pair():
    pairs = [("a", "b"), ("a", "c"), ("b", "a"), ("c", "b"), ("b", "c")]
    assert verdict.one_direction(pairs) == [("a", "b"), ("a", "c"), ("c", "b")]


def test_adjust_is_holm_or_bh_within_each_method_family():
    p = np.array([0.01, 0.04, 0.03, np.nan, 0.02])
    fam = ["t", "t", "t", "t", "w"]
    holm = verdict.adjust(p, fam, "holm")
    np.testing.assert_allclose(holm[:3], multipletests(p[:3], method="holm")[1])
    assert np.isnan(holm[3]) and holm[4] == pytest.approx(0.02)
    bh = verdict.adjust(p, fam, "fdr_bh")
    np.testing.assert_allclose(bh[:3], multipletests(p[:3], method="fdr_bh")[1])
    with pytest.raises(ValueError, match="holm"):
        verdict.adjust(p, fam, "bonferroni")


def _per_seed(n_subjects: int, seeds: tuple[int, ...] = (0, 1)) -> Table:
    """A per-seed repetition table: 'det' identical across seeds, 'sto' not."""
    rng = np.random.default_rng(5)
    cols: dict[str, list] = {k: [] for k in verdict.REPETITION_ID}
    cols.update({k: [] for k in ("seed", "side", "joint", "component")})
    cols.update({k: [] for k in (*verdict.CURVE_METRICS, "n_frames")})
    for s in range(n_subjects):
        for r in range(4):
            base = {"det": 5.0 + s, "sto": 4.0 + s + 0.1 * r}
            for est in ("det", "sto"):
                for seed in seeds:
                    for side in ("right", "left"):
                        mae = base[est] + (rng.normal(0, 0.2) if est == "sto" else 0.0)
                        row = {
                            "trial": f"s{s}-r{r}",
                            "subject": f"s{s}",
                            "exercise": "ex" + str(r % 2),
                            "estimator": est,
                            "family": est,
                            "params": "",
                            "seed": seed,
                            "side": side,
                            "joint": "knee",
                            "component": "flexion",
                            "n_frames": 100,
                        }
                        row.update({m: mae for m in verdict.CURVE_METRICS})
                        for k, v in row.items():
                            cols[k].append(v)
    text = [*verdict.REPETITION_ID, "side", "joint", "component"]
    return Table({k: np.array(v, dtype=object if k in text else None) for k, v in cols.items()})


def test_deterministic_estimator_counted_once_stochastic_averaged_over_seeds():
    per_seed = _per_seed(3)
    assert verdict.deterministic_estimators(per_seed) == {"det"}
    values = verdict.repetition_values(per_seed)
    det = values.take(values["estimator"] == "det")
    sto = values.take(values["estimator"] == "sto")
    assert set(det["n_seeds"].tolist()) == {1} and np.all(np.isnan(det["mc_sd_mae"]))
    assert set(sto["n_seeds"].tolist()) == {2} and np.all(sto["mc_sd_mae"] > 0)
    # The stochastic value is the mean over seeds.
    rows = per_seed.take(
        (per_seed["estimator"] == "sto")
        & (per_seed["trial"] == "s0-r0")
        & (per_seed["side"] == "left")
    )
    first = sto.take((sto["trial"] == "s0-r0") & (sto["side"] == "left"))
    assert first["mae"][0] == pytest.approx(rows["mae"].astype(float).mean())
    subjects = verdict.subjects_table(verdict.side_pooled(values))
    assert set(subjects["n_repetitions"].tolist()) == {4}
    assert len(subjects) == 3 * 2


@pytest.mark.parametrize("n_subjects", [3, 6])
def test_verdict_table_columns_levels_and_adjustment(n_subjects):
    reps = verdict.side_pooled(verdict.repetition_values(_per_seed(n_subjects)))
    table, effects = verdict.verdict_tables(reps, [("det", "sto"), ("sto", "det")])
    assert tuple(table.columns) == verdict.VERDICT_COLUMNS
    assert set(table["baseline"].tolist()) == {"det"}  # one direction per pair
    # det's MAE is 1 + 0.1 r above sto's on average: Δ = det − sto > 0.
    boot = table.take(np.char.startswith(table["method"].astype(str), "subject bootstrap"))
    assert boot["mean_delta"][0] == pytest.approx(0.85, abs=0.15)
    subject_level = table.take(table["unit"] == "subject")
    assert set(subject_level["n_subjects"].tolist()) == {n_subjects}
    if n_subjects < verdict.MIN_SUBJECTS:
        assert np.all(np.isnan(subject_level["p"]))
        assert all("fewer than 5 subjects" in m for m in subject_level["method"])
        rep_level = table.take(table["unit"] == "repetition")
        assert len(rep_level) == 3 and np.all(np.isfinite(rep_level["p"]))
        assert rep_level["n_repetitions"][0] == 4 * n_subjects
    else:
        assert np.all(np.isfinite(subject_level["p"][1:]))
        assert not np.any(table["unit"] == "repetition")
    finite = np.isfinite(table["p"].astype(float))
    assert np.all(table["p_adjusted"][finite] >= table["p"][finite])
    assert effects["n_subjects"][0] == n_subjects
