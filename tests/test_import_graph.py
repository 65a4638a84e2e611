"""No module of `lrxr` imports, directly or through others, a module that imports it back.

The graph is read from the source (every `import`, including those under `TYPE_CHECKING` and
inside functions), so a circle fails here even when Python's import order happens to hide it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

import lrxr

PACKAGE = Path(lrxr.__file__).parent


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(source: str, module: str, is_package: bool, modules: set[str]) -> set[str]:
    """The `modules` that `module`'s source names in an import (a name from a package is the
    submodule when there is one, else the package)."""
    package = module if is_package else module.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [f"{base}.{alias.name}" for alias in node.names] + [base]
        else:
            continue
        for name in names:
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != module:
                found.add(name)
                break
    return found


def import_graph() -> nx.DiGraph:
    paths = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = nx.DiGraph()
    for module, path in paths.items():
        graph.add_node(module)
        deps = _imports(path.read_text(), module, path.name == "__init__.py", set(paths))
        graph.add_edges_from((module, dep) for dep in deps)
    return graph


def test_the_package_has_no_import_circle():
    circles = [sorted(c) for c in nx.strongly_connected_components(import_graph()) if len(c) > 1]
    assert circles == []


def test_imports_under_type_checking_in_functions_and_relative_ones_count():
    source = """
from typing import TYPE_CHECKING
if TYPE_CHECKING:
    from p.a import A
def f():
    import p.b
from . import c
from .d import name_in_d
"""
    modules = {"p", "p.a", "p.b", "p.c", "p.d", "p.e"}
    assert _imports(source, "p.e", False, modules) == {"p.a", "p.b", "p.c", "p.d"}


def test_the_package_graph_holds_the_loop_and_its_validation():
    graph = import_graph()
    assert graph.has_edge("lrxr.training.loop", "lrxr.training.validation")
    assert graph.has_edge("lrxr.training.validation", "lrxr.training.setup")
