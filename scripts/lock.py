"""Write the lock file of one Python line: ``requirements/pyX.Y.lock``.

Usage: ``python3 scripts/lock.py PYTHON [--upgrade]``, PYTHON being the interpreter of
the line (``/root/.pyenv/versions/3.13.0/bin/python3``, say). In a temporary venv of
that interpreter it installs the existing lock of the line (when there is one and
``--upgrade`` is not given, so pins that still satisfy ``pyproject.toml`` are kept),
then the package's own ranges with the ``test`` and ``docs`` extras, and writes what
``pip freeze`` lists, the package itself left out. ``make`` builds ``.venv`` from the
lock of the Python it runs.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: The installer versions the Makefile pins too.
TOOLS = ("pip==26.3", "setuptools==80.9.0")


def main(argv: list[str] | None = None) -> int:
    """Write the lock of the Python line of ``python``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("python", help="interpreter of the Python line to lock")
    parser.add_argument("--upgrade", action="store_true", help="ignore the existing lock")
    args = parser.parse_args(argv)
    version = subprocess.run(
        [args.python, "-c", "import sys; print('%d.%d' % sys.version_info[:2])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    lock = ROOT / "requirements" / f"py{version}.lock"
    with tempfile.TemporaryDirectory() as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([args.python, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "--quiet"]
        subprocess.run([*pip, *TOOLS], check=True)
        if lock.exists() and not args.upgrade:
            subprocess.run([*pip, "-r", str(lock)], check=True)
        subprocess.run([*pip, f"{ROOT}[test,docs]"], check=True)
        frozen = subprocess.run(
            [str(venv / "bin" / "python"), "-m", "pip", "freeze", "--exclude", "bayes_tactile"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
    lock.parent.mkdir(exist_ok=True)
    header = (
        f"# The versions that install together on Python {version}: written by\n"
        f"# `python3 scripts/lock.py <python{version}>` from pyproject.toml's ranges.\n"
    )
    lock.write_text(header + frozen)
    print(f"wrote {lock.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
