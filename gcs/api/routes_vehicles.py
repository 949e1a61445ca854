"""The configured vehicles and their tanks: ``/api/v1/vehicles``.

The vehicles are the service's (``GCS_VEHICLES``), each with its link state and the mission
flying it, if any. A tank fill given on the ground is where the vehicle's estimate of its
tank starts; a level the vehicle reports itself still wins.
"""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException, Request

from gcs.api.auth import require
from gcs.api.deps import API, service
from gcs.api.schemas import TankFill
from gcs.mission.service import ServiceError

router = APIRouter(prefix=API)


@router.get("/vehicles", dependencies=[require("read")], tags=["vehicles"])
def vehicles(request: Request) -> list[dict[str, Any]]:
    svc = service(request)
    busy = svc.busy_vehicles()
    return [{**v, "mission": busy.get(v["id"])} for v in svc.pool.states()]


@router.post("/vehicles/{vehicle_id}/tank", dependencies=[require("create")], tags=["vehicles"])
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
