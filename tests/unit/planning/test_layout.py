"""gcs.planning stays in rooms of a readable size, with no import cycle (issue 21).

By hand: ``python -c "import ast,pathlib;[print(f'{len(t.splitlines()):5d} {p.name:17s}',
max(((n.end_lineno-n.lineno+1,n.name) for n in ast.walk(ast.parse(t)) if isinstance(n,
(ast.FunctionDef,ast.AsyncFunctionDef))),default=(0,'-'))) for p in
sorted(pathlib.Path('gcs/planning').glob('*.py')) for t in [p.read_text()]]"``
lists each module's lines and its longest function.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[3] / "gcs" / "planning"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 120


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text()) for p in sorted(PACKAGE.glob("*.py"))}


def _imports(tree: ast.Module) -> set[str]:
    """The gcs.planning modules a module imports, anywhere in it (lazy imports too)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "gcs.planning":
                out |= {a.name for a in node.names}
            elif node.module.startswith("gcs.planning."):
                out.add(node.module.split(".")[2])
        elif isinstance(node, ast.Import):
            out |= {a.name.split(".")[2] for a in node.names if a.name.startswith("gcs.planning.")}
    return out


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
    sizes = {p.name: len(p.read_text().splitlines()) for p in PACKAGE.glob("*.py")}
    assert {n: k for n, k in sizes.items() if k > MAX_MODULE_LINES} == {}


def test_no_function_is_over_120_lines() -> None:
    long = {
        f"{name}.{n.name}": n.end_lineno - n.lineno + 1
        for name, tree in _modules().items()
        for n in ast.walk(tree)
        if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)
        and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES
    }
    assert long == {}


def test_no_import_cycle_lazy_imports_included() -> None:
    graph = {name: _imports(tree) for name, tree in _modules().items()}
    assert graph["apf"] >= {"apf_config"} and "apf" not in graph["apf_jit"]
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def test_the_cycle_finder_finds_one() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_planner_is_only_the_pipeline() -> None:
    tree = _modules()["planner"]
    functions = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert functions == {"plan_field", "warm_up"}
    assert not [n for n in tree.body if isinstance(n, ast.ClassDef)]
