"""Issue 15, the offline smoothers: per subject, hip/knee flexion MAE, smoother minus its
filter (repetition level), and the 90% coverage per filter.

    python docs/issue-15/summarise_smoothers.py OUT_DIR FILTER:SMOOTHER [FILTER:SMOOTHER ...]
"""

import sys
import warnings

import pandas as pd
import statsmodels.formula.api as smf

warnings.filterwarnings("ignore")
out, pairs = sys.argv[1], [p.split(":") for p in sys.argv[2:]]
f = pd.read_csv(
    f"{out}/frames.csv",
    usecols=["trial", "subject", "exercise", "estimator", "side", "joint", "component", "error"],
)
tr = pd.read_csv(f"{out}/trials.csv", usecols=["trial", "role"]).drop_duplicates()
f = f.merge(tr, on="trial", how="left")
f = f[(f.role != "calibration") & f.joint.isin(["hip", "knee"]) & (f.component == "flexion")]
f = f.dropna(subset=["error"])
f["abs"] = f.error.abs()
mae = f.groupby(["subject", "joint", "estimator"])["abs"].mean().unstack("estimator")
print("Flexion MAE (deg), frames pooled over sides and exercises, calibration repetitions out")
print(mae.round(2).to_string())
rep = (
    f.groupby(["subject", "exercise", "trial", "joint", "estimator"])["abs"]
    .mean()
    .unstack("estimator")
    .reset_index()
)
rows = []
for (s, j), g in rep.groupby(["subject", "joint"]):
    for filt, smooth in pairs:
        d = (g[smooth] - g[filt]).dropna()
        gg = g.loc[d.index].assign(d=d)
        try:
            if gg["exercise"].nunique() > 1:
                m = smf.mixedlm("d ~ 1", gg, groups=gg["exercise"]).fit(reml=True)
            else:
                m = smf.ols("d ~ 1", gg).fit()
            lo, hi = m.conf_int().loc["Intercept"]
            mm = f"{m.params['Intercept']:+.2f} [{lo:+.2f}, {hi:+.2f}]"
        except Exception as e:  # noqa: BLE001
            mm = f"failed: {e}"
        rows.append((s, j, f"{smooth} - {filt}", len(d), mm, int((d < 0).sum())))
print("\nsmoother minus filter, per-repetition flexion MAE (deg); negative: the smoother is better")
print(
    pd.DataFrame(
        rows, columns=["subject", "joint", "pair", "n_rep", "MixedLM 95% CI", "n_rep better"]
    ).to_string(index=False)
)
cov = pd.read_csv(f"{out}/coverage.csv")
cov = cov[cov.joint.isin(["hip", "knee"]) & (cov.component == "flexion")]
cov = cov.assign(
    cell=[f"{c:.0%} ({w:.1f})" for c, w in zip(cov.coverage, cov.width_deg, strict=True)]
)
print("\n90% coverage of flexion (mean width, deg); subject 'all' = mean over subjects")
print(
    cov.pivot_table(
        index=["joint", "subject"], columns="estimator", values="cell", aggfunc="first"
    ).to_string()
)
