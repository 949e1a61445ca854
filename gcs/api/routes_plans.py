"""Plans and their exports: ``/api/v1/plans``.

A plan is made for a stored field and a formation (APF preset ``paper`` or ``default``),
its coverage predicted (:func:`gcs.planning.plan_metrics.predict_coverage`) and stored whole;
what it returns thins each drone's path (:func:`gcs.api.views.plan_out`), ``/full`` gives
every sample. One drone's lanes export as a QGroundControl ``.plan`` or a MAVLink mission.
A request whose plan would be too large to compute is refused before planning
(:data:`MAX_PLAN_SAMPLES`).
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import PlainTextResponse, Response

from gcs.api.auth import require
from gcs.api.deps import API, field_record, plan_record, store
from gcs.api.errors import ERRORS_AS_JSON
from gcs.api.schemas import PlanCreate, PlanOut, jsonable
from gcs.api.views import plan_out, rebuild_field
from gcs.mission.export import qgc_plan, qgc_wpl
from gcs.planning.errors import PlanningError
from gcs.planning.field import Field
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field

router = APIRouter(prefix=API)

MAX_PLAN_SAMPLES = 2_000_000
"""Cap on a plan's trajectory samples (all drones), estimated before planning, so one request
cannot hold a worker for minutes or fill memory (200 ha at the default parameters fits)."""


def plan_samples(fld: Field, p: PlanParams) -> float:
    """Rough sample count of a plan: the field swept one swath wide plus each drone's transit
    across it, at spray speed, one sample per ``dt`` (within ~30 % of the planner's)."""
    minx, miny, maxx, maxy = fld.bounds
    across = float(np.hypot(maxx - minx, maxy - miny))
    return (fld.area / (p.swath - p.swath_overlap_m) + p.drones * across) / (p.speed * p.dt)


@router.post("/plans", status_code=201, dependencies=[require("create")], tags=["plans"])
def create_plan(request: Request, body: PlanCreate) -> PlanOut:
    """Plan a stored field for a formation (APF preset ``paper`` or ``default``)."""
    rec = field_record(request, body.field_id, location="field_id")
    fld = rebuild_field(rec)
    if (work := plan_samples(fld, body.params)) > MAX_PLAN_SAMPLES:
        raise HTTPException(422, {
            "detail": f"params: the plan would have about {work:,.0f} trajectory samples "
            f"(limit {MAX_PLAN_SAMPLES:,}); raise dt, speed or spray_radius, or split "
            "the field", "location": "params"})  # fmt: skip
    try:
        plan = predict_coverage(fld, plan_field(fld, body.params))
    except PlanningError as e:
        raise HTTPException(
            422, {"detail": f"planning failed: {e}", "location": "params"}
        ) from None
    except ValueError as e:
        raise HTTPException(422, {"detail": str(e), "location": "params"}) from None
    metrics = jsonable(plan.metrics.model_dump(mode="json"))
    prec = store(request).create_plan(
        rec.id, body.params.model_dump(mode="json"), metrics, jsonable(plan.model_dump())
    )
    return plan_out(prec.id, rec.id, prec.created_utc, plan)


@router.get("/plans", dependencies=[require("read")], tags=["plans"])
def list_plans(request: Request, field_id: str | None = None) -> list[dict[str, Any]]:
    return [
        {"id": p.id, "field_id": p.field_id, "created_utc": p.created_utc,
         "params": p.params, "metrics": p.metrics}
        for p in store(request).list_plans(field_id=field_id)
    ]  # fmt: skip


@router.get("/plans/{plan_id}", dependencies=[require("read")], tags=["plans"])
def get_plan(request: Request, plan_id: str) -> PlanOut:
    rec, plan = plan_record(request, plan_id)
    return plan_out(rec.id, rec.field_id, rec.created_utc, plan)


@router.get("/plans/{plan_id}/full", dependencies=[require("read")], tags=["plans"])
def get_plan_full(request: Request, plan_id: str) -> Response:
    """The whole plan (every drone's time-stamped samples), as ``gcs plan`` writes it."""
    rec, _ = plan_record(request, plan_id)
    return Response(json.dumps(rec.body), media_type="application/json")


def _drone(plan: Plan, drone: int) -> None:
    """404 unless ``drone`` is one of the plan's."""
    if not 0 <= drone < len(plan.drones):
        raise HTTPException(404, f"drone {drone} not in the plan (0…{len(plan.drones) - 1})")


@router.get("/plans/{plan_id}/drones/{drone}/qgc.plan", dependencies=[require("read")],
            tags=["plans"])  # fmt: skip
def export_qgc(request: Request, plan_id: str, drone: int) -> Response:
    """One drone's lanes as a QGroundControl ``.plan`` file."""
    _, plan = plan_record(request, plan_id)
    _drone(plan, drone)
    body = json.dumps(jsonable(qgc_plan(plan, drone)), indent=1, allow_nan=False)
    return Response(
        body,
        media_type="application/json",
        headers={"Content-Disposition": f'attachment; filename="{plan_id}-drone{drone}.plan"'},
    )


@router.get("/plans/{plan_id}/drones/{drone}/mission.waypoints",
            dependencies=[require("read")], tags=["plans"],
            response_class=PlainTextResponse, responses=ERRORS_AS_JSON)  # fmt: skip
def export_wpl(request: Request, plan_id: str, drone: int) -> PlainTextResponse:
    """One drone's lanes as a MAVLink mission (QGC WPL 110 text)."""
    _, plan = plan_record(request, plan_id)
    _drone(plan, drone)
    return PlainTextResponse(qgc_wpl(plan, drone))
