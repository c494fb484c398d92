"""The command line's layout: argparse only in cli/, one ``register`` per command module."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import bayes_tactile
from bayes_tactile.cli import app

#: Modules outside cli/ allowed to build a subcommand: none.
PENDING: set[str] = set()


def _imports_argparse(path: Path) -> bool:
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import) and any(a.name == "argparse" for a in node.names):
            return True
        if isinstance(node, ast.ImportFrom) and node.module == "argparse":
            return True
    return False


def test_argparse_lives_only_in_cli():
    root = Path(bayes_tactile.__file__).parent
    outside = {
        path.relative_to(root).as_posix()
        for path in root.rglob("*.py")
        if _imports_argparse(path) and path.relative_to(root).parts[0] != "cli"
    }
    assert outside <= PENDING, sorted(outside - PENDING)


def test_every_command_module_registers_and_help_lists_every_command(capsys):
    for name in app.COMMAND_MODULES:
        assert callable(importlib.import_module(f"bayes_tactile.{name}").register), name
    assert app.main(["--help"]) == 0
    out = capsys.readouterr().out
    listed = out.split("positional arguments:")[1].split("options:")[0]
    for command in ("fit", "run", "compare", "report", "predict", "campaign", "sbc"):
        assert f"\n    {command} " in listed, command
