"""One conformance suite, run on every registered estimator (ids ``<estimator>-<check>``).

An estimator that cannot pass a check declares it in ``expected_failures`` with the
reason; the check then runs as a strict xfail, so a declared failure that starts passing
is reported too.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib

import numpy as np
import pytest
from conformance import noiseless_recording, state_error_rms, with_missing

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Estimator, run
from jointbench.estimators.noise import NoiseModel
from jointbench.models.skeleton import N_DOF

CHECKS = (
    "defaults-do-no-work",
    "same-seed-same-result",
    "estimate-schema",
    "finite-on-complete-frames",
    "some-joints-missing",
    "all-joints-missing",
    "model-not-mutated",
    "config-round-trip",
    "reset-twice-equals-once",
    "noiseless-recovery",
)
N_FRAMES = 45


@pytest.fixture(scope="module")
def recording():
    return noiseless_recording(N_FRAMES)


def _small(name: str) -> Estimator:
    """The estimator with defaults, kept cheap where a hyperparameter sets the cost."""
    cls = registry.get(name)
    fields = registry.allowed_params(cls)
    params = {"particles": 256} if "particles" in fields else {}
    return registry.build(name, params)


def _run(est: Estimator, obs, cal, seed: int = 0):
    return run(est, obs, cal, NoiseModel.paper(), np.random.default_rng(seed))


def _cases():
    for name in registry.names():
        declared = registry.get(name).expected_failures
        for check in CHECKS:
            marks = []
            if check in declared:
                marks.append(pytest.mark.xfail(reason=declared[check], strict=True))
            yield pytest.param(name, check, id=f"{name}-{check}", marks=marks)


@pytest.mark.parametrize(("name", "check"), list(_cases()))
def test_conformance(name: str, check: str, recording) -> None:
    obs, cal, truth = recording
    CHECK_FUNCTIONS[check](name, obs, cal, truth)


def check_defaults_do_no_work(name, obs, cal, truth) -> None:
    cls = registry.get(name)
    est = cls()
    assert dataclasses.is_dataclass(est)
    assert est.name == name
    run_state = [k for k in vars(est) if k.endswith("_") and not k.startswith("__")]
    assert run_state == [], f"construction created run state {run_state}"
    defaults = {
        f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        for f in dataclasses.fields(cls)
        if f.init
    }
    assert est.get_params() == defaults
    est.check_params()


def check_same_seed_same_result(name, obs, cal, truth) -> None:
    a = _run(_small(name), obs, cal, seed=7)
    b = _run(_small(name), obs, cal, seed=7)
    np.testing.assert_array_equal(a.states, b.states)
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k])


def check_estimate_schema(name, obs, cal, truth) -> None:
    est = _small(name)
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    keys = None
    for frame in list(obs.frames())[:5]:
        e = est.step(frame)
        assert isinstance(e, Estimate)
        assert e.state.shape == (N_DOF,)
        assert e.covariance is None or e.covariance.shape == (N_DOF, N_DOF)
        assert isinstance(e.valid, bool) and isinstance(e.partial, bool)
        assert all(isinstance(v, float | int | bool | np.number) for v in e.diagnostics.values())
        keys = keys or set(e.diagnostics)
        assert set(e.diagnostics) == keys, "diagnostics keys must not change between frames"
    traj = _run(_small(name), obs, cal)
    assert traj.states.shape == (len(obs), N_DOF)
    assert traj.time.shape == (len(obs),)
    assert set(traj.diagnostics) == keys


def check_finite_on_complete_frames(name, obs, cal, truth) -> None:
    traj = _run(_small(name), obs, cal)
    assert traj.valid.all()
    assert not traj.partial.any()
    assert np.all(np.isfinite(traj.states))


def check_some_joints_missing(name, obs, cal, truth) -> None:
    # Left arm and right foot lost for a third of the recording.
    gap = slice(10, 25)
    holed = with_missing(obs, gap, [3, 4, 5, 8])
    traj = _run(_small(name), holed, cal)
    assert traj.partial[gap].all()
    assert not traj.partial[:10].any()
    assert np.all(np.isfinite(traj.states[traj.valid]))
    assert traj.valid[25:].all(), "the estimator must recover when the joints come back"


def check_all_joints_missing(name, obs, cal, truth) -> None:
    gap = slice(10, 20)
    holed = with_missing(obs, gap, None)
    traj = _run(_small(name), holed, cal)
    assert len(traj) == len(obs)
    assert traj.partial[gap].all()
    assert traj.valid[20:].all()
    assert np.all(np.isfinite(traj.states[20:]))
    # After the gap, the estimate is back near the truth (recovery, not only survival).
    late = state_error_rms(traj.states[-5:], truth[-5:])
    assert late < 3 * registry.get(name).recovery_tolerance + np.deg2rad(2)


def check_model_not_mutated(name, obs, cal, truth) -> None:
    before = copy.deepcopy(cal)
    obs_before = copy.deepcopy(obs)
    _run(_small(name), obs, cal)
    assert cal.skeleton == before.skeleton
    np.testing.assert_array_equal(cal.skeleton.bone_vectors, before.skeleton.bone_vectors)
    np.testing.assert_array_equal(cal.theta0, before.theta0)
    np.testing.assert_array_equal(obs.points, obs_before.points)


def check_config_round_trip(name, obs, cal, truth) -> None:
    est = _small(name)
    text = registry.to_config(est, label=f"{name}-copy")
    parsed_name, label, params = registry.parse_config(tomllib.loads(text), "round-trip")
    assert (parsed_name, label) == (name, f"{name}-copy")
    again = registry.build(parsed_name, params)
    assert again.get_params() == est.get_params()
    assert registry.to_config(again, label=label) == text


def check_reset_twice_equals_once(name, obs, cal, truth) -> None:
    est = _small(name)
    first = _run(est, obs, cal, seed=3)
    second = _run(est, obs, cal, seed=3)  # same object: reset must clear all run state
    np.testing.assert_array_equal(first.states, second.states)


def check_noiseless_recovery(name, obs, cal, truth) -> None:
    est = registry.build(name)
    traj = _run(est, obs, cal)
    err = state_error_rms(traj.states, truth)
    assert err <= est.recovery_tolerance, (
        f"{name}: RMS state error {np.rad2deg(err):.2f} deg > tolerance "
        f"{np.rad2deg(est.recovery_tolerance):.2f} deg"
    )


CHECK_FUNCTIONS = {c: globals()["check_" + c.replace("-", "_")] for c in CHECKS}
