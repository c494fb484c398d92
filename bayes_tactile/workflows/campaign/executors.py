"""Where campaign members run: one interface, a local process pool or a Dask cluster.

A campaign (and a simulation-based calibration, which is a campaign) hands its
members to :meth:`Executor.imap_unordered` and reads ``(index, result)`` pairs as
members finish. Two implementations share that code path:

* :class:`LocalExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` on this
  machine, with the ``forkserver`` start method. Workers are forked from a clean
  server process (never from the caller, which may hold threads, open HDF5 files or
  a Dask client), and the server imports the numerical stack once, so a worker
  starts in milliseconds rather than the seconds an import of ArviZ takes.
* :class:`DaskExecutor`: an existing ``dask.distributed`` cluster, reached through
  ``Client(address)``. Every worker must see the campaign's output folder at the
  same path (a shared file system), since members write their run directories
  themselves.

At most ``window`` members are in flight at a time (default: the number of
workers), so a member that waits in a queue has not been shipped yet and a large
campaign does not pickle all of its tasks up front. A task that raises comes back
as the exception object instead of a result; the caller records it and carries on.
"""

from __future__ import annotations

import abc
import concurrent.futures
import concurrent.futures.process
import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["Executor", "LocalExecutor", "DaskExecutor", "make_executor", "WORKER_PRELOAD"]

#: Modules the forkserver imports once, before it forks any worker.
WORKER_PRELOAD = ["bayes_tactile.workflows.campaign.core", "bayes_tactile.workflows.run", "arviz"]


class Executor(abc.ABC):
    """Runs picklable ``fn(task)`` calls in parallel; see :meth:`imap_unordered`.

    Use as a context manager (``with make_executor(...) as ex:``) so workers and
    connections are released.
    """

    #: Short description for logs and reports, e.g. ``"local pool (2 workers)"``.
    description: str = ""

    @property
    @abc.abstractmethod
    def workers(self) -> int:
        """Number of tasks the executor can run at once."""

    @abc.abstractmethod
    def _submit(self, fn: Callable[[Any], Any], task: Any) -> Any:
        """Start ``fn(task)``; return a future."""

    @abc.abstractmethod
    def _wait_first(self, futures: set[Any]) -> set[Any]:
        """Block until at least one of ``futures`` is done; return the done ones."""

    @abc.abstractmethod
    def _outcome(self, future: Any) -> Any:
        """Return the result of a done future, or the exception it raised."""

    def _cancel(self, futures: set[Any]) -> None:
        for future in futures:
            future.cancel()

    def close(self) -> None:  # noqa: B027 (optional hook: not every executor holds resources)
        """Release the workers (or the connection)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def imap_unordered(
        self, fn: Callable[[Any], Any], tasks: Iterable[Any], *, window: int | None = None
    ) -> Iterator[tuple[int, Any]]:
        """Run ``fn`` on every task; yield ``(index, result)`` in order of completion.

        Parameters
        ----------
        fn : callable
            A module-level function (it is pickled by reference).
        tasks : iterable
            Picklable arguments, one call each; ``index`` is the position here.
        window : int, optional
            Tasks in flight at once (default :attr:`workers`).

        Yields
        ------
        (int, object)
            The task's index and ``fn``'s return value, or the exception it raised
            (also a worker that died: ``BrokenProcessPool``, Dask's ``KilledWorker``).

        Notes
        -----
        If the consumer stops early (an exception, ``KeyboardInterrupt``, ``break``),
        the tasks not yet started are cancelled.
        """
        window = max(1, int(window if window is not None else self.workers))
        pending = iter(enumerate(tasks))
        running: dict[Any, int] = {}

        def fill() -> None:
            while len(running) < window:
                try:
                    index, task = next(pending)
                except StopIteration:
                    return
                running[self._submit(fn, task)] = index

        try:
            fill()
            while running:
                for future in self._wait_first(set(running)):
                    index = running.pop(future)
                    yield index, self._outcome(future)
                fill()
        finally:
            if running:
                self._cancel(set(running))


class LocalExecutor(Executor):
    """A process pool on this machine (``forkserver`` start method).

    Parameters
    ----------
    workers : int, optional
        Processes (default ``os.cpu_count()``).
    """

    def __init__(self, workers: int | None = None) -> None:
        n = int(workers) if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ValueError(f"workers = {workers!r}: must be at least 1")
        self._workers = n
        context = multiprocessing.get_context("forkserver")
        # Effective only before the server starts (the first pool of this process).
        context.set_forkserver_preload(WORKER_PRELOAD)
        self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=n, mp_context=context)
        self.description = f"local process pool ({n} worker{'s' if n > 1 else ''}, forkserver)"

    @property
    def workers(self) -> int:
        """Number of processes."""
        return self._workers

    def _submit(self, fn, task):
        try:
            return self._pool.submit(fn, task)
        except concurrent.futures.process.BrokenProcessPool as err:
            # A worker died (killed, out of memory): the pool takes no more work, and
            # every task left is reported with that error instead of stopping the caller.
            future: concurrent.futures.Future = concurrent.futures.Future()
            future.set_exception(err)
            return future

    def _wait_first(self, futures):
        done, _ = concurrent.futures.wait(futures, return_when=concurrent.futures.FIRST_COMPLETED)
        return done

    def _outcome(self, future):
        error = future.exception()
        return error if error is not None else future.result()

    def close(self) -> None:
        """Shut the pool down (queued tasks are cancelled, running ones finish)."""
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """An existing ``dask.distributed`` cluster.

    Parameters
    ----------
    address : str
        The scheduler's address, e.g. ``"tcp://10.0.0.5:8786"`` (what ``dask
        scheduler`` prints, or ``LocalCluster.scheduler_address``).
    timeout : float
        Seconds to wait for the scheduler.

    Raises
    ------
    OSError
        No scheduler answers at ``address`` within ``timeout``.
    """

    def __init__(self, address: str, *, timeout: float = 30.0) -> None:
        from distributed import Client

        self.address = address
        self._client = Client(address, timeout=timeout, set_as_default=False)
        self._completed = None
        self.description = f"dask.distributed cluster at {address}"

    @property
    def workers(self) -> int:
        """Threads across the cluster's workers now (at least 1)."""
        threads = self._client.nthreads()
        return max(1, sum(threads.values()))

    def _submit(self, fn, task):
        from distributed import as_completed

        # pure=False: two identical tasks are two runs (Dask would otherwise merge them).
        future = self._client.submit(fn, task, pure=False)
        if self._completed is None:
            # This client's loop: distributed.wait would look for a default client.
            self._completed = as_completed(loop=self._client.loop)
        self._completed.add(future)
        return future

    def _wait_first(self, futures):
        while True:
            batch = [next(self._completed), *self._completed.next_batch(block=False)]
            done = {f for f in batch if f in futures}  # leftovers of an abandoned call are skipped
            if done:
                return done

    def _outcome(self, future):
        if future.status == "error":
            return future.exception()
        if future.status == "cancelled":
            return concurrent.futures.CancelledError(f"task {future.key} was cancelled")
        return future.result()

    def close(self) -> None:
        """Close the connection (the cluster keeps running)."""
        self._client.close()


def make_executor(scheduler: str | None = None, workers: int | None = None) -> Executor:
    """Return a :class:`DaskExecutor` for ``scheduler``, else a :class:`LocalExecutor`."""
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
