"""The report's fast paths give exactly what the plain ones gave (issue 16: report ≤ 15 s).

* the CSV reader through pyarrow types every column as the ``csv``-module reader does;
* the mixed model built from arrays is the formula-built fit to the last bit;
* a figure saved by :func:`figures.save` (layout once, titles pinned) has the pixels of a
  plain ``savefig``;
* the garbage-collection contexts leave the collector as they found it.
"""

from __future__ import annotations

import gc
import io
import sys
import warnings

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from jointbench.evaluation import tables
from jointbench.evaluation.reporting import figures
from jointbench.evaluation.scoring import verdict
from jointbench.evaluation.tables import Table

pytest.importorskip("pyarrow")  # the fast reader's only dependency

#: Columns whose cells sit on each boundary between the typing rules.
AWKWARD_CSV = "\r\n".join(
    [
        "label,ints,signed,padded,under,hexish,floats,specials,nanparen,boolish,Bools,"
        "text_num,empty,mixed",
        "s01 m02,1,+1, 1,1_0,0x10,0.30000000000000004,inf,1.5,true,True,7,,a",
        '"a,""quoted""",2,-2,2 ,2_0,0x11,1e-300,-Infinity,nan(1),false,False,8,,1.5',
        '"two\nlines",3,3,3,30,12,-0.0,NaN,2.5,true,True,9,,',
    ]
)


def _read_both(path, text=(), compression=None) -> tuple[Table, Table]:
    """(exact reader, pyarrow reader) of one file: the exact one as without pyarrow."""
    fast = tables.Table.read_csv(path, text, compression)
    with pytest.MonkeyPatch.context() as mp:
        for name in [m for m in sys.modules if m == "pyarrow" or m.startswith("pyarrow.")]:
            mp.delitem(sys.modules, name)
        for name in ("pyarrow", "pyarrow.compute", "pyarrow.csv"):
            mp.setitem(sys.modules, name, None)  # import pyarrow fails, as without it
        exact = tables.Table.read_csv(path, text, compression)
    return exact, fast


def _assert_identical(a: Table, b: Table) -> None:
    assert a.columns == b.columns
    for name in a.columns:
        x, y = a[name], b[name]
        assert x.dtype == y.dtype, name
        if x.dtype.kind == "f":
            np.testing.assert_array_equal(x, y, err_msg=name)
            assert np.array_equal(np.signbit(x), np.signbit(y)), name
        else:
            assert x.tolist() == y.tolist(), name
            assert [type(v) for v in x.tolist()] == [type(v) for v in y.tolist()], name


def test_pyarrow_reader_types_every_boundary_cell_as_the_csv_module_reader(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text(AWKWARD_CSV, newline="")
    exact, fast = _read_both(path, text=["text_num"])
    _assert_identical(exact, fast)
    # The boundaries are real: each column lands where the rules put it.
    kinds = {name: exact[name].dtype.kind for name in exact.columns}
    assert kinds["ints"] == kinds["signed"] == kinds["padded"] == kinds["under"] == "i"
    assert kinds["hexish"] == "O" and kinds["nanparen"] == "O" and kinds["Bools"] == "O"
    assert kinds["floats"] == kinds["specials"] == kinds["empty"] == "f"
    assert kinds["boolish"] == "b" and kinds["text_num"] == "O" and kinds["mixed"] == "O"
    assert exact["label"].tolist()[2] == "two\nlines"


def test_pyarrow_reader_on_a_written_table_and_gzip(tmp_path):
    rng = np.random.default_rng(3)
    n = 5000
    table = Table(
        {
            "trial": np.array([f"t{i % 7}" for i in range(n)], dtype=object),
            "frame": np.arange(n),
            "value": np.where(rng.random(n) < 0.1, np.nan, rng.normal(size=n) * 1e3),
            "scored": rng.random(n) < 0.5,
            "params": np.array([""] * n, dtype=object),
        }
    )
    path = tmp_path / "t.csv"
    table.to_csv(path, float_format="")
    exact, fast = _read_both(path, text=["trial", "params"])
    _assert_identical(exact, fast)
    np.testing.assert_array_equal(fast["value"], table["value"])  # full precision back
    gz = tmp_path / "t.csv.gz"
    import gzip

    with gzip.open(gz, "wt", encoding="utf-8", newline="") as f:
        table.write_csv(f, float_format="")
    _assert_identical(exact, tables.Table.read_csv(gz, ["trial", "params"], "gzip"))


def test_a_malformed_line_gives_the_exact_readers_message(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("a,b\r\n1,2\r\n3\r\n", newline="")
    with pytest.raises(ValueError, match=r"bad\.csv: line 3 has a different number of cells"):
        Table.read_csv(path)


def test_an_integer_beyond_int64_reads_as_a_float_not_a_traceback(tmp_path):
    path = tmp_path / "big.csv"
    path.write_text("a,b\n1,x\n99999999999999999999999,y\n")
    column = Table.read_csv(path)["a"]
    assert column.dtype == float and column.tolist() == [1.0, 1e23]
    assert tables.parse_column(["1", "99999999999999999999999"]).dtype == float


def test_the_reader_switches_pyarrows_allocator_back_whatever_happens(tmp_path, monkeypatch):
    import pyarrow as pa

    before = pa.default_memory_pool().backend_name
    seen = []
    real_read = pa.csv.read_csv

    def spy(*args, **kwargs):
        seen.append(pa.default_memory_pool().backend_name)
        return real_read(*args, **kwargs)

    monkeypatch.setattr(pa.csv, "read_csv", spy)
    good, bad = tmp_path / "good.csv", tmp_path / "bad.csv"
    good.write_text("a,b\n1,x\n2,y\n")
    bad.write_text("a,b\n1,2\n3\n")  # pyarrow fails: the exact reader's message
    assert Table.read_csv(good)["a"].tolist() == [1, 2]
    with pytest.raises(ValueError, match="line 3"):
        Table.read_csv(bad)
    assert seen == ["system", "system"]  # both reads parsed with the system allocator
    assert pa.default_memory_pool().backend_name == before


def _nested(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unbalanced subjects × exercises × repetitions, rows shuffled."""
    g, w = [], []
    for s in range(4):
        for e in range(3 if s != 2 else 2):
            reps = 2 + (s + e) % 3
            g += [f"s{s:02d}"] * reps
            w += [f"e{e}"] * reps
    order = rng.permutation(len(g))
    g, w = np.array(g, dtype=object)[order], np.array(w, dtype=object)[order]
    d = rng.normal(size=len(g)) + 0.5 * (g == "s01") + 0.3 * (w == "e1")
    return d, g, w


def test_mixed_model_from_arrays_is_the_formula_fit_to_the_last_bit():
    import pandas as pd
    import statsmodels.formula.api as smf

    d, g, w = _nested(np.random.default_rng(11))
    data = pd.DataFrame({"d": d, "g": g, "w": w})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = smf.mixedlm(
            "d ~ 1", data, groups=data["g"], re_formula="1", vc_formula={"w": "0 + C(w)"}
        ).fit(reml=True)
        plain = smf.mixedlm("d ~ 1", data, groups=data["g"], re_formula="1").fit(reml=True)
    fit = verdict.mixed_model(d, g, w)
    assert fit.estimate == float(ref.fe_params.iloc[0])
    assert fit.se == float(ref.bse_fe.iloc[0])
    assert fit.var_group == float(ref.cov_re.iloc[0, 0])
    assert fit.var_residual == float(ref.scale)
    without = verdict.mixed_model(d, g)
    assert without.estimate == float(plain.fe_params.iloc[0])
    assert without.se == float(plain.bse_fe.iloc[0])
    assert fit.se != without.se  # the variance component is in the model


def _pixels(fig: Figure, path, plain: bool) -> np.ndarray:
    if plain:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=figures.DPI)
        buf.seek(0)
        return np.asarray(Image.open(buf))
    figures.save(fig, path)
    return np.asarray(Image.open(path))


@pytest.mark.parametrize("layout", [None, "constrained"])
@pytest.mark.parametrize("offset", [False, True])
def test_save_gives_the_pixels_of_a_plain_savefig(tmp_path, layout, offset):
    """With and without a y offset text (which lifts the title: left to matplotlib)."""

    def draw() -> Figure:
        fig = Figure(figsize=(5.0, 3.0), layout=layout)
        axes = fig.subplots(1, 2, squeeze=False)[0]
        x = np.linspace(0, 1, 50)
        for i, ax in enumerate(axes):
            y = (1e5 + 1e-3 * np.sin(6 * x + i)) if offset else 40 * np.sin(6 * x + i)
            ax.plot(x, y)
            ax.set_title(f"panel {i}: a title as wide as its axes", fontsize="small")
            ax.set_xlabel("time (s)")
        fig.suptitle("a figure")
        return fig

    fig = draw()
    if offset:  # the case is real: an offset text is drawn next to the title
        formatter = fig.axes[0].yaxis.get_major_formatter()
        formatter.format_ticks(fig.axes[0].yaxis.get_majorticklocs())
        assert formatter.get_offset()
    a = _pixels(draw(), tmp_path / "a.png", plain=True)
    b = _pixels(fig, tmp_path / "b.png", plain=False)
    assert a.shape == b.shape and np.array_equal(a, b)


def test_the_collection_contexts_restore_the_collector():
    assert gc.isenabled()
    with figures.collected_per_figure():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0
    with tables.frozen_heap():
        assert gc.get_freeze_count() > 0
    assert gc.get_freeze_count() == 0
    with pytest.raises(RuntimeError):
        with figures.collected_per_figure():
            raise RuntimeError("a figure failed")
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_nested_frozen_heap_keeps_the_outer_one_frozen():
    """An inner exit (a figure drawn within the analysis) must not unfreeze the tables."""
    with tables.frozen_heap():
        table = Table({"label": np.array(["a", "b"] * 2000, dtype=object)})
        with tables.frozen_heap():  # freezes the table too
            pass
        assert gc.get_freeze_count() > 0  # still frozen: the outer context is open
        with figures.collected_per_figure():
            pass
        assert gc.get_freeze_count() > 0 and gc.isenabled()
    assert gc.get_freeze_count() == 0 and len(table) == 4000


def _engine_at_save(monkeypatch, estimator: str, tmp_path) -> object:
    seen = []
    real = figures.save

    def spy(fig, path):
        seen.append(fig.get_layout_engine())
        return real(fig, path)

    monkeypatch.setattr(figures, "save", spy)
    rng = np.random.default_rng(0)
    pairs = {
        ("right", "hip", "flexion"): (rng.lognormal(size=50), rng.lognormal(size=50)),
        ("left", "knee", "flexion"): (rng.lognormal(size=50), rng.lognormal(size=50)),
    }
    assert figures.error_scatter(pairs, "geometric", estimator, tmp_path / "s.png")
    return seen[0]


def test_figure2_uses_fixed_margins_unless_a_label_needs_more(monkeypatch, tmp_path):
    """Fixed margins for labels that fit; a label longer than its axes gets constrained
    layout (which makes room for it) rather than overrunning its neighbours."""
    assert _engine_at_save(monkeypatch, "pf-real", tmp_path) is None
    long = "pf[particles=2048,resampling=systematic,proposal=fit,rom=anatomical]"
    engine = _engine_at_save(monkeypatch, long, tmp_path)
    assert type(engine).__name__ == "ConstrainedLayoutEngine"


def _zlib_level_class(png: bytes) -> int:
    """FLEVEL of a PNG's first IDAT chunk (its zlib header): 0 for level 1, 2 for 6."""
    at = png.index(b"IDAT") + 4  # the chunk type, then its data: the zlib stream
    return png[at + 1] >> 6


def test_save_writes_fast_compressed_png_with_the_same_pixels(tmp_path):
    """The figures are zlib level 1 (faster to encode), and decode to the pixels of a
    default-level (6) savefig."""
    fig = Figure(figsize=(4.0, 3.0))
    ax = fig.subplots()
    ax.plot(np.linspace(0, 1, 200), np.sin(np.linspace(0, 30, 200)))
    ax.set_title("a title")
    default = io.BytesIO()
    fig.savefig(default, dpi=figures.DPI)
    path = figures.save(fig, tmp_path / "fig.png")
    written = path.read_bytes()
    assert _zlib_level_class(default.getvalue()) == 2  # Pillow's default, level 6
    assert figures.PNG_COMPRESS_LEVEL == 1 and _zlib_level_class(written) == 0
    a = np.asarray(Image.open(io.BytesIO(default.getvalue())))
    b = np.asarray(Image.open(path))
    assert a.shape == b.shape and np.array_equal(a, b)


def test_save_lays_out_and_renders_on_one_kept_renderer(tmp_path):
    """The layout pass and the file share the figure's own Agg renderer, kept for the
    figure's next save (its text measurements are cached per renderer)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(4.0, 3.0), layout="constrained")
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1])
    ax.set_title("a title")
    assert not isinstance(fig.canvas, FigureCanvasAgg)  # matplotlib's default
    figures.save(fig, tmp_path / "a.png")
    assert isinstance(fig.canvas, FigureCanvasAgg)
    renderer = fig.canvas.get_renderer()
    figures.save(fig, tmp_path / "b.png")
    assert fig.canvas.get_renderer() is renderer
    a = np.asarray(Image.open(tmp_path / "a.png"))
    assert np.array_equal(a, np.asarray(Image.open(tmp_path / "b.png")))
