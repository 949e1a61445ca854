"""Fields and their obstacles: ``/api/v1/fields``.

A field arrives as GeoJSON (Polygon, MultiPolygon, Feature; holes are no-spray zones), as
local metres with an origin, or as a KML/KMZ document; the field parser
(:func:`gcs.planning.field_spec.field_from_spec`) checks it and names the offending place, and
what is stored is its spec, its GeoJSON and its obstacles. An obstacle added later is checked
by rebuilding the field with it, so its errors name the place in its own body.
"""

from __future__ import annotations

import asyncio
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import Response

from gcs.api.auth import require
from gcs.api.deps import API, INT32_MAX, field_record, settings, store
from gcs.api.errors import field_error
from gcs.api.schemas import FieldList, FieldOut, ObstacleOut, jsonable
from gcs.api.views import field_out, rebuild_field
from gcs.planning.field import FieldError
from gcs.planning.field_spec import field_from_spec
from gcs.planning.kml import field_from_kml, kml_to_geojson

router = APIRouter(prefix=API)


def create_field_from(request: Request, doc: Any) -> FieldOut:
    """Store the field ``doc`` describes (checked by the field parser, 422 naming where)."""
    try:
        fld = field_from_spec(doc, max_area_m2=settings(request).max_field_area_m2)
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


@router.post("/fields", status_code=201, dependencies=[require("create")], tags=["fields"])
def create_field(request: Request, body: dict[str, Any]) -> FieldOut:
    """A field from GeoJSON (Polygon, MultiPolygon, Feature; holes = no-spray zones) or
    local metres with an origin; optional ``obstacles``."""
    return create_field_from(request, body)


@router.post("/fields/kml", status_code=201, dependencies=[require("create")], tags=["fields"])
async def import_kml(request: Request, name: str | None = None) -> FieldOut:
    """A field boundary from a KML or KMZ document (the raw request body)."""
    raw = await request.body()
    max_area = settings(request).max_field_area_m2

    def parse() -> dict[str, Any]:  # off the loop: a document may be megabytes
        try:
            doc = kml_to_geojson(raw)
            # Geometry errors named at their KML place (Placemark 2: innerBoundaryIs 1).
            field_from_kml(raw, max_area_m2=max_area)
        except FieldError as e:
            raise field_error(e) from None
        return doc

    doc = await asyncio.to_thread(parse)
    if name:
        doc.setdefault("properties", {})["name"] = name
    return await asyncio.to_thread(create_field_from, request, doc)


@router.get("/fields", dependencies=[require("read")], tags=["fields"])
def list_fields(
    request: Request,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=INT32_MAX)] = 0,
) -> FieldList:
    st = store(request)
    items = [field_out(f) for f in st.list_fields(limit=limit, offset=offset)]
    return FieldList(items=items, total=st.count_fields())


@router.get("/fields/{field_id}", dependencies=[require("read")], tags=["fields"])
def get_field(request: Request, field_id: str) -> FieldOut:
    return field_out(field_record(request, field_id))


@router.delete(
    "/fields/{field_id}", status_code=204, dependencies=[require("operate")], tags=["fields"]
)
def delete_field(request: Request, field_id: str) -> Response:
    if not store(request).delete_field(field_id):
        raise HTTPException(404, f"field {field_id!r} not found")
    return Response(status_code=204)


@router.post(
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


@router.delete(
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
