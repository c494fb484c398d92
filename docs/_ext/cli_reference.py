"""Sphinx extension: one reference page per CLI subcommand, from the argparse parser.

At ``builder-inited`` it builds :func:`bayes_tactile.cli.app.build_parser`, and for the
top-level parser and each subcommand writes ``reference/cli/<name>.md`` with its
description and its ``--help`` text, plus an index with one line per subcommand. The
pages are generated at every build (the folder is ignored by git), so the reference
is the parser itself and cannot drift from it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["setup", "write_pages"]


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommand name -> parser mapping of ``parser`` (argparse keeps it in an action)."""
    for action in parser._actions:  # argparse has no public accessor for subparsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    """The one-line ``help=`` of each subcommand, as the top-level ``--help`` lists it."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def _fence(text: str) -> str:
    return "```text\n" + text.rstrip() + "\n```\n"


def write_pages(out: Path, width: int = 88) -> list[str]:
    """Write the CLI reference pages into ``out``; returns the subcommand names.

    Parameters
    ----------
    out : Path
        Folder of the generated pages (created; previous pages in it are replaced).
    width : int
        Terminal width argparse formats the help for (``COLUMNS``).
    """
    import os

    from bayes_tactile.cli.app import build_parser

    os.environ["COLUMNS"] = str(width)  # argparse reads the width from COLUMNS
    parser = build_parser()
    subs = _subparsers(parser)
    helps = _helps(parser)
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.md"):
        old.unlink()
    for name, sub in subs.items():
        page = [
            f"# bayes-tactile {name}\n",
            f"{helps.get(name, '')}\n" if helps.get(name) else "",
            "Generated at build time from the command's argparse parser "
            "(`bayes_tactile.cli.app.build_parser`); the block below is exactly what "
            f"`bayes-tactile {name} --help` prints.\n",
            _fence(sub.format_help()),
        ]
        (out / f"{name}.md").write_text("\n".join(p for p in page if p), encoding="utf-8")
    rows = "\n".join(f"| [`{n}`]({n}.md) | {helps.get(n, '')} |" for n in subs)
    index = [
        "# Command line\n",
        "Every subcommand of `bayes-tactile`, one page each, generated at build time from "
        "the argparse parser. Exit statuses: 0 done; 2 the input is refused (one line "
        "naming the file, key or line and what is allowed); 1 a bug in the package "
        "(with its traceback); 130 and 143 Ctrl-C and SIGTERM (an interrupted run "
        "resumes).\n",
        "| subcommand | what it does |\n|---|---|\n" + rows + "\n",
        "```{toctree}\n:hidden:\n\n" + "\n".join(subs) + "\n```\n",
        "## `bayes-tactile --help`\n",
        _fence(parser.format_help()),
    ]
    (out / "index.md").write_text("\n".join(index), encoding="utf-8")
    return list(subs)


def _generate(app) -> None:
    write_pages(Path(app.srcdir) / "reference" / "cli")


def setup(app):
    """Register the generator with Sphinx."""
    app.connect("builder-inited", _generate)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
