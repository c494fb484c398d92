"""The package's shape, derived from its code (docs/architecture.md).

The import graph is read from the source with ``ast`` (imports inside functions
included, so lazy imports count too): no cycle between modules, no import from a
higher layer into a lower one, and no private name (``_x``) taken from another
module. Types are checked by mypy in ``.ci/run``.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import bayes_tactile

ROOT = Path(bayes_tactile.__file__).parent
PACKAGE = "bayes_tactile"

#: Layers from the bottom: a module may import its own layer and those below it.
LAYERS = (
    "io",
    "physics",
    "data",
    "inference",
    "predict",
    "rundir",
    "reporting",
    "workflows",
    "cli",
)
#: The package face (``bayes_tactile/__init__.py``) and ``python -m bayes_tactile``
#: (``__main__.py``): above every layer.
FACADES = {"__init__", "__main__"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, tuple[Path, ast.Module]]:
    found = {}
    for path in sorted(ROOT.rglob("*.py")):
        found[_module_name(path)] = (path, ast.parse(path.read_text(encoding="utf-8")))
    return found


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The longest known module that ``name`` (module or module.attribute) lies in."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def _imports(module: str, tree: ast.Module) -> list[tuple[str, str, int]]:
    """``(target module, imported name or '', line)`` for every package import."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith(PACKAGE):
                    target = _resolve(alias.name)
                    if target:
                        out.append((target, "", node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                package = module if _is_package_init(module) else module.rpartition(".")[0]
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            if not base.startswith(PACKAGE):
                continue
            for alias in node.names:
                sub = _resolve(f"{base}.{alias.name}")
                if sub and sub != _resolve(base) and sub == f"{base}.{alias.name}":
                    out.append((sub, "", node.lineno))  # a submodule imported by name
                else:
                    target = _resolve(base)
                    if target:
                        out.append((target, alias.name, node.lineno))
    return out


GRAPH = {m: _imports(m, tree) for m, (_, tree) in MODULES.items()}


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1 or parts[1] in FACADES:
        return len(LAYERS)
    return LAYERS.index(parts[1])


def _is_package_init(module: str) -> bool:
    return MODULES[module][0].name == "__init__.py"


def test_every_subpackage_is_a_known_layer():
    unknown = {
        m.split(".")[1]
        for m in MODULES
        if m.count(".") >= 1 and m.split(".")[1] not in LAYERS and m.split(".")[1] not in FACADES
    }
    assert unknown == set()


def test_no_upward_import():
    problems = []
    for module, edges in GRAPH.items():
        for target, _, line in edges:
            if target == PACKAGE:
                continue  # ``from bayes_tactile import __version__``
            if _layer(target) > _layer(module):
                problems.append(f"{module}:{line} imports {target}")
    assert problems == []


def test_no_import_cycle():
    # A package __init__ that re-exports its children is not an edge back into them.
    edges = defaultdict(set)
    for module, targets in GRAPH.items():
        for target, _, _ in targets:
            if target == module or target == PACKAGE:
                continue
            if _is_package_init(target) and module.startswith(target + "."):
                continue
            if _is_package_init(module) and target.startswith(module + "."):
                continue
            edges[module].add(target)
    colour: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        colour[node] = 1
        for nxt in sorted(edges[node]):
            if colour.get(nxt) == 1:
                cycles.append(" -> ".join([*stack[stack.index(nxt) :], nxt]))
            elif nxt not in colour:
                visit(nxt, [*stack, nxt])
        colour[node] = 2

    for module in sorted(MODULES):
        if module not in colour:
            visit(module, [module])
    assert cycles == []


def test_no_private_name_crosses_modules():
    problems = []
    for module, edges in GRAPH.items():
        for target, name, line in edges:
            if name.startswith("_") and not name.startswith("__") and target != module:
                problems.append(f"{module}:{line} takes {target}.{name}")
    assert problems == []


def test_the_graph_sees_known_edges():
    # The test reads real imports: the model depends on the design, the CLI on the run.
    assert any(
        t == "bayes_tactile.physics.design" for t, _, _ in GRAPH["bayes_tactile.physics.model"]
    )
    assert GRAPH["bayes_tactile.cli.app"], "the CLI imports nothing?"
