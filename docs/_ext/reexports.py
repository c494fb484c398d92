"""Sphinx extension: resolve a cross-reference through the package's re-exports.

The package documents each object once, where it is defined, but its docstrings
also name objects by their documented import paths (``bayes_tactile.inference.priors.Prior``
for :class:`bayes_tactile.inference.priors.joint.Prior`) or by a short name from a
package's own docstring (``load_prior`` in :mod:`bayes_tactile.inference.priors`).
On a ``missing-reference``, this imports the name as written (in the current module,
then in each parent package) and, if it is the very object documented elsewhere under
the same short name, links there. The API reference documents only the public names
(``bayes_tactile.__all__``): a name of the package's internals that exists is shown
as written, unlinked; a name that imports to nothing stays unresolved, and the build
(``-n -W``) fails on it, so a renamed function still breaks the build.
"""

from __future__ import annotations

import importlib
import sys
from typing import Any

__all__ = ["setup", "lookup"]

_MISSING = object()


def lookup(dotted: str) -> Any:
    """The object a dotted path names (``pkg.mod.Class.attr``), or a sentinel if none."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except Exception:  # noqa: BLE001 - any import failure means "not this prefix"
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return _MISSING
        return obj
    return _MISSING


def _candidates(target: str, module: str | None, cls: str | None) -> list[str]:
    names = []
    if module:
        parts = module.split(".")
        scopes = [".".join(parts[:i]) for i in range(len(parts), 0, -1)]
        if cls:
            names.append(f"{module}.{cls}.{target}")
        names += [f"{scope}.{target}" for scope in scopes]
    names.append(target)
    return names


def _resolve(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    domain = env.get_domain("py")
    target = node["reftarget"].lstrip(".~")
    short = target.rsplit(".", 1)[-1]
    documented = [name for name in domain.objects if name.rsplit(".", 1)[-1] == short]
    if not documented:
        return _internal(target, node, contnode)
    return _documented(app, env, node, contnode, domain, target, documented) or _internal(
        target, node, contnode
    )


def _documented(app, env, node, contnode, domain, target, documented):
    candidates = _candidates(target, node.get("py:module"), node.get("py:class"))
    wanted = [obj for obj in map(lookup, candidates) if obj is not _MISSING]
    if not wanted:
        # Written in a re-exporting module's docstring about an object of another
        # module: one documented object of that short name, nothing ambiguous.
        objects = {id(lookup(name)): name for name in documented}
        if len(objects) != 1 or _MISSING is lookup(documented[0]):
            return None
        matches = documented[:1]
    else:
        matches = [name for name in documented if any(lookup(name) is obj for obj in wanted)]
    for name in matches:
        for role in (node["reftype"], "obj"):
            ref = domain.resolve_xref(env, node["refdoc"], app.builder, role, name, node, contnode)
            if ref is not None:
                return ref
    return None


def _internal(target, node, contnode):
    """The text of a reference to an existing, undocumented name of the package.

    The name as written (a module, or a name in the current module or a parent), or a
    short name defined in one of the package's modules that the build imported.
    """
    for name in _candidates(target, node.get("py:module"), node.get("py:class")):
        if name.startswith("bayes_tactile") and lookup(name) is not _MISSING:
            return contnode
    if "." not in target:
        for module_name, module in list(sys.modules.items()):
            if module_name.startswith("bayes_tactile") and hasattr(module, target):
                return contnode
    return None


def setup(app):
    """Register the resolver with Sphinx."""
    app.connect("missing-reference", _resolve)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
