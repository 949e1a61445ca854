"""Coverage snapshots in the store (:class:`CoverageMixin` of :class:`gcs.store.repo.Store`).

A mission's as-applied coverage is stored now and then as its figures and, optionally, an opaque
raster; ``keep_last`` bounds how many of a mission's snapshots stay, and the newest is what a
reader asks for.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqlalchemy import delete, select

from gcs.store.base import StoreBase, _iso
from gcs.store.errors import InvalidValueError
from gcs.store.models import CoverageSnapshotRow, MissionRow, utcnow
from gcs.store.records import CoverageRecord


def _coverage_rec(c: CoverageSnapshotRow) -> CoverageRecord:
    return CoverageRecord(c.id, c.mission_id, _iso(c.utc), c.figures, c.raster)


class CoverageMixin(StoreBase):
    """Add a mission's coverage snapshot (keeping the newest N) and read the latest."""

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


__all__ = ["CoverageMixin"]
