"""Bad input: malformed files and configs get a clear error, never another exception.

Property-based (hypothesis): valid inputs are mutated (truncated, cells replaced with
non-numbers, NaN, inf or out-of-order times, cells or lines dropped, keys added, values of
the wrong type or out of range) and every reader and loader must either raise its own
``ValueError`` subclass naming the file (and line or key), or return something that
honours its documented invariants (strictly increasing finite times, NaN exactly where a
point is untracked, rotations that are rotations). Calibration and the skeleton reject
zero, negative and missing segments by name.
"""

from __future__ import annotations

import copy
import gzip
import itertools
import math
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jointbench import cli
from jointbench.estimators import registry
from jointbench.estimators.noise import NoiseModel, NoiseModelError
from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.data import synthetic
from jointbench.evaluation.data.readers import nite_csv, uiprmd
from jointbench.evaluation.studies.config import parse_study
from jointbench.models.calibration import CalibrationError, calibrate, calibrate_stream
from jointbench.models.sensors import model_points
from jointbench.models.skeleton import LIMB_SEGMENTS, MODEL_POINTS, N_DOF, N_OBS, Skeleton
from jointbench.types.recordings import RecordingError

UIPRMD_ROOT = Path(__file__).resolve().parents[2] / "shared" / "data" / "ui-prmd"
FAST = settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

#: Cells that are not numbers, or not finite ones.
BAD_TOKENS = ["abc", "inf", "-inf", "Infinity", "1e999", "--1", "1.2.3", "0x1A", "NaNa", "#"]
#: Cells that are numbers or missing (read as valid or as missing).
ODD_NUMBERS = ["", "nan", "NaN", "0", "-0", "1e-300", "-1", "3.5", "1e5"]
_counter = itertools.count()


def _scratch() -> Path:
    folder = Path(tempfile.mkdtemp(prefix="jb-bad-input-"))
    return folder


# --- invariants of what a reader returns ---------------------------------------------


def assert_valid_stream(stream) -> None:
    """What every consumer of a SensorStream relies on."""
    t = stream.time
    assert len(t) >= 1 and np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
    assert stream.tracked.dtype == bool
    assert np.all(np.isfinite(stream.positions[stream.tracked]))
    assert np.all(np.isnan(stream.positions[~stream.tracked]))
    if stream.orientations is not None:
        r = stream.orientations
        ok = np.all(np.isfinite(r), axis=(-2, -1))
        rr = r[ok]
        if len(rr):
            np.testing.assert_allclose(
                np.swapaxes(rr, -1, -2) @ rr, np.broadcast_to(np.eye(3), rr.shape), atol=1e-6
            )
            assert np.all(np.linalg.det(rr) > 0)


def assert_valid_gold(gold) -> None:
    t = gold.time
    assert len(t) >= 1 and np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)
    for a in gold.angles.values():
        assert a.shape == (len(t), 3)
        assert not np.any(np.isinf(a))
    for m in gold.rotations.values():
        assert not np.any(np.isinf(m))


def assert_names(error: Exception, *fragments: str) -> None:
    message = str(error)
    assert message.strip() and "\n" not in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


# --- the NITE-style CSV stream and the gold-standard CSV ---------------------------------


@pytest.fixture(scope="module")
def csv_texts(tmp_path_factory) -> tuple[str, str]:
    """A valid NITE stream and gold CSV (36 frames of a synthetic exercise), as text."""
    trial = synthetic.make_trials(["back-knee"], seed=1, duration=1.2)[0]
    folder = tmp_path_factory.mktemp("csv")
    nite_csv.write_nite_csv(folder / "s.csv", trial.sensor)
    nite_csv.write_gold_csv(folder / "g.csv", trial.gold)
    return (folder / "s.csv").read_text(), (folder / "g.csv").read_text()


def _data_lines(text: str) -> list[int]:
    """Indexes (0-based) of the data rows: after the comment lines and the header."""
    lines = text.splitlines()
    first = next(i for i, line in enumerate(lines) if not line.startswith("#"))
    return list(range(first + 1, len(lines)))


def _read(kind: str, text: str):
    path = _scratch() / f"{kind}-{next(_counter)}.csv"
    path.write_text(text)
    try:
        if kind == "stream":
            return path, nite_csv.read_nite_csv(path)
        return path, nite_csv.read_gold_csv(path)
    except RecordingError as e:
        assert_names(e, str(path))
        return path, e
    finally:
        shutil.rmtree(path.parent)


def _check(kind: str, result) -> None:
    if isinstance(result, Exception):
        return
    (assert_valid_stream if kind == "stream" else assert_valid_gold)(result)


KINDS = st.sampled_from(["stream", "gold"])


@FAST
@given(kind=KINDS, data=st.data())
def test_csv_with_a_bad_cell_is_rejected_naming_line_and_column(csv_texts, kind, data):
    text = csv_texts[0] if kind == "stream" else csv_texts[1]
    lines = text.splitlines()
    row = data.draw(st.sampled_from(_data_lines(text)))
    cells = lines[row].split(",")
    col = data.draw(st.integers(0, len(cells) - 1))
    # A row starting with '#' is a comment line by the format's definition (documented).
    token = data.draw(st.sampled_from([t for t in BAD_TOKENS if not (col == 0 and t == "#")]))
    cells[col] = token
    lines[row] = ",".join(cells)
    path, result = _read(kind, "\n".join(lines) + "\n")
    assert isinstance(result, RecordingError), f"{token!r} at line {row + 1} accepted"
    assert_names(result, f"line {row + 1}", f"column {col + 1}", repr(token))


@FAST
@given(kind=KINDS, data=st.data())
def test_csv_with_odd_numbers_reads_valid_or_fails_cleanly(csv_texts, kind, data):
    text = csv_texts[0] if kind == "stream" else csv_texts[1]
    lines = text.splitlines()
    for _ in range(data.draw(st.integers(1, 5))):
        row = data.draw(st.sampled_from(_data_lines(text)))
        cells = lines[row].split(",")
        col = data.draw(st.integers(0, len(cells) - 1))
        cells[col] = data.draw(st.sampled_from(ODD_NUMBERS))
        lines[row] = ",".join(cells)
    _check(kind, _read(kind, "\n".join(lines) + "\n")[1])


@FAST
@given(kind=KINDS, data=st.data())
def test_truncated_csv_reads_the_whole_rows_or_fails_cleanly(csv_texts, kind, data):
    text = csv_texts[0] if kind == "stream" else csv_texts[1]
    cut = data.draw(st.integers(0, len(text) - 1))
    _, result = _read(kind, text[:cut])
    _check(kind, result)
    if not isinstance(result, Exception):
        complete_rows = text[:cut].count("\n") - (len(text.splitlines()) - len(_data_lines(text)))
        assert len(result.time) in (complete_rows, complete_rows + 1)


@FAST
@given(kind=KINDS, data=st.data())
def test_csv_with_a_row_of_the_wrong_width_is_rejected(csv_texts, kind, data):
    text = csv_texts[0] if kind == "stream" else csv_texts[1]
    lines = text.splitlines()
    row = data.draw(st.sampled_from(_data_lines(text)))
    cells = lines[row].split(",")
    if data.draw(st.booleans()):
        del cells[data.draw(st.integers(0, len(cells) - 1))]
    else:
        cells.insert(data.draw(st.integers(0, len(cells))), "1")
    lines[row] = ",".join(cells)
    _, result = _read(kind, "\n".join(lines) + "\n")
    assert isinstance(result, RecordingError)
    assert_names(result, f"line {row + 1}", "columns")


@FAST
@given(kind=KINDS, data=st.data())
def test_csv_with_repeated_or_decreasing_times_is_rejected(csv_texts, kind, data):
    text = csv_texts[0] if kind == "stream" else csv_texts[1]
    lines = text.splitlines()
    rows = _data_lines(text)
    row = data.draw(st.sampled_from(rows[1:]))
    previous = float(lines[row - 1].split(",")[0])
    new_time = previous - data.draw(st.sampled_from([0.0, 1e-9, 0.01, 5.0]))
    cells = lines[row].split(",")
    cells[0] = repr(new_time)
    lines[row] = ",".join(cells)
    _, result = _read(kind, "\n".join(lines) + "\n")
    assert isinstance(result, RecordingError)
    assert_names(result, f"line {row + 1}", "does not increase")


@pytest.mark.parametrize("kind", ["stream", "gold"])
@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "no header line"),
        ("\n\n  \n", "no header line"),
        ("# only a comment\n", "no header line"),
        ("time_s\n", "no data rows"),
    ],
)
def test_empty_csv_is_rejected(kind, text, fragment):
    _, result = _read(kind, text)
    assert isinstance(result, RecordingError)
    assert_names(result, fragment)


def test_csv_that_is_not_text_is_rejected():
    _, result = _read("stream", "")
    path = _scratch() / "binary.csv"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(RecordingError, match="cannot be read as text"):
        nite_csv.read_nite_csv(path)
    assert isinstance(result, RecordingError)


def test_stream_with_every_joint_missing_reads_as_untracked_and_cannot_calibrate(csv_texts):
    """Documented: missing cells are untracked, not an error of the reader; calibration
    then refuses the trial, and the run command exits 2 in one line."""
    lines = csv_texts[0].splitlines()
    for row in _data_lines(csv_texts[0]):
        cells = lines[row].split(",")
        lines[row] = ",".join([cells[0]] + [""] * (len(cells) - 1))
    folder = _scratch()
    path = folder / "blank.csv"
    path.write_text("\n".join(lines) + "\n")
    stream = nite_csv.read_nite_csv(path)
    assert_valid_stream(stream)
    assert not stream.tracked.any() and np.isnan(stream.positions).all()
    with pytest.raises(CalibrationError, match="static frames"):
        calibrate_stream(stream)
    code = cli.main(["run", "passthrough", str(path), "--out", str(folder)])
    assert code == 2
    shutil.rmtree(folder)


# --- UI-PRMD ---------------------------------------------------------------------------

UIPRMD_FILES = (
    ("Kinect", "Positions", 66),
    ("Kinect", "Angles", 66),
    ("Vicon", "Angles", 117),
    ("Vicon", "Positions", 117),
)
STEM = "m06_s01_e01"


@pytest.fixture(scope="module")
def uiprmd_texts() -> dict[tuple[str, str], str]:
    """One real repetition (m06 s01 e01), its first 40 Kinect / 130 Vicon frames."""
    folder = UIPRMD_ROOT / "Segmented Movements"
    if not folder.is_dir():
        pytest.skip(f"the UI-PRMD sample is not at {UIPRMD_ROOT}")
    texts = {}
    for system, kind, _ in UIPRMD_FILES:
        path = folder / system / kind / f"{STEM}_{kind.lower()}.txt.gz"
        lines = gzip.open(path, "rt").read().splitlines()
        texts[(system, kind)] = "\n".join(lines[: 40 if system == "Kinect" else 130]) + "\n"
    return texts


def _read_uiprmd(texts: dict[tuple[str, str], str], gz: bool = False):
    root = _scratch()
    try:
        for (system, kind), text in texts.items():
            folder = root / "Segmented Movements" / system / kind
            folder.mkdir(parents=True, exist_ok=True)
            name = f"{STEM}_{kind.lower()}.txt"
            if gz:
                (folder / f"{name}.gz").write_bytes(gzip.compress(text.encode()))
            else:
                (folder / name).write_text(text)
        try:
            return root, uiprmd.read_uiprmd_trial(root, 6, 1, 1)
        except RecordingError as e:
            assert_names(e, str(root))
            return root, e
    finally:
        shutil.rmtree(root)


def test_uiprmd_excerpt_reads(uiprmd_texts):
    _, trial = _read_uiprmd(uiprmd_texts)
    assert not isinstance(trial, Exception), trial
    assert_valid_stream(trial.sensor)
    assert_valid_gold(trial.gold)
    assert len(trial.sensor.time) == 40 and len(trial.gold.time) == 130


FILE_KEYS = st.sampled_from([(s, k) for s, k, _ in UIPRMD_FILES])


@FAST
@given(key=FILE_KEYS, data=st.data())
def test_uiprmd_bad_cell_is_rejected_naming_file_line_and_column(uiprmd_texts, key, data):
    texts = dict(uiprmd_texts)
    lines = texts[key].splitlines()
    row = data.draw(st.integers(0, len(lines) - 1))
    cells = lines[row].split(",")
    col = data.draw(st.integers(0, len(cells) - 1))
    token = data.draw(st.sampled_from([t for t in BAD_TOKENS if t != "#"]))
    cells[col] = token
    lines[row] = ",".join(cells)
    texts[key] = "\n".join(lines) + "\n"
    _, result = _read_uiprmd(texts)
    assert isinstance(result, RecordingError), f"{token!r} accepted"
    assert_names(result, f"{key[1].lower()}.txt", f"line {row + 1}", f"column {col + 1}")


@FAST
@given(key=FILE_KEYS, data=st.data(), gz=st.booleans())
def test_uiprmd_truncated_file_is_rejected_or_reads_whole_frames(uiprmd_texts, key, data, gz):
    texts = dict(uiprmd_texts)
    text = texts[key]
    cut = data.draw(st.integers(0, len(text) - 1))
    texts[key] = text[:cut]
    _, result = _read_uiprmd(texts, gz=gz)
    if isinstance(result, Exception):
        return
    # Only a cut at the end of a row (or inside the last row's last number) can read;
    # the Kinect pair must still agree in length, or it is an error.
    assert_valid_stream(result.sensor)
    assert_valid_gold(result.gold)


def test_uiprmd_truncated_gzip_is_rejected(uiprmd_texts):
    root = _scratch()
    for (system, kind), text in uiprmd_texts.items():
        folder = root / "Segmented Movements" / system / kind
        folder.mkdir(parents=True, exist_ok=True)
        data = gzip.compress(text.encode())
        if (system, kind) == ("Kinect", "Angles"):
            data = data[: len(data) // 2]  # a download that stopped half way
        (folder / f"{STEM}_{kind.lower()}.txt.gz").write_bytes(data)
    with pytest.raises(RecordingError, match="angles.txt.gz: cannot be read as text"):
        uiprmd.read_uiprmd_trial(root, 6, 1, 1)
    shutil.rmtree(root)


@FAST
@given(key=FILE_KEYS, data=st.data())
def test_uiprmd_row_of_the_wrong_width_is_rejected(uiprmd_texts, key, data):
    texts = dict(uiprmd_texts)
    lines = texts[key].splitlines()
    row = data.draw(st.integers(0, len(lines) - 1))
    cells = lines[row].split(",")
    if data.draw(st.booleans()):
        del cells[data.draw(st.integers(0, len(cells) - 1))]
    else:
        cells.append("0.5")
    lines[row] = ",".join(cells)
    texts[key] = "\n".join(lines) + "\n"
    _, result = _read_uiprmd(texts)
    assert isinstance(result, RecordingError)
    assert_names(result, f"line {row + 1}", "columns, expected")


@pytest.mark.parametrize("key", [(s, k) for s, k, _ in UIPRMD_FILES])
def test_uiprmd_empty_file_is_rejected(uiprmd_texts, key):
    texts = dict(uiprmd_texts)
    texts[key] = ""
    _, result = _read_uiprmd(texts)
    assert isinstance(result, RecordingError)
    assert_names(result, f"{key[1].lower()}.txt", "no data rows")


def test_uiprmd_kinect_files_of_different_lengths_are_rejected(uiprmd_texts):
    texts = dict(uiprmd_texts)
    texts[("Kinect", "Angles")] = "\n".join(texts[("Kinect", "Angles")].splitlines()[:-3]) + "\n"
    _, result = _read_uiprmd(texts)
    assert isinstance(result, RecordingError)
    assert_names(result, "has 40 frames", "has 37")


def test_uiprmd_nan_joints_are_untracked_and_all_missing_cannot_calibrate(uiprmd_texts):
    """NaN cells are read as missing (the files have no tracking state); a repetition
    with every Kinect joint missing is refused by calibration, not scored as NaN."""
    texts = dict(uiprmd_texts)
    lines = texts[("Kinect", "Positions")].splitlines()
    texts[("Kinect", "Positions")] = (
        "\n".join(",".join(["nan"] * len(line.split(","))) for line in lines) + "\n"
    )
    _, trial = _read_uiprmd(texts)
    assert not isinstance(trial, Exception), trial
    assert_valid_stream(trial.sensor)
    assert not trial.sensor.tracked.any()
    with pytest.raises(CalibrationError, match="static frames"):
        calibrate_stream(trial.sensor)


# --- configs: the study, an estimator, the noise model ---------------------------------

#: Values of every kind TOML can hold, including the out-of-range ones.
TOML_VALUES = st.one_of(
    st.integers(-3, 3),
    st.sampled_from([0, -1, 10**9, 0.0, -0.5, 1e-12, 1e300]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.booleans(),
    st.text(max_size=8),
    st.lists(st.integers(-2, 3), max_size=3),
    st.lists(st.text(max_size=3), max_size=2),
    st.dictionaries(st.text(min_size=1, max_size=4), st.integers(), max_size=2),
)


def base_study(out: str) -> dict:
    return {
        "study": {"name": "bad", "seeds": [0, 1]},
        "data": {
            "source": "synthetic",
            "seed": 5,
            "exercises": ["back-knee"],
            "duration_s": 2.0,
        },
        "estimators": [
            {"name": "passthrough"},
            {"name": "pf", "params": {"particles": 64}},
            {"name": "ukf"},
        ],
        "comparisons": {"baselines": ["passthrough"]},
        "calibration": {"n_static": 8},
        "alignment": {"lag": "xcorr", "max_lag_s": 1.0, "offset": "none"},
        "executor": {"name": "serial", "workers": 1},
        "output": {"dir": out, "figures": False, "timeseries": 0},
    }


def test_base_study_is_valid(tmp_path):
    config = parse_study(base_study(str(tmp_path)), "bad.toml")
    assert [e.name for e in config.estimators] == ["passthrough", "pf", "ukf"]


def _paths(doc, prefix=()):
    """Every (path, value) of the scalar and list leaves of a document."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(doc, list) and doc and all(isinstance(x, dict) for x in doc):
        for i, v in enumerate(doc):
            yield from _paths(v, (*prefix, i))
    else:
        yield prefix, doc


def _set(doc, path, value) -> None:
    for k in path[:-1]:
        doc = doc[k]
    doc[path[-1]] = value


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_study_with_a_changed_value_loads_or_names_the_key(tmp_path, data):
    doc = base_study(str(tmp_path))
    paths = [p for p, _ in _paths(doc)]
    path = data.draw(st.sampled_from(paths))
    value = data.draw(TOML_VALUES)
    _set(doc, path, value)
    try:
        config = parse_study(doc, "bad.toml")
    except (ConfigError, NoiseModelError) as e:
        assert_names(e, "bad.toml")
        key = str(path[-1])
        assert key in str(e) or "estimator" in str(e), (path, value, str(e))
        return
    # Accepted: then the value must have been a valid one for its key.
    if path == ("estimators", 1, "params", "particles"):
        assert isinstance(value, int) and value >= 1
        assert config.estimators[1].params["particles"] == value
    if path[-1] in ("duration_s", "max_lag_s") and isinstance(value, float):
        assert math.isfinite(value) and value > 0, (path, value)


@FAST
@given(
    section=st.sampled_from(
        ["study", "data", "calibration", "alignment", "executor", "output", "comparisons"]
    ),
    key=st.text(
        alphabet=st.characters(whitelist_categories=("Ll",), whitelist_characters="_"),
        min_size=1,
        max_size=10,
    ),
    value=TOML_VALUES,
)
def test_study_with_an_unknown_key_is_rejected_naming_it(section, key, value):
    doc = base_study("/tmp/unused")
    if key in doc[section]:
        return
    doc[section][key] = value
    with pytest.raises(ConfigError) as e:
        parse_study(doc, "bad.toml")
    assert_names(e.value, "bad.toml", key)


def test_study_with_an_unknown_table_is_rejected():
    doc = base_study("/tmp/unused")
    doc["estimator"] = {"name": "pf"}
    with pytest.raises(ConfigError, match="estimator"):
        parse_study(doc, "bad.toml")


@pytest.mark.parametrize(
    "params, fragment",
    [
        ({"particles": 0}, "particles"),
        ({"particles": -5}, "particles"),
        ({"particles": 1.5}, "particles"),
        ({"particles": "many"}, "particles"),
        ({"particles": True}, "particles"),
        ({"particels": 64}, "particels"),
    ],
)
def test_pf_out_of_range_or_mistyped_params_are_rejected(params, fragment):
    with pytest.raises(ConfigError) as e:
        registry.build("pf", params, where="pf.toml")
    assert_names(e.value, "pf.toml", fragment)


def _estimator_fields():
    out = []
    for name in registry.names():
        for field in registry.allowed_params(registry.get(name)):
            out.append((name, field))
    return out


@settings(max_examples=120, deadline=None)
@given(which=st.sampled_from(_estimator_fields()), value=TOML_VALUES)
def test_any_estimator_param_builds_or_is_rejected_naming_it(which, value):
    """Every hyperparameter of every estimator: a wrong type or range is a ConfigError
    naming it; NaN is never accepted as a hyperparameter."""
    name, field = which
    try:
        estimator = registry.build(name, {field: value}, where=f"{name}.toml")
    except ConfigError as e:
        assert_names(e, f"{name}.toml")
        assert field in str(e), str(e)
        return
    got = getattr(estimator, field)
    assert not (isinstance(got, float) and math.isnan(got)), f"{name}.{field} accepted NaN"


@FAST
@given(data=st.data())
def test_estimator_config_documents_load_or_fail_naming_the_problem(data):
    doc = {"estimator": {"name": "pf", "label": "pf-small"}, "params": {"particles": 32}}
    mutation = data.draw(st.sampled_from(["top", "head", "name", "params", "label"]))
    value = data.draw(TOML_VALUES)
    if mutation == "top":
        doc[data.draw(st.sampled_from(["extra", "noise", "Estimator"]))] = value
    elif mutation == "head":
        doc["estimator"][data.draw(st.sampled_from(["nmae", "params"]))] = value
    elif mutation == "name":
        doc["estimator"]["name"] = value
    elif mutation == "params":
        doc["params"] = value
    else:
        doc["estimator"]["label"] = value
    try:
        name, label, params = registry.parse_config(doc, "est.toml")
    except ConfigError as e:
        # An unknown name is reported without the file (test below, a known bug).
        assert_names(e, *([] if str(e).startswith("unknown estimator") else ["est.toml"]))
        return
    assert name in registry.names()
    assert isinstance(label, str) and isinstance(params, dict)


def test_estimator_config_with_an_unknown_name_names_the_file():
    with pytest.raises(ConfigError, match="est.toml"):
        registry.parse_config({"estimator": {"name": "pff"}}, "est.toml")


@pytest.mark.parametrize("label", [0, 1.5, True, [1, 2], {"a": 1}])
def test_estimator_config_with_a_non_string_label_is_rejected(label):
    doc = {"estimator": {"name": "pf", "label": label}, "params": {"particles": 32}}
    with pytest.raises(ConfigError, match="label"):
        registry.parse_config(doc, "est.toml")


def _indefinite_corr() -> np.ndarray:
    """Unit diagonal, symmetric, but not positive definite (|correlation| > 1)."""
    corr = np.eye(N_OBS)
    corr[0, 1] = corr[1, 0] = 1.5
    return corr


def _noise_doc() -> dict:
    paper = NoiseModel.paper()
    return {
        "noise": {
            "step_sd_deg": list(np.rad2deg(paper.step_sd)),
            "obs_sd_mm": list(paper.obs_sd * 1000.0),
        }
    }


@FAST
@given(data=st.data())
def test_noise_model_mappings_load_or_fail_naming_the_key(data):
    doc = _noise_doc()
    key = data.draw(st.sampled_from(["step_sd_deg", "obs_sd_mm", "obs_corr", "source", "x"]))
    kind = data.draw(st.sampled_from(["element", "whole"]))
    if kind == "element" and key in ("step_sd_deg", "obs_sd_mm"):
        i = data.draw(st.integers(0, len(doc["noise"][key]) - 1))
        doc["noise"][key][i] = data.draw(TOML_VALUES)
    else:
        doc["noise"][key] = data.draw(TOML_VALUES)
    try:
        model = NoiseModel.from_mapping(doc, "noise.toml")
    except NoiseModelError as e:
        assert_names(e, "noise.toml")
        return
    assert np.all(np.isfinite(model.step_sd)) and np.all(model.step_sd >= 0)
    np.linalg.cholesky(model.obs_cov)


@pytest.mark.parametrize(
    "edit, fragment",
    [
        (lambda n: n.__setitem__("step_sd_deg", [-1.0] * N_DOF), "step_sd"),
        (lambda n: n.__setitem__("obs_sd_mm", [0.0] * N_OBS), "obs_sd_mm"),
        (lambda n: n.__setitem__("obs_sd_mm", [-5.0] + [10.0] * (N_OBS - 1)), "obs_sd_mm"),
        (lambda n: n.__setitem__("obs_sd_mm", [10.0] * (N_OBS - 1)), "obs_sd_mm"),
        (lambda n: n.__setitem__("obs_corr", np.ones((N_OBS, N_OBS)).tolist()), "positive"),
        (lambda n: n.__setitem__("obs_corr", _indefinite_corr().tolist()), "positive definite"),
        (lambda n: n.__setitem__("obs_corr", (-np.eye(N_OBS)).tolist()), "diagonal"),
        (lambda n: n.__setitem__("obs_corr", [[1.0] * 3] * 3), "obs_corr"),
        (lambda n: n.__setitem__("obs_corr", "identity"), "numbers"),
        (lambda n: n.__setitem__("sd", 1), "unknown key"),
        (lambda n: n.pop("obs_sd_mm"), "missing key 'obs_sd_mm'"),
    ],
)
def test_noise_model_bad_values_are_rejected(edit, fragment):
    doc = _noise_doc()
    edit(doc["noise"])
    with pytest.raises(NoiseModelError) as e:
        NoiseModel.from_mapping(doc, "noise.toml")
    assert_names(e.value, "noise.toml", fragment)


def test_noise_model_asymmetric_covariance_is_rejected():
    doc = _noise_doc()
    corr = np.eye(N_OBS)
    corr[0, 1] = 0.5  # not mirrored
    doc["noise"]["obs_corr"] = corr.tolist()
    with pytest.raises(NoiseModelError, match="symmetric"):
        NoiseModel.from_mapping(doc, "noise.toml")


def test_noise_model_file_errors_name_the_file(tmp_path):
    path = tmp_path / "noise.toml"
    path.write_text("[noise\nstep_sd_deg = 1")
    with pytest.raises(NoiseModelError, match="noise.toml: not valid TOML"):
        NoiseModel.load(path)
    with pytest.raises(NoiseModelError, match="no such noise-model file"):
        NoiseModel.load(tmp_path / "none.toml")


# --- calibration and the skeleton -----------------------------------------------------


@pytest.fixture(scope="module")
def static_points():
    trial = synthetic.make_trials(["back-knee"], seed=1, duration=1.2)[0]
    points, tracked = model_points(trial.sensor)
    return points[:8].copy(), tracked[:8].copy()


LIMB_POINTS = {
    # segment: (proximal, distal) points of MODEL_POINTS
    "r_thigh": ("r_hip", "r_knee"),
    "l_shank": ("l_knee", "l_foot"),
    "r_forearm": ("r_elbow", "r_hand"),
}


@pytest.mark.parametrize("segment", sorted(LIMB_POINTS))
def test_calibration_rejects_a_zero_length_segment_by_name(static_points, segment):
    points, tracked = static_points
    points = points.copy()
    a, b = (MODEL_POINTS.index(p) for p in LIMB_POINTS[segment])
    points[:, b] = points[:, a]  # the distal point on top of the proximal one
    with pytest.raises(CalibrationError, match=f"segment {segment} has length 0.0 mm"):
        calibrate(points, tracked, theta0="null")


@pytest.mark.parametrize("segment", sorted(LIMB_POINTS))
def test_calibration_rejects_a_segment_never_seen_by_name(static_points, segment):
    points, tracked = static_points
    points, tracked = points.copy(), tracked.copy()
    b = MODEL_POINTS.index(LIMB_POINTS[segment][1])
    points[:, b] = np.nan
    tracked[:, b] = False
    with pytest.raises(CalibrationError, match=f"segment {segment}"):
        calibrate(points, tracked, theta0="null")


@pytest.mark.parametrize("edit", ["all-missing", "all-nan-tracked", "no-frames", "inf"], ids=str)
def test_calibration_rejects_unusable_static_frames(static_points, edit):
    points, tracked = (a.copy() for a in static_points)
    if edit == "all-missing":
        tracked[:] = False
        points[:] = np.nan
    elif edit == "all-nan-tracked":  # flags that lie: NaN points marked tracked
        points[:] = np.nan
    elif edit == "no-frames":
        points, tracked = points[:0], tracked[:0]
    else:
        points[:] = np.inf
    with pytest.raises(CalibrationError):
        calibrate(points, tracked, theta0="null")


@given(
    segment=st.sampled_from(LIMB_SEGMENTS),
    length=st.one_of(
        st.sampled_from([0.0, -0.0, -0.3, float("nan"), float("inf"), -float("inf")]),
        st.floats(max_value=0.0),
    ),
)
@settings(max_examples=40, deadline=None)
def test_skeleton_rejects_non_positive_lengths_by_name(segment, length):
    base = Skeleton.default().to_dict()
    doc = copy.deepcopy(base)
    doc["segment_lengths"][segment] = length
    with pytest.raises(ValueError, match=f"segment length of {segment} must be positive"):
        Skeleton.from_dict(doc)


def test_skeleton_rejects_missing_segments_and_bad_attachments():
    doc = Skeleton.default().to_dict()
    del doc["segment_lengths"]["l_shank"]
    with pytest.raises(ValueError, match="segment lengths missing for \\['l_shank'\\]"):
        Skeleton.from_dict(doc)
    doc = Skeleton.default().to_dict()
    doc["attachments"]["r_hip"] = [0.1, float("nan"), 0.0]
    with pytest.raises(ValueError, match="attachment of r_hip must be finite"):
        Skeleton.from_dict(doc)


@pytest.mark.parametrize("doc", [{"noise": 5}, {"noise": 2.5}, [1, 2]], ids=str)
def test_noise_model_that_is_not_a_table_is_rejected(doc):
    with pytest.raises(NoiseModelError, match="noise.toml"):
        NoiseModel.from_mapping(doc, "noise.toml")


def test_noise_model_correlation_with_a_non_unit_diagonal_is_rejected():
    doc = _noise_doc()
    corr = np.eye(N_OBS)
    corr[0, 0] = 4.0
    doc["noise"]["obs_corr"] = corr.tolist()
    with pytest.raises(NoiseModelError, match="obs_corr"):
        NoiseModel.from_mapping(doc, "noise.toml")
