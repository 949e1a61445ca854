"""Stored records as the API's response models (:mod:`gcs.api.schemas`), shared by the routers.

A field's sprayable area and obstacles come from its planning :class:`Field` rebuilt from the
stored spec; a plan's drones are thinned to one point every ``step_s`` of flight (their spray
as the sprayed stretches); a flying mission's vehicles and tank views are the service's live
ones, fresher than what the store last synced.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from shapely.geometry import LineString, MultiLineString, mapping

from gcs.api.schemas import DroneOut, FieldOut, MissionOut, ObstacleOut, Origin, PlanOut, jsonable
from gcs.mission.service import MissionService
from gcs.planning.field import Field
from gcs.planning.field_spec import field_from_spec
from gcs.planning.plan import Plan
from gcs.store import FieldRecord, MissionRecord


def rebuild_field(rec: FieldRecord, extra: list[dict[str, Any]] | None = None) -> Field:
    """The planning Field of a stored field with its current obstacles."""
    doc = json.loads(json.dumps(rec.geojson))
    doc["properties"]["obstacles"] = [o.spec for o in rec.obstacles] + (extra or [])
    return field_from_spec(doc)


def field_out(rec: FieldRecord) -> FieldOut:
    """A stored field as the API returns it (obstacles in its GeoJSON and listed)."""
    fld = rebuild_field(rec)
    return FieldOut(
        id=rec.id,
        name=rec.name,
        created_utc=rec.created_utc,
        origin=Origin(lon=rec.origin[0], lat=rec.origin[1]),
        area_m2=rec.area_m2,
        sprayable_area_m2=float(fld.sprayable_area),
        geojson={
            **rec.geojson,
            "properties": {
                **rec.geojson.get("properties", {}),
                "obstacles": [o.spec for o in rec.obstacles],
            },
        },
        obstacles=[ObstacleOut(id=o.id, kind=o.kind, spec=o.spec) for o in rec.obstacles],
    )


def drone_out(plan: Plan, i: int, step_s: float = 0.5) -> DroneOut:
    """Drone ``i`` of ``plan``: its path one point every ``step_s``, its sprayed stretches."""
    d = plan.drones[i]
    s = d.samples
    t = np.asarray(s.t)
    k = max(1, round(step_s / plan.params.dt))
    idx = np.unique(np.r_[np.arange(0, len(t), k), len(t) - 1])
    lon, lat = np.asarray(s.lon), np.asarray(s.lat)
    path = mapping(LineString(np.column_stack([lon[idx], lat[idx]])))
    spray = np.asarray(s.spray, bool)
    parts = []
    edges = np.flatnonzero(np.diff(np.r_[0, spray.astype(int), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if b - a >= 2:
            sub = np.unique(np.r_[np.arange(a, b, k), b - 1])
            parts.append(np.column_stack([lon[sub], lat[sub]]))
    return DroneOut(
        index=d.index,
        role=d.role,
        path=jsonable(path),
        spray=jsonable(mapping(MultiLineString(parts)))
        if parts
        else {"type": "MultiLineString", "coordinates": []},
        spray_segments=d.spray_segments,
        duration_s=float(t[-1] - t[0]),
    )


def plan_out(pid: str, field_id: str, created: str, plan: Plan) -> PlanOut:
    """A stored plan as the API returns it (drones thinned by :func:`drone_out`)."""
    return PlanOut(
        id=pid,
        field_id=field_id,
        created_utc=created,
        params=plan.params.model_dump(mode="json"),
        metrics=jsonable(plan.metrics.model_dump(mode="json")),
        drones=[drone_out(plan, i) for i in range(len(plan.drones))],
    )


def mission_out(rec: MissionRecord, service: MissionService) -> MissionOut:
    """A stored mission as the API returns it, live from ``service`` while it flies."""
    am = service.active.get(rec.id)
    vehicles = [
        {"index": v.index, "vehicle_id": v.vehicle_id, "phase": v.phase, "lost": v.lost}
        for v in rec.vehicles
    ]
    if am is not None:  # live phases, fresher than the store's 1 s sync
        for v in vehicles:
            r = am.runtime.runs[v["index"]]
            v["phase"], v["lost"] = str(r.phase), r.lost
    return MissionOut(
        id=rec.id,
        plan_id=rec.plan_id,
        state=am.state if am is not None else rec.state,
        created_utc=rec.created_utc,
        started_utc=rec.started_utc,
        ended_utc=rec.ended_utc,
        vehicle_ids=list(rec.vehicle_ids),
        config=rec.config,
        vehicles=vehicles,  # type: ignore[arg-type]
        breakpoints=list(rec.breakpoints),
        flying=am is not None,
        tlog_path=rec.tlog_path,
        **tank_views(rec, service, am),
    )


def tank_views(rec: MissionRecord, service: MissionService, am: Any) -> dict[str, Any]:
    """A mission's ``sorties`` and ``left``: live from the service while it flies, else the
    report's (an ended mission) or the recorded progress's (sorties of an interrupted one)."""
    if am is not None:
        return {"sorties": service.sorties_of(am), "left": service.area_left(am)}
    report = rec.report or {}
    sorties = report.get("sorties")
    if sorties is None:
        recorded = [
            b["sorties"] for b in rec.breakpoints if isinstance(b, dict) and b.get("sorties")
        ]
        sorties = recorded or None
    return {"sorties": jsonable(sorties), "left": jsonable(report.get("left"))}
