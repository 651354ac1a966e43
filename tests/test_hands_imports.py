"""Imports inside `graspbench.hands` go one way: no module of the package imports, at any depth or
inside a function, a module that imports it back (spec.py imports couplings.py; couplings.py, which
holds the coupling data types, imports nothing from spec.py)."""

import ast
from pathlib import Path

import graspbench.hands

PACKAGE = Path(graspbench.hands.__file__).parent


def _hands_imports(path: Path) -> tuple[set[str], list[str]]:
    """(`graspbench.hands.*` modules `path` imports anywhere, those imported inside a function)."""
    tree = ast.parse(path.read_text())
    found, deferred = set(), []
    funcs = [n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    inner = {id(n) for f in funcs for n in ast.walk(f) if n is not f}
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "graspbench.hands":
                names = [f"graspbench.hands.{a.name}" for a in node.names if (PACKAGE / f"{a.name}.py").is_file()]
                names = names or ["graspbench.hands"]
            elif node.module.startswith("graspbench.hands."):
                names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("graspbench.hands")]
        found.update(n.removeprefix("graspbench.hands.") for n in names)
        if names and id(node) in inner:
            deferred += names
    return found - {"graspbench.hands"}, deferred


def test_no_import_circle_and_no_deferred_import_inside_graspbench_hands():
    graph, deferred = {}, {}
    for path in sorted(PACKAGE.glob("*.py")):
        graph[path.stem], deferred[path.stem] = _hands_imports(path)
    assert not {m: d for m, d in deferred.items() if d}, deferred

    def reach(start: str) -> set[str]:
        seen, todo = set(), list(graph.get(start, ()))
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo += graph.get(m, ())
        return seen

    circles = sorted(m for m in graph if m in reach(m))
    assert not circles, {m: sorted(graph[m]) for m in circles}
    assert "spec" not in graph["couplings"] and "couplings" in graph["spec"]
