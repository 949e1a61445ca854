"""What the layout tests read from the source (issue 21): modules, their sizes, their longest
functions and their import graph, found with :mod:`ast` without importing anything.

Imports count wherever they are (lazy ones inside functions included: they run), except under
``if TYPE_CHECKING:`` (never executed, so never a cycle at run time). ``from pkg import mod``
names the module ``pkg.mod``; ``from pkg import name`` the package's ``__init__`` (``pkg``).
A function's length runs from its ``def`` to its last line, nested functions included.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 120


def files(package: str) -> dict[str, Path]:
    """Dotted module name → file for ``package`` and its sub-packages (each ``__init__``
    under its package's name)."""
    folder = ROOT.joinpath(*package.split("."))
    out: dict[str, Path] = {}
    for p in sorted(folder.rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


@cache
def tree(path: Path) -> ast.Module:
    """The parsed module (parsed once per run)."""
    return ast.parse(path.read_text())


def module_lines(package: str) -> dict[str, int]:
    return {name: len(p.read_text().splitlines()) for name, p in files(package).items()}


def long_modules(package: str, limit: int = MAX_MODULE_LINES) -> dict[str, int]:
    """The modules of ``package`` over ``limit`` lines, with their lengths."""
    return {n: k for n, k in module_lines(package).items() if k > limit}


def long_functions(package: str, limit: int = MAX_FUNCTION_LINES) -> dict[str, int]:
    """``module.function`` → lines, for the functions of ``package`` over ``limit``."""
    return {
        f"{name}.{n.name}": n.end_lineno - n.lineno + 1
        for name, path in files(package).items()
        for n in ast.walk(tree(path))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno is not None
        and n.end_lineno - n.lineno + 1 > limit
    }


def undocumented(package: str) -> list[str]:
    """The modules of ``package`` without a docstring."""
    return [n for n, p in files(package).items() if not ast.get_docstring(tree(p))]


def _is_type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and ast.unparse(node.test) in (
        "TYPE_CHECKING",
        "typing.TYPE_CHECKING",
    )


def _import_nodes(node: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import in ``node``, at any depth, except under ``if TYPE_CHECKING:``."""
    if _is_type_checking(node):
        return []
    own = [node] if isinstance(node, ast.Import | ast.ImportFrom) else []
    return own + [i for child in ast.iter_child_nodes(node) for i in _import_nodes(child)]


def imports(module: ast.Module, known: set[str]) -> set[str]:
    """The modules of ``known`` that ``module`` imports at run time."""
    out: set[str] = set()
    for node in _import_nodes(module):
        if isinstance(node, ast.ImportFrom) and node.module:
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                if sub in known:
                    out.add(sub)
                elif node.module in known:
                    out.add(node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name in known}
    return out


def import_graph(*packages: str) -> dict[str, set[str]]:
    """Module → the modules (of ``packages``) it imports, itself left out."""
    found = {name: p for pkg in packages for name, p in files(pkg).items()}
    known = set(found)
    return {name: imports(tree(p), known) - {name} for name, p in found.items()}


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a path of module names (first = last), or None."""
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for dep in sorted(graph.get(m, ())):
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None
