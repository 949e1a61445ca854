"""The plan document: what `gcs plan` writes and every later stage reads.

One pydantic model, serialised as JSON (its JSON Schema is exported by ``gcs plan --schema``).
Samples are stored column-wise (one array per quantity) so a 20-minute, 5-drone plan stays a
few megabytes. Local ENU metres about ``origin`` (x east, y north, z up relative to home),
yaw in ENU radians (0 = east, counter-clockwise), and lon/lat degrees for the same samples.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from gcs.planning.trajectory import Trajectory

PLAN_VERSION = 1


class Origin(BaseModel):
    """WGS84 origin of the local ENU frame (the field's reference point, also home)."""

    lon: float = Field(ge=-180, le=180)
    lat: float = Field(ge=-90, le=90)


class ApfParams(BaseModel):
    """Gains of the improved APF (see gcs.planning.apf for the equations).

    Why these defaults: ``clearance`` 1.2 m is an X9-class sprayer's half-span (~0.75 m) plus
    what the autopilot may stray from its track in gusts; ``rho0`` 2 m shapes the deflection
    only: safety near obstacles comes from the braking envelope, which is what the paper's
    ρ0 = 0.5 m (far below the stopping distance at spray speed, v²/2a ≈ 8 m) cannot give by
    itself; a larger ρ0 leaves more unsprayed ground round every obstacle. ``separation`` 1.5 m
    is below the 3 m slot spacing of a 1.5 m spray radius; ``a1`` 2/s pulls a drone back onto
    its lane in about a second.
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    a1: float = Field(2.0, gt=0, description="attraction gain inside R_p [1/s]")
    a2: float = Field(1.2, gt=0, description="attraction gain outside R_p [1/s]")
    formation_radius: float = Field(15.0, gt=0, description="R_p: attraction switch radius [m]")
    b: float = Field(1.0, gt=0, description="repulsion gain [m/s]")
    rho0: float = Field(2.0, gt=0, description="repulsive field radius beyond the surface [m]")
    mu: float = Field(1.5, ge=0, description="loop-force gain (0 disables it)")
    loop_floor: float = Field(
        0.2, ge=0, description="loop force never below this × |F_pt| inside the zone"
    )
    clearance: float = Field(
        1.2, ge=0, description="drone half-span + safety added to every obstacle [m]"
    )
    separation: float = Field(1.5, gt=0, description="minimum distance between drones [m]")
    separation_rho: float = Field(1.5, gt=0, description="inter-drone repulsion reach [m]")
    b_sep: float = Field(3.0, ge=0, description="inter-drone repulsion gain [m/s]")
    formation_mass: float = Field(1.0, gt=0, description="m_p in v = F/m_p·δ (scales gains)")
    bypass_radius: float = Field(
        4.0,
        ge=0,
        description="a drone whose lane an obstacle blocks, and the formation with it, goes "
        "round it no faster than it can turn on this radius (0: no limit) [m]",
    )

    @field_validator("bypass_radius")
    @classmethod
    def _bypass_radius_is_off_or_flyable(cls, v: float) -> float:
        if 0 < v < 1.0:
            raise ValueError(
                f"bypass_radius {v:g} m: 0 (no limit) or at least 1 m; a smaller one slows the "
                "formation to a crawl by every obstacle"
            )
        return v


class PlanParams(BaseModel):
    """Fleet, spray and planner parameters a plan was made with."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    drones: int = Field(5, ge=1, le=50)
    spray_radius: float = Field(1.5, gt=0, le=20, description="spray radius at spray height [m]")
    spray_height: float = Field(3.0, gt=0, le=50, description="height above home [m]")
    speed: float = Field(5.0, gt=0, le=20, description="spray (lane) speed [m/s]")
    max_speed: float | None = Field(
        None, gt=0, le=25, description="v_max for catching up after a detour; default 1.2 × speed"
    )
    max_accel: float = Field(2.0, gt=0, le=10, description="a_max [m/s²]")
    lane_heading_deg: float | None = Field(
        None, description="lane direction, degrees from east CCW; default: longest edge"
    )
    headland: float = Field(0.0, ge=0, description="inset of lanes from the boundary [m]")
    swath_overlap_m: float = Field(
        0.0,
        ge=0,
        le=5,
        description="least overlap of neighbouring swaths [m]; the outer swaths hang half of "
        "it past the field's edges and the lines are spaced evenly across the field (the "
        "remainder over whole swaths spread over every boundary): a cross-track error below "
        "it leaves no sliver unsprayed, at the price of the overlap sprayed twice. 0: lines "
        "one swath apart, the last band flush with the far edge",
    )
    spray_off_buffer: float = Field(
        0.5, ge=0, description="pump off this far beyond obstacle and hole footprints [m]"
    )
    spray_track_tolerance: float | None = Field(
        None,
        gt=0,
        description="pump off beyond this cross-track error [m]; default r/2",
    )
    min_spray_on: float = Field(0.5, ge=0, description="shortest pump-on interval [s]")
    fill_gaps: bool = Field(
        False, description="pump on off-lane where it sprays ground no other pass covers"
    )
    refly_gaps: bool = Field(
        False,
        description="after the main passes, fly straight legs over what they left unsprayed "
        "(less missed area, more time; see gcs.planning.refly)",
    )
    application_rate_l_ha: float | None = Field(
        None,
        gt=0,
        le=1000,
        description="target dose [l/ha]: the pump is scaled with ground speed to hold it "
        "(gcs.planning.dose); None: the pump runs at full flow",
    )
    pump_flow_min_l_min: float = Field(
        0.3, ge=0, le=100, description="lowest flow at which the nozzles still atomise [l/min]"
    )
    pump_flow_max_l_min: float = Field(
        3.3, gt=0, le=100, description="the pump's flow at full command [l/min]"
    )
    pump_min_speed: float = Field(
        1.0, ge=0, le=20, description="pump off below this ground speed [m/s] (dose control only)"
    )
    tank_capacity_l: float | None = Field(
        None,
        gt=0,
        le=100,
        description="plan sorties within this spray tank [l] (gcs.planning.sorties); None: "
        "no tank limit",
    )
    tank_reserve_l: float = Field(0.2, ge=0, le=100, description="liquid kept in the tank [l]")
    battery_capacity_wh: float | None = Field(
        None, gt=0, le=100_000, description="plan sorties within this battery [Wh]; None: no limit"
    )
    battery_reserve_pct: float = Field(
        30.0, ge=0, lt=100, description="battery share kept for the unforeseen [%]"
    )
    refill_s: float = Field(
        120.0, ge=0, le=3600, description="time on the ground to refill and swap batteries [s]"
    )
    wind_from_deg: float | None = Field(
        None,
        ge=0,
        lt=360,
        description="the wind expected, degrees clockwise from north it blows from: only the "
        "sensitive edges it blows toward get their buffer (gcs.planning.drift); None: all",
    )
    dt: float = Field(0.1, gt=0, le=1.0, description="sample step of the trajectories [s]")
    apf_preset: Literal["default", "paper"] = "default"
    apf: ApfParams = Field(default_factory=ApfParams)

    @property
    def swath(self) -> float:
        """Swath width: twice the spray radius at spray height (DESIGN §4)."""
        return 2.0 * self.spray_radius

    @property
    def v_max(self) -> float:
        return self.max_speed if self.max_speed is not None else 1.2 * self.speed


class Samples(BaseModel):
    """Column-wise samples of one drone's trajectory."""

    t: list[float]
    x: list[float]
    y: list[float]
    z: list[float]
    vx: list[float]
    vy: list[float]
    vz: list[float]
    ax: list[float]
    ay: list[float]
    az: list[float]
    yaw: list[float]
    spray: list[bool]
    lon: list[float]
    lat: list[float]


class DronePlan(BaseModel):
    """One drone's share of the plan."""

    index: int
    role: Literal["leader", "follower"]
    offset: tuple[float, float] = Field(
        description="slot in the lane frame (forward along +x' of the lanes, left) [m]; it "
        "does not turn with the direction of travel (see gcs.planning.formation)"
    )
    samples: Samples
    spray_segments: list[tuple[float, float]] = Field(
        description="(t_on, t_off) intervals with the pump on [s]"
    )
    sortie_breaks: list[float] = Field(
        default_factory=list,
        description="planned breakpoints [s]: the drone flies home to refill at each and "
        "resumes from it (gcs.planning.sorties)",
    )

    def trajectory(self) -> Trajectory:
        """The samples as numpy arrays."""
        s = self.samples
        return Trajectory(
            t=np.asarray(s.t, dtype=float),
            position=np.column_stack([s.x, s.y, s.z]).astype(float),
            velocity=np.column_stack([s.vx, s.vy, s.vz]).astype(float),
            acceleration=np.column_stack([s.ax, s.ay, s.az]).astype(float),
            yaw=np.asarray(s.yaw, dtype=float),
            spray=np.asarray(s.spray, dtype=bool),
        )


class Lane(BaseModel):
    """One band of the formation: the leader's line from ``start`` to ``end`` (ENU m)."""

    index: int
    cell: int
    start: tuple[float, float]
    end: tuple[float, float]


class PlanMetrics(BaseModel):
    """Figures of the plan itself (what flying it perfectly would give)."""

    path_length_m: list[float]
    max_curvature_per_m: float
    total_heading_change_rad: float
    min_obstacle_clearance_m: float | None = Field(description="None: no obstacles")
    min_separation_m: float | None = Field(description="None: a single drone")
    spray_phase_time_s: float
    predicted_operation_time_s: float = Field(
        description="take-off to the last landing, refill stops included [s]"
    )
    refill_stops: int = Field(0, description="planned breaks to refill, all drones")
    predicted_missed_pct: float | None = Field(
        None, description="sprayable area no pass covers, % (see plan_metrics.predict_coverage)"
    )
    predicted_over_sprayed_pct: float | None = Field(
        None, description="sprayable area two or more passes cover, %"
    )
    sprayable_area_m2: float
    headland_area_m2: float
    lane_count: int
    cell_count: int
    turn_count: int
    planning_time_s: float


class SensitiveEdge(BaseModel):
    """A field's edge drift must not cross, as the runtime needs it (ENU metres)."""

    name: str = ""
    buffer_m: float
    line: list[tuple[float, float]]
    normals: list[tuple[float, float]] = Field(
        description="outward unit normal of each segment (gcs.planning.drift)"
    )


class Plan(BaseModel):
    """A complete plan for one field and one fleet."""

    version: int = PLAN_VERSION
    created_utc: str = Field(default_factory=lambda: datetime.now(UTC).isoformat())
    field_name: str = ""
    origin: Origin
    boundary: dict = Field(description="the field as a GeoJSON Polygon/MultiPolygon (lon/lat)")
    params: PlanParams
    lanes: list[Lane]
    drones: list[DronePlan]
    metrics: PlanMetrics
    sensitive_edges: list[SensitiveEdge] = Field(
        default_factory=list,
        description="the field's sensitive edges: the runtime keeps the pump off in the "
        "buffer of those the wind it measures blows toward",
    )

    def trajectories(self) -> list[Trajectory]:
        """Every drone's trajectory, in drone order (index 0 is the leader)."""
        return [d.trajectory() for d in self.drones]


# The paper's simulation values (its Table 1: ρ0 = 0.5 m, R_p = 15 m); everything else keeps
# our defaults. The paper's drones are points: its preset gets a clearance of 0.3 m only (not
# in the paper), so that the comparison stays about ρ0 and not about the drone's size.
PAPER_APF = {"rho0": 0.5, "formation_radius": 15.0, "clearance": 0.3}
# The bypass speed (``ApfParams.bypass_radius``) stays on under the preset, as the braking
# envelope does: both are ours, about flying the paths, not the paper's field.


def effective_apf(params: PlanParams) -> ApfParams:
    """The APF gains in force: the preset's values over the given ones."""
    if params.apf_preset == "paper":
        return params.apf.model_copy(update=PAPER_APF)
    return params.apf
