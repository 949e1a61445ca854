"""Request and response models of the API (pydantic; they are the OpenAPI schema).

Geometry is GeoJSON in WGS84 (lon, lat); altitudes are metres above home. Field bodies are
free-form JSON objects on purpose: the field parser (:func:`gcs.planning.field.field_from_spec`)
validates them and names the offending location (``geometry.coordinates[0][3]``), which a
static schema could not do for rings and self-intersections.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from gcs.planning.plan import ApfParams, PlanParams


def jsonable(obj: Any) -> Any:
    """Non-finite floats → None, tuples → lists (JSON has no NaN; PostgreSQL refuses it)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    return obj


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Problem(BaseModel):
    """Every 4xx: what is wrong, and where in the request when it is about the body."""

    detail: str | list[Any]
    location: str | None = None


class Origin(BaseModel):
    lon: float
    lat: float


class ObstacleOut(BaseModel):
    id: str
    kind: str
    spec: dict[str, Any]


class FieldOut(BaseModel):
    id: str
    name: str
    created_utc: str
    origin: Origin
    area_m2: float
    sprayable_area_m2: float
    geojson: dict[str, Any] = Field(description="GeoJSON Feature (lon/lat) with properties")
    obstacles: list[ObstacleOut]


class FieldList(BaseModel):
    items: list[FieldOut]
    total: int


class ApiApfParams(ApfParams):
    """APF gains as a request may give them: finite (``ApfParams`` alone lets ``Infinity``
    through, and the planner then fails with an index error)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ApiPlanParams(PlanParams):
    """Plan parameters as a request may give them: :class:`PlanParams` with floors and caps
    that keep one request's planning bounded (a spray speed or an acceleration near zero, or a
    tiny time step, make the planner run for minutes or exhaust memory)."""

    speed: float = Field(5.0, ge=0.5, le=20, description="spray (lane) speed [m/s]")
    max_speed: float | None = Field(
        None, ge=0.5, le=25, description="v_max for catching up after a detour; default 1.2 × speed"
    )
    max_accel: float = Field(2.0, ge=0.5, le=10, description="a_max [m/s²]")
    lane_heading_deg: float | None = Field(
        None,
        ge=-360,
        le=360,
        description="lane direction, degrees from east CCW; default: longest edge",
    )
    headland: float = Field(0.0, ge=0, le=1000, description="inset of lanes from the boundary [m]")
    spray_off_buffer: float = Field(
        0.5, ge=0, le=100, description="pump off this far beyond obstacle and hole footprints [m]"
    )
    spray_track_tolerance: float | None = Field(
        None,
        gt=0,
        le=20,
        description="pump off beyond this cross-track error [m]; default r/2",
    )
    min_spray_on: float = Field(0.5, ge=0, le=600, description="shortest pump-on interval [s]")
    dt: float = Field(0.1, ge=0.02, le=1.0, description="sample step of the trajectories [s]")
    apf: ApiApfParams = Field(default_factory=ApiApfParams)


class PlanCreate(Strict):
    field_id: str = Field(min_length=1, max_length=64)
    params: ApiPlanParams = Field(default_factory=ApiPlanParams)


class DroneOut(BaseModel):
    index: int
    role: str
    path: dict[str, Any] = Field(description="GeoJSON LineString of the whole flight")
    spray: dict[str, Any] = Field(description="GeoJSON MultiLineString of the pump-on parts")
    spray_segments: list[tuple[float, float]] = Field(description="[t_on, t_off] seconds")
    duration_s: float


class PlanOut(BaseModel):
    id: str
    field_id: str
    created_utc: str
    params: dict[str, Any]
    metrics: dict[str, Any]
    drones: list[DroneOut]


class MissionCreate(Strict):
    plan_id: str = Field(min_length=1, max_length=64)
    vehicle_ids: list[str] = Field(min_length=1, max_length=50)
    control: Literal["trajectory", "smc"] = "trajectory"
    hold_for_refill: bool = False
    wind_limit_m_s: float | None = Field(
        6.0,
        gt=0,
        le=30,
        description="no start and spraying paused above this wind [m/s] (the vehicles' "
        "estimates, or wind_m_s); null: no limit",
    )
    wind_m_s: float | None = Field(
        None, ge=0, le=60, description="wind measured on the field [m/s], if known"
    )
    wind_from_deg: float | None = Field(
        None,
        ge=0,
        lt=360,
        description="its direction: degrees clockwise from north it blows "
        "from (sensitive edges' buffers follow it where the vehicles give no estimate)",
    )
    refly_target_missed_pct: float | None = Field(
        None,
        ge=0,
        le=100,
        description="after the main passes, re-fly what the as-applied map shows missed until "
        "missed ≤ this share [%] (gcs.planning.gaps); null: no re-fly",
    )
    refly_max_rounds: int = Field(2, ge=1, le=10, description="re-fly rounds at most")
    refly_min_area_m2: float = Field(
        1.0, gt=0, le=10_000, description="missed regions smaller than this are left [m²]"
    )
    tank_fill_l: float | list[float | None] | dict[str, float] | None = Field(
        None,
        description="litres in each tank at the start (vehicles that report no tank level, as "
        "PX4: the service estimates it from the pump it commands): one for all, a list in "
        "vehicle_ids order (null: none given), or vehicle id → litres; stored as a list. "
        "At most the plan's tank_capacity_l. null: what each vehicle's estimate holds, else "
        "the plan's tank_capacity_l",
    )

    @field_validator("tank_fill_l", mode="before")
    @classmethod
    def _fill_shape(cls, v: Any) -> Any:
        """The shape only (the values, against the plan, are the route's to check, so that
        the error names the element): a number, a list of numbers or nulls, an object."""

        def number(x: Any) -> bool:
            return isinstance(x, int | float) and not isinstance(x, bool)

        ok = (
            v is None
            or number(v)
            or (isinstance(v, list) and all(x is None or number(x) for x in v))
            or (isinstance(v, dict) and all(number(x) for x in v.values()))
        )
        if not ok:
            raise ValueError(
                "a number of litres, a list of them in vehicle_ids order (null: none given), "
                "or an object vehicle id → litres"
            )
        return v


class TankFill(Strict):
    """A vehicle's tank holds this now (filled or refilled on the ground)."""

    fill_l: float = Field(
        ge=0, le=100, allow_inf_nan=False, description="litres in the tank now [l]"
    )


class MissionVehicleOut(BaseModel):
    index: int
    vehicle_id: str
    phase: str
    lost: bool


class MissionOut(BaseModel):
    id: str
    plan_id: str
    state: str
    created_utc: str
    started_utc: str | None
    ended_utc: str | None
    vehicle_ids: list[str]
    config: dict[str, Any]
    vehicles: list[MissionVehicleOut]
    breakpoints: list[Any]
    flying: bool = Field(description="flown by this process right now")
    tlog_path: str | None
    sorties: list[dict[str, Any]] | None = Field(
        None,
        description="per vehicle, the sorties its start planned for the tank aboard (split "
        "where the tank cannot spray its share: where each breaks off to refill); null "
        "before the preflight passed",
    )
    left: dict[str, Any] | None = Field(
        None,
        description="what the mission leaves unsprayed (missed m² and %, the breakpoints "
        "left unflown); null while nothing is",
    )


class EventOut(BaseModel):
    id: int
    mission_id: str | None
    vehicle: int | None
    utc: str
    kind: str
    text: str


class EventPage(BaseModel):
    items: list[EventOut]
    next: int | None = Field(description="pass as ?after= for the next page; null at the end")


class VehicleOut(BaseModel):
    model_config = ConfigDict(extra="allow")
    id: str
    connected: bool
