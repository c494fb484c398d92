"""Where campaign members run: one interface, a local process pool or a Dask cluster.

A campaign (and a simulation-based calibration, which is a campaign) hands its
members to :meth:`Executor.imap_unordered` and reads ``(index, result)`` pairs as
members finish. Two implementations share that code path:

* :class:`LocalExecutor`: a :class:`concurrent.futures.ProcessPoolExecutor` on this
  machine, with the ``forkserver`` start method. Workers are forked from a clean
  server process (never from the caller, which may hold threads, open HDF5 files or
  a Dask client), and the server imports what a member's run needs once, so a
  worker starts in milliseconds. With as many workers as cores, a worker's runs do
  not overlap their sampling with their decisions
  (:func:`~bayes_tactile.inference.sampler.lockstep.set_overlap`): no core is spare.
* :class:`DaskExecutor`: an existing ``dask.distributed`` cluster, reached through
  ``Client(address)``. Every worker must see the campaign's output folder at the
  same path (a shared file system), since members write their run directories
  themselves.

At most ``window`` members are in flight at a time (default: the number of
workers), so a member that waits in a queue has not been shipped yet and a large
campaign does not pickle all of its tasks up front. A task that raises comes back
as the exception object instead of a result; the caller records it and carries on.
A local worker that dies takes its pool down: the pool is rebuilt and the lost
tasks run again (see :meth:`Executor.imap_unordered`), so one member that is
killed or crashes fails alone.
"""

from __future__ import annotations

import abc
import collections
import concurrent.futures
import concurrent.futures.process
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = [
    "Executor",
    "LocalExecutor",
    "DaskExecutor",
    "WorkerLostError",
    "make_executor",
    "WORKER_PRELOAD",
    "available_cores",
]

#: Modules the forkserver imports once, before it forks any worker: what a member's
#: run imports, and no more. A run writes posterior.nc without ArviZ, whose import
#: (about 1-2 s) would otherwise delay the first fit of every campaign.
WORKER_PRELOAD = [
    "bayes_tactile.workflows.campaign.execute",
    "bayes_tactile.workflows.run",
]


class WorkerLostError(RuntimeError):
    """The process running a task died (killed, out of memory, crashed), the task alone in it."""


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

    def _lost(self, outcome: Any) -> bool:
        """Whether ``outcome`` says the workers died and must be replaced (see :meth:`_rebuild`)."""
        return False

    def _rebuild(self) -> str:
        """Replace dead workers; return why they died (for the member it is blamed on)."""
        raise NotImplementedError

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
            (also a worker that died: :class:`WorkerLostError`, Dask's ``KilledWorker``).

        Notes
        -----
        A worker process that dies (SIGKILL, out of memory, a segmentation fault)
        breaks a local pool, and every task in flight with it. The pool is rebuilt,
        and the tasks that were in flight run again one at a time, each alone in
        the pool: one that kills its worker again, alone, is the culprit and comes
        back as :class:`WorkerLostError`; the others finish. Every task is thus run
        at most twice, and a task is never blamed for another one's death.

        If the consumer stops early (an exception, ``KeyboardInterrupt``, ``break``),
        the tasks not yet started are cancelled.
        """
        window = max(1, int(window if window is not None else self.workers))
        pending = iter(enumerate(tasks))
        running: dict[Any, tuple[int, Any]] = {}
        suspects: collections.deque[tuple[int, Any]] = collections.deque()
        alone = False  # the task in flight is a suspect, run by itself

        def fill() -> None:
            nonlocal alone
            if suspects:
                if not running:
                    index, task = suspects.popleft()
                    running[self._submit(fn, task)] = (index, task)
                    alone = True
                return
            alone = False
            while len(running) < window:
                try:
                    index, task = next(pending)
                except StopIteration:
                    return
                running[self._submit(fn, task)] = (index, task)

        try:
            fill()
            while running:
                done = self._wait_first(set(running))
                if any(self._lost(self._outcome(f)) for f in done):
                    # The pool is broken: every task in flight fails with it shortly.
                    done = self._wait_all(set(running))
                    reason = self._rebuild()
                    for future in done:
                        index, task = running.pop(future)
                        outcome = self._outcome(future)
                        if not self._lost(outcome):
                            yield index, outcome
                        elif alone:
                            yield (
                                index,
                                WorkerLostError(
                                    f"{reason} while running it, twice (the second time alone "
                                    "in a new pool)"
                                ),
                            )
                        else:
                            suspects.append((index, task))
                    alone = False
                else:
                    for future in done:
                        index, _ = running.pop(future)
                        yield index, self._outcome(future)
                fill()
        finally:
            if running:
                self._cancel(set(running))

    def _wait_all(self, futures: set[Any]) -> set[Any]:
        """Block until every one of ``futures`` is done; return them."""
        done: set[Any] = set()
        while futures - done:
            done |= self._wait_first(futures - done)
        return done


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _start_worker(overlap: bool) -> None:
    """A local worker's initialiser: the overlap setting, and an end with the pool's owner.

    ``overlap``: whether the worker's runs overlap sampling and decisions.
    """
    from bayes_tactile.inference.sampler.lockstep import set_overlap

    set_overlap(overlap)
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_end_with, args=(parent,), daemon=True).start()


def _end_with(parent: Any) -> None:
    """Exit once ``parent`` has ended (killed, out of memory).

    Its pool's workers would otherwise wait for tasks forever, each holding its memory
    and the forkserver with it. A member cut short here is resumed from its
    checkpoint by the next call, as after any kill.
    """
    parent.join()
    os._exit(1)


class LocalExecutor(Executor):
    """A process pool on this machine (``forkserver`` start method).

    Parameters
    ----------
    workers : int, optional
        Processes (default: :func:`available_cores`).
    """

    def __init__(self, workers: int | None = None) -> None:
        n = int(workers) if workers is not None else available_cores()
        if n < 1:
            raise ValueError(f"workers = {workers!r}: must be at least 1")
        self._workers = n
        self._context = multiprocessing.get_context("forkserver")
        # Effective only before the server starts (the first pool of this process).
        self._context.set_forkserver_preload(WORKER_PRELOAD)
        self._pool = self._new_pool()
        self._processes: dict[int, Any] = {}
        self.description = f"local process pool ({n} worker{'s' if n > 1 else ''}, forkserver)"

    def _new_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        return concurrent.futures.ProcessPoolExecutor(
            max_workers=self._workers,
            mp_context=self._context,
            initializer=_start_worker,
            initargs=(self._workers < available_cores(),),
        )

    @property
    def workers(self) -> int:
        """Number of processes."""
        return self._workers

    def _submit(self, fn, task):
        try:
            future = self._pool.submit(fn, task)
        except concurrent.futures.process.BrokenProcessPool as err:
            future = concurrent.futures.Future()
            future.set_exception(err)
        # The worker processes (for the exit status of one that dies); the pool
        # starts them on demand, so the set is read after every submission.
        self._processes.update(getattr(self._pool, "_processes", None) or {})
        return future

    def _wait_first(self, futures):
        done, _ = concurrent.futures.wait(futures, return_when=concurrent.futures.FIRST_COMPLETED)
        return done

    def _outcome(self, future):
        error = future.exception()
        return error if error is not None else future.result()

    def _lost(self, outcome):
        return isinstance(outcome, concurrent.futures.process.BrokenProcessPool)

    def _rebuild(self) -> str:
        """A new pool in place of the broken one; the dead worker's exit status as the reason."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        # The pool terminates (SIGTERM) the survivors of a broken pool; the dead one
        # has another status: a signal (negative) or the code it exited with.
        codes = [
            p.exitcode
            for p in self._processes.values()
            if p.exitcode not in (None, 0, -signal.SIGTERM)
        ]
        self._processes = {}
        self._pool = self._new_pool()
        if not codes:
            return "the worker process died"
        code = codes[0]
        if code < 0:
            name = signal.Signals(-code).name
            hint = " (as when the system runs out of memory)" if -code == signal.SIGKILL else ""
            return f"the worker process was killed by {name}{hint}"
        return f"the worker process exited with status {code}"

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
