"""C3D gold standards through ``ezc3d`` (optional extra ``jointbench[c3d]``).

Why ezc3d: it is maintained (pyomeca), reads and writes C3D (so tests write their own
files), handles the processor formats (Intel, DEC, MIPS) and is used by biomechanics
labs (Biorbd, Pyomeca, OpenSim's tools). The ``c3d`` package reads and writes too but
is less active and slower on large files.

What is read (``ezc3d.c3d(path)``):

* **time**: ``(header first_frame + k) / POINT:RATE``, seconds;
* **markers**: every POINT not listed as a model output (POINT:ANGLES, FORCES, MOMENTS,
  POWERS, SCALARS), scaled to metres by POINT:UNITS (``mm`` default), NaN where the
  residual is negative (C3D's "invalid") or the value is not finite;
* **angles**: the model outputs a Plug-in-Gait processing stores as points (in
  POINT:ANGLES or named so): ``RHipAngles``, ``LHipAngles``, ``RKneeAngles``,
  ``LKneeAngles``, ``RElbowAngles``, ``LElbowAngles`` (components x, y, z = flexion,
  adduction, internal rotation, degrees). Their convention is ``plug-in-gait``
  (``jointbench.evaluation.scoring.metrics.GOLD_CONVENTIONS``). Elbows keep flexion only.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.data import sanity
from jointbench.types.recordings import GoldStandard, RecordingError

#: C3D point label -> jointbench joint of the Plug-in-Gait model outputs read as angles.
PIG_ANGLES: dict[str, str] = {
    "RHipAngles": "r_hip", "LHipAngles": "l_hip",
    "RKneeAngles": "r_knee", "LKneeAngles": "l_knee",
    "RElbowAngles": "r_elbow", "LElbowAngles": "l_elbow",
}  # fmt: skip
_OUTPUT_GROUPS = ("ANGLES", "FORCES", "MOMENTS", "POWERS", "SCALARS")
_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}


def read_c3d_gold(path: str | Path) -> GoldStandard:
    """A C3D file's markers and Plug-in-Gait angles as a gold standard (module docstring).

    Raises
    ------
    RecordingError
        ezc3d missing (install ``jointbench[c3d]``), an unreadable file, no points.
    """
    path = Path(path)
    try:
        import ezc3d
    except ImportError:
        raise RecordingError(
            f"{path}: reading C3D needs ezc3d: pip install 'jointbench[c3d]'"
        ) from None
    if not path.is_file():
        raise RecordingError(f"{path}: no such file")
    try:
        c = ezc3d.c3d(str(path))
    except Exception as err:  # noqa: BLE001 - ezc3d raises plain RuntimeError/others
        raise RecordingError(f"{path}: not a readable C3D file ({err})") from None
    point = c["parameters"]["POINT"]
    labels = [str(s).strip() for s in point["LABELS"]["value"]]
    data = np.asarray(c["data"]["points"], float)  # (4, N, T)
    if not labels or data.shape[1] == 0:
        raise RecordingError(f"{path}: no points")
    rate = float(np.asarray(point["RATE"]["value"], float).ravel()[0])
    if not rate > 0:
        raise RecordingError(f"{path}: POINT:RATE is {rate}")
    first = int(c["header"]["points"]["first_frame"])
    time = (first + np.arange(data.shape[2])) / rate
    sanity.check_frame_rate(time, str(path), "gold")
    units = [str(u).strip() for u in point["UNITS"]["value"]] if "UNITS" in point else []
    unit = units[0] if units else "mm"
    if unit not in _UNITS:
        raise RecordingError(f"{path}: POINT:UNITS {unit!r}; known: {', '.join(_UNITS)}")
    residuals = np.asarray(c["data"]["meta_points"]["residuals"], float)[0]  # (N, T)
    outputs = set()
    for group in _OUTPUT_GROUPS:
        if group in point:
            outputs |= {str(s).strip() for s in point[group]["value"]}
    markers, angles = {}, {}
    for k, label in enumerate(labels):
        xyz = data[:3, k, :].T.copy()  # (T, 3)
        xyz[residuals[k] < 0] = np.nan
        if label in PIG_ANGLES:
            a = np.deg2rad(xyz)
            joint = PIG_ANGLES[label]
            if joint.endswith("elbow"):
                a[:, 1:] = np.nan
            angles[joint] = a
        elif label not in outputs:
            markers[label] = xyz * _UNITS[unit]
    return GoldStandard(time=time, angles=angles, convention="plug-in-gait", markers=markers)
