"""Time-normalised curves, their ensembles, and SPM1D paired tests between estimators.

Every repetition (a trial's scored frames, from its first to its last frame with a
finite value) is resampled to :data:`N_POINTS` = 101 points, 0–100% of the movement, by
linear interpolation; seeds are averaged point by point (a deterministic estimator's
seeds are identical, so averaging changes nothing). Flexion only
(:data:`CURVE_COMPONENTS`): it is what the figures show and what SPM tests, and it keeps
``curves.csv`` a fraction of ``frames.csv``.

SPM (Pataky 2010, the ``spm1d`` package): per pair × joint, a paired t test on the
normalised absolute-error curves (sides averaged within a repetition), on per-subject
mean curves with at least 5 subjects, else on per-repetition curves (whose independence
the test then assumes; the ``unit`` column says which). Random field theory threshold at
α = 0.05, two-tailed.
"""

from __future__ import annotations

import numpy as np

from jointbench.evaluation.tables import Table

N_POINTS = 101
CURVE_COMPONENTS = ("flexion",)
MIN_SUBJECTS = 5
ALPHA = 0.05
CURVE_KEYS = ("trial", "subject", "exercise", "estimator", "side", "joint", "component")


def normalise(values: np.ndarray, n_points: int = N_POINTS) -> np.ndarray:
    """A curve resampled to ``n_points`` from its first to its last finite value.

    Parameters
    ----------
    values : array, shape (T,)
        One value per frame (NaN: missing; interior gaps are interpolated across).

    Returns
    -------
    array, shape (n_points,)
        All NaN when fewer than 2 values are finite.
    """
    v = np.asarray(values, float)
    ok = np.flatnonzero(np.isfinite(v))
    if len(ok) < 2:
        return np.full(n_points, np.nan)
    frames = np.arange(ok[0], ok[-1] + 1)
    keep = np.isfinite(v[frames])
    target = np.linspace(ok[0], ok[-1], n_points)
    return np.interp(target, frames[keep], v[frames][keep])


def curves_table(frames: Table) -> Table:
    """Normalised estimate, gold and |error| curves per repetition, seeds averaged.

    Returns
    -------
    Table
        :data:`CURVE_KEYS`, ``point`` (0…100, % of the movement), ``estimate``, ``gold``,
        ``abs_error`` (degrees).
    """
    rows = frames.take(np.isin(frames["component"], CURVE_COMPONENTS)) if len(frames) else frames
    parts = []
    if len(rows):
        est, gold = rows["estimate"].astype(float), rows["gold"].astype(float)
        err = np.abs(rows["error"].astype(float))
        for key, idx in sorted(rows.groups(list(CURVE_KEYS)), key=lambda g: g[1][0]):
            curves = []
            for _, sidx in rows.take(idx).groups(["seed"]):
                at = idx[sidx]
                at = at[np.argsort(rows["frame"][at])]
                curves.append([normalise(est[at]), normalise(gold[at]), normalise(err[at])])
            with np.errstate(invalid="ignore"):
                mean = np.nanmean(np.array(curves), axis=0) if curves else None
            if mean is None:
                continue
            cols = {
                k: np.full(N_POINTS, v, dtype=object) for k, v in zip(CURVE_KEYS, key, strict=True)
            }
            cols["point"] = np.arange(N_POINTS, dtype=np.int64)
            cols["estimate"], cols["gold"], cols["abs_error"] = mean
            parts.append(Table(cols))
    table = Table.concat(parts)
    if len(table.columns) == 0:
        return Table(
            {
                **{k: np.zeros(0, object) for k in CURVE_KEYS},
                "point": np.zeros(0, np.int64),
                **{k: np.zeros(0) for k in ("estimate", "gold", "abs_error")},
            }
        )
    return table


def _matrix(curves: Table, value: str, by: list[str]) -> tuple[list[tuple], np.ndarray]:
    """(keys, array (n, N_POINTS)) of one column, one row per distinct ``by``."""
    keys, rows = [], []
    for key, idx in sorted(curves.groups(by), key=lambda g: g[1][0]):
        v = np.full(N_POINTS, np.nan)
        v[curves["point"][idx].astype(int)] = curves[value][idx].astype(float)
        keys.append(key)
        rows.append(v)
    return keys, np.array(rows).reshape(len(rows), N_POINTS)


def ensemble_table(curves: Table) -> Table:
    """Mean ± SD over repetitions per exercise × side × joint × component, gold and each
    estimator (``estimator = "gold"`` for the gold standard, from the first estimator's
    rows: every estimator is scored against the same gold).

    Returns
    -------
    Table
        ``exercise, side, joint, component, estimator, point, mean, sd, n``.
    """
    names = ["exercise", "side", "joint", "component", "estimator"]
    parts = []
    for key, idx in (
        sorted(curves.groups(["exercise", "side", "joint", "component"]), key=lambda g: g[1][0])
        if len(curves)
        else []
    ):
        sub = curves.take(idx)
        first = sub["estimator"][0]
        series = [("gold", sub.take(sub["estimator"] == first), "gold")]
        series += [
            (e, sub.take(sub["estimator"] == e), "estimate") for e in sub.unique("estimator")
        ]
        for label, rows, column in series:
            _, y = _matrix(rows, column, ["trial"])
            ok = np.isfinite(y)
            n = ok.sum(axis=0)
            with np.errstate(invalid="ignore", divide="ignore"):
                mean = np.where(n > 0, np.nansum(y, axis=0) / np.maximum(n, 1), np.nan)
                sd = np.sqrt(
                    np.where(
                        n > 1, np.nansum((y - mean) ** 2, axis=0) / np.maximum(n - 1, 1), np.nan
                    )
                )
            cols = {
                k: np.full(N_POINTS, v, dtype=object)
                for k, v in zip(names, (*key, label), strict=True)
            }
            cols["point"] = np.arange(N_POINTS, dtype=np.int64)
            cols["mean"], cols["sd"], cols["n"] = mean, sd, n.astype(np.int64)
            parts.append(Table(cols))
    table = Table.concat(parts)
    if len(table.columns) == 0:
        return Table(
            {
                **{k: np.zeros(0, object) for k in names},
                "point": np.zeros(0, np.int64),
                "mean": np.zeros(0),
                "sd": np.zeros(0),
                "n": np.zeros(0, np.int64),
            }
        )
    return table


def spm_paired(ya: np.ndarray, yb: np.ndarray, alpha: float = ALPHA) -> dict:
    """SPM1D paired t test of two sets of curves, two-tailed, RFT threshold.

    Parameters
    ----------
    ya, yb : array, shape (n, Q)
        Paired curves (row i of each from the same unit).

    Returns
    -------
    dict
        ``t`` (Q,), ``zstar``, ``reject`` (bool), ``clusters`` as a list of
        ``(start %, end %, p)``, ``df``.
    """
    import spm1d

    res = spm1d.stats.ttest_paired(np.asarray(ya, float), np.asarray(yb, float))
    inf = res.inference(alpha, two_tailed=True)
    clusters = [(float(c.endpoints[0]), float(c.endpoints[1]), float(c.P)) for c in inf.clusters]
    return {
        "t": np.asarray(inf.z, float),
        "zstar": float(inf.zstar),
        "reject": bool(inf.h0reject),
        "clusters": clusters,
        "df": float(np.ravel(inf.df)[-1]),
    }


def spm_tables(curves: Table, pairs: list[tuple[str, str]]) -> tuple[Table, Table]:
    """SPM paired tests of |error| curves for every pair × joint × component.

    Returns
    -------
    summary : Table
        ``baseline, estimator, joint, component, unit, n, zstar, reject, clusters``
        (text ``start–end% (p=…)``; ``unit`` subject or repetition).
    statistic : Table
        ``baseline, estimator, joint, component, point, t, zstar`` for the figure.
    """
    text = ("baseline", "estimator", "joint", "component", "unit", "clusters")
    s_cols: dict[str, list] = {k: [] for k in (*text[:5], "n", "zstar", "reject", "clusters")}
    parts = []
    # Each joint × component's rows, subjects and per-estimator curves are the same for
    # every pair: selected once, not once per pair.
    groups = [
        _SpmGroup(key, curves.take(idx)) for key, idx in curves.groups(["joint", "component"])
    ]
    for baseline, estimator in pairs if len(curves) else []:
        for group in groups:
            joint, component = group.key
            # Sides averaged within a repetition, then per subject with enough subjects.
            by_b = group.side_means(baseline)
            by_e = group.side_means(estimator)
            if by_b is None or by_e is None:
                continue
            trials = [t for t in by_b if t in by_e]
            subject_of = group.subject_of()
            subjects = list(dict.fromkeys(subject_of[t] for t in trials))
            if len(subjects) >= MIN_SUBJECTS:
                unit = "subject"
                ya = np.array(
                    [
                        np.mean([by_b[t] for t in trials if subject_of[t] == s], axis=0)
                        for s in subjects
                    ]
                )
                yb2 = np.array(
                    [
                        np.mean([by_e[t] for t in trials if subject_of[t] == s], axis=0)
                        for s in subjects
                    ]
                )
            else:
                unit = "repetition"
                ya = np.array([by_b[t] for t in trials])
                yb2 = np.array([by_e[t] for t in trials])
            ok = np.all(np.isfinite(ya), axis=1) & np.all(np.isfinite(yb2), axis=1)
            ya, yb2 = ya[ok], yb2[ok]
            if len(ya) < 3 or np.allclose(ya, yb2):
                continue
            res = spm_paired(ya, yb2)
            row = {
                "baseline": baseline,
                "estimator": estimator,
                "joint": joint,
                "component": component,
                "unit": unit,
                "n": len(ya),
                "zstar": res["zstar"],
                "reject": res["reject"],
                "clusters": "; ".join(
                    f"{a:.0f}–{b:.0f}% (p={p:.3g})" for a, b, p in res["clusters"]
                ),
            }
            for k, v in row.items():
                s_cols[k].append(v)
            n = N_POINTS
            parts.append(
                Table(
                    {
                        "baseline": np.full(n, baseline, dtype=object),
                        "estimator": np.full(n, estimator, dtype=object),
                        "joint": np.full(n, joint, dtype=object),
                        "component": np.full(n, component, dtype=object),
                        "point": np.arange(n, dtype=np.int64),
                        "t": res["t"],
                        "zstar": np.full(n, res["zstar"]),
                    }
                )
            )
    summary = Table(
        {
            k: np.array(
                v,
                dtype=object
                if k in text
                else (np.int64 if k == "n" else (bool if k == "reject" else float)),
            )
            for k, v in s_cols.items()
        }
    )
    stat = Table.concat(parts)
    if len(stat.columns) == 0:
        stat = Table(
            {
                **{k: np.zeros(0, object) for k in text[:4]},
                "point": np.zeros(0, np.int64),
                "t": np.zeros(0),
                "zstar": np.zeros(0),
            }
        )
    return summary, stat


class _SpmGroup:
    """One joint × component of the curves table, for :func:`spm_tables`: its rows, and
    each estimator's side-mean curves and the trials' subjects, computed on first use."""

    def __init__(self, key: tuple, rows: Table) -> None:
        self.key = key
        self._rows = rows
        self._means: dict[str, dict[str, np.ndarray] | None] = {}
        self._subjects: dict[str, str] | None = None

    def side_means(self, estimator: str) -> dict[str, np.ndarray] | None:
        """Trial -> the estimator's |error| curve, shape (N_POINTS,), averaged over its
        sides; None when the estimator has no row here."""
        if estimator not in self._means:
            rows = self._rows
            keys, y = _matrix(
                rows.take(rows["estimator"] == estimator), "abs_error", ["trial", "side"]
            )
            self._means[estimator] = _side_mean(keys, y) if len(keys) else None
        return self._means[estimator]

    def subject_of(self) -> dict[str, str]:
        """Trial -> subject."""
        if self._subjects is None:
            rows = self._rows
            self._subjects = dict(
                zip(rows["trial"].tolist(), rows["subject"].tolist(), strict=True)
            )
        return self._subjects


def _side_mean(keys: list[tuple], y: np.ndarray) -> dict[str, np.ndarray]:
    """Trial -> the mean curve over its sides."""
    out: dict[str, list[np.ndarray]] = {}
    for (trial, _side), row in zip(keys, y, strict=True):
        out.setdefault(trial, []).append(row)
    return {t: np.mean(v, axis=0) for t, v in out.items()}
