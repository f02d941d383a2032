"""Executors: how a study's independent units are run, chosen by name.

An executor maps a picklable, pure function over picklable items and yields
``(index, result)`` pairs **as they finish** (any order); the study runner writes each
result to disk as it arrives, so nothing finished is lost when a run stops. Results never
depend on the executor: every unit seeds its own generator from its identity.

Built in:

``serial``
    One after the other in this process (debugging, tests, profiling).
``local``
    A :class:`concurrent.futures.ProcessPoolExecutor` with ``workers`` processes on this
    machine (the default, 2 workers).
``dask``
    A Dask distributed cluster (:mod:`jointbench.evaluation.studies.dask_executor`; optional).

Stopping. While an executor is entered (``with``), SIGTERM (what ``timeout``
and job schedulers send) raises :class:`Terminated`, a :class:`KeyboardInterrupt`, in the
main thread, so a study stops as on Ctrl-C: finished units stay saved, the command exits
130 with its resume hint. On any exception out of the ``with`` block (Ctrl-C once or
twice, SIGTERM, an error) the executor aborts instead of waiting: the local pool's
workers are killed at once, and further Ctrl-C during that bounded clean-up are ignored,
so it cannot hang. The local pool's workers also die with their parent when it is killed
outright (SIGKILL, a crash): each watches it (:func:`watch_parent`), and ignores SIGINT,
which the terminal sends to the whole process group, so that only the parent decides what
an interrupt means.

Another executor is one factory ``(settings) -> Executor`` registered with
:func:`register_executor`, or named in ``_LAZY`` (``"name": "module:factory"``) when it
lives in a module with optional dependencies (Dask).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os
import signal
import sys
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.studies import outdir

#: Seconds between a worker's checks that its parent is alive (the fallback where
#: ``PR_SET_PDEATHSIG`` is not available).
PARENT_POLL_S = 0.5
#: Seconds the abort waits for each killed worker to be reaped.
ABORT_JOIN_S = 2.0
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived while an executor was running: stop as on Ctrl-C."""


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated(f"signal {signum}")


def watch_parent(parent_pid: int) -> None:
    """Make this process exit when ``parent_pid`` (its parent) dies, however it dies.

    On Linux the kernel sends SIGKILL at the parent's death (``prctl(PR_SET_PDEATHSIG)``);
    everywhere, a daemon thread also checks ``os.getppid()`` every :data:`PARENT_POLL_S`
    seconds (an orphan is re-parented) and exits at once if it changed.
    """
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:  # died before the watch was set
        os._exit(1)

    def poll() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            threading.Event().wait(PARENT_POLL_S)

    threading.Thread(target=poll, name="jointbench-parent-watch", daemon=True).start()


def _worker_init(parent_pid: int) -> None:
    """Initializer of every local pool worker (see the module docstring)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's Terminated handler
    outdir.close_inherited()  # a fork copies the output folder's lock
    watch_parent(parent_pid)


@dataclass(frozen=True)
class ExecutorSettings:
    """Which executor and how: ``name``, ``workers`` (processes, >= 1) and ``scheduler``
    (an address for executors that connect to one, e.g. ``tcp://host:8786``; empty for
    none)."""

    name: str = "local"
    workers: int = 2
    scheduler: str = ""


@dataclass(frozen=True)
class UnitLost:
    """What an executor yields in place of a result when the process running an item
    died and will not be retried again: the caller records the unit as failed with
    ``message``."""

    message: str


class Executor(ABC):
    """Runs a function over items; a context manager owning its workers.

    Entering it turns SIGTERM into :class:`Terminated` (main thread only; the previous
    handler is restored on exit). Leaving it normally calls :meth:`close`; leaving it on
    an exception calls :meth:`abort`, with SIGINT ignored meanwhile.
    """

    _old_sigterm: Any = None

    def __enter__(self) -> Executor:
        if threading.current_thread() is threading.main_thread():
            self._old_sigterm = signal.signal(signal.SIGTERM, _raise_terminated)
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        main = threading.current_thread() is threading.main_thread()
        try:
            if exc_type is None:
                self.close()
            else:
                # A second Ctrl-C may land before SIGINT is ignored, or just after it is
                # restored: abort again (a no-op once done) rather than let it cut the
                # clean-up short.
                for _ in range(10):
                    try:
                        self._abort_ignoring_sigint(main)
                        break
                    except KeyboardInterrupt:
                        continue
        finally:
            if main and self._old_sigterm is not None:
                signal.signal(signal.SIGTERM, self._old_sigterm)
                self._old_sigterm = None

    def _abort_ignoring_sigint(self, main: bool) -> None:
        old_sigint = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self.abort()
        finally:
            if old_sigint is not None:
                signal.signal(signal.SIGINT, old_sigint)

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release workers (and cancel what has not started)."""

    def abort(self) -> None:
        """Stop now, without waiting for units in flight (default: :meth:`close`)."""
        self.close()

    @abstractmethod
    def imap_unordered(
        self, fn: Callable[[Any], Any], items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(index into items, fn(item))`` as each call finishes, or
        ``(index, UnitLost(message))`` for an item whose worker process died."""


class SerialExecutor(Executor):
    """Every unit in this process, in order."""

    def imap_unordered(self, fn, items):
        for i, item in enumerate(items):
            yield i, fn(item)


class LocalProcessExecutor(Executor):
    """A pool of ``workers`` processes on this machine.

    At most ``2 * workers`` units are in flight, so an interrupted study has little
    queued work to cancel and the parent holds few pending results.

    A worker process that dies (killed, ``os._exit``, a crash in native code) breaks the
    whole pool (``BrokenProcessPool`` on every unit in flight), and which unit killed it
    is not known. So each unit in flight then is retried alone in a fresh one-process
    pool: a unit that was only a bystander, or whose death was transient, gives its
    result; a unit that kills its worker again is yielded as :class:`UnitLost` (recorded
    as failed). The rest of the study goes on in a fresh pool.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self, workers: int) -> ProcessPoolExecutor:
        """A pool whose workers die with this process (:func:`_worker_init`)."""
        self._pool = ProcessPoolExecutor(
            max_workers=workers, initializer=_worker_init, initargs=(os.getpid(),)
        )
        return self._pool

    def imap_unordered(self, fn, items):
        todo = iter(enumerate(items))
        limit = 2 * self.workers
        while True:
            suspects: list[int] = []
            yield from self._run_pool(fn, items, todo, limit, suspects)
            if not suspects:
                return
            for i in sorted(suspects):
                yield i, self._run_alone(fn, items[i])

    def _run_pool(self, fn, items, todo, limit, suspects):
        """Run items from ``todo`` until it is exhausted or the pool breaks; on a break,
        put the indices in flight into ``suspects``."""
        self._new_pool(self.workers)
        pending: dict = {}

        def fill() -> bool:
            """Top up the units in flight; False if the pool is broken."""
            while len(pending) < limit:
                try:
                    i, item = next(todo)
                except StopIteration:
                    return True
                try:
                    pending[self._pool.submit(fn, item)] = i
                except BrokenProcessPool:
                    suspects.append(i)  # taken from todo: it must not be lost
                    return False
            return True

        broken = not fill()
        while pending or broken:
            done, _ = wait(pending, return_when=FIRST_COMPLETED) if pending else ((), ())
            for future in done:
                i = pending.pop(future)
                if isinstance(future.exception(), BrokenProcessPool):
                    suspects.append(i)
                    broken = True
                else:
                    yield i, future.result()
            if broken:
                # Every other unit in flight fails with the pool, but some may have
                # finished just before it broke: keep those results.
                for future, i in pending.items():
                    future_done = future.done() and not future.cancelled()
                    if future_done and future.exception() is None:
                        yield i, future.result()
                    else:
                        suspects.append(i)
                self.close()
                return
            broken = not fill()
        self.close()

    def _run_alone(self, fn, item):
        """``fn(item)`` in a fresh one-process pool, or :class:`UnitLost` if it dies."""
        pool = self._new_pool(1)
        try:
            return pool.submit(fn, item).result()
        except BrokenProcessPool:
            return UnitLost(
                "its worker process died (killed, os._exit or a crash), twice: on the "
                "first run and on a retry alone"
            )
        finally:
            self.close()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def abort(self) -> None:
        """Kill the workers now (their units in flight are lost, to be redone on resume)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        # The pool has no public way to stop running work: kill its processes (they hold
        # nothing worth saving: the parent writes every result), then shut it down.
        processes = list((getattr(pool, "_processes", None) or {}).values())
        # (Taken before shutdown(), which forgets them.)
        manager = getattr(pool, "_executor_manager_thread", None)
        writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                process.kill()
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
                process.join(ABORT_JOIN_S)
        # The pool's manager thread notices the dead workers and ends; wait for it here,
        # bounded, rather than in the interpreter's exit (unbounded, interruptible).
        if manager is not None and manager is not threading.current_thread():
            manager.join(ABORT_JOIN_S)
            if manager.is_alive() and writer is not None:
                _unblock_result_reader(writer, manager)


def _unblock_result_reader(writer: Any, manager: threading.Thread) -> None:
    """Let a pool's manager thread end after its workers were killed.

    A worker killed while writing its result leaves part of a message in the result pipe,
    and the manager thread then waits forever for the rest; so does the interpreter's exit,
    which joins that thread (the double Ctrl-C hang, about 1 in 10 here). The
    parent holds the pipe's write end (``writer``) too: fill in zeros until the thread ends
    (bounded).
    The message then fails to unpickle and the thread takes the pool as broken and ends.
    """
    try:
        fd = writer.fileno()
        os.set_blocking(fd, False)
    except (OSError, ValueError):
        return
    chunk = bytes(1 << 16)
    for _ in range(int(ABORT_JOIN_S / 0.05)):
        with contextlib.suppress(OSError):  # a full pipe: the reader takes what it needs
            os.write(fd, chunk)
        manager.join(0.05)
        if not manager.is_alive():
            return


def _serial(settings: ExecutorSettings) -> Executor:
    return SerialExecutor()


def _local(settings: ExecutorSettings) -> Executor:
    return LocalProcessExecutor(settings.workers)


_FACTORIES: dict[str, Callable[[ExecutorSettings], Executor]] = {
    "serial": _serial,
    "local": _local,
}
#: Executors in modules with optional dependencies: name -> "module:factory", imported
#: when first asked for (issue 7's Dask executor lives in its own module).
_LAZY: dict[str, str] = {"dask": "jointbench.evaluation.studies.dask_executor:make_executor"}


def register_executor(name: str, factory: Callable[[ExecutorSettings], Executor]) -> None:
    """Make ``factory`` available as executor ``name``."""
    _FACTORIES[name] = factory


def names() -> list[str]:
    """Every executor name known (lazy ones included)."""
    return sorted(set(_FACTORIES) | set(_LAZY))


def make_executor(settings: ExecutorSettings) -> Executor:
    """The executor ``settings.name`` asks for.

    Raises
    ------
    ConfigError
        Unknown name, or its optional dependency is not installed.
    """
    if settings.name not in _FACTORIES and settings.name in _LAZY:
        module, _, attr = _LAZY[settings.name].partition(":")
        try:
            _FACTORIES[settings.name] = getattr(importlib.import_module(module), attr)
        except ModuleNotFoundError as e:
            if e.name == module:
                raise ConfigError(
                    f"executor {settings.name!r} is not available: this installation has no "
                    f"{module}"
                ) from None
            raise ConfigError(
                f"executor {settings.name!r} needs {e.name}, which is not installed: "
                f"pip install 'jointbench[{settings.name}]'"
            ) from None
        except (ImportError, AttributeError) as e:
            raise ConfigError(f"executor {settings.name!r} cannot be loaded: {e}") from None
    try:
        factory = _FACTORIES[settings.name]
    except KeyError:
        raise ConfigError(
            f"unknown executor {settings.name!r}; available: {', '.join(names())}"
        ) from None
    return factory(settings)
