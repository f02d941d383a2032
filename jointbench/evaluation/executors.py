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

Another executor is one factory ``(settings) -> Executor`` registered with
:func:`register_executor`, or named in ``_LAZY`` (``"name": "module:factory"``) when it
lives in a module with optional dependencies (Dask).
"""

from __future__ import annotations

import importlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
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
        """Yield ``(index into items, fn(item))`` as each call finishes."""


class SerialExecutor(Executor):
    """Every unit in this process, in order."""

    def imap_unordered(self, fn, items):
        for i, item in enumerate(items):
            yield i, fn(item)


class LocalProcessExecutor(Executor):
    """A pool of ``workers`` processes on this machine.

    At most ``2 * workers`` units are in flight, so an interrupted study has little
    queued work to cancel and the parent holds few pending results.
    """

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool: ProcessPoolExecutor | None = None

    def imap_unordered(self, fn, items):
        self._pool = ProcessPoolExecutor(max_workers=self.workers)
        pending: dict = {}
        todo = iter(enumerate(items))
        limit = 2 * self.workers

        def fill() -> None:
            while len(pending) < limit:
                try:
                    i, item = next(todo)
                except StopIteration:
                    return
                pending[self._pool.submit(fn, item)] = i

        fill()
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                i = pending.pop(future)
                yield i, future.result()
            fill()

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
_LAZY: dict[str, str] = {"dask": "jointbench.evaluation.dask_executor:make_executor"}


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
