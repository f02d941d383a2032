"""Shared parsing of the vendor-format readers (Kinect v1/v2 CSV, Azure Kinect JSON, MediaPipe).

The CSV side reuses the documented CSV rules of :mod:`.nite_csv` (comments, a header
line, empty cell or ``nan`` for missing, one ``RecordingError`` naming the file and the
line); what differs per vendor is only the column names, handled here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jointbench.evaluation.data.readers import nite_csv
from jointbench.models import rotations
from jointbench.types.recordings import RecordingError


class Columns:
    """A parsed vendor CSV: column lookup by name, with errors naming the file."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.table = nite_csv.read_csv_table(path)
        self.index = {}
        for k, name in enumerate(self.table.header):
            if name in self.index:
                raise RecordingError(f"{path}, header column {k + 1}: duplicate column {name!r}")
            self.index[name] = k

    def has(self, name: str) -> bool:
        return name in self.index

    def get(self, name: str) -> np.ndarray:
        """Column ``name`` as floats (NaN for missing cells), shape (T,)."""
        if name not in self.index:
            raise RecordingError(f"{self.path}: no column {name!r} in the header")
        return self.table.values[:, self.index[name]]

    def require(self, names: list[str]) -> None:
        missing = [n for n in names if n not in self.index]
        if missing:
            raise RecordingError(f"{self.path}: missing column(s) {nite_csv.short_list(missing)}")

    def time(self, name: str = nite_csv.TIME_COLUMN) -> np.ndarray:
        return nite_csv.check_time(self.path, self.table, self.get(name))


def quaternions_to_matrices(wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions ``(w, x, y, z)``, (..., 4) -> (..., 3, 3).

    Quaternions are normalised; a non-finite or (near) zero one gives a NaN matrix (the
    SDKs write zeros for a joint they do not orient).
    """
    q = np.asarray(wxyz, float)
    out = np.full((*q.shape[:-1], 3, 3), np.nan)
    norm = np.linalg.norm(q, axis=-1)
    ok = np.isfinite(norm) & (norm > 1e-6)
    if ok.any():
        xyzw = q[ok][:, [1, 2, 3, 0]]
        out[ok] = rotations.exp(rotations.quaternion_to_rotvec(xyzw))
    return out


def matrices_to_quaternions(matrices: np.ndarray) -> np.ndarray:
    """Quaternions ``(w, x, y, z)`` (w >= 0) of rotation matrices, (..., 3, 3) -> (..., 4);
    NaN for a non-finite matrix (for writers and tests)."""
    m = np.asarray(matrices, float)
    out = np.full((*m.shape[:-2], 4), np.nan)
    ok = np.isfinite(m).all(axis=(-2, -1))
    if ok.any():
        xyzw = rotations.rotvec_to_quaternion(rotations.log(m[ok]))
        out[ok] = xyzw[:, [3, 0, 1, 2]]
    return out
