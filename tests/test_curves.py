"""Time normalisation, ensembles and SPM1D paired tests."""

from __future__ import annotations

import numpy as np
import pytest
import spm1d

from jointbench.evaluation.scoring import curves
from jointbench.evaluation.tables import Table


def test_normalise_to_101_points_between_first_and_last_finite_frame():
    v = np.array([np.nan, 0.0, 1.0, np.nan, 3.0, 4.0, np.nan])
    out = curves.normalise(v)
    assert out.shape == (101,)
    # Frames 1..5 carry values 0..4 on a line (the gap at frame 3 interpolated).
    np.testing.assert_allclose(out, np.linspace(0.0, 4.0, 101))
    assert np.all(np.isnan(curves.normalise(np.array([np.nan, 1.0]))))


def test_spm_on_the_packages_own_paired_example():
    """spm1d's PlantarArchAngle example (ex1d_ttest_paired): the wrapper gives the
    package's own result, one supra-threshold cluster at the end of the stance phase."""
    ya, yb = spm1d.data.uv1d.tpaired.PlantarArchAngle().get_data()
    res = curves.spm_paired(ya, yb)
    ref = spm1d.stats.ttest_paired(ya, yb).inference(0.05, two_tailed=True)
    np.testing.assert_allclose(res["t"], ref.z)
    assert res["zstar"] == pytest.approx(ref.zstar)
    assert res["reject"] and len(res["clusters"]) == 1
    start, end, p = res["clusters"][0]
    # As the package computes it (spm1d 0.4.55): 95.6–100%, p = 0.037.
    assert (start, end) == pytest.approx((95.57, 100.0), abs=0.05)
    assert p == pytest.approx(0.0373, abs=5e-4)


def _curves_table(n_subjects: int, shift: float, rng: np.random.Generator) -> Table:
    """Two estimators' |error| curves; 'b' has ``shift`` more error at 40-60%."""
    rows: dict[str, list] = {k: [] for k in (*curves.CURVE_KEYS, "point")}
    rows.update({"estimate": [], "gold": [], "abs_error": []})
    x = np.arange(101)
    bump = shift * np.exp(-0.5 * ((x - 50) / 6.0) ** 2)
    for s in range(n_subjects):
        for r in range(3):
            base = 5 + rng.normal(0, 1) + np.cumsum(rng.normal(0, 0.2, 101))
            for est, extra in (("a", 0.0), ("b", 1.0)):
                # Smooth noise (a 21-point moving average), as random field theory assumes.
                noise = np.convolve(rng.normal(0, 1.5, 121), np.ones(21) / 21, "valid")
                y = base + extra * bump + noise
                key = (f"s{s}r{r}", f"s{s}", "ex", est, "right", "knee", "flexion")
                for k, v in zip(curves.CURVE_KEYS, key, strict=True):
                    rows[k] += [v] * 101
                rows["point"] += list(x)
                rows["estimate"] += list(y)
                rows["gold"] += [0.0] * 101
                rows["abs_error"] += list(np.abs(y))
    text = curves.CURVE_KEYS
    return Table({k: np.array(v, dtype=object if k in text else None) for k, v in rows.items()})


def test_spm_tables_find_a_known_difference_where_it_is_and_use_the_subject():
    rng = np.random.default_rng(4)
    table = _curves_table(8, 6.0, rng)
    summary, stat = curves.spm_tables(table, [("b", "a")])
    assert len(summary) == 1
    r = next(summary.rows())
    assert r["unit"] == "subject" and r["n"] == 8 and bool(r["reject"])
    t = stat["t"].astype(float)
    assert np.all(t[46:55] > r["zstar"])  # the bump is at 40-60%
    # Its cluster lies around it. (Elsewhere a false cluster may appear with probability
    # about α: with this seed one does, at 78%, p = 0.05.)
    first = r["clusters"].split(";")[0]
    start, end = (float(v) for v in first.split("%")[0].split("–"))
    assert 30 <= start <= 46 and 54 <= end <= 70
    # Fewer than 5 subjects: per-repetition curves, labelled as such.
    few, _ = curves.spm_tables(_curves_table(3, 6.0, rng), [("b", "a")])
    assert few["unit"][0] == "repetition" and few["n"][0] == 9


def test_ensemble_mean_and_sd_over_repetitions():
    rng = np.random.default_rng(2)
    table = _curves_table(2, 0.0, rng)
    ens = curves.ensemble_table(table)
    a = ens.take(ens["estimator"] == "a")
    y = np.array(
        [
            table["estimate"][(table["estimator"] == "a") & (table["trial"] == t)]
            for t in table.unique("trial")
        ],
        float,
    )
    np.testing.assert_allclose(a["mean"].astype(float), y.mean(axis=0))
    np.testing.assert_allclose(a["sd"].astype(float), y.std(axis=0, ddof=1))
    assert set(a["n"].tolist()) == {6}
    assert "gold" in set(ens["estimator"].tolist())


def test_spm_tables_of_many_pairs_are_those_of_each_pair_alone():
    """The per-group selections shared by the pairs (issue 16) change no pair's result:
    a third estimator shares both baselines, and the pairs run in one call or alone."""
    rng = np.random.default_rng(7)
    table = _curves_table(6, 4.0, rng)
    third = table.take(table["estimator"] == "a")
    shifted = third["abs_error"].astype(float) + rng.normal(0.0, 0.5, len(third))
    third = third.with_column("estimator", np.full(len(third), "c", dtype=object))
    table = Table.concat([table, third.with_column("abs_error", shifted)])
    pairs = [("b", "a"), ("b", "c"), ("a", "c"), ("b", "missing")]
    together = curves.spm_tables(table, pairs)
    alone = [curves.spm_tables(table, [pair]) for pair in pairs]
    assert len(together[0]) == 3  # the pair with no rows is left out, as alone
    for k, part in enumerate(together):
        expected = Table.concat([a[k] for a in alone if len(a[k])])
        assert part.columns == expected.columns
        for name in part.columns:
            assert part[name].tolist() == expected[name].tolist(), name
