"""Size of the library: lines per layer and in all, and the public names.

Usage: ``python scripts/count_lines.py [--max LINES]``. Lines are physical lines of
``bayes_tactile/**/*.py`` (what ``wc -l`` counts), so figures compare across
versions. With ``--max`` it exits 1 when the library is larger.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import Counter
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "bayes_tactile"


def main(argv: list[str] | None = None) -> int:
    """Count the library's lines; exit 1 above ``--max``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max", type=int, default=None, help="fail above this many lines")
    args = parser.parse_args(argv)
    per_layer: Counter[str] = Counter()
    modules = 0
    all_lists = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        layer = rel.parts[0] if len(rel.parts) > 1 else "(top)"
        text = path.read_text(encoding="utf-8")
        per_layer[layer] += len(text.splitlines())
        modules += 1
        for node in ast.parse(text).body:
            if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
            ):
                all_lists += 1
    total = sum(per_layer.values())
    for layer, lines in sorted(per_layer.items(), key=lambda kv: -kv[1]):
        print(f"{layer:12s} {lines:7,d}")
    print(f"{'total':12s} {total:7,d} lines in {modules} modules; {all_lists} __all__ lists")
    if args.max is not None and total > args.max:
        print(f"over the limit of {args.max:,d} lines", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
