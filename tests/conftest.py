"""Shared fixtures: the harness stand-ins.

Builders and stand-ins live in :mod:`jointbench.testing` (importable by any test module
and by other packages); this file only turns them into fixtures. No test module imports
another.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from jointbench.testing.processes import self_killing_registered
from jointbench.testing.standins import registered


@pytest.fixture(scope="module")
def standin_estimators() -> Iterator[None]:
    """Register the harness stand-ins (``test-still``, ``test-jitter``, ``test-broken``).

    Module scope, and only for modules that ask (``pytestmark =
    pytest.mark.usefixtures("standin_estimators")``), so that no other suite, the
    conformance suite over every registered estimator above all, sees them. Process-pool
    workers forked meanwhile see them too.
    """
    with registered():
        yield


@pytest.fixture(scope="module")
def self_killing_estimator() -> Iterator[None]:
    """Register ``test-self-killing`` (kills its worker) for the modules that ask for it."""
    with self_killing_registered():
        yield
