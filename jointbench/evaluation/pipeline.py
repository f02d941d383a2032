"""A study end to end: its units and tables (:mod:`.studies`), then its report (:mod:`.reporting`).

The one place where running and rendering meet, so that neither room imports the other
upward.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from jointbench.evaluation.reporting import report
from jointbench.evaluation.studies import analysis, outdir

if TYPE_CHECKING:
    from jointbench.evaluation.studies.config import StudyConfig
    from jointbench.evaluation.studies.executors import ExecutorSettings
    from jointbench.evaluation.studies.runner import Progress, StudyOutcome


def run_study(
    config: StudyConfig,
    resume: bool = False,
    executor: ExecutorSettings | None = None,
    progress: Callable[[Progress], None] | None = None,
    render: bool = True,
    force: bool = False,
) -> StudyOutcome:
    """Run a study end to end: plan, units, tables, figures and report.

    Parameters
    ----------
    config : StudyConfig
    resume : bool
        Skip units whose files already hold a successful result.
    executor : ExecutorSettings, optional
        Overrides the config's.
    progress : callable, optional
        Called with a :class:`~.studies.runner.Progress` after each unit.
    render : bool
        Write the tables, figures and report (False: only the unit files).
    force : bool
        Take the output folder whatever it holds (see :mod:`.studies.outdir`).
    """
    # The runner (configs, estimators, readers) imported here: `jointbench report`,
    # which imports this module too, never runs a unit (issue 16: its imports are serial).
    from jointbench.evaluation.studies import runner

    # one lock over running and rendering, so no other process writes between.
    with outdir.locked(config.output.dir):
        outcome = runner.run_study(
            config, resume=resume, executor=executor, progress=progress, force=force
        )
        if render:
            report.write_study(outcome.out_dir, config, outcome.tables, outcome.specs)
            outdir.record_tables(outcome.out_dir, analysis.STUDY_TABLE_FILES)
    return outcome


def report_folder(out_dir: Path) -> Path:
    """Re-render a study folder: recompute its derived tables from the saved ones, then
    draw the figures and write ``report.md`` (what ``jointbench report DIR`` runs).

    Returns
    -------
    Path
        The report written.

    Raises
    ------
    jointbench.evaluation.studies.analysis.StudyFolderError
        The folder lacks a saved table or one does not parse.
    """
    # The analysis and the figures pipelined (:func:`.reporting.report.render_folder`).
    return report.render_folder(Path(out_dir))
