"""Issue 15: per held-out subject, MAE and repetition-level differences, pf-real vs others."""

import sys
import warnings

import pandas as pd
import statsmodels.formula.api as smf
from scipy import stats

warnings.filterwarnings("ignore")
out = sys.argv[1]
f = pd.read_csv(
    f"{out}/frames.csv",
    usecols=["trial", "subject", "exercise", "estimator", "side", "joint", "component", "error"],
)
tr = pd.read_csv(f"{out}/trials.csv", usecols=["trial", "role"]).drop_duplicates()
f = f.merge(tr, on="trial", how="left")
f = f[
    (f.role != "calibration")
    & f.joint.isin(["hip", "knee"])
    & f.component.isin(["flexion", "module"])
]
f = f.dropna(subset=["error"])
f["abs"] = f.error.abs()
mae = f.groupby(["subject", "joint", "component", "estimator"])["abs"].mean().unstack("estimator")
print(
    "MAE (deg), frames pooled over both sides and the three movements, "
    "calibration repetitions excluded"
)
print(mae.round(2).to_string())
rep = (
    f.groupby(["subject", "exercise", "trial", "joint", "component", "estimator"])["abs"]
    .mean()
    .unstack("estimator")
    .reset_index()
)
rows = []
for (s, j, c), g in rep.groupby(["subject", "joint", "component"]):
    for other in ["geometric", "passthrough", "dls-ik"]:
        d = (g["pf-real"] - g[other]).dropna()
        gg = g.loc[d.index].assign(d=d)
        t = stats.ttest_1samp(d, 0.0)
        ci = t.confidence_interval()
        try:
            m = smf.mixedlm("d ~ 1", gg, groups=gg["exercise"]).fit(reml=True)
            lo, hi = m.conf_int().loc["Intercept"]
            mm = f"{m.params['Intercept']:+.2f} [{lo:+.2f}, {hi:+.2f}]"
        except Exception as e:  # noqa: BLE001
            mm = f"failed: {e}"
        rows.append(
            (
                s,
                j,
                c,
                other,
                len(d),
                f"{d.mean():+.2f} [{ci.low:+.2f}, {ci.high:+.2f}]",
                mm,
                int((d < 0).sum()),
            )
        )
print("\npf-real minus other, per-repetition mean |error| (deg); negative: pf-real better")
print(
    pd.DataFrame(
        rows,
        columns=[
            "subject",
            "joint",
            "comp",
            "vs",
            "n_rep",
            "paired t 95% CI",
            "MixedLM (exercise RE) 95% CI",
            "n_rep pf better",
        ],
    ).to_string(index=False)
)
