"""No import cycle inside ``vsenvs``: the static import graph of its modules has no strongly connected component.

Every import statement counts, at module level or deferred inside a function (a deferred import hides a cycle
from the interpreter, it does not remove it: the two modules still cannot be understood, tested or moved one
without the other); only imports under ``if TYPE_CHECKING:`` are left out, since they never run. An edge goes to
the module named, or to the package when the name is not a module (``from vsenvs.envs import observers`` is an
edge to ``vsenvs.envs.observers``; ``from vsenvs.envs.base import X`` to ``vsenvs.envs.base``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import vsenvs

PACKAGE_ROOT = Path(vsenvs.__file__).parent


def _modules(root: Path, package: str) -> dict[str, Path]:
    modules = {}
    for path in sorted(root.rglob("*.py")):
        parts = [package, *path.relative_to(root).with_suffix("").parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def _imported_names(tree: ast.AST, package_of_module: str) -> list[tuple[tuple[str, ...], int]]:
    """(candidate dotted names, line) of every import in ``tree`` outside ``if TYPE_CHECKING:`` blocks.

    ``import a.b`` gives ``("a.b",)``; ``from a.b import c`` gives ``("a.b.c", "a.b")``: the first that is a module
    of the package is the one imported.
    """
    out: list[tuple[tuple[str, ...], int]] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        for child in ast.iter_child_nodes(node):
            if _is_type_checking(child):
                todo.extend(child.orelse)
                continue
            if isinstance(child, ast.Import):
                out.extend(((alias.name,), child.lineno) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:  # a relative import: resolve against the importing module's package
                    parts = package_of_module.split(".")
                    anchor = parts[: len(parts) - child.level + 1]
                    base = ".".join([*anchor, base] if base else anchor)
                out.extend(((f"{base}.{alias.name}", base), child.lineno) for alias in child.names)
            todo.append(child)
    return out


def import_graph(root: Path, package: str) -> dict[str, dict[str, int]]:
    """module -> {imported module of the same package: line of the import} for every module under ``root``."""
    modules = _modules(root, package)
    graph: dict[str, dict[str, int]] = {name: {} for name in modules}
    for name, path in modules.items():
        own_package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for candidates, line in _imported_names(tree, own_package):
            target = next((c for c in candidates if c in modules), candidates[-1])
            while target not in modules and "." in target:  # a name inside a module: the module
                target = target.rpartition(".")[0]
            if target in modules and target != name:
                graph[name].setdefault(target, line)
    return graph


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(graph[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = len(index)
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(graph[succ])))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
    return found


def _describe(graph: dict[str, dict[str, int]], component: list[str]) -> str:
    return "; ".join(f"{a} -> {b} (line {line})" for a in component for b, line in graph[a].items()
                     if b in component)


def test_vsenvs_has_no_import_cycle():
    graph = import_graph(PACKAGE_ROOT, "vsenvs")
    assert len(graph) > 40 and "vsenvs.envs.point_depth" in graph  # the whole package was read
    assert graph["vsenvs.envs.point_depth"].keys() >= {"vsenvs.envs.observers", "vsenvs.envs.base"}
    found = cycles(graph)
    assert not found, "import cycles: " + " | ".join(_describe(graph, c) for c in found)


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_the_check_finds_a_cycle_through_a_deferred_import_and_not_a_type_checking_one(tmp_path):
    _write(tmp_path / "pkg", {
        "__init__.py": "",
        "sub/__init__.py": "",
        "sub/a.py": "from pkg.sub import b\n",
        "sub/b.py": "def f():\n    from pkg.sub.c import g\n",
        "sub/c.py": "from .a import x\n",
        "d.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.e import y\n",
        "e.py": "import pkg.d\nfrom pkg.sub.a import x\n",
    })
    graph = import_graph(tmp_path / "pkg", "pkg")
    assert graph["pkg.sub.a"] == {"pkg.sub.b": 1}
    assert graph["pkg.sub.c"] == {"pkg.sub.a": 1}
    assert graph["pkg.d"] == {}
    assert cycles(graph) == [["pkg.sub.a", "pkg.sub.b", "pkg.sub.c"]]
