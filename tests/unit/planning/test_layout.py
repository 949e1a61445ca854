"""gcs.planning is a pipeline of stage modules (issue 21). The limits every package keeps (module
and function sizes, no import cycle, docstrings) are ``tests/unit/test_layout.py``'s."""

from __future__ import annotations

import ast

from tests.unit.layout import files, import_graph, tree


def test_the_apf_and_its_compiled_kernel_share_one_config() -> None:
    graph = import_graph("gcs.planning")
    assert graph["gcs.planning.apf"] >= {"gcs.planning.apf_config"}
    assert graph["gcs.planning.apf_jit"] >= {"gcs.planning.apf_config"}
    assert "gcs.planning.apf" not in graph["gcs.planning.apf_jit"]


def test_planner_is_only_the_pipeline() -> None:
    module = tree(files("gcs.planning")["gcs.planning.planner"])
    functions = {n.name for n in module.body if isinstance(n, ast.FunctionDef)}
    assert functions == {"plan_field", "warm_up"}
    assert not [n for n in module.body if isinstance(n, ast.ClassDef)]
