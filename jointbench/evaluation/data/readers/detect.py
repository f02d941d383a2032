"""One entry point per side: the reader a file needs, chosen from its suffix and header.

Sensor streams (:func:`read_sensor`):

=====================================  ===========================================
file                                   reader
=====================================  ===========================================
``*.json``                             Azure Kinect offline processor (:mod:`.azure_kinect`)
CSV with ``HEAD_x_mm``                 jointbench NITE stream (:mod:`.nite_csv`)
CSV with ``SpineMid_X``                Kinect v2 SDK export (:mod:`.kinect_sdk_csv`)
CSV with ``HipCenter_X``               Kinect v1 SDK export (:mod:`.kinect_sdk_csv`)
CSV with ``nose_x``                    MediaPipe BlazePose world landmarks (:mod:`.mediapipe`)
=====================================  ===========================================

Gold standards (:func:`read_gold`): ``*.trc`` joint centres (:func:`.opensim.read_trc_gold`),
``*.mot`` angles (:func:`.opensim.read_mot`), ``*.c3d`` (:mod:`.c3d`), anything else the
``jointbench-gold 1`` CSV (:func:`.nite_csv.read_gold_csv`).
"""

from __future__ import annotations

from pathlib import Path

from jointbench.types.recordings import GoldStandard, RecordingError, SensorStream

SENSOR_FORMATS = (
    "nite-csv",
    "kinect-v1-csv",
    "kinect-v2-csv",
    "azure-kinect-json",
    "mediapipe-csv",
)
GOLD_FORMATS = ("jointbench-csv", "trc", "mot", "c3d")
_MARKERS = {
    "HEAD_x_mm": "nite-csv",
    "SpineMid_X": "kinect-v2-csv",
    "HipCenter_X": "kinect-v1-csv",
    "nose_x": "mediapipe-csv",
}


def sensor_format(path: str | Path) -> str:
    """The sensor format of a file (one of :data:`SENSOR_FORMATS`), from suffix and header."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        return "azure-kinect-json"
    header = _header(path)
    for column, fmt in _MARKERS.items():
        if column in header:
            return fmt
    raise RecordingError(
        f"{path}: not a known sensor stream (a CSV with one of the columns "
        f"{', '.join(_MARKERS)}, or an Azure Kinect .json); see docs/own-data.md"
    )


def read_sensor(path: str | Path) -> SensorStream:
    """Read a sensor stream with the reader its format needs (module docstring)."""
    from jointbench.evaluation.data.readers import azure_kinect, kinect_sdk_csv, mediapipe, nite_csv

    readers = {
        "nite-csv": nite_csv.read_nite_csv,
        "kinect-v1-csv": kinect_sdk_csv.read_kinect_v1_csv,
        "kinect-v2-csv": kinect_sdk_csv.read_kinect_v2_csv,
        "azure-kinect-json": azure_kinect.read_azure_kinect_json,
        "mediapipe-csv": mediapipe.read_mediapipe_csv,
    }
    return readers[sensor_format(path)](path)


def read_gold(path: str | Path) -> GoldStandard:
    """Read a gold standard with the reader its suffix needs (module docstring)."""
    from jointbench.evaluation.data.readers import c3d, nite_csv, opensim

    suffix = Path(path).suffix.lower()
    if suffix == ".trc":
        return opensim.read_trc_gold(path)
    if suffix == ".mot":
        return opensim.read_mot(path)
    if suffix == ".c3d":
        return c3d.read_c3d_gold(path)
    return nite_csv.read_gold_csv(path)


def _header(path: Path) -> list[str]:
    """The first line that is neither blank nor a comment, split at commas."""
    try:
        with path.open(encoding="utf-8") as f:
            for line in f:
                text = line.strip()
                if text and not text.startswith("#"):
                    return [c.strip() for c in text.split(",")]
    except FileNotFoundError:
        raise RecordingError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise RecordingError(f"{path}: cannot be read as text ({err})") from None
    raise RecordingError(f"{path}: empty file")
