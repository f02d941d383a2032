"""The public conformance suite (:mod:`jointbench.testing`) on every registered estimator.

Ids are ``<estimator>-<check>``. An estimator that cannot pass a check declares it in
``expected_failures`` with the reason; the check then runs as a strict xfail, so a
declared failure that starts passing is reported too. Each estimator runs with its
defaults, as a study without ``[params]`` would build it.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable

from jointbench.estimators import registry
from jointbench.estimators.base import Estimator
from jointbench.testing import parametrize_with_checks


@parametrize_with_checks([registry.build(name) for name in registry.names()])
def test_conformance(estimator: Estimator, check: Callable[[Estimator], None]) -> None:
    check(estimator)


def test_the_package_and_its_checks_import_without_pytest() -> None:
    # A fresh interpreter: this one has pytest loaded already.
    code = (
        "import sys, jointbench.cli, jointbench.testing, jointbench.testing.checks; "
        "print('pytest' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "False"
