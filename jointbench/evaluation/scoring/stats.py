"""The paper's statistics: summaries of absolute errors, Δε and the Wilcoxon signed-rank test.

* **Summaries** (Table 2): mean, 25th and 75th percentile (numpy's default linear
  interpolation, Hyndman & Fan type 7) and count of the absolute error of each component,
  over the finite values only.
* **Δε** for a pair (baseline, estimator), per instant: ``|ε_baseline| - |ε_estimator|``,
  positive when the estimator is better (De Rosario et al. 2014, eq. 8). The same
  difference of absolute errors is also given per component (flexion, abduction, rotation).
* **Wilcoxon signed-rank test** on Δε: ``scipy.stats.wilcoxon(delta, method="approx")``
  (zeros dropped, ``zero_method="wilcox"``; no continuity correction). The reported
  ``statistic`` is the normal-approximation z of the sum of positive ranks (scipy's
  ``zstatistic`` with ``alternative="greater"``), so positive means Δε tends positive; the
  reported ``p_value`` is two-sided. These are the paper's W and P. Frames of one trial are
  not independent, so these p-values, like the paper's, overstate the evidence.

The table-level functions work on the long-form per-frame table of a study (columns
``trial, exercise, estimator, family, params, seed, side, joint, component, frame, error``;
angles in degrees).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats

from jointbench.evaluation.tables import Table

#: Row order of the tables.
SIDES = ("right", "left")
JOINT_ORDER = ("hip", "knee", "shoulder")
COMPONENT_ORDER = ("flexion", "abduction", "rotation", "module")
ALL = "all"


@dataclass(frozen=True)
class Summary:
    """Mean, 25th and 75th percentile and count of the finite values (NaN when none)."""

    mean: float
    p25: float
    p75: float
    n: int


@dataclass(frozen=True)
class SignedRank:
    """Wilcoxon signed-rank test: signed normal-approximation z, two-sided p, pairs used."""

    statistic: float
    p_value: float
    n: int


def summarize(values: np.ndarray) -> Summary:
    """Summary of the finite entries of ``values``, any shape."""
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return Summary(np.nan, np.nan, np.nan, 0)
    p25, p75 = np.percentile(v, [25, 75])
    return Summary(float(v.mean()), float(p25), float(p75), len(v))


def standard_error(values: np.ndarray) -> float:
    """Standard error of the mean of the finite entries (sample SD / sqrt(n)); NaN if n < 2."""
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return np.nan
    return float(v.std(ddof=1) / np.sqrt(len(v)))


def delta_epsilon(baseline_error: np.ndarray, estimator_error: np.ndarray) -> np.ndarray:
    """``|baseline error| - |estimator error|``, elementwise: positive where the estimator is
    better."""
    return np.abs(np.asarray(baseline_error, float)) - np.abs(np.asarray(estimator_error, float))


def wilcoxon(delta: np.ndarray) -> SignedRank:
    """Wilcoxon signed-rank test of the finite entries of ``delta`` against zero.

    Returns NaN statistic and p when fewer than two non-zero differences remain.
    """
    d = np.asarray(delta, float).ravel()
    d = d[np.isfinite(d)]
    if np.count_nonzero(d) < 2:
        return SignedRank(np.nan, np.nan, len(d))
    two_sided = scipy.stats.wilcoxon(d, method="approx")
    greater = scipy.stats.wilcoxon(d, method="approx", alternative="greater")
    return SignedRank(float(greater.zstatistic), float(two_sided.pvalue), len(d))


# --- over the per-frame table ----------------------------------------------------------


def _rank(values: np.ndarray, order: Sequence) -> np.ndarray:
    """Sort rank of each value: its position in ``order``, unknown values after, by first use."""
    seen = list(order)
    for v in values.tolist():
        if v not in seen:
            seen.append(v)
    pos = {v: i for i, v in enumerate(seen)}
    return np.array([pos[v] for v in values.tolist()], dtype=np.int64)


def _sorted(table: Table, orders: dict[str, Sequence]) -> Table:
    if len(table) == 0:
        return table
    present = [(name, order) for name, order in orders.items() if name in table]
    keys = [_rank(table[name], order) for name, order in reversed(present)]
    return table.take(np.lexsort(keys))


def _with_all(frames: Table, names: Sequence[str]) -> list[tuple[tuple, np.ndarray]]:
    """Groups by ``names`` with exercise as given, then with every exercise together."""
    out = list(frames.groups(names))
    rest = [n for n in names if n != "exercise"]
    for key, idx in frames.groups(rest):
        full = tuple(ALL if n == "exercise" else key[rest.index(n)] for n in names)
        out.append((full, idx))
    return out


def summary_table(frames: Table) -> Table:
    """Mean, p25, p75 and n of the absolute error per estimator × exercise × side × joint ×
    component, plus exercise ``all``.

    Parameters
    ----------
    frames : Table
        The long-form per-frame table (``error`` in degrees).

    Returns
    -------
    Table
        Columns ``estimator, family, params, exercise, side, joint, component, mean, p25,
        p75, n``.
    """
    names = ["estimator", "exercise", "side", "joint", "component"]
    rows: dict[str, list] = {k: [] for k in [*names[:1], "family", "params", *names[1:]]}
    stats: dict[str, list] = {"mean": [], "p25": [], "p75": [], "n": []}
    if len(frames) == 0:
        return Table({**rows, **stats})
    abs_error = np.abs(frames["error"].astype(float))
    for key, idx in _with_all(frames, names):
        s = summarize(abs_error[idx])
        for n, v in zip(names, key, strict=True):
            rows[n].append(v)
        rows["family"].append(frames["family"][idx[0]])
        rows["params"].append(frames["params"][idx[0]])
        for k in stats:
            stats[k].append(getattr(s, k))
    table = Table({**rows, **stats})
    return _sorted(table, _orders(frames))


def _orders(frames: Table) -> dict[str, Sequence]:
    return {
        "baseline": frames.unique("estimator") if "estimator" in frames else [],
        "estimator": frames.unique("estimator"),
        "exercise": [*frames.unique("exercise"), ALL],
        "side": SIDES,
        "joint": JOINT_ORDER,
        "component": COMPONENT_ORDER,
    }


def pair_errors(
    frames: Table, baseline: str, estimator: str
) -> tuple[np.ndarray, np.ndarray, Table]:
    """Errors of two estimators on the same instants.

    Rows are matched on ``trial, seed, side, joint, component, frame``.

    Returns
    -------
    baseline_error, estimator_error : array, shape (M,)
    rows : Table
        The baseline's matched rows (for their grouping columns).
    """
    keys = ["trial", "seed", "side", "joint", "component", "frame"]
    is_b = frames["estimator"] == baseline
    is_e = frames["estimator"] == estimator
    sub = frames.take(is_b | is_e)
    code = sub.codes(keys)
    sel_b = sub["estimator"] == baseline
    idx_b = np.flatnonzero(sel_b)
    idx_e = np.flatnonzero(~sel_b)
    _, ib, ie = np.intersect1d(code[idx_b], code[idx_e], assume_unique=True, return_indices=True)
    rows_b = sub.take(idx_b[ib])
    err_e = sub["error"][idx_e[ie]].astype(float)
    return rows_b["error"].astype(float), err_e, rows_b


def comparison_table(frames: Table, pairs: Sequence[tuple[str, str]]) -> Table:
    """Δ of absolute errors per (baseline, estimator) × exercise × side × joint × component.

    The ``module`` component is the paper's Δε; flexion, abduction and rotation are the
    same difference for each Euler component.

    Returns
    -------
    Table
        Columns ``baseline, estimator, family, params, exercise, side, joint, component,
        mean_delta, p25, p75, se, statistic, p_value, n`` (degrees; see :func:`wilcoxon`).
    """
    names = ["exercise", "side", "joint", "component"]
    cols: dict[str, list] = {
        k: []
        for k in [
            "baseline",
            "estimator",
            "family",
            "params",
            *names,
            "mean_delta",
            "p25",
            "p75",
            "se",
            "statistic",
            "p_value",
            "n",
        ]
    }
    for baseline, estimator in pairs if len(frames) else []:
        err_b, err_e, rows = pair_errors(frames, baseline, estimator)
        if len(rows) == 0:
            continue
        delta = delta_epsilon(err_b, err_e)
        est_rows = frames.take(frames["estimator"] == estimator)
        family, params = est_rows["family"][0], est_rows["params"][0]
        for key, idx in _with_all(rows, names):
            s = summarize(delta[idx])
            w = wilcoxon(delta[idx])
            values = {
                "baseline": baseline,
                "estimator": estimator,
                "family": family,
                "params": params,
                **dict(zip(names, key, strict=True)),
                "mean_delta": s.mean,
                "p25": s.p25,
                "p75": s.p75,
                "se": standard_error(delta[idx]),
                "statistic": w.statistic,
                "p_value": w.p_value,
                "n": s.n,
            }
            for k, v in values.items():
                cols[k].append(v)
    table = Table(cols)
    return _sorted(table, _orders(frames)) if len(frames) else table
