"""The event log in the store (:class:`EventsMixin` of :class:`gcs.store.repo.Store`).

Events belong to a mission or, with ``mission_id`` None, to the whole service; their kinds are
checked here against :data:`gcs.store.models.EVENT_KINDS`, so a new kind needs no migration.

Event ids are a cursor: on SQLite writers are serialised, so ids become visible in order. On
PostgreSQL two concurrent transactions may commit ids out of order, so a reader polling with
``after_id`` could step past an id that commits a moment later; the mission runtime writes a
mission's events from one thread, which keeps each mission's own stream in order.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime
from typing import Any

from sqlalchemy import select

from gcs.store.base import StoreBase, _iso, _page, _utc
from gcs.store.errors import InvalidValueError, MissingReferenceError
from gcs.store.models import EVENT_KINDS, EventRow, MissionRow
from gcs.store.records import EventRecord, NewEvent


def _kind(kind: str, what: str = "kind") -> str:
    if kind not in EVENT_KINDS:
        raise InvalidValueError(f"{what}: {kind!r} is not one of {sorted(EVENT_KINDS)}")
    return kind


def _event_rec(e: EventRow) -> EventRecord:
    return EventRecord(e.id, e.mission_id, e.vehicle, _iso(e.utc), e.kind, e.text, e.data)


class EventsMixin(StoreBase):
    """Append events (one or several in a transaction) and page through them by id."""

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


__all__ = ["EventsMixin"]
