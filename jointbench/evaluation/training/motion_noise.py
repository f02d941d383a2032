"""Σy from motion residuals against the marker gold's joint centres (issue 15; round 2).

Placeholder for ``obs_source = "motion-markers"``: not implemented in this round, and
the option is refused with a clear error rather than silently falling back to static
frames.
"""

from __future__ import annotations

from collections.abc import Sequence

from jointbench.estimators.noise import NoiseModel
from jointbench.types.errors import TrainingError
from jointbench.types.recordings import Trial

#: The ``obs_source`` value that selects this estimate.
OBS_SOURCE = "motion-markers"


def with_motion_obs_cov(
    model: NoiseModel, cyclic_trials: Sequence[Trial], *, symmetric: bool = True
) -> NoiseModel:
    """``model`` with Σy replaced by the motion-residual estimate (not implemented yet).

    Raises
    ------
    TrainingError
        Always, in this round.
    """
    raise TrainingError(
        f"obs_source = {OBS_SOURCE!r} is not implemented yet (issue 15, round 2); "
        'use obs_source = "static"'
    )


__all__ = ["OBS_SOURCE", "with_motion_obs_cov"]
