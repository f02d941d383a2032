"""Independent jobs run on every core by forked helper processes, results in job order.

:func:`run_jobs` is how the report (``jointbench report DIR``) spreads work it would
otherwise do one job after another: the derived tables' independent steps, the
verdict's mixed-model fits and the figures. The helpers are forked from this process
once its inputs are in memory, so a job is a plain callable (a closure over tables of
millions of rows) that is never pickled; only its result travels back, through a pipe.

Guarantees:

* **the serial result.** The results are those of ``[job() for job in jobs]``, in job
  order, whichever process ran which job. With ``workers=1`` (or one job, or no ``fork``
  on the platform) that is exactly what runs.
* **the serial error.** When jobs fail, the exception raised is that of the first
  failing job in job order, as the serial loop would raise; no job after it is started
  once its failure is known. An exception that cannot be pickled comes back as a
  :class:`JobError` with the same message.
* **no process left behind.** A helper that is still running when this process leaves
  :func:`run_jobs` (an error, Ctrl-C) is terminated and reaped. Helpers ignore SIGINT:
  Ctrl-C interrupts this process, which then ends them.

Jobs must not depend on each other's side effects (each writes its own files, if any).
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import signal
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from jointbench.types.errors import JointbenchError

R = TypeVar("R")

#: At most this many processes in all (this one included): the machines the report
#: targets (CI, a laptop) have 2 cores, and a third process only contends.
MAX_WORKERS = 2
#: Seconds a terminated helper is given to exit before it is killed.
_REAP_S = 2.0


class JobError(JointbenchError):
    """A job failed in a helper with an exception that could not be sent back as is."""


def default_workers() -> int:
    """Processes to use: the usable CPUs (this process's affinity), at most :data:`MAX_WORKERS`."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # no sched_getaffinity (macOS)
        cpus = os.cpu_count() or 1
    return max(1, min(MAX_WORKERS, cpus))


def can_fork() -> bool:
    """Whether helpers can be forked here (POSIX ``fork`` start method)."""
    return "fork" in multiprocessing.get_all_start_methods()


def run_jobs(
    jobs: Sequence[Callable[[], R]],
    workers: int | None = None,
    first_here: Callable[[], object] | None = None,
) -> list[R]:
    """Run every job once and return their results in job order.

    Parameters
    ----------
    jobs : sequence of callables
        Each takes no argument. Its result must be picklable (it may come back from a
        helper process); a job run in this process returns it as is.
    workers : int, optional
        Processes in all, this one included (default :func:`default_workers`). 1 runs the
        jobs here, one after another.
    first_here : callable, optional
        Run once in this process, and only here, before it takes its first job (the
        helpers are already at work meanwhile): preparation that this process needs
        afterwards, such as importing what its next round of jobs uses, done while the
        other cores run jobs. Its result is dropped; its error is raised (the helpers are
        ended first).

    Returns
    -------
    list
        ``[job() for job in jobs]``.

    Raises
    ------
    BaseException
        The exception of the first failing job, in job order.
    """
    jobs = list(jobs)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be at least 1, got {workers}")
    helpers = min(workers, len(jobs)) - 1
    if helpers <= 0 or not can_fork():
        if first_here is not None:
            first_here()
        return [job() for job in jobs]
    return _run_forked(jobs, helpers, first_here)


def _run_forked(
    jobs: list[Callable[[], Any]], helpers: int, first_here: Callable[[], object] | None
) -> list[Any]:
    ctx = multiprocessing.get_context("fork")
    # The next job to start, shared by every process: a process takes a job when it is
    # free, so a long job does not hold up the ones queued behind it.
    counter = ctx.Value("l", 0)
    n = len(jobs)
    done: dict[int, Any] = {}
    failed: dict[int, BaseException] = {}
    procs, conns, readers = [], [], []
    ended: list[bool] = []  # per helper: whether it sent its final None
    finished = False  # whether every outcome arrived (else: an error, Ctrl-C)
    try:
        for _ in range(helpers):
            receive, send = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_helper, args=(jobs, counter, send, os.getpid()), daemon=True)
            proc.start()
            send.close()  # the helper's end: EOF here once the helper is gone
            procs.append(proc)
            conns.append(receive)
        # Each helper's results are received as they come, by a thread: a helper whose
        # result fills the pipe would otherwise wait for this process's own jobs to end.
        ended = [False] * helpers
        for k, conn in enumerate(conns):
            reader = threading.Thread(
                target=_collect, args=(conn, done, failed, counter, n, ended, k), daemon=True
            )
            reader.start()
            readers.append(reader)
        if first_here is not None:
            first_here()
        while (i := _next(counter, n)) is not None:
            try:
                done[i] = jobs[i]()
            except Exception as e:  # noqa: BLE001 - re-raised below, in job order
                failed[i] = e
                _stop(counter, n)
        for reader in readers:
            reader.join()
        finished = True
    finally:
        for proc in procs:
            _reap(proc, graceful=finished)
        for reader in readers:
            reader.join()  # the pipes are closed now: each returns
        for conn in conns:
            conn.close()
    for proc, clean in zip(procs, ended, strict=True):
        if not clean:
            # Killed or crashed mid-job: that job's result is missing, so the run fails
            # (after any job failure before it, which the serial loop would raise first).
            failed[n + len(failed)] = JobError(
                f"a helper process ended unexpectedly (exit code {proc.exitcode})"
            )
    if failed:
        raise failed[min(failed)]
    return [done[i] for i in range(n)]


def _next(counter, n: int) -> int | None:
    """The next job's index, or None when every job has been taken."""
    with counter.get_lock():
        i = counter.value
        if i >= n:
            return None
        counter.value = i + 1
    return i


def _stop(counter, n: int) -> None:
    """No job is started after this (a job failed: the serial loop would stop there)."""
    with counter.get_lock():
        counter.value = n


def _helper(jobs: list[Callable[[], Any]], counter, send, parent: int) -> None:
    """A helper's loop: take jobs until none is left, send each outcome, then None."""
    # Ctrl-C reaches the whole process group: the parent handles it and ends helpers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Terminated means end now, whatever handler the parent had (a study's raises).
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _end_with_parent(parent)
    n = len(jobs)
    try:
        while (i := _next(counter, n)) is not None:
            try:
                message = (i, True, jobs[i]())
            except Exception as e:  # noqa: BLE001 - sent to the parent, raised there
                _stop(counter, n)
                message = (i, False, _sendable(e))
            try:
                send.send(message)
            except (pickle.PicklingError, TypeError, AttributeError) as e:
                _stop(counter, n)
                send.send((i, False, JobError(f"job {i}: result cannot be sent back ({e})")))
        send.send(None)
    except OSError:
        return  # the parent is gone (its end of the pipe closed): nobody to tell
    finally:
        send.close()


def _end_with_parent(parent: int) -> None:
    """Have the kernel end this helper if the parent dies (killed, say), where it can.

    Linux's ``PR_SET_PDEATHSIG``; elsewhere a helper whose parent died stops at its
    next result, when the pipe is found closed.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # it died before the request was made
        os._exit(1)


def _sendable(error: Exception) -> Exception:
    """``error`` itself if it survives pickling, else a :class:`JobError` with its message."""
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:  # noqa: BLE001 - anything pickling raises
        return JobError(str(error))
    return error


def _collect(conn, done: dict, failed: dict, counter, n: int, ended: list, k: int) -> None:
    """Receive helper ``k``'s outcomes until its final None (``ended[k]``) or its end."""
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the helper is gone (or its pipe closed on exit)
            return
        if message is None:
            ended[k] = True
            return
        i, ok, value = message
        if ok:
            done[i] = value
        else:
            failed[i] = value
            _stop(counter, n)


def _reap(proc, graceful: bool) -> None:
    """Make sure a helper is gone: joined if it is ending by itself (``graceful``: it sent
    everything), else terminated at once (then killed if it lingers)."""
    if graceful:
        proc.join(timeout=_REAP_S)
    if proc.is_alive():
        proc.terminate()
        proc.join(_REAP_S)
    if proc.is_alive():
        proc.kill()
        proc.join()
