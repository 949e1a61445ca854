"""Vehicle states in the store (:class:`VehicleStatesMixin` of :class:`gcs.store.repo.Store`).

One row per vehicle holds its latest telemetry snapshot, replaced on each write by an upsert
(one statement on SQLite and PostgreSQL, so two writers cannot race on the insert).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite

from gcs.store.base import StoreBase, _iso, _name
from gcs.store.models import VehicleStateRow, utcnow
from gcs.store.records import VehicleStateRecord


def _state_rec(v: VehicleStateRow) -> VehicleStateRecord:
    return VehicleStateRecord(v.vehicle_id, _iso(v.updated_utc), v.state)


class VehicleStatesMixin(StoreBase):
    """Upsert, get and list the vehicles' latest snapshots."""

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


__all__ = ["VehicleStatesMixin"]
