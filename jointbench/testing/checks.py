"""The estimator conformance checks: the contract every estimator, built-in or not, keeps.

Each check takes an estimator instance and raises ``AssertionError`` (with a message)
when the estimator breaks the contract; it never modifies the instance it is given (it
works on copies built from ``get_params()``). The checks run on
:func:`jointbench.testing.recordings.noiseless_recording`, whose true states are known.

Checks (:data:`CHECKS`, in this order):

``defaults-do-no-work``
    The class builds with no arguments, creates no run state, stores its defaults and
    accepts them.
``same-seed-same-result``
    Two runs with the same seed give the same states and diagnostics.
``estimate-schema``
    Every :class:`~jointbench.types.contract.Estimate` has the contract's shapes and
    types, and the same diagnostics keys at every frame.
``finite-on-complete-frames``
    Every frame with every point tracked gives a valid, complete, finite state.
``some-joints-missing``
    Frames with some points lost are ``partial``, and the estimator recovers after.
``all-joints-missing``
    Frames with every point lost are ``partial``; after them the estimate is valid again
    and back near the truth.
``model-not-mutated``
    A run leaves the calibration, the skeleton and the observations as they were.
``config-round-trip``
    The estimator's TOML config parses back to the same hyperparameters and text (the
    estimator must be registered, see :func:`jointbench.estimators.registry.register`).
``reset-twice-equals-once``
    Running the same object twice with the same seed gives the same states.
``noiseless-recovery``
    On noiseless data, the RMS state error is within the class's ``recovery_tolerance``.
``online-declaration``
    The class's ``online`` flag says the truth. Streamed estimates are never changed
    afterwards. An online estimator revises nothing (``stream`` gives what ``run``
    returns). An offline one (``online = False``, a smoother) revises frames with new
    :class:`~jointbench.types.contract.Estimate` objects that keep the streamed schema
    (diagnostics keys, interval joints and shape), ``run`` returns them, and at least one
    state differs from the streamed one.

The hyperparameters that only set the cost (:data:`COST_CAPS`) are capped in every check
but ``noiseless-recovery``, which runs the estimator exactly as given.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from collections.abc import Callable

import numpy as np

from jointbench.estimators import registry
from jointbench.estimators.base import Estimate, Estimator, run, stream
from jointbench.estimators.noise import NoiseModel
from jointbench.evaluation.scoring.score import interval_map
from jointbench.models.calibration import Calibration
from jointbench.models.skeleton import N_DOF
from jointbench.testing.recordings import noiseless_recording, state_error_rms, with_missing
from jointbench.types.contract import Observations, Trajectory

#: Frames in the checks' recording (1.5 s at 30 Hz): enough for a gap and a recovery.
N_FRAMES = 45

#: Hyperparameters that set an estimator's cost and not its meaning, and their cap in the
#: checks (a particle filter with 256 particles still keeps the contract).
COST_CAPS: dict[str, int] = {"particles": 256}


def _recording() -> tuple[Observations, Calibration, np.ndarray]:
    # Made afresh for every check: a check that mutates it cannot spoil the next one.
    return noiseless_recording(N_FRAMES)


def _clone(estimator: Estimator, cheap: bool = True) -> Estimator:
    """A new, unrun instance with the same hyperparameters (costly ones capped if ``cheap``)."""
    params = estimator.get_params()
    if cheap:
        for key, cap in COST_CAPS.items():
            if key in params and isinstance(params[key], int) and params[key] > cap:
                params[key] = cap
    return type(estimator)(**params)


def _run(estimator: Estimator, obs: Observations, cal: Calibration, seed: int = 0) -> Trajectory:
    return run(estimator, obs, cal, NoiseModel.paper(), np.random.default_rng(seed))


def check_defaults_do_no_work(estimator: Estimator) -> None:
    """The class builds with no arguments, with no run state, and accepts its defaults."""
    cls = type(estimator)
    est = cls()
    assert dataclasses.is_dataclass(est), f"{cls.__name__} is not a dataclass"
    assert isinstance(cls.name, str) and cls.name, f"{cls.__name__} has no registry name"
    run_state = [k for k in vars(est) if k.endswith("_") and not k.startswith("__")]
    assert run_state == [], f"construction created run state {run_state}"
    defaults = {
        f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
        for f in dataclasses.fields(cls)
        if f.init
    }
    assert est.get_params() == defaults, "get_params() differs from the declared defaults"
    est.check_params()


def check_same_seed_same_result(estimator: Estimator) -> None:
    """Two fresh runs with the same seed give identical states and diagnostics."""
    obs, cal, _ = _recording()
    a = _run(_clone(estimator), obs, cal, seed=7)
    b = _run(_clone(estimator), obs, cal, seed=7)
    np.testing.assert_array_equal(a.states, b.states, err_msg="states differ under one seed")
    assert a.diagnostics.keys() == b.diagnostics.keys()
    for k in a.diagnostics:
        np.testing.assert_array_equal(a.diagnostics[k], b.diagnostics[k], err_msg=k)


def check_estimate_schema(estimator: Estimator) -> None:
    """Estimates have the contract's shapes and types, with stable diagnostics keys."""
    obs, cal, _ = _recording()
    est = _clone(estimator)
    est.reset(cal.skeleton, cal, NoiseModel.paper(), np.random.default_rng(0))
    keys = None
    for frame in list(obs.frames())[:5]:
        e = est.step(frame)
        assert isinstance(e, Estimate), f"step returned {type(e).__name__}, not Estimate"
        assert e.state.shape == (N_DOF,)
        assert e.covariance is None or e.covariance.shape == (N_DOF, N_DOF)
        assert isinstance(e.valid, bool) and isinstance(e.partial, bool)
        assert all(isinstance(v, float | int | bool | np.number) for v in e.diagnostics.values())
        keys = keys or set(e.diagnostics)
        assert set(e.diagnostics) == keys, "diagnostics keys must not change between frames"
    traj = _run(_clone(estimator), obs, cal)
    assert traj.states.shape == (len(obs), N_DOF)
    assert traj.time.shape == (len(obs),)
    assert set(traj.diagnostics) == keys


def check_finite_on_complete_frames(estimator: Estimator) -> None:
    """Complete frames give valid, non-partial, finite states."""
    obs, cal, _ = _recording()
    traj = _run(_clone(estimator), obs, cal)
    assert traj.valid.all(), "a complete frame gave an invalid estimate"
    assert not traj.partial.any(), "a complete frame gave a partial estimate"
    assert np.all(np.isfinite(traj.states))


def check_some_joints_missing(estimator: Estimator) -> None:
    """Frames missing some points are partial; the estimator recovers when they return."""
    obs, cal, _ = _recording()
    # Left arm and right foot lost for a third of the recording.
    gap = slice(10, 25)
    holed = with_missing(obs, gap, [3, 4, 5, 8])
    traj = _run(_clone(estimator), holed, cal)
    assert traj.partial[gap].all(), "frames with missing points must be partial"
    assert not traj.partial[:10].any()
    assert np.all(np.isfinite(traj.states[traj.valid]))
    assert traj.valid[25:].all(), "the estimator must recover when the joints come back"


def check_all_joints_missing(estimator: Estimator) -> None:
    """Frames missing every point are partial; after them the estimate is back near truth."""
    obs, cal, truth = _recording()
    gap = slice(10, 20)
    holed = with_missing(obs, gap, None)
    traj = _run(_clone(estimator), holed, cal)
    assert len(traj) == len(obs)
    assert traj.partial[gap].all(), "frames with no points must be partial"
    assert traj.valid[20:].all()
    assert np.all(np.isfinite(traj.states[20:]))
    # After the gap, the estimate is back near the truth (recovery, not only survival).
    late = state_error_rms(traj.states[-5:], truth[-5:])
    bound = 3 * type(estimator).recovery_tolerance + np.deg2rad(2)
    assert late < bound, f"RMS error {np.rad2deg(late):.2f} deg after the gap"


def check_model_not_mutated(estimator: Estimator) -> None:
    """A run leaves the calibration, its skeleton and the observations unchanged."""
    obs, cal, _ = _recording()
    before = copy.deepcopy(cal)
    obs_before = copy.deepcopy(obs)
    _run(_clone(estimator), obs, cal)
    assert cal.skeleton == before.skeleton, "the run changed the skeleton"
    np.testing.assert_array_equal(cal.skeleton.bone_vectors, before.skeleton.bone_vectors)
    np.testing.assert_array_equal(cal.theta0, before.theta0)
    np.testing.assert_array_equal(obs.points, obs_before.points)


def check_config_round_trip(estimator: Estimator) -> None:
    """The TOML config parses back to the same hyperparameters and the same text."""
    name = type(estimator).name
    est = _clone(estimator)
    text = registry.to_config(est, label=f"{name}-copy")
    parsed_name, label, params = registry.parse_config(tomllib.loads(text), "round-trip")
    assert (parsed_name, label) == (name, f"{name}-copy")
    again = registry.build(parsed_name, params)
    assert type(again) is type(est), f"registry name {name!r} builds {type(again).__name__}"
    assert again.get_params() == est.get_params()
    assert registry.to_config(again, label=label) == text


def check_reset_twice_equals_once(estimator: Estimator) -> None:
    """The same object run twice with one seed gives the same states: reset clears all."""
    obs, cal, _ = _recording()
    est = _clone(estimator)
    first = _run(est, obs, cal, seed=3)
    second = _run(est, obs, cal, seed=3)
    np.testing.assert_array_equal(first.states, second.states, err_msg="run state leaked")


def check_noiseless_recovery(estimator: Estimator) -> None:
    """On noiseless data the RMS state error is within the class's ``recovery_tolerance``."""
    obs, cal, truth = _recording()
    est = _clone(estimator, cheap=False)
    traj = _run(est, obs, cal)
    err = state_error_rms(traj.states, truth)
    assert err <= est.recovery_tolerance, (
        f"{est.name}: RMS state error {np.rad2deg(err):.2f} deg > tolerance "
        f"{np.rad2deg(est.recovery_tolerance):.2f} deg"
    )


def _snapshot(e: Estimate) -> tuple[np.ndarray, ...]:
    arrays = (e.state, e.covariance, e.intervals)
    return tuple(np.array(a, copy=True) for a in arrays if a is not None)


def check_online_declaration(estimator: Estimator) -> None:
    """``online`` is the truth: offline estimators revise with new objects, online ones never."""
    obs, cal, _ = _recording()
    est = _clone(estimator)
    imap = interval_map(("r_hip", "r_knee"))
    streamed, snapshots = [], []
    frames = stream(est, obs.frames(), cal, NoiseModel.paper(), np.random.default_rng(5), imap)
    for e in frames:
        streamed.append(e)
        snapshots.append(_snapshot(e))  # as yielded, before any later frame
    revised = dict(est.revisions())
    for t, (e, before) in enumerate(zip(streamed, snapshots, strict=True)):
        for a, b in zip(_snapshot(e), before, strict=True):
            np.testing.assert_array_equal(a, b, err_msg=f"streamed estimate {t} was changed later")
    name = type(est).name
    if est.is_online:
        assert revised == {}, (
            f"{name} is online (is_online) but revises {len(revised)} frames after streaming "
            "them; declare online = False (or is_online False)"
        )
        return
    assert revised, f"{name} is offline (is_online False) but revises no frame"
    assert set(revised) <= set(range(len(obs))), "revisions name frames outside the recording"
    changed = 0
    for t, r in revised.items():
        s = streamed[t]
        assert isinstance(r, Estimate) and r is not s, f"frame {t}: revise with a new Estimate"
        assert r.state.shape == (N_DOF,), f"frame {t}: revised state of shape {r.state.shape}"
        assert not r.valid or np.all(np.isfinite(r.state)), f"frame {t}: valid but not finite"
        assert set(r.diagnostics) == set(s.diagnostics), f"frame {t}: diagnostics keys changed"
        assert r.interval_joints == s.interval_joints, f"frame {t}: interval joints changed"
        if s.intervals is not None:
            assert r.intervals is not None and r.intervals.shape == s.intervals.shape, (
                f"frame {t}: the revision dropped or reshaped the intervals"
            )
        changed += not np.array_equal(r.state, s.state)
    assert changed > 0, f"{name} is offline but no revised state differs from the streamed one"
    traj = run(_clone(estimator), obs, cal, NoiseModel.paper(), np.random.default_rng(5), imap)
    for t, r in revised.items():
        np.testing.assert_array_equal(traj.states[t], r.state, err_msg=f"run ignores frame {t}")


#: Every check by its name (the ids' second half), in the order they run.
CHECKS: dict[str, Callable[[Estimator], None]] = {
    "defaults-do-no-work": check_defaults_do_no_work,
    "same-seed-same-result": check_same_seed_same_result,
    "estimate-schema": check_estimate_schema,
    "finite-on-complete-frames": check_finite_on_complete_frames,
    "some-joints-missing": check_some_joints_missing,
    "all-joints-missing": check_all_joints_missing,
    "model-not-mutated": check_model_not_mutated,
    "config-round-trip": check_config_round_trip,
    "reset-twice-equals-once": check_reset_twice_equals_once,
    "noiseless-recovery": check_noiseless_recovery,
    "online-declaration": check_online_declaration,
}


def estimator_checks(
    estimator: Estimator,
) -> list[tuple[str, Callable[[Estimator], None], str | None]]:
    """The checks for ``estimator``: ``(name, check, expected failure reason or None)``.

    Parameters
    ----------
    estimator : Estimator
        An instance; its class's ``expected_failures`` maps check names to reasons.

    Raises
    ------
    ValueError
        When ``expected_failures`` names a check that does not exist (a typo would
        otherwise silently un-declare the failure).
    """
    declared = dict(type(estimator).expected_failures)
    unknown = sorted(set(declared) - set(CHECKS))
    if unknown:
        raise ValueError(
            f"{type(estimator).__name__}.expected_failures names unknown checks {unknown}; "
            f"known: {', '.join(CHECKS)}"
        )
    return [(name, check, declared.get(name)) for name, check in CHECKS.items()]
