"""The report's coverage section: how often each filter's 90% interval holds the gold angle."""

from __future__ import annotations

import math

from jointbench.evaluation.tables import Table

#: Below this coverage at nominal 0.90 the section calls the filter overconfident. Coverage
#: over a subject's frames is not a binomial proportion (frames are autocorrelated), so the
#: flag is a plain threshold, not a test.
OVERCONFIDENT_BELOW = 0.80


def _pct(value: float) -> str:
    return "–" if not math.isfinite(value) else f"{100.0 * value:.0f}%"


def coverage_md(derived: dict[str, Table]) -> list[str]:
    """Markdown lines of the coverage section (none without ``coverage.csv`` rows).

    Parameters
    ----------
    derived : dict of Table
        The study's derived tables; reads ``coverage`` (:mod:`.analysis`).
    """
    table = derived.get("coverage")
    if table is None or len(table) == 0:
        return []
    pooled = table.where(subject="all")
    nominal = float(pooled["nominal"][0]) if len(pooled) else float("nan")
    lines = [
        "## Coverage of the filters' intervals",
        "",
        f"Each filter reports a central {_pct(nominal)} interval per anatomical angle (the "
        "particle filter from its weighted particles, the UKF from its covariance mapped to "
        "the angles). Coverage is the fraction of scored frames whose gold angle (after the "
        "offset policy) falls inside it: per subject, then the mean over subjects (each "
        "subject weighs the same). A filter that is 60% sure where it says 90% is a "
        "finding: its spread describes its particles or covariance, not its error. Width "
        "is the interval's mean width. Per subject: coverage.csv.",
        "",
        "| estimator | joint | component | coverage | frames | width (°) |",
        "|---|---|---|---|---|---|",
    ]
    flagged = []
    for i in range(len(pooled)):
        cov = float(pooled["coverage"][i])
        est, joint, comp = (str(pooled[k][i]) for k in ("estimator", "joint", "component"))
        lines.append(
            f"| {est} | {joint} | {comp} | {_pct(cov)} | {int(pooled['n_frames'][i])} "
            f"| {float(pooled['width_deg'][i]):.1f} |"
        )
        if math.isfinite(cov) and cov < OVERCONFIDENT_BELOW:
            flagged.append(f"{est} {joint} {comp} ({_pct(cov)})")
    lines.append("")
    if flagged:
        lines += [
            f"Overconfident (coverage below {_pct(OVERCONFIDENT_BELOW)}): "
            + "; ".join(flagged)
            + ".",
            "",
        ]
    return lines
