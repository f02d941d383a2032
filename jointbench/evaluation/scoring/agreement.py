"""Agreement between an estimated joint-angle curve and the gold standard's, per repetition.

Pure functions on arrays in **degrees**. What a Kinect-validation paper reports per
repetition (see ``validation-statistics.md``):

* error summaries of the angle error ``e`` (shortest angular difference, wrapped to
  (-180, 180]): MAE, RMSE, signed bias ``mean(e)``, SD of the error (``ddof=1``) and the
  bias-removed RMSE ``sqrt(mean((e - mean e)^2))`` (precision: what is left once the
  offset is named as a bias);
* waveform similarity of the estimated and gold curves: Pearson r and the coefficient of
  multiple correlation (CMC, Ferrari et al. 2010, between protocols);
* discrete clinical parameters: range-of-motion error and peak-angle error (estimate −
  gold), with the gold standard's own ROM and peak (``rom_gold``, ``peak_gold``);
* Bland–Altman bias and 95% limits of agreement with repeated measures per subject
  (Bland & Altman 2007, the "true value varies" case; Parker et al. 2020), and the ICC(A,1)
  (McGraw & Wong 1996 two-way random, absolute agreement, single rater = Shrout–Fleiss
  ICC(2,1)) through ``pingouin.intraclass_corr``.

References
----------
Ferrari A, Cutti AG, Cappello A (2010). A new formulation of the coefficient of multiple
correlation to assess the similarity of waveforms measured synchronously by different
motion analysis protocols. Gait Posture 31:540-542.
Bland JM, Altman DG (2007). Agreement between methods of measurement with multiple
observations per individual. J Biopharm Stat 17:571-582.
Parker RA et al. (2020). Application of mixed effects limits of agreement in the presence
of multiple sources of variability. BMC Med Res Methodol 20:154.
Koo TK, Li MY (2016). A guideline of selecting and reporting intraclass correlation
coefficients for reliability research. J Chiropr Med 15:155-163.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: Per-repetition error and agreement metrics, in this column order.
CURVE_METRICS = (
    "mae",
    "rmse",
    "bias",
    "sd",
    "precision",
    "pearson_r",
    "cmc",
    "rom_error",
    "peak_error",
    "rom_gold",
    "peak_gold",
)
#: 95% two-sided normal quantile of the limits of agreement.
Z95 = 1.959963984540054


def wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Angles in degrees wrapped to (-180, 180]: the shortest angular difference.

    Parameters
    ----------
    angle : array, any shape
        Degrees; NaN stays NaN.
    """
    a = np.asarray(angle, float)
    wrapped = -((-a + 180.0) % 360.0 - 180.0)  # (-180, 180]: +180 stays +180
    return wrapped


def cmc(curves: np.ndarray) -> float:
    """Coefficient of multiple correlation of G synchronous curves (Ferrari et al. 2010).

    ``CMC = sqrt(1 - [sum_g sum_t (y_gt - ybar_t)^2 / (T (G - 1))] /
    [sum_g sum_t (y_gt - ybar)^2 / (G T - 1)])``, with ``ybar_t`` the mean over curves at
    frame t and ``ybar`` the grand mean: the between-protocol CMC of one subject and one
    cycle. NaN when the ratio exceeds 1 (the root would be imaginary: the curves differ
    more than they vary), when fewer than 2 curves or 2 frames are finite, or when every
    value is equal.

    Parameters
    ----------
    curves : array, shape (G, T)
        Degrees; frames with a NaN in any curve are left out.
    """
    y = np.asarray(curves, float)
    if y.ndim != 2:
        raise ValueError(f"curves must have shape (G, T), got {y.shape}")
    y = y[:, np.all(np.isfinite(y), axis=0)]
    g, t = y.shape
    if g < 2 or t < 2:
        return float("nan")
    within = np.sum((y - y.mean(axis=0)) ** 2) / (t * (g - 1))
    total = np.sum((y - y.mean()) ** 2) / (g * t - 1)
    if total <= 0:
        return float("nan")
    ratio = within / total
    return float(np.sqrt(1.0 - ratio)) if ratio <= 1.0 else float("nan")


def curve_metrics(error: np.ndarray, estimate: np.ndarray, gold: np.ndarray) -> dict[str, float]:
    """The per-repetition metrics of :data:`CURVE_METRICS` for one angle.

    Parameters
    ----------
    error : array, shape (T,)
        The angle error per frame, degrees (wrapped here again, which is idempotent).
    estimate, gold : array, shape (T,)
        The estimated and gold angle curves, degrees (all NaN for the ``module``
        component, which has no curve: its waveform and clinical metrics are NaN).

    Returns
    -------
    dict
        Metric name -> value (NaN when not computable); the error summaries use the
        finite errors, the curve metrics the frames where both curves are finite.
    """
    e = wrap_deg(error)
    e = e[np.isfinite(e)]
    out = dict.fromkeys(CURVE_METRICS, float("nan"))
    if len(e):
        out["mae"] = float(np.mean(np.abs(e)))
        out["rmse"] = float(np.sqrt(np.mean(e**2)))
        out["bias"] = float(np.mean(e))
        out["precision"] = float(np.sqrt(np.mean((e - e.mean()) ** 2)))
        out["sd"] = float(np.std(e, ddof=1)) if len(e) > 1 else float("nan")
    est, gld = np.asarray(estimate, float), np.asarray(gold, float)
    both = np.isfinite(est) & np.isfinite(gld)
    if both.sum() >= 2:
        # No unwrapping: an estimate that flips axially (±180° jumps, the sensor's own
        # orientations) would be unwrapped into ranges of several turns; left wrapped,
        # a flip shows as what it is, a range of motion error of up to 360°.
        x, y = est[both], gld[both]
        if np.std(x) > 0 and np.std(y) > 0:
            out["pearson_r"] = float(np.corrcoef(x, y)[0, 1])
        out["cmc"] = cmc(np.vstack([x, y]))
        out["rom_error"] = float(np.ptp(x) - np.ptp(y))
        out["peak_error"] = float(x.max() - y.max())
        out["rom_gold"] = float(np.ptp(y))
        out["peak_gold"] = float(y.max())
    return out


# --- Bland–Altman with repeated measures -----------------------------------------------


@dataclass(frozen=True)
class BlandAltman:
    """Bias and 95% limits of agreement with repeated measures (degrees).

    ``var_between`` and ``var_within`` are the between-subject and within-subject
    variance components of the differences (deg²); ``sd_total`` the SD the limits use.
    """

    bias: float
    lower: float
    upper: float
    sd_total: float
    var_between: float
    var_within: float
    n_subjects: int
    n: int


def bland_altman_repeated(differences: np.ndarray, subjects: Sequence) -> BlandAltman:
    """Bland & Altman (2007) limits of agreement when the true value varies within subject.

    One-way analysis of variance of the differences by subject: with ``m_i`` pairs for
    subject i, ``n = sum m_i`` and k subjects, ``var_within = MSW`` and
    ``var_between = max(0, (MSB - MSW) / lambda)``, ``lambda = (n^2 - sum m_i^2) /
    ((k - 1) n)``. The bias is the mean of all differences and the limits are
    ``bias ± 1.96 sqrt(var_between + var_within)``. With one subject the between
    component is 0 (nothing to estimate it from).

    Parameters
    ----------
    differences : array, shape (n,)
        Method minus reference per repetition (degrees); NaN entries are left out.
    subjects : sequence, length n
        The subject of each difference.
    """
    d = np.asarray(differences, float)
    s = np.asarray(list(subjects), dtype=object)
    if len(d) != len(s):
        raise ValueError(f"{len(d)} differences but {len(s)} subject labels")
    ok = np.isfinite(d)
    d, s = d[ok], s[ok]
    n = len(d)
    nan = float("nan")
    if n < 2:
        return BlandAltman(nan, nan, nan, nan, nan, nan, len(set(s.tolist())), n)
    _, inverse = np.unique(s.astype(str), return_inverse=True)
    return _bland_altman_inverse(d, inverse)


def bland_altman_coded(differences: np.ndarray, codes: np.ndarray) -> BlandAltman:
    """:func:`bland_altman_repeated` with the subjects as integer codes, for a bootstrap.

    The same numbers, bit for bit, as :func:`bland_altman_repeated` given labels whose
    text sorts as the codes do (the group sums are taken in that order); without turning
    every label into text on every draw, which was most of a study's analysis time.

    Parameters
    ----------
    differences : array, shape (n,)
        Method minus reference per repetition (degrees); NaN entries are left out.
    codes : array of int, shape (n,)
        The subject of each difference.
    """
    d = np.asarray(differences, float)
    c = np.asarray(codes)
    if len(d) != len(c):
        raise ValueError(f"{len(d)} differences but {len(c)} subject codes")
    ok = np.isfinite(d)
    d, c = d[ok], c[ok]
    if len(d) < 2:
        nan = float("nan")
        return BlandAltman(nan, nan, nan, nan, nan, nan, len(np.unique(c)), len(d))
    _, inverse = np.unique(c, return_inverse=True)
    return _bland_altman_inverse(d, inverse)


def _bland_altman_inverse(d: np.ndarray, inverse: np.ndarray) -> BlandAltman:
    """The one-way ANOVA limits of finite differences ``d`` (n >= 2), subject ``inverse``
    (0..k-1, every code present)."""
    n = len(d)
    nan = float("nan")
    k = int(inverse.max()) + 1
    m = np.bincount(inverse).astype(float)
    means = np.bincount(inverse, weights=d) / m
    ssw = float(np.sum((d - means[inverse]) ** 2))
    msw = ssw / (n - k) if n > k else nan
    if k > 1:
        msb = float(np.sum(m * (means - d.mean()) ** 2) / (k - 1))
        lam = (n**2 - np.sum(m**2)) / ((k - 1) * n)
        var_b = max(0.0, (msb - (msw if np.isfinite(msw) else 0.0)) / lam)
    else:
        var_b = 0.0
    var_w = msw if np.isfinite(msw) else 0.0
    sd = float(np.sqrt(var_b + var_w))
    bias = float(d.mean())
    return BlandAltman(bias, bias - Z95 * sd, bias + Z95 * sd, sd, var_b, var_w, k, n)


def bland_altman_resampled(
    differences: np.ndarray, members: Sequence[np.ndarray], draws: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bias and limits of :func:`bland_altman_repeated` for many subject resamples at once.

    Each resample is a row of ``draws``: the subjects drawn (with replacement), a subject
    drawn twice counting as two subjects. A drawn subject's mean and within-subject sum of
    squares are its own whatever the draw, so each is computed once and every resample's
    one-way ANOVA is a sum of per-subject terms (instead of re-scanning the repetitions of
    every draw). The same numbers as calling :func:`bland_altman_coded` on each resample,
    up to the order of floating-point summation (relative changes of about 1e-15).

    Parameters
    ----------
    differences : array, shape (n,)
        Method minus reference per repetition (degrees), all finite.
    members : sequence of int arrays, length k
        The indices into ``differences`` of each subject's repetitions (each non-empty).
    draws : int array, shape (B, k2)
        B resamples of k2 >= 2 subject indices (0..k-1) each.

    Returns
    -------
    bias, lower, upper : array, shape (B,)
        Per resample (degrees).
    """
    d = np.asarray(differences, float)
    draws = np.asarray(draws)
    if not np.all(np.isfinite(d)):
        raise ValueError("bland_altman_resampled needs finite differences")
    if draws.ndim != 2 or draws.shape[1] < 2:
        raise ValueError(f"draws must have shape (B, k >= 2), got {draws.shape}")
    sizes = np.array([len(m) for m in members], float)
    sums = np.array([d[m].sum() for m in members])
    own_means = sums / sizes
    ss = np.array([np.sum((d[m] - mu) ** 2) for m, mu in zip(members, own_means, strict=True)])
    m = sizes[draws]  # (B, k2): each drawn subject's repetitions
    k = draws.shape[1]
    n = m.sum(axis=1)
    bias = sums[draws].sum(axis=1) / n
    with np.errstate(invalid="ignore", divide="ignore"):
        msw = np.where(n > k, ss[draws].sum(axis=1) / (n - k), np.nan)
        msb = np.sum(m * (own_means[draws] - bias[:, None]) ** 2, axis=1) / (k - 1)
        lam = (n**2 - np.sum(m**2, axis=1)) / ((k - 1) * n)
        var_w = np.where(np.isfinite(msw), msw, 0.0)
        var_b = np.maximum(0.0, (msb - var_w) / lam)
    sd = np.sqrt(var_b + var_w)
    return bias, bias - Z95 * sd, bias + Z95 * sd


# --- ICC(A,1) ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ICC:
    """An intraclass correlation with its 95% CI and the form it is (Koo & Li 2016)."""

    value: float
    ci_low: float
    ci_high: float
    n_targets: int
    form: str = "ICC(A,1): two-way random effects, absolute agreement, single rater"


def icc_a1(gold: np.ndarray, estimate: np.ndarray) -> ICC:
    """ICC(A,1) of a parameter measured by the gold standard and an estimator.

    ``pingouin.intraclass_corr`` on the targets (repetitions) × 2 raters, its ICC(A,1)
    row (McGraw–Wong ICC(A,1) = Shrout–Fleiss ICC(2,1), named ``ICC2`` before pingouin
    0.7) with its F-based 95% CI.

    Parameters
    ----------
    gold, estimate : array, shape (n,)
        The parameter per repetition (degrees); pairs with a NaN are left out.
    """
    import pandas as pd
    import pingouin

    g, e = np.asarray(gold, float), np.asarray(estimate, float)
    ok = np.isfinite(g) & np.isfinite(e)
    g, e = g[ok], e[ok]
    n = len(g)
    nan = float("nan")
    if n < 3 or np.ptp(np.concatenate([g, e])) == 0:
        return ICC(nan, nan, nan, n)
    data = pd.DataFrame(
        {
            "target": np.tile(np.arange(n), 2),
            "rater": np.repeat(["gold", "estimate"], n),
            "rating": np.concatenate([g, e]),
        }
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # pingouin's pandas deprecations
        warnings.simplefilter("ignore", DeprecationWarning)
        table = pingouin.intraclass_corr(data, targets="target", raters="rater", ratings="rating")
    row = _icc_a1_row(table)
    low, high = (float(v) for v in row["CI95" if "CI95" in row.index else "CI95%"])
    return ICC(float(row["ICC"]), low, high, n)


def _icc_a1_row(table):
    """The ICC(A,1) row of ``pingouin.intraclass_corr``: named ``ICC(A,1)`` from
    pingouin 0.7, ``ICC2`` (Shrout–Fleiss) before."""
    by_type = table.set_index("Type")
    for name in ("ICC(A,1)", "ICC2"):
        if name in by_type.index:
            return by_type.loc[name]
    raise ValueError(f"pingouin.intraclass_corr gave no ICC(A,1) row: {list(by_type.index)}")


def icc_a1_point(ratings: np.ndarray) -> float:
    """ICC(A,1) point estimate from the two-way ANOVA mean squares (McGraw & Wong 1996).

    ``(MSR - MSE) / (MSR + (k - 1) MSE + k (MSC - MSE) / n)`` for an ``(n, k)`` array of
    n targets rated by k raters; the closed form :func:`icc_a1`'s pingouin call is checked
    against.
    """
    y = np.asarray(ratings, float)
    n, k = y.shape
    grand = y.mean()
    msr = k * np.sum((y.mean(axis=1) - grand) ** 2) / (n - 1)
    msc = n * np.sum((y.mean(axis=0) - grand) ** 2) / (k - 1)
    resid = y - y.mean(axis=1, keepdims=True) - y.mean(axis=0, keepdims=True) + grand
    mse = np.sum(resid**2) / ((n - 1) * (k - 1))
    return float((msr - mse) / (msr + (k - 1) * mse + k * (msc - mse) / n))
