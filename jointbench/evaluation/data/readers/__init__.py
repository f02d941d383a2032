"""Readers (and writers) that turn recordings on disk into trials.

Each returns :class:`~jointbench.types.recordings.Trial` objects.

* :mod:`.uiprmd`: the UI-PRMD dataset (Kinect v2 + Vicon Plug-in-Gait), its own layout.
* :mod:`.nite_csv`: jointbench's documented CSV formats for a NITE stream and a gold
  standard (``docs/formats.md``), read and written.

Every malformed input raises :class:`~jointbench.types.recordings.RecordingError` naming the
file and the line or column.
"""

from jointbench.evaluation.data.readers.nite_csv import (
    read_gold_csv,
    read_nite_csv,
    write_gold_csv,
    write_nite_csv,
)
from jointbench.evaluation.data.readers.uiprmd import (
    MOVEMENT_NAMES,
    kinect_forward_kinematics,
    read_uiprmd,
    read_uiprmd_trial,
)
from jointbench.types.recordings import RecordingError

__all__ = [
    "MOVEMENT_NAMES",
    "RecordingError",
    "kinect_forward_kinematics",
    "read_gold_csv",
    "read_nite_csv",
    "read_uiprmd",
    "read_uiprmd_trial",
    "write_gold_csv",
    "write_nite_csv",
]
