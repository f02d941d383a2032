"""The report's Method section follows the gold standard the data declared; n is per joint."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.evaluation.reporting import report
from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.tables import Table

PIG_NOTE = metrics.GOLD_CONVENTIONS["plug-in-gait"].note


def _prov(kinds, conventions, data, unverified=False):
    return {
        "gold_kinds": kinds,
        "gold_conventions": conventions,
        "resolved_config": {"data": data, "scoring": {"unverified": unverified}},
    }


def test_plug_in_gait_gold_is_described_as_plug_in_gait():
    text = "\n".join(
        report.method_md(
            _prov(["angles"], ["plug-in-gait"], {"source": "ui-prmd", "gold": "plug-in-gait"})
        )
    )
    assert "Plug-in-Gait angle files" in text
    assert f"`plug-in-gait` (declared by the data): {PIG_NOTE}" in text
    assert "Unverified gold components (`plug-in-gait`) were left out" in text
    assert "`jointbench`" not in text


def test_marker_gold_is_the_models_rotations_not_plug_in_gait():
    text = "\n".join(
        report.method_md(
            _prov(["rotations"], ["jointbench"], {"source": "ui-prmd", "gold": "markers"})
        )
    )
    assert "Vicon markers through the model's own kinematic chain" in text
    assert "full joint rotations" in text
    assert "Plug-in-Gait" not in text and "anatomical angles only" not in text
    assert "Unverified" not in text


def test_lab_csv_in_jointbench_convention_is_not_described_as_plug_in_gait():
    data = {"source": "csv", "trials": [{"id": "t1", "sensor": "s.csv", "gold": "g.csv"}]}
    text = "\n".join(report.method_md(_prov(["angles"], ["jointbench"], data)))
    assert "the lab's own gold files" in text
    assert "Gold convention `jointbench` (declared by the data)" in text
    assert "Plug-in-Gait" not in text and PIG_NOTE not in text
    assert "Unverified" not in text  # every jointbench component is verified


def test_a_study_mixing_conventions_describes_each():
    data = {"source": "csv", "trials": []}
    text = "\n".join(
        report.method_md(_prov(["angles"], ["jointbench", "plug-in-gait"], data, True))
    )
    assert "`jointbench` (declared by the data)" in text
    assert "`plug-in-gait` (declared by the data)" in text
    assert "compared as given." in text


def test_an_old_folder_without_conventions_does_not_guess_plug_in_gait_for_csv():
    prov = _prov(["angles"], [], {"source": "csv", "trials": []})
    del prov["gold_conventions"]
    text = "\n".join(report.method_md(prov))
    assert "Plug-in-Gait" not in text and "not recorded in this folder" in text
    old_uiprmd = _prov(["angles"], [], {"source": "ui-prmd"})
    del old_uiprmd["gold_conventions"]
    assert report.gold_conventions(old_uiprmd) == ["plug-in-gait"]


def _summary(n_hip: int, n_knee: int) -> Table:
    rows = [
        ("pf", joint, comp, 1.0 + k, n)
        for joint, n in (("hip", n_hip), ("knee", n_knee))
        for k, comp in enumerate(("flexion", "module"))
    ]
    est, joint, comp, mean, n = (list(c) for c in zip(*rows, strict=True))
    return Table(
        {
            "estimator": np.array(est, dtype=object),
            "exercise": np.array(["all"] * len(rows), dtype=object),
            "side": np.array(["right"] * len(rows), dtype=object),
            "joint": np.array(joint, dtype=object),
            "component": np.array(comp, dtype=object),
            "mean": np.array(mean),
            "p25": np.array(mean) - 0.5,
            "p75": np.array(mean) + 0.5,
            "n": np.array(n, dtype=np.int64),
        }
    )


@pytest.mark.parametrize("n_hip, n_knee", [(120, 80), (80, 120)])
def test_overview_shows_each_joints_own_n(n_hip, n_knee):
    lines = report.overview_md(_summary(n_hip, n_knee), "right")
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    row = [c.strip() for c in lines[2].strip("|").split("|")]
    assert header[-2:] == ["n hip", "n knee"]
    assert row[-2:] == [str(n_hip), str(n_knee)]


def test_method_names_each_estimators_noise_model_and_its_training():
    prov = _prov(["angles"], ["plug-in-gait"], {"source": "ui-prmd", "gold": "plug-in-gait"})
    prov["resolved_config"] |= {
        "noise": {"model": "paper"},
        "training": {"scheme": "leave-subject-out", "obs_source": "static"},
        "estimators": [
            {"name": "geometric", "label": "geometric"},
            {"name": "pf", "label": "pf-real", "noise": "trained"},
            {"name": "ukf", "label": "ukf", "noise": "noise/lab.toml"},
        ],
    }
    text = "\n".join(report.method_md(prov))
    assert "- Noise model: De Rosario et al. (2014), Table 1, except:" in text
    assert "  - pf-real: trained leave-subject-out: on each trial, the model trained" in text
    assert "on the other subjects' recordings only" in text
    assert "Σy from static frames, as the paper" in text
    assert "  - ukf: `noise/lab.toml`." in text
    assert "geometric:" not in text


def test_method_says_when_every_filter_ran_with_the_papers_noise_model():
    prov = _prov(["rotations"], ["jointbench"], {"source": "synthetic"})
    prov["resolved_config"]["noise"] = {"model": "paper"}
    text = "\n".join(report.method_md(prov))
    assert "- Noise model of every filter: De Rosario et al. (2014), Table 1." in text
