"""Running campaign members: in a local process pool or on a Dask cluster, one attempt each.

:func:`run_members` hands the members to a :mod:`concurrent.futures` executor: a
``ProcessPoolExecutor`` on this machine (:func:`local_pool`) or the executor of a
``dask.distributed`` client (``Client(address).get_executor()``; Dask is imported only
then). Each member's directory keeps ``member.json``, one entry per attempt (time,
wall time, status, host, message). A member that fails, whatever the cause (an
invalid prior, a directory that cannot be created, a worker process killed under
it), is recorded with its error and the others carry on. A member that already has
a finished result of exactly its configuration is never run again, also when Dask
reruns a task whose worker died after the run had finished: the finished attempt is
recorded once.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import datetime as _dt
import multiprocessing
import os
import socket
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from bayes_tactile.io.errors import UserError
from bayes_tactile.io.files import (
    LockedError,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    directory_lock,
    json_or_none,
    remove_stale_temporaries,
    safe_child,
)
from bayes_tactile.workflows.campaign.members import FINISHED, Member, finished_summary


def require_distributed(scheduler: str) -> type:
    """``distributed.Client``, or a :class:`UserError` saying how to install it.

    Campaigns on a cluster need the optional ``dask`` extra; local campaigns do not.
    """
    try:
        from distributed import Client
    except ImportError as error:
        raise UserError(
            f"--scheduler {scheduler}: running on a dask.distributed cluster needs Dask, "
            f"which is not installed here ({error}); install it with "
            "pip install 'bayes_tactile[dask]', or leave out --scheduler to run on this "
            "machine's cores"
        ) from None
    return Client


@dataclasses.dataclass(frozen=True)
class MemberTask:
    """What a worker needs to run one member.

    Attributes
    ----------
    member : Member
    force : bool
        Move a stale result aside first (a ``summary.json`` that is not this member's).
    stop_after_chunks : int or None
        Passed to :func:`bayes_tactile.workflows.run.run` (interruption tests).
    command : tuple of str
        Recorded in ``summary.json``; the same for every executor.
    keep_checkpoint : bool
        Keep ``chain.h5`` once the run has finished (False saves disk in SBC).
    """

    member: Member
    force: bool = False
    stop_after_chunks: int | None = None
    command: tuple[str, ...] = ()
    keep_checkpoint: bool = True


def now() -> str:
    """The time now, UTC, ISO 8601 to the second (as attempts and states record it)."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def recorded_attempts(directory: Path, key: str | None = None) -> list[dict[str, Any]]:
    """The attempts ``directory / member.json`` records.

    None when the file cannot be read, or (``key`` given) records another member's key.
    """
    record = json_or_none(directory / "member.json")
    if not isinstance(record, dict) or key is not None and record.get("key") != key:
        return []
    return list(record.get("attempts", []))


def _record_attempt(member: Member, attempt: Mapping[str, Any]) -> None:
    atomic_write_json(
        member.directory / "member.json",
        {
            "name": member.name,
            "key": member.key,
            "settings": dict(member.settings),
            "attempts": [*recorded_attempts(member.directory, member.key), dict(attempt)],
        },
    )


def _attempt(started: str, t0: float, status: str, message: str) -> dict[str, Any]:
    return {
        "started": started,
        "wall_time_s": time.perf_counter() - t0,
        "status": status,
        "message": message,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }


def _already_finished(member: Member, summary: Mapping[str, Any], started: str, t0: float):
    """The attempt that finished ``member``: the one on record, else one recorded now.

    A run finished elsewhere (another campaign process; the same task on a Dask
    worker that died after finishing it and before reporting, so Dask ran it
    again) is one finished attempt, not two.
    """
    finished = [
        a for a in recorded_attempts(member.directory, member.key) if a.get("status") in FINISHED
    ]
    if finished:
        return {"name": member.name, **finished[-1]}
    attempt = _attempt(started, t0, summary["status"], "finished by another process")
    _record_attempt(member, attempt)
    return {"name": member.name, **attempt}


def _write_member_files(member: Member) -> None:
    """Write the member's input files and ``run.toml``, under the directory's lock.

    The lock (released before the run takes it) makes it safe to remove what a writer
    killed here left: the temporaries of these files and of ``member.json``.
    """
    directory = member.directory
    with directory_lock(directory):
        names = [name for name, _ in member.files]
        remove_stale_temporaries(directory, [*names, "run.toml", "member.json"])
        for name, data in member.files:
            target = safe_child(directory, name)
            if not target.is_file() or target.read_bytes() != data:
                atomic_write_bytes(target, data)
        run_file = directory / "run.toml"
        if not run_file.is_file() or run_file.read_text(encoding="utf-8") != member.run_file:
            atomic_write_text(run_file, member.run_file)


def _run_in_directory(task: MemberTask) -> tuple[str, str]:
    """Write the member's files and run it; return (status, message)."""
    from bayes_tactile.workflows.run import mark_run_directory, run

    member, directory = task.member, task.member.directory
    # The campaign made this run directory and puts the member's files in it: mark it
    # as a run directory first, or run() refuses a folder holding files not its own.
    mark_run_directory(directory)
    _write_member_files(member)
    outcome = run(
        member.config,
        out=directory,
        force=task.force,
        progress=False,
        stop_after_chunks=task.stop_after_chunks,
        command=list(task.command),
    )
    message = "; ".join(outcome.messages)
    if outcome.summary is None:
        return (
            "interrupted",
            message or "stopped before convergence; run the campaign again to resume",
        )
    if not task.keep_checkpoint:
        (directory / "chain.h5").unlink(missing_ok=True)
    return outcome.summary["status"], message


def execute_member(task: MemberTask) -> dict[str, Any]:
    """Run one member into its directory; never raises for a failing run.

    Returns
    -------
    dict
        ``name``, ``status`` (``converged``, ``not_converged``, ``interrupted`` or
        ``failed``), ``message``, ``wall_time_s``, ``host``, ``pid``; the same entry
        is appended to the directory's ``member.json`` (when the directory can be
        written: a member whose directory cannot be created is returned as failed
        and recorded by the caller's table only). A member whose directory another
        process holds is returned as ``interrupted``, not run and not recorded there.
    """
    from bayes_tactile.workflows.run import ResultExistsError

    member = task.member
    started, t0 = now(), time.perf_counter()
    trace = None
    try:
        member.directory.mkdir(parents=True, exist_ok=True)
        summary = finished_summary(member)
        if summary is not None and not task.force:
            return _already_finished(member, summary, started, t0)
        status, message = _run_in_directory(task)
    except ResultExistsError:
        # Another process finished it meanwhile: nothing was run here.
        summary = finished_summary(member)
        if summary is not None:
            return _already_finished(member, summary, started, t0)
        status, message = "failed", "a result of another configuration is in the way"
    except LockedError as err:
        # Another process runs this member (a worker of a campaign killed a moment ago,
        # not yet gone): nothing was attempted here, and its member.json is that
        # process's to write.
        message = f"not run in this call: {err}, then run the campaign again"
        return {"name": member.name, **_attempt(started, t0, "interrupted", message)}
    except Exception as err:  # a failing member is recorded, the campaign carries on
        status, message = "failed", f"{type(err).__name__}: {err}"
        trace = traceback.format_exc(limit=8)
    attempt = _attempt(started, t0, status, message)
    if trace:
        attempt["traceback"] = trace
    try:
        _record_attempt(member, attempt)
    except OSError as err:  # the directory itself is unusable: the caller keeps the record
        attempt["message"] = f"{message} (member.json not written: {err})"
    return {"name": member.name, **attempt}


def member_status(
    member: Member, record: Mapping[str, Any] | None = None
) -> tuple[str, str, float, int]:
    """State of a member on disk: (status, message, total wall time s, attempts).

    ``converged`` / ``not_converged`` for a finished result of this member; otherwise
    the last attempt's status (``failed``, ``interrupted``), or ``pending`` (never run).
    The wall time adds up every attempt (an interrupted member's parts).

    Parameters
    ----------
    member : Member
    record : mapping, optional
        This call's attempt (from :func:`run_members`), used when nothing is on disk
        because the member's directory could not be written.
    """
    attempts = recorded_attempts(member.directory, member.key)
    if not attempts and record is not None:
        attempts = [dict(record)]
    wall = float(sum(a.get("wall_time_s", 0.0) for a in attempts))
    summary = finished_summary(member)
    if summary is not None:
        return summary["status"], "; ".join(summary.get("messages", [])), wall, len(attempts)
    if attempts:
        last = attempts[-1]
        return last.get("status", "failed"), last.get("message", ""), wall, len(attempts)
    return "pending", "", wall, 0


def _worker_lost(member: Member, error: BaseException) -> dict[str, Any]:
    """Record (here, not in the dead worker) that the process running ``member`` died."""
    attempt = _attempt(now(), time.perf_counter(), "failed", "")
    attempt["message"] = f"worker lost: {type(error).__name__}: {error}"
    try:
        member.directory.mkdir(parents=True, exist_ok=True)
        _record_attempt(member, attempt)
    except OSError as err:
        attempt["message"] += f" (member.json not written: {err})"
    return {"name": member.name, **attempt}


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _end_with_parent() -> None:
    """A local worker's initialiser: exit once the process that started the pool has ended.

    A pool's workers would otherwise wait for tasks forever when its owner is killed
    (SIGKILL, out of memory), each holding its memory. A member cut short here is
    resumed from its checkpoint by the next call, as after any kill.
    """
    parent = multiprocessing.parent_process()
    if parent is not None:

        def exit_after_parent() -> None:
            parent.join()
            os._exit(1)

        threading.Thread(target=exit_after_parent, daemon=True).start()


def local_pool(workers: int | None = None) -> concurrent.futures.ProcessPoolExecutor:
    """The local process pool campaigns run on.

    ``workers`` processes (default :func:`available_cores`), started by a ``forkserver``
    (never forked from the caller, which may hold threads, open HDF5 files or a Dask
    client); each exits when the process that made the pool ends.
    """
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers or available_cores(),
        mp_context=multiprocessing.get_context("forkserver"),
        initializer=_end_with_parent,
    )


def _tasks(
    members: Sequence[Member],
    max_members: int | None,
    stop_after_chunks: int | None,
    command: Sequence[str],
    keep_checkpoint: bool,
) -> list[MemberTask]:
    """Tasks of the members without a finished result (at most ``max_members``)."""
    todo = []
    for member in members:
        if finished_summary(member) is not None:
            continue
        try:
            stale = (member.directory / "summary.json").exists()
        except OSError:
            stale = False
        todo.append(
            MemberTask(
                member,
                force=stale,
                stop_after_chunks=stop_after_chunks,
                command=tuple(command),
                keep_checkpoint=keep_checkpoint,
            )
        )
    return todo if max_members is None else todo[: max(0, int(max_members))]


def _outcome(future: concurrent.futures.Future) -> Any:
    """The result of a done future, or the exception it raised (or why it was cancelled)."""
    if future.cancelled():
        return concurrent.futures.CancelledError("the task was cancelled")
    error = future.exception()
    return error if error is not None else future.result()


def _outcomes(
    pool: concurrent.futures.Executor,
    renew: Callable[[], concurrent.futures.Executor] | None,
    execute: Callable[[MemberTask], dict[str, Any]],
    tasks: Sequence[MemberTask],
    window: int,
) -> Iterator[tuple[MemberTask, Any]]:
    """Run ``execute`` on every task, at most ``window`` at once; yield (task, outcome).

    The outcome is ``execute``'s return value or the exception it raised. A worker
    process that dies (SIGKILL, out of memory, a segmentation fault) breaks a local
    pool and every task in flight with it. ``renew`` then makes a new pool, and the
    tasks that were in flight run again one at a time, each alone in it: one that
    breaks the pool again, alone, comes back as a ``BrokenProcessPool`` error that
    says so; the others finish. A task is thus run at most twice and never blamed for another's
    death. Without ``renew`` (a pool the caller made) the error is raised. Tasks not
    yet started when the consumer stops early are cancelled.
    """
    queue = collections.deque(tasks)
    suspects: collections.deque[MemberTask] = collections.deque()
    running: dict[concurrent.futures.Future, MemberTask] = {}
    alone = False  # the task in flight is a suspect, run by itself

    def submit(task: MemberTask) -> None:
        try:
            future = pool.submit(execute, task)
        except BrokenProcessPool as err:  # the pool broke after its last task finished
            future = concurrent.futures.Future()
            future.set_exception(err)
        running[future] = task

    try:
        while queue or suspects or running:
            if suspects:
                if not running:
                    submit(suspects.popleft())
                    alone = True
            else:
                alone = False
                while queue and len(running) < window:
                    submit(queue.popleft())
            done, _ = concurrent.futures.wait(
                running, return_when=concurrent.futures.FIRST_COMPLETED
            )
            broken = [e for e in map(_outcome, done) if isinstance(e, BrokenProcessPool)]
            if broken:
                if renew is None:
                    raise broken[0]
                # Every task in flight fails with the pool, shortly.
                done, _ = concurrent.futures.wait(running)
                pool.shutdown(wait=True, cancel_futures=True)
                pool = renew()
            for future in done:
                task, outcome = running.pop(future), _outcome(future)
                if not isinstance(outcome, BrokenProcessPool):
                    yield task, outcome
                elif alone:
                    yield task, BrokenProcessPool(f"{outcome} (twice, the second time alone)")
                else:
                    suspects.append(task)
    finally:
        for future in running:
            future.cancel()


def run_members(
    members: Sequence[Member],
    *,
    executor: concurrent.futures.Executor | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    max_members: int | None = None,
    stop_after_chunks: int | None = None,
    command: Sequence[str] = (),
    keep_checkpoint: bool = True,
    description: str = "members",
    execute: Callable[[MemberTask], dict[str, Any]] = execute_member,
) -> dict[str, dict[str, Any]]:
    """Run every member that has no finished result; return this call's records by name.

    Parameters
    ----------
    members : sequence of Member
    executor : concurrent.futures.Executor, optional
        Run on this executor (left open): a ``ProcessPoolExecutor`` (see
        :func:`local_pool`) or a ``dask.distributed`` client's
        ``client.get_executor(pure=False)``. A process pool passed here is not
        replaced if a worker dies: the ``BrokenProcessPool`` error is raised.
        Otherwise an executor is made only if something is left to run, and closed
        after: a client of the scheduler at ``scheduler``, else :func:`local_pool`.
    scheduler : str, optional
        Address of a dask.distributed scheduler, e.g. ``"tcp://10.0.0.5:8786"``.
        Every worker must see the members' directories at the same path.
    workers : int, optional
        Local processes (default :func:`available_cores`); with a scheduler or an
        executor, the most members in flight at once (default: the cluster's
        threads; with an executor, every member).
    progress : bool
        A progress bar over members (tqdm).
    max_members : int, optional
        Start at most this many members in this call (the rest stay pending).
    stop_after_chunks : int, optional
        Interrupt every member after this many chunks (tests of resuming).
    command : sequence of str
        Recorded in each summary.
    keep_checkpoint : bool
        Keep ``chain.h5`` after a member finishes.
    description : str
        Progress bar label.
    execute : callable
        What a worker runs per member: :func:`execute_member`, or a module-level
        function that wraps it (the fault tests pass one that kills its own process).

    Raises
    ------
    KeyboardInterrupt
        Propagated after cancelling the members not yet started.
    OSError
        No scheduler answers at ``scheduler`` within 30 s.
    """
    todo = _tasks(members, max_members, stop_after_chunks, command, keep_checkpoint)
    records: dict[str, dict[str, Any]] = {}
    if not todo:
        return records

    from bayes_tactile.io.progress import progress_bar

    with contextlib.ExitStack() as stack:
        renew = None
        if executor is not None:
            pool, window = executor, workers or len(todo)
        elif scheduler:
            client_class = require_distributed(scheduler)
            client = stack.enter_context(client_class(scheduler, timeout=30, set_as_default=False))
            # pure=False: two identical tasks are two runs (Dask would otherwise merge them).
            pool = client.get_executor(pure=False)
            window = workers or max(1, sum(client.nthreads().values()))
        else:
            window = workers or available_cores()

            def renew() -> concurrent.futures.Executor:
                new = local_pool(window)
                stack.callback(new.shutdown, wait=True, cancel_futures=True)
                return new

            pool = renew()
        bar = stack.enter_context(
            progress_bar(
                total=len(members),
                initial=len(members) - len(todo),
                desc=description,
                unit="run",
                disable=not progress,
                leave=True,
            )
        )
        failed = 0
        for task, result in _outcomes(pool, renew, execute, todo, window):
            if isinstance(result, KeyboardInterrupt):
                raise result
            if isinstance(result, BaseException):
                # The worker itself died (killed process, lost Dask worker): record it here.
                result = _worker_lost(task.member, result)
            records[task.member.name] = result
            failed += result["status"] == "failed"
            bar.update(1)
            if failed:
                bar.set_postfix(failed=failed)
    return records
