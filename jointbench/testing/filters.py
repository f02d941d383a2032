"""A reset particle filter's components on the noiseless recording, for kernel tests.

The compiled PF paths are tested against the numpy paths they replace on the components
a real filter builds at ``reset`` (proposal, weighting, fused stages, generator), not on
hand-made stand-ins: :func:`reset_components`, with :func:`pf_real_like` for the
partitioned, anatomical configuration of ``pf-real``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def pf_real_like(particles: int, fit: bool, step_scale: float) -> dict[str, Any]:
    """``ParticleFilter`` keywords like ``pf-real``'s: partitioned sampling, anatomical
    ranges, the per-point Gaussian; with ``fit``, 30% of the particles drawn around the
    geometric posture."""
    params: dict[str, Any] = {
        "particles": particles,
        "resampling": "systematic",
        "rom_space": "anatomical",
        "likelihood": "gaussian-blockdiag",
        "sampling": "partitioned",
        "step_scale": step_scale,
    }
    if fit:
        params.update(fit_fraction=0.3, fit_source="geometric", fit_spread=3.0)
    return params


def reset_components(params: dict[str, Any], frames: int) -> tuple[Any, Any, Any]:
    """``ParticleFilter(**params)`` reset on a noiseless recording of ``frames`` frames
    (the paper's noise model, seed 0): its components, the observations and calibration."""
    from jointbench.estimators.noise import NoiseModel
    from jointbench.estimators.pf import ParticleFilter
    from jointbench.testing.recordings import noiseless_recording

    obs, cal, _truth = noiseless_recording(frames)
    pf = ParticleFilter(**params)
    pf.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    return pf.components_, obs, cal
