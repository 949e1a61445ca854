"""gcs.store: migrations match the models, every entity round-trips, cascades, cursor paging,
atomicity, interrupted missions, persistence across reopen, concurrent writers.

Runs on SQLite files in tmp_path; the backend-neutral tests also run on PostgreSQL when
``GCS_TEST_POSTGRES_URL`` names a scratch database (its ``public`` schema is wiped per test).
"""

from __future__ import annotations

import os
import threading
from argparse import Namespace
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Column, Integer, MetaData, event, func, inspect, select, text

from gcs.store import (
    InUseError,
    InvalidValueError,
    MissingReferenceError,
    NewEvent,
    Store,
    current_revision,
    head_revision,
    make_engine,
    migrate,
)
from gcs.store.db import MIGRATIONS_DIR
from gcs.store.models import Base, EventRow, ObstacleRow, PlanRow
from gcs.store.repo import INTERRUPTED_TEXT

TABLES = {
    "fields",
    "obstacles",
    "plans",
    "missions",
    "mission_vehicles",
    "events",
    "vehicle_states",
    "coverage_snapshots",
}
PG_URL = os.environ.get("GCS_TEST_POSTGRES_URL")


def _sqlite_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'gcs.db'}"


def _wipe_postgres(url: str) -> None:
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.exec_driver_sql("DROP SCHEMA public CASCADE")
        conn.exec_driver_sql("CREATE SCHEMA public")
    engine.dispose()


@pytest.fixture(
    params=[
        "sqlite",
        pytest.param(
            "postgresql",
            marks=pytest.mark.skipif(not PG_URL, reason="GCS_TEST_POSTGRES_URL not set"),
        ),
    ]
)
def db_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    """A fresh, empty database of each backend."""
    if request.param == "sqlite":
        return _sqlite_url(tmp_path)
    assert PG_URL
    _wipe_postgres(PG_URL)
    return PG_URL


@pytest.fixture
def store(db_url: str) -> Iterator[Store]:
    with Store(db_url) as st:
        yield st


@pytest.fixture
def sqlite_store(tmp_path: Path) -> Iterator[Store]:
    with Store(_sqlite_url(tmp_path)) as st:
        yield st


def _field(st: Store, name: str = "north", obstacles: list[dict[str, Any]] | None = None):
    spec = {"name": name, "local": {"origin": {"lon": 114.65, "lat": 33.62}}}
    geojson = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": []}}
    obs = (
        obstacles
        if obstacles is not None
        else [
            {"kind": "tree", "center": [20, 3], "radius": 3, "height": 8},
            {"kind": "pylon", "center": [120, 85], "radius": 5, "height": 30},
        ]
    )
    return st.create_field(name, (114.65, 33.62), 13500.0, spec, geojson, obs)


def _mission(st: Store, n: int = 2):
    f = _field(st)
    p = st.create_plan(f.id, {"drones": n}, {"lanes": 4}, {"drones": [[0.0, 1.0]] * n})
    return st.create_mission(p.id, [f"v{i}" for i in range(n)], {"rate_hz": 20})


def _count(st: Store, table: str) -> int:
    with st.engine.connect() as conn:
        return conn.execute(text(f"SELECT count(*) FROM {table}")).scalar_one()


def _parse(ts: str) -> datetime:
    dt = datetime.fromisoformat(ts)
    assert dt.utcoffset() is not None and dt.utcoffset().total_seconds() == 0, ts
    return dt


# -- migrations ----------------------------------------------------------------------------------


def test_migrate_creates_every_table(db_url: str) -> None:
    migrate(db_url)
    engine = make_engine(db_url)
    try:
        assert set(inspect(engine).get_table_names()) == TABLES | {"alembic_version"}
        assert current_revision(engine) == head_revision()
        assert {"ix_events_mission_id_id"} <= {
            i["name"] for i in inspect(engine).get_indexes("events")
        }
    finally:
        engine.dispose()


def test_migration_matches_models(db_url: str) -> None:
    migrate(db_url)
    engine = make_engine(db_url)
    try:
        with engine.connect() as conn:
            mc = MigrationContext.configure(conn, opts={"compare_type": True})
            assert compare_metadata(mc, Base.metadata) == []
            # the comparison does see a difference when there is one
            changed = MetaData()
            for t in Base.metadata.tables.values():
                t.to_metadata(changed)
            changed.tables["events"].append_column(Column("extra", Integer))
            diff = compare_metadata(mc, changed)
            assert [d[0] for d in diff] == ["add_column"]
    finally:
        engine.dispose()


def test_migrate_twice_is_a_no_op(db_url: str) -> None:
    def schema(engine: Any) -> dict[str, list[tuple[str, str, bool]]]:
        insp = inspect(engine)
        return {
            t: [(c["name"], str(c["type"]), c["nullable"]) for c in insp.get_columns(t)]
            for t in sorted(TABLES)
        }

    with Store(db_url) as st:
        f = _field(st)
        before = schema(st.engine)
        migrate(db_url)
        migrate(st.engine)
        assert schema(st.engine) == before
        assert current_revision(st.engine) == head_revision()
        assert st.get_field(f.id) == f


def test_alembic_cli_env_takes_url_from_x_argument_or_env(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """env.py without a passed connection: the path the ``alembic`` command line takes."""
    ini = MIGRATIONS_DIR / "alembic.ini"
    quiet = {"configure_logger": False}  # keep the test run's logging as it is
    url_x = f"sqlite:///{tmp_path / 'x.db'}"
    cfg = Config(str(ini), cmd_opts=Namespace(x=[f"url={url_x}"]), attributes=quiet)
    command.upgrade(cfg, "head")
    monkeypatch.setenv("GCS_DATABASE_URL", f"sqlite:///{tmp_path / 'env.db'}")
    command.upgrade(Config(str(ini), cmd_opts=Namespace(x=None), attributes=quiet), "head")
    for name in ("x.db", "env.db"):
        engine = make_engine(f"sqlite:///{tmp_path / name}")
        assert current_revision(engine) == head_revision()
        assert set(inspect(engine).get_table_names()) >= TABLES
        engine.dispose()


def test_sqlite_connections_have_foreign_keys_and_wal(sqlite_store: Store) -> None:
    with sqlite_store.engine.connect() as conn:
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"


def test_sqlite_reads_begin_deferred_and_writes_begin_immediate(sqlite_store: Store) -> None:
    seen: list[str] = []

    @event.listens_for(sqlite_store.engine, "before_cursor_execute")
    def _log(conn: Any, cur: Any, statement: str, *args: Any) -> None:
        if statement.startswith("BEGIN"):
            seen.append(statement)

    _field(sqlite_store)
    assert seen == ["BEGIN IMMEDIATE"]
    sqlite_store.list_fields()
    assert seen == ["BEGIN IMMEDIATE", "BEGIN"]


# -- round trips ---------------------------------------------------------------------------------


def test_field_round_trip_with_obstacles(store: Store) -> None:
    f = _field(store)
    assert _parse(f.created_utc) <= datetime.now(UTC)
    assert f.origin == (114.65, 33.62) and f.area_m2 == 13500.0
    assert [o.kind for o in f.obstacles] == ["tree", "pylon"]
    assert f.obstacles[0].spec == {"kind": "tree", "center": [20, 3], "radius": 3, "height": 8}
    got = store.get_field(f.id)
    assert got == f
    assert got.spec["local"]["origin"]["lon"] == 114.65

    o = store.add_obstacle(f.id, "building", {"kind": "building", "polygon": [[0, 0], [1, 0]]})
    assert [x.kind for x in store.get_field(f.id).obstacles] == ["tree", "pylon", "building"]
    other = _field(store, "south", obstacles=[])
    assert store.remove_obstacle(other.id, o.id) is False  # not that field's obstacle
    assert store.remove_obstacle(f.id, o.id) is True
    assert store.remove_obstacle(f.id, o.id) is False
    assert [x.id for x in store.get_field(f.id).obstacles] == [x.id for x in f.obstacles]

    assert [x.id for x in store.list_fields()] == [f.id, other.id]
    assert [x.id for x in store.list_fields(limit=1, offset=1)] == [other.id]
    assert store.count_fields() == 2
    with pytest.raises(InvalidValueError, match="limit"):
        store.list_fields(limit=0)


def test_plan_round_trip_body_only_on_get(store: Store) -> None:
    f = _field(store)
    body = {"drones": [{"t": list(range(20_000)), "x": [0.5] * 20_000}] * 5}  # ~ 1 MB of JSON
    p = store.create_plan(f.id, {"drones": 5, "apf": "default"}, {"missed_pct": 0.4}, body)
    got = store.get_plan(p.id)
    assert got is not None and got.body == body and got.params["apf"] == "default"
    listed = store.list_plans()
    assert [x.id for x in listed] == [p.id] and listed[0].body is None
    assert listed[0].metrics == {"missed_pct": 0.4}
    assert store.list_plans(field_id="nope") == []
    assert [x.id for x in store.list_plans(field_id=f.id)] == [p.id]


def test_mission_round_trip(store: Store) -> None:
    m = _mission(store, n=3)
    assert m.state == "created" and m.started_utc is None and m.ended_utc is None
    assert m.vehicle_ids == ("v0", "v1", "v2") and m.breakpoints == () and m.report is None
    assert [(v.index, v.vehicle_id, v.phase, v.lost) for v in m.vehicles] == [
        (0, "v0", "planned", False),
        (1, "v1", "planned", False),
        (2, "v2", "planned", False),
    ]
    assert store.get_mission(m.id) == m

    running = store.set_mission_state(m.id, "running")
    assert running.state == "running" and running.started_utc is not None
    assert running.ended_utc is None
    v = store.update_vehicle(m.id, 1, phase="spraying", lost=True)
    assert (v.phase, v.lost) == ("spraying", True)
    assert store.update_vehicle(m.id, 2, lost=False).phase == "planned"
    bps = [{"vehicle": 1, "mission_time": 12.5, "enu": [1.0, 2.0, 3.0], "reason": "lost"}]
    assert store.set_breakpoints(m.id, bps)
    assert store.set_tlog_path(m.id, Path("/data/m.tlog"))
    assert store.set_report(m.id, {"missed_pct": 1.5})
    done = store.set_mission_state(m.id, "completed")
    assert done.started_utc == running.started_utc
    assert _parse(done.ended_utc) >= _parse(done.started_utc)

    got = store.get_mission(m.id)
    assert got.breakpoints == tuple(bps) and got.tlog_path == "/data/m.tlog"
    assert got.report == {"missed_pct": 1.5}
    assert [(x.phase, x.lost) for x in got.vehicles] == [
        ("planned", False),
        ("spraying", True),
        ("planned", False),
    ]
    assert [x.id for x in store.list_missions(state="completed")] == [m.id]
    assert store.list_missions(state=["running", "paused"]) == []
    with pytest.raises(InvalidValueError, match="state"):
        store.set_mission_state(m.id, "flying")
    # a mission that ended with part of its field unflown: ended, stamped like completed
    dry = store.create_mission(m.plan_id, ["a"], {})
    store.set_mission_state(dry.id, "running")
    ended = store.set_mission_state(dry.id, "incomplete")
    assert ended.state == "incomplete" and ended.ended_utc is not None
    assert [x.id for x in store.list_missions(state="incomplete")] == [dry.id]
    with pytest.raises(InvalidValueError, match="duplicates"):
        store.create_mission(m.plan_id, ["a", "a"], {})

    stamped = store.set_mission_state(m.id, "aborted", ended_utc="2025-06-01T12:00:00+02:00")
    assert stamped.ended_utc == "2025-06-01T10:00:00+00:00"


def test_vehicle_states_upsert(store: Store) -> None:
    first = store.upsert_vehicle_state("v1", {"battery": 0.9, "pos": [1, 2]})
    store.upsert_vehicle_state("v0", {"battery": 1.0})
    second = store.upsert_vehicle_state("v1", {"battery": 0.8})
    assert _parse(second.updated_utc) >= _parse(first.updated_utc)
    states = store.list_vehicle_states()
    assert [(s.vehicle_id, s.state) for s in states] == [
        ("v0", {"battery": 1.0}),
        ("v1", {"battery": 0.8}),
    ]
    assert store.get_vehicle_state("v1") == second
    assert store.get_vehicle_state("v9") is None


def test_coverage_snapshots_latest_and_pruning(store: Store) -> None:
    m = _mission(store)
    assert store.latest_coverage(m.id) is None
    a = store.add_coverage_snapshot(m.id, {"missed_pct": 50.0}, b"\x00\x01npz")
    b = store.add_coverage_snapshot(m.id, {"missed_pct": 20.0})
    assert b.id > a.id
    assert store.latest_coverage(m.id) == b and b.raster is None
    c = store.add_coverage_snapshot(m.id, {"missed_pct": 5.0}, b"\xff" * 1000, keep_last=2)
    assert store.latest_coverage(m.id).raster == b"\xff" * 1000 == c.raster
    assert _count(store, "coverage_snapshots") == 2


def test_events_round_trip_and_timestamps(store: Store) -> None:
    m = _mission(store)
    eid = store.add_event(
        m.id, "failsafe", "low battery", vehicle=1, data={"v": 14.1}, utc="2025-06-01T12:00Z"
    )
    sid = store.add_event(None, "info", "service started")  # service-wide
    items, nxt = store.list_events(m.id)
    assert nxt is None
    assert [(e.id, e.kind, e.vehicle, e.data, e.utc) for e in items] == [
        (eid, "failsafe", 1, {"v": 14.1}, "2025-06-01T12:00:00+00:00")
    ]
    everything, _ = store.list_events(None)
    assert [e.id for e in everything] == [eid, sid] and everything[1].mission_id is None
    with pytest.raises(InvalidValueError, match="kind"):
        store.add_event(m.id, "gossip", "x")


# -- unknown ids and references ------------------------------------------------------------------


def test_unknown_ids_give_none_or_false(store: Store) -> None:
    assert store.get_field("nope") is None
    assert store.delete_field("nope") is False
    assert store.remove_obstacle("nope", "nope") is False
    assert store.get_plan("nope") is None
    assert store.delete_plan("nope") is False
    assert store.get_mission("nope") is None
    assert store.set_mission_state("nope", "running") is None
    assert store.update_vehicle("nope", 0, phase="takeoff") is None
    assert store.set_breakpoints("nope", []) is False
    assert store.set_report("nope", {}) is False
    assert store.set_tlog_path("nope", "x.tlog") is False
    assert store.latest_coverage("nope") is None
    assert store.list_events("nope") == ([], None)
    m = _mission(store, n=2)
    assert store.update_vehicle(m.id, 2, phase="takeoff") is None


def test_dangling_references_raise_naming_the_id(store: Store) -> None:
    with pytest.raises(MissingReferenceError, match="field 'f-404'") as exc:
        store.create_plan("f-404", {}, {}, {})
    assert exc.value.table == "field" and exc.value.id == "f-404"
    with pytest.raises(MissingReferenceError, match="f-404"):
        store.add_obstacle("f-404", "tree", {"kind": "tree"})
    with pytest.raises(MissingReferenceError, match="plan 'p-404'"):
        store.create_mission("p-404", ["v0"], {})
    with pytest.raises(MissingReferenceError, match="mission 'm-404'"):
        store.add_event("m-404", "info", "x")
    with pytest.raises(MissingReferenceError, match="m-404"):
        store.add_coverage_snapshot("m-404", {})
    assert _count(store, "plans") == _count(store, "missions") == _count(store, "events") == 0


# -- cascades and atomicity ----------------------------------------------------------------------


def test_deleting_a_field_cascades_to_obstacles_and_plans(store: Store) -> None:
    f = _field(store)
    keep = _field(store, "keep")
    store.create_plan(f.id, {}, {}, {"x": 1})
    store.create_plan(f.id, {}, {}, {"x": 2})
    kept_plan = store.create_plan(keep.id, {}, {}, {"x": 3})
    assert store.delete_field(f.id) is True
    assert store.get_field(f.id) is None
    with store.engine.connect() as conn:
        obstacle_fields = set(conn.scalars(select(ObstacleRow.field_id)))
        plan_ids = list(conn.scalars(select(PlanRow.id)))
    assert obstacle_fields == {keep.id} and plan_ids == [kept_plan.id]
    assert store.delete_field(f.id) is False


def test_a_flown_plan_blocks_deleting_its_field(store: Store) -> None:
    m = _mission(store)
    plan = store.get_plan(m.plan_id)
    with pytest.raises(InUseError, match=m.id):
        store.delete_field(plan.field_id)
    with pytest.raises(InUseError, match=m.id):
        store.delete_plan(plan.id)
    assert store.get_field(plan.field_id) is not None and store.get_plan(plan.id) is not None


@pytest.mark.parametrize(
    "bad",
    [
        {"center": [1, 2], "radius": 3},  # no kind: the repository raises mid-transaction
        {"kind": "tree", "radius": float("nan")},  # NaN: refused when the row is flushed
    ],
)
def test_create_field_with_a_bad_obstacle_leaves_nothing(store: Store, bad: dict) -> None:
    good = {"kind": "tree", "center": [20, 3], "radius": 3}
    with pytest.raises(InvalidValueError, match=r"obstacles\[1\]|radius"):
        _field(store, obstacles=[good, bad])
    assert store.list_fields() == [] and store.count_fields() == 0
    assert _count(store, "fields") == _count(store, "obstacles") == 0


def test_add_events_is_all_or_nothing(store: Store) -> None:
    m = _mission(store)
    ids = store.add_events(
        [NewEvent(m.id, "transition", f"step {i}", vehicle=i % 2) for i in range(5)]
    )
    assert ids == sorted(ids) and len(set(ids)) == 5
    items, _ = store.list_events(m.id)
    assert [e.text for e in items] == [f"step {i}" for i in range(5)]
    with pytest.raises(MissingReferenceError, match="m-404"):
        store.add_events([NewEvent(m.id, "info", "a"), NewEvent("m-404", "info", "b")])
    with pytest.raises(InvalidValueError, match=r"events\[1\]\.kind"):
        store.add_events([NewEvent(m.id, "info", "a"), NewEvent(m.id, "nope", "b")])
    with pytest.raises(InvalidValueError, match="inf"):
        store.add_events([NewEvent(m.id, "info", "a"), NewEvent(m.id, "info", "b", data=[1e999])])
    assert _count(store, "events") == 5


def test_non_finite_json_is_refused_with_its_path(store: Store) -> None:
    f = _field(store)
    with pytest.raises(InvalidValueError, match=r"clearance\.min_m"):
        store.create_plan(f.id, {}, {"clearance": {"min_m": float("inf")}}, {})
    assert store.list_plans() == []


# -- cursor pagination ---------------------------------------------------------------------------


def test_events_cursor_pagination(store: Store) -> None:
    a = _mission(store)
    b = _mission(store)
    for i in range(25):
        store.add_event(a.id, "info", f"a{i}")
        if i % 3 == 0:
            store.add_event(b.id, "info", f"b{i}")

    pages, cursor = [], 0
    while True:
        items, nxt = store.list_events(a.id, after_id=cursor, limit=10)
        pages.append(items)
        if nxt is None:
            break
        assert nxt == items[-1].id
        cursor = nxt
    assert [len(p) for p in pages] == [10, 10, 5]
    flat = [e for p in pages for e in p]
    assert [e.text for e in flat] == [f"a{i}" for i in range(25)]
    ids = [e.id for e in flat]
    assert ids == sorted(ids) and len(set(ids)) == 25
    assert all(e.mission_id == a.id for e in flat)
    # stable: the same query gives the same page; an exact fit ends with no cursor
    assert store.list_events(a.id, after_id=ids[9], limit=10) == (pages[1], ids[19])
    assert store.list_events(a.id, after_id=ids[19], limit=5) == (pages[2], None)
    assert store.list_events(a.id, after_id=ids[-1]) == ([], None)
    # an event written later shows up after the last cursor seen
    new = store.add_event(a.id, "operator", "pause")
    assert [e.id for e in store.list_events(a.id, after_id=ids[-1])[0]] == [new]
    assert len(store.list_events(b.id)[0]) == 9


# -- start-up, persistence, threads --------------------------------------------------------------


def test_mark_interrupted_flips_only_in_flight_missions(store: Store) -> None:
    by_state = {}
    for state in ("created", "preflight", "running", "paused", "completed", "aborted", "failed"):
        m = _mission(store, n=1)
        store.set_mission_state(m.id, state)
        by_state[state] = m.id
    bps = [{"vehicle": 0, "mission_time": 40.0, "enu": [5.0, 6.0, 3.0], "reason": "battery"}]
    store.set_breakpoints(by_state["running"], bps)
    store.update_vehicle(by_state["running"], 0, phase="spraying")

    flipped = store.mark_interrupted()
    assert set(flipped) == {by_state[s] for s in ("preflight", "running", "paused")}
    for state, mid in by_state.items():
        got = store.get_mission(mid)
        assert got.state == ("interrupted" if mid in flipped else state)
        events, _ = store.list_events(mid)
        if mid in flipped:
            assert [(e.kind, e.text, e.data) for e in events] == [
                ("transition", INTERRUPTED_TEXT, {"from": state, "to": "interrupted"})
            ]
        else:
            assert events == []
    running = store.get_mission(by_state["running"])
    assert running.breakpoints == tuple(bps) and running.vehicles[0].phase == "spraying"
    assert store.mark_interrupted() == []


def test_data_survives_reopening_the_file(tmp_path: Path) -> None:
    url = _sqlite_url(tmp_path)
    st = Store(url)
    m = _mission(st)
    st.set_mission_state(m.id, "running")
    eid = st.add_event(m.id, "info", "persisted", data={"k": [1, 2]})
    st.upsert_vehicle_state("v0", {"armed": True})
    st.close()

    with Store(url) as again:
        got = again.get_mission(m.id)
        assert got is not None and got.state == "running" and got.started_utc is not None
        assert again.list_events(m.id)[0][0].id == eid
        assert again.list_events(m.id)[0][0].data == {"k": [1, 2]}
        assert again.get_vehicle_state("v0").state == {"armed": True}
        assert again.get_plan(m.plan_id).body == {"drones": [[0.0, 1.0]] * 2}
        assert again.add_event(m.id, "info", "after") > eid  # ids are never reused


def test_concurrent_writers_on_one_sqlite_file(sqlite_store: Store) -> None:
    st = sqlite_store
    m = _mission(st)
    n_threads, per_thread = 4, 25
    ids: list[list[int]] = [[] for _ in range(n_threads)]
    errors: list[BaseException] = []
    start = threading.Barrier(n_threads)

    def work(k: int) -> None:
        try:
            start.wait(timeout=5)
            for i in range(per_thread):
                ids[k].append(st.add_event(m.id, "info", f"t{k}-{i}", vehicle=k))
                if i % 5 == 0:
                    st.list_events(m.id, limit=5)  # readers interleaved with the writers
                    st.upsert_vehicle_state(f"v{k}", {"i": i})
        except BaseException as e:
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(n_threads)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not any(t.is_alive() for t in threads) and errors == []
    flat = [i for per in ids for i in per]
    assert len(flat) == len(set(flat)) == n_threads * per_thread
    with st.engine.connect() as conn:
        assert conn.scalar(select(func.count()).select_from(EventRow)) == len(flat)
    items, nxt = st.list_events(m.id, limit=1000)
    assert nxt is None and {e.id for e in items} == set(flat)
    assert {e.text for e in items} == {f"t{k}-{i}" for k in range(4) for i in range(per_thread)}
    assert len(st.list_vehicle_states()) == n_threads
