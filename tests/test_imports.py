"""The package's import structure: no import cycles, and no module's private names used by another.

The graph is read from the source with ``ast`` (nothing is imported). A module-level import ``A -> B``
is an edge; an import inside a function (deferred, e.g. to keep torch out of start-up) is an edge of
the "deferred" graph. Private means a name starting with one underscore (``_x``) imported from, or read
as an attribute of, another pointdata module; private *modules* (``pointdata._fs``) are the package's
internal helpers and may be imported anywhere inside pointdata.
"""

from __future__ import annotations

import ast
from pathlib import Path

from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

PKG = Path(__file__).resolve().parents[1] / "pointdata"

# Private names still imported across modules, each in a file another helper of this round is moving or
# editing (issue 14): (importing module, imported-from module, name). An entry may go stale (the import
# removed); a private import not listed here fails the test.
ALLOWED_PRIVATE: set[tuple[str, str, str]] = {  # (module, imported from, name): none left
}
# Cycles through deferred imports are allowed only outside these packages (elsewhere they are being
# moved this round: ingest/, sync/, dataset/); inside them, none at all.
NO_DEFERRED_CYCLES = ("pointdata.inspect", "pointdata.splits")


def _modules() -> dict[str, tuple[ast.Module, bool]]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (ast.parse(p.read_text(encoding="utf-8"), str(p)), is_pkg)
    return out


MODULES = _modules()


def _base(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    pkg = mod.split(".") if is_pkg else mod.split(".")[:-1]
    pkg = pkg[:len(pkg) - (node.level - 1)]
    return ".".join(pkg + ([node.module] if node.module else []))


def _imports(mod: str):
    """(line, target module, imported name or None, module-level?) for each pointdata import of ``mod``."""
    tree, is_pkg = MODULES[mod]
    top = set()

    def walk_top(body):  # statements run at import time: the module body and its if/try blocks
        for n in body:
            if isinstance(n, (ast.Import, ast.ImportFrom)):
                top.add(id(n))
            elif isinstance(n, ast.If) and "TYPE_CHECKING" not in ast.unparse(n.test):
                walk_top(n.body), walk_top(n.orelse)
            elif isinstance(n, ast.Try):
                walk_top(n.body), walk_top(n.orelse), walk_top(n.finalbody)
                for h in n.handlers:
                    walk_top(h.body)

    walk_top(tree.body)
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            for a in n.names:
                if a.name.split(".")[0] == "pointdata":
                    yield n.lineno, a.name, None, id(n) in top
        elif isinstance(n, ast.ImportFrom):
            base = _base(mod, is_pkg, n)
            if base.split(".")[0] != "pointdata":
                continue
            for a in n.names:
                sub = f"{base}.{a.name}"
                yield n.lineno, (sub if sub in MODULES else base), (None if sub in MODULES else a.name), id(n) in top


def _cycles(module_level_only: bool) -> list[list[str]]:
    names = sorted(MODULES)
    index = {m: i for i, m in enumerate(names)}
    edges = {(index[m], index[t]) for m in names for _, t, _, top in _imports(m)
             if t in index and t != m and (top or not module_level_only)}
    rows, cols = zip(*edges)
    n, label = connected_components(coo_matrix(([1] * len(rows), (rows, cols)), shape=(len(names),) * 2),
                                    directed=True, connection="strong")
    comps = [[names[i] for i in range(len(names)) if label[i] == c] for c in range(n)]
    return [c for c in comps if len(c) > 1]


def test_no_import_cycle_at_module_level():
    """Importing any pointdata module never re-enters a module still being imported."""
    assert _cycles(module_level_only=True) == []


def test_no_import_cycle_in_inspect_and_splits_even_through_deferred_imports():
    bad = [c for c in _cycles(module_level_only=False) if any(m.startswith(NO_DEFERRED_CYCLES) for m in c)]
    assert bad == []


def test_the_cycle_finder_finds_a_cycle():
    """The check above can fail: a deferred import from splits.store back to splits.api is a cycle."""
    tree, is_pkg = MODULES["pointdata.splits.store"]
    extra = ast.parse("def f():\n    from .api import make_split\n")
    MODULES["pointdata.splits.store"] = (ast.Module(body=tree.body + extra.body, type_ignores=[]), is_pkg)
    try:
        found = _cycles(module_level_only=False)
        assert any({"pointdata.splits.api", "pointdata.splits.store"} <= set(c) for c in found)
        assert _cycles(module_level_only=True) == []
    finally:
        MODULES["pointdata.splits.store"] = (tree, is_pkg)


def _private_uses() -> set[tuple[str, str, str, int]]:
    """(module, other module, private name, line): ``from other import _x``, or ``other._x`` where
    ``other`` is a pointdata module bound by an import."""
    found = set()
    for mod in MODULES:
        tree, is_pkg = MODULES[mod]
        bound = {}  # local name -> pointdata module it stands for
        for line, target, name, _ in _imports(mod):
            if name is not None and name.startswith("_") and not name.startswith("__") and target != mod:
                found.add((mod, target, name, line))
        for n in ast.walk(tree):
            if isinstance(n, ast.ImportFrom) and _base(mod, is_pkg, n).split(".")[0] == "pointdata":
                for a in n.names:
                    sub = f"{_base(mod, is_pkg, n)}.{a.name}"
                    if sub in MODULES:
                        bound[a.asname or a.name] = sub
            elif isinstance(n, ast.Import):
                for a in n.names:
                    if a.asname and a.name in MODULES:
                        bound[a.asname] = a.name
        for n in ast.walk(tree):
            if (isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name) and n.value.id in bound
                    and n.attr.startswith("_") and not n.attr.startswith("__") and bound[n.value.id] != mod):
                found.add((mod, bound[n.value.id], n.attr, n.lineno))
    return found


def test_no_private_name_is_used_across_modules():
    bad = sorted(f"{m}:{line} uses {name} of {other}" for m, other, name, line in _private_uses()
                 if (m, other, name) not in ALLOWED_PRIVATE)
    assert bad == [], "make the name public (or move it to the module that uses it):\n" + "\n".join(bad)


def test_the_private_check_sees_both_forms():
    found = {(m, o, n) for m, o, n, _ in _private_uses()}
    assert ("pointdata.calibrate.images", "pointdata.sources.mcap", "_Mcap") in found or \
        not any(n == "_Mcap" for _, _, n in found)  # the listed import, while it exists
    tree, is_pkg = MODULES["pointdata.query"]
    extra = ast.parse("from .splits import store as st\nfrom .inspect.scene import _apply\ndef f():\n    st._atomic_write\n")
    MODULES["pointdata.query"] = (ast.Module(body=tree.body + extra.body, type_ignores=[]), is_pkg)
    try:
        found = {(m, o, n) for m, o, n, _ in _private_uses()}
    finally:
        MODULES["pointdata.query"] = (tree, is_pkg)
    assert ("pointdata.query", "pointdata.inspect.scene", "_apply") in found
    assert ("pointdata.query", "pointdata.splits.store", "_atomic_write") in found
