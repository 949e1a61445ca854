"""gcs.mission's runtime and service are their parts tied together (issue 21): each part one
concern (mixins of ``MissionRuntime`` / ``MissionService``), never importing the object that
ties them. The limits every package keeps are ``tests/unit/test_layout.py``'s."""

from __future__ import annotations

from tests.unit.layout import import_graph

PACKAGE = "gcs.mission"
RUNTIME_PARTS = ("stream", "phases", "pump", "wind", "commands", "failsafe", "tank")
SERVICE_PARTS = ("service_observe", "service_refly", "service_tanks", "pool", "active")


def test_the_runtime_and_the_service_import_their_parts_never_the_reverse() -> None:
    graph = import_graph(PACKAGE)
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
