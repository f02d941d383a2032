"""From unit results to the study's long-form tables.

``frames``: one row per unit × joint × component × frame, with provenance columns
(trial, subject, exercise, estimator, family, params, seed), the joint's ``side`` and
anatomical ``joint`` name, ``frame`` (index on the sensor time base), ``time`` (s),
``scored`` and ``estimate``, ``gold``, ``error``, ``lower``, ``upper`` in **degrees**.

- ``scored = true``: a joint the gold standard scores. For ``component = module`` the
  error is ``|ε|`` and estimate and gold are empty.
- ``scored = false``: an estimated joint the gold standard does not score (no such
  joint in the gold, or not in ``scoring.joints``): estimate-only rows of flexion,
  abduction and rotation, with ``gold``, ``error``, ``lower`` and ``upper`` empty.
  Every statistic reads the table through :func:`scored_frames`, which drops them.

Estimated and gold angles are wrapped into the 360° window centred on the middle of the
joint's range of motion (:func:`jointbench.models.limits.wrap_to_range`), so a knee or an
elbow flexed past 180° does not jump to -180°; an interval moves with its estimate.
Errors are the shortest differences computed at scoring, untouched here.
Failed units and calibration units (``role = "calibration"``) contribute no rows.

``trials``: one row per unit (trial × estimator × params × seed) with its status, error,
lag, offsets, frame counts, run time and mean diagnostics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from jointbench.evaluation.scoring import metrics
from jointbench.evaluation.tables import Table
from jointbench.models import limits

if TYPE_CHECKING:
    from jointbench.evaluation.studies.units import UnitResult

IDENTITY_COLUMNS = ("trial", "subject", "exercise", "estimator", "family", "params", "seed")


def _joint_rows(
    result: UnitResult,
    joint: str,
    components: Sequence[str],
    scored: bool,
    estimate: np.ndarray,
    gold: np.ndarray,
    error: np.ndarray,
    bounds: np.ndarray,
) -> Table:
    """Rows of one joint of one unit, component-major (all frames of flexion, then ...).

    ``estimate``, ``gold``, ``error`` have shape (T, C) and ``bounds`` (T, C, 2), radians,
    C = ``len(components)``.
    """
    t = len(result.time)
    side, kind = metrics.joint_kind(joint)
    n_comp = len(components)
    n = t * n_comp
    cols = {name: np.full(n, result.meta[name], dtype=object) for name in IDENTITY_COLUMNS}
    cols["seed"] = np.full(n, int(result.meta["seed"]), dtype=np.int64)
    cols["side"] = np.full(n, side, dtype=object)
    cols["joint"] = np.full(n, kind, dtype=object)
    cols["component"] = np.repeat(np.array(components, dtype=object), t)
    cols["frame"] = np.tile(np.arange(t, dtype=np.int64), n_comp)
    cols["time"] = np.tile(result.time, n_comp)
    cols["scored"] = np.full(n, scored, dtype=bool)
    cols["estimate"] = np.rad2deg(estimate.T.ravel())
    cols["gold"] = np.rad2deg(gold.T.ravel())
    cols["error"] = np.rad2deg(error.T.ravel())
    cols["lower"] = np.rad2deg(bounds[..., 0].T.ravel())
    cols["upper"] = np.rad2deg(bounds[..., 1].T.ravel())
    return Table(cols)


def _wrapped(kind: str, estimate: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(estimate, bounds) in the joint's anatomical window, bounds moved with the estimate.

    ``estimate`` (T, 3) and ``bounds`` (T, 3, 2), radians. The bounds get the estimate's
    own shift (a multiple of 2π), so an interval stays an interval around its estimate;
    where the estimate is missing they are left as they are.
    """
    wrapped = limits.wrap_to_range(kind, estimate)
    shift = np.nan_to_num(wrapped - estimate, nan=0.0)
    return wrapped, bounds + shift[..., None]


def unit_frames(result: UnitResult) -> Table:
    """The per-frame rows of one unit (empty for a failed unit): see the module doc.

    Scored joints first, in scoring order, then the estimate-only rows of every other
    joint of :data:`metrics.SCORABLE_JOINTS`, in that table's order.
    """
    # No scores, no rows: a failed unit, and a calibration unit (its scores are cleared:
    # it sets the others' offsets and is in no table but trials.csv).
    if not result.ok or not result.scores or result.meta.get("role") == "calibration":
        return Table()
    t = len(result.time)
    n_comp = len(metrics.ERROR_COMPONENTS)
    parts = []
    for joint, score in result.scores.items():
        _side, kind = metrics.joint_kind(joint)
        # The estimator's interval of each angle (NaN: none reported, and for the module).
        bounds = np.full((t, n_comp, 2), np.nan)
        if joint in result.intervals:
            bounds[:, :3] = result.intervals[joint]
        estimate, bounds[:, :3] = _wrapped(kind, np.asarray(score.estimate, float), bounds[:, :3])
        gold = limits.wrap_to_range(kind, np.asarray(score.gold, float))
        parts.append(
            _joint_rows(
                result,
                joint,
                metrics.ERROR_COMPONENTS,
                True,
                np.column_stack([estimate, np.full(t, np.nan)]),
                np.column_stack([gold, np.full(t, np.nan)]),
                np.asarray(score.error, float),
                bounds,
            )
        )
    states = np.asarray(result.states, float)
    if states.shape[0] == t:  # a unit file always has one state per frame
        n3 = len(metrics.COMPONENTS)
        for joint in metrics.SCORABLE_JOINTS:
            if joint in result.scores:
                continue
            _side, kind = metrics.joint_kind(joint)
            angles = metrics.estimated_angles(states, joint)
            missing = np.full((t, n3), np.nan)
            parts.append(
                _joint_rows(
                    result,
                    joint,
                    metrics.COMPONENTS,
                    False,
                    limits.wrap_to_range(kind, angles),
                    missing,
                    missing,
                    np.full((t, n3, 2), np.nan),
                )
            )
    return Table.concat(parts)


FRAME_COLUMNS = (
    *IDENTITY_COLUMNS,
    "side",
    "joint",
    "component",
    "frame",
    "time",
    "scored",
    "estimate",
    "gold",
    "error",
    "lower",
    "upper",
)


def frames_table(results: Sequence[UnitResult]) -> Table:
    """The long-form per-frame table of a study, units in the given order.

    Scored and estimate-only rows alike (column ``scored``): what ``frames.csv`` holds.
    Statistics take :func:`scored_frames` of it.
    """
    table = Table.concat([unit_frames(r) for r in results])
    if len(table.columns) == 0:  # no unit succeeded: the schema, no rows
        numeric = {"seed": np.int64, "frame": np.int64, "scored": bool}
        return Table(
            {
                c: np.zeros(0, numeric.get(c, float))
                if c in numeric or c in ("time", "estimate", "gold", "error", "lower", "upper")
                else np.zeros(0, object)
                for c in FRAME_COLUMNS
            }
        )
    return table


def scored_frames(frames: Table) -> Table:
    """The rows of a per-frame table that statistics may see: ``scored`` ones only.

    The one filter between ``frames.csv`` (which also holds estimate-only rows of joints
    the gold standard does not score) and every statistic, table and figure computed from
    it. A table without the column (written before it existed) is all scored.

    Parameters
    ----------
    frames : Table
        A per-frame table (:func:`frames_table`, or ``frames.csv`` read back).

    Returns
    -------
    Table
        The same columns, estimate-only rows dropped (the input itself if none).
    """
    if "scored" not in frames.columns or len(frames) == 0:
        return frames
    scored = np.asarray(frames["scored"])
    if scored.dtype.kind != "b":
        raise ValueError(
            f"frames table: column 'scored' must be true/false, got values like {scored[:1]}"
        )
    return frames if scored.all() else frames.take(scored)


def trials_table(results: Sequence[UnitResult]) -> Table:
    """One row per unit: status, error, lag and offset applied, counts, timing, diagnostics."""
    joints = list(dict.fromkeys(j for r in results for j in r.offsets))
    diag_keys = sorted({k for r in results for k in r.diagnostics_mean})
    cols: dict[str, list] = {
        k: []
        for k in [
            "unit",
            "trial",
            "subject",
            "exercise",
            "repetition",
            "exercise_side",
            "estimator",
            "family",
            "params",
            "seed",
            "status",
            "role",  # "calibration" (sets offsets, in no table) or "scored"
            "error",
            "gold_kind",
            "gold_convention",  # the angle convention the gold standard declared
            "lag_s",
            "lag_corr",
            "warnings",  # lag at the window's edge, low correlation
            *[f"offset_{j}_{c}_deg" for j in joints for c in metrics.COMPONENTS],
            "n_frames",
            "n_valid",
            "n_partial",
            "run_s",
            "frames_per_s",
            *[f"diag_{k}_mean" for k in diag_keys],
        ]
    }
    for r in results:
        m = r.meta
        run_s = float(m.get("run_s", np.nan))
        n_frames = int(m.get("n_frames", 0))
        row = {
            "unit": r.unit_id,
            "trial": m["trial"],
            "subject": m.get("subject", ""),
            "exercise": m.get("exercise", ""),
            "repetition": m.get("repetition", 0),
            "exercise_side": m.get("exercise_side", ""),
            "estimator": m["estimator"],
            "family": m["family"],
            "params": m["params"],
            "seed": int(m["seed"]),
            "status": r.status,
            "role": m.get("role", "scored"),
            "error": m.get("error", ""),
            "gold_kind": m.get("gold_kind", ""),
            "gold_convention": m.get("gold_convention", ""),
            "lag_s": float(m.get("lag_s", np.nan)),
            "lag_corr": float(m.get("lag_corr", np.nan)),
            "warnings": m.get("warnings", ""),
            "n_frames": n_frames,
            "n_valid": int(m.get("n_valid", 0)),
            "n_partial": int(m.get("n_partial", 0)),
            "run_s": run_s,
            "frames_per_s": n_frames / run_s if run_s > 0 else np.nan,
        }
        for j in joints:
            off = r.offsets.get(j, [np.nan] * 3)
            for c, v in zip(metrics.COMPONENTS, off, strict=True):
                row[f"offset_{j}_{c}_deg"] = float(np.rad2deg(v))
        for k in diag_keys:
            row[f"diag_{k}_mean"] = float(r.diagnostics_mean.get(k, np.nan))
        for k, v in row.items():
            cols[k].append(v)
    table = Table({k: np.array(v, dtype=object) if k in _TEXT else v for k, v in cols.items()})
    return table


_TEXT = (
    "unit",
    "trial",
    "subject",
    "exercise",
    "exercise_side",
    "estimator",
    "family",
    "params",
    "status",
    "role",
    "error",
    "gold_kind",
    "gold_convention",
    "warnings",
)


DIAGNOSTIC_COLUMNS = ("trial", "estimator", "params", "seed", "frame", "time", "key", "value")


def unit_diagnostics(result: UnitResult) -> Table:
    """The per-frame numeric diagnostics of one unit, long form (empty if it has none).

    Returns
    -------
    Table
        Columns :data:`DIAGNOSTIC_COLUMNS`, one row per diagnostic key × frame, keys in
        sorted order, frames in order. Non-numeric diagnostics and any whose length is not
        the unit's frame count are left out.
    """
    if not result.ok:
        return Table()
    t = len(result.time)
    keys = [
        k
        for k in sorted(result.diagnostics)
        if np.asarray(result.diagnostics[k]).dtype.kind in "fiub"
        and np.asarray(result.diagnostics[k]).shape == (t,)
    ]
    if not keys or t == 0:
        return Table()
    n = t * len(keys)
    m = result.meta
    return Table(
        {
            "trial": np.full(n, m["trial"], dtype=object),
            "estimator": np.full(n, m["estimator"], dtype=object),
            "params": np.full(n, m["params"], dtype=object),
            "seed": np.full(n, int(m["seed"]), dtype=np.int64),
            "frame": np.tile(np.arange(t, dtype=np.int64), len(keys)),
            "time": np.tile(np.asarray(result.time, float), len(keys)),
            "key": np.repeat(np.array(keys, dtype=object), t),
            "value": np.concatenate([np.asarray(result.diagnostics[k], float) for k in keys]),
        }
    )


def diagnostics_table(results: Sequence[UnitResult]) -> Table:
    """Per-frame diagnostics of a study, long form, units in the given order.

    Columns :data:`DIAGNOSTIC_COLUMNS`; failed units and units without numeric
    diagnostics contribute no rows (an empty table keeps the columns).
    """
    table = Table.concat([unit_diagnostics(r) for r in results])
    if len(table.columns) == 0:
        kinds = {"seed": np.int64, "frame": np.int64, "time": float, "value": float}
        return Table({c: np.zeros(0, kinds.get(c, object)) for c in DIAGNOSTIC_COLUMNS})
    return table


REPETITION_KEYS = (
    "trial",
    "subject",
    "exercise",
    "estimator",
    "family",
    "params",
    "seed",
    "side",
    "joint",
    "component",
)


def repetitions_table(frames: Table) -> Table:
    """Mean absolute error of each trial (repetition) per estimator, side, joint, component.

    Parameters
    ----------
    frames : Table
        The per-frame table (:func:`frames_table`), errors in degrees.

    Returns
    -------
    Table
        Columns :data:`REPETITION_KEYS` plus ``mae`` (mean of ``|error|`` over the trial's
        finite frames, degrees; NaN when none) and ``n`` (those frames), in the order the
        rows first appear in ``frames``.
    """
    cols: dict[str, list] = {k: [] for k in (*REPETITION_KEYS, "mae", "n")}
    if len(frames):
        groups = list(frames.groups(list(REPETITION_KEYS)))
        groups.sort(key=lambda g: g[1][0])  # first appearance, i.e. plan order
        error = np.abs(frames["error"].astype(float))
        for key, idx in groups:
            e = error[idx]
            e = e[np.isfinite(e)]
            for name, value in zip(REPETITION_KEYS, key, strict=True):
                cols[name].append(value)
            cols["mae"].append(float(e.mean()) if len(e) else np.nan)
            cols["n"].append(len(e))
    text = set(REPETITION_KEYS) - {"seed"}
    return Table(
        {
            k: np.array(v, dtype=object)
            if k in text
            else np.array(v, dtype=float if k == "mae" else np.int64)
            for k, v in cols.items()
        }
    )


def diagnostic_over_time(
    diagnostics: Table, key: str = "ess", bins: int = 10
) -> dict[str, tuple[np.ndarray, float, int]]:
    """Mean of one diagnostic over normalised trial time, per estimator label.

    Each unit's frames are split into ``bins`` equal tenths (by default) of its length
    (frame ``i`` of ``T`` falls in bin ``floor(bins * i / T)``), averaged within each bin,
    and the unit means are averaged over units (trials × seeds), so a long trial weighs as
    much as a short one.

    Parameters
    ----------
    diagnostics : Table
        The long-form diagnostics (:func:`diagnostics_table`).
    key : str
        Which diagnostic.
    bins : int
        Number of time bins.

    Returns
    -------
    dict
        ``label -> (per-bin mean, shape (bins,); overall mean over units of each unit's
        frame mean; number of units)``, labels in order of first appearance; only labels
        that report ``key``.
    """
    out: dict[str, tuple[np.ndarray, float, int]] = {}
    if len(diagnostics) == 0:
        return out
    rows = diagnostics.take(diagnostics["key"] == key)
    if len(rows) == 0:
        return out
    value = rows["value"].astype(float)
    frame = rows["frame"].astype(np.int64)
    per_label: dict[str, tuple[list[np.ndarray], list[float]]] = {}
    units = list(rows.groups(["estimator", "trial", "params", "seed"]))
    units.sort(key=lambda g: g[1][0])
    for (label, *_), idx in units:
        t = int(frame[idx].max()) + 1
        which = np.minimum(bins * frame[idx] // t, bins - 1)
        v = value[idx]
        ok = np.isfinite(v)
        binned = np.array(
            [
                v[ok & (which == b)].mean() if np.any(ok & (which == b)) else np.nan
                for b in range(bins)
            ]
        )
        tenths, overall = per_label.setdefault(label, ([], []))
        tenths.append(binned)
        overall.append(float(v[ok].mean()) if ok.any() else np.nan)
    for label, (tenths, overall) in per_label.items():
        stacked = np.vstack(tenths)
        with np.errstate(invalid="ignore"):
            mean_bins = np.array(
                [np.nanmean(c) if np.isfinite(c).any() else np.nan for c in stacked.T]
            )
        finite = [o for o in overall if np.isfinite(o)]
        out[label] = (mean_bins, float(np.mean(finite)) if finite else np.nan, len(tenths))
    return out


def _kind(name: str, text: tuple[str, ...], ints: tuple[str, ...]) -> type:
    """The dtype of a column: object for text, int64 for counts, float otherwise."""
    return object if name in text else (np.int64 if name in ints else float)


def _param_value(params: str, name: str) -> float:
    """The numeric value of ``name`` in a params text (``particles=512,...``); NaN if absent."""
    for item in str(params).split(","):
        key, _, value = item.partition("=")
        if key.strip() == name:
            try:
                return float(value)
            except ValueError:
                return float("nan")
    return float("nan")


def ess_table(
    diagnostics: Table,
    trials: Table,
    bins: int = 10,
    particles: dict[str, float] | None = None,
) -> Table:
    """The effective sample size over normalised trial time, per estimator label.

    Parameters
    ----------
    diagnostics : Table
        The long-form diagnostics (:func:`diagnostics_table`).
    trials : Table
        The per-unit table (:func:`trials_table`), for the run speed and particle count.
    bins : int
        Number of time bins (see :func:`diagnostic_over_time`).
    particles : dict, optional
        Label -> particle count, used when the label's ``params`` text does not name it
        (a count set in the estimator's config file rather than swept or overridden).

    Returns
    -------
    Table
        One row per label reporting ``ess``: ``estimator, params, particles`` (NaN when
        the params do not name it), ``bin_1 … bin_<bins>`` (mean ESS per bin),
        ``mean`` (over units of each unit's frame mean), ``ess_fraction`` (``mean`` over
        the particle count; NaN when unknown), ``frames_per_s`` (mean over the label's
        successful units), ``units``.
    """
    ess = diagnostic_over_time(diagnostics, "ess", bins) if len(diagnostics) else {}
    cols: dict[str, list] = {"estimator": [], "params": [], "particles": []}
    cols.update({f"bin_{b + 1}": [] for b in range(bins)})
    cols.update({"mean": [], "ess_fraction": [], "frames_per_s": [], "units": []})
    for label, (tenths, overall, n_units) in ess.items():
        t = trials.take((trials["estimator"] == label) & (trials["status"] == "ok"))
        fps = t["frames_per_s"].astype(float) if len(t) else np.zeros(0)
        fps = fps[np.isfinite(fps)]
        params = str(t["params"][0]) if len(t) else ""
        cols["estimator"].append(label)
        cols["params"].append(params)
        count = _param_value(params, "particles")
        if not np.isfinite(count):
            count = float((particles or {}).get(label, np.nan))
        cols["particles"].append(count)
        for b in range(bins):
            cols[f"bin_{b + 1}"].append(float(tenths[b]))
        cols["mean"].append(overall)
        cols["ess_fraction"].append(overall / count if count > 0 else np.nan)
        cols["frames_per_s"].append(float(fps.mean()) if len(fps) else np.nan)
        cols["units"].append(n_units)
    text = ("estimator", "params")
    return Table(
        {
            k: np.array(v, dtype=object if k in text else (np.int64 if k == "units" else float))
            for k, v in cols.items()
        }
    )


def estimator_units_table(trials: Table) -> Table:
    """Per estimator label: units, failures, run speed, mean diagnostics and offsets.

    Returns
    -------
    Table
        ``estimator, units, failed, median_frames_per_s`` (over successful units), then
        every ``diag_<key>_mean`` and ``offset_<joint>_<component>_deg`` column of
        ``trials`` averaged over the label's successful units (NaN when none is finite).
    """
    diag_cols = [c for c in trials.columns if c.startswith("diag_")]
    offset_cols = [c for c in trials.columns if c.startswith("offset_")]
    cols: dict[str, list] = {"estimator": [], "units": [], "failed": []}
    cols["median_frames_per_s"] = []
    cols.update({c: [] for c in (*diag_cols, *offset_cols)})
    for est in trials.unique("estimator") if len(trials) else []:
        t = trials.take(trials["estimator"] == est)
        ok = t["status"] == "ok"
        fps = t["frames_per_s"][ok].astype(float)
        fps = fps[np.isfinite(fps)]
        cols["estimator"].append(est)
        cols["units"].append(len(t))
        cols["failed"].append(int((~ok).sum()))
        cols["median_frames_per_s"].append(float(np.median(fps)) if len(fps) else np.nan)
        for c in (*diag_cols, *offset_cols):
            v = t[c][ok].astype(float)
            cols[c].append(float(np.nanmean(v)) if np.isfinite(v).any() else np.nan)
    return Table(
        {
            k: np.array(
                v,
                dtype=object
                if k == "estimator"
                else (np.int64 if k in ("units", "failed") else float),
            )
            for k, v in cols.items()
        }
    )


def design_table(trials: Table) -> Table:
    """The study's design as scored: one row of counts over its successful units.

    Returns
    -------
    Table
        ``n_subjects, n_exercises, n_repetitions`` (trials), ``n_frames`` (sensor frames
        of those trials, each counted once), ``n_estimators``, ``n_seeds``.
    """
    ok = trials.take(trials["status"] == "ok") if len(trials) else trials
    names = ("n_subjects", "n_exercises", "n_repetitions", "n_frames", "n_estimators", "n_seeds")
    if len(ok) == 0:
        return Table({k: np.zeros(1, np.int64) for k in names})
    first = np.unique(ok["trial"], return_index=True)[1]
    values = (
        len(set(ok["subject"].tolist())),
        len(set(ok["exercise"].tolist())),
        len(first),
        int(ok["n_frames"][first].astype(np.int64).sum()),
        len(set(ok["estimator"].tolist())),
        len(set(ok["seed"].tolist())),
    )
    return Table({k: np.array([v], np.int64) for k, v in zip(names, values, strict=True)})
