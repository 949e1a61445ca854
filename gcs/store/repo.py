"""The :class:`Store`: the only persistence API the service uses.

Every public method is one transaction (``with self._tx() as s:``): it commits on return and
rolls back on any exception, so a failure leaves nothing behind. Methods take and return plain
values and frozen records (:mod:`gcs.store.records`), never live ORM objects, so callers on any
thread of the API's pool can keep them. On SQLite, reading methods run in deferred transactions
and writing ones in ``BEGIN IMMEDIATE`` ones (see :mod:`gcs.store.db`), so concurrent writers
queue for the lock instead of failing.

Conventions: an unknown id on a read, update or delete gives ``None`` / ``False`` (the API's
404); a new row that refers to a missing one raises :class:`MissingReferenceError` naming it;
a value the store will not keep raises :class:`InvalidValueError`. Listings are ordered oldest
first (stable under inserts, so limit/offset pages do not shift); events page by id cursor.
Input timestamps may be aware datetimes or ISO-8601 strings (naive means UTC); output ones are
UTC ISO-8601 strings.

Event ids are a cursor: on SQLite writers are serialised, so ids become visible in order. On
PostgreSQL two concurrent transactions may commit ids out of order, so a reader polling with
``after_id`` could step past an id that commits a moment later; the mission runtime writes a
mission's events from one thread, which keeps each mission's own stream in order.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import UTC, datetime
from os import PathLike, fspath
from typing import Any

from sqlalchemy import Select, delete, func, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import IntegrityError, StatementError
from sqlalchemy.orm import Session, selectinload, sessionmaker, undefer

from gcs.store import db as _db
from gcs.store.errors import (
    ConstraintError,
    InUseError,
    InvalidValueError,
    MissingReferenceError,
    StoreError,
)
from gcs.store.models import (
    ENDED_STATES,
    EVENT_KINDS,
    IN_FLIGHT_STATES,
    MISSION_STATES,
    CoverageSnapshotRow,
    EventRow,
    FieldRow,
    MissionRow,
    MissionVehicleRow,
    ObstacleRow,
    PlanRow,
    VehicleStateRow,
    utcnow,
)
from gcs.store.records import (
    CoverageRecord,
    EventRecord,
    FieldRecord,
    MissionRecord,
    MissionVehicleRecord,
    NewEvent,
    ObstacleRecord,
    PlanRecord,
    VehicleStateRecord,
)

MAX_PAGE = 1000
INTERRUPTED_TEXT = "service restarted during the mission"


# -- conversions ---------------------------------------------------------------------------------


def _iso(dt: datetime) -> str:
    return (dt.replace(tzinfo=UTC) if dt.tzinfo is None else dt.astimezone(UTC)).isoformat()


def _iso_or_none(dt: datetime | None) -> str | None:
    return None if dt is None else _iso(dt)


def _utc(value: str | datetime | None, what: str) -> datetime:
    """An input timestamp as aware UTC (None: now)."""
    if value is None:
        return utcnow()
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value)
        except ValueError as e:
            raise InvalidValueError(f"{what}: not an ISO-8601 timestamp: {value!r}") from e
    if not isinstance(value, datetime):
        raise InvalidValueError(f"{what}: expected a datetime or ISO-8601 string")
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def _name(value: Any, what: str, max_len: int) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InvalidValueError(f"{what}: expected a non-empty string, got {value!r}")
    if len(value) > max_len:
        raise InvalidValueError(f"{what}: longer than {max_len} characters")
    return value


def _page(limit: int, offset: int = 0) -> None:
    if not 1 <= limit <= MAX_PAGE:
        raise InvalidValueError(f"limit: expected 1..{MAX_PAGE}, got {limit}")
    if offset < 0:
        raise InvalidValueError(f"offset: expected ≥ 0, got {offset}")


def _state(state: str) -> str:
    if state not in MISSION_STATES:
        raise InvalidValueError(f"state: {state!r} is not one of {sorted(MISSION_STATES)}")
    return state


def _kind(kind: str, what: str = "kind") -> str:
    if kind not in EVENT_KINDS:
        raise InvalidValueError(f"{what}: {kind!r} is not one of {sorted(EVENT_KINDS)}")
    return kind


def _obstacle_rec(o: ObstacleRow) -> ObstacleRecord:
    return ObstacleRecord(o.id, o.field_id, o.kind, o.spec, _iso(o.created_utc))


def _field_rec(f: FieldRow) -> FieldRecord:
    return FieldRecord(
        id=f.id,
        name=f.name,
        created_utc=_iso(f.created_utc),
        origin=(f.origin_lon, f.origin_lat),
        area_m2=f.area_m2,
        spec=f.spec,
        geojson=f.geojson,
        obstacles=tuple(_obstacle_rec(o) for o in f.obstacles),
    )


def _plan_rec(p: PlanRow, *, with_body: bool) -> PlanRecord:
    return PlanRecord(
        id=p.id,
        field_id=p.field_id,
        created_utc=_iso(p.created_utc),
        params=p.params,
        metrics=p.metrics,
        body=p.body if with_body else None,
    )


def _vehicle_rec(v: MissionVehicleRow) -> MissionVehicleRecord:
    return MissionVehicleRecord(v.index, v.vehicle_id, v.phase, v.lost, _iso(v.updated_utc))


def _mission_rec(m: MissionRow) -> MissionRecord:
    return MissionRecord(
        id=m.id,
        plan_id=m.plan_id,
        created_utc=_iso(m.created_utc),
        started_utc=_iso_or_none(m.started_utc),
        ended_utc=_iso_or_none(m.ended_utc),
        state=m.state,
        vehicle_ids=tuple(m.vehicle_ids),
        config=m.config,
        tlog_path=m.tlog_path,
        report=m.report,
        breakpoints=tuple(m.breakpoints or ()),
        vehicles=tuple(_vehicle_rec(v) for v in m.vehicles),
    )


def _event_rec(e: EventRow) -> EventRecord:
    return EventRecord(e.id, e.mission_id, e.vehicle, _iso(e.utc), e.kind, e.text, e.data)


def _state_rec(v: VehicleStateRow) -> VehicleStateRecord:
    return VehicleStateRecord(v.vehicle_id, _iso(v.updated_utc), v.state)


def _coverage_rec(c: CoverageSnapshotRow) -> CoverageRecord:
    return CoverageRecord(c.id, c.mission_id, _iso(c.utc), c.figures, c.raster)


# -- the store -----------------------------------------------------------------------------------


class Store:
    """Persistence of fields, plans, missions, events, vehicle states and coverage.

    ``Store(url)`` makes the engine (see :func:`gcs.store.db.make_engine`) and, unless
    ``migrate=False``, brings the schema to head first. Thread-safe: each call opens its own
    session. Call :meth:`close` (or use it as a context manager) to release the pool.
    """

    def __init__(self, url: str | URL = "sqlite:///gcs.db", *, migrate: bool = True) -> None:
        self.url = make_url(url)
        self.engine = _db.make_engine(self.url)
        if migrate:
            _db.migrate(self.engine)
        self._write = sessionmaker(self.engine, expire_on_commit=False)
        reader = self.engine.execution_options(**{_db.READ_ONLY: True})
        self._read = sessionmaker(reader, expire_on_commit=False)

    def close(self) -> None:
        """Close every pooled connection (the file can then be moved or reopened)."""
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({self.url.render_as_string(hide_password=True)!r})"

    @contextmanager
    def _tx(self, *, write: bool = True) -> Iterator[Session]:
        """One transaction: commit on success, roll back on any error (translated to ours)."""
        maker = self._write if write else self._read
        try:
            with maker() as s, s.begin():
                yield s
        except StoreError:
            raise
        except IntegrityError as e:
            raise ConstraintError(f"the database refused the write: {e.orig}") from e
        except StatementError as e:
            if isinstance(e.orig, StoreError):  # raised while binding, e.g. NaN in JSON
                raise e.orig from None
            if isinstance(e.orig, TypeError | ValueError):  # a value of the wrong type
                raise InvalidValueError(str(e.orig)) from e
            raise

    @staticmethod
    def _require(s: Session, row_type: type[Any], id_: Any, table: str) -> Any:
        row = s.get(row_type, id_)
        if row is None:
            raise MissingReferenceError(table, id_)
        return row

    # -- fields --------------------------------------------------------------------------------

    def create_field(
        self,
        name: str,
        origin: tuple[float, float],
        area_m2: float,
        spec: Mapping[str, Any],
        geojson: Mapping[str, Any],
        obstacles: Sequence[Mapping[str, Any]] = (),
    ) -> FieldRecord:
        """Store an accepted field and its obstacles together (all or nothing).

        ``origin`` is (lon, lat); each obstacle is its spec dict and must carry a ``kind``.
        """
        _name(name, "name", 200)
        try:
            lon, lat = (float(v) for v in origin)
        except (TypeError, ValueError) as e:
            raise InvalidValueError(f"origin: expected (lon, lat), got {origin!r}") from e
        if not (-180 <= lon <= 180 and -90 <= lat <= 90):  # NaN fails too
            raise InvalidValueError(f"origin: ({lon}, {lat}) is not a WGS84 lon/lat")
        if not (math.isfinite(area_m2) and area_m2 >= 0):
            raise InvalidValueError(f"area_m2: expected a finite value ≥ 0, got {area_m2}")
        with self._tx() as s:
            f = FieldRow(
                name=name,
                origin_lon=lon,
                origin_lat=lat,
                area_m2=float(area_m2),
                spec=dict(spec),
                geojson=dict(geojson),
            )
            s.add(f)
            s.flush()  # the field row exists from here: a bad obstacle must undo it
            for i, ob in enumerate(obstacles):
                if not isinstance(ob, Mapping):
                    raise InvalidValueError(f"obstacles[{i}]: expected an object, got {ob!r}")
                kind = _name(ob.get("kind"), f"obstacles[{i}].kind", 40)
                f.obstacles.append(ObstacleRow(seq=i, kind=kind, spec=dict(ob)))
                s.flush()
            return _field_rec(f)

    def list_fields(self, limit: int = 100, offset: int = 0) -> list[FieldRecord]:
        """Fields oldest first, with their obstacles."""
        _page(limit, offset)
        with self._tx(write=False) as s:
            q = (
                select(FieldRow)
                .options(selectinload(FieldRow.obstacles))
                .order_by(FieldRow.created_utc, FieldRow.id)
                .limit(limit)
                .offset(offset)
            )
            return [_field_rec(f) for f in s.scalars(q)]

    def count_fields(self) -> int:
        """How many fields there are (for a listing's total)."""
        with self._tx(write=False) as s:
            return s.scalar(select(func.count()).select_from(FieldRow)) or 0

    def get_field(self, field_id: str) -> FieldRecord | None:
        """A field with its obstacles, or None."""
        with self._tx(write=False) as s:
            q = select(FieldRow).options(selectinload(FieldRow.obstacles))
            f = s.scalar(q.where(FieldRow.id == field_id))
            return None if f is None else _field_rec(f)

    def delete_field(self, field_id: str) -> bool:
        """Delete a field; its obstacles and plans go with it (ON DELETE CASCADE).

        Raises :class:`InUseError` if a mission was flown from one of its plans: missions are
        the record of what was sprayed and are never deleted as a side effect.
        """
        with self._tx() as s:
            if s.get(FieldRow, field_id) is None:
                return False
            flown = s.scalars(
                select(MissionRow.id)
                .join(PlanRow, MissionRow.plan_id == PlanRow.id)
                .where(PlanRow.field_id == field_id)
                .limit(5)
            ).all()
            if flown:
                raise InUseError(f"field {field_id!r} has plans flown by missions {flown}")
            s.execute(delete(FieldRow).where(FieldRow.id == field_id))
            return True

    def add_obstacle(self, field_id: str, kind: str, spec: Mapping[str, Any]) -> ObstacleRecord:
        """Add one obstacle after the field's others (raises if the field is unknown).

        The field's stored ``spec`` is left as it was accepted; the obstacles table is the
        current list.
        """
        _name(kind, "kind", 40)
        with self._tx() as s:
            self._require(s, FieldRow, field_id, "field")
            last = s.scalar(
                select(func.max(ObstacleRow.seq)).where(ObstacleRow.field_id == field_id)
            )
            seq = 0 if last is None else last + 1
            o = ObstacleRow(field_id=field_id, seq=seq, kind=kind, spec=dict(spec))
            s.add(o)
            s.flush()
            return _obstacle_rec(o)

    def remove_obstacle(self, field_id: str, obstacle_id: str) -> bool:
        """Remove one of a field's obstacles; False if there is no such obstacle on that field."""
        with self._tx() as s:
            res = s.execute(
                delete(ObstacleRow).where(
                    ObstacleRow.id == obstacle_id, ObstacleRow.field_id == field_id
                )
            )
            return bool(res.rowcount)  # type: ignore[attr-defined]

    # -- plans ---------------------------------------------------------------------------------

    def create_plan(
        self,
        field_id: str,
        params: Mapping[str, Any],
        metrics: Mapping[str, Any],
        body: Any,
    ) -> PlanRecord:
        """Store a computed plan of a field (raises :class:`MissingReferenceError` if unknown)."""
        with self._tx() as s:
            self._require(s, FieldRow, field_id, "field")
            p = PlanRow(field_id=field_id, params=dict(params), metrics=dict(metrics), body=body)
            s.add(p)
            s.flush()
            return _plan_rec(p, with_body=True)

    def get_plan(self, plan_id: str) -> PlanRecord | None:
        """A plan with its body, or None."""
        with self._tx(write=False) as s:
            p = s.scalar(
                select(PlanRow).options(undefer(PlanRow.body)).where(PlanRow.id == plan_id)
            )
            return None if p is None else _plan_rec(p, with_body=True)

    def list_plans(
        self, field_id: str | None = None, limit: int = 100, offset: int = 0
    ) -> list[PlanRecord]:
        """Plans oldest first (of one field, or all), without their bodies (``body`` None)."""
        _page(limit, offset)
        with self._tx(write=False) as s:
            q = select(PlanRow).order_by(PlanRow.created_utc, PlanRow.id)
            if field_id is not None:
                q = q.where(PlanRow.field_id == field_id)
            return [_plan_rec(p, with_body=False) for p in s.scalars(q.limit(limit).offset(offset))]

    def delete_plan(self, plan_id: str) -> bool:
        """Delete a plan; :class:`InUseError` if a mission was flown from it."""
        with self._tx() as s:
            if s.get(PlanRow, plan_id) is None:
                return False
            flown = s.scalars(select(MissionRow.id).where(MissionRow.plan_id == plan_id).limit(5))
            if ids := flown.all():
                raise InUseError(f"plan {plan_id!r} was flown by missions {ids}")
            s.execute(delete(PlanRow).where(PlanRow.id == plan_id))
            return True

    # -- missions ------------------------------------------------------------------------------

    def create_mission(
        self,
        plan_id: str,
        vehicle_ids: Sequence[str],
        config: Mapping[str, Any] | None = None,
    ) -> MissionRecord:
        """A new mission (state ``created``) of a plan, one ``planned`` row per vehicle.

        Vehicle ``i`` of the mission is the plan's drone ``i``; ids must be distinct.
        """
        ids = [_name(v, f"vehicle_ids[{i}]", 64) for i, v in enumerate(vehicle_ids)]
        if not ids:
            raise InvalidValueError("vehicle_ids: a mission needs at least one vehicle")
        if len(set(ids)) != len(ids):
            raise InvalidValueError(f"vehicle_ids: duplicates in {ids}")
        with self._tx() as s:
            self._require(s, PlanRow, plan_id, "plan")
            now = utcnow()
            m = MissionRow(
                plan_id=plan_id,
                created_utc=now,
                state="created",
                vehicle_ids=ids,
                config=dict(config or {}),
                breakpoints=[],
            )
            m.vehicles = [
                MissionVehicleRow(
                    index=i, vehicle_id=v, phase="planned", lost=False, updated_utc=now
                )
                for i, v in enumerate(ids)
            ]
            s.add(m)
            s.flush()
            return _mission_rec(m)

    def _mission_query(self) -> Select[tuple[MissionRow]]:
        return select(MissionRow).options(selectinload(MissionRow.vehicles))

    def get_mission(self, mission_id: str) -> MissionRecord | None:
        """A mission with its vehicles, or None."""
        with self._tx(write=False) as s:
            m = s.scalar(self._mission_query().where(MissionRow.id == mission_id))
            return None if m is None else _mission_rec(m)

    def list_missions(
        self, state: str | Collection[str] | None = None, limit: int = 100, offset: int = 0
    ) -> list[MissionRecord]:
        """Missions oldest first, optionally only those in ``state`` (one or several)."""
        _page(limit, offset)
        q = self._mission_query().order_by(MissionRow.created_utc, MissionRow.id)
        if state is not None:
            states = [state] if isinstance(state, str) else list(state)
            q = q.where(MissionRow.state.in_([_state(x) for x in states]))
        with self._tx(write=False) as s:
            return [_mission_rec(m) for m in s.scalars(q.limit(limit).offset(offset))]

    def set_mission_state(
        self,
        mission_id: str,
        state: str,
        *,
        started_utc: str | datetime | None = None,
        ended_utc: str | datetime | None = None,
    ) -> MissionRecord | None:
        """Record a mission's new state; None if the mission is unknown.

        Stamps not given are filled in: ``started_utc`` on first entering ``running``,
        ``ended_utc`` on first entering an ended state (``ENDED_STATES``). Which moves are
        allowed is the mission runtime's business, not the store's.
        """
        _state(state)
        with self._tx() as s:
            m = s.scalar(self._mission_query().where(MissionRow.id == mission_id))
            if m is None:
                return None
            m.state = state
            if started_utc is not None:
                m.started_utc = _utc(started_utc, "started_utc")
            elif state == "running" and m.started_utc is None:
                m.started_utc = utcnow()
            if ended_utc is not None:
                m.ended_utc = _utc(ended_utc, "ended_utc")
            elif state in ENDED_STATES and m.ended_utc is None:
                m.ended_utc = utcnow()
            s.flush()
            return _mission_rec(m)

    def update_vehicle(
        self,
        mission_id: str,
        index: int,
        *,
        phase: str | None = None,
        lost: bool | None = None,
    ) -> MissionVehicleRecord | None:
        """Record a mission vehicle's phase and/or lost flag; None if no such vehicle."""
        if phase is not None:
            _name(phase, "phase", 20)
        with self._tx() as s:
            v = s.get(MissionVehicleRow, (mission_id, index))
            if v is None:
                return None
            if phase is not None:
                v.phase = phase
            if lost is not None:
                v.lost = bool(lost)
            v.updated_utc = utcnow()
            s.flush()
            return _vehicle_rec(v)

    def _set_mission_attr(self, mission_id: str, attr: str, value: Any) -> bool:
        with self._tx() as s:
            m = s.get(MissionRow, mission_id)
            if m is None:
                return False
            setattr(m, attr, value)
            return True

    def set_breakpoints(self, mission_id: str, breakpoints: Sequence[Any]) -> bool:
        """Replace the mission's breakpoints (where vehicles left their paths, for a resume)."""
        return self._set_mission_attr(mission_id, "breakpoints", list(breakpoints))

    def set_report(self, mission_id: str, report: Mapping[str, Any] | None) -> bool:
        """Store (or clear) the mission's final report."""
        return self._set_mission_attr(
            mission_id, "report", None if report is None else dict(report)
        )

    def set_tlog_path(self, mission_id: str, path: str | PathLike[str] | None) -> bool:
        """Record where the mission's MAVLink ``.tlog`` is."""
        return self._set_mission_attr(
            mission_id, "tlog_path", None if path is None else fspath(path)
        )

    def mark_interrupted(self) -> list[str]:
        """At service start: missions left preflight/running/paused become ``interrupted``.

        One ``transition`` event each says so; breakpoints and vehicle phases are kept, so the
        mission can be resumed. Returns the ids (oldest first).
        """
        with self._tx() as s:
            q = (
                select(MissionRow)
                .where(MissionRow.state.in_(sorted(IN_FLIGHT_STATES)))
                .order_by(MissionRow.created_utc, MissionRow.id)
            )
            now = utcnow()
            ids = []
            for m in s.scalars(q):
                s.add(
                    EventRow(
                        mission_id=m.id,
                        utc=now,
                        kind="transition",
                        text=INTERRUPTED_TEXT,
                        data={"from": m.state, "to": "interrupted"},
                    )
                )
                m.state = "interrupted"
                ids.append(m.id)
            return ids

    # -- events --------------------------------------------------------------------------------

    def add_event(
        self,
        mission_id: str | None,
        kind: str,
        text: str,
        *,
        vehicle: int | None = None,
        data: Any | None = None,
        utc: str | datetime | None = None,
    ) -> int:
        """Append one event (mission_id None: service-wide); returns its id, the cursor."""
        return self.add_events([NewEvent(mission_id, kind, text, vehicle, data, utc)])[0]

    def add_events(self, events: Iterable[NewEvent]) -> list[int]:
        """Append several events in one transaction; their ids in the order given."""
        evs = list(events)
        rows = []
        for i, e in enumerate(evs):
            _kind(e.kind, f"events[{i}].kind")
            if not isinstance(e.text, str):
                raise InvalidValueError(f"events[{i}].text: expected a string")
            rows.append(
                EventRow(
                    mission_id=e.mission_id,
                    vehicle=e.vehicle,
                    utc=_utc(e.utc, f"events[{i}].utc"),
                    kind=e.kind,
                    text=e.text,
                    data=e.data,
                )
            )
        if not rows:
            return []
        wanted = {e.mission_id for e in evs if e.mission_id is not None}
        with self._tx() as s:
            if wanted:
                known = set(s.scalars(select(MissionRow.id).where(MissionRow.id.in_(wanted))))
                if missing := sorted(wanted - known):
                    raise MissingReferenceError("mission", missing[0])
            for r in rows:  # one by one: ids then follow the order given
                s.add(r)
                s.flush()
            return [r.id for r in rows]

    def list_events(
        self, mission_id: str | None, after_id: int = 0, limit: int = 100
    ) -> tuple[list[EventRecord], int | None]:
        """Events with id > ``after_id``, by id (mission_id None: every event).

        Returns ``(items, next_cursor)``; ``next_cursor`` (the last item's id) is None when
        there is nothing after this page. A poller of a live mission then goes on from the
        last id it saw.
        """
        _page(limit)
        q = select(EventRow).where(EventRow.id > after_id)
        if mission_id is not None:
            q = q.where(EventRow.mission_id == mission_id)
        with self._tx(write=False) as s:
            rows = list(s.scalars(q.order_by(EventRow.id).limit(limit + 1)))
        more = len(rows) > limit
        items = [_event_rec(r) for r in rows[:limit]]
        return items, (items[-1].id if more else None)

    # -- vehicle states ------------------------------------------------------------------------

    def upsert_vehicle_state(self, vehicle_id: str, state: Mapping[str, Any]) -> VehicleStateRecord:
        """Keep the latest snapshot of a vehicle (one row per vehicle, replaced each time)."""
        _name(vehicle_id, "vehicle_id", 64)
        values = {"vehicle_id": vehicle_id, "updated_utc": utcnow(), "state": dict(state)}
        with self._tx() as s:
            dialect = s.get_bind().dialect.name
            if dialect in ("sqlite", "postgresql"):  # one statement: no insert race
                ins = (sqlite if dialect == "sqlite" else postgresql).insert(VehicleStateRow)
                stmt = ins.values(**values).on_conflict_do_update(
                    index_elements=[VehicleStateRow.vehicle_id],
                    set_={"updated_utc": values["updated_utc"], "state": values["state"]},
                )
                s.execute(stmt)
            else:
                s.merge(VehicleStateRow(**values))
        return VehicleStateRecord(vehicle_id, _iso(values["updated_utc"]), values["state"])

    def get_vehicle_state(self, vehicle_id: str) -> VehicleStateRecord | None:
        """A vehicle's latest snapshot, or None."""
        with self._tx(write=False) as s:
            v = s.get(VehicleStateRow, vehicle_id)
            return None if v is None else _state_rec(v)

    def list_vehicle_states(self) -> list[VehicleStateRecord]:
        """Every vehicle's latest snapshot, by vehicle id."""
        with self._tx(write=False) as s:
            q = select(VehicleStateRow).order_by(VehicleStateRow.vehicle_id)
            return [_state_rec(v) for v in s.scalars(q)]

    # -- coverage ------------------------------------------------------------------------------

    def add_coverage_snapshot(
        self,
        mission_id: str,
        figures: Mapping[str, Any],
        raster: bytes | None = None,
        *,
        keep_last: int | None = None,
    ) -> CoverageRecord:
        """Store a coverage snapshot; with ``keep_last`` only the newest N of the mission stay.

        ``raster`` is opaque bytes (e.g. a compressed ``.npz``).
        """
        if keep_last is not None and keep_last < 1:
            raise InvalidValueError(f"keep_last: expected ≥ 1, got {keep_last}")
        if raster is not None and not isinstance(raster, bytes | bytearray | memoryview):
            raise InvalidValueError("raster: expected bytes")
        with self._tx() as s:
            self._require(s, MissionRow, mission_id, "mission")
            c = CoverageSnapshotRow(
                mission_id=mission_id,
                utc=utcnow(),
                figures=dict(figures),
                raster=None if raster is None else bytes(raster),
            )
            s.add(c)
            s.flush()
            if keep_last is not None:
                ids = s.scalars(
                    select(CoverageSnapshotRow.id)
                    .where(CoverageSnapshotRow.mission_id == mission_id)
                    .order_by(CoverageSnapshotRow.id.desc())
                    .offset(keep_last)
                ).all()
                if ids:
                    s.execute(delete(CoverageSnapshotRow).where(CoverageSnapshotRow.id.in_(ids)))
            return _coverage_rec(c)

    def latest_coverage(self, mission_id: str) -> CoverageRecord | None:
        """The mission's newest coverage snapshot, or None."""
        with self._tx(write=False) as s:
            c = s.scalar(
                select(CoverageSnapshotRow)
                .where(CoverageSnapshotRow.mission_id == mission_id)
                .order_by(CoverageSnapshotRow.id.desc())
                .limit(1)
            )
            return None if c is None else _coverage_rec(c)


__all__ = ["INTERRUPTED_TEXT", "MAX_PAGE", "Store"]
