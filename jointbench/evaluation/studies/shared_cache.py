"""A result computed once per study and shared by its worker processes, through a folder.

Every unit of a trial needs the same calibration (deterministic, about 0.3 s of CPU for
a UI-PRMD repetition). Each worker process keeps the last few in memory, but the units
of one trial go to whichever worker is free, so with two workers nearly every trial was
calibrated twice. :func:`computed_once` lets the first worker to ask compute it while
the others wait on a lock and then read its file: each trial is calibrated once.

The folder is a temporary one made by the runner for one run of a study's units. Where
there is no such folder (no ``fcntl``, a worker on another machine, a folder that cannot
be written), each caller computes the value itself, as before: the cache changes speed,
never a result. A value that fails to compute is not cached, so every unit that needs it
fails with the same error, as without the cache.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import TypeVar

try:  # POSIX only; elsewhere every caller computes
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

T = TypeVar("T")


def cache_name(key: Hashable) -> str:
    """A file-name-safe digest of a key's ``repr`` (stable across processes)."""
    return hashlib.sha256(repr(key).encode()).hexdigest()[:32]


def computed_once(folder: Path | None, key: Hashable, compute: Callable[[], T]) -> T:
    """``compute()``, run by the first process to ask for ``key`` in ``folder``.

    Parameters
    ----------
    folder : Path or None
        The shared folder; None (or one that is not a writable folder) computes here.
    key : hashable
        What the value is of; its ``repr`` names the file.
    compute : callable
        Deterministic: every process would compute the same value.

    Returns
    -------
    The value, from this process's computation or from the file another one wrote.
    """
    if folder is None or fcntl is None or not folder.is_dir():
        return compute()
    path = folder / f"{cache_name(key)}.pkl"
    value = _read(path)
    if value is not None:
        return value[0]
    try:
        lock = open(folder / f"{path.stem}.lock", "a+b")  # noqa: SIM115 - held across the compute
    except OSError:
        return compute()
    with lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)  # released when the file is closed
        value = _read(path)  # written while this process waited
        if value is not None:
            return value[0]
        result = compute()
        _write(path, result)
        return result


def _read(path: Path) -> tuple[object] | None:
    """(value,) from the file, or None if there is none or it cannot be read."""
    try:
        with open(path, "rb") as f:
            return (pickle.load(f),)
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 - a damaged file is recomputed, never trusted
        return None


def _write(path: Path, value: object) -> None:
    """Atomically (a reader sees all of it or nothing); a failure only loses the cache."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with contextlib.suppress(OSError, pickle.PicklingError):
        with open(tmp, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)


__all__ = ["cache_name", "computed_once"]
