"""Fields and obstacles in local ENU metres, and the limits a field must keep.

Types. A :class:`Field` is a boundary (shapely Polygon or MultiPolygon, exteriors CCW, holes
CW; holes are no-spray zones such as ponds) and obstacles, all in local ENU metres about
``origin`` = (lon, lat) (see :mod:`gcs.geo` for the projection). Obstacles are circles (trees,
towers, pylons: centre, radius ``R0``, height) or polygons (buildings). The **sprayable** area
is boundary − holes − obstacle footprints (DESIGN §4, metrics).

They are made from a client's spec by :mod:`gcs.planning.field_spec`, which validates it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, mapping

from gcs.geo import LocalFrame
from gcs.planning import drift

ObstacleKind = Literal["tree", "tower", "pylon", "building", "other"]
OBSTACLE_KINDS: tuple[str, ...] = get_args(ObstacleKind)

MAX_FIELD_AREA_M2 = 2_000_000.0
"""Default cap on a field's area: 2 km² = 200 ha."""
MIN_FIELD_AREA_M2 = 10.0
"""A field (or an exterior ring) smaller than this is degenerate."""
DEGENERATE_AREA_M2 = 0.01
"""A hole or polygonal obstacle smaller than this is degenerate (collinear vertices)."""
MIN_SPRAYABLE_FRACTION = 0.01
"""Obstacles may not cover more than 99 % of a field."""
MAX_OBSTACLE_OFFSET_M = 100.0
"""Default: obstacle footprints farther than this from the field are an error."""
MAX_FRAME_RADIUS_M = 20_000.0
"""Every field vertex must lie this close to the origin."""


class FieldError(ValueError):
    """A field spec is invalid: ``location`` says where in the document, ``message`` what."""

    def __init__(self, location: str, message: str) -> None:
        super().__init__(f"{location}: {message}" if location else message)
        self.location = location
        self.message = message


# ---------------------------------------------------------------------------------------------
# Core types (ENU metres)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CircleObstacle:
    """A round obstacle: centre (x, y) [m ENU], radius R0 [m], height [m]."""

    center: tuple[float, float]
    radius: float
    height: float = 10.0
    kind: ObstacleKind = "tree"

    @property
    def footprint(self) -> Polygon:
        """The disc as a 128-gon (area 0.9996 π R0²)."""
        return shapely.Point(self.center).buffer(self.radius, quad_segs=32)


@dataclass(frozen=True)
class PolygonObstacle:
    """A polygonal obstacle (e.g. a building) in ENU metres."""

    polygon: Polygon
    height: float = 10.0
    kind: ObstacleKind = "building"

    @property
    def footprint(self) -> Polygon:
        return self.polygon


Obstacle = CircleObstacle | PolygonObstacle


@dataclass(frozen=True)
class SensitiveEdge:
    """An edge spray must not drift across (a stream, a road, a neighbour's crop): a
    polyline (K, 2) in ENU metres and the buffer [m] left unsprayed along it when the wind
    blows toward it (:mod:`gcs.planning.drift`)."""

    line: tuple[tuple[float, float], ...]
    buffer_m: float = 5.0
    name: str = ""


@dataclass(frozen=True)
class Field:
    """A field: boundary with holes (no-spray zones) and obstacles, in ENU metres.

    ``origin`` is the (lon, lat) of the local frame's origin (also home).
    """

    boundary: Polygon | MultiPolygon
    obstacles: tuple[Obstacle, ...] = ()
    origin: tuple[float, float] = (0.0, 0.0)
    name: str = ""
    sensitive: tuple[SensitiveEdge, ...] = ()
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def area(self) -> float:
        """Area inside the boundary, holes excluded [m²]."""
        return float(self.boundary.area)

    @property
    def frame(self) -> LocalFrame:
        """The WGS84 ⇄ ENU frame the field's coordinates are in."""
        return LocalFrame(*self.origin)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(min x, min y, max x, max y) of the boundary [m]."""
        minx, miny, maxx, maxy = self.boundary.bounds
        return (float(minx), float(miny), float(maxx), float(maxy))

    @property
    def polygons(self) -> tuple[Polygon, ...]:
        """The boundary's parts (one for a Polygon)."""
        b = self.boundary
        return tuple(b.geoms) if isinstance(b, MultiPolygon) else (b,)

    @property
    def holes(self) -> tuple[Polygon, ...]:
        """The no-spray holes of every part, as polygons."""
        return tuple(Polygon(r) for p in self.polygons for r in p.interiors)

    def circles(self) -> tuple[np.ndarray, np.ndarray]:
        """Centres (M, 2) and radii (M,) of the circular obstacles."""
        circ = [o for o in self.obstacles if isinstance(o, CircleObstacle)]
        if not circ:
            return np.zeros((0, 2)), np.zeros(0)
        return np.array([o.center for o in circ], float), np.array([o.radius for o in circ], float)

    def polygon_obstacles(self) -> tuple[PolygonObstacle, ...]:
        """The polygonal obstacles, in input order."""
        return tuple(o for o in self.obstacles if isinstance(o, PolygonObstacle))

    def obstacle_footprints(self) -> Polygon | MultiPolygon:
        """Union of all obstacle footprints (empty if none), cached."""
        if "footprints" not in self._cache:
            self._cache["footprints"] = shapely.union_all([o.footprint for o in self.obstacles])
        return self._cache["footprints"]

    def sensitive_normals(self) -> list[np.ndarray]:
        """Each sensitive edge's outward segment normals (``drift.outward_normals``), cached."""
        if "normals" not in self._cache:
            self._cache["normals"] = [
                drift.outward_normals(np.asarray(e.line), self.boundary) for e in self.sensitive
            ]
        return self._cache["normals"]

    def drift_zone(self, wind_from_deg: float | None = None, grow: float = 0.0) -> shapely.Geometry:
        """Ground within the buffer (+ ``grow``) of the sensitive edges the wind blows toward
        (every edge when ``wind_from_deg`` is None): ``drift.drift_zone``."""
        return drift.drift_zone(
            [np.asarray(e.line) for e in self.sensitive],
            self.sensitive_normals(),
            [e.buffer_m for e in self.sensitive],
            wind_from_deg,
            grow,
        )

    def sprayable(self, wind_from_deg: float | None = None) -> Polygon | MultiPolygon:
        """Field minus holes (already in ``boundary``) minus obstacle footprints, minus the
        downwind buffers of sensitive edges for a wind from ``wind_from_deg`` (all of them
        when None: the wind of the day unknown), cached."""
        if not self.obstacles and not self.sensitive:
            return self.boundary
        key = ("sprayable", None if not self.sensitive else wind_from_deg)
        if key not in self._cache:
            region = self.boundary
            if self.obstacles:
                region = region.difference(self.obstacle_footprints())
            if self.sensitive:
                region = region.difference(self.drift_zone(wind_from_deg))
            self._cache[key] = region
        return self._cache[key]

    @property
    def sprayable_area(self) -> float:
        """Area of :meth:`sprayable` [m²]."""
        return float(self.sprayable().area)

    def to_geojson(self, decimals: int | None = None) -> dict[str, Any]:
        """The field as a GeoJSON Feature in lon/lat that :func:`field_from_spec` reads back.

        Geometry: the boundary (RFC 7946: closed rings, exteriors CCW); properties: ``name``,
        ``origin`` and ``obstacles`` (centres/polygons in lon/lat, radius/height in metres).
        ``decimals`` rounds degrees (9 ≈ 0.1 mm).
        """
        fr = self.frame

        def rnd(v: float) -> float:
            return float(round(v, decimals)) if decimals is not None else float(v)

        def lists(obj: Any) -> Any:
            if isinstance(obj, tuple | list):
                return [lists(o) for o in obj]
            return rnd(obj) if isinstance(obj, float) else obj

        obstacles: list[dict[str, Any]] = []
        for o in self.obstacles:
            if isinstance(o, CircleObstacle):
                lon, lat = fr.to_lonlat(*o.center)
                obstacles.append(
                    {
                        "kind": o.kind,
                        "center": [rnd(lon), rnd(lat)],
                        "radius": o.radius,
                        "height": o.height,
                    }
                )
            else:
                ring = fr.points_to_lonlat(np.asarray(o.polygon.exterior.coords)[:-1])
                obstacles.append(
                    {"kind": o.kind, "polygon": lists(ring.tolist()), "height": o.height}
                )
        geom = mapping(fr.geometry_to_lonlat(self.boundary))
        props: dict[str, Any] = {
            "name": self.name,
            "origin": {"lon": self.origin[0], "lat": self.origin[1]},
            "obstacles": obstacles,
        }
        if self.sensitive:
            props["sensitive_edges"] = [
                {
                    "name": e.name,
                    "line": lists(fr.points_to_lonlat(np.asarray(e.line)).tolist()),
                    "buffer_m": e.buffer_m,
                }
                for e in self.sensitive
            ]
        return {
            "type": "Feature",
            "geometry": {"type": geom["type"], "coordinates": lists(geom["coordinates"])},
            "properties": props,
        }
