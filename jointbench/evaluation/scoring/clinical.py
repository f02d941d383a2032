"""The clinical parameters a lab reads off a Kinect: range of motion and peak angle.

Per estimator × joint × component and parameter (``rom``, ``peak``), over the
repetitions × sides scored: Bland–Altman bias and 95% limits of agreement with repeated
measures per subject (:func:`~.agreement.bland_altman_repeated`), with 95% percentile
CIs from resampling subjects, and the ICC(A,1) with its 95% CI
(:func:`~.agreement.icc_a1`). Degrees.
"""

from __future__ import annotations

import numpy as np

from jointbench.evaluation.scoring.agreement import (
    bland_altman_coded,
    bland_altman_repeated,
    bland_altman_resampled,
    icc_a1,
)
from jointbench.evaluation.tables import Table

PARAMETERS = {"rom": ("rom_gold", "rom_error"), "peak": ("peak_gold", "peak_error")}
N_BOOTSTRAP = 1000
CLINICAL_COLUMNS = (
    "estimator",
    "joint",
    "component",
    "parameter",
    "bias",
    "bias_ci_low",
    "bias_ci_high",
    "loa_low",
    "loa_low_ci_low",
    "loa_low_ci_high",
    "loa_high",
    "loa_high_ci_low",
    "loa_high_ci_high",
    "sd_total",
    "var_between",
    "var_within",
    "icc",
    "icc_ci_low",
    "icc_ci_high",
    "n_subjects",
    "n",
)


def clinical_points(values: Table) -> Table:
    """Per repetition × side: gold and estimated parameter, their mean and difference.

    Parameters
    ----------
    values : Table
        Seed-averaged per-repetition, per-side metrics (``verdict.repetition_values``).

    Returns
    -------
    Table
        ``estimator, subject, trial, side, joint, component, parameter, gold, estimate,
        mean, difference`` (degrees; ``difference`` = estimate − gold), rows with both
        finite only.
    """
    text = ("estimator", "subject", "trial", "side", "joint", "component", "parameter")
    parts = []
    for name, (gold_col, err_col) in PARAMETERS.items():
        gold = values[gold_col].astype(float) if len(values) else np.zeros(0)
        diff = values[err_col].astype(float) if len(values) else np.zeros(0)
        ok = np.isfinite(gold) & np.isfinite(diff)
        rows = values.take(ok) if len(values) else values
        n = int(ok.sum())
        cols = {k: (rows[k] if n else np.zeros(0, object)) for k in text[:-1]}
        cols["parameter"] = np.full(n, name, dtype=object)
        cols["gold"] = gold[ok]
        cols["estimate"] = gold[ok] + diff[ok]
        cols["mean"] = gold[ok] + diff[ok] / 2
        cols["difference"] = diff[ok]
        parts.append(Table(cols))
    table = Table.concat(parts)
    if len(table.columns) == 0:
        return Table(
            {
                **{k: np.zeros(0, object) for k in text},
                **{k: np.zeros(0) for k in ("gold", "estimate", "mean", "difference")},
            }
        )
    return table


def _percentile_ci(values: np.ndarray) -> tuple[float, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if len(v) < 2:
        return float("nan"), float("nan")
    low, high = np.percentile(v, [2.5, 97.5])
    return float(low), float(high)


def _bootstrap_loop(
    d: np.ndarray, members: list[np.ndarray], draws: np.ndarray
) -> dict[str, np.ndarray]:
    """Resample by resample, for differences with NaN (which each resample leaves out)."""
    sizes = np.array([len(m) for m in members])
    # Relabel so that a subject drawn twice is two subjects: draw j is subject j, coded by
    # the rank of the text "j" ("10" before "2"), the order in which the labels were once
    # sorted as text.
    rank = np.argsort(np.argsort([str(j) for j in range(draws.shape[1])], kind="stable"))
    out: dict[str, list[float]] = {"bias": [], "lower": [], "upper": []}
    for draw in draws:
        take = np.concatenate([members[i] for i in draw])
        b = bland_altman_coded(d[take], np.repeat(rank, sizes[draw]))
        out["bias"].append(b.bias)
        out["lower"].append(b.lower)
        out["upper"].append(b.upper)
    return {k: np.asarray(v, float) for k, v in out.items()}


def clinical_table(points: Table, seed: int = 0, n_boot: int = N_BOOTSTRAP) -> Table:
    """Bland–Altman (repeated measures) and ICC(A,1) per estimator × angle × parameter.

    The CIs of the bias and of both limits resample subjects with replacement (each
    drawn subject brings all of its repetitions; a subject drawn twice counts as two);
    NaN with fewer than 2 subjects.

    Returns
    -------
    Table
        :data:`CLINICAL_COLUMNS`.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2020]))
    cols: dict[str, list] = {k: [] for k in CLINICAL_COLUMNS}
    keys = ["estimator", "joint", "component", "parameter"]
    for key, idx in sorted(points.groups(keys), key=lambda g: g[1][0]) if len(points) else []:
        d = points["difference"][idx].astype(float)
        subj = points["subject"][idx].astype(str)
        ba = bland_altman_repeated(d, subj)
        labels = list(dict.fromkeys(subj.tolist()))
        boot: dict[str, np.ndarray] = {k: np.zeros(0) for k in ("bias", "lower", "upper")}
        if len(labels) >= 2:
            members = [np.flatnonzero(subj == s) for s in labels]
            # One (n_boot, k) draw gives the same stream as n_boot draws of k (checked in
            # the tests); a subject drawn twice is two subjects.
            draws = rng.integers(0, len(labels), (n_boot, len(labels)))
            if np.all(np.isfinite(d)):
                boot["bias"], boot["lower"], boot["upper"] = bland_altman_resampled(
                    d, members, draws
                )
            else:
                boot = _bootstrap_loop(d, members, draws)
        icc = icc_a1(points["gold"][idx].astype(float), points["estimate"][idx].astype(float))
        row = dict(zip(keys, key, strict=True))
        bias_ci, low_ci, high_ci = (_percentile_ci(boot[k]) for k in ("bias", "lower", "upper"))
        row.update(
            bias=ba.bias,
            bias_ci_low=bias_ci[0],
            bias_ci_high=bias_ci[1],
            loa_low=ba.lower,
            loa_low_ci_low=low_ci[0],
            loa_low_ci_high=low_ci[1],
            loa_high=ba.upper,
            loa_high_ci_low=high_ci[0],
            loa_high_ci_high=high_ci[1],
            sd_total=ba.sd_total,
            var_between=ba.var_between,
            var_within=ba.var_within,
            icc=icc.value,
            icc_ci_low=icc.ci_low,
            icc_ci_high=icc.ci_high,
            n_subjects=ba.n_subjects,
            n=ba.n,
        )
        for k, v in row.items():
            cols[k].append(v)
    return Table(
        {
            k: np.array(
                v,
                dtype=object if k in keys else (np.int64 if k in ("n_subjects", "n") else float),
            )
            for k, v in cols.items()
        }
    )
