"""The package's import graph: no circles, and data flows down (nothing low imports anything high).

Every import is counted, those inside functions too (a lazy import is still a dependency), from
the source's syntax tree (nothing is imported to read it)."""

from __future__ import annotations

import ast

from .conftest import REPO

PACKAGE = REPO / "edubal_drake"

#: Layers from low to high; a module may import only its own layer and those below.
LAYERS = (
    ("params", "ports", "paper", "files", "jsonout", "progress", "shipped"),
    ("plant", "rolling", "rolling_kernel", "servo_plant", "linearize", "identify", "design",
     "systems"),
    ("controllers", "station", "firmware", "disturbances"),
    ("analysis", "criteria", "scenarios", "closed_loop"),
    ("verify",),
    ("viz",),
    ("hardware", "firmware_export"),
    ("cli", "__main__"),
)


def _modules() -> dict[str, object]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(REPO).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


def _imports(name: str, path, modules) -> set[str]:
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = ".".join(package[:len(package) - node.level + 1] + [node.module or ""]) \
                if node.level else (node.module or "")
            base = base.rstrip(".")
            targets = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        elif isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            continue
        found |= {t for t in targets if t in modules and t != name}
    return found


def _graph():
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_itself_through_others():
    assert _cycles(_graph()) == []


def _layer(name: str) -> int:
    top = name.split(".")[1] if name.count(".") else ""
    for i, layer in enumerate(LAYERS):
        if top in layer:
            return i
    raise AssertionError(f"{name}: in no layer of tests/test_architecture.py")


def test_data_flows_down():
    wrong = [f"{a} imports {b}" for a, targets in _graph().items() if a != "edubal_drake"
             for b in targets if b != "edubal_drake" and _layer(b) > _layer(a)]
    assert wrong == []
