"""gcs.sim and gcs.cli stay in rooms of a readable size, with no import cycle (issue 21).

The same limits as ``tests/unit/planning/test_layout.py``: no module over 600 lines, no function
over 120, no import cycle — lazy imports (inside functions) included, imports only for type
checking (``if TYPE_CHECKING:``, never executed) not. The graph spans both packages, so a cycle
through the command line and the simulator is found too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
PACKAGES = ("gcs.sim", "gcs.cli")
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 120


def _files(package: str) -> dict[str, Path]:
    """Dotted module name → file (the package's ``__init__`` under the package's name)."""
    folder = ROOT.joinpath(*package.split("."))
    return {
        package if p.stem == "__init__" else f"{package}.{p.stem}": p
        for p in sorted(folder.glob("*.py"))
    }


def _all_files() -> dict[str, Path]:
    return {name: path for pkg in PACKAGES for name, path in _files(pkg).items()}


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


def _imports(tree: ast.Module, known: set[str]) -> set[str]:
    """The modules of ``known`` a module imports (``from pkg import mod`` names the module;
    ``from pkg import name`` the package's ``__init__``)."""
    out: set[str] = set()
    for node in _import_nodes(tree):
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


def _graph() -> dict[str, set[str]]:
    files = _all_files()
    known = set(files)
    return {name: _imports(ast.parse(p.read_text()), known) - {name} for name, p in files.items()}


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a path of module names, or None."""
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


@pytest.mark.parametrize("package", PACKAGES)
def test_no_module_is_over_600_lines(package: str) -> None:
    sizes = {n: len(p.read_text().splitlines()) for n, p in _files(package).items()}
    assert {n: k for n, k in sizes.items() if k > MAX_MODULE_LINES} == {}


@pytest.mark.parametrize("package", PACKAGES)
def test_no_function_is_over_120_lines(package: str) -> None:
    long = {
        f"{name}.{n.name}": n.end_lineno - n.lineno + 1
        for name, path in _files(package).items()
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    }
    assert long == {}


def test_no_import_cycle_lazy_imports_included() -> None:
    graph = _graph()
    # the object that ties the autopilot's parts is imported by none of them (at run time)
    assert {"gcs.sim.link", "gcs.sim.commands", "gcs.sim.failsafe"} <= graph["gcs.sim.autopilot"]
    importers = {m for m, deps in graph.items() if "gcs.sim.autopilot" in deps}
    assert importers <= {"gcs.sim", "gcs.sim.fleet", "gcs.cli.sim"}, importers
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_the_cycle_finder_finds_one() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_type_checking_imports_are_left_out_lazy_ones_kept() -> None:
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from gcs.sim.autopilot import Autopilot\n"
        "def f():\n    from gcs.sim import fleet\n"
    )
    assert _imports(tree, {"gcs.sim.autopilot", "gcs.sim.fleet"}) == {"gcs.sim.fleet"}


def test_every_module_says_what_it_holds() -> None:
    missing = [
        n for n, p in _all_files().items() if not ast.get_docstring(ast.parse(p.read_text()))
    ]
    assert missing == []


def test_the_command_line_is_one_package() -> None:
    top = sorted(p.name for p in (ROOT / "gcs").glob("*.py"))
    assert not [n for n in top if n.startswith("cli") or n == "demo.py"], top
    modules = {n.rsplit(".", 1)[1] for n in _files("gcs.cli") if n != "gcs.cli"}
    assert modules == {"__main__", "plan", "serve", "demo", "simulate", "sim"}
    for name in ("plan", "serve", "demo", "simulate", "sim"):
        tree = ast.parse((ROOT / "gcs" / "cli" / f"{name}.py").read_text())
        assert "register" in {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}, name
