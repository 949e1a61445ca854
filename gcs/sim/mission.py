"""Mission storage, the checks an upload passes, and the geofence.

The MAVLink mission protocol that fills the store is :mod:`gcs.sim.mission_protocol`.

Validation on upload (PX4's feasibility checks, reduced): supported commands only (else
MAV_MISSION_UNSUPPORTED), global or mission frames for NAV items (else UNSUPPORTED_FRAME),
latitude/longitude in range (INVALID_PARAM5_X / 6_Y); fence polygons need ≥ 3 vertices whose
``param1`` all equal their vertex count, circles a positive radius (MAV_MISSION_INVALID).

Geofence: inclusion polygons/circles and exclusion polygons/circles, converted once into the
vehicle's local ENU frame (shapely, prepared). A position is inside when it is inside at least
one inclusion zone (if there is any) and in no exclusion zone (PX4's ``Geofence`` rule).
PX4's predictive check (GF_PREDICT) is not simulated: a breach is detected when it happens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import shapely
from shapely.geometry import Point, Polygon
from shapely.prepared import PreparedGeometry, prep

from gcs.geo import LocalFrame
from gcs.sim.px4 import MAV

MISSION, FENCE, RALLY = 0, 1, 2
ALL_TYPES = 255

NAV_COMMANDS = frozenset(
    {
        MAV.MAV_CMD_NAV_WAYPOINT,
        MAV.MAV_CMD_NAV_LOITER_UNLIM,
        MAV.MAV_CMD_NAV_LOITER_TIME,
        MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        MAV.MAV_CMD_NAV_LAND,
        MAV.MAV_CMD_NAV_TAKEOFF,
        MAV.MAV_CMD_NAV_DELAY,
    }
)
DO_COMMANDS = frozenset(
    {
        MAV.MAV_CMD_DO_JUMP,
        MAV.MAV_CMD_DO_CHANGE_SPEED,
        MAV.MAV_CMD_DO_SET_SERVO,
        MAV.MAV_CMD_DO_SET_ACTUATOR,
        MAV.MAV_CMD_DO_LAND_START,
        MAV.MAV_CMD_DO_SET_HOME,
        MAV.MAV_CMD_DO_MOUNT_CONTROL,
        MAV.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
        MAV.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
        MAV.MAV_CMD_DO_DIGICAM_CONTROL,
        MAV.MAV_CMD_IMAGE_START_CAPTURE,
        MAV.MAV_CMD_IMAGE_STOP_CAPTURE,
        MAV.MAV_CMD_DO_VTOL_TRANSITION,
        MAV.MAV_CMD_CONDITION_YAW,
        MAV.MAV_CMD_CONDITION_DELAY,
    }
)
FENCE_COMMANDS = frozenset(
    {
        MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        MAV.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    }
)
RALLY_COMMANDS = frozenset({MAV.MAV_CMD_NAV_RALLY_POINT})

GLOBAL_FRAMES = frozenset(
    {
        MAV.MAV_FRAME_GLOBAL,
        MAV.MAV_FRAME_GLOBAL_INT,
        MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
AMSL_FRAMES = frozenset({MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT})

REQUEST_RETRY_S = 0.25
REQUEST_RETRIES = 10


@dataclass
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (x, y: degrees × 1e7 for global frames)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = MISSION

    @property
    def lat(self) -> float:
        return self.x * 1e-7

    @property
    def lon(self) -> float:
        return self.y * 1e-7

    @staticmethod
    def from_msg(msg: object, is_int: bool) -> MissionItem:
        g = msg.__getattribute__
        x, y = g("x"), g("y")
        frame = int(g("frame"))
        if not is_int:  # MISSION_ITEM: float degrees (or metres for local frames)
            if frame in GLOBAL_FRAMES:
                x, y = round(float(x) * 1e7), round(float(y) * 1e7)
            else:
                x, y = round(float(x) * 1e4), round(float(y) * 1e4)
        return MissionItem(
            seq=int(g("seq")),
            frame=frame,
            command=int(g("command")),
            current=int(g("current")),
            autocontinue=int(g("autocontinue")),
            param1=float(g("param1")),
            param2=float(g("param2")),
            param3=float(g("param3")),
            param4=float(g("param4")),
            x=int(x),
            y=int(y),
            z=float(g("z")),
            mission_type=int(getattr(msg, "mission_type", MISSION) or MISSION),
        )


def validate(items: list[MissionItem], mission_type: int) -> int:
    """MAV_MISSION_RESULT for an uploaded list (0 = accepted)."""
    allowed = {
        MISSION: NAV_COMMANDS | DO_COMMANDS,
        FENCE: FENCE_COMMANDS,
        RALLY: RALLY_COMMANDS,
    }.get(mission_type)
    if allowed is None:
        return MAV.MAV_MISSION_UNSUPPORTED
    for it in items:
        if it.command not in allowed:
            return MAV.MAV_MISSION_UNSUPPORTED
        positional = it.command in NAV_COMMANDS | FENCE_COMMANDS | RALLY_COMMANDS
        if positional and it.command not in (
            MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            MAV.MAV_CMD_NAV_DELAY,
        ):
            if it.frame not in GLOBAL_FRAMES:
                return MAV.MAV_MISSION_UNSUPPORTED_FRAME
            if not -90.0 <= it.lat <= 90.0:
                return MAV.MAV_MISSION_INVALID_PARAM5_X
            if not -180.0 <= it.lon <= 180.0:
                return MAV.MAV_MISSION_INVALID_PARAM6_Y
            if not math.isfinite(it.z):
                return MAV.MAV_MISSION_INVALID_PARAM7
    if mission_type == FENCE:
        try:
            fence_zones(items)
        except ValueError:
            return MAV.MAV_MISSION_INVALID
    return MAV.MAV_MISSION_ACCEPTED


@dataclass
class FenceZone:
    inclusion: bool
    vertices: list[tuple[float, float]] = field(default_factory=list)  # (lat, lon)
    center: tuple[float, float] | None = None
    radius: float = 0.0


def fence_zones(items: list[MissionItem]) -> list[FenceZone]:
    """Group fence items into zones; raises ValueError on an inconsistent polygon."""
    zones: list[FenceZone] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (
            MAV.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        ):
            if not (math.isfinite(it.param1) and it.param1 > 0.0):
                raise ValueError("fence circle needs a positive radius")
            zones.append(
                FenceZone(
                    inclusion=it.command == MAV.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
                    center=(it.lat, it.lon),
                    radius=float(it.param1),
                )
            )
            i += 1
            continue
        count = int(it.param1) if math.isfinite(it.param1) else 0
        if count < 3 or i + count > len(items):
            raise ValueError("fence polygon needs ≥ 3 vertices")
        verts = items[i : i + count]
        if any(v.command != it.command or int(v.param1) != count for v in verts):
            raise ValueError("fence polygon vertices disagree on their count")
        zones.append(
            FenceZone(
                inclusion=it.command == MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                vertices=[(v.lat, v.lon) for v in verts],
            )
        )
        i += count
    return zones


class Geofence:
    """Zones in one vehicle's local ENU frame; ``contains(x, y)`` is PX4's inside rule."""

    def __init__(self, zones: list[FenceZone], frame: LocalFrame) -> None:
        self.inclusions: list[PreparedGeometry] = []
        self.exclusions: list[PreparedGeometry] = []
        self.shapes: list[tuple[bool, shapely.Geometry]] = []
        for z in zones:
            if z.center is not None:
                cx, cy = frame.to_enu(z.center[1], z.center[0])
                geom = Point(float(cx), float(cy)).buffer(z.radius, quad_segs=32)
            else:
                lons = [v[1] for v in z.vertices]
                lats = [v[0] for v in z.vertices]
                xs, ys = frame.to_enu(lons, lats)
                geom = Polygon(list(zip(xs, ys, strict=True)))
                if not geom.is_valid:
                    geom = geom.buffer(0)
            self.shapes.append((z.inclusion, geom))
            (self.inclusions if z.inclusion else self.exclusions).append(prep(geom))

    @property
    def empty(self) -> bool:
        return not self.shapes

    def contains(self, x: float, y: float) -> bool:
        pt = Point(x, y)
        if self.inclusions and not any(g.covers(pt) for g in self.inclusions):
            return False
        return not any(g.contains(pt) for g in self.exclusions)


@dataclass
class Upload:
    """An upload in progress from one GCS component."""

    mission_type: int
    count: int
    partner: tuple[int, int]
    use_int: bool
    items: list[MissionItem] = field(default_factory=list)
    last_request: float = 0.0
    retries: int = 0

    @property
    def expected(self) -> int:
        return len(self.items)


class MissionStore:
    """The three stored plans and their change counters."""

    def __init__(self) -> None:
        self.plans: dict[int, list[MissionItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self.generation = 0

    def replace(self, mission_type: int, items: list[MissionItem]) -> None:
        for k, it in enumerate(items):
            it.seq = k
            it.mission_type = mission_type
        self.plans[mission_type] = items
        self.generation += 1

    def clear(self, mission_type: int) -> None:
        types = list(self.plans) if mission_type == ALL_TYPES else [mission_type]
        for t in types:
            if t in self.plans:
                self.plans[t] = []
        self.generation += 1
