"""Cross-trial offset policies: calibration trials set the offsets of the scored ones.

Under ``alignment.offset = "calibration-repetition"`` or ``"static-trial"``
(:mod:`jointbench.evaluation.scoring.alignment`) every unit is run and scored as usual,
with no offset. When the study builds its tables (:func:`apply_offset_policy`, called by
``runner.build_tables`` on the units loaded from their files), the units are grouped:

* ``calibration-repetition``: by estimator, params, seed, subject and exercise; the unit
  of repetition ``calibration_repetition`` calibrates the group;
* ``static-trial``: by estimator, params, seed and subject; the unit(s) of exercise
  ``static_exercise`` calibrate the group (several: the first in plan order).

Each joint's offset is measured on the calibration unit's per-frame scores (all of its
frames, or its first ``calibration_frames``; :func:`alignment.calibration_offset`) and
removed from every other unit of its group (:func:`alignment.apply_calibration`).
Calibration units get ``role = "calibration"`` and no per-frame scores, so they appear in
``trials.csv`` only, never in a table of errors.
A scored unit whose group has no successful calibration unit fails with a message (an
uncalibrated number would be reported as calibrated otherwise).

Why at table time rather than by running calibration units first: units stay independent
pure functions (any executor, any order, ``--resume``), unit files keep the raw scores,
and changing the calibration repetition re-uses every unit already run.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from jointbench.evaluation.scoring import alignment
from jointbench.evaluation.scoring.alignment import AlignmentSettings
from jointbench.evaluation.studies.units import UnitResult

ROLES = ("scored", "calibration")


def _is_calibration(result: UnitResult, settings: AlignmentSettings) -> bool:
    if settings.offset == "calibration-repetition":
        return int(result.meta.get("repetition", 0)) == settings.calibration_repetition
    return result.meta.get("exercise", "") == settings.static_exercise


def _group(result: UnitResult, settings: AlignmentSettings) -> tuple:
    m = result.meta
    key = (m["estimator"], m.get("params", ""), int(m["seed"]), m.get("subject", ""))
    if settings.offset == "calibration-repetition":
        key += (m.get("exercise", ""),)
    return key


def apply_offset_policy(
    results: Sequence[UnitResult], settings: AlignmentSettings
) -> list[UnitResult]:
    """Unit results with each one's role set and cross-trial offsets applied.

    Parameters
    ----------
    results : sequence of UnitResult
        Every unit of a study (plan order), scored with no offset under a cross-trial
        policy.
    settings : AlignmentSettings

    Returns
    -------
    list of UnitResult
        New objects, same order. Under the other policies only ``meta["role"] =
        "scored"`` is added.
    """
    if settings.offset not in alignment.CROSS_TRIAL_POLICIES:
        return [_with_role(r, "scored") for r in results]
    calibrators: dict[tuple, UnitResult] = {}
    for r in results:
        if _is_calibration(r, settings):
            key = _group(r, settings)
            if key not in calibrators or (r.ok and not calibrators[key].ok):
                calibrators[key] = r
    out = []
    for r in results:
        if _is_calibration(r, settings):
            calibrated = _with_role(r, "calibration")
            calibrated.scores = {}  # never in a table of errors
            out.append(calibrated)
            continue
        cal = calibrators.get(_group(r, settings))
        out.append(_calibrated(r, cal, settings))
    return out


def _with_role(result: UnitResult, role: str) -> UnitResult:
    return dataclasses.replace(result, meta={**result.meta, "role": role})


def _describe(settings: AlignmentSettings) -> str:
    if settings.offset == "calibration-repetition":
        return f"calibration repetition {settings.calibration_repetition}"
    return f"static trial (exercise {settings.static_exercise!r})"


def _calibrated(
    result: UnitResult, cal: UnitResult | None, settings: AlignmentSettings
) -> UnitResult:
    scored = _with_role(result, "scored")
    if not result.ok:
        return scored
    if cal is None or not cal.ok:
        m = result.meta
        what = "no" if cal is None else "a failed"
        where = f"subject {m.get('subject', '')!r}"
        if settings.offset == "calibration-repetition":
            where += f" x exercise {m.get('exercise', '')!r}"
        scored.status = "failed"
        scored.scores = {}
        scored.meta["error"] = (
            f"CalibrationMissing: {what} {_describe(settings)} for {where} "
            f"(estimator {m['estimator']}, seed {m['seed']})"
        )
        return scored
    kind = cal.meta.get("gold_kind", "rotations")
    scores, offsets = {}, {}
    for joint, score in result.scores.items():
        if joint not in cal.scores:
            continue  # the calibration has no such joint: it cannot be calibrated
        offset = alignment.calibration_offset(
            joint, cal.scores[joint], kind, settings.calibration_frames
        )
        scores[joint] = alignment.apply_calibration(joint, score, offset)
        offsets[joint] = [float(v) for v in np.asarray(offset.angles, float)]
    scored.scores = scores
    scored.offsets = offsets
    scored.meta["calibration_trial"] = cal.meta.get("trial", "")
    return scored
