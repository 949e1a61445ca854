"""Plans in the store (:class:`PlansMixin` of :class:`gcs.store.repo.Store`).

A plan belongs to a field; its body (the plan document) is deferred, loaded only by
:meth:`PlansMixin.get_plan`, so listings stay light. A plan a mission was flown from cannot be
deleted.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.orm import undefer

from gcs.store.base import StoreBase, _iso, _page
from gcs.store.errors import InUseError
from gcs.store.models import FieldRow, MissionRow, PlanRow
from gcs.store.records import PlanRecord


def _plan_rec(p: PlanRow, *, with_body: bool) -> PlanRecord:
    return PlanRecord(
        id=p.id,
        field_id=p.field_id,
        created_utc=_iso(p.created_utc),
        params=p.params,
        metrics=p.metrics,
        body=p.body if with_body else None,
    )


class PlansMixin(StoreBase):
    """Create, get, list and delete plans."""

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


__all__ = ["PlansMixin"]
