"""The package's import graph has no cycles, and no module reads another module's private
names (``from x import _name`` or ``x._name``).

The graph is read from the source with ``ast``: every ``import``/``from ... import`` of an
``afc_mj`` module, at module level and inside functions alike (a function-level import is a
dependency too, only a later one). A cycle is a strongly connected component of more than one
module (Tarjan's algorithm). A private attribute read (``obj._name``) counts as another
module's private state when the reading module never defines that name itself.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "afc_mj"


def _modules() -> dict[str, Path]:
    out = {}
    for p in PKG.rglob("*.py"):
        parts = p.relative_to(PKG.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = p
    return out


def _imports(name: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, str | None]]:
    """(imported module, imported name or None) for every afc_mj import in ``path``."""
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for a in node.names:
                if f"{target}.{a.name}" in mods:
                    found.append((f"{target}.{a.name}", None))
                elif target in mods:
                    found.append((target, a.name))
        elif isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names if a.name in mods]
    return found


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    return {m: {t for t, _ in _imports(m, p, mods) if t != m} for m, p in mods.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_has_no_cycle():
    graph = _graph()
    assert len(graph) > 50 and graph["afc_mj.run.fast"]  # the graph was read
    assert _cycles(graph) == []


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_private_name_is_imported_from_another_module(name):
    mods = _modules()
    private = [f"{t}.{n}" for t, n in _imports(name, mods[name], mods)
               if n is not None and n.startswith("_") and not n.startswith("__")]
    assert private == [], f"{name} imports private names {private}"


def _private_reads(path: Path) -> list[str]:
    """``x._name`` reads in ``path`` of a private attribute the module itself never defines
    (assigns, or names as a function, class or argument): another module's private state.
    ``self._name`` and ``cls._name`` are the module's own."""
    tree = ast.parse(path.read_text())
    own = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            own.add(node.name)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store):
            own.add(node.attr)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            own.add(node.id)
        elif isinstance(node, ast.arg):
            own.add(node.arg)
    found = []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__") and node.attr not in own
                and not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"))):
            found.append(f"{path.name}:{node.lineno}: {ast.unparse(node)}")
    return found


@pytest.mark.parametrize("name", sorted(_modules()))
def test_no_module_reads_another_modules_private_attributes(name):
    assert _private_reads(_modules()[name]) == []


def test_the_private_read_finder_finds_one(tmp_path):
    p = tmp_path / "m.py"
    p.write_text("def f(a):\n    return a._secret + a._own\n\ndef g(b):\n    b._own = 1\n")
    assert _private_reads(p) == ["m.py:2: a._secret"]
