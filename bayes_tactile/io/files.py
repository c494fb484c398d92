"""Safe file handling: atomic writes, a per-directory lock, our folders' marker.

Every writer of the package goes through :func:`atomic_path`: ``.NAME.tmp-PID`` beside
``NAME``, flushed and renamed over it, the folder flushed after, so a reader sees the
old file or the new one. A folder the package creates for its results carries
:data:`MARKER` naming its kind, and :func:`check_output_directory` refuses a folder
that is neither new, empty nor marked. Every folder being written is locked with
``fcntl.flock`` on its ``.lock`` (never followed through a link). A failed write
raises :class:`OutputError` naming the file and what is still intact.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import fcntl
import json
import math
import os
import re
import shutil
import stat
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from bayes_tactile.io.errors import UserError

#: Name of a temporary file beside ``target`` (see :func:`temporary_name`).
_TMP_INFIX = ".tmp-"
#: The marker file of a folder this package created for its results.
MARKER = ".bayes_tactile.json"
#: The lock file of a folder being written (:func:`directory_lock`).
LOCK_NAME = ".lock"
#: Largest marker file read (it holds a few short keys).
_MARKER_MAX_BYTES = 4096
#: Name of the folder in which a command stages its outputs (:func:`staged_outputs`).
_STAGE = ".staging"
#: The ``.NAME.XXXXXXXX.tmp`` temporaries of older writers (``tempfile.mkstemp``).
_MKSTEMP_NAME = re.compile(r"^\.(?P<base>.+)\.[A-Za-z0-9_]{8}\.tmp$")


class LockedError(UserError, RuntimeError):
    """Another process holds the directory."""


class OutputError(UserError, OSError):
    """A file could not be written; ``note`` says what is still intact and what to do."""

    def __init__(self, path: str | Path, error: OSError, note: str = "") -> None:
        reason = error.strerror or str(error) or type(error).__name__
        super().__init__(error.errno, reason, str(path))
        self.note = note

    def __str__(self) -> str:
        text = f"{self.filename}: cannot write ({self.strerror})"
        return f"{text}; {self.note}" if self.note else text


def _fsync_directory(directory: Path) -> None:
    # Makes a rename durable, where the file system can open a directory.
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


def temporary_name(target: str | Path) -> Path:
    """The temporary file of an atomic write of ``target``: ``.NAME.tmp-PID`` beside it."""
    target = Path(target)
    return target.with_name(f".{target.name}{_TMP_INFIX}{os.getpid()}")


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it over ``target`` on success.

    The body creates the path with any writer that takes a file name. On an exception
    the temporary file is removed and ``target`` is untouched; a failed write, flush or
    rename is an :class:`OutputError`, a missing folder a ``FileNotFoundError``.
    """
    target = Path(target)
    if not target.parent.is_dir():
        raise FileNotFoundError(f"{target.parent}: folder does not exist")
    tmp = temporary_name(target)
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
    """Write ``text`` (UTF-8) to ``target`` atomically, newlines as given (no translation)."""
    atomic_write_bytes(target, text.encode("utf-8"))


def atomic_write_json(target: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON atomically (NaN and inf are refused: JSON has none)."""
    atomic_write_text(target, json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n")


def jsonable(obj: Any) -> Any:
    """``obj`` with paths as strings, numpy values as Python's and non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy scalars and arrays
        return jsonable(obj.tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


#: Largest lock file of ours: a process id and nothing else.
_LOCK_MAX_BYTES = 32
#: How the lock file is opened: never through a link, never waiting on a FIFO, never
#: truncated before what it holds is judged.
_LOCK_FLAGS = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC


def _lock_content(fd: int) -> str | None:
    """What the open lock file holds if it is ours (a regular file of a process id or nothing)."""
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_size > _LOCK_MAX_BYTES:
        return None
    text = os.pread(fd, _LOCK_MAX_BYTES + 1, 0).decode("ascii", errors="replace").strip()
    return text if text == "" or text.isdigit() else None


def _is_our_lock(path: Path) -> bool:
    """Whether ``path`` is a lock file of ours (read without following a link)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return False
    try:
        return _lock_content(fd) is not None
    except OSError:
        return False
    finally:
        os.close(fd)


def _not_our_lock(lock_path: Path, what: str) -> ForeignDirectoryError:
    return ForeignDirectoryError(
        f"{lock_path}: {what}, not a lock file of bayes_tactile; move it away or give "
        "another folder (it was not opened or changed; nothing was written)"
    )


def _open_lock(directory: Path) -> int:
    """Open (or create) the lock file of ``directory``; refuse one that is not ours."""
    lock_path = directory / LOCK_NAME
    try:
        fd = os.open(lock_path, _LOCK_FLAGS, 0o666)  # minus the umask
    except OSError as err:
        if lock_path.is_symlink():  # ELOOP on Linux, EMLINK on the BSDs
            raise _not_our_lock(lock_path, "a symbolic link") from None
        if err.errno == errno.EISDIR:
            raise _not_our_lock(lock_path, "a folder") from None
        note = "cannot create or lock this directory; nothing was written"
        raise OutputError(directory, err, note) from err
    try:
        content = _lock_content(fd)
    except OSError as err:
        os.close(fd)
        note = "cannot create or lock this directory; nothing was written"
        raise OutputError(directory, err, note) from err
    if content is None:
        os.close(fd)
        raise _not_our_lock(lock_path, "a file holding something other than a process id")
    return fd


@contextlib.contextmanager
def directory_lock(directory: str | Path) -> Iterator[Path]:
    """Hold an exclusive lock on ``directory`` (created if missing); ``.lock`` holds our pid.

    Raises :class:`LockedError` (another process holds it),
    :class:`ForeignDirectoryError` (``.lock`` is not ours) or :class:`OutputError`.
    """
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        in_the_way = FileExistsError(errno.EEXIST, "it exists and is not a directory")
        raise OutputError(directory, in_the_way, "give a directory or a new path")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        note = "cannot create or lock this directory; nothing was written"
        raise OutputError(directory, err, note) from err
    fd = _open_lock(directory)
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
    """``root / name``; ValueError for a name that would leave ``root`` (``..``, absolute)."""
    root = Path(root).resolve()
    candidate = (root / name).resolve()
    if candidate != root and root not in candidate.parents:
        raise ValueError(f"output name {name!r} would leave the output directory {root}")
    return candidate


def remove_stale_temporaries(directory: Path, names: list[str]) -> list[str]:
    """Remove temporary files that killed writers of ``names`` left in ``directory``.

    Call holding :func:`directory_lock`; nothing is removed from a folder without
    :data:`MARKER`. Returns the names removed.
    """
    if marker_kind(directory) is None:
        return []
    wanted = set(names)
    removed = []
    for entry in os.scandir(directory):
        name = entry.name
        stale = name.endswith(".tmp") and name[: -len(".tmp")] in wanted
        if name.startswith(".") and _TMP_INFIX in name:
            base, _, pid = name[1:].rpartition(_TMP_INFIX)
            stale = stale or (base in wanted and pid.isdigit())
        legacy = _MKSTEMP_NAME.match(name)
        stale = stale or (legacy is not None and legacy["base"] in wanted)
        if stale and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
            removed.append(name)
    return sorted(removed)


# -- our folders ---------------------------------------------------------------------


class ForeignDirectoryError(UserError, ValueError):
    """An output folder that holds files and is not a folder of ours (no marker)."""


def json_or_none(path: Path) -> Any:
    """The JSON document in ``path``, or None when it cannot be read or parsed."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def written_json_holds(folder: Path, name: str, keys: set[str]) -> bool:
    """Whether ``folder / name`` is a JSON object with every key of ``keys``."""
    summary = json_or_none(folder / name)
    return isinstance(summary, dict) and keys <= set(summary)


def marker_kind(directory: str | Path) -> str | None:
    """The kind (``"run"``, ``"report"``) in the :data:`MARKER` of ``directory``, or None."""
    path = Path(directory) / MARKER
    try:
        if not path.is_file() or path.is_symlink() or path.stat().st_size > _MARKER_MAX_BYTES:
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    kind = data.get("kind") if isinstance(data, dict) else None
    return kind if isinstance(kind, str) else None


def write_marker(directory: str | Path, kind: str, **info: Any) -> Path:
    """Mark ``directory`` as a folder of ours of ``kind``; ``info`` is stored beside it."""
    path = Path(directory) / MARKER
    atomic_write_json(path, {"kind": kind, **info})
    return path


def _starting_entry(entry: os.DirEntry[str]) -> bool:
    """Our lock, or the marker's temporary: what a folder of ours holds while it starts."""
    name = entry.name
    if name == LOCK_NAME:
        return _is_our_lock(Path(entry.path))
    base, _, pid = name[1:].rpartition(_TMP_INFIX)
    return (
        name.startswith(".")
        and base == MARKER
        and pid.isdigit()
        and entry.is_file(follow_symlinks=False)
    )


def _describe(path: Path) -> str:
    """What ``path``, which exists and is no folder, is, for a message."""
    if path.is_symlink() and not path.exists():
        return "a symbolic link to nothing"
    if path.is_file():
        return "a file"
    return "a special file (a FIFO, socket or device)"


def _never_an_output_folder(directory: Path) -> str | None:
    """Why ``directory`` may never hold results (the root or home folder), or None."""
    resolved = directory.resolve()
    if resolved == Path(resolved.anchor):
        return "the root folder"
    try:
        home = Path.home().resolve()
    except (OSError, RuntimeError, KeyError):  # no $HOME and no password entry
        return None
    return "your home folder" if resolved == home else None


def check_output_directory(
    directory: str | Path,
    kind: str,
    *,
    what: str,
    recognise: Callable[[Path], bool] | None = None,
) -> str:
    """Say whether results of ``kind`` may be written into ``directory``; refuse otherwise.

    Returns ``"new"``, ``"empty"``, ``"ours"`` (marked ``kind``) or ``"unmarked"``
    (``recognise(directory)`` is true: a folder of ours from before markers). Raises
    :class:`ForeignDirectoryError` for anything else (``what`` names the folder in the
    message). A link to a folder is judged by the folder it points to.
    """
    directory = Path(directory)
    if os.path.lexists(directory) and not directory.is_dir():
        raise ForeignDirectoryError(
            f"{directory}: {_describe(directory)}, not a folder; give a new or empty folder "
            f"as the {what} (nothing was written)"
        )
    if not directory.is_dir():
        return "new"
    reason = _never_an_output_folder(directory)
    if reason is not None:
        raise ForeignDirectoryError(
            f"{directory}: {reason}, never a {what}; give a new or empty folder inside it "
            "(nothing was written)"
        )
    found = marker_kind(directory)
    if found == kind:
        return "ours"
    if found is not None:
        raise ForeignDirectoryError(
            f"{directory}: a {found} folder of bayes_tactile, not a {what}; give a new or "
            "empty folder (nothing was written)"
        )
    try:
        # Only a lock (and the marker being written): ours, being started elsewhere.
        with os.scandir(directory) as entries:
            empty = all(_starting_entry(entry) for entry in entries)
    except OSError as err:
        raise OutputError(directory, err, "cannot list this folder; nothing was written") from err
    if empty:
        return "empty"
    if recognise is not None and recognise(directory):
        return "unmarked"
    raise ForeignDirectoryError(
        f"{directory}: not empty and not a {what} of bayes_tactile (it has no {MARKER}); "
        "give a new or empty folder, so that no file of yours is overwritten (nothing was "
        "written)"
    )


@contextlib.contextmanager
def output_directory(
    directory: str | Path,
    kind: str,
    *,
    what: str,
    recognise: Callable[[Path], bool] | None = None,
) -> Iterator[str]:
    """Claim ``directory`` for results of ``kind``, lock it and mark it, for the body.

    :func:`check_output_directory`, then :func:`directory_lock`, then
    :func:`write_marker`; yields the state of :func:`check_output_directory`.
    """
    from bayes_tactile import __version__

    state = check_output_directory(directory, kind, what=what, recognise=recognise)
    directory = Path(directory)
    with directory_lock(directory):
        try:
            if state != "ours":
                write_marker(directory, kind, written_by=f"bayes_tactile {__version__}")
            _remove_stale_stages(directory)
            yield state
        except BaseException:
            if state in ("new", "empty"):
                _put_back(directory, remove=state == "new")
            raise


def _stage_of(directory: Path, pid: int | None = None) -> Path:
    """The staging folder ``.staging.tmp-PID`` of :func:`staged_outputs` in ``directory``."""
    return directory / f"{_STAGE}{_TMP_INFIX}{os.getpid() if pid is None else pid}"


def _is_stage(entry: os.DirEntry[str]) -> bool:
    base, _, pid = entry.name.rpartition(_TMP_INFIX)
    return base == _STAGE and pid.isdigit() and entry.is_dir(follow_symlinks=False)


def _remove_stale_stages(directory: Path) -> None:
    """Remove staging folders of killed writers (the caller holds the lock: none is live)."""
    if marker_kind(directory) is None:
        return
    with os.scandir(directory) as entries:
        stale = [Path(e.path) for e in entries if _is_stage(e)]
    for stage in stale:
        shutil.rmtree(stage, ignore_errors=True)


def _put_back(directory: Path, *, remove: bool) -> None:
    """After a failure, take back what claiming a new or empty folder put into it.

    Only a folder holding nothing but the lock, the marker and our temporaries; any
    other file (an interrupted campaign's members) keeps it as it is, to be resumed.
    """
    try:
        with os.scandir(directory) as entries:
            names = {e.name: e for e in entries}
    except OSError:
        return
    ours = {LOCK_NAME, MARKER}
    for name, entry in names.items():
        if name in ours or _is_stage(entry):
            continue
        base, _, pid = name[1:].rpartition(_TMP_INFIX)
        if not (name.startswith(".") and base and pid.isdigit()):
            return  # something else is there: keep the folder as it is
    for entry in names.values():
        with contextlib.suppress(OSError):
            if _is_stage(entry):
                shutil.rmtree(entry.path)
            else:
                os.unlink(entry.path)
    if remove:
        with contextlib.suppress(OSError):
            directory.rmdir()


@contextlib.contextmanager
def staged_outputs(directory: str | Path, *, last: tuple[str, ...] = ()) -> Iterator[Path]:
    """Yield a folder in which a command writes its outputs; move them into ``directory``.

    The folder is ``directory/.staging.tmp-PID``; on success each entry is renamed
    into ``directory``, those in ``last`` after the others, an output folder replacing
    the previous one whole. On an exception ``directory`` holds no new output. Call
    inside :func:`output_directory`.
    """
    directory = Path(directory)
    stage = _stage_of(directory)
    shutil.rmtree(stage, ignore_errors=True)
    try:
        stage.mkdir()
    except OSError as err:
        raise OutputError(stage, err, "nothing was written") from err
    try:
        try:
            yield stage
        except OutputError as err:
            # Named by where the output goes, not by the staging folder.
            inside = Path(str(err.filename))
            if stage in inside.parents:
                raise OutputError(directory / inside.relative_to(stage), err, err.note) from err
            raise
        order = {name: i + 1 for i, name in enumerate(last)}
        names = sorted(os.listdir(stage), key=lambda name: order.get(name, 0))
        for name in names:
            target = directory / name
            try:
                if target.is_dir() and not target.is_symlink():
                    os.replace(target, stage / f".previous-{name}")
                os.replace(stage / name, target)
            except OSError as err:
                note = "the outputs before it were moved into place"
                raise OutputError(target, err, note) from err
        _fsync_directory(directory)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
