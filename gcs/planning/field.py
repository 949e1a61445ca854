"""Fields and obstacles in local ENU metres, and the validated way in from a client's spec.

Types. A :class:`Field` is a boundary (shapely Polygon or MultiPolygon, exteriors CCW, holes
CW; holes are no-spray zones such as ponds) and obstacles, all in local ENU metres about
``origin`` = (lon, lat) (see :mod:`gcs.geo` for the projection). Obstacles are circles (trees,
towers, pylons: centre, radius ``R0``, height) or polygons (buildings). The **sprayable** area
is boundary − holes − obstacle footprints (DESIGN §4, metrics).

Input (:func:`field_from_spec`, pure; :func:`load_field_spec` reads a file). Two geometry forms::

    {"name": "paper",
     "local": {"origin": {"lon": 114.65, "lat": 33.62},
               "exterior": [[0, 0], [150, 0], [150, 90], [0, 90]],     # metres, x east, y north
               "holes": [[[x, y], ...], ...]},
     "obstacles": [{"kind": "tree", "center": [20, 3], "radius": 3, "height": 8},
                   {"kind": "building", "polygon": [[x, y], ...], "height": 6}]}

    {"name": "...", "origin": {"lon": .., "lat": ..},                   # optional
     "geometry": <GeoJSON Polygon | MultiPolygon | Feature | FeatureCollection>,
     "obstacles": [...]}                                                # lon/lat here

A bare GeoJSON Polygon, MultiPolygon, Feature or FeatureCollection (exactly one feature, and it
polygonal) is accepted as the whole document; a Feature's ``properties`` may then carry
``name``, ``origin``, ``obstacles`` and ``sensitive_edges``. Sensitive edges (a stream, a road,
a neighbour's crop) are ``{"name": .., "line": [[x, y], ...], "buffer_m": 5}``: ground within
``buffer_m`` of the line is left unsprayed when the wind blows toward it
(:mod:`gcs.planning.drift`). Obstacle coordinates are in the **field's frame**:
lon/lat degrees for a GeoJSON field, ENU metres for a local one; radius and height are always
metres. Rings may be open or closed and turn either way (stored exteriors CCW, holes CW);
GeoJSON positions may carry an altitude, which is dropped.

Choices.

- Origin of a GeoJSON field without one: the **south-west corner of its bounding box** (min lon,
  min lat over the exteriors). It depends only on the field, not on where the ring starts or
  which way it turns, so the same field always gets the same frame; it lies at most a bbox
  diagonal from the field edge. The origin is home (altitude 0) for the mission.
- Validation happens in ENU metres (after projecting), so tolerances are metres everywhere;
  points in messages are given in the input frame (and metres).
- Obstacles near but outside the field are kept: drones turn in the headland and the APF must
  see them. An obstacle whose footprint is more than ``max_obstacle_offset_m`` (default
  :data:`MAX_OBSTACLE_OFFSET_M`) from the field is an **error**, not a warning: it is almost
  always a unit or frame mistake (metres given for a GeoJSON field, lon/lat swapped), and
  silently dropping it would leave the real tree unavoided.
- Field area is capped at :data:`MAX_FIELD_AREA_M2` (200 ha, one mission's work; configurable);
  below :data:`MIN_FIELD_AREA_M2` it is degenerate. If obstacles leave less than
  :data:`MIN_SPRAYABLE_FRACTION` of the field sprayable, the spec is refused.
- Every vertex must lie within :data:`MAX_FRAME_RADIUS_M` of the origin (projection scale error
  grows as ρ²/6R², 1.6e-6 at 20 km).

Errors are :class:`FieldError` (a ``ValueError``) with ``.location``, a JSON-path-like string
into the document the client sent (``"geometry.coordinates[0][3]"``, ``"obstacles[2].radius"``,
``"features[0].properties.obstacles[1].kind"``), and ``.message``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import numpy as np
import shapely
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Tag,
    ValidationError,
)
from pydantic import Field as PydField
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


# ---------------------------------------------------------------------------------------------
# Input models (pydantic): structure, types, finiteness, signs
# ---------------------------------------------------------------------------------------------


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class OriginSpec(_Strict):
    """WGS84 origin of the local frame (also home)."""

    lon: float = PydField(ge=-180, le=180)
    lat: float = PydField(ge=-90, le=90)


class CircleSpec(_Strict):
    """A round obstacle; ``center`` in the field's frame, radius/height in metres."""

    kind: ObstacleKind = "tree"
    center: tuple[float, float]
    radius: float = PydField(gt=0, description="R0 [m]")
    height: float = PydField(10.0, gt=0, description="[m] above ground")


class PolygonSpec(_Strict):
    """A polygonal obstacle; vertices in the field's frame, height in metres."""

    kind: ObstacleKind = "building"
    polygon: list[tuple[float, float]]
    height: float = PydField(10.0, gt=0, description="[m] above ground")


class SensitiveEdgeSpec(_Strict):
    """An edge drift must not cross; ``line`` in the field's frame, buffer in metres."""

    name: str = PydField("", max_length=200)
    line: list[tuple[float, float]] = PydField(min_length=2, max_length=10_000)
    buffer_m: float = PydField(
        5.0, gt=0, le=500, description="ground left unsprayed along it when downwind [m]"
    )


_CIRCLE_TAG, _POLYGON_TAG = "<circle>", "<polygon>"


def _obstacle_tag(v: Any) -> str | None:
    if isinstance(v, Mapping):
        return _CIRCLE_TAG if "center" in v else _POLYGON_TAG if "polygon" in v else None
    if isinstance(v, CircleSpec):
        return _CIRCLE_TAG
    return _POLYGON_TAG if isinstance(v, PolygonSpec) else None


ObstacleSpec = Annotated[
    Annotated[CircleSpec, Tag(_CIRCLE_TAG)] | Annotated[PolygonSpec, Tag(_POLYGON_TAG)],
    Discriminator(
        _obstacle_tag,
        custom_error_type="obstacle_shape",
        custom_error_message="an obstacle needs 'center' and 'radius' (circle) or 'polygon'",
    ),
]


class LocalGeometrySpec(_Strict):
    """A field given in local ENU metres about ``origin``."""

    origin: OriginSpec
    exterior: list[tuple[float, float]]
    holes: list[list[tuple[float, float]]] = []


class FieldSpec(_Strict):
    """A client's field: ``geometry`` (GeoJSON, lon/lat) or ``local`` (metres), and obstacles.

    Geometric validity is checked by :func:`field_from_spec`, which names the offending place.
    """

    name: str = ""
    description: str = ""
    origin: OriginSpec | None = PydField(
        None, description="GeoJSON fields only; default: south-west corner of the bbox"
    )
    geometry: dict[str, Any] | None = None
    local: LocalGeometrySpec | None = None
    obstacles: list[ObstacleSpec] = []
    sensitive_edges: list[SensitiveEdgeSpec] = []


# ---------------------------------------------------------------------------------------------
# Spec → Field
# ---------------------------------------------------------------------------------------------


def _join(prefix: str, suffix: str) -> str:
    if not prefix:
        return suffix
    if not suffix:
        return prefix
    return prefix + suffix if suffix.startswith("[") else f"{prefix}.{suffix}"


def _loc_str(loc: Sequence[str | int], remap: Mapping[str, str]) -> str:
    out = ""
    for i, part in enumerate(p for p in loc if p not in (_CIRCLE_TAG, _POLYGON_TAG)):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i == 0 and part in remap:
            out = remap[part]
        else:
            out = _join(out, str(part))
    return out


@dataclass
class _Ring:
    """A ring as given (closing vertex dropped) and where it sits in the document."""

    pts: np.ndarray  # (n, 2), input frame
    loc: str


@dataclass
class _Adapter:
    """Input frame → ENU, and how to name an ENU point to the client."""

    to_enu: Callable[[np.ndarray], np.ndarray]
    describe: Callable[[tuple[float, float]], str]
    check_range: bool  # lon/lat ranges apply


def _open_ring(pts: np.ndarray) -> np.ndarray:
    if len(pts) >= 2 and np.array_equal(pts[0], pts[-1]):
        return pts[:-1]
    return pts


# -- GeoJSON -----------------------------------------------------------------------------------

_POLYGONAL = ("Polygon", "MultiPolygon")
_GEOJSON_TYPES = (*_POLYGONAL, "Feature", "FeatureCollection")


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _position(v: Any, loc: str) -> tuple[float, float]:
    if not isinstance(v, list | tuple) or len(v) not in (2, 3) or not all(map(_is_number, v)):
        raise FieldError(loc, f"a position is [lon, lat] or [lon, lat, alt], got {v!r}")
    lon, lat = float(v[0]), float(v[1])
    _check_lonlat(lon, lat, loc)
    return lon, lat


def _check_lonlat(lon: float, lat: float, loc: str) -> None:
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise FieldError(loc, f"coordinates must be finite, got [{lon}, {lat}]")
    if not -180.0 <= lon <= 180.0:
        raise FieldError(loc, f"longitude {lon} is outside [-180, 180]")
    if not -90.0 <= lat <= 90.0:
        raise FieldError(loc, f"latitude {lat} is outside [-90, 90] (lon/lat swapped?)")


def _geojson_rings(coords: Any, loc: str) -> list[_Ring]:
    if not isinstance(coords, list) or not coords:
        raise FieldError(loc, "a Polygon's coordinates are a non-empty list of rings")
    rings = []
    for j, ring in enumerate(coords):
        rloc = f"{loc}[{j}]"
        if not isinstance(ring, list):
            raise FieldError(rloc, f"a ring is a list of positions, got {type(ring).__name__}")
        pts = np.array([_position(p, f"{rloc}[{k}]") for k, p in enumerate(ring)], float)
        rings.append(_Ring(_open_ring(pts.reshape(-1, 2)), rloc))
    return rings


def _geojson_parts(
    doc: Any, loc: str, allowed: tuple[str, ...] = _GEOJSON_TYPES
) -> tuple[list[list[_Ring]], str]:
    """Polygon parts (exterior first, then holes) of a polygonal GeoJSON object, and the
    location of the Polygon/MultiPolygon itself."""
    if not isinstance(doc, Mapping):
        raise FieldError(loc, f"expected a GeoJSON object, got {type(doc).__name__}")
    kind = doc.get("type")
    if kind not in allowed:
        raise FieldError(_join(loc, "type"), f"expected GeoJSON {', '.join(allowed)}, got {kind!r}")
    if kind == "Feature":
        return _geojson_parts(doc.get("geometry"), _join(loc, "geometry"), _POLYGONAL)
    if kind == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list) or len(features) != 1:
            n = len(features) if isinstance(features, list) else 0
            raise FieldError(
                _join(loc, "features"),
                f"expected exactly one (polygonal) feature, found {n}; "
                "list obstacles under 'obstacles'",
            )
        return _geojson_parts(features[0], _join(loc, "features[0]"), ("Feature",))
    cloc = _join(loc, "coordinates")
    coords = doc.get("coordinates")
    if kind == "Polygon":
        return [_geojson_rings(coords, cloc)], loc
    if not isinstance(coords, list) or not coords:
        raise FieldError(cloc, "a MultiPolygon's coordinates are a non-empty list of polygons")
    return [_geojson_rings(c, f"{cloc}[{i}]") for i, c in enumerate(coords)], loc


def _bare_geojson(doc: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, str]]:
    """A bare GeoJSON document → a FieldSpec dict and where its keys live in the document."""
    props: Any = {}
    where = ""
    if doc.get("type") == "Feature":
        props, where = doc.get("properties"), "properties"
    elif doc.get("type") == "FeatureCollection":
        feats = doc.get("features")
        if isinstance(feats, list) and len(feats) == 1 and isinstance(feats[0], Mapping):
            props, where = feats[0].get("properties"), "features[0].properties"
    if props is None:
        props = {}
    if not isinstance(props, Mapping):
        raise FieldError(where, f"properties must be an object, got {type(props).__name__}")
    spec: dict[str, Any] = {"geometry": dict(doc)}
    for key in ("name", "origin", "obstacles", "sensitive_edges"):
        if key in props:
            spec[key] = props[key]
    remap = {k: _join(where, k) for k in ("name", "origin", "obstacles", "sensitive_edges")}
    remap["geometry"] = ""
    return spec, remap


# -- geometry checks (ENU) ---------------------------------------------------------------------

_REASON_POINT = re.compile(r"\[\s*([-+0-9.eE]+|nan|inf)\s+([-+0-9.eE]+|nan|inf)\s*\]")


def _reason(geom: shapely.Geometry) -> tuple[str, tuple[float, float] | None] | None:
    """None if valid, else GEOS's reason and the point it names."""
    reason = shapely.is_valid_reason(geom)
    if reason == "Valid Geometry":
        return None
    m = _REASON_POINT.search(reason)
    pt = (float(m.group(1)), float(m.group(2))) if m else None
    return reason.split("[")[0].strip(), pt


_REASON_TEXT = {
    "Self-intersection": "edges cross",
    "Ring Self-intersection": "the ring touches itself",
    "Interior is disconnected": "holes split the field into disconnected pieces",
    "Nested shells": "one part lies inside another",
    "Hole lies outside shell": "a hole lies outside the exterior",
    "Nested holes": "a hole lies inside another hole",
}


def _enu_ring(ring: _Ring, ad: _Adapter, what: str, min_area: float) -> Polygon:
    """Checks one ring alone (vertex count, area, simplicity) and returns it as a polygon."""
    n = len(np.unique(ring.pts, axis=0))
    if n < 3:
        raise FieldError(ring.loc, f"{what} has {n} distinct vertices; a ring needs at least 3")
    enu = ad.to_enu(ring.pts)
    hull = shapely.MultiPoint(enu).convex_hull.area
    if hull < min_area:
        raise FieldError(
            ring.loc, f"{what} has near-zero area ({hull:.3g} m²; vertices collinear?)"
        )
    poly = Polygon(enu)
    bad = _reason(poly)
    if bad is not None:
        text, pt = bad
        at = f" at {ad.describe(pt)}" if pt else ""
        raise FieldError(ring.loc, f"{what} self-intersects ({_REASON_TEXT.get(text, text)}){at}")
    if poly.area < min_area:
        raise FieldError(
            ring.loc, f"{what} has near-zero area ({poly.area:.3g} m², minimum {min_area:g} m²)"
        )
    return poly


def _nearest_loc(rings: Sequence[tuple[Polygon, str]], pt: tuple[float, float] | None) -> str:
    """Location of the ring nearest to GEOS's reported point."""
    if pt is None or not rings:
        return rings[0][1] if rings else ""
    p = shapely.Point(pt)
    d = [r[0].exterior.distance(p) for r in rings]
    # A point on two rings (within 1 mm) goes to the later one: the hole or part added wrongly.
    best = min(d) + 1e-3
    return next(r[1] for r, di in zip(reversed(rings), reversed(d), strict=True) if di <= best)


def _build_boundary(
    parts: list[list[_Ring]], ad: _Adapter, geom_loc: str
) -> Polygon | MultiPolygon:
    polys: list[Polygon] = []
    all_rings: list[tuple[Polygon, str]] = []
    for part in parts:
        shell = _enu_ring(part[0], ad, "exterior ring", MIN_FIELD_AREA_M2)
        rings = [(shell, part[0].loc)]
        holes = []
        for k, ring in enumerate(part[1:], start=1):
            hole = _enu_ring(ring, ad, f"hole {k}", DEGENERATE_AREA_M2)
            if not shell.contains(hole):
                if not shell.intersects(hole) or hole.contains(shell):
                    raise FieldError(ring.loc, f"hole {k} lies outside the field's exterior")
                cross = shell.exterior.intersection(hole.exterior).representative_point()
                raise FieldError(
                    ring.loc,
                    f"hole {k} crosses the field's exterior near {ad.describe((cross.x, cross.y))}",
                )
            holes.append(hole)
            rings.append((hole, ring.loc))
        poly = Polygon(shell.exterior, [h.exterior for h in holes])
        bad = _reason(poly)
        if bad is not None:
            text, pt = bad
            at = f" at {ad.describe(pt)}" if pt else ""
            raise FieldError(
                _nearest_loc(rings, pt),
                f"invalid polygon: {_REASON_TEXT.get(text, text)}{at}",
            )
        polys.append(poly)
        all_rings.extend(rings)
    geom: Polygon | MultiPolygon = polys[0] if len(polys) == 1 else MultiPolygon(polys)
    if len(polys) > 1:
        bad = _reason(geom)
        if bad is not None:
            text, pt = bad
            at = f" at {ad.describe(pt)}" if pt else ""
            raise FieldError(
                _nearest_loc(all_rings, pt),
                f"invalid MultiPolygon: parts overlap ({_REASON_TEXT.get(text, text)}){at}",
            )
    geom = shapely.orient_polygons(geom, exterior_cw=False)
    if geom.area < MIN_FIELD_AREA_M2:
        raise FieldError(
            geom_loc,
            f"field has near-zero area after its holes ({geom.area:.3g} m², "
            f"minimum {MIN_FIELD_AREA_M2:g} m²)",
        )
    return geom


def _fmt_area(a: float) -> str:
    return f"{a / 1e4:.2f} ha ({a:,.0f} m²)"


def _obstacle(
    spec: CircleSpec | PolygonSpec,
    loc: str,
    ad: _Adapter,
) -> tuple[Obstacle, str]:
    """An obstacle spec → obstacle in ENU, and the location of its coordinates."""
    if isinstance(spec, CircleSpec):
        cloc = _join(loc, "center")
        c = np.array([spec.center], float)
        if ad.check_range:
            _check_lonlat(c[0, 0], c[0, 1], cloc)
        x, y = ad.to_enu(c)[0]
        ob = CircleObstacle((float(x), float(y)), spec.radius, spec.height, spec.kind)
        return ob, cloc
    ploc = _join(loc, "polygon")
    pts = np.array(spec.polygon, float).reshape(-1, 2)
    if ad.check_range:
        for k, (lon, lat) in enumerate(pts):
            _check_lonlat(lon, lat, f"{ploc}[{k}]")
    poly = _enu_ring(_Ring(_open_ring(pts), ploc), ad, "obstacle polygon", DEGENERATE_AREA_M2)
    poly = shapely.orient_polygons(poly, exterior_cw=False)
    return PolygonObstacle(poly, spec.height, spec.kind), ploc


def field_from_spec(
    spec: FieldSpec | Mapping[str, Any],
    *,
    max_area_m2: float = MAX_FIELD_AREA_M2,
    max_obstacle_offset_m: float = MAX_OBSTACLE_OFFSET_M,
) -> Field:
    """Validate a field spec (a :class:`FieldSpec`, its dict, or bare GeoJSON) → :class:`Field`.

    Raises :class:`FieldError` naming the first problem and its location in the document.
    """
    remap: dict[str, str] = {}
    if isinstance(spec, FieldSpec):
        fs = spec
    else:
        if not isinstance(spec, Mapping):
            raise FieldError("", f"a field spec is a JSON object, got {type(spec).__name__}")
        doc: Mapping[str, Any] = spec
        if "type" in doc:
            doc, remap = _bare_geojson(doc)
        try:
            fs = FieldSpec.model_validate(doc)
        except ValidationError as e:
            err = e.errors(include_url=False)[0]
            raise FieldError(_loc_str(err["loc"], remap), err["msg"]) from None

    def where(key: str) -> str:
        return remap.get(key, key)

    if (fs.geometry is None) == (fs.local is None):
        raise FieldError(
            where("geometry"), "give exactly one of 'geometry' (GeoJSON) and 'local' (metres)"
        )

    if fs.local is not None:
        if fs.origin is not None:
            raise FieldError(
                "origin", "a local field carries its origin in 'local.origin'; remove this one"
            )
        origin = (fs.local.origin.lon, fs.local.origin.lat)
        origin_loc, geom_loc = "local.origin", "local"
        parts = [
            [_Ring(_open_ring(np.array(fs.local.exterior, float).reshape(-1, 2)), "local.exterior")]
            + [
                _Ring(_open_ring(np.array(h, float).reshape(-1, 2)), f"local.holes[{k}]")
                for k, h in enumerate(fs.local.holes)
            ]
        ]
        ad = _Adapter(
            to_enu=lambda p: np.asarray(p, float),
            describe=lambda pt: f"(x {pt[0]:.2f} m, y {pt[1]:.2f} m)",
            check_range=False,
        )
    else:
        parts, geom_loc = _geojson_parts(fs.geometry, where("geometry"))
        if fs.origin is not None:
            origin = (fs.origin.lon, fs.origin.lat)
            origin_loc = where("origin")
        else:
            ext = np.concatenate([p[0].pts for p in parts])
            origin = (float(ext[:, 0].min()), float(ext[:, 1].min()))
            origin_loc = geom_loc
        frame = LocalFrame(*origin)

        def describe(pt: tuple[float, float]) -> str:
            lon, lat = frame.to_lonlat(*pt)
            return f"(lon {lon:.7f}, lat {lat:.7f}; x {pt[0]:.2f} m, y {pt[1]:.2f} m)"

        ad = _Adapter(to_enu=frame.points_to_enu, describe=describe, check_range=True)

    boundary = _build_boundary(parts, ad, geom_loc)

    if boundary.area > max_area_m2:
        raise FieldError(
            geom_loc,
            f"field area {_fmt_area(boundary.area)} exceeds the cap of {_fmt_area(max_area_m2)}",
        )
    coords = shapely.get_coordinates(boundary)
    far = float(np.hypot(coords[:, 0], coords[:, 1]).max())
    if far > MAX_FRAME_RADIUS_M:
        raise FieldError(
            origin_loc,
            f"the field reaches {far / 1000:.1f} km from the origin; keep the origin within "
            f"{MAX_FRAME_RADIUS_M / 1000:g} km of every vertex",
        )

    obstacles: list[Obstacle] = []
    obstacles_loc = where("obstacles")
    for i, ospec in enumerate(fs.obstacles):
        ob, cloc = _obstacle(ospec, f"{obstacles_loc}[{i}]", ad)
        off = float(ob.footprint.distance(boundary))
        if off > max_obstacle_offset_m:
            unit = "lon/lat degrees" if ad.check_range else "metres"
            raise FieldError(
                cloc,
                f"obstacle lies {off:,.0f} m outside the field (limit {max_obstacle_offset_m:g} "
                f"m); this field's obstacle coordinates are {unit}",
            )
        obstacles.append(ob)

    edges: list[SensitiveEdge] = []
    edges_loc = where("sensitive_edges")
    for i, espec in enumerate(fs.sensitive_edges):
        lloc = f"{edges_loc}[{i}].line"
        pts = np.array(espec.line, float).reshape(-1, 2)
        if ad.check_range:
            for k, (lon, lat) in enumerate(pts):
                _check_lonlat(lon, lat, f"{lloc}[{k}]")
        enu = ad.to_enu(pts)
        keep = np.concatenate([[True], np.hypot(*np.diff(enu, axis=0).T) > 1e-3])
        enu = enu[keep]
        if len(enu) < 2:
            raise FieldError(lloc, "a sensitive edge needs two distinct points")
        line = shapely.LineString(enu)
        off = float(line.distance(boundary))
        if off > espec.buffer_m + max_obstacle_offset_m:
            unit = "lon/lat degrees" if ad.check_range else "metres"
            raise FieldError(
                lloc,
                f"sensitive edge lies {off:,.0f} m from the field (limit {max_obstacle_offset_m:g}"
                f" m beyond its buffer); this field's coordinates are {unit}",
            )
        edges.append(
            SensitiveEdge(tuple((float(x), float(y)) for x, y in enu), espec.buffer_m, espec.name)
        )

    result = Field(
        boundary=boundary,
        obstacles=tuple(obstacles),
        origin=origin,
        name=fs.name,
        sensitive=tuple(edges),
    )
    if edges and result.sprayable_area < MIN_FIELD_AREA_M2:
        raise FieldError(
            edges_loc,
            f"the sensitive edges' buffers leave {result.sprayable_area:,.1f} m² of "
            f"{result.area:,.0f} m² to spray",
        )
    if obstacles:
        left = result.boundary.difference(result.obstacle_footprints()).area
        if left < max(MIN_FIELD_AREA_M2, MIN_SPRAYABLE_FRACTION * result.area):
            covers = [float(o.footprint.intersection(boundary).area) for o in obstacles]
            worst = int(np.argmax(covers))
            raise FieldError(
                f"{obstacles_loc}[{worst}]",
                f"obstacles cover {100 * (1 - left / result.area):.1f} % of the field, leaving "
                f"{left:,.1f} m² to spray (this one covers {covers[worst]:,.0f} m² of "
                f"{result.area:,.0f} m²)",
            )
    return result


def load_field_spec(path: str | PathLike[str], **kwargs: Any) -> Field:
    """Read a field spec (or bare GeoJSON) from a JSON file and validate it; see field_from_spec."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        where = f"line {e.lineno} col {e.colno}"
        raise FieldError("", f"{p}: not valid JSON ({e.msg} at {where})") from None
    return field_from_spec(doc, **kwargs)
