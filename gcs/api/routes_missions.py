"""Missions and the commands that fly them: ``/api/v1/missions``.

A mission is a stored plan and the vehicles that fly it (vehicle i flies drone i), checked
when it is made (every vehicle configured and given once, the plan clear of obstacles for
the control mode, tank fills within the plan's tank), so the farm system can re-plan before
anything flies. Start, pause, resume, abort, finish and one vehicle's RTL or resume are
``async``: they command the mission service, whose runtime lives on the event loop; what
they read from the store is read in a thread. An interrupted mission (a service restart)
resumes from each vehicle's recorded progress, or finishes without flying.
"""

from __future__ import annotations

import asyncio
import math
from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request

from gcs.api.auth import require
from gcs.api.deps import API, INT32_MAX, mission_record, service, store
from gcs.api.schemas import EventOut, EventPage, MissionCreate, MissionOut
from gcs.api.views import mission_out, rebuild_field
from gcs.mission.service import ServiceError
from gcs.planning.plan import Plan
from gcs.store import MissionRecord

router = APIRouter(prefix=API)


def tank_fills(body: MissionCreate, capacity: float | None) -> float | list[float | None] | None:
    """The mission's ``tank_fill_l`` checked against the plan and normalised (an object by
    vehicle id becomes a list in ``vehicle_ids`` order); HTTPException 422 naming the element."""
    fills = body.tank_fill_l
    ids = body.vehicle_ids

    def bad(where: str, why: str) -> HTTPException:
        return HTTPException(422, {"detail": f"{where}: {why}", "location": where})

    def check(where: str, v: float) -> float:
        if not math.isfinite(v) or v < 0:
            raise bad(where, f"{v!r} is not a volume ≥ 0 L")
        if capacity is not None and v > capacity + 1e-9:
            raise bad(where, f"{v:g} L is more than the plan's tank_capacity_l {capacity:g} L")
        if v > 100.0:
            raise bad(where, f"{v:g} L is more than 100 L (the planner's largest tank)")
        return float(v)

    if fills is None:
        return None
    if isinstance(fills, int | float):
        return check("tank_fill_l", fills)
    if isinstance(fills, dict):
        for vid in fills:
            if vid not in ids:
                raise bad(f"tank_fill_l.{vid}", f"{vid!r} is not one of vehicle_ids {ids}")
        return [None if v not in fills else check(f"tank_fill_l.{v}", fills[v]) for v in ids]
    if len(fills) != len(ids):
        raise bad("tank_fill_l", f"{len(fills)} fills for {len(ids)} vehicle ids")
    return [None if v is None else check(f"tank_fill_l.{k}", v) for k, v in enumerate(fills)]


@router.post("/missions", status_code=201, dependencies=[require("create")], tags=["missions"])
def create_mission(request: Request, body: MissionCreate) -> MissionOut:
    """A mission: a plan and the vehicles that fly it (vehicle i flies drone i)."""
    prec = store(request).get_plan(body.plan_id)
    if prec is None:
        raise HTTPException(404, {"detail": f"plan {body.plan_id!r} not found",
                                  "location": "plan_id"})  # fmt: skip
    n = len(prec.body["drones"])
    if len(body.vehicle_ids) != n:
        raise HTTPException(422, {"detail": f"the plan has {n} drones, "
                            f"{len(body.vehicle_ids)} vehicle ids given",
                            "location": "vehicle_ids"})  # fmt: skip
    for k, vid in enumerate(body.vehicle_ids):
        if vid in body.vehicle_ids[:k]:
            raise HTTPException(422, {"detail": f"vehicle {vid!r} is given twice",
                                      "location": f"vehicle_ids.{k}"})  # fmt: skip
    known = service(request).pool.specs
    for k, vid in enumerate(body.vehicle_ids):
        if vid not in known:
            raise HTTPException(422, {
                "detail": f"vehicle {vid!r} is not configured (known: {sorted(known)})",
                "location": f"vehicle_ids.{k}"})  # fmt: skip
    try:  # said at creation, not first at the start: the farm system can re-plan
        service(request).check_clearance(Plan.model_validate(prec.body), body.control)
    except ServiceError as e:
        raise HTTPException(e.status, {"detail": e.message, "location": "plan_id"}) from None
    capacity = prec.body["params"].get("tank_capacity_l")
    config = body.model_dump(exclude={"plan_id", "vehicle_ids"})
    config["tank_fill_l"] = tank_fills(body, capacity)
    rec = store(request).create_mission(body.plan_id, body.vehicle_ids, config)
    return mission_out(rec, service(request))


@router.get("/missions", dependencies=[require("read")], tags=["missions"])
def list_missions(request: Request, state: str | None = None) -> list[MissionOut]:
    svc = service(request)
    return [mission_out(m, svc) for m in store(request).list_missions(state=state)]


@router.get("/missions/{mission_id}", dependencies=[require("read")], tags=["missions"])
def get_mission(request: Request, mission_id: str) -> MissionOut:
    return mission_out(mission_record(request, mission_id), service(request))


async def _start(request: Request, rec: MissionRecord, resume: bool) -> MissionOut:
    """Fly ``rec`` (``resume``: the rest of it, from each vehicle's open breakpoint)."""
    svc = service(request)
    st = store(request)
    prec = await asyncio.to_thread(st.get_plan, rec.plan_id)
    frec = await asyncio.to_thread(st.get_field, prec.field_id)
    plan = Plan.model_validate(prec.body)
    fld = rebuild_field(frec)
    start_at = None
    if resume:
        start_at = {
            int(b["vehicle"]): float(b["mission_time"])
            for b in rec.breakpoints
            if isinstance(b, dict) and b.get("remaining")
        }
        if not start_at:
            raise ServiceError(409, f"mission {rec.id}: nothing left to fly")
    ids = list(rec.vehicle_ids)
    for vid in ids:  # configured when the mission was made, maybe not since a restart
        if vid not in svc.pool.specs:
            raise ServiceError(409, f"vehicle {vid!r} is not configured on this service "
                               "(GCS_VEHICLES): the mission cannot start")  # fmt: skip
    await svc.start_mission(rec.id, plan, fld, ids, rec.config, start_at=start_at)
    return mission_out(await asyncio.to_thread(st.get_mission, rec.id), svc)


@router.post("/missions/{mission_id}/start", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def start_mission(request: Request, mission_id: str) -> MissionOut:
    rec = await asyncio.to_thread(mission_record, request, mission_id)
    if rec.state != "created" or mission_id in service(request).active:
        raise ServiceError(409, f"mission {mission_id} is {rec.state}: it can start once")
    return await _start(request, rec, resume=False)


@router.post("/missions/{mission_id}/pause", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def pause_mission(request: Request, mission_id: str) -> MissionOut:
    await asyncio.to_thread(mission_record, request, mission_id)  # unknown → 404, not 409
    await service(request).command(mission_id, "pause")
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.post("/missions/{mission_id}/resume", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def resume_mission(request: Request, mission_id: str) -> MissionOut:
    """Resume a paused mission, or fly the rest of an interrupted one (service restart)
    from each vehicle's recorded progress."""
    rec = await asyncio.to_thread(mission_record, request, mission_id)
    if rec.state == "interrupted" and mission_id not in service(request).active:
        return await _start(request, rec, resume=True)
    await service(request).command(mission_id, "resume")
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.post("/missions/{mission_id}/abort", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def abort_mission(request: Request, mission_id: str) -> MissionOut:
    """Every vehicle returns home (RTL), pump off."""
    await asyncio.to_thread(mission_record, request, mission_id)
    await service(request).command(mission_id, "abort")
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.post("/missions/{mission_id}/finish", status_code=202,
             dependencies=[require("finish")], tags=["missions"])  # fmt: skip
async def finish_mission(request: Request, mission_id: str) -> MissionOut:
    """Stop waiting for refills: the open breakpoints (vehicles home on a planned sortie
    or a dry tank) are given up, the vehicles still out fly on home, and the mission ends
    once all are down, ``incomplete`` with the area left where part is unflown."""
    rec = await asyncio.to_thread(mission_record, request, mission_id)
    if rec.state == "interrupted" and mission_id not in service(request).active:
        await service(request).finish_interrupted(mission_id)
    else:
        await service(request).command(mission_id, "finish")
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.post("/missions/{mission_id}/vehicles/{index}/rtl", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def rtl_vehicle(request: Request, mission_id: str, index: int) -> MissionOut:
    """One vehicle home; its breakpoint is recorded for a resume."""
    await asyncio.to_thread(mission_record, request, mission_id)
    await service(request).command(mission_id, "rtl", index)
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.post("/missions/{mission_id}/vehicles/{index}/resume", status_code=202,
             dependencies=[require("operate")], tags=["missions"])  # fmt: skip
async def resume_vehicle(request: Request, mission_id: str, index: int) -> MissionOut:
    """A lost vehicle heard again is streamed again; a landed one with an open
    breakpoint (refilled) flies the rest of its share."""
    await asyncio.to_thread(mission_record, request, mission_id)
    await service(request).command(mission_id, "resume_vehicle", index)
    return await asyncio.to_thread(get_mission, request, mission_id)


@router.get("/missions/{mission_id}/events", dependencies=[require("read")], tags=["missions"])
def mission_events(
    request: Request,
    mission_id: str,
    after: Annotated[int, Query(ge=0, le=INT32_MAX)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> EventPage:
    mission_record(request, mission_id)
    items, nxt = store(request).list_events(mission_id, after_id=after, limit=limit)
    return EventPage(
        items=[EventOut(id=e.id, mission_id=e.mission_id, vehicle=e.vehicle, utc=e.utc,
                        kind=e.kind, text=e.text) for e in items],
        next=nxt,
    )  # fmt: skip
