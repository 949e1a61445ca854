"""The FastAPI application: routes under ``/api/v1``, ``/health``, ``/metrics``, the dashboard.

Handlers that plan or hit the database are plain ``def`` (FastAPI runs them in its thread
pool), so the event loop that streams setpoints is never held by a request; handlers that
command a flying mission are ``async`` (the runtime lives on the loop). Every write that
belongs together is one store transaction: a refused request leaves nothing behind.

What the routes share lives beside this module: :mod:`.deps` (the state on ``app.state``,
records or 404), :mod:`.views` (records as response models), :mod:`.errors` (``Problem``
bodies, the error handlers, the body cap).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, FastAPI, HTTPException, Query, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import PlainTextResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from gcs.api.auth import check, require
from gcs.api.deps import API, INT32_MAX, field_record, mission_record, plan_record, service, store
from gcs.api.errors import (
    ERRORS,
    ERRORS_AS_JSON,
    BodyLimit,
    field_error,
    http_error,
    service_error,
    store_error,
    validation_error,
)
from gcs.api.schemas import (
    EventOut,
    EventPage,
    FieldList,
    FieldOut,
    MissionCreate,
    MissionOut,
    ObstacleOut,
    PlanCreate,
    PlanOut,
    TankFill,
    jsonable,
)
from gcs.api.views import field_out, mission_out, plan_out, rebuild_field
from gcs.config import Settings
from gcs.coverage.export import (
    DOSE_CLASSES,
    coverage_geojson,
    coverage_png,
    coverage_png_bounds,
    dose_png,
)
from gcs.coverage.live import LiveCoverage
from gcs.geo import LocalFrame
from gcs.mission.export import qgc_plan, qgc_wpl
from gcs.mission.service import MissionService, ServiceError
from gcs.planning.errors import PlanningError
from gcs.planning.field import Field, FieldError
from gcs.planning.field_spec import field_from_spec
from gcs.planning.kml import field_from_kml, kml_to_geojson
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field
from gcs.planning.planner import warm_up as warm_up_planner
from gcs.store import MissionRecord, StoreError

log = logging.getLogger(__name__)

WEB_DIR = Path(__file__).resolve().parents[2] / "web"


MAX_PLAN_SAMPLES = 2_000_000
"""Cap on a plan's trajectory samples (all drones), estimated before planning, so one request
cannot hold a worker for minutes or fill memory (200 ha at the default parameters fits)."""


def _plan_samples(fld: Field, p: PlanParams) -> float:
    """Rough sample count of a plan: the field swept one swath wide plus each drone's transit
    across it, at spray speed, one sample per ``dt`` (within ~30 % of the planner's)."""
    minx, miny, maxx, maxy = fld.bounds
    across = float(np.hypot(maxx - minx, maxy - miny))
    return (fld.area / (p.swath - p.swath_overlap_m) + p.drones * across) / (p.speed * p.dt)


def _tank_fills(body: MissionCreate, capacity: float | None) -> float | list[float | None] | None:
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


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service's app; its lifespan opens the store and the vehicle links."""
    from gcs.store import Store

    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = Store(settings.database_url)
        service = MissionService(settings, store)
        app.state.store, app.state.service = store, service
        await service.start()
        # compile the planner's APF step (gcs.planning.apf_jit) off the loop now, so the
        # first plan request does not wait for it
        warm = asyncio.get_running_loop().run_in_executor(None, warm_up_planner)
        if settings.auth_required and not settings.api_keys:
            log.warning("no API keys configured (GCS_API_KEYS): every request will get 401")
        try:
            yield
        finally:
            await service.close()
            store.close()
            with contextlib.suppress(Exception):
                await warm

    app = FastAPI(
        title="agrifleet GCS",
        version="1",
        summary="Mission service for formations of crop-spraying drones",
        lifespan=lifespan,
        responses=ERRORS,
    )
    app.state.settings = settings
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)

    app.add_exception_handler(StarletteHTTPException, http_error)  # also FastAPI's 400, 405
    app.add_exception_handler(RequestValidationError, validation_error)
    app.add_exception_handler(ServiceError, service_error)
    app.add_exception_handler(StoreError, store_error)

    r = APIRouter(prefix=API)

    # -- fields --------------------------------------------------------------------------------

    def create_field_from(request: Request, doc: Any) -> FieldOut:
        try:
            fld = field_from_spec(doc, max_area_m2=settings.max_field_area_m2)
        except FieldError as e:
            raise field_error(e) from None
        geo = fld.to_geojson()
        obstacles = geo["properties"].pop("obstacles")
        rec = store(request).create_field(
            name=fld.name or "field",
            origin=fld.origin,
            area_m2=float(fld.area),
            spec=jsonable(doc),
            geojson=jsonable(geo),
            obstacles=obstacles,
        )
        return field_out(rec)

    @r.post("/fields", status_code=201, dependencies=[require("create")], tags=["fields"])
    def create_field(request: Request, body: dict[str, Any]) -> FieldOut:
        """A field from GeoJSON (Polygon, MultiPolygon, Feature; holes = no-spray zones) or
        local metres with an origin; optional ``obstacles``."""
        return create_field_from(request, body)

    @r.post("/fields/kml", status_code=201, dependencies=[require("create")], tags=["fields"])
    async def import_kml(request: Request, name: str | None = None) -> FieldOut:
        """A field boundary from a KML or KMZ document (the raw request body)."""
        raw = await request.body()

        def parse() -> dict[str, Any]:  # off the loop: a document may be megabytes
            try:
                doc = kml_to_geojson(raw)
                # Geometry errors named at their KML place (Placemark 2: innerBoundaryIs 1).
                field_from_kml(raw, max_area_m2=settings.max_field_area_m2)
            except FieldError as e:
                raise field_error(e) from None
            return doc

        doc = await asyncio.to_thread(parse)
        if name:
            doc.setdefault("properties", {})["name"] = name
        return await asyncio.to_thread(create_field_from, request, doc)

    @r.get("/fields", dependencies=[require("read")], tags=["fields"])
    def list_fields(
        request: Request,
        limit: Annotated[int, Query(ge=1, le=1000)] = 100,
        offset: Annotated[int, Query(ge=0, le=INT32_MAX)] = 0,
    ) -> FieldList:
        st = store(request)
        items = [field_out(f) for f in st.list_fields(limit=limit, offset=offset)]
        return FieldList(items=items, total=st.count_fields())

    @r.get("/fields/{field_id}", dependencies=[require("read")], tags=["fields"])
    def get_field(request: Request, field_id: str) -> FieldOut:
        return field_out(field_record(request, field_id))

    @r.delete(
        "/fields/{field_id}", status_code=204, dependencies=[require("operate")], tags=["fields"]
    )
    def delete_field(request: Request, field_id: str) -> Response:
        if not store(request).delete_field(field_id):
            raise HTTPException(404, f"field {field_id!r} not found")
        return Response(status_code=204)

    @r.post(
        "/fields/{field_id}/obstacles",
        status_code=201,
        dependencies=[require("create")],
        tags=["fields"],
    )
    def add_obstacle(request: Request, field_id: str, body: dict[str, Any]) -> ObstacleOut:
        """An obstacle in the field's frame (lon/lat; radius and height in metres)."""
        rec = field_record(request, field_id)
        try:
            fld = rebuild_field(rec, [body])
        except FieldError as e:
            mine = f"properties.obstacles[{len(rec.obstacles)}]"  # the body, in the rebuilt doc
            loc = e.location.removeprefix(mine).removeprefix(".") or "body"
            raise HTTPException(422, {"detail": f"{loc}: {e.message}", "location": loc}) from None
        spec = fld.to_geojson()["properties"]["obstacles"][-1]
        o = store(request).add_obstacle(field_id, spec["kind"], spec)
        return ObstacleOut(id=o.id, kind=o.kind, spec=o.spec)

    @r.delete(
        "/fields/{field_id}/obstacles/{obstacle_id}",
        status_code=204,
        dependencies=[require("create")],
        tags=["fields"],
    )
    def remove_obstacle(request: Request, field_id: str, obstacle_id: str) -> Response:
        field_record(request, field_id)
        if not store(request).remove_obstacle(field_id, obstacle_id):
            raise HTTPException(404, f"obstacle {obstacle_id!r} not found on field {field_id!r}")
        return Response(status_code=204)

    # -- plans ---------------------------------------------------------------------------------

    @r.post("/plans", status_code=201, dependencies=[require("create")], tags=["plans"])
    def create_plan(request: Request, body: PlanCreate) -> PlanOut:
        """Plan a stored field for a formation (APF preset ``paper`` or ``default``)."""
        rec = store(request).get_field(body.field_id)
        if rec is None:
            raise HTTPException(404, {"detail": f"field {body.field_id!r} not found",
                                      "location": "field_id"})  # fmt: skip
        fld = rebuild_field(rec)
        if (work := _plan_samples(fld, body.params)) > MAX_PLAN_SAMPLES:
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

    @r.get("/plans", dependencies=[require("read")], tags=["plans"])
    def list_plans(request: Request, field_id: str | None = None) -> list[dict[str, Any]]:
        return [
            {"id": p.id, "field_id": p.field_id, "created_utc": p.created_utc,
             "params": p.params, "metrics": p.metrics}
            for p in store(request).list_plans(field_id=field_id)
        ]  # fmt: skip

    @r.get("/plans/{plan_id}", dependencies=[require("read")], tags=["plans"])
    def get_plan(request: Request, plan_id: str) -> PlanOut:
        rec, plan = plan_record(request, plan_id)
        return plan_out(rec.id, rec.field_id, rec.created_utc, plan)

    @r.get("/plans/{plan_id}/full", dependencies=[require("read")], tags=["plans"])
    def get_plan_full(request: Request, plan_id: str) -> Response:
        """The whole plan (every drone's time-stamped samples), as ``gcs plan`` writes it."""
        rec, _ = plan_record(request, plan_id)
        return Response(json.dumps(rec.body), media_type="application/json")

    def _drone(plan: Plan, drone: int) -> None:
        if not 0 <= drone < len(plan.drones):
            raise HTTPException(404, f"drone {drone} not in the plan (0…{len(plan.drones) - 1})")

    @r.get("/plans/{plan_id}/drones/{drone}/qgc.plan", dependencies=[require("read")],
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

    @r.get("/plans/{plan_id}/drones/{drone}/mission.waypoints",
           dependencies=[require("read")], tags=["plans"],
           response_class=PlainTextResponse, responses=ERRORS_AS_JSON)  # fmt: skip
    def export_wpl(request: Request, plan_id: str, drone: int) -> PlainTextResponse:
        """One drone's lanes as a MAVLink mission (QGC WPL 110 text)."""
        _, plan = plan_record(request, plan_id)
        _drone(plan, drone)
        return PlainTextResponse(qgc_wpl(plan, drone))

    # -- missions ------------------------------------------------------------------------------

    @r.post("/missions", status_code=201, dependencies=[require("create")], tags=["missions"])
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
        config["tank_fill_l"] = _tank_fills(body, capacity)
        rec = store(request).create_mission(body.plan_id, body.vehicle_ids, config)
        return mission_out(rec, service(request))

    @r.get("/missions", dependencies=[require("read")], tags=["missions"])
    def list_missions(request: Request, state: str | None = None) -> list[MissionOut]:
        svc = service(request)
        return [mission_out(m, svc) for m in store(request).list_missions(state=state)]

    @r.get("/missions/{mission_id}", dependencies=[require("read")], tags=["missions"])
    def get_mission(request: Request, mission_id: str) -> MissionOut:
        return mission_out(mission_record(request, mission_id), service(request))

    async def _start(request: Request, rec: MissionRecord, resume: bool) -> MissionOut:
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

    @r.post("/missions/{mission_id}/start", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def start_mission(request: Request, mission_id: str) -> MissionOut:
        rec = await asyncio.to_thread(mission_record, request, mission_id)
        if rec.state != "created" or mission_id in service(request).active:
            raise ServiceError(409, f"mission {mission_id} is {rec.state}: it can start once")
        return await _start(request, rec, resume=False)

    @r.post("/missions/{mission_id}/pause", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def pause_mission(request: Request, mission_id: str) -> MissionOut:
        await asyncio.to_thread(mission_record, request, mission_id)  # unknown → 404, not 409
        await service(request).command(mission_id, "pause")
        return await asyncio.to_thread(get_mission, request, mission_id)

    @r.post("/missions/{mission_id}/resume", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def resume_mission(request: Request, mission_id: str) -> MissionOut:
        """Resume a paused mission, or fly the rest of an interrupted one (service restart)
        from each vehicle's recorded progress."""
        rec = await asyncio.to_thread(mission_record, request, mission_id)
        if rec.state == "interrupted" and mission_id not in service(request).active:
            return await _start(request, rec, resume=True)
        await service(request).command(mission_id, "resume")
        return await asyncio.to_thread(get_mission, request, mission_id)

    @r.post("/missions/{mission_id}/abort", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def abort_mission(request: Request, mission_id: str) -> MissionOut:
        """Every vehicle returns home (RTL), pump off."""
        await asyncio.to_thread(mission_record, request, mission_id)
        await service(request).command(mission_id, "abort")
        return await asyncio.to_thread(get_mission, request, mission_id)

    @r.post("/missions/{mission_id}/finish", status_code=202,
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

    @r.post("/missions/{mission_id}/vehicles/{index}/rtl", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def rtl_vehicle(request: Request, mission_id: str, index: int) -> MissionOut:
        """One vehicle home; its breakpoint is recorded for a resume."""
        await asyncio.to_thread(mission_record, request, mission_id)
        await service(request).command(mission_id, "rtl", index)
        return await asyncio.to_thread(get_mission, request, mission_id)

    @r.post("/missions/{mission_id}/vehicles/{index}/resume", status_code=202,
            dependencies=[require("operate")], tags=["missions"])  # fmt: skip
    async def resume_vehicle(request: Request, mission_id: str, index: int) -> MissionOut:
        """A lost vehicle heard again is streamed again; a landed one with an open
        breakpoint (refilled) flies the rest of its share."""
        await asyncio.to_thread(mission_record, request, mission_id)
        await service(request).command(mission_id, "resume_vehicle", index)
        return await asyncio.to_thread(get_mission, request, mission_id)

    @r.get("/missions/{mission_id}/events", dependencies=[require("read")], tags=["missions"])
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

    # -- coverage ------------------------------------------------------------------------------

    def _coverage(request: Request, mission_id: str) -> tuple[LiveCoverage | None, MissionRecord]:
        rec = mission_record(request, mission_id)
        am = service(request).active.get(mission_id)
        if am is not None:
            return am.coverage, rec
        snap = store(request).latest_coverage(mission_id)
        if snap is None or snap.raster is None:
            return None, rec
        return LiveCoverage.restore(snap.raster), rec

    def _frame(request: Request, rec: MissionRecord) -> LocalFrame:
        am = service(request).active.get(rec.id)
        if am is not None:
            return LocalFrame(am.plan.origin.lon, am.plan.origin.lat)
        _, plan = plan_record(request, rec.plan_id)
        return LocalFrame(plan.origin.lon, plan.origin.lat)

    @r.get("/missions/{mission_id}/coverage", dependencies=[require("read")],
           tags=["coverage"])  # fmt: skip
    def mission_coverage(request: Request, mission_id: str) -> dict[str, Any]:
        """Live figures: sprayed, missed and over-sprayed m² and %, deviation, time."""
        cov, _ = _coverage(request, mission_id)
        if cov is None:
            raise HTTPException(404, f"mission {mission_id!r} has no coverage yet")
        return jsonable(cov.figures().to_dict())

    @r.get("/missions/{mission_id}/coverage.geojson", dependencies=[require("read")],
           tags=["coverage"])  # fmt: skip
    def mission_coverage_geojson(request: Request, mission_id: str) -> dict[str, Any]:
        cov, rec = _coverage(request, mission_id)
        if cov is None:
            raise HTTPException(404, f"mission {mission_id!r} has no coverage yet")
        return jsonable(coverage_geojson(cov, _frame(request, rec)))

    @r.get("/missions/{mission_id}/coverage.png", dependencies=[require("read")],
           tags=["coverage"], response_class=Response)  # fmt: skip
    def mission_coverage_png(request: Request, mission_id: str) -> Response:
        """The as-applied raster, north up; its lon/lat bounds in ``X-Bounds`` (W,S,E,N)."""
        cov, rec = _coverage(request, mission_id)
        if cov is None:
            raise HTTPException(404, f"mission {mission_id!r} has no coverage yet")
        bounds = coverage_png_bounds(cov, _frame(request, rec))["bounds"]
        return Response(coverage_png(cov), media_type="image/png",
                        headers={"X-Bounds": ",".join(f"{b:.8f}" for b in bounds)})  # fmt: skip

    @r.get("/missions/{mission_id}/dose.png", dependencies=[require("read")],
           tags=["coverage"], response_class=Response)  # fmt: skip
    def mission_dose_png(request: Request, mission_id: str) -> Response:
        """The as-applied dose against the plan's target rate (or the median dose without
        one), classes in ``X-Dose-Classes``; lon/lat bounds in ``X-Bounds`` (W,S,E,N)."""
        cov, rec = _coverage(request, mission_id)
        if cov is None:
            raise HTTPException(404, f"mission {mission_id!r} has no coverage yet")
        bounds = coverage_png_bounds(cov, _frame(request, rec))["bounds"]
        return Response(dose_png(cov), media_type="image/png",
                        headers={"X-Bounds": ",".join(f"{b:.8f}" for b in bounds),
                                 "X-Dose-Classes": ";".join(DOSE_CLASSES)})  # fmt: skip

    @r.get("/missions/{mission_id}/report", dependencies=[require("read")], tags=["coverage"])
    def mission_report(request: Request, mission_id: str) -> dict[str, Any]:
        """The paper's table for the flight, beside the plan's prediction and the paper."""
        rec = mission_record(request, mission_id)
        am = service(request).active.get(mission_id)
        report = service(request).report(am) if am is not None else rec.report
        if report is None:
            raise HTTPException(404, f"mission {mission_id!r} has no report yet")
        return jsonable({
            "mission_id": mission_id,
            "state": am.state if am is not None else rec.state,
            "final": am is None,
            **report,
            "paper": {"max_deviation_m": 0.12, "over_sprayed_pct": 0.31,
                      "missed_pct": 0.34, "operation_time_s": 239.0},
        })  # fmt: skip

    # -- vehicles and telemetry ----------------------------------------------------------------

    @r.get("/vehicles", dependencies=[require("read")], tags=["vehicles"])
    def vehicles(request: Request) -> list[dict[str, Any]]:
        svc = service(request)
        busy = svc.busy_vehicles()
        return [{**v, "mission": busy.get(v["id"])} for v in svc.pool.states()]

    @r.post("/vehicles/{vehicle_id}/tank", dependencies=[require("create")], tags=["vehicles"])
    async def fill_tank(request: Request, vehicle_id: str, body: TankFill) -> dict[str, Any]:
        """The vehicle's tank holds ``fill_l`` litres now (filled or refilled on the ground):
        its estimate starts from here (a level the vehicle reports still wins)."""
        svc = service(request)
        if vehicle_id not in svc.pool.specs:
            raise HTTPException(404, {"detail": f"vehicle {vehicle_id!r} is not configured "
                                      f"(known: {sorted(svc.pool.specs)})",
                                      "location": "vehicle_id"})  # fmt: skip
        try:
            v = await svc.set_tank(vehicle_id, body.fill_l)
        except ServiceError as e:
            if e.status == 422:
                raise HTTPException(422, {"detail": e.message, "location": "fill_l"}) from None
            raise
        return {**v, "mission": svc.busy_vehicles().get(vehicle_id)}

    @r.get("/config", dependencies=[require("read")], tags=["system"])
    def client_config() -> dict[str, Any]:
        """What the dashboard needs to know: the map tile URL (None: a metric grid), rates."""
        return {"tile_url": settings.tile_url, "ws_rate_hz": settings.ws_rate_hz,
                "time_scale": settings.time_scale}  # fmt: skip

    @r.websocket("/ws/telemetry")
    async def telemetry(ws: WebSocket) -> None:
        """Per-vehicle frames at ≤ 10 Hz and mission events. Send ``{"api_key": "..."}`` as
        the first message (keys never go in URLs, which end up in logs)."""
        await ws.accept()
        try:
            if settings.auth_required:
                first = await asyncio.wait_for(ws.receive_json(), 5.0)
                key = first.get("api_key") if isinstance(first, dict) else None
                check(settings, key, "read")
        except (TimeoutError, HTTPException, ValueError, KeyError) as e:
            reason = e.detail if isinstance(e, HTTPException) else "send {api_key} first"
            await ws.close(code=4401, reason=str(reason)[:120])
            return
        except Exception:
            return
        svc: MissionService = ws.app.state.service
        q = svc.feed.subscribe()
        try:
            await ws.send_json({"type": "hello", "vehicles": svc.pool.states()})
            while True:
                msg = await q.get()
                await ws.send_json(jsonable(msg))
        except Exception:
            pass
        finally:
            svc.feed.unsubscribe(q)
            with contextlib.suppress(Exception):
                await ws.close()

    app.include_router(r)

    # -- health and metrics --------------------------------------------------------------------

    @app.get("/health", tags=["system"])
    def health(request: Request) -> dict[str, Any]:
        svc = service(request)
        try:
            store(request).count_fields()
            db = "ok"
        except Exception as e:
            db = f"error: {type(e).__name__}"
        return {
            "status": "ok" if db == "ok" else "degraded",
            "db": db,
            "vehicles_configured": len(svc.pool.specs),
            "vehicles_connected": sum(svc.pool.connected.values()),
            "missions_flying": len(svc.active),
            "uptime_s": round(time.monotonic() - svc.started, 1),
        }

    @app.get("/metrics", tags=["system"], response_class=PlainTextResponse)
    def metrics(request: Request) -> PlainTextResponse:
        """Prometheus text format."""
        svc = service(request)
        t0, n0, rate = svc._msg_rate
        now, n = time.monotonic(), svc.pool.messages_received()
        if now - t0 >= 1.0:
            rate = (n - n0) / (now - t0)
            svc._msg_rate = (now, n, rate)
        lines = [
            "# HELP gcs_vehicles_connected Vehicles heard within 5 s.",
            "# TYPE gcs_vehicles_connected gauge",
            f"gcs_vehicles_connected {sum(svc.pool.connected.values())}",
            "# HELP gcs_vehicles_configured Vehicles in the settings.",
            "# TYPE gcs_vehicles_configured gauge",
            f"gcs_vehicles_configured {len(svc.pool.specs)}",
            "# HELP gcs_mavlink_messages_total MAVLink messages received (pymavlink links).",
            "# TYPE gcs_mavlink_messages_total counter",
            f"gcs_mavlink_messages_total {n}",
            "# HELP gcs_mavlink_messages_per_second Receive rate over the last scrape interval.",
            "# TYPE gcs_mavlink_messages_per_second gauge",
            f"gcs_mavlink_messages_per_second {rate:.1f}",
            "# HELP gcs_missions_flying Missions flown by this process.",
            "# TYPE gcs_missions_flying gauge",
            f"gcs_missions_flying {len(svc.active)}",
            "# HELP gcs_ws_clients WebSocket telemetry clients.",
            "# TYPE gcs_ws_clients gauge",
            f"gcs_ws_clients {len(svc.feed.clients)}",
            "# HELP gcs_stream_lateness_ms Setpoint tick lateness per flying mission.",
            "# TYPE gcs_stream_lateness_ms gauge",
        ]
        for mid, am in svc.active.items():
            st = am.runtime.stats.summary()
            for q in ("p50", "p99", "max"):
                lines.append(
                    f'gcs_stream_lateness_ms{{mission="{mid}",q="{q}"}} {st[f"late_{q}_ms"]:.3f}'
                )
        return PlainTextResponse("\n".join(lines) + "\n", media_type="text/plain; version=0.0.4")

    if (WEB_DIR / "index.html").exists():
        app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    else:

        @app.get("/", include_in_schema=False)
        def root() -> dict[str, str]:
            return {"service": "agrifleet GCS", "api": API, "docs": "/docs"}

    return app
