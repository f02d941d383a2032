"""The paper's statistics on hand-computed cases."""

import math

import numpy as np
import scipy.stats

from jointbench.evaluation.scoring import stats
from jointbench.evaluation.tables import Table


def test_summary_of_finite_values():
    s = stats.summarize(np.array([4.0, 1.0, np.nan, 3.0, 2.0]))
    assert (s.mean, s.p25, s.p75, s.n) == (2.5, 1.75, 3.25, 4)
    empty = stats.summarize(np.array([np.nan]))
    assert empty.n == 0 and math.isnan(empty.mean)


def test_standard_error():
    assert math.isclose(
        stats.standard_error(np.array([1.0, 2.0, 3.0, 4.0])), 1.2909944 / 2, rel_tol=1e-6
    )
    assert math.isnan(stats.standard_error(np.array([1.0])))


def test_delta_epsilon_is_baseline_minus_estimator_absolute_error():
    d = stats.delta_epsilon(np.array([-10.0, 2.0, 5.0]), np.array([3.0, -4.0, np.nan]))
    np.testing.assert_array_equal(d[:2], [7.0, -2.0])
    assert np.isnan(d[2])


def test_wilcoxon_hand_computed():
    # Ranks of |d| = 1..5; positive ranks sum to 10. Mean n(n+1)/4 = 7.5, variance
    # n(n+1)(2n+1)/24 = 13.75: z = 2.5 / sqrt(13.75).
    w = stats.wilcoxon(np.array([1.0, 2.0, 3.0, 4.0, -5.0]))
    z = 2.5 / math.sqrt(13.75)
    assert math.isclose(w.statistic, z, rel_tol=1e-12)
    assert math.isclose(w.p_value, math.erfc(z / math.sqrt(2)), rel_tol=1e-9)
    assert w.n == 5


def test_wilcoxon_matches_scipy_and_is_signed():
    rng = np.random.default_rng(7)
    d = rng.normal(0.4, 1.0, 300)
    w = stats.wilcoxon(d)
    ref = scipy.stats.wilcoxon(d, method="approx")
    assert math.isclose(abs(w.statistic), abs(ref.zstatistic), rel_tol=1e-12)
    assert math.isclose(w.p_value, ref.pvalue, rel_tol=1e-12)
    assert w.statistic > 0
    assert stats.wilcoxon(-d).statistic < 0
    assert math.isnan(stats.wilcoxon(np.zeros(10)).statistic)


def _frames():
    """Two estimators, two trials (exercises a, b), one joint, one component, 3 frames."""
    rows = []
    errors = {
        ("base", "t1"): [10.0, -12.0, 8.0],
        ("base", "t2"): [20.0, 22.0, -24.0],
        ("new", "t1"): [1.0, 2.0, -3.0],
        ("new", "t2"): [25.0, 20.0, 21.0],
    }
    for (est, trial), errs in errors.items():
        for frame, err in enumerate(errs):
            rows.append((est, trial, {"t1": "a", "t2": "b"}[trial], frame, err))
    rows.reverse()  # pairing must not rely on row order
    cols = list(zip(*rows, strict=True))
    n = len(rows)
    return Table(
        {
            "estimator": cols[0],
            "family": cols[0],
            "params": [""] * n,
            "trial": cols[1],
            "exercise": cols[2],
            "seed": [0] * n,
            "side": ["right"] * n,
            "joint": ["hip"] * n,
            "component": ["flexion"] * n,
            "frame": cols[3],
            "error": np.array(cols[4]),
        }
    )


def test_summary_table_with_all_exercises():
    table = stats.summary_table(_frames())
    rows = {(r["estimator"], r["exercise"]): r for r in table.rows()}
    assert math.isclose(rows[("base", "a")]["mean"], 10.0)
    assert math.isclose(rows[("new", "b")]["mean"], 22.0)
    everything = rows[("base", "all")]
    assert everything["n"] == 6 and math.isclose(everything["mean"], 96.0 / 6)
    # Rows in first-seen order (the fixture lists "new" and "b" first), "all" last.
    assert list(table["estimator"][:3]) == ["new"] * 3
    assert list(table["exercise"][:3]) == ["b", "a", "all"]


def test_comparison_table_pairs_instants():
    table = stats.comparison_table(_frames(), [("base", "new")])
    rows = {r["exercise"]: r for r in table.rows()}
    # t1: |base| - |new| = 9, 10, 5; t2: -5, 2, 3.
    assert math.isclose(rows["a"]["mean_delta"], 8.0)
    assert math.isclose(rows["b"]["mean_delta"], 0.0)
    delta_all = np.array([9.0, 10.0, 5.0, -5.0, 2.0, 3.0])
    assert math.isclose(rows["all"]["mean_delta"], delta_all.mean())
    assert math.isclose(rows["all"]["statistic"], stats.wilcoxon(delta_all).statistic)
    assert rows["all"]["n"] == 6
    assert math.isclose(rows["all"]["se"], delta_all.std(ddof=1) / math.sqrt(6))


def test_pair_errors_with_the_whole_tables_codes_pairs_as_without():
    # Codes of the whole table (three estimators, shuffled rows, one instant missing for b) must
    # give the same pairs, in the same order, as codes of the two estimators' rows alone.
    from jointbench.evaluation.scoring import stats as st
    from jointbench.evaluation.tables import Table

    rng = np.random.default_rng(4)
    rows = [
        (est, trial, 0, side, "hip", comp, f)
        for est in ("a", "b", "c")
        for trial in ("t2", "t10", "t1")
        for side in ("right", "left")
        for comp in ("flexion", "module")
        for f in range(7)
        if not (est == "b" and trial == "t10" and f == 3)
    ]
    order = rng.permutation(len(rows))
    cols = list(zip(*[rows[i] for i in order], strict=True))
    names = ["estimator", "trial", "seed", "side", "joint", "component", "frame"]
    table = Table(
        {
            n: np.array(c, dtype=object if n not in ("seed", "frame") else int)
            for n, c in zip(names, cols, strict=True)
        }
    )
    table = table.with_column("error", rng.normal(size=len(table)))
    codes = table.codes(list(st.PAIR_KEYS))
    for b, e in (("a", "b"), ("c", "a"), ("b", "c")):
        eb0, ee0, r0 = st.pair_errors(table, b, e)
        sub = table.take((table["estimator"] == b) | (table["estimator"] == e))
        eb1, ee1, r1 = st.pair_errors(sub, b, e)
        eb2, ee2, r2 = st.pair_errors(table, b, e, codes)
        assert len(eb0) == 3 * 2 * 2 * 7 - (2 * 2 if "b" in (b, e) else 0)
        for x, y in ((eb0, eb1), (eb0, eb2), (ee0, ee1), (ee0, ee2)):
            np.testing.assert_array_equal(x, y)
        assert r0["trial"].tolist() == r1["trial"].tolist() == r2["trial"].tolist()
