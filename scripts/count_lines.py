"""Size of the library: lines per layer and in all, and the public names.

Usage: ``python scripts/count_lines.py [--budget LINES]``. "lines" are physical lines
of ``bayes_tactile/**/*.py`` (what ``wc -l`` counts), so figures compare across
versions; "code" leaves out blank lines, comment-only lines and docstrings. With
``--budget`` (or its older name ``--max``) it exits 1 when the library has more lines.
"""

from __future__ import annotations

import argparse
import ast
import io
import sys
import tokenize
from collections import Counter
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "bayes_tactile"


def _docstring_lines(tree: ast.Module) -> set[int]:
    """Line numbers taken by the docstrings of the module, classes and functions."""
    lines: set[int] = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        body = node.body
        if (
            body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            end = body[0].end_lineno or body[0].lineno
            lines.update(range(body[0].lineno, end + 1))
    return lines


def code_lines(text: str) -> int:
    """Lines holding code: not blank, not only a comment, not part of a docstring."""
    tree = ast.parse(text)
    skip = _docstring_lines(tree)
    code: set[int] = set()
    ignored = {
        tokenize.COMMENT,
        tokenize.NL,
        tokenize.NEWLINE,
        tokenize.INDENT,
        tokenize.DEDENT,
        tokenize.ENCODING,
        tokenize.ENDMARKER,
    }
    for tok in tokenize.tokenize(io.BytesIO(text.encode("utf-8")).readline):
        if tok.type in ignored:
            continue
        code.update(range(tok.start[0], tok.end[0] + 1))
    return len(code - skip)


def main(argv: list[str] | None = None) -> int:
    """Count the library's lines; exit 1 above ``--budget``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--budget", "--max", type=int, default=None, help="fail above this many lines"
    )
    args = parser.parse_args(argv)
    per_layer: Counter[str] = Counter()
    code_per_layer: Counter[str] = Counter()
    modules: Counter[str] = Counter()
    all_lists = 0
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        layer = rel.parts[0] if len(rel.parts) > 1 else "(top)"
        text = path.read_text(encoding="utf-8")
        per_layer[layer] += len(text.splitlines())
        code_per_layer[layer] += code_lines(text)
        modules[layer] += 1
        for node in ast.parse(text).body:
            if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets
            ):
                all_lists += 1
    total = sum(per_layer.values())
    print(f"{'layer':12s} {'lines':>7s} {'code':>7s} {'modules':>7s}")
    for layer, lines in sorted(per_layer.items(), key=lambda kv: -kv[1]):
        print(f"{layer:12s} {lines:7,d} {code_per_layer[layer]:7,d} {modules[layer]:7d}")
    print(
        f"{'total':12s} {total:7,d} {sum(code_per_layer.values()):7,d} "
        f"{sum(modules.values()):7d}; {all_lists} __all__ lists"
    )
    if args.budget is not None and total > args.budget:
        print(f"{total:,d} lines: over the budget of {args.budget:,d}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
