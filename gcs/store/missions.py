"""Missions in the store (:class:`MissionsMixin` of :class:`gcs.store.repo.Store`).

A mission is flown from a plan by its vehicles (one ``mission_vehicles`` row each, vehicle
``i`` flying the plan's drone ``i``); the store records its state and stamps, each vehicle's
phase and lost flag, its breakpoints (where vehicles left their paths, for a resume), its report
and its ``.tlog`` path. At service start :meth:`MissionsMixin.mark_interrupted` turns the missions
a restart cut short into ``interrupted`` ones, which keep what a resume needs.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence
from datetime import datetime
from os import PathLike, fspath
from typing import Any

from sqlalchemy import Select, select
from sqlalchemy.orm import selectinload

from gcs.store.base import StoreBase, _iso, _iso_or_none, _name, _page, _utc
from gcs.store.errors import InvalidValueError
from gcs.store.models import (
    ENDED_STATES,
    IN_FLIGHT_STATES,
    MISSION_STATES,
    EventRow,
    MissionRow,
    MissionVehicleRow,
    PlanRow,
    utcnow,
)
from gcs.store.records import MissionRecord, MissionVehicleRecord

INTERRUPTED_TEXT = "service restarted during the mission"


def _state(state: str) -> str:
    if state not in MISSION_STATES:
        raise InvalidValueError(f"state: {state!r} is not one of {sorted(MISSION_STATES)}")
    return state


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


class MissionsMixin(StoreBase):
    """Create, get and list missions; record their state, vehicles, breakpoints, report, tlog."""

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


__all__ = ["INTERRUPTED_TEXT", "MissionsMixin"]
