"""Transitional re-export: the conformance recording lives in ``jointbench.testing``.

Kept only because ``test_pf_variants.py`` and ``test_ukf.py`` (owned by the estimators'
engineer, not edited in the tests change) still ``from conformance import ...``. Delete
this file when they import :mod:`jointbench.testing.recordings` instead.
"""

from jointbench.testing.recordings import (  # noqa: F401 - re-exported
    RATE_HZ,
    noiseless_recording,
    smooth_motion,
    state_error_rms,
    with_missing,
)
