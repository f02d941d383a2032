"""The particle filter of De Rosario et al. (2014), composed of components by role.

:class:`ParticleFilter` (:mod:`.facade`) is what the registry and the TOML files see;
the components live in :mod:`.state` (the cloud), :mod:`.backend`, :mod:`.proposals`
(motion and range-of-motion trimming, bootstrap and fit mixture), :mod:`.likelihood`,
:mod:`.weighting` (one pass, adaptive annealing), :mod:`.resampler`, :mod:`.smoothing`
(the output stage), and :mod:`.smc` runs one frame from them.
"""

from jointbench.estimators.pf.facade import ParticleFilter
from jointbench.estimators.pf.likelihood import LIKELIHOODS, GaussianLikelihood
from jointbench.estimators.pf.state import Cloud, log_weights_ess, logsumexp
from jointbench.estimators.pf.weighting import tempering_increment
from jointbench.models.limits import SPACES as ROM_SPACES

__all__ = [
    "LIKELIHOODS",
    "ROM_SPACES",
    "Cloud",
    "GaussianLikelihood",
    "ParticleFilter",
    "log_weights_ess",
    "logsumexp",
    "tempering_increment",
]
