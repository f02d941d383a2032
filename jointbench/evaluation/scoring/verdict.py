"""The verdict: which estimator is better, with the subject as the independent unit.

Aggregation is frame → repetition → subject. For a pair (baseline, estimator), a joint
and a component, each repetition gives ``d = MAE_baseline - MAE_estimator`` (degrees,
positive: the estimator is better), from its seed-averaged and side-averaged MAE
(:func:`repetition_values`). Then:

* ``subject bootstrap``: the mean over subjects of the per-subject mean ``d``, with a 95%
  percentile CI from resampling subjects with replacement (a cluster bootstrap: every
  repetition of a drawn subject comes along);
* ``paired t`` and ``wilcoxon`` on the per-subject means (the paired t with its CI; the
  Wilcoxon signed-rank test with its rank-biserial correlation);
* ``mixedlm``: a linear mixed model of the per-repetition differences with a random
  intercept per subject and a variance component per exercise within subject
  (``statsmodels`` MixedLM, REML). Modelling the within-repetition difference is the
  paired form of the model of the errors with the estimator as a fixed effect: a
  repetition's shared part cancels, and the intercept is the estimator's fixed effect.
  Its CI and p use a t distribution with (subjects - 1) degrees of freedom, the
  between-subject df of a balanced design, since a Wald z with 8 subjects rejects a true
  null about 9% of the time.

Below :data:`MIN_SUBJECTS` subjects, a subject-level p-value cannot be meaningful: those
rows keep their estimate but no p, and the same tests are reported at the repetition
level instead, the mixed model then clustering repetitions by subject × exercise
(the offsets of the errors are nearly constant there) with (clusters - 1) df. The ``unit``
column says which unit a row's test uses.

Multiplicity: one direction per pair (the first seen), and Holm (or Benjamini–Hochberg)
across the study's comparisons within each method (``statsmodels.stats.multitest``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TypeVar

import numpy as np
import scipy.stats

from jointbench.evaluation.scoring.agreement import CURVE_METRICS, curve_metrics
from jointbench.evaluation.tables import Table

#: Fewest subjects for a subject-level p-value.
MIN_SUBJECTS = 5
#: Subject-bootstrap resamples.
N_BOOTSTRAP = 2000
CORRECTIONS = ("holm", "fdr_bh")
ALPHA = 0.05
T = TypeVar("T")
#: Methods, in row order. The headline is ``mixedlm`` (subject level, or repetition level
#: below :data:`MIN_SUBJECTS` subjects).
METHODS = ("subject bootstrap", "paired t", "wilcoxon", "mixedlm")
VERDICT_COLUMNS = (
    "baseline",
    "estimator",
    "joint",
    "component",
    "mean_delta",
    "ci_low",
    "ci_high",
    "statistic",
    "p",
    "p_adjusted",
    "unit",
    "n_subjects",
    "n_repetitions",
    "method",
)
REPETITION_ID = ("trial", "subject", "exercise", "estimator", "family", "params")


# --- frame → repetition → subject ---------------------------------------------------------


def repetition_metrics(frames: Table) -> Table:
    """Per-repetition metrics of every unit, per side, joint and component.

    Parameters
    ----------
    frames : Table
        The per-frame table (``error``, ``estimate``, ``gold`` in degrees).

    Returns
    -------
    Table
        ``trial, subject, exercise, estimator, family, params, seed, side, joint,
        component``, the metrics of :data:`~.agreement.CURVE_METRICS` and ``n_frames``
        (finite errors), in order of first appearance.
    """
    keys = [*REPETITION_ID, "seed", "side", "joint", "component"]
    cols: dict[str, list] = {k: [] for k in (*keys, *CURVE_METRICS, "n_frames")}
    if len(frames):
        error = frames["error"].astype(float)
        estimate = frames["estimate"].astype(float)
        gold = frames["gold"].astype(float)
        groups = sorted(frames.groups(keys), key=lambda g: g[1][0])
        for key, idx in groups:
            m = curve_metrics(error[idx], estimate[idx], gold[idx])
            for k, v in zip(keys, key, strict=True):
                cols[k].append(v)
            for k in CURVE_METRICS:
                cols[k].append(m[k])
            cols["n_frames"].append(int(np.isfinite(error[idx]).sum()))
    return _typed(cols, text=[k for k in keys if k != "seed"], ints=("seed", "n_frames"))


def _typed(cols: dict[str, list], text: Sequence[str], ints: Sequence[str]) -> Table:
    return Table(
        {
            k: np.array(v, dtype=object if k in text else (np.int64 if k in ints else float))
            for k, v in cols.items()
        }
    )


def deterministic_estimators(per_seed: Table) -> set[str]:
    """Estimators whose metrics are identical across seeds on every repetition.

    Such an estimator ran once in effect: counting its seeds would add fake observations.
    An estimator run with one seed only is counted as deterministic (nothing to average).
    """
    out = set()
    keys = ["trial", "side", "joint", "component"]
    for est in per_seed.unique("estimator") if len(per_seed) else []:
        rows = per_seed.take(per_seed["estimator"] == est)
        same = True
        for _, idx in rows.groups(keys):
            v = rows["mae"][idx].astype(float)
            b = rows["bias"][idx].astype(float)
            if not (np.array_equal(v, np.full(len(v), v[0]), equal_nan=True)) or not (
                np.array_equal(b, np.full(len(b), b[0]), equal_nan=True)
            ):
                same = False
                break
        if same:
            out.add(est)
    return out


def repetition_values(per_seed: Table) -> Table:
    """Seeds averaged per repetition: one row per trial × estimator × side × joint × component.

    A deterministic estimator (:func:`deterministic_estimators`) keeps its first seed
    only; a stochastic one has each metric averaged over seeds, and ``mc_sd_mae`` is the
    SD of its MAE across seeds (Monte Carlo error of one run; NaN for one seed).

    Returns
    -------
    Table
        ``trial, subject, exercise, estimator, family, params, side, joint, component``,
        the metrics, ``n_frames`` (first seed's), ``n_seeds`` and ``mc_sd_mae``.
    """
    keys = [*REPETITION_ID, "side", "joint", "component"]
    cols: dict[str, list] = {k: [] for k in (*keys, *CURVE_METRICS, "n_frames")}
    cols.update({"n_seeds": [], "mc_sd_mae": []})
    if len(per_seed) == 0:
        return _typed(cols, text=keys, ints=("n_frames", "n_seeds"))
    fixed = deterministic_estimators(per_seed)
    for key, idx in sorted(per_seed.groups(keys), key=lambda g: g[1][0]):
        if key[REPETITION_ID.index("estimator")] in fixed:
            idx = idx[:1]
        for k, v in zip(keys, key, strict=True):
            cols[k].append(v)
        for k in CURVE_METRICS:
            cols[k].append(_nanmean(per_seed[k][idx].astype(float)))
        cols["n_frames"].append(int(per_seed["n_frames"][idx[0]]))
        mae = per_seed["mae"][idx].astype(float)
        mae = mae[np.isfinite(mae)]
        cols["n_seeds"].append(len(idx))
        cols["mc_sd_mae"].append(float(np.std(mae, ddof=1)) if len(mae) > 1 else np.nan)
    return _typed(cols, text=keys, ints=("n_frames", "n_seeds"))


def _nanmean(v: np.ndarray) -> float:
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


def side_pooled(values: Table) -> Table:
    """Per repetition, each metric averaged over the sides scored (both legs of one
    repetition are not independent observations).

    Returns
    -------
    Table
        ``trial, subject, exercise, estimator, family, params, joint, component``, the
        metrics, ``n_seeds`` and ``mc_se_mae`` (Monte Carlo standard error of the
        repetition's MAE: the sides' ``mc_sd_mae / sqrt(n_seeds)`` averaged in quadrature).
    """
    keys = [*REPETITION_ID, "joint", "component"]
    cols: dict[str, list] = {k: [] for k in (*keys, *CURVE_METRICS, "n_seeds", "mc_se_mae")}
    if len(values) == 0:
        return _typed(cols, text=keys, ints=("n_seeds",))
    for key, idx in sorted(values.groups(keys), key=lambda g: g[1][0]):
        for k, v in zip(keys, key, strict=True):
            cols[k].append(v)
        for k in CURVE_METRICS:
            cols[k].append(_nanmean(values[k][idx].astype(float)))
        n_seeds = values["n_seeds"][idx].astype(float)
        se = values["mc_sd_mae"][idx].astype(float) / np.sqrt(n_seeds)
        cols["n_seeds"].append(int(n_seeds.max()))
        cols["mc_se_mae"].append(
            float(np.sqrt(np.mean(se**2))) if np.all(np.isfinite(se)) else np.nan
        )
    return _typed(cols, text=keys, ints=("n_seeds",))


def subjects_table(repetitions: Table) -> Table:
    """Subject × estimator × joint × component: the mean over repetitions of each metric.

    Parameters
    ----------
    repetitions : Table
        :func:`side_pooled` output.

    Returns
    -------
    Table
        ``subject, estimator, family, params, joint, component``, every metric of
        :data:`~.agreement.CURVE_METRICS` (degrees; r and CMC unitless), ``n_repetitions``,
        ``n_seeds`` and ``mc_se_mae`` (Monte Carlo SE of the subject's mean MAE from the
        spread across seeds; NaN for a deterministic estimator or one seed).
    """
    keys = ["subject", "estimator", "family", "params", "joint", "component"]
    cols: dict[str, list] = {k: [] for k in (*keys, *CURVE_METRICS)}
    cols.update({"n_repetitions": [], "n_seeds": [], "mc_se_mae": []})
    if len(repetitions) == 0:
        return _typed(cols, text=keys, ints=("n_repetitions", "n_seeds"))
    for key, idx in sorted(repetitions.groups(keys), key=lambda g: g[1][0]):
        for k, v in zip(keys, key, strict=True):
            cols[k].append(v)
        for k in CURVE_METRICS:
            cols[k].append(_nanmean(repetitions[k][idx].astype(float)))
        se = repetitions["mc_se_mae"][idx].astype(float)
        cols["n_repetitions"].append(len(idx))
        cols["n_seeds"].append(int(repetitions["n_seeds"][idx].max()))
        cols["mc_se_mae"].append(
            float(np.sqrt(np.sum(se**2)) / len(se)) if np.all(np.isfinite(se)) else np.nan
        )
    return _typed(cols, text=keys, ints=("n_repetitions", "n_seeds"))


def pooled_table(subjects: Table) -> Table:
    """Estimator × joint × component: mean and SD over subjects of each subject metric.

    Returns
    -------
    Table
        ``estimator, family, params, joint, component``, ``<metric>`` (mean over
        subjects) and ``<metric>_sd`` (SD over subjects, ddof 1; NaN for one subject) for
        every metric, ``n_subjects``, ``n_repetitions``.
    """
    keys = ["estimator", "family", "params", "joint", "component"]
    names = [n for m in CURVE_METRICS for n in (m, f"{m}_sd")]
    cols: dict[str, list] = {k: [] for k in (*keys, *names, "n_subjects", "n_repetitions")}
    for key, idx in sorted(subjects.groups(keys), key=lambda g: g[1][0]) if len(subjects) else []:
        for k, v in zip(keys, key, strict=True):
            cols[k].append(v)
        for m in CURVE_METRICS:
            v = subjects[m][idx].astype(float)
            v = v[np.isfinite(v)]
            cols[m].append(float(v.mean()) if len(v) else np.nan)
            cols[f"{m}_sd"].append(float(v.std(ddof=1)) if len(v) > 1 else np.nan)
        cols["n_subjects"].append(len(idx))
        cols["n_repetitions"].append(int(subjects["n_repetitions"][idx].sum()))
    return _typed(cols, text=keys, ints=("n_subjects", "n_repetitions"))


# --- tests on one comparison -------------------------------------------------------------


@dataclass(frozen=True)
class Result:
    """One test of one comparison (degrees; p NaN when not computed)."""

    method: str
    unit: str
    mean_delta: float
    ci_low: float
    ci_high: float
    statistic: float
    p: float
    n_subjects: int
    n_repetitions: int


def subject_bootstrap(
    subject_means: np.ndarray, rng: np.random.Generator, n_boot: int = N_BOOTSTRAP
) -> tuple[float, float]:
    """95% percentile CI of the mean of per-subject values, resampling subjects.

    Parameters
    ----------
    subject_means : array, shape (k,)
        One value per subject (its repetitions already averaged: resampling a subject
        takes all of its repetitions along).
    rng : numpy.random.Generator
    n_boot : int
    """
    x = np.asarray(subject_means, float)
    if len(x) < 2:
        return float("nan"), float("nan")
    draws = x[rng.integers(0, len(x), size=(n_boot, len(x)))].mean(axis=1)
    low, high = np.percentile(draws, [2.5, 97.5])
    return float(low), float(high)


def rank_biserial(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation ``(R+ - R-) / (R+ + R-)`` (zeros dropped)."""
    d = np.asarray(d, float)
    d = d[np.isfinite(d) & (d != 0)]
    if len(d) == 0:
        return float("nan")
    r = scipy.stats.rankdata(np.abs(d))
    plus, minus = r[d > 0].sum(), r[d < 0].sum()
    return float((plus - minus) / (plus + minus))


def cohen_dz(d: np.ndarray) -> float:
    """Cohen's dz: mean of the paired differences over their SD (ddof 1)."""
    d = np.asarray(d, float)
    d = d[np.isfinite(d)]
    if len(d) < 2 or np.std(d, ddof=1) == 0:
        return float("nan")
    return float(d.mean() / np.std(d, ddof=1))


def paired_t(d: np.ndarray) -> tuple[float, float, float, float]:
    """One-sample t of paired differences: (t, two-sided p, 95% CI low, high)."""
    d = np.asarray(d, float)
    d = d[np.isfinite(d)]
    nan = float("nan")
    if len(d) < 2 or np.std(d) == 0:
        return nan, nan, nan, nan
    res = scipy.stats.ttest_1samp(d, 0.0)
    ci = res.confidence_interval(0.95)
    return float(res.statistic), float(res.pvalue), float(ci.low), float(ci.high)


def signed_rank(d: np.ndarray) -> tuple[float, float]:
    """Wilcoxon signed-rank test of paired differences: (W = smaller rank sum, p)."""
    d = np.asarray(d, float)
    d = d[np.isfinite(d)]
    if np.count_nonzero(d) < 2:
        return float("nan"), float("nan")
    res = scipy.stats.wilcoxon(d)
    return float(res.statistic), float(res.pvalue)


@dataclass(frozen=True)
class MixedFit:
    """The intercept of a random-intercept model with its variance components.

    ``estimate`` and ``se`` in the unit of the response; ``t``, two-sided ``p`` and
    ``df`` of the t reference; ``var_group`` and ``var_residual`` the REML variance
    components (NaN when the model fell back to the mean of group means); ``fallback``
    whether it did.
    """

    estimate: float
    se: float
    t: float
    p: float
    df: float
    var_group: float = float("nan")
    var_residual: float = float("nan")
    fallback: bool = False


def mixed_model(d: np.ndarray, groups: Sequence, within: Sequence | None = None) -> MixedFit:
    """Random-intercept model of differences, ``statsmodels`` MixedLM (REML).

    ``d ~ 1 + (1 | group) [+ (1 | group:within)]``; t and p use a t distribution with
    (groups - 1) df. With every group a single observation, or when the fit fails, the
    model is the mean of group means with its standard error (the random intercept is
    not identifiable), flagged ``fallback``.

    Parameters
    ----------
    d : array, shape (n,)
        The response (per-repetition differences, degrees); NaN entries are left out.
    groups : sequence, length n
        Cluster of each value (subject).
    within : sequence, length n, optional
        A nested grouping (exercise within subject), as a variance component.
    """
    from statsmodels.regression.mixed_linear_model import MixedLM

    d = np.asarray(d, float)
    g = np.asarray([str(x) for x in groups], dtype=object)
    w = None if within is None else np.asarray([str(x) for x in within], dtype=object)
    ok = np.isfinite(d)
    d, g = d[ok], g[ok]
    w = None if w is None else w[ok]
    nan = float("nan")
    k = len(set(g.tolist()))
    if len(d) < 3 or k < 2 or np.std(d) == 0:
        return MixedFit(nan, nan, nan, nan, nan)
    df = k - 1
    estimate = se = var_g = var_r = nan
    if len(d) > k:
        # What smf.mixedlm("d ~ 1", groups=g, re_formula="1", vc_formula={"w": "0 +
        # C(w)"}) builds, built directly: the formula machinery cost more than the fit.
        # The same matrices, in the same order and memory layout, give the same fit.
        exog_vc = _nested_design(g, w) if w is not None else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # convergence chatter; checked below
            try:
                ones = np.ones((len(d), 1), order="F")  # the formula's layout (see above)
                fit = MixedLM(d, ones, g, exog_re=ones.copy(order="F"), exog_vc=exog_vc).fit(
                    reml=True
                )
                estimate, se = float(fit.fe_params[0]), float(fit.bse_fe[0])
                var_g, var_r = float(np.asarray(fit.cov_re)[0, 0]), float(fit.scale)
            except (ValueError, np.linalg.LinAlgError):
                pass
    fallback = not (np.isfinite(estimate) and np.isfinite(se) and se > 0)
    if fallback:
        # Per-group means, then the mean of those: the cluster-level analysis.
        means = np.array([d[g == x].mean() for x in dict.fromkeys(g.tolist())])
        estimate, se = float(means.mean()), float(means.std(ddof=1) / np.sqrt(k))
        var_g = var_r = nan
    if not se > 0:
        return MixedFit(estimate, se, nan, nan, float(df), fallback=fallback)
    t = estimate / se
    p = float(2 * scipy.stats.t.sf(abs(t), df))
    return MixedFit(estimate, se, t, p, float(df), var_g, var_r, fallback)


def _nested_design(g: np.ndarray, w: np.ndarray):
    """The variance component of ``w`` within each group ``g``, as ``vc_formula={"w": "0 +
    C(w)"}`` builds it: per group (sorted), one indicator column per level of ``w`` in
    that group (sorted), rows in their order. None when no group holds two levels (the
    component is then not identifiable and is left out, as before).

    Returns
    -------
    statsmodels VCSpec or None
    """
    from statsmodels.regression.mixed_linear_model import VCSpec

    k = len(set(g.tolist()))
    if len(set(zip(g.tolist(), w.tolist(), strict=True))) <= k:
        return None
    colnames, mats = [], []
    for group in sorted(set(g.tolist())):
        levels = sorted(set(w[g == group].tolist()))
        rows = w[g == group]
        # Column-major, as the formula's matrices are: BLAS sums in layout order, and the
        # fit is then the same to the last bit.
        mats.append(np.asfortranarray([[float(r == level) for level in levels] for r in rows]))
        colnames.append([f"C(w)[{level}]" for level in levels])
    return VCSpec(["w"], [colnames], [mats])


def mixed_model_inputs(
    d: np.ndarray, subjects: Sequence, exercises: Sequence
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
    """The arguments of each :func:`mixed_model` fit :func:`compare` makes, in its order.

    Subject level (exercise nested within subject) and, with fewer than
    :data:`MIN_SUBJECTS` subjects, repetition level (subject × exercise clusters). The
    fits depend on nothing else (no random draw), so a caller may run them anywhere,
    at once, and hand them to :func:`compare` as ``fits``.

    Returns
    -------
    list of (d, groups, within)
        ``d`` shape (n,) finite only; ``groups``, ``within`` shape (n,) text (``within``
        None for the repetition-level fit).
    """
    d, s, x = _finite(d, subjects, exercises)
    inputs: list[tuple[np.ndarray, np.ndarray, np.ndarray | None]] = [(d, s, x)]
    if len(dict.fromkeys(s.tolist())) < MIN_SUBJECTS:
        clusters = np.array([f"{a}|{b}" for a, b in zip(s, x, strict=True)], dtype=object)
        inputs.append((d, clusters, None))
    return inputs


def _finite(
    d: np.ndarray, subjects: Sequence, exercises: Sequence
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The finite differences with their subjects and exercises (as text)."""
    d = np.asarray(d, float)
    s = np.asarray([str(x) for x in subjects], dtype=object)
    x = np.asarray([str(v) for v in exercises], dtype=object)
    ok = np.isfinite(d)
    return d[ok], s[ok], x[ok]


def compare(
    d: np.ndarray,
    subjects: Sequence,
    exercises: Sequence,
    rng: np.random.Generator,
    n_boot: int = N_BOOTSTRAP,
    fits: Sequence[MixedFit] | None = None,
) -> list[Result]:
    """Every test of one comparison from its per-repetition differences.

    Parameters
    ----------
    d : array, shape (n,)
        ``MAE_baseline - MAE_estimator`` per repetition (degrees).
    subjects, exercises : sequence, length n
        Each repetition's subject and exercise.
    rng : numpy.random.Generator
        For the subject bootstrap.
    n_boot : int
        Bootstrap resamples.
    fits : sequence of MixedFit, optional
        The mixed models of :func:`mixed_model_inputs` (same ``d``, ``subjects``,
        ``exercises``), fitted already; else they are fitted here.
    """
    if fits is None:
        fits = [mixed_model(*args) for args in mixed_model_inputs(d, subjects, exercises)]
    d, s, x = _finite(d, subjects, exercises)
    n = len(d)
    order = list(dict.fromkeys(s.tolist()))
    k = len(order)
    per_subject = np.array([d[s == subj].mean() for subj in order])
    mean = float(per_subject.mean()) if k else float("nan")
    enough = k >= MIN_SUBJECTS
    nan = float("nan")
    note = "" if enough else f" (fewer than {MIN_SUBJECTS} subjects: no p)"
    low, high = subject_bootstrap(per_subject, rng, n_boot)
    t, p_t, t_low, t_high = paired_t(per_subject)
    w, p_w = signed_rank(per_subject)
    mm = fits[0]
    crit = scipy.stats.t.ppf(0.975, mm.df) if np.isfinite(mm.df) else nan
    out = [
        Result(
            "subject bootstrap"
            + ("" if enough else f" (fewer than {MIN_SUBJECTS} subjects: CI unreliable)"),
            "subject",
            mean,
            low,
            high,
            nan,
            nan,
            k,
            n,
        ),
        Result("paired t" + note, "subject", mean, t_low, t_high, t, p_t if enough else nan, k, n),
        Result("wilcoxon" + note, "subject", mean, nan, nan, w, p_w if enough else nan, k, n),
        Result(
            "mixedlm" + note,
            "subject",
            mm.estimate,
            mm.estimate - crit * mm.se,
            mm.estimate + crit * mm.se,
            mm.t,
            mm.p if enough else nan,
            k,
            n,
        ),
    ]
    if not enough:
        mm = fits[1]
        crit = scipy.stats.t.ppf(0.975, mm.df) if np.isfinite(mm.df) else nan
        n_clusters = len({f"{a}|{b}" for a, b in zip(s, x, strict=True)})
        t, p_t, t_low, t_high = paired_t(d)
        w, p_w = signed_rank(d)
        out += [
            Result(
                f"mixedlm, repetition level ({n_clusters} subject × exercise clusters)",
                "repetition",
                mm.estimate,
                mm.estimate - crit * mm.se,
                mm.estimate + crit * mm.se,
                mm.t,
                mm.p,
                k,
                n,
            ),
            Result(
                "paired t, repetition level",
                "repetition",
                float(d.mean()) if n else nan,
                t_low,
                t_high,
                t,
                p_t,
                k,
                n,
            ),
            Result(
                "wilcoxon, repetition level",
                "repetition",
                float(d.mean()) if n else nan,
                nan,
                nan,
                w,
                p_w,
                k,
                n,
            ),
        ]
    return out


def headline(results: Sequence[Result]) -> Result:
    """The result the verdict leads with: the mixed model at the level the data allow."""
    for r in results:
        if r.method.startswith("mixedlm, repetition level"):
            return r
    return next(r for r in results if r.method.startswith("mixedlm"))


# --- over a study --------------------------------------------------------------------------


def one_direction(pairs: Sequence[tuple[str, str]]) -> list[tuple[str, str]]:
    """Each unordered pair once, in the direction it first appears."""
    seen: set[frozenset] = set()
    out = []
    for b, e in pairs:
        key = frozenset((b, e))
        if b != e and key not in seen:
            seen.add(key)
            out.append((b, e))
    return out


def _method_family(method: str) -> str:
    """The method without its note: the family Holm or BH corrects within."""
    return method.split(" (")[0]


def adjust(p: np.ndarray, families: Sequence[str], correction: str) -> np.ndarray:
    """Multiplicity-adjusted p within each family of tests (NaN p stay NaN)."""
    from statsmodels.stats.multitest import multipletests

    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {', '.join(CORRECTIONS)}, got {correction!r}")
    p = np.asarray(p, float)
    out = np.full(len(p), np.nan)
    fam = np.asarray(list(families), dtype=object)
    for f in dict.fromkeys(fam.tolist()):
        sel = np.flatnonzero((fam == f) & np.isfinite(p))
        if len(sel):
            out[sel] = multipletests(p[sel], alpha=ALPHA, method=correction)[1]
    return out


def comparison_differences(
    repetitions: Table, baseline: str, estimator: str, joint: str, component: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-repetition ``MAE_baseline - MAE_estimator`` on the repetitions both have.

    Returns
    -------
    d, subjects, exercises : array, shape (n,)
    """
    sel = (repetitions["joint"] == joint) & (repetitions["component"] == component)
    rows = repetitions.take(sel)
    b = {r: i for i, r in enumerate(rows["trial"].tolist()) if rows["estimator"][i] == baseline}
    e = {r: i for i, r in enumerate(rows["trial"].tolist()) if rows["estimator"][i] == estimator}
    common = [t for t in b if t in e]
    mae = rows["mae"].astype(float)
    d = np.array([mae[b[t]] - mae[e[t]] for t in common], float)
    subjects = np.array([rows["subject"][b[t]] for t in common], dtype=object)
    exercises = np.array([rows["exercise"][b[t]] for t in common], dtype=object)
    return d, subjects, exercises


def _run_serially(jobs: Sequence[Callable[[], T]]) -> list[T]:
    return [job() for job in jobs]


def verdict_tables(
    repetitions: Table,
    pairs: Sequence[tuple[str, str]],
    correction: str = "holm",
    seed: int = 0,
    run: Callable[[Sequence[Callable[[], MixedFit]]], list[MixedFit]] = _run_serially,
) -> tuple[Table, Table]:
    """``verdict.csv`` and the effect sizes of every comparison of a study.

    Parameters
    ----------
    repetitions : Table
        :func:`side_pooled` output (seed- and side-averaged per-repetition metrics).
    pairs : sequence of (baseline, estimator)
        The study's comparisons; reduced to one direction per pair.
    correction : {"holm", "fdr_bh"}
    seed : int
        Of the subject bootstrap's generator.
    run : callable, optional
        Runs the study's mixed-model fits (a list of argument-free jobs) and returns
        their results in order: most of this function's time. Default: one after
        another, here; a caller may spread them over processes
        (:func:`jointbench.evaluation.studies.forkjoin.run_jobs`). The fits draw nothing
        at random, so the tables are the same either way.

    Returns
    -------
    verdict : Table
        :data:`VERDICT_COLUMNS`, one row per pair × joint × component × method.
        Comparisons whose MAE is identically zero for both (a knee's abduction against
        a hinge gold standard) are left out.
    effects : Table
        ``baseline, estimator, joint, component, mean_delta, ci_low, ci_high`` (subject
        bootstrap), ``cohen_dz``, ``rank_biserial`` (on per-subject differences),
        ``cohen_dz_repetitions``, ``rank_biserial_repetitions``, ``n_subjects``,
        ``n_repetitions``.
    """
    rng = np.random.default_rng(np.random.SeedSequence([seed, 2007]))
    cols: dict[str, list] = {k: [] for k in VERDICT_COLUMNS}
    eff_names = ["baseline", "estimator", "joint", "component", "mean_delta", "ci_low"]
    eff_names += ["ci_high", "cohen_dz", "rank_biserial", "cohen_dz_repetitions"]
    eff_names += ["rank_biserial_repetitions", "n_subjects", "n_repetitions"]
    eff: dict[str, list] = {k: [] for k in eff_names}
    joints = repetitions.unique("joint") if len(repetitions) else []
    components = repetitions.unique("component") if len(repetitions) else []
    tested = []
    for baseline, estimator in one_direction(pairs):
        for joint in joints:
            for component in components:
                d, subjects, exercises = comparison_differences(
                    repetitions, baseline, estimator, joint, component
                )
                if (
                    len(d) == 0
                    or not np.any(np.isfinite(d))
                    or _both_zero(repetitions, baseline, estimator, joint, component)
                ):
                    continue
                tested.append((baseline, estimator, joint, component, d, subjects, exercises))
    # Every comparison's mixed models first, all at once (they are independent); then
    # the rest of each comparison in order, as the subject bootstrap draws in sequence.
    inputs = [mixed_model_inputs(*t[4:]) for t in tested]
    flat = run([partial(mixed_model, *args) for per in inputs for args in per])
    starts = np.cumsum([0] + [len(per) for per in inputs])
    for m, (baseline, estimator, joint, component, d, subjects, exercises) in enumerate(tested):
        results = compare(d, subjects, exercises, rng, fits=flat[starts[m] : starts[m + 1]])
        for r in results:
            row = {
                "baseline": baseline,
                "estimator": estimator,
                "joint": joint,
                "component": component,
                "mean_delta": r.mean_delta,
                "ci_low": r.ci_low,
                "ci_high": r.ci_high,
                "statistic": r.statistic,
                "p": r.p,
                "p_adjusted": np.nan,
                "unit": r.unit,
                "n_subjects": r.n_subjects,
                "n_repetitions": r.n_repetitions,
                "method": r.method,
            }
            for k, v in row.items():
                cols[k].append(v)
        order = list(dict.fromkeys(subjects.tolist()))
        per_subject = np.array([np.nanmean(d[subjects == s]) for s in order])
        boot = results[0]
        for k, v in {
            "baseline": baseline,
            "estimator": estimator,
            "joint": joint,
            "component": component,
            "mean_delta": boot.mean_delta,
            "ci_low": boot.ci_low,
            "ci_high": boot.ci_high,
            "cohen_dz": cohen_dz(per_subject),
            "rank_biserial": rank_biserial(per_subject),
            "cohen_dz_repetitions": cohen_dz(d),
            "rank_biserial_repetitions": rank_biserial(d),
            "n_subjects": boot.n_subjects,
            "n_repetitions": boot.n_repetitions,
        }.items():
            eff[k].append(v)
    text = ("baseline", "estimator", "joint", "component", "unit", "method")
    ints = ("n_subjects", "n_repetitions")
    verdict = _typed(cols, text=text, ints=ints)
    if len(verdict):
        families = [_method_family(m) for m in verdict["method"].tolist()]
        verdict = verdict.with_column("p_adjusted", adjust(verdict["p"], families, correction))
    return verdict, _typed(eff, text=text[:4], ints=ints)


def _both_zero(
    repetitions: Table, baseline: str, estimator: str, joint: str, component: str
) -> bool:
    sel = (
        np.isin(repetitions["estimator"], [baseline, estimator])
        & (repetitions["joint"] == joint)
        & (repetitions["component"] == component)
    )
    v = repetitions["mae"][sel].astype(float)
    v = v[np.isfinite(v)]
    return bool(len(v) == 0 or np.all(v == 0))
