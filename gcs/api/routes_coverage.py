"""What a mission sprayed: ``/api/v1/missions/{id}/coverage``, its images and its report.

Coverage is the flying mission's live raster (:class:`gcs.coverage.live.LiveCoverage`), or
the store's last snapshot once it has ended; a mission with neither is a 404. The rasters
are mapped to lon/lat through the plan's local frame; the PNGs are north up with their
bounds in ``X-Bounds`` (W,S,E,N). The report is the paper's table for the flight, beside
the plan's prediction and the paper's own figures.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response

from gcs.api.auth import require
from gcs.api.deps import API, mission_record, plan_record, service, store
from gcs.api.schemas import jsonable
from gcs.coverage.export import (
    DOSE_CLASSES,
    coverage_geojson,
    coverage_png,
    coverage_png_bounds,
    dose_png,
)
from gcs.coverage.live import LiveCoverage
from gcs.geo import LocalFrame
from gcs.store import MissionRecord

router = APIRouter(prefix=API)


def _coverage(request: Request, mission_id: str) -> tuple[LiveCoverage, MissionRecord]:
    """The mission's coverage (live while it flies, else its last snapshot) and record; 404
    for an unknown mission or one with no coverage yet."""
    rec = mission_record(request, mission_id)
    am = service(request).active.get(mission_id)
    if am is not None:
        return am.coverage, rec
    snap = store(request).latest_coverage(mission_id)
    if snap is None or snap.raster is None:
        raise HTTPException(404, f"mission {mission_id!r} has no coverage yet")
    return LiveCoverage.restore(snap.raster), rec


def _frame(request: Request, rec: MissionRecord) -> LocalFrame:
    """The local frame of the mission's plan (its origin), for lon/lat output."""
    am = service(request).active.get(rec.id)
    if am is not None:
        return LocalFrame(am.plan.origin.lon, am.plan.origin.lat)
    _, plan = plan_record(request, rec.plan_id)
    return LocalFrame(plan.origin.lon, plan.origin.lat)


@router.get("/missions/{mission_id}/coverage", dependencies=[require("read")],
            tags=["coverage"])  # fmt: skip
def mission_coverage(request: Request, mission_id: str) -> dict[str, Any]:
    """Live figures: sprayed, missed and over-sprayed m² and %, deviation, time."""
    cov, _ = _coverage(request, mission_id)
    return jsonable(cov.figures().to_dict())


@router.get("/missions/{mission_id}/coverage.geojson", dependencies=[require("read")],
            tags=["coverage"])  # fmt: skip
def mission_coverage_geojson(request: Request, mission_id: str) -> dict[str, Any]:
    cov, rec = _coverage(request, mission_id)
    return jsonable(coverage_geojson(cov, _frame(request, rec)))


@router.get("/missions/{mission_id}/coverage.png", dependencies=[require("read")],
            tags=["coverage"], response_class=Response)  # fmt: skip
def mission_coverage_png(request: Request, mission_id: str) -> Response:
    """The as-applied raster, north up; its lon/lat bounds in ``X-Bounds`` (W,S,E,N)."""
    cov, rec = _coverage(request, mission_id)
    bounds = coverage_png_bounds(cov, _frame(request, rec))["bounds"]
    return Response(coverage_png(cov), media_type="image/png",
                    headers={"X-Bounds": ",".join(f"{b:.8f}" for b in bounds)})  # fmt: skip


@router.get("/missions/{mission_id}/dose.png", dependencies=[require("read")],
            tags=["coverage"], response_class=Response)  # fmt: skip
def mission_dose_png(request: Request, mission_id: str) -> Response:
    """The as-applied dose against the plan's target rate (or the median dose without
    one), classes in ``X-Dose-Classes``; lon/lat bounds in ``X-Bounds`` (W,S,E,N)."""
    cov, rec = _coverage(request, mission_id)
    bounds = coverage_png_bounds(cov, _frame(request, rec))["bounds"]
    return Response(dose_png(cov), media_type="image/png",
                    headers={"X-Bounds": ",".join(f"{b:.8f}" for b in bounds),
                             "X-Dose-Classes": ";".join(DOSE_CLASSES)})  # fmt: skip


@router.get("/missions/{mission_id}/report", dependencies=[require("read")], tags=["coverage"])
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
