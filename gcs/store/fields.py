"""Fields and their obstacles in the store (:class:`FieldsMixin` of :class:`gcs.store.repo.Store`).

A field is stored with its obstacles in one transaction; obstacles keep their order (``seq``)
and can be added or removed later. A field whose plans were flown cannot be deleted: missions
are the record of what was sprayed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.orm import selectinload

from gcs.store.base import StoreBase, _iso, _name, _page
from gcs.store.errors import InUseError, InvalidValueError
from gcs.store.models import FieldRow, MissionRow, ObstacleRow, PlanRow
from gcs.store.records import FieldRecord, ObstacleRecord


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


class FieldsMixin(StoreBase):
    """Create, list, count, get and delete fields; add and remove their obstacles."""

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


__all__ = ["FieldsMixin"]
