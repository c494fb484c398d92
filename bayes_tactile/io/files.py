"""Safe file handling: atomic writes, a per-directory lock, moving old results aside.

A result is written to a temporary name in the same directory, flushed to disk and
renamed over the target (``os.replace`` is atomic on POSIX), so a reader sees the
old file or the new one, never half of one; the directory is flushed after the
rename, so the new name survives a power cut. A run directory is locked with
``fcntl.flock`` for as long as a process writes it; a second process is refused,
and a killed process releases the lock with its file descriptor.

A write that fails (disk full, read-only file system, no permission) raises
:class:`OutputError`, an ``OSError`` whose message names the file and what is
still intact; the temporary file is removed and the target keeps its old content.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from bayes_tactile.io.errors import UserError

__all__ = [
    "OutputError",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_path",
    "directory_lock",
    "LockedError",
    "move_aside",
    "safe_child",
    "remove_stale_temporaries",
]

#: Name of a temporary file beside ``target`` (see :func:`atomic_path`).
_TMP_INFIX = ".tmp-"


class LockedError(UserError, RuntimeError):
    """Another process holds the directory."""


class OutputError(UserError, OSError):
    """A file could not be written (disk full, read-only, no permission).

    ``errno`` and ``strerror`` are those of the underlying error; ``filename`` is
    the file; ``note`` says what is still intact and what to do.
    """

    def __init__(self, path: str | Path, error: OSError, note: str = "") -> None:
        reason = error.strerror or str(error) or type(error).__name__
        super().__init__(error.errno, reason, str(path))
        self.note = note

    def __str__(self) -> str:
        text = f"{self.filename}: cannot write ({self.strerror})"
        return f"{text}; {self.note}" if self.note else text


def _fsync_directory(directory: Path) -> None:
    # Makes a rename durable; some file systems cannot open a directory, which only
    # costs durability, never correctness.
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success.

    On an exception the temporary file is removed and ``target`` is untouched. A
    process killed inside leaves only the temporary file (``.NAME.tmp-PID``), which
    :func:`remove_stale_temporaries` clears.

    Raises
    ------
    OutputError
        The temporary file could not be written, flushed or renamed; ``target``
        keeps its previous content.
    """
    target = Path(target)
    tmp = target.with_name(f".{target.name}{_TMP_INFIX}{os.getpid()}")
    try:
        try:
            yield tmp
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except OutputError:
            raise
        except OSError as err:
            raise OutputError(target, err, _kept(target)) from err
        _fsync_directory(target.parent)
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def _kept(target: Path) -> str:
    return "its previous version is unchanged" if target.exists() else "nothing was written"


def atomic_write_bytes(target: str | Path, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)


def atomic_write_text(target: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``target`` atomically."""
    atomic_write_bytes(target, text.encode("utf-8"))


def atomic_write_json(target: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (NaN and inf are refused: JSON has none)."""
    atomic_write_text(target, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


@contextlib.contextmanager
def directory_lock(directory: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``directory`` (created if missing).

    Raises
    ------
    LockedError
        Another process holds the lock.
    OutputError
        The directory cannot be created or locked (read-only, no permission, a file
        in the way); nothing was written.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        in_the_way = FileExistsError(errno.EEXIST, "it exists and is not a directory")
        raise OutputError(directory, in_the_way, "give a directory or a new path")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        lock_path = directory / ".lock"
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        note = "cannot create or lock this directory; nothing was written"
        raise OutputError(directory, err, note) from err
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno in (errno.EAGAIN, errno.EACCES):
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
                raise LockedError(
                    f"{directory}: another process (pid {holder or 'unknown'}) is writing this "
                    "directory; wait for it to finish"
                ) from None
            raise
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        except OSError:
            pass  # the pid only improves the message a second process sees
        yield directory
    finally:
        os.close(fd)


def move_aside(directory: Path, names: list[str]) -> Path | None:
    """Move the files ``names`` of ``directory`` into ``directory/replaced-<UTC time>/``.

    Returns the folder they went to, or None when none of them existed.
    """
    present = [n for n in names if (directory / n).exists()]
    if not present:
        return None
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    for attempt in range(100):
        dest = directory / (f"replaced-{stamp}" if attempt == 0 else f"replaced-{stamp}-{attempt}")
        try:
            dest.mkdir()
            break
        except FileExistsError:
            continue
        except OSError as err:
            raise OutputError(dest, err, "nothing was moved") from err
    else:  # pragma: no cover - a hundred folders in one microsecond
        raise OutputError(dest, FileExistsError(errno.EEXIST, "folder exists"), "nothing was moved")
    for n in present:
        # A rename within the directory: needs no space and cannot leave half a file.
        os.replace(directory / n, dest / n)
    return dest


def safe_child(root: Path, name: str) -> Path:
    """``root / name``, refusing names that would leave ``root`` (``..``, absolute paths).

    Raises
    ------
    ValueError
        If the resolved path is not inside ``root``.
    """
    root = Path(root).resolve()
    candidate = (root / name).resolve()
    if candidate != root and root not in candidate.parents:
        raise ValueError(f"output name {name!r} would leave the output directory {root}")
    return candidate


def remove_stale_temporaries(directory: Path, names: list[str]) -> list[str]:
    """Remove temporary files that killed writers of ``names`` left in ``directory``.

    Only call this while holding :func:`directory_lock`: then no live process
    writes these files. Covers ``.NAME.tmp-PID`` (:func:`atomic_path`) and
    ``NAME.tmp`` (the checkpoint's copy). Returns the names removed.
    """
    wanted = set(names)
    removed = []
    for entry in os.scandir(directory):
        name = entry.name
        stale = name.endswith(".tmp") and name[: -len(".tmp")] in wanted
        if name.startswith(".") and _TMP_INFIX in name:
            base, _, pid = name[1:].rpartition(_TMP_INFIX)
            stale = stale or (base in wanted and pid.isdigit())
        if stale and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
            removed.append(name)
    return sorted(removed)
