"""Every package of ``gcs`` stays in rooms of a readable size, with no import cycle (issue 21):
no module over 600 lines, no function over 120, no import cycle anywhere in ``gcs`` (lazy imports
included, ``if TYPE_CHECKING:`` ones not: :mod:`tests.unit.layout`), a docstring each. What ties
a package's parts together is tested beside it (``tests/unit/<package>/test_layout.py``).

By hand: ``python -c "from tests.unit.layout import *; print(long_modules('gcs', 400))"``.
"""

from __future__ import annotations

import ast

from tests.unit.layout import (
    cycle,
    files,
    import_graph,
    imports,
    long_functions,
    long_modules,
    undocumented,
)


def test_no_module_is_over_600_lines() -> None:
    assert long_modules("gcs") == {}


def test_no_function_is_over_120_lines() -> None:
    assert long_functions("gcs") == {}


def test_no_import_cycle_in_gcs() -> None:
    graph = import_graph("gcs")
    assert len(graph) > 100 and graph["gcs.planning.apf"] >= {"gcs.planning.apf_config"}
    assert cycle(graph) is None, " -> ".join(cycle(graph) or [])


def test_every_module_says_what_it_holds() -> None:
    assert undocumented("gcs") == []


def test_the_layout_reader_finds_what_it_should() -> None:
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": set()}) is None
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    from gcs.mission.runtime import MissionRuntime\n"
        "def f():\n    from gcs.mission import pump\n"
        "import gcs.geo\nfrom gcs.planning import plan_field\n"
    )
    known = {"gcs.mission.runtime", "gcs.mission.pump", "gcs.geo", "gcs.planning"}
    assert imports(tree, known) == {"gcs.mission.pump", "gcs.geo", "gcs.planning"}
    found = files("gcs.planning")
    assert "gcs.planning" in found and found["gcs.planning"].name == "__init__.py"
    assert "gcs.store.migrations.versions" in files("gcs.store")
