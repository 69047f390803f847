"""Imports run one way: no circle anywhere in the four packages, and no part imports the server.

Every import counts, also those inside functions and under ``TYPE_CHECKING``: a circle hidden
in a function is still a circle a reader has to untangle. Read with ``ast``, nothing imported.
"""
from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("c5xd", "kinematics", "slicing", "clients")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))}


def imports_of(name: str, path: Path, known: dict[str, Path]) -> dict[str, int]:
    """The known modules ``name`` imports, each with the first line that does."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: dict[str, int] = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(up + ([node.module] if node.module else []))
            # "from pkg import mod" imports the module pkg.mod; "from mod import name" imports mod
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        else:
            continue
        for target in targets:
            if target in known and target != name:
                found.setdefault(target, node.lineno)
    return found


def graph() -> dict[str, dict[str, int]]:
    known = modules()
    return {name: imports_of(name, path, known) for name, path in known.items()}


def circles(g: dict[str, dict[str, int]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in g:
        if root in index:
            continue
        work = [(root, iter(g[root]))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, edges = work[-1]
            w = next(edges, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(g[w])))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == v:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def describe(component: list[str], g: dict[str, dict[str, int]]) -> str:
    inside = set(component)
    return "; ".join(f"{a} imports {b} (line {line})" for a in component
                     for b, line in sorted(g[a].items()) if b in inside)


def test_no_import_circle():
    g = graph()
    assert len(g) > 100   # the walk found the packages (a wrong root would pass vacuously)
    found = circles(g)
    assert not found, "import circles:\n" + "\n".join(describe(c, g) for c in found)


def test_no_part_imports_the_server():
    g = graph()
    importers = sorted(name for name, deps in g.items() if "c5xd.http.server" in deps)
    assert importers == ["c5xd.main"]


def test_the_check_finds_a_circle():
    # the same walk over a made-up graph: a circle of three, and a tail that is not one
    g = {"a": {"b": 1}, "b": {"c": 1}, "c": {"a": 3}, "d": {"a": 1}}
    assert circles(g) == [["a", "b", "c"]]
    assert "c imports a (line 3)" in describe(["a", "b", "c"], g)
