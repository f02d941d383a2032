"""The ``dask`` executor: a study's units on a Dask distributed cluster.

``[executor] name = "dask"`` (or ``--executor dask``) with ``scheduler =
"tcp://HOST:PORT"`` (``--scheduler``) connects to an existing cluster
(:class:`distributed.Client`); with no address it starts a
:class:`distributed.LocalCluster` on this machine: ``workers`` worker processes of one
thread each, scheduler and workers on loopback (127.0.0.1), no dashboard. Needs the
optional extra: ``pip install 'jointbench[dask]'``.

Every worker must be able to import the same jointbench (and its data paths must be
readable there): units are sent as :class:`~jointbench.evaluation.studies.units.UnitSpec` and run
by :func:`jointbench.evaluation.studies.runner.run_unit`, which is importable, pure and seeds its
own generator, so the results are those of the local executor, number for number.

A unit whose worker dies is rescheduled by Dask on another worker; after
``distributed.scheduler.allowed-failures`` deaths (Dask's default, 3) Dask gives up on it
(:class:`distributed.KilledWorker`) and the unit is yielded as
:class:`~jointbench.evaluation.studies.executors.UnitLost`, recorded as failed; the study goes on.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import distributed  # the optional dependency: its absence is reported by make_executor

from jointbench.estimators.registry import ConfigError
from jointbench.evaluation.studies.executors import Executor, ExecutorSettings, UnitLost

#: Seconds to wait for an existing scheduler to answer before giving up.
CONNECT_TIMEOUT_S = 10


def _worker_jointbench() -> str:
    """Runs on each worker: where jointbench is imported from there (or raises)."""
    return str(importlib.import_module("jointbench").__file__)


class DaskExecutor(Executor):
    """Units as Dask futures, yielded as they finish.

    Parameters
    ----------
    workers : int
        Worker processes of the LocalCluster started when ``scheduler`` is empty
        (ignored with a scheduler: the cluster has its own).
    scheduler : str
        Address of an existing scheduler (``tcp://host:8786``), or ``""``.

    Raises
    ------
    ConfigError
        The scheduler cannot be reached, or its workers cannot import jointbench.
    """

    def __init__(self, workers: int, scheduler: str = "") -> None:
        self.workers = workers
        self.scheduler = scheduler
        self._cluster: distributed.LocalCluster | None = None
        self._futures: list[distributed.Future] = []
        if scheduler:
            try:
                self._client = distributed.Client(
                    scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False
                )
            except (OSError, TimeoutError, ValueError) as e:
                raise ConfigError(
                    f"executor.scheduler: cannot connect to the Dask scheduler at "
                    f"{scheduler!r}: {e}"
                ) from None
        else:
            self._cluster = distributed.LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
            )
            self._client = distributed.Client(self._cluster, set_as_default=False)
        self._check_workers()

    @property
    def client(self) -> distributed.Client:
        """The client this executor submits through."""
        return self._client

    def _check_workers(self) -> None:
        """Fail early, in one line, when a worker cannot import jointbench."""
        try:
            self._client.run(_worker_jointbench)
        except (ImportError, OSError) as e:
            self.close()
            raise ConfigError(
                f"executor.scheduler: the Dask workers at {self.scheduler!r} cannot import "
                f"jointbench ({e}); install it on every worker (pip install 'jointbench[dask]')"
            ) from None

    def imap_unordered(
        self, fn: Callable[[Any], Any], items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Yield ``(index, fn(item))`` as each unit finishes on the cluster."""
        # pure=False: every unit runs (Dask would otherwise merge identical calls).
        self._futures = [self._client.submit(fn, item, pure=False) for item in items]
        index = {f.key: i for i, f in enumerate(self._futures)}
        for future in distributed.as_completed(self._futures, loop=self._client.loop):
            i = index[future.key]
            try:
                result = future.result()
            except distributed.KilledWorker as e:
                result = UnitLost(f"worker processes died running this unit ({e})")
            future.release()  # results are saved by the caller: keep none on the cluster
            yield i, result
        self._futures = []

    def close(self) -> None:
        """Cancel what has not finished, disconnect, and stop a LocalCluster we started."""
        if self._futures:
            self._client.cancel(self._futures)
            self._futures = []
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def make_executor(settings: ExecutorSettings) -> Executor:
    """The factory :func:`.executors.make_executor` calls for ``dask``."""
    return DaskExecutor(settings.workers, settings.scheduler)
