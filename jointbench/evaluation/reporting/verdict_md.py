"""The verdict sections of ``report.md``, written from ``verdict.csv``, ``effects.csv``,
``agreement.csv`` and ``design.csv`` (nothing is computed here but formatting).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from jointbench.evaluation.tables import Table

CORRECTION_NAMES = {"holm": "Holm", "fdr_bh": "Benjamini–Hochberg"}
COMPONENT_WORDS = {
    "module": "|ε|",
    "flexion": "flexion",
    "abduction": "abduction",
    "rotation": "rotation",
}


def num(value: Any, digits: int = 1) -> str:
    """A number with ``digits`` decimals, or an em dash when missing."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    return "—" if not math.isfinite(v) else f"{v:.{digits}f}"


def pval(value: Any) -> str:
    """A p-value: three decimals, scientific below 0.001, an em dash when missing."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "—"
    if not math.isfinite(v):
        return "—"
    return "<1e-300" if v == 0 else (f"{v:.3f}" if v >= 0.001 else f"{v:.1e}")


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]


def is_headline(method: str) -> bool:
    """Whether a verdict row is the one the report leads with for its comparison."""
    return method.startswith("mixedlm, repetition level") or method == "mixedlm"


def headline_rows(verdict: Table) -> list[dict]:
    """The headline row of each pair × joint × component, in table order."""
    return [r for r in verdict.rows() if is_headline(str(r["method"]))]


def design_sentence(design: Table | None) -> str:
    if design is None or len(design) == 0:
        return ""
    d = next(design.rows())
    text = (
        f"Scored: {plural(d['n_subjects'], 'subject')}, {plural(d['n_exercises'], 'exercise')}, "
        f"{plural(d['n_repetitions'], 'repetition')} (trials), {plural(d['n_frames'], 'frame')}, "
        f"{plural(d['n_estimators'], 'estimator')}, {plural(d['n_seeds'], 'seed')}."
    )
    if d["n_repetitions"] == d["n_subjects"] * d["n_exercises"]:
        text += (
            " **Each repetition is a different exercise** (one trial per subject × "
            "exercise): a repetition-level test here compares exercises, not repeated "
            "measurements of one movement."
        )
    return text


def plural(n: Any, word: str) -> str:
    """``1 subject``, ``2 subjects``."""
    return f"{n} {word}" + ("" if int(n) == 1 else "s")


def verdict_md(derived: dict[str, Table], correction: str) -> list[str]:
    """The report's opening section: the verdict table and its reading in words."""
    verdict = derived.get("verdict")
    lines = ["## Verdict", ""]
    sentence = design_sentence(derived.get("design"))
    if verdict is None:
        return [*lines, sentence, "", "No frames.csv: no verdict.", ""]
    if len(verdict) == 0:
        return [*lines, sentence, "", "No comparison in this study: no verdict.", ""]
    heads = headline_rows(verdict)
    few = any(str(r["unit"]) == "repetition" for r in heads)
    corr = CORRECTION_NAMES.get(correction, correction)
    lines += [
        sentence,
        "",
        "Δ = MAE of the baseline − MAE of the estimator, per repetition (positive: the "
        "estimator is better), degrees; each repetition's MAE is averaged over seeds (a "
        "deterministic estimator counted once) and over the sides scored. The test is a "
        "linear mixed model of the per-repetition Δ (statsmodels MixedLM, REML) with a "
        "random intercept per subject and per exercise within subject; its CI and p use "
        "a t distribution with (clusters − 1) df. "
        + (
            "**Fewer than 5 subjects: a subject-level p-value cannot be meaningful, so "
            "the model is fitted at the repetition level** (repetitions clustered by "
            "subject × exercise), and its p treats those clusters as independent. "
            if few
            else ""
        )
        + f"p adjusted: {corr} across the study's comparisons (one direction per pair). "
        "Every method (subject bootstrap, paired t, Wilcoxon): verdict.csv and below.",
        "",
    ]
    rows = [
        [
            f"{r['estimator']} vs {r['baseline']}",
            r["joint"],
            r["component"],
            f"{num(r['mean_delta'])} [{num(r['ci_low'])}, {num(r['ci_high'])}]",
            num(r["statistic"], 2),
            pval(r["p"]),
            pval(r["p_adjusted"]),
            r["unit"],
            str(r["n_subjects"]),
            str(r["n_repetitions"]),
        ]
        for r in heads
    ]
    header = ["comparison", "joint", "component", "Δ [95% CI]", "t", "p"]
    header += [f"p ({corr})", "unit", "subjects", "repetitions"]
    lines += md_table(header, rows)
    lines += ["", "In words:", ""]
    lines += [f"- {s}" for s in verdict_words(heads, corr)]
    return [*lines, ""]


def verdict_words(heads: Sequence[dict], correction: str) -> list[str]:
    """Per pair and joint, which estimator is better and by how much, with the CI.

    Uses the ``module`` component (|ε|) where the gold standard gives it, else flexion.
    """
    out = []
    by_key: dict[tuple, dict[str, dict]] = {}
    for r in heads:
        by_key.setdefault((r["baseline"], r["estimator"], r["joint"]), {})[r["component"]] = r
    for (baseline, estimator, joint), comps in by_key.items():
        comp = "module" if "module" in comps else ("flexion" if "flexion" in comps else None)
        if comp is None:
            continue
        r = comps[comp]
        delta, low, high = float(r["mean_delta"]), float(r["ci_low"]), float(r["ci_high"])
        angle = f"{joint} {COMPONENT_WORDS.get(comp, comp)}, {estimator} vs {baseline}"
        ci = f"95% CI of Δ {num(low)} to {num(high)}°"
        unit = (
            f"unit: {r['unit']}, {plural(r['n_subjects'], 'subject')}, "
            f"{plural(r['n_repetitions'], 'repetition')}"
        )
        p = f"p = {pval(r['p'])}, {correction}-adjusted {pval(r['p_adjusted'])}"
        if not math.isfinite(delta):
            continue
        better, worse = (estimator, baseline) if delta > 0 else (baseline, estimator)
        if math.isfinite(low) and math.isfinite(high) and (low > 0 or high < 0):
            claim = f"{better} is better than {worse} by {num(abs(delta))}°"
            # The CI of the better one's advantage: Δ's CI, negated when the baseline wins.
            lo, hi = (low, high) if delta > 0 else (-high, -low)
            ci = f"95% CI of the advantage {num(lo)} to {num(hi)}°"
        else:
            claim = (
                f"no clear difference between {estimator} and {baseline}: the CI includes 0 "
                f"(Δ = {num(delta)}°, {better} lower on average)"
            )
        adj = float(r["p_adjusted"]) if r["p_adjusted"] == r["p_adjusted"] else math.nan
        significant = math.isfinite(adj) and adj < 0.05
        tail = "" if significant else "; not significant after correction"
        out.append(f"**{angle}**: {claim} ({ci}; {p}; {unit}){tail}.")
    return out


def methods_md(derived: dict[str, Table]) -> list[str]:
    """Every method of every comparison (verdict.csv) and the effect sizes."""
    verdict = derived.get("verdict")
    if verdict is None or len(verdict) == 0:
        return []
    lines = [
        "## Verdict, every method",
        "",
        "Per comparison: the mean of the per-subject mean Δ with a 95% percentile CI from "
        "2,000 resamples of subjects (cluster bootstrap); the paired t on per-subject Δ "
        "(its CI); the Wilcoxon signed-rank test on per-subject Δ (W = smaller rank sum); "
        "the mixed model; below 5 subjects also the repetition-level tests. The unit "
        "column is the independent unit each test assumes.",
        "",
    ]
    rows = [
        [
            f"{r['estimator']} vs {r['baseline']}",
            f"{r['joint']} {r['component']}",
            r["method"],
            r["unit"],
            num(r["mean_delta"], 2),
            f"[{num(r['ci_low'], 2)}, {num(r['ci_high'], 2)}]",
            num(r["statistic"], 2),
            pval(r["p"]),
            pval(r["p_adjusted"]),
        ]
        for r in verdict.rows()
    ]
    lines += md_table(
        ["comparison", "angle", "method", "unit", "Δ", "95% CI", "statistic", "p", "p adj."],
        rows,
    )
    effects = derived.get("effects")
    if effects is not None and len(effects):
        lines += [
            "",
            "Effect sizes: Cohen's dz (mean Δ / SD of Δ) and the matched-pairs "
            "rank-biserial correlation, on per-subject Δ (unit: subject; undefined below 2 "
            "subjects) and on per-repetition Δ (repetitions are not independent).",
            "",
        ]
        erows = [
            [
                f"{r['estimator']} vs {r['baseline']}",
                f"{r['joint']} {r['component']}",
                f"{num(r['mean_delta'], 2)} [{num(r['ci_low'], 2)}, {num(r['ci_high'], 2)}]",
                num(r["cohen_dz"], 2),
                num(r["rank_biserial"], 2),
                num(r["cohen_dz_repetitions"], 2),
                num(r["rank_biserial_repetitions"], 2),
                str(r["n_subjects"]),
                str(r["n_repetitions"]),
            ]
            for r in effects.rows()
        ]
        header = ["comparison", "angle", "Δ [bootstrap CI]", "dz (subj.)", "r_rb (subj.)"]
        header += ["dz (rep.)", "r_rb (rep.)", "subjects", "repetitions"]
        lines += md_table(header, erows)
    return [*lines, ""]


AGREEMENT_COLUMNS = (
    ("mae", "MAE"),
    ("rmse", "RMSE"),
    ("bias", "bias"),
    ("sd", "SD"),
    ("precision", "precision"),
    ("pearson_r", "r"),
    ("cmc", "CMC"),
    ("rom_error", "ROM err."),
    ("peak_error", "peak err."),
)


def clinical_md(derived: dict[str, Table]) -> list[str]:
    """Bland–Altman and ICC(A,1) of range of motion and peak angle (clinical.csv)."""
    table = derived.get("clinical")
    if table is None or len(table) == 0:
        return []
    lines = [
        "## Clinical parameters: range of motion and peak angle",
        "",
        "Per repetition and side, estimate − gold. Bland–Altman bias and 95% limits of "
        "agreement with repeated measures per subject (Bland & Altman 2007: variance "
        "components between and within subjects), with 95% CIs from resampling subjects "
        "(none below 2 subjects); ICC(A,1): two-way random effects, absolute agreement, "
        "single rater (McGraw & Wong; Shrout–Fleiss ICC(2,1); pingouin), with its 95% CI. "
        "Degrees.",
        "",
    ]

    def ci(r: dict, name: str) -> str:
        return f"{num(r[name])} [{num(r[name + '_ci_low'])}, {num(r[name + '_ci_high'])}]"

    rows = [
        [
            r["estimator"],
            f"{r['joint']} {r['component']}",
            r["parameter"],
            ci(r, "bias"),
            ci(r, "loa_low"),
            ci(r, "loa_high"),
            f"{num(r['icc'], 2)} [{num(r['icc_ci_low'], 2)}, {num(r['icc_ci_high'], 2)}]",
            str(r["n_subjects"]),
            str(r["n"]),
        ]
        for r in table.rows()
    ]
    header = ["estimator", "angle", "parameter", "bias [CI]", "lower LoA [CI]"]
    header += ["upper LoA [CI]", "ICC(A,1) [CI]", "subjects", "n"]
    return [*lines, *md_table(header, rows), ""]


def agreement_md(derived: dict[str, Table]) -> list[str]:
    """Error and agreement metrics pooled over subjects (agreement.csv)."""
    agreement = derived.get("agreement")
    if agreement is None or len(agreement) == 0:
        return []
    lines = [
        "## Error and agreement per estimator",
        "",
        "Per repetition, then averaged per subject, then over subjects (subjects.csv has "
        "the per-subject values): MAE, RMSE, signed bias (mean error), SD of the error, "
        "precision (bias-removed RMSE), Pearson r and CMC (Ferrari et al. 2010) of the "
        "estimated against the gold curve, range-of-motion and peak-angle errors "
        "(estimate − gold). Degrees, except r and CMC. A large bias with a small "
        "precision is an offset, not noise.",
        "",
    ]
    rows = []
    for r in agreement.rows():
        if all(not math.isfinite(float(r[k])) or float(r[k]) == 0 for k in ("mae", "rmse")):
            continue  # nothing measured (a hinge knee's abduction)
        rows.append(
            [
                r["estimator"],
                f"{r['joint']} {r['component']}",
                *[num(r[k], 2 if k in ("pearson_r", "cmc") else 1) for k, _ in AGREEMENT_COLUMNS],
                str(r["n_subjects"]),
                str(r["n_repetitions"]),
            ]
        )
    header = ["estimator", "angle", *[t for _, t in AGREEMENT_COLUMNS], "subjects", "reps"]
    return [*lines, *md_table(header, rows), ""]


def spm_md(derived: dict[str, Table]) -> list[str]:
    """SPM1D paired tests on the normalised |error| curves (spm.csv)."""
    table = derived.get("spm")
    if table is None or len(table) == 0:
        return []
    repetition = any(str(u) == "repetition" for u in table["unit"].tolist())
    lines = [
        "## Where in the movement: SPM",
        "",
        "Statistical parametric mapping (Pataky 2010, spm1d): paired t test of the "
        "absolute-error curves (flexion, time-normalised to 101 points, sides averaged), "
        "two-tailed, random-field threshold t* at α = 0.05; clusters are the stretches of "
        "the movement where the two estimators' errors differ, with their p. Positive t: "
        "the estimator's error is smaller."
        + (
            " **With fewer than 5 subjects the curves are per repetition, and the test "
            "treats repetitions as independent: its p-values overstate the evidence.**"
            if repetition
            else " Curves are per-subject means (unit: subject)."
        ),
        "",
    ]
    rows = [
        [
            f"{r['estimator']} vs {r['baseline']}",
            f"{r['joint']} {r['component']}",
            r["unit"],
            str(r["n"]),
            num(r["zstar"], 2),
            "yes" if bool(r["reject"]) else "no",
            str(r["clusters"]) or "—",
        ]
        for r in table.rows()
    ]
    header = ["comparison", "angle", "unit", "n", "t*", "differs", "clusters"]
    return [*lines, *md_table(header, rows), ""]
