"""The shared noise model: Table 1 default, validation and its file round trip."""

from __future__ import annotations

import numpy as np
import pytest

from jointbench.estimators.noise import NoiseModel, NoiseModelError
from jointbench.models.skeleton import DOF_NAMES, POINTS


def test_paper_default_is_table_1() -> None:
    nm = NoiseModel.paper()
    step_deg = dict(zip(DOF_NAMES, np.rad2deg(nm.step_sd), strict=True))
    assert step_deg["trunk.y"] == pytest.approx(2.44)
    assert step_deg["l_shoulder.y"] == pytest.approx(5.64)
    assert step_deg["r_knee"] == pytest.approx(1.31)
    assert step_deg["l_hip.z"] == pytest.approx(3.36)
    sd_mm = nm.obs_sd.reshape(len(POINTS), 3) * 1000
    hand = sd_mm[POINTS.index("r_hand")]
    # Camera (x lateral, y up, z depth) = (151.5, 181.7, 14.5) -> body (forward, up, right).
    np.testing.assert_allclose(hand, [14.5, 181.7, 151.5])
    np.testing.assert_allclose(sd_mm[POINTS.index("l_knee")], [35.1, 16.8, 8.8])
    assert np.count_nonzero(nm.obs_cov - np.diag(np.diag(nm.obs_cov))) == 0


def test_file_round_trip_with_correlations(tmp_path) -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(36, 36))
    cov = (a @ a.T / 36 + np.eye(36)) * 1e-4
    nm = NoiseModel(np.deg2rad(np.linspace(1, 3, 19)), cov, source="test")
    path = tmp_path / "noise.toml"
    nm.save(path)
    back = NoiseModel.load(path)
    np.testing.assert_allclose(back.obs_cov, nm.obs_cov, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(back.step_sd, nm.step_sd, rtol=1e-12)
    assert back.source == "test"


@pytest.mark.parametrize(
    ("step", "cov", "match"),
    [
        (np.ones(18), np.eye(36), "19 values"),
        (-np.ones(19), np.eye(36), "non-negative"),
        (np.ones(19), np.eye(35), "36x36"),
        (np.ones(19), -np.eye(36), "positive definite"),
        (np.ones(19), np.triu(np.ones((36, 36))), "symmetric"),
    ],
)
def test_invalid_values_are_rejected(step, cov, match) -> None:
    with pytest.raises(NoiseModelError, match=match):
        NoiseModel(step, cov)


def test_file_errors_name_the_file_and_key(tmp_path) -> None:
    f = tmp_path / "n.toml"
    f.write_text("[noise]\nstep_sd_deg = [1.0]\nobs_sd_mm = [1.0]\nsigma = 2\n")
    with pytest.raises(NoiseModelError, match=f"{f}.*'sigma'"):
        NoiseModel.load(f)
    f.write_text("[noise]\nstep_sd_deg = [1.0]\n")
    with pytest.raises(NoiseModelError, match="obs_sd_mm"):
        NoiseModel.load(f)
    with pytest.raises(NoiseModelError, match="no such"):
        NoiseModel.load(tmp_path / "absent.toml")


def test_file_round_trip_keeps_any_source_text(tmp_path) -> None:
    # The writer used to quote the source as JSON, whose surrogate-pair escapes of
    # characters outside the BMP are not valid TOML.
    source = 'trained: Σy from "static" frames\nsecond line \U0001f600 back\\slash'
    nm = NoiseModel(np.deg2rad(np.ones(19)), np.eye(36) * 1e-4, source=source)
    path = tmp_path / "noise.toml"
    nm.save(path)
    assert NoiseModel.load(path).source == source


def _doc() -> dict:
    nm = NoiseModel.paper()
    return {
        "noise": {
            "step_sd_deg": np.rad2deg(nm.step_sd).tolist(),
            "obs_sd_mm": (nm.obs_sd * 1000).tolist(),
        }
    }


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        # Booleans are not numbers (they used to be read as 1.0 and 0.0).
        (
            lambda d: d["noise"].__setitem__("step_sd_deg", [True] * 19),
            "noise.toml: step_sd_deg must be an array of numbers, got an array",
        ),
        (
            lambda d: d["noise"].__setitem__("source", 3),
            "noise.toml: source must be a string, got an integer (3)",
        ),
        # A table beside [noise] used to be ignored.
        (
            lambda d: d.__setitem__("nosie", {}),
            "noise.toml: unknown key 'nosie'; allowed at the top level: noise",
        ),
        (
            lambda d: d["noise"].__setitem__("obs_sd_mm", [float("nan")] * 36),
            "noise.toml: obs_sd_mm must be 36 positive numbers",
        ),
    ],
)
def test_file_schema_rejects_what_it_does_not_declare(edit, message) -> None:
    doc = _doc()
    NoiseModel.from_mapping(doc, "noise.toml")  # the unedited document is valid
    edit(doc)
    with pytest.raises(NoiseModelError) as e:
        NoiseModel.from_mapping(doc, "noise.toml")
    assert str(e.value).startswith(message), str(e.value)
