"""Knee (and hip) MAE per sweep condition: pf (paper) vs passthrough, right side."""

import sys

import pandas as pd

f = pd.read_csv(
    f"{sys.argv[1]}/frames.csv",
    usecols=["exercise", "estimator", "side", "joint", "component", "error"],
)
f = f.dropna(subset=["error"])
f = f[f.component.isin(["flexion", "module"]) & f.joint.isin(["knee", "hip"])]
f["abs"] = f.error.abs()
f[["ex", "cond"]] = f.exercise.str.split("@", expand=True)
f["speed"] = f.cond.str.extract(r"v([\d.]+)")[0].astype(float)
f["amp"] = f.cond.str.extract(r"a([\d.]+)")[0].astype(float)
for joint in ["knee", "hip"]:
    g = f[(f.joint == joint) & (f.side == "right")]
    t = (
        g.groupby(["component", "amp", "speed", "ex", "estimator"])["abs"]
        .mean()
        .unstack("estimator")
    )
    t["pf - passthrough"] = t["pf"] - t["passthrough"]
    print(f"\nright {joint}: MAE (deg) per condition")
    print(t.round(2).to_string())
    s = g.groupby(["component", "amp", "speed", "estimator"])["abs"].mean().unstack("estimator")
    s["pf - passthrough"] = s["pf"] - s["passthrough"]
    print(f"\nright {joint}: mean over the three exercises")
    print(s.round(2).to_string())
