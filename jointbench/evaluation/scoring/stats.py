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


#: The columns that make one instant of one angle: two estimators' rows are paired on them.
PAIR_KEYS = ("trial", "seed", "side", "joint", "component", "frame")


def pair_errors(
    frames: Table, baseline: str, estimator: str, codes: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, Table]:
    """Errors of two estimators on the same instants.

    Rows are matched on :data:`PAIR_KEYS` (``trial, seed, side, joint, component,
    frame``).

    Parameters
    ----------
    frames : Table
        The per-frame table.
    baseline, estimator : str
        The two estimators' labels.
    codes : array of int, shape (N,), optional
        ``frames.codes(PAIR_KEYS)``, for a caller that pairs several estimators of the
        same table (computed here if not given; the result is the same either way).

    Returns
    -------
    baseline_error, estimator_error : array, shape (M,)
    rows : Table
        The baseline's matched rows (for their grouping columns), ordered by their keys.
    """
    if codes is None:
        codes = frames.codes(list(PAIR_KEYS))
    idx_b = np.flatnonzero(frames["estimator"] == baseline)
    idx_e = np.flatnonzero(frames["estimator"] == estimator)
    # Codes of the whole table order rows as the codes of the two estimators' rows alone
    # would (both are lexicographic in the sorted values of each key), so the pairing and
    # its order are the same as from codes of the subset.
    _, ib, ie = np.intersect1d(codes[idx_b], codes[idx_e], assume_unique=True, return_indices=True)
    rows_b = frames.take(idx_b[ib])
    err_e = frames["error"][idx_e[ie]].astype(float)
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


# --- per-repetition errors ---------------------------------------------------------------


def per_repetition_flexion(repetitions: Table, estimator: str, joint: str) -> dict[str, float]:
    """Flexion MAE of one estimator per trial (repetition), sides and seeds pooled.

    Parameters
    ----------
    repetitions : Table
        The per-repetition table (``studies.results.repetitions_table``; ``mae`` in degrees).
    estimator, joint : str
        Estimator label and anatomical joint (``hip``, ``knee``).

    Returns
    -------
    dict
        ``trial -> mean of the trial's per-side, per-seed MAE`` (degrees), in table order.
    """
    rows = repetitions.take(
        (repetitions["estimator"] == estimator)
        & (repetitions["joint"] == joint)
        & (repetitions["component"] == "flexion")
    )
    values: dict[str, list[float]] = {}
    for trial, mae in zip(rows["trial"].tolist(), rows["mae"].astype(float), strict=True):
        values.setdefault(trial, []).append(mae)
    out = {}
    for trial, v in values.items():
        finite = [x for x in v if np.isfinite(x)]
        out[trial] = float(np.mean(finite)) if finite else float("nan")
    return out


def repetition_wilcoxon(
    repetitions: Table, baseline: str, estimator: str, joint: str
) -> tuple[float, float, int, np.ndarray, np.ndarray]:
    """Paired two-sided Wilcoxon signed-rank test of per-repetition flexion MAE.

    Returns
    -------
    statistic, p_value : float
        ``scipy.stats.wilcoxon(baseline, estimator)`` (NaN when it cannot be computed).
    n : int
        Repetitions with a finite value for both.
    baseline_mae, estimator_mae : array, shape (n,)
        Degrees.
    """
    b = per_repetition_flexion(repetitions, baseline, joint)
    e = per_repetition_flexion(repetitions, estimator, joint)
    trials = [t for t in b if t in e and np.isfinite(b[t]) and np.isfinite(e[t])]
    xb = np.array([b[t] for t in trials], float)
    xe = np.array([e[t] for t in trials], float)
    stat = p = float("nan")
    if len(trials) >= 2 and np.any(xb != xe):
        res = scipy.stats.wilcoxon(xb, xe, alternative="two-sided")
        stat, p = float(res.statistic), float(res.pvalue)
    return stat, p, len(trials), xb, xe


REPETITION_JOINTS = ("hip", "knee")


def repetition_flexion_means(repetitions: Table) -> Table:
    """Mean over repetitions of each estimator's per-repetition flexion MAE.

    Returns
    -------
    Table
        Columns ``estimator, hip_flexion, knee_flexion`` (degrees, NaN when none) and
        ``repetitions`` (the larger of the two joints' repetition counts).
    """
    cols: dict[str, list] = {"estimator": [], "hip_flexion": [], "knee_flexion": []}
    cols["repetitions"] = []
    for est in repetitions.unique("estimator") if len(repetitions) else []:
        counts = []
        for joint in REPETITION_JOINTS:
            values = per_repetition_flexion(repetitions, est, joint)
            v = np.array([x for x in values.values() if np.isfinite(x)])
            cols[f"{joint}_flexion"].append(float(v.mean()) if len(v) else np.nan)
            counts.append(len(values))
        cols["estimator"].append(est)
        cols["repetitions"].append(max(counts))
    return Table(
        {
            "estimator": np.array(cols["estimator"], dtype=object),
            "hip_flexion": np.array(cols["hip_flexion"], float),
            "knee_flexion": np.array(cols["knee_flexion"], float),
            "repetitions": np.array(cols["repetitions"], np.int64),
        }
    )


def repetition_tests(repetitions: Table, pairs: Sequence[tuple[str, str]]) -> Table:
    """:func:`repetition_wilcoxon` of hip and knee flexion for every pair.

    Returns
    -------
    Table
        Columns ``baseline, estimator, joint, component, mae_baseline, mae_estimator,
        delta, statistic, p_value, n`` (degrees; ``delta`` = baseline − estimator mean MAE);
        pairs with no repetition in common are left out.
    """
    names = ["baseline", "estimator", "joint", "component", "mae_baseline", "mae_estimator"]
    cols: dict[str, list] = {k: [] for k in [*names, "delta", "statistic", "p_value", "n"]}
    for baseline, estimator in pairs if len(repetitions) else []:
        for joint in REPETITION_JOINTS:
            stat, p, n, xb, xe = repetition_wilcoxon(repetitions, baseline, estimator, joint)
            if n == 0:
                continue
            row = {
                "baseline": baseline,
                "estimator": estimator,
                "joint": joint,
                "component": "flexion",
                "mae_baseline": float(xb.mean()),
                "mae_estimator": float(xe.mean()),
                "delta": float(xb.mean() - xe.mean()),
                "statistic": stat,
                "p_value": p,
                "n": n,
            }
            for k, v in row.items():
                cols[k].append(v)
    text = ("baseline", "estimator", "joint", "component")
    return Table(
        {
            k: np.array(v, dtype=object if k in text else (np.int64 if k == "n" else float))
            for k, v in cols.items()
        }
    )


# --- matched instants for the Figure 2 analogue -------------------------------------------

#: (joint, component) of the Figure 2 panels, as in the paper's Table 2.
SCATTER_COMPONENTS = (
    ("hip", "flexion"),
    ("hip", "abduction"),
    ("hip", "rotation"),
    ("knee", "flexion"),
)
#: Largest number of matched instants kept per pair × side × joint × component.
MAX_POINTS = 3000


def even_subsample(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of a deterministic, evenly spread subsample of ``n`` items (all if few)."""
    return np.arange(n) if n <= max_points else np.linspace(0, n - 1, max_points).astype(int)


def paired_points(
    frames: Table, pairs: Sequence[tuple[str, str]], max_points: int = MAX_POINTS
) -> Table:
    """Errors of two estimators on the same instants, for the Figure 2 scatter.

    Per pair × side × joint × component of :data:`SCATTER_COMPONENTS`, the instants where
    both errors are finite, evenly subsampled to at most ``max_points``.

    Returns
    -------
    Table
        Columns ``baseline, estimator, side, joint, component, baseline_error,
        estimator_error`` (degrees, signed).
    """
    text = ("baseline", "estimator", "side", "joint", "component")
    parts = []
    codes = frames.codes(list(PAIR_KEYS)) if len(frames) and len(pairs) else None
    for baseline, estimator in pairs if len(frames) else []:
        err_b, err_e, rows = pair_errors(frames, baseline, estimator, codes)
        for (side, joint, component), idx in rows.groups(["side", "joint", "component"]):
            if (joint, component) not in SCATTER_COMPONENTS:
                continue
            xb, ye = err_b[idx], err_e[idx]
            ok = np.isfinite(xb) & np.isfinite(ye)
            keep = even_subsample(int(ok.sum()), max_points)
            n = len(keep)
            values = (baseline, estimator, side, joint, component)
            cols = {k: np.full(n, v, dtype=object) for k, v in zip(text, values, strict=True)}
            cols["baseline_error"] = xb[ok][keep]
            cols["estimator_error"] = ye[ok][keep]
            parts.append(Table(cols))
    table = Table.concat(parts)
    if len(table.columns) == 0:
        empty = {k: np.zeros(0, object) for k in text}
        return Table({**empty, "baseline_error": np.zeros(0), "estimator_error": np.zeros(0)})
    return table
