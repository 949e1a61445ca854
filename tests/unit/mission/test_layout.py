"""gcs.mission stays in rooms of a readable size, with no import cycle (issue 21).

The same limits as ``tests/unit/planning/test_layout.py`` and ``tests/unit/sim/test_layout.py``:
no module over 600 lines, no function over 120, no import cycle — lazy imports (inside
functions) included, imports only for type checking (``if TYPE_CHECKING:``, never executed)
not. The runtime's parts (one concern each, mixins of ``MissionRuntime``) and the service's
never import the object that ties them.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = "gcs.mission"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 120
RUNTIME_PARTS = ("stream", "phases", "pump", "wind", "commands", "failsafe", "tank")
SERVICE_PARTS = ("service_observe", "service_refly", "service_tanks", "pool", "active")


def _files(package: str) -> dict[str, Path]:
    """Dotted module name → file (the package's ``__init__`` under the package's name)."""
    folder = ROOT.joinpath(*package.split("."))
    return {
        package if p.stem == "__init__" else f"{package}.{p.stem}": p
        for p in sorted(folder.glob("*.py"))
    }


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
    files = _files(PACKAGE)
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


def test_no_module_is_over_600_lines() -> None:
    sizes = {n: len(p.read_text().splitlines()) for n, p in _files(PACKAGE).items()}
    assert {n: k for n, k in sizes.items() if k > MAX_MODULE_LINES} == {}


def test_no_function_is_over_120_lines() -> None:
    long = {
        f"{name}.{n.name}": n.end_lineno - n.lineno + 1
        for name, path in _files(PACKAGE).items()
        for n in ast.walk(ast.parse(path.read_text()))
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    }
    assert long == {}


def test_no_import_cycle_lazy_imports_included() -> None:
    graph = _graph()
    runtime, service = f"{PACKAGE}.runtime", f"{PACKAGE}.service"
    assert {f"{PACKAGE}.{m}" for m in RUNTIME_PARTS} <= graph[runtime]
    assert {f"{PACKAGE}.{m}" for m in SERVICE_PARTS} <= graph[service]
    # the objects that tie the parts are imported by none of their parts (at run time); the
    # service's side builds runtimes, the runtime's side never reaches the service
    importers = {m.rsplit(".", 1)[1] for m, deps in graph.items() if runtime in deps}
    assert not importers & set(RUNTIME_PARTS), importers
    assert not {m for m, deps in graph.items() if service in deps}
    assert not {m for p in RUNTIME_PARTS for m in graph[f"{PACKAGE}.{p}"]} & {
        f"{PACKAGE}.{m}" for m in (*SERVICE_PARTS, "service")
    }
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_the_cycle_finder_finds_one() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_type_checking_imports_are_left_out_lazy_ones_kept() -> None:
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from gcs.mission.runtime import MissionRuntime\n"
        "def f():\n    from gcs.mission import pump\n"
    )
    assert _imports(tree, {"gcs.mission.runtime", "gcs.mission.pump"}) == {"gcs.mission.pump"}


def test_every_module_says_what_it_holds() -> None:
    missing = [
        n for n, p in _files(PACKAGE).items() if not ast.get_docstring(ast.parse(p.read_text()))
    ]
    assert missing == []


def test_the_runtime_and_the_service_only_tie_their_parts() -> None:
    """MissionRuntime and MissionService are made of their parts' mixins, one per concern;
    what is left in their own modules is state, bookkeeping and the mission's flow."""
    from gcs.mission.runtime import MissionRuntime
    from gcs.mission.service import MissionService

    parts = {c.__module__.rsplit(".", 1)[1] for c in MissionRuntime.__mro__[1:-1]}
    assert parts == set(RUNTIME_PARTS)
    parts = {c.__module__.rsplit(".", 1)[1] for c in MissionService.__mro__[1:-1]}
    assert parts == {"service_observe", "service_refly", "service_tanks"}
    own = {n for n, v in vars(MissionRuntime).items() if callable(v) and not n.startswith("__")}
    assert own == {"_move", "_event", "_spawn", "summary"}
