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

Another executor is one factory ``(settings) -> Executor`` registered with
:func:`register_executor`, or named in ``_LAZY`` (``"name": "module:factory"``) when it
lives in a module with optional dependencies (Dask).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

from jointbench.estimators.registry import ConfigError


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
    """Runs a function over items; a context manager owning its workers."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release workers (and cancel what has not started)."""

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
        self._pool = ProcessPoolExecutor(max_workers=self.workers)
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

    @staticmethod
    def _run_alone(fn, item):
        """``fn(item)`` in a fresh one-process pool, or :class:`UnitLost` if it dies."""
        with ProcessPoolExecutor(max_workers=1) as pool:
            try:
                return pool.submit(fn, item).result()
            except BrokenProcessPool:
                return UnitLost(
                    "its worker process died (killed, os._exit or a crash), twice: on the "
                    "first run and on a retry alone"
                )

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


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
