"""Running campaign members: in a local process pool or on a Dask cluster, one attempt each.

:func:`run_members` hands the members to a :mod:`concurrent.futures` executor: a
``ProcessPoolExecutor`` on this machine (:func:`local_pool`) or the executor of a
``dask.distributed`` client (Dask is imported only then). Each member's directory
keeps ``member.json``, one entry per attempt (time, wall time, status, host,
message). A member that fails, whatever the cause (an invalid prior, a directory
that cannot be created, a worker process killed under it), is recorded with its
error and the others carry on. A member with a finished result of exactly its
configuration is never run again, also when Dask reruns a task whose worker died
after the run had finished: the finished attempt is recorded once.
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
    """``distributed.Client``, or a :class:`UserError` saying how to install the ``dask`` extra."""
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

    ``force`` moves a stale result (a ``summary.json`` not this member's) aside first;
    ``stop_after_chunks`` is passed to :func:`bayes_tactile.workflows.run.run`;
    ``command`` is recorded in ``summary.json``; ``keep_checkpoint`` False deletes
    ``chain.h5`` once the run has finished.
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
    """The attempts ``directory / member.json`` records (none if unreadable or of another key)."""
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


def _recorded(member: Member, attempt: dict[str, Any]) -> dict[str, Any]:
    """Append ``attempt`` to ``member.json`` (or say in its message why not); return the record."""
    try:
        member.directory.mkdir(parents=True, exist_ok=True)
        _record_attempt(member, attempt)
    except OSError as err:  # the directory itself is unusable: the caller keeps the record
        attempt["message"] += f" (member.json not written: {err})"
    return {"name": member.name, **attempt}


def _already_finished(member: Member, summary: Mapping[str, Any], started: str, t0: float):
    """The attempt that finished ``member``: the one on record, else one recorded now.

    A run finished elsewhere (another campaign process, or a Dask worker that died
    after finishing and before reporting) is one finished attempt, not two.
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
    """Write the member's input files and ``run.toml`` under the directory's lock.

    The lock makes it safe to remove the temporaries a writer killed here left.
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
    # Marked first, or run() refuses a folder holding files not its own.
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
    """Run one member into its directory and record the attempt; never raises for a failing run.

    Returns ``name``, ``status`` (``converged``, ``not_converged``, ``interrupted`` or
    ``failed``), ``message``, ``wall_time_s``, ``host`` and ``pid``. A member whose
    directory another process holds is returned as ``interrupted``, not run and not
    recorded.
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
    except ResultExistsError:  # another process finished it meanwhile
        summary = finished_summary(member)
        if summary is not None:
            return _already_finished(member, summary, started, t0)
        status, message = "failed", "a result of another configuration is in the way"
    except LockedError as err:  # another process runs it; its member.json is that one's
        message = f"not run in this call: {err}, then run the campaign again"
        return {"name": member.name, **_attempt(started, t0, "interrupted", message)}
    except Exception as err:  # a failing member is recorded, the campaign carries on
        status, message = "failed", f"{type(err).__name__}: {err}"
        trace = traceback.format_exc(limit=8)
    attempt = _attempt(started, t0, status, message)
    if trace:
        attempt["traceback"] = trace
    return _recorded(member, attempt)


def member_status(
    member: Member, record: Mapping[str, Any] | None = None
) -> tuple[str, str, float, int]:
    """State of a member on disk: (status, message, total wall time s, attempts).

    The status is the finished result's, else the last attempt's, else ``pending``;
    the wall time adds up every attempt. ``record`` (this call's attempt) stands in
    when the member's directory could not be written.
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


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity; ``os.cpu_count()`` where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _end_with_parent() -> None:
    """A local worker's initialiser: exit once the process that started the pool has ended.

    Otherwise a killed owner's workers would wait for tasks for ever, each holding
    its memory; a member cut short resumes from its checkpoint on the next call.
    """
    parent = multiprocessing.parent_process()
    if parent is not None:

        def exit_after_parent() -> None:
            parent.join()
            os._exit(1)

        threading.Thread(target=exit_after_parent, daemon=True).start()


def local_pool(workers: int | None = None) -> concurrent.futures.ProcessPoolExecutor:
    """The local process pool campaigns run on: ``workers`` processes (default every core).

    Started by a ``forkserver`` (never forked from the caller, which may hold threads,
    open HDF5 files or a Dask client); each exits when the process that made it ends.
    """
    return concurrent.futures.ProcessPoolExecutor(
        max_workers=workers or available_cores(),
        mp_context=multiprocessing.get_context("forkserver"),
        initializer=_end_with_parent,
    )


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
    """Run ``execute`` on every task, at most ``window`` at once; yield (task, result or error).

    A worker process that dies breaks a local pool and every task in flight with it.
    ``renew`` then makes a new pool and the tasks that were in flight run again one
    at a time, each alone: one that breaks the pool again, alone, comes back as a
    ``BrokenProcessPool`` error that says so. A task thus runs at most twice and is
    never blamed for another's death. Without ``renew`` the error is raised. Tasks
    not yet started when the consumer stops early are cancelled.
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
                done, _ = concurrent.futures.wait(running)  # all in flight fail with the pool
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
        Run on this executor (left open), e.g. :func:`local_pool` or a
        ``dask.distributed`` client's ``get_executor(pure=False)``; a process pool
        passed here is not replaced when a worker dies (``BrokenProcessPool`` is
        raised). Otherwise, if anything is left to run, a client of ``scheduler``
        (every worker must see the members' directories at the same path) or a
        :func:`local_pool` is made and closed after.
    workers : int, optional
        Local processes (default every core); with a scheduler or an executor, the
        most members in flight (default: the cluster's threads; every member).
    max_members, stop_after_chunks : int, optional
        Start at most this many members in this call; interrupt each after this many
        chunks (tests of resuming).
    command, keep_checkpoint, description
        Recorded in each summary; keep ``chain.h5`` after a member finishes; the
        progress bar's label (shown if ``progress``).
    execute : callable
        What a worker runs per member: :func:`execute_member` or a module-level
        function wrapping it.

    Raises
    ------
    KeyboardInterrupt
        After cancelling the members not yet started.
    OSError
        No scheduler answers at ``scheduler`` within 30 s.
    """
    todo = []
    for member in members:
        if finished_summary(member) is None:
            try:
                stale = (member.directory / "summary.json").exists()
            except OSError:
                stale = False
            todo.append(
                MemberTask(member, stale, stop_after_chunks, tuple(command), keep_checkpoint)
            )
    if max_members is not None:
        todo = todo[: max(0, int(max_members))]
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
            if isinstance(result, BaseException):  # the worker itself died: recorded here
                message = f"worker lost: {type(result).__name__}: {result}"
                result = _recorded(
                    task.member, _attempt(now(), time.perf_counter(), "failed", message)
                )
            records[task.member.name] = result
            failed += result["status"] == "failed"
            bar.update(1)
            if failed:
                bar.set_postfix(failed=failed)
    return records
