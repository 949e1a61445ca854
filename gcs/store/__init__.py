"""Persistence of the mission service: SQLAlchemy 2 models, Alembic migrations, one repository.

- :mod:`.models`: the tables (schema in its docstring);
- :mod:`.db`: engines (SQLite pragmas, WAL, BEGIN IMMEDIATE) and :func:`migrate`;
- :mod:`.repo`: :class:`Store`, the only API the service uses; it returns frozen records
  (:mod:`.records`) and raises :class:`StoreError` subclasses (:mod:`.errors`). Its methods
  come from one mixin an aggregate: :mod:`.fields` (and obstacles), :mod:`.plans`,
  :mod:`.missions` (vehicles, breakpoints, interrupted missions), :mod:`.events`,
  :mod:`.vehicle_states`, :mod:`.coverage`, over :mod:`.base` (the transaction, shared checks);
- ``migrations/``: Alembic scripts, shipped inside the package.

SQLite file by default (embedded), PostgreSQL by URL.
"""

from gcs.store.db import current_revision, head_revision, make_engine, migrate
from gcs.store.errors import (
    ConstraintError,
    InUseError,
    InvalidValueError,
    MigrationError,
    MissingReferenceError,
    StoreError,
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
from gcs.store.repo import Store

__all__ = [
    "ConstraintError",
    "CoverageRecord",
    "EventRecord",
    "FieldRecord",
    "InUseError",
    "InvalidValueError",
    "MigrationError",
    "MissingReferenceError",
    "MissionRecord",
    "MissionVehicleRecord",
    "NewEvent",
    "ObstacleRecord",
    "PlanRecord",
    "Store",
    "StoreError",
    "VehicleStateRecord",
    "current_revision",
    "head_revision",
    "make_engine",
    "migrate",
]
