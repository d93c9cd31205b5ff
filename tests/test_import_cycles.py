"""No import cycle among crossllm's modules: each module's imports, wherever they stand (module
level, inside a function or a class, in try/if blocks; only those under ``if TYPE_CHECKING``
are left out, as they never run), form a graph without a cycle. A cycle works only in some
import orders, and it says that two modules should be one or a third is missing; an import
moved into a function hides a cycle from a module-level check without removing it.

And no crossllm module imports another's private (underscore-prefixed) name: a name used
across modules is part of the package's interface and is named as such."""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "crossllm"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _all_imports(tree: ast.Module):
    """Every import node of a module, in functions and classes too; an ``if TYPE_CHECKING:``
    block's body is skipped (its ``else`` is not)."""
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If) and _is_type_checking(node):
            stack += [node.test, *node.orelse]
        else:
            stack += list(ast.iter_child_nodes(node))


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _resolve(node: ast.ImportFrom, name: str, path: Path) -> str:
    """The absolute module a ``from ... import`` in module ``name`` (file ``path``) reads from."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    if not node.level:
        return node.module or ""
    base = package.split(".")[: len(package.split(".")) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph() -> dict[str, set[str]]:
    modules = _modules()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in _all_imports(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = _resolve(node, name, path)
                # "from pkg import sub" imports the submodule where there is one
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base for a in node.names]
            graph[name] |= {t for t in targets if t in modules and t != name}
    return graph


def strongly_connected(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components with more than one module (or a module that
    imports itself): each is a set of modules that import one another in a circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:  # the package's graph is shallow: recursion is fine
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph.get(v, ()):
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def private_imports() -> list[str]:
    """``module:line: name from other`` for each underscore-prefixed (not dunder) name that a
    crossllm module imports from another, or reads as an attribute of a crossllm module it
    imported (``from ..model import loading; loading._probe()``). An alias is not the name:
    ``import check as _check`` imports the public ``check``."""
    def private(n: str) -> bool:
        return n.startswith("_") and not (n.startswith("__") and n.endswith("__"))

    modules = _modules()
    found = []
    for name, path in modules.items():
        tree = ast.parse(path.read_text())
        bound: dict[str, str] = {}  # local name -> the crossllm module it is bound to
        for node in _all_imports(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in modules and a.name != name:
                        if private(a.name.rpartition(".")[2]):
                            found.append(f"{name}:{node.lineno}: module {a.name}")
                        if a.asname:
                            bound[a.asname] = a.name
                continue
            base = _resolve(node, name, path)
            for a in node.names:
                sub = f"{base}.{a.name}"
                if sub in modules:  # a submodule
                    bound[a.asname or a.name] = sub
                if (base in modules or sub in modules) and base != name and private(a.name):
                    found.append(f"{name}:{node.lineno}: {a.name} from {base}")
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in bound and private(node.attr)):
                found.append(f"{name}:{node.lineno}: {node.attr} of {bound[node.value.id]}")
    return sorted(found)


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(node: str, path: list[str]) -> list[str] | None:
        state[node] = 1
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [node, nxt] if nxt in path else [node, nxt]
            if nxt not in state:
                found = visit(nxt, path + [node])
                if found:
                    return found
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state:
            found = visit(start, [])
            if found:
                return found
    return None


def test_the_package_has_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)
    assert strongly_connected(graph) == []


def test_no_module_imports_a_private_name_of_another():
    assert private_imports() == []


def test_the_cycle_finder_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) is not None
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None
    assert strongly_connected({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}, "e": {"e"}}) == [["a", "b", "c"],
                                                                                                 ["e"]]
    assert strongly_connected({"a": {"b", "c"}, "b": {"c"}, "c": set()}) == []
    graph = import_graph()
    assert "crossllm.model.factory" in graph["crossllm.model.modeling"]  # module-level: the graph sees it
    assert "crossllm.model.modeling" not in graph["crossllm.model.factory"]  # under TYPE_CHECKING only
    assert "crossllm.training.train" in graph["crossllm.cli"]  # inside a function: the graph sees it too


def test_the_walk_sees_imports_in_functions_and_skips_type_checking_only():
    tree = ast.parse(
        "import a\n"
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import hidden\nelse:\n    import shown_else\n"
        "def f():\n    import in_function\n    if x:\n        from .deep import y\n"
        "class C:\n    def m(self):\n        import in_method\n"
        "try:\n    import in_try\nexcept ImportError:\n    pass\n")
    names = {a.name if isinstance(n, ast.Import) else (n.module or "") for n in _all_imports(tree) for a in n.names}
    assert names == {"a", "typing", "shown_else", "in_function", "deep", "in_method", "in_try"}


def test_the_graph_covers_the_sub_packages():
    graph = import_graph()
    for package in ("model", "action", "configuration", "training", "evaluation", "methods", "tasks", "data",
                    "adapters"):
        assert f"crossllm.{package}" in graph and any(m.startswith(f"crossllm.{package}.") for m in graph), package
    assert "crossllm.evaluation.diagnostics" in graph["crossllm.training.train"]  # relative imports across them
    assert "crossllm.action.lstm" in graph["crossllm.model.modeling"]
