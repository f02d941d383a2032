"""``parametrize_with_checks``: the conformance checks as pytest cases, as in scikit-learn.

pytest is imported inside the function only, so importing :mod:`jointbench.testing`
(and the rest of the package) never needs it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from jointbench.estimators.base import Estimator
from jointbench.testing.checks import estimator_checks


def estimator_id(estimator: Estimator) -> str:
    """The first half of a case id: the registry name, with the non-default hyperparameters.

    ``"pf"`` for ``ParticleFilter()``, ``"pf(particles=64)"`` for
    ``ParticleFilter(particles=64)``; the class name when the class has no registry name.
    """
    cls = type(estimator)
    try:
        defaults = cls().get_params()
    except Exception:  # noqa: BLE001 - no defaults: defaults-do-no-work reports it, not the id
        defaults = {}
    changed = [f"{k}={v!r}" for k, v in estimator.get_params().items() if defaults.get(k) != v]
    base = cls.name or cls.__name__
    return f"{base}({','.join(changed)})" if changed else base


def parametrize_with_checks(estimators: Iterable[Estimator]) -> Callable[[Any], Any]:
    """A pytest decorator running every conformance check on every estimator.

    The decorated test takes two arguments, ``estimator`` and ``check``, and calls
    ``check(estimator)``. Case ids are ``"<estimator>-<check>"`` (for instance
    ``"pf-noiseless-recovery"``). A check named in the estimator class's
    ``expected_failures`` (``{check name: reason}``) runs as a strict xfail: it must
    fail, and a declared failure that starts passing is reported as an error.

    Parameters
    ----------
    estimators : iterable of Estimator
        Instances, as a study would build them; the checks run on copies built from
        their ``get_params()``, so the instances are never run or modified.

    Returns
    -------
    callable
        ``pytest.mark.parametrize(("estimator", "check"), ...)``.

    Raises
    ------
    ValueError
        When an ``expected_failures`` key is not a check name, or two estimators would
        get the same ids (same class and hyperparameters).

    Examples
    --------
    In a test module of your own package, after registering your estimator::

        from jointbench.testing import parametrize_with_checks

        @parametrize_with_checks([MyEstimator()])
        def test_my_estimator(estimator, check):
            check(estimator)
    """
    import pytest  # test-support only: the package itself never needs pytest

    cases = []
    seen: set[str] = set()
    for estimator in estimators:
        prefix = estimator_id(estimator)
        if prefix in seen:
            raise ValueError(f"two estimators have the id {prefix!r}")
        seen.add(prefix)
        for name, check, reason in estimator_checks(estimator):
            marks = [] if reason is None else [pytest.mark.xfail(reason=reason, strict=True)]
            cases.append(pytest.param(estimator, check, id=f"{prefix}-{name}", marks=marks))
    return pytest.mark.parametrize(("estimator", "check"), cases)
