"""ORM models of the mission service's database (SQLAlchemy 2, typed declarative).

Schema (every timestamp is UTC, ``DateTime(timezone=True)``; ids are uuid4 hex strings except the
two append-only logs, whose integer ids are their order)::

    fields              id, name, created_utc, origin_lon, origin_lat, area_m2,
                        spec (JSON: the accepted input, re-parsable), geojson (JSON Feature)
    obstacles           id, field_id → fields ON DELETE CASCADE, seq (order within the field),
                        kind, spec (JSON), created_utc
    plans               id, field_id → fields ON DELETE CASCADE, created_utc,
                        params, metrics, body (JSON; deferred: loaded only by ``get_plan``)
    missions            id, plan_id → plans ON DELETE RESTRICT, created_utc, started_utc,
                        ended_utc, state, vehicle_ids, config, tlog_path, report, breakpoints
    mission_vehicles    (mission_id → missions CASCADE, index), vehicle_id, phase, lost,
                        updated_utc
    events              id (autoincrement: the pagination cursor), mission_id → missions
                        CASCADE (NULL: service-wide), vehicle, utc, kind, text, data;
                        index (mission_id, id)
    vehicle_states      vehicle_id, updated_utc, state (JSON snapshot)
    coverage_snapshots  id (autoincrement), mission_id → missions CASCADE, utc, figures,
                        raster (bytes, e.g. compressed npz); index (mission_id, id)

Choices, all for portability between embedded SQLite and PostgreSQL: generic ``JSON`` (not
JSONB), string ids, ``BIGINT`` log ids that are SQLite's ``INTEGER`` rowid alias there (so they
autoincrement on both), ``sqlite_autoincrement`` on the logs so an id is never reused (a cursor
stays valid), and a naming convention so every constraint has a stable name for Alembic.
Vocabularies (mission states, event kinds) are checked in :mod:`gcs.store.missions` and
:mod:`gcs.store.events`, not by CHECK constraints, so adding a word needs no migration.
Missions RESTRICT the deletion of their plan: they are the record of what was flown.
"""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from typing import Any, Literal, get_args

from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    DateTime,
    Dialect,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

MissionState = Literal[
    "created",
    "preflight",
    "running",
    "paused",
    "completed",
    "incomplete",  # ended with part of the field unflown (a dry tank given up: ``finish``)
    "aborted",
    "failed",
    "interrupted",
]
EventKind = Literal["transition", "failsafe", "refusal", "operator", "info", "fault"]
MISSION_STATES: frozenset[str] = frozenset(get_args(MissionState))
IN_FLIGHT_STATES: frozenset[str] = frozenset({"preflight", "running", "paused"})
ENDED_STATES: frozenset[str] = frozenset({"completed", "incomplete", "aborted", "failed"})
EVENT_KINDS: frozenset[str] = frozenset(get_args(EventKind))

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_N_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def new_id() -> str:
    """A fresh uuid4 as 32 hex digits (the id of every non-log row)."""
    return uuid.uuid4().hex


def utcnow() -> datetime:
    """Now, timezone-aware UTC."""
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """``DateTime(timezone=True)`` that always hands back aware UTC datetimes.

    PostgreSQL keeps the zone; SQLite stores the text without one, so a naive value read back is
    UTC by construction (every write is converted to UTC first). Naive input is taken as UTC.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=UTC)
        return value.astimezone(UTC)


# BIGINT on PostgreSQL (an event log outgrows 2³¹), INTEGER on SQLite: only ``INTEGER PRIMARY
# KEY`` is SQLite's autoincrementing rowid alias.
LogId = BigInteger().with_variant(Integer(), "sqlite")
Id = String(36)  # uuid4 hex is 32; 36 also fits the dashed form


class Base(DeclarativeBase):
    """Declarative base; its metadata is what the Alembic migrations must match."""

    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class FieldRow(Base):
    __tablename__ = "fields"

    id: Mapped[str] = mapped_column(Id, primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200))
    created_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    origin_lon: Mapped[float] = mapped_column(Float)
    origin_lat: Mapped[float] = mapped_column(Float)
    area_m2: Mapped[float] = mapped_column(Float)
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    geojson: Mapped[dict[str, Any]] = mapped_column(JSON)

    obstacles: Mapped[list[ObstacleRow]] = relationship(
        back_populates="field",
        cascade="all, delete-orphan",
        passive_deletes=True,
        order_by="ObstacleRow.seq",
    )


class ObstacleRow(Base):
    __tablename__ = "obstacles"

    id: Mapped[str] = mapped_column(Id, primary_key=True, default=new_id)
    field_id: Mapped[str] = mapped_column(ForeignKey("fields.id", ondelete="CASCADE"), index=True)
    seq: Mapped[int] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(40))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)

    field: Mapped[FieldRow] = relationship(back_populates="obstacles")


class PlanRow(Base):
    __tablename__ = "plans"

    id: Mapped[str] = mapped_column(Id, primary_key=True, default=new_id)
    field_id: Mapped[str] = mapped_column(ForeignKey("fields.id", ondelete="CASCADE"), index=True)
    created_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    params: Mapped[dict[str, Any]] = mapped_column(JSON)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON)
    body: Mapped[Any] = mapped_column(JSON, deferred=True)  # several MB: only when asked


class MissionRow(Base):
    __tablename__ = "missions"

    id: Mapped[str] = mapped_column(Id, primary_key=True, default=new_id)
    plan_id: Mapped[str] = mapped_column(ForeignKey("plans.id", ondelete="RESTRICT"), index=True)
    created_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_utc: Mapped[datetime | None] = mapped_column(UTCDateTime)
    ended_utc: Mapped[datetime | None] = mapped_column(UTCDateTime)
    state: Mapped[str] = mapped_column(String(20), default="created", index=True)
    vehicle_ids: Mapped[list[str]] = mapped_column(JSON)
    config: Mapped[dict[str, Any]] = mapped_column(JSON)
    tlog_path: Mapped[str | None] = mapped_column(String(1024))
    report: Mapped[dict[str, Any] | None] = mapped_column(JSON(none_as_null=True))
    breakpoints: Mapped[list[Any]] = mapped_column(JSON, default=list)

    vehicles: Mapped[list[MissionVehicleRow]] = relationship(
        cascade="all, delete-orphan", passive_deletes=True, order_by="MissionVehicleRow.index"
    )


class MissionVehicleRow(Base):
    __tablename__ = "mission_vehicles"

    mission_id: Mapped[str] = mapped_column(
        ForeignKey("missions.id", ondelete="CASCADE"), primary_key=True
    )
    index: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    vehicle_id: Mapped[str] = mapped_column(String(64))
    phase: Mapped[str] = mapped_column(String(20), default="planned")
    lost: Mapped[bool] = mapped_column(Boolean, default=False)
    updated_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class EventRow(Base):
    __tablename__ = "events"
    __table_args__ = (
        Index("ix_events_mission_id_id", "mission_id", "id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(LogId, primary_key=True, autoincrement=True)
    mission_id: Mapped[str | None] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    vehicle: Mapped[int | None] = mapped_column(Integer)
    utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    kind: Mapped[str] = mapped_column(String(20))
    text: Mapped[str] = mapped_column(Text)
    data: Mapped[Any | None] = mapped_column(JSON(none_as_null=True))


class VehicleStateRow(Base):
    __tablename__ = "vehicle_states"

    vehicle_id: Mapped[str] = mapped_column(String(64), primary_key=True)
    updated_utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    state: Mapped[dict[str, Any]] = mapped_column(JSON)


class CoverageSnapshotRow(Base):
    __tablename__ = "coverage_snapshots"
    __table_args__ = (
        Index("ix_coverage_snapshots_mission_id_id", "mission_id", "id"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(LogId, primary_key=True, autoincrement=True)
    mission_id: Mapped[str] = mapped_column(ForeignKey("missions.id", ondelete="CASCADE"))
    utc: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    figures: Mapped[dict[str, Any]] = mapped_column(JSON)
    raster: Mapped[bytes | None] = mapped_column(LargeBinary)


__all__ = [
    "ENDED_STATES",
    "EVENT_KINDS",
    "IN_FLIGHT_STATES",
    "MISSION_STATES",
    "Base",
    "CoverageSnapshotRow",
    "EventKind",
    "EventRow",
    "FieldRow",
    "MissionRow",
    "MissionState",
    "MissionVehicleRow",
    "ObstacleRow",
    "PlanRow",
    "UTCDateTime",
    "VehicleStateRow",
    "new_id",
    "utcnow",
]
