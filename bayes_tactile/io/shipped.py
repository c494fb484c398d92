"""The files that ship inside the package: priors, sensors, example run files and data.

``bayes_tactile/shipped/`` links to the repository's ``priors/``, ``sensors/``,
``runs/`` and ``data/``, so a wheel carries them as package data.
"""

from __future__ import annotations

import importlib.resources
import shutil
import tomllib
from pathlib import Path

from bayes_tactile.io.errors import UserError

#: The worked examples a user can copy (``bayes-tactile example NAME DEST``).
EXAMPLES = ("paper-table1", "example-own-sensor")


def shipped_dir(kind: str) -> Path:
    """The folder of the shipped ``kind`` (``"priors"``, ``"sensors"``, ``"runs"``, ``"data"``)."""
    if kind not in ("priors", "sensors", "runs", "data"):
        raise ValueError(f"no shipped folder {kind!r}")
    return Path(str(importlib.resources.files("bayes_tactile") / "shipped" / kind))


def _relative_files(run_file: Path) -> list[str]:
    """The relative paths to other shipped files that a shipped run file states."""
    document = tomllib.loads(run_file.read_text(encoding="utf-8"))
    found: list[str] = []

    def walk(value: object) -> None:
        if isinstance(value, dict):
            for item in value.values():
                walk(item)
        elif isinstance(value, list):
            for item in value:
                walk(item)
        elif isinstance(value, str) and value.startswith("../"):
            found.append(value)

    walk(document)
    return found


def copy_example(name: str, dest: str | Path) -> Path:
    """Copy the worked example ``name`` into ``dest``; returns the copied run file.

    ``dest`` receives ``runs/NAME.toml`` and the ``sensors/`` and ``data/`` files it
    names, keeping the layout; nothing is copied if any of them is already there.
    """
    if name not in EXAMPLES:
        raise UserError(f"no example {name!r}; the examples are {', '.join(EXAMPLES)}")
    dest = Path(dest)
    run_file = shipped_dir("runs") / f"{name}.toml"
    copies = {run_file: dest / "runs" / run_file.name}
    for relative in _relative_files(run_file):
        source = (run_file.parent / relative).resolve()
        kind = Path(relative).parts[1]
        copies[shipped_dir(kind) / source.name] = dest / kind / source.name
    existing = [str(target) for target in copies.values() if target.exists()]
    if existing:
        raise UserError(
            f"{dest}: already holds {', '.join(existing)}; nothing copied "
            "(choose an empty folder, or remove those files)"
        )
    for source, target in copies.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
    return copies[run_file]
