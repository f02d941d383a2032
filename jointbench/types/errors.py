"""The one error hierarchy: every error that means "bad input" derives from one base.

:class:`JointbenchError` is the base; the command line catches it once and reports its
message in one line (exit code 2). Each subclass names what was bad. They all are also
:class:`ValueError`, as they were before the hierarchy existed, so that code and tests
catching ``ValueError`` keep working.

The classes live here, in the lowest layer, so that every layer can raise them; the
modules that used to define them import them from here (``from
jointbench.estimators.registry import ConfigError`` still works).
"""

from __future__ import annotations


class JointbenchError(Exception):
    """Bad input to jointbench: the message says what, where and what is allowed.

    Subclasses name the kind. The CLI reports any of them as one line and exits 2.
    """


class ConfigError(JointbenchError, ValueError):
    """A config file or value is invalid; the message names the file, key and what is allowed."""


class UnknownNameError(ConfigError):
    """A sub-algorithm name is not registered; the message lists the valid ones."""


class NoiseModelError(JointbenchError, ValueError):
    """A noise model or its file is not valid; the message says where and why."""


class RecordingError(JointbenchError, ValueError):
    """A recording is malformed; the message names the file and what is wrong."""


class SensorMappingError(JointbenchError, ValueError):
    """A sensor layout does not map onto the model; the message names the layout."""


class CalibrationError(JointbenchError, ValueError):
    """The static frames cannot calibrate; the message says what is missing."""


class FittingError(JointbenchError, ValueError):
    """A fitting input is malformed; the message names the argument."""


class RangeOfMotionError(JointbenchError, ValueError):
    """A range of motion, or a request to one, is invalid (the message names what)."""


class SyntheticError(JointbenchError, ValueError):
    """A synthetic-trial parameter is out of range; the message names it."""


class TrainingError(JointbenchError, ValueError):
    """The recordings cannot train a noise model; the message says why."""


class ScoringError(JointbenchError, ValueError):
    """A trial cannot be scored as configured; the message says why."""


class ReportError(JointbenchError, ValueError):
    """A folder does not hold a study's saved tables; the message says what is missing."""


class BenchmarkError(JointbenchError, ValueError):
    """Bad benchmark options; the message names the option and what is allowed."""
