"""SIGINT and SIGTERM while a command runs: one exception, raised where it is safe.

While :func:`bayes_tactile.cli.app.main` runs, the first SIGINT raises
:class:`KeyboardInterrupt` and the first SIGTERM :class:`Terminated` (a
``KeyboardInterrupt``, so every ``finally`` runs); later ones are ignored, so the
cleanup is not cut short. Where the exception cannot be raised, it is raised again by
SIGALRM a moment later: inside an import (an import-time fallback or a C extension
would turn it into an ImportError or swallow it), inside a finalizer (Python only
reports it), and inside emcee's call of the log-posterior (which prints a traceback
of any exception before passing it on). Once interrupted, "Exception ignored in ..."
reports are dropped: they are consequences of the interrupt. :meth:`Signals.received`
tells whether a signal arrived even if a library swallowed its exception.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from types import FrameType
from typing import Any

#: 128 + the signal's number, as a shell reports a process the signal ended.
EXIT_SIGNAL: dict[int, int] = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: How the one line names each signal.
WHAT: dict[int, str] = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated (SIGTERM)"}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every ``finally`` and cleanup runs."""


def exit_now(status: int) -> None:
    """Flush stdout and stderr and end the process with ``status`` (no shutdown)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(status)


#: emcee's wrapper of the log-posterior: its file, as it ends, and the method.
_EMCEE_CALL = (os.path.join("emcee", "ensemble.py"), "__call__")


def _cannot_take_it(frame: FrameType | None) -> bool:
    """Whether ``frame`` (where a signal landed) is inside an import or emcee's call."""
    while frame is not None:
        code = frame.f_code
        if code.co_filename.startswith("<frozen importlib"):
            return True
        if code.co_name == _EMCEE_CALL[1] and code.co_filename.endswith(_EMCEE_CALL[0]):
            return True
        frame = frame.f_back
    return False


class Signals:
    """SIGINT and SIGTERM as exceptions, from construction to :meth:`restore`.

    Or to :meth:`finish`. In the main thread only; elsewhere it does nothing.
    """

    #: Seconds until an interrupt that could not be raised where it landed is retried.
    REDELIVER_S = 0.01

    def __init__(self) -> None:
        self.signum: int | None = None
        self._pending: int | None = None
        self._previous: dict[int, Any] = {}
        self._hook = sys.unraisablehook
        if threading.current_thread() is threading.main_thread():
            for signum in EXIT_SIGNAL:
                self._previous[signum] = signal.signal(signum, self._handle)
            sys.unraisablehook = self._unraisable

    def received(self) -> int | None:
        """The signal that arrived (raised, or still waiting to be), else None."""
        return self.signum if self.signum is not None else self._pending

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None:
            return
        if _cannot_take_it(frame):
            self._retry(signum)
            return
        self.signum = signum
        raise KeyboardInterrupt() if signum == signal.SIGINT else Terminated()

    def _retry(self, signum: int) -> None:
        """Raise ``signum`` again in :data:`REDELIVER_S` seconds."""
        self._pending = signum
        if signal.SIGALRM not in self._previous:
            self._previous[signal.SIGALRM] = signal.signal(signal.SIGALRM, self._redeliver)
        signal.setitimer(signal.ITIMER_REAL, self.REDELIVER_S)

    def _redeliver(self, signum: int, frame: FrameType | None) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            self._handle(pending, frame)

    def _unraisable(self, unraisable: Any) -> None:
        if self.signum is None:
            self._hook(unraisable)
        elif isinstance(unraisable.exc_value, KeyboardInterrupt) and self._pending is None:
            # Not raised where it landed: raise it again once the finalizer is done.
            pending, self.signum = self.signum, None
            self._retry(pending)

    def _stop_retrying(self) -> None:
        if signal.SIGALRM in self._previous:
            signal.setitimer(signal.ITIMER_REAL, 0)

    def finish(self, line: str) -> None:
        """From now until the process exits a signal prints ``line`` and exits at once."""

        def late(signum: int, frame: Any) -> None:
            os.write(2, f"{line.format(what=WHAT[signum])}\n".encode())
            exit_now(EXIT_SIGNAL[signum])

        if threading.current_thread() is threading.main_thread():
            self._stop_retrying()
            for signum in EXIT_SIGNAL:
                signal.signal(signum, late)

    def restore(self) -> None:
        """Put back the handlers (and the unraisable hook) found at construction."""
        self._stop_retrying()
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        if self._previous:
            sys.unraisablehook = self._hook
