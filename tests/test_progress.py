"""The progress bar's ETA does not extrapolate the first units' compilation."""

import io

from jointbench.evaluation.studies.progress import ProgressBar, eta_seconds
from jointbench.evaluation.studies.runner import Progress


def test_no_eta_before_a_few_completions() -> None:
    assert eta_seconds([0.0, 30.0], 10) is None
    assert eta_seconds([0.0, 30.0, 31.0, 32.0], 0) is None


def test_compilation_outliers_do_not_set_the_eta() -> None:
    # Two workers each pay 30 s of compilation in their first unit, then 1 s a unit.
    times = [0.0, 30.0, 30.5, 31.5, 32.0, 33.0, 33.5]
    eta = eta_seconds(times, remaining=20)
    assert eta is not None and 5.0 <= eta <= 20.0  # the mean-rate ETA would say 109 s
    assert 33.5 / 6 * 20 > 100


def test_bar_line_shows_the_median_eta() -> None:
    out = io.StringIO()
    bar = ProgressBar(stream=out, label="s ")
    bar._completions = [0.0, 30.0, 31.0, 32.0]  # as if three units had completed
    bar._seen = 3
    bar(Progress(done=4, total=10, failed=0, skipped=0, result=None))
    line = out.getvalue().strip()
    assert line.startswith("s [") and "4/10 units" in line and "eta" in line, line
