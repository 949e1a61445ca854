"""Initial schema: fields, obstacles, plans, missions, mission_vehicles, events,
vehicle_states, coverage_snapshots (see :mod:`gcs.store.models`).

One helper a table creates it and its indexes; :func:`upgrade` calls them parents first.

Revision ID: 0001
Revises:
Create Date: 2025-01-01
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

# Frozen copies of the model types: a migration must not change when the models do.
UTC = sa.DateTime(timezone=True)
ID = sa.String(36)
LOG_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")


def _create_fields() -> None:
    op.create_table(
        "fields",
        sa.Column("id", ID, nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("created_utc", UTC, nullable=False),
        sa.Column("origin_lon", sa.Float(), nullable=False),
        sa.Column("origin_lat", sa.Float(), nullable=False),
        sa.Column("area_m2", sa.Float(), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("geojson", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_fields"),
    )


def _create_obstacles() -> None:
    op.create_table(
        "obstacles",
        sa.Column("id", ID, nullable=False),
        sa.Column("field_id", ID, nullable=False),
        sa.Column("seq", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(40), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("created_utc", UTC, nullable=False),
        sa.ForeignKeyConstraint(
            ["field_id"], ["fields.id"], name="fk_obstacles_field_id_fields", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_obstacles"),
    )
    op.create_index("ix_obstacles_field_id", "obstacles", ["field_id"])


def _create_plans() -> None:
    op.create_table(
        "plans",
        sa.Column("id", ID, nullable=False),
        sa.Column("field_id", ID, nullable=False),
        sa.Column("created_utc", UTC, nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("metrics", sa.JSON(), nullable=False),
        sa.Column("body", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["field_id"], ["fields.id"], name="fk_plans_field_id_fields", ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_plans"),
    )
    op.create_index("ix_plans_field_id", "plans", ["field_id"])


def _create_missions() -> None:
    op.create_table(
        "missions",
        sa.Column("id", ID, nullable=False),
        sa.Column("plan_id", ID, nullable=False),
        sa.Column("created_utc", UTC, nullable=False),
        sa.Column("started_utc", UTC, nullable=True),
        sa.Column("ended_utc", UTC, nullable=True),
        sa.Column("state", sa.String(20), nullable=False),
        sa.Column("vehicle_ids", sa.JSON(), nullable=False),
        sa.Column("config", sa.JSON(), nullable=False),
        sa.Column("tlog_path", sa.String(1024), nullable=True),
        sa.Column("report", sa.JSON(), nullable=True),
        sa.Column("breakpoints", sa.JSON(), nullable=False),
        sa.ForeignKeyConstraint(
            ["plan_id"], ["plans.id"], name="fk_missions_plan_id_plans", ondelete="RESTRICT"
        ),
        sa.PrimaryKeyConstraint("id", name="pk_missions"),
    )
    op.create_index("ix_missions_plan_id", "missions", ["plan_id"])
    op.create_index("ix_missions_state", "missions", ["state"])


def _create_mission_vehicles() -> None:
    op.create_table(
        "mission_vehicles",
        sa.Column("mission_id", ID, nullable=False),
        sa.Column("index", sa.Integer(), autoincrement=False, nullable=False),
        sa.Column("vehicle_id", sa.String(64), nullable=False),
        sa.Column("phase", sa.String(20), nullable=False),
        sa.Column("lost", sa.Boolean(), nullable=False),
        sa.Column("updated_utc", UTC, nullable=False),
        sa.ForeignKeyConstraint(
            ["mission_id"],
            ["missions.id"],
            name="fk_mission_vehicles_mission_id_missions",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("mission_id", "index", name="pk_mission_vehicles"),
    )


def _create_events() -> None:
    op.create_table(
        "events",
        sa.Column("id", LOG_ID, autoincrement=True, nullable=False),
        sa.Column("mission_id", ID, nullable=True),
        sa.Column("vehicle", sa.Integer(), nullable=True),
        sa.Column("utc", UTC, nullable=False),
        sa.Column("kind", sa.String(20), nullable=False),
        sa.Column("text", sa.Text(), nullable=False),
        sa.Column("data", sa.JSON(), nullable=True),
        sa.ForeignKeyConstraint(
            ["mission_id"],
            ["missions.id"],
            name="fk_events_mission_id_missions",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_events"),
        sqlite_autoincrement=True,
    )
    op.create_index("ix_events_mission_id_id", "events", ["mission_id", "id"])


def _create_vehicle_states() -> None:
    op.create_table(
        "vehicle_states",
        sa.Column("vehicle_id", sa.String(64), nullable=False),
        sa.Column("updated_utc", UTC, nullable=False),
        sa.Column("state", sa.JSON(), nullable=False),
        sa.PrimaryKeyConstraint("vehicle_id", name="pk_vehicle_states"),
    )


def _create_coverage_snapshots() -> None:
    op.create_table(
        "coverage_snapshots",
        sa.Column("id", LOG_ID, autoincrement=True, nullable=False),
        sa.Column("mission_id", ID, nullable=False),
        sa.Column("utc", UTC, nullable=False),
        sa.Column("figures", sa.JSON(), nullable=False),
        sa.Column("raster", sa.LargeBinary(), nullable=True),
        sa.ForeignKeyConstraint(
            ["mission_id"],
            ["missions.id"],
            name="fk_coverage_snapshots_mission_id_missions",
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("id", name="pk_coverage_snapshots"),
        sqlite_autoincrement=True,
    )
    op.create_index(
        "ix_coverage_snapshots_mission_id_id", "coverage_snapshots", ["mission_id", "id"]
    )


def upgrade() -> None:
    """Create the tables, each with its indexes, a parent before the tables that refer to it."""
    _create_fields()
    _create_obstacles()
    _create_plans()
    _create_missions()
    _create_mission_vehicles()
    _create_events()
    _create_vehicle_states()
    _create_coverage_snapshots()


def downgrade() -> None:
    op.drop_table("coverage_snapshots")
    op.drop_table("vehicle_states")
    op.drop_table("events")
    op.drop_table("mission_vehicles")
    op.drop_table("missions")
    op.drop_table("plans")
    op.drop_table("obstacles")
    op.drop_table("fields")
