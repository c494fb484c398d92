"""Where the command line writes: results on stdout, everything else on stderr.

stdout carries the results only: a table, or with ``--json`` one JSON document, so
``bayes-tactile fit > fit.txt`` or ``bayes-tactile run FILE --json | jq`` receives
nothing else. The echo ("This is what I understood"), notes (a run resumed, a result
moved aside) and warnings go to stderr. ``--quiet`` (``-q``) drops the echo and the
notes, and the subcommands turn their progress bars off with it: what is left on
stderr is warnings and errors.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from bayes_tactile.io.files import jsonable


def add_json_argument(parser: Any, what: str) -> None:
    """Add ``--json``: print ``what`` as one JSON document on stdout instead of text."""
    parser.add_argument(
        "--json", action="store_true", help=f"print {what} as one JSON document on stdout"
    )


def add_out_argument(parser: Any, help: str, *, force: str | None = None, **kwargs: Any) -> None:
    """Add ``--out`` (default None) and, given its help, ``--force``."""
    parser.add_argument("--out", default=None, help=help, **kwargs)
    if force is not None:
        parser.add_argument("--force", action="store_true", help=force)


def add_quiet_argument(parser: Any, *, default: Any) -> None:
    """Add ``-q/--quiet`` to ``parser`` (the main parser and every subcommand's)."""
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=default,
        help="no echo of the inputs ('This is what I understood'), no notes and no "
        "progress bar: only warnings and errors on stderr",
    )


def note(message: str) -> None:
    """Write one message (a note, a warning, the echo) on stderr."""
    print(message, file=sys.stderr, flush=True)


def notes(args: Any) -> Callable[[str], None]:
    """An ``on_message`` callback for a workflow: each message on stderr.

    With ``--quiet`` only the warnings (``WARNING: ...``) are shown; the echo and the
    notes (a run resumed, a result moved aside) are not.
    """
    quiet = bool(getattr(args, "quiet", False))

    def show(message: str) -> None:
        if quiet and not message.startswith("WARNING"):
            return
        note(message)

    return show


def print_json(document: Any) -> None:
    """Print ``document`` as one JSON document on stdout (strict JSON: no NaN)."""
    print(json.dumps(jsonable(document), indent=2, allow_nan=False))


def print_folder_result(
    args: Any, directory: Path, document: Mapping[str, Any], lines: Iterable[str]
) -> int:
    """Print the result of a command that fills a folder with a page; return 0.

    With ``--json``: ``document`` with the folder (``directory``) and its page
    (``report``); otherwise ``lines`` and ``report: PATH``.
    """
    report = directory / "index.html"
    if args.json:
        print_json({**document, "directory": directory, "report": report})
        return 0
    for line in lines:
        print(line)
    print(f"report: {report}")
    return 0
