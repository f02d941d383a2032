"""Agreement metrics against hand computations and pingouin."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pingouin
import pytest

from jointbench.evaluation.scoring import agreement


def test_wrap_is_the_shortest_angular_difference():
    out = agreement.wrap_deg(np.array([190.0, -190.0, 180.0, -180.0, 359.0, 0.0, np.nan]))
    np.testing.assert_allclose(out[:6], [-170.0, 170.0, 180.0, 180.0, -1.0, 0.0])
    assert np.isnan(out[6])


def test_curve_metrics_closed_forms_and_wrapping():
    error = np.array([1.0, 3.0, -1.0, 357.0])  # 357 is -3 once wrapped
    est = np.array([10.0, 20.0, 30.0, 40.0])
    gold = np.array([9.0, 17.0, 31.0, 43.0])
    m = agreement.curve_metrics(error, est, gold)
    e = np.array([1.0, 3.0, -1.0, -3.0])
    assert m["mae"] == pytest.approx(2.0)
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(e**2)))
    assert m["bias"] == pytest.approx(0.0)
    assert m["sd"] == pytest.approx(np.std(e, ddof=1))
    assert m["precision"] == pytest.approx(np.sqrt(np.mean(e**2)))
    assert m["rom_error"] == pytest.approx(30.0 - 34.0)
    assert m["peak_error"] == pytest.approx(40.0 - 43.0)
    assert m["pearson_r"] == pytest.approx(np.corrcoef(est, gold)[0, 1])
    # An estimate that flips by 180° twice is not unwrapped into several turns.
    flips = agreement.curve_metrics(
        np.zeros(4), np.array([170.0, -175.0, 170.0, -175.0]), np.zeros(4)
    )
    assert flips["rom_error"] == pytest.approx(345.0)
    # The module component has no curve: only the error summaries.
    none = agreement.curve_metrics(error, np.full(4, np.nan), np.full(4, np.nan))
    assert np.isnan(none["cmc"]) and np.isnan(none["rom_error"]) and none["mae"] == 2.0


def test_cmc_hand_computed():
    # y1 = 0..3, y2 = y1 + 1: frame means 0.5..3.5, grand mean 2.
    # within = 8 * 0.25 / (T (G - 1) = 4) = 0.5; total = 12 / (G T - 1 = 7).
    y = np.array([[0.0, 1.0, 2.0, 3.0], [1.0, 2.0, 3.0, 4.0]])
    assert agreement.cmc(y) == pytest.approx(np.sqrt(1 - 0.5 / (12 / 7)))
    assert agreement.cmc(np.vstack([y[0], y[0]])) == pytest.approx(1.0)
    # Opposite curves differ more than they vary: the root is imaginary, NaN.
    assert np.isnan(agreement.cmc(np.vstack([y[0], -y[0]])))
    with pytest.raises(ValueError, match="shape"):
        agreement.cmc(np.zeros(4))


def test_bland_altman_repeated_measures_hand_computed():
    # Subject A: 1, 3; subject B: 2, 4, 6. n = 5, k = 2, mean 3.2.
    # SSW = 2 + 8 = 10, MSW = 10 / 3; MSB = 2 (2 - 3.2)^2 + 3 (4 - 3.2)^2 = 4.8;
    # lambda = (25 - 13) / (1 * 5) = 2.4; var_between = (4.8 - 10/3) / 2.4.
    d = np.array([1.0, 3.0, 2.0, 4.0, 6.0])
    subj = ["A", "A", "B", "B", "B"]
    ba = agreement.bland_altman_repeated(d, subj)
    var_b = (4.8 - 10 / 3) / 2.4
    sd = np.sqrt(var_b + 10 / 3)
    assert ba.bias == pytest.approx(3.2)
    assert ba.var_within == pytest.approx(10 / 3)
    assert ba.var_between == pytest.approx(var_b)
    assert ba.lower == pytest.approx(3.2 - 1.959964 * sd, rel=1e-6)
    assert ba.upper == pytest.approx(3.2 + 1.959964 * sd, rel=1e-6)
    assert (ba.n_subjects, ba.n) == (2, 5)
    # One measurement per subject: the ordinary limits (SD of the differences).
    one = agreement.bland_altman_repeated(d, ["a", "b", "c", "d", "e"])
    assert one.sd_total == pytest.approx(np.std(d, ddof=1))


def test_icc_closed_form_on_pingouins_documented_example():
    """pingouin's docs: the wine data (8 wines, 4 judges) give ICC2 = 0.728."""
    path = os.path.join(os.path.dirname(pingouin.__file__), "datasets", "icc.csv")
    data = pd.read_csv(path)
    wide = data.pivot(index="Wine", columns="Judge", values="Scores").to_numpy()
    assert agreement.icc_a1_point(wide) == pytest.approx(0.728, abs=5e-4)


def test_icc_a1_is_pingouins_icc2_and_the_closed_form():
    rng = np.random.default_rng(1)
    gold = rng.normal(40, 8, 30)
    est = gold + 3 + rng.normal(0, 2, 30)  # an offset lowers absolute agreement
    icc = agreement.icc_a1(gold, est)
    assert icc.value == pytest.approx(agreement.icc_a1_point(np.column_stack([gold, est])))
    frame = pd.DataFrame(
        {"t": np.tile(np.arange(30), 2), "r": np.repeat([0, 1], 30), "y": np.r_[gold, est]}
    )
    ref = pingouin.intraclass_corr(frame, targets="t", raters="r", ratings="y")
    ref = ref.set_index("Type")
    ref = ref.loc["ICC(A,1)" if "ICC(A,1)" in ref.index else "ICC2"]  # pingouin >= 0.7 / older
    assert icc.value == pytest.approx(ref["ICC"])
    ci = ref["CI95"] if "CI95" in ref.index else ref["CI95%"]
    assert (icc.ci_low, icc.ci_high) == pytest.approx(tuple(ci))
    assert icc.ci_low < icc.value < icc.ci_high and icc.n_targets == 30
    assert "absolute agreement" in icc.form
    assert np.isnan(agreement.icc_a1(gold[:2], est[:2]).value)


def test_bland_altman_resampled_matches_one_resample_at_a_time():
    # Unequal subject sizes, so the per-subject shortcut is exercised with weights.
    rng = np.random.default_rng(3)
    sizes = [3, 5, 1, 4, 6, 2, 3, 7, 2, 4, 3]
    subj = np.repeat(np.arange(len(sizes)), sizes)
    d = rng.normal(2.0, 3.0, len(subj)) + rng.normal(0.0, 2.0, len(sizes))[subj]
    members = [np.flatnonzero(subj == s) for s in range(len(sizes))]
    draws = rng.integers(0, len(sizes), (200, len(sizes)))
    bias, lower, upper = agreement.bland_altman_resampled(d, members, draws)
    for b, draw in enumerate(draws):
        take = np.concatenate([members[i] for i in draw])
        codes = np.repeat(np.arange(len(draw)), [len(members[i]) for i in draw])
        ref = agreement.bland_altman_coded(d[take], codes)
        np.testing.assert_allclose(
            [bias[b], lower[b], upper[b]], [ref.bias, ref.lower, ref.upper], rtol=1e-12
        )


def test_bland_altman_resampled_one_repetition_each_has_no_within_variance():
    # n == k: the within-subject mean square is undefined and counts as 0, as in the
    # one-at-a-time form.
    d = np.array([1.0, 4.0, -2.0])
    members = [np.array([0]), np.array([1]), np.array([2])]
    draws = np.array([[0, 1, 2], [2, 2, 0]])
    bias, lower, upper = agreement.bland_altman_resampled(d, members, draws)
    for b, draw in enumerate(draws):
        ref = agreement.bland_altman_coded(d[draw], np.arange(3))
        np.testing.assert_allclose([bias[b], lower[b], upper[b]], [ref.bias, ref.lower, ref.upper])


def test_bland_altman_resampled_refuses_nan():
    with pytest.raises(ValueError, match="finite"):
        agreement.bland_altman_resampled(
            np.array([1.0, np.nan]), [np.array([0]), np.array([1])], np.array([[0, 1]])
        )


def test_one_block_of_draws_is_the_stream_of_one_draw_per_resample():
    # clinical_table draws (n_boot, k) at once; its CIs keep the seed's meaning only if
    # that is the same stream as n_boot draws of k.
    for k in (2, 3, 7, 8, 11):
        one, block = np.random.default_rng(11), np.random.default_rng(11)
        rows = np.stack([one.integers(0, k, k) for _ in range(50)])
        np.testing.assert_array_equal(rows, block.integers(0, k, (50, k)))
