"""What every router shares: the URL prefix; the settings, store and mission service on
``app.state`` (put there by :func:`gcs.api.app.create_app` and its lifespan); the stored
records a route needs, or a 404.

The routers reach these through the request or the WebSocket (never by importing
:mod:`gcs.api.app`), so the app object is all they depend on; who may call a route is
:func:`gcs.api.auth.require`.
"""

from __future__ import annotations

from fastapi import HTTPException, Request
from starlette.requests import HTTPConnection

from gcs.config import Settings
from gcs.mission.service import MissionService
from gcs.planning.plan import Plan
from gcs.store import FieldRecord, MissionRecord, PlanRecord, Store

API = "/api/v1"
INT32_MAX = 2**31 - 1  # offsets and ids past this overflow the database's integers


def settings(conn: HTTPConnection) -> Settings:
    """The settings the app was made with."""
    return conn.app.state.settings


def store(conn: HTTPConnection) -> Store:
    """The app's store (opened by its lifespan)."""
    return conn.app.state.store


def service(conn: HTTPConnection) -> MissionService:
    """The app's mission service (started by its lifespan)."""
    return conn.app.state.service


def field_record(request: Request, field_id: str, location: str | None = None) -> FieldRecord:
    """The stored field, or 404 (naming ``location`` in the body when the id came in it)."""
    rec = store(request).get_field(field_id)
    if rec is None:
        detail = f"field {field_id!r} not found"
        raise HTTPException(404, detail if location is None else
                            {"detail": detail, "location": location})  # fmt: skip
    return rec


def plan_record(request: Request, plan_id: str) -> tuple[PlanRecord, Plan]:
    """The stored plan and the plan it holds, or 404."""
    rec = store(request).get_plan(plan_id)
    if rec is None:
        raise HTTPException(404, f"plan {plan_id!r} not found")
    return rec, Plan.model_validate(rec.body)


def mission_record(request: Request, mission_id: str) -> MissionRecord:
    """The stored mission, or 404."""
    rec = store(request).get_mission(mission_id)
    if rec is None:
        raise HTTPException(404, f"mission {mission_id!r} not found")
    return rec
