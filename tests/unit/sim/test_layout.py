"""gcs.sim's autopilot is its parts tied together, and the command line is one package (issue
21). The limits every package keeps are ``tests/unit/test_layout.py``'s."""

from __future__ import annotations

import ast

from tests.unit.layout import ROOT, files, import_graph, tree


def test_the_autopilot_ties_its_parts_and_none_of_them_imports_it() -> None:
    graph = import_graph("gcs.sim", "gcs.cli")
    assert {"gcs.sim.link", "gcs.sim.commands", "gcs.sim.failsafe"} <= graph["gcs.sim.autopilot"]
    importers = {m for m, deps in graph.items() if "gcs.sim.autopilot" in deps}
    assert importers <= {"gcs.sim", "gcs.sim.fleet", "gcs.cli.sim"}, importers


def test_the_command_line_is_one_package() -> None:
    top = sorted(p.name for p in (ROOT / "gcs").glob("*.py"))
    assert not [n for n in top if n.startswith("cli") or n == "demo.py"], top
    cli = files("gcs.cli")
    modules = {n.rsplit(".", 1)[1] for n in cli if n != "gcs.cli"}
    assert modules == {"__main__", "plan", "serve", "demo", "simulate", "sim"}
    for name in ("plan", "serve", "demo", "simulate", "sim"):
        module = tree(cli[f"gcs.cli.{name}"])
        assert "register" in {n.name for n in module.body if isinstance(n, ast.FunctionDef)}, name
