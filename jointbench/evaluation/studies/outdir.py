"""An output folder owned by one study: a lock while it is written, a marker saying whose it is.

Two files in the folder, both written by jointbench:

``.jointbench.lock``
    Held (``fcntl.flock``, exclusive) by the one process writing the folder: a study, or
    ``jointbench report`` re-rendering it. It holds that process's pid, host, start time
    and command, for the message the next one gets. The kernel drops a ``flock`` when its
    holder dies, even by SIGKILL, so a lock file left behind is stale by construction.
    Where ``flock`` is not supported (some network file systems) the lock is the file's
    existence (``O_EXCL``), and a file naming a pid that is no longer alive on this host
    is taken as stale and replaced.
``.jointbench-study.json``
    The marker: the study's name and the hash of its plan (its unit ids, which encode the
    trials, estimators, parameters, seeds, noise model, calibration and alignment), and,
    once the tables are written, each table's row count and size
    (:func:`record_tables`) so that :func:`check_tables` can tell a complete table from a
    truncated one.

:func:`study_folder` is what a study calls before it writes anything: take the lock, then
:func:`claim` the folder. A folder is accepted when it is new or empty, or holds this
study's marker and ``resume`` is asked (a folder without a marker holding only a study's
outputs, ``units/`` or ``plan.json`` among them, is one written before markers existed:
accepted with ``resume`` unless its ``plan.json`` is another plan's); otherwise it is
refused (a folder jointbench did not create, one holding another study's plan, or the
same study's results without ``--resume``) unless ``force``, which first removes what
jointbench writes there (:data:`OUTPUT_NAMES`) and nothing else, so the report's every
table comes from the run it describes.

Every refusal is an :class:`OutputFolderError`, a
:class:`~jointbench.estimators.registry.ConfigError`: one line naming the folder, exit 2.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import fcntl
import hashlib
import io
import json
import os
import shutil
import socket
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from jointbench.evaluation.studies import frames_io
from jointbench.types.errors import ConfigError

LOCK_FILE = ".jointbench.lock"
MARKER_FILE = ".jointbench-study.json"
MARKER_FORMAT = 1

#: What a study writes in its folder (files and folders): what ``--force`` removes, and
#: all it removes.
#: The tables the analysis derives from the primary ones (:mod:`.analysis`), by name.
DERIVED_FILES = {
    "repetitions": "repetitions.csv",
    "repetition_means": "repetition_means.csv",
    "repetition_tests": "repetition_tests.csv",
    "figure2_points": "figure2_points.csv",
    "ess": "ess.csv",
    "estimators": "estimators.csv",
    "repetition_metrics": "repetition_metrics.csv",
    "subjects": "subjects.csv",
    "agreement": "agreement.csv",
    "verdict": "verdict.csv",
    "effects": "effects.csv",
    "design": "design.csv",
    "clinical_points": "clinical_points.csv",
    "clinical": "clinical.csv",
    "curves": "curves.csv",
    "ensemble": "ensemble.csv",
    "spm": "spm.csv",
    "spm_statistic": "spm_statistic.csv",
    "coverage": "coverage.csv",
}
OUTPUT_NAMES = (
    MARKER_FILE,
    "plan.json",
    "units",
    *frames_io.FRAMES_FILES.values(),  # frames.csv, frames.csv.gz, frames.parquet
    *frames_io.TEMP_FILES,
    "summary.csv",
    "comparisons.csv",
    "trials.csv",
    "diagnostics.csv",
    "repetitions.csv",
    "provenance.json",
    "config.resolved.toml",
    "report.md",
    ".report.md.tmp",
    "figures",
    "mot",
    "training",
    *DERIVED_FILES.values(),
)
#: Entries of a folder that do not make it "non-empty" for :func:`claim`.
_IGNORED = {LOCK_FILE, ".DS_Store"}


class OutputFolderError(ConfigError):
    """An output folder cannot be used as asked; the message names it and says why."""


# --- plan identity ----------------------------------------------------------------------


def plan_hash(unit_ids: Sequence[str]) -> str:
    """The identity of a plan: SHA-256 (hex) of its unit ids in plan order."""
    return hashlib.sha256("\n".join(unit_ids).encode()).hexdigest()


# --- the lock ---------------------------------------------------------------------------

#: Locks this process holds: resolved folder -> (fd or -1, depth). A study's runner and
#: the pipeline around it both ask for the lock; the second ask is re-entrant.
_HELD: dict[Path, list[int]] = {}
#: Folders this process claimed while holding their lock: resolved folder -> plan hash.
_CLAIMED: dict[Path, str] = {}


def _process_start(pid: int) -> str:
    """The start time of ``pid`` (clock ticks since boot, from /proc), "" if unknown.

    Stored with the pid so that a pid reused by an unrelated process reads as stale.
    """
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat.rpartition(")")[2].split()[19]  # field 22 of proc(5)


def _pid_alive(pid: int, start: str = "") -> bool:
    """Whether ``pid`` is a live process on this host (and the same one, given ``start``)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # it exists, owned by someone else
    if start and _process_start(pid) not in ("", start):
        return False
    try:  # a zombie is dead for our purpose
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except OSError:
        return True
    return state != "Z"


def _holder_text(path: Path) -> str:
    """Who holds a lock, from its file: ``pid 123 on host, since 10:02:03 (jointbench study
    x.toml)``; "another process" when the file cannot be read."""
    try:
        doc = json.loads(path.read_text())
        since = time.strftime("%H:%M:%S", time.localtime(float(doc["time"])))
        return f"pid {doc['pid']} on {doc['host']}, since {since} ({doc['command']})"
    except (OSError, ValueError, KeyError, TypeError):
        return "another process"


def _lock_doc() -> str:
    pid = os.getpid()
    command = " ".join(["jointbench", *sys.argv[1:]])[:200]
    return json.dumps(
        {
            "pid": pid,
            "start": _process_start(pid),
            "host": socket.gethostname(),
            "time": time.time(),
            "command": command,
        }
    )


def _busy(out_dir: Path, lock: Path) -> OutputFolderError:
    return OutputFolderError(
        f"{out_dir}: this output folder is in use by another jointbench "
        f"({_holder_text(lock)}); wait for it to finish or choose another --out"
    )


def _acquire_flock(out_dir: Path, lock: Path) -> int | None:
    """The fd holding ``lock`` with flock; None if flock is not supported here."""
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise _busy(out_dir, lock) from None
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS):
                return None
            raise
        # The holder before us unlinks the file on release: if the path is no longer
        # the file we locked, someone else may lock the new one; start again.
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, _lock_doc().encode())
    return fd


def _acquire_exclusive(out_dir: Path, lock: Path) -> None:
    """The fallback without flock: the lock is the file; a dead holder's file is stale."""
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            try:
                doc = json.loads(lock.read_text())
                alive = doc.get("host") != socket.gethostname() or _pid_alive(
                    int(doc["pid"]), str(doc.get("start", ""))
                )
            except (OSError, ValueError, KeyError, TypeError):
                # Being written right now, or garbage: young means being written.
                alive = time.time() - lock.stat().st_mtime < 5
            if alive:
                raise _busy(out_dir, lock) from None
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # stale: its holder died
            continue
        os.write(fd, _lock_doc().encode())
        os.close(fd)
        return
    raise _busy(out_dir, lock)


def _make_folder(out_dir: Path) -> None:
    """Create ``out_dir`` (and its parents), one clear line if it cannot be."""
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputFolderError(f"{out_dir}: exists and is not a folder; choose another --out")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputFolderError(
            f"{out_dir}: a parent of this output folder is a file, not a folder"
        ) from None
    except OSError as e:
        raise OutputFolderError(
            f"{e.filename or out_dir}: cannot create the output folder ({e.strerror})"
        ) from None


def _writable_check(out_dir: Path) -> None:
    """Fail now, naming the folder, if nothing can be written in it."""
    probe = out_dir / f".jointbench-probe-{os.getpid()}"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise OutputFolderError(
            f"{out_dir}: cannot write in the output folder ({e.strerror})"
        ) from None


@contextlib.contextmanager
def locked(out_dir: str | Path, create: bool = True) -> Iterator[Path]:
    """Hold ``out_dir``'s lock for the duration of the block.

    Re-entrant within a process. Yields the folder.

    Parameters
    ----------
    out_dir : path
    create : bool
        Create the folder if missing (else a missing folder is an error).

    Raises
    ------
    OutputFolderError
        Another process holds the lock (the message says which), or the folder cannot be
        created or written.
    """
    out_dir = Path(out_dir)
    if create:
        _make_folder(out_dir)
    elif not out_dir.is_dir():
        raise OutputFolderError(f"{out_dir}: no such folder")
    key = out_dir.resolve()
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield out_dir
        finally:
            _HELD[key][1] -= 1
        return
    _writable_check(out_dir)
    lock = out_dir / LOCK_FILE
    try:
        fd = _acquire_flock(out_dir, lock)
        if fd is None:
            _acquire_exclusive(out_dir, lock)
    except OSError as e:
        raise OutputFolderError(f"{lock}: cannot create the lock file ({e.strerror})") from None
    _HELD[key] = [-1 if fd is None else fd, 1]
    try:
        yield out_dir
    finally:
        del _HELD[key]
        _CLAIMED.pop(key, None)
        # Unlink before unlocking: whoever opened the old file sees it is gone and retries.
        with contextlib.suppress(OSError):
            lock.unlink()
        if fd is not None:
            os.close(fd)


def close_inherited() -> None:
    """In a forked worker: close the lock fds copied from the parent.

    A flock belongs to the open file, which a fork shares: without this, a worker outliving
    its study would keep the folder locked.
    """
    for fd, _ in _HELD.values():
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)
    _HELD.clear()
    _CLAIMED.clear()


def holds_lock(out_dir: str | Path) -> bool:
    """Whether this process holds ``out_dir``'s lock."""
    return Path(out_dir).resolve() in _HELD


# --- the marker -------------------------------------------------------------------------


def read_marker(out_dir: str | Path) -> dict[str, Any] | None:
    """The folder's marker, or None when it has none.

    Raises
    ------
    OutputFolderError
        The marker exists but is not a jointbench marker (unreadable, not JSON).
    """
    path = Path(out_dir) / MARKER_FILE
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise OutputFolderError(f"{path}: not a readable jointbench marker ({e})") from None
    if not isinstance(doc, dict) or "plan" not in doc:
        raise OutputFolderError(f"{path}: not a jointbench marker (no 'plan')")
    return doc


def _write_marker(out_dir: Path, doc: dict[str, Any]) -> None:
    path = out_dir / MARKER_FILE
    tmp = out_dir / f"{MARKER_FILE}.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    os.replace(tmp, path)


def _contents(out_dir: Path, own: Sequence[str | Path] = ()) -> list[str]:
    """Names in ``out_dir`` that make it non-empty: not the lock, not the study's ``own``
    input files (its config file may sit in its output folder)."""
    mine = {Path(p).resolve() for p in own}
    return sorted(
        p.name for p in out_dir.iterdir() if p.name not in _IGNORED and p.resolve() not in mine
    )


def _legacy(contents: Sequence[str]) -> bool:
    """Whether a folder without a marker holds only what a study writes, including its
    ``units`` or ``plan.json`` (a user's own ``report.md`` alone is not a study's)."""
    return set(contents) <= set(OUTPUT_NAMES) and bool({"units", "plan.json"} & set(contents))


def _saved_plan_hash(out_dir: Path) -> str | None:
    """The plan hash of a folder written before markers existed (its ``plan.json``)."""
    try:
        doc = json.loads((out_dir / "plan.json").read_text())
        return plan_hash([str(u["unit"]) for u in doc])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _has_results(out_dir: Path) -> bool:
    """Whether a study left anything worth keeping: a unit file or a table."""
    units = out_dir / "units"
    if units.is_dir() and any(units.iterdir()):
        return True
    return any((out_dir / n).exists() for n in ("trials.csv", "summary.csv", "report.md"))


def clear_outputs(out_dir: Path) -> list[str]:
    """Remove what a study writes in ``out_dir`` (:data:`OUTPUT_NAMES`); the names removed."""
    removed = []
    for name in OUTPUT_NAMES:
        path = out_dir / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        elif path.exists() or path.is_symlink():
            path.unlink()
        else:
            continue
        removed.append(name)
    return removed


def claim(
    out_dir: str | Path,
    plan: str,
    study: str,
    resume: bool = False,
    force: bool = False,
    own: Sequence[str | Path] = (),
) -> None:
    """Make ``out_dir`` this study's, or refuse (see the module docstring).

    Call with the folder's lock held (:func:`locked`).

    Parameters
    ----------
    out_dir : path
    plan : str
        :func:`plan_hash` of the study's unit ids.
    study : str
        The study's name (for the marker and the messages).
    resume : bool
        Keep the folder's units: only if it holds this very plan.
    force : bool
        Take the folder whatever it holds, removing jointbench's outputs first.
    own : sequence of paths
        The study's input files (its config): they do not make the folder non-empty.

    Raises
    ------
    OutputFolderError
    """
    out_dir = Path(out_dir)
    marker = None if force else read_marker(out_dir)
    contents = _contents(out_dir, own)
    if force:
        clear_outputs(out_dir)
    elif marker is not None:
        if marker["plan"] != plan:
            raise OutputFolderError(
                f"{out_dir}: holds the results of another study plan "
                f"({marker.get('study', '?')!r}: different trials, estimators, parameters "
                f"or seeds); choose another --out, or --force to replace them"
            )
        if not resume and _has_results(out_dir):
            raise OutputFolderError(
                f"{out_dir}: already holds the results of this study; add --resume to "
                f"continue it, or --force to start it again"
            )
    elif contents and _legacy(contents):
        # Written by jointbench before markers existed (or a copy of its units).
        saved = _saved_plan_hash(out_dir)
        if saved is not None and saved != plan:
            raise OutputFolderError(
                f"{out_dir}: its plan.json is another study plan's (different trials, "
                f"estimators, parameters or seeds); choose another --out, or --force to "
                f"replace it"
            )
        if not resume and _has_results(out_dir):
            raise OutputFolderError(
                f"{out_dir}: already holds study results; add --resume to continue the "
                f"study, or --force to start it again"
            )
    elif contents:
        shown = ", ".join(contents[:3]) + (", ..." if len(contents) > 3 else "")
        raise OutputFolderError(
            f"{out_dir}: not empty ({shown}) and not a jointbench study folder; choose "
            f"another --out, or --force to write there (replacing any of "
            f"{', '.join(n for n in OUTPUT_NAMES if not n.startswith('.'))})"
        )
    if marker is None or force:
        marker = {}
    _write_marker(
        out_dir,
        {
            "format": MARKER_FORMAT,
            "jointbench": "study output folder",
            "study": study,
            "plan": plan,
            "created": marker.get("created", time.strftime("%Y-%m-%dT%H:%M:%S%z")),
        },
    )


@contextlib.contextmanager
def study_folder(
    out_dir: str | Path,
    unit_ids: Sequence[str],
    study: str,
    resume: bool = False,
    force: bool = False,
    own: Sequence[str | Path] = (),
) -> Iterator[Path]:
    """Lock ``out_dir`` and claim it for a study for the duration of the block.

    Re-entrant: inside a block of this process that already claimed the folder for the
    same plan, it claims nothing again. Arguments as :func:`claim`.

    Raises
    ------
    OutputFolderError
    """
    plan = plan_hash(unit_ids)
    with locked(out_dir) as path:
        key = Path(path).resolve()
        if _CLAIMED.get(key) != plan:
            claim(path, plan, study, resume, force, own)
            _CLAIMED[key] = plan
        yield path


# --- output paths outside a study -------------------------------------------------------


def check_output_dir(path: str | Path) -> Path:
    """A folder ``run`` can write its files in: created if missing, checked writable.

    Raises
    ------
    OutputFolderError
        It is a file, or cannot be created or written.
    """
    path = Path(path)
    _make_folder(path)
    _writable_check(path)
    return path


def check_output_file(path: str | Path) -> Path:
    """A file path ``train`` can write, checked before any work is done.

    Its folder is created if missing; an existing file is replaced later.

    Raises
    ------
    OutputFolderError
        It is a folder, or its folder cannot be created or written.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputFolderError(f"{path}: is a folder; --out takes a file name (e.g. noise.toml)")
    _make_folder(path.parent)
    _writable_check(path.parent)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputFolderError(f"{path}: cannot be overwritten (permission denied)")
    return path


# --- complete tables --------------------------------------------------------------------


def _csv_records(data: bytes) -> int:
    """CSV records in ``data``, the header included (a quoted cell may span lines)."""
    if b'"' not in data and data.count(b"\r") == data.count(b"\r\n"):
        # Nothing quoted and every line ends "\n" or "\r\n": one record per line, as the
        # csv module counts (blank lines included), at memory speed; a per-frame table of
        # millions of rows is never quoted.
        return data.count(b"\n") + (0 if data.endswith(b"\n") or not data else 1)
    return sum(1 for _ in csv.reader(io.StringIO(data.decode(errors="replace"))))


def _rows_and_size(path: Path) -> tuple[int, int]:
    """Data rows (records after the header) and bytes of a table, whatever its format."""
    if frames_io.frames_format(path.name) not in (None, "csv"):
        info = _compressed_info(path)
        return info.rows, info.size
    data = path.read_bytes()
    return max(_csv_records(data) - 1, 0), len(data)


def _compressed_info(path: Path) -> frames_io.FramesFileInfo:
    """Columns, rows and bytes of a ``frames.csv.gz`` or ``frames.parquet``."""
    try:
        return frames_io.frames_info(path)
    except frames_io.FramesFileError as e:
        raise OutputFolderError(f"{e}; re-run the study with --resume") from None


def record_tables(out_dir: str | Path, files: Sequence[str]) -> None:
    """Note in the marker each table's data rows and bytes (those of ``files`` that exist).

    Called once the tables are written; a folder without a marker is left alone.
    """
    out_dir = Path(out_dir)
    marker = read_marker(out_dir)
    if marker is None:
        return
    marker["tables"] = {
        name: dict(zip(("rows", "bytes"), _rows_and_size(out_dir / name), strict=True))
        for name in files
        if (out_dir / name).is_file()
    }
    _write_marker(out_dir, marker)


def check_tables(
    out_dir: str | Path,
    required: dict[str, Sequence[str]],
    per_unit: Sequence[str] = ("trials.csv",),
) -> None:
    """Check that the tables a report reads are complete.

    - every file ends with a newline (no truncated last line);
    - its header has the ``required`` columns;
    - where the marker recorded it (:func:`record_tables`), the same rows and bytes;
    - the ``per_unit`` tables have one row per unit of ``plan.json``.

    Parameters
    ----------
    out_dir : path
    required : dict
        File name -> the columns it must have; files that do not exist are skipped (the
        caller decides which are optional).
    per_unit : sequence of str
        Files with one row per unit.

    Raises
    ------
    OutputFolderError
        The first problem found, naming the file.
    """
    out_dir = Path(out_dir)
    marker = read_marker(out_dir) or {}
    recorded = marker.get("tables", {})
    try:
        plan_doc = json.loads((out_dir / "plan.json").read_text())
        n_units = len(plan_doc) if isinstance(plan_doc, list) else None
    except (OSError, ValueError):
        n_units = None
    for name, columns in required.items():
        path = out_dir / name
        if not path.is_file():
            continue
        if frames_io.frames_format(name) not in (None, "csv"):
            # Compressed: its reader tells a truncated file, and its header's columns.
            info = _compressed_info(path)
            header, rows, size = info.columns or [""], info.rows, info.size
        else:
            data = path.read_bytes()
            if data and not data.endswith(b"\n"):
                raise OutputFolderError(
                    f"{path}: truncated (its last line is incomplete); re-run the study "
                    f"with --resume"
                )
            # The first line only: split(b"\n", 1) would also copy the rest (88 MB, 0.1 s).
            end = data.find(b"\n")
            first = data if end < 0 else data[:end]
            header = first.decode(errors="replace").strip().split(",")
            rows, size = max(_csv_records(data) - 1, 0), len(data)
        missing = [c for c in columns if c not in header]
        if missing and header != [""]:  # a table with no columns is empty, not incomplete
            raise OutputFolderError(f"{path}: missing column(s) {', '.join(missing)}")
        if name in recorded and (rows, size) != (recorded[name]["rows"], recorded[name]["bytes"]):
            raise OutputFolderError(
                f"{path}: {rows} rows ({size} bytes) where the study wrote "
                f"{recorded[name]['rows']} ({recorded[name]['bytes']} bytes): truncated or "
                f"edited; re-run the study with --resume"
            )
        if name in per_unit and n_units is not None and rows != n_units:
            raise OutputFolderError(
                f"{path}: {rows} rows for the {n_units} units of plan.json: incomplete"
            )
