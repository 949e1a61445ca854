"""The validated way in from a client's field spec: GeoJSON or local metres → :class:`Field`.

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
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from os import PathLike
from pathlib import Path
from typing import Annotated, Any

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
from shapely.geometry import MultiPolygon, Polygon

from gcs.geo import LocalFrame
from gcs.planning.field import (
    DEGENERATE_AREA_M2,
    MAX_FIELD_AREA_M2,
    MAX_FRAME_RADIUS_M,
    MAX_OBSTACLE_OFFSET_M,
    MIN_FIELD_AREA_M2,
    MIN_SPRAYABLE_FRACTION,
    CircleObstacle,
    Field,
    FieldError,
    Obstacle,
    ObstacleKind,
    PolygonObstacle,
    SensitiveEdge,
)
from gcs.planning.field_geojson import (
    Ring,
    bare_geojson,
    check_lonlat,
    geojson_parts,
    join_loc,
    open_ring,
)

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


def _loc_str(loc: Sequence[str | int], remap: Mapping[str, str]) -> str:
    out = ""
    for i, part in enumerate(p for p in loc if p not in (_CIRCLE_TAG, _POLYGON_TAG)):
        if isinstance(part, int):
            out += f"[{part}]"
        elif i == 0 and part in remap:
            out = remap[part]
        else:
            out = join_loc(out, str(part))
    return out


@dataclass
class _Adapter:
    """Input frame → ENU, and how to name an ENU point to the client."""

    to_enu: Callable[[np.ndarray], np.ndarray]
    describe: Callable[[tuple[float, float]], str]
    check_range: bool  # lon/lat ranges apply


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


def _enu_ring(ring: Ring, ad: _Adapter, what: str, min_area: float) -> Polygon:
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


def _build_boundary(parts: list[list[Ring]], ad: _Adapter, geom_loc: str) -> Polygon | MultiPolygon:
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
        cloc = join_loc(loc, "center")
        c = np.array([spec.center], float)
        if ad.check_range:
            check_lonlat(c[0, 0], c[0, 1], cloc)
        x, y = ad.to_enu(c)[0]
        ob = CircleObstacle((float(x), float(y)), spec.radius, spec.height, spec.kind)
        return ob, cloc
    ploc = join_loc(loc, "polygon")
    pts = np.array(spec.polygon, float).reshape(-1, 2)
    if ad.check_range:
        for k, (lon, lat) in enumerate(pts):
            check_lonlat(lon, lat, f"{ploc}[{k}]")
    poly = _enu_ring(Ring(open_ring(pts), ploc), ad, "obstacle polygon", DEGENERATE_AREA_M2)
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
    fs, remap = _read_spec(spec)

    def where(key: str) -> str:
        return remap.get(key, key)

    if (fs.geometry is None) == (fs.local is None):
        raise FieldError(
            where("geometry"), "give exactly one of 'geometry' (GeoJSON) and 'local' (metres)"
        )
    origin, origin_loc, geom_loc, parts, ad = _frame(fs, where)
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

    edges_loc = where("sensitive_edges")
    edges = [
        _sensitive_edge(espec, f"{edges_loc}[{i}].line", ad, boundary, max_obstacle_offset_m)
        for i, espec in enumerate(fs.sensitive_edges)
    ]
    result = Field(
        boundary=boundary,
        obstacles=tuple(obstacles),
        origin=origin,
        name=fs.name,
        sensitive=tuple(edges),
    )
    _check_sprayable(result, edges_loc, obstacles_loc)
    return result


def _read_spec(spec: FieldSpec | Mapping[str, Any]) -> tuple[FieldSpec, dict[str, str]]:
    """The validated spec model, and where its keys live in a bare GeoJSON document."""
    remap: dict[str, str] = {}
    if isinstance(spec, FieldSpec):
        return spec, remap
    if not isinstance(spec, Mapping):
        raise FieldError("", f"a field spec is a JSON object, got {type(spec).__name__}")
    doc: Mapping[str, Any] = spec
    if "type" in doc:
        doc, remap = bare_geojson(doc)
    try:
        return FieldSpec.model_validate(doc), remap
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        raise FieldError(_loc_str(err["loc"], remap), err["msg"]) from None


def _frame(
    fs: FieldSpec, where: Callable[[str], str]
) -> tuple[tuple[float, float], str, str, list[list[Ring]], _Adapter]:
    """The field's origin (given, or the south-west corner of a GeoJSON field's box), where
    it and the geometry sit in the document, the rings, and the input frame's adapter."""
    if fs.local is not None:
        if fs.origin is not None:
            raise FieldError(
                "origin", "a local field carries its origin in 'local.origin'; remove this one"
            )
        origin = (fs.local.origin.lon, fs.local.origin.lat)
        parts = [
            [Ring(open_ring(np.array(fs.local.exterior, float).reshape(-1, 2)), "local.exterior")]
            + [
                Ring(open_ring(np.array(h, float).reshape(-1, 2)), f"local.holes[{k}]")
                for k, h in enumerate(fs.local.holes)
            ]
        ]
        ad = _Adapter(
            to_enu=lambda p: np.asarray(p, float),
            describe=lambda pt: f"(x {pt[0]:.2f} m, y {pt[1]:.2f} m)",
            check_range=False,
        )
        return origin, "local.origin", "local", parts, ad
    parts, geom_loc = geojson_parts(fs.geometry, where("geometry"))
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
    return origin, origin_loc, geom_loc, parts, ad


def _sensitive_edge(
    espec: SensitiveEdgeSpec,
    lloc: str,
    ad: _Adapter,
    boundary: Polygon | MultiPolygon,
    max_offset_m: float,
) -> SensitiveEdge:
    """One sensitive edge in ENU metres: two distinct points or more, near the field."""
    pts = np.array(espec.line, float).reshape(-1, 2)
    if ad.check_range:
        for k, (lon, lat) in enumerate(pts):
            check_lonlat(lon, lat, f"{lloc}[{k}]")
    enu = ad.to_enu(pts)
    keep = np.concatenate([[True], np.hypot(*np.diff(enu, axis=0).T) > 1e-3])
    enu = enu[keep]
    if len(enu) < 2:
        raise FieldError(lloc, "a sensitive edge needs two distinct points")
    line = shapely.LineString(enu)
    off = float(line.distance(boundary))
    if off > espec.buffer_m + max_offset_m:
        unit = "lon/lat degrees" if ad.check_range else "metres"
        raise FieldError(
            lloc,
            f"sensitive edge lies {off:,.0f} m from the field (limit {max_offset_m:g}"
            f" m beyond its buffer); this field's coordinates are {unit}",
        )
    return SensitiveEdge(tuple((float(x), float(y)) for x, y in enu), espec.buffer_m, espec.name)


def _check_sprayable(result: Field, edges_loc: str, obstacles_loc: str) -> None:
    """Refuse a field the sensitive edges' buffers or the obstacles leave (almost) no ground
    to spray in."""
    if result.sensitive and result.sprayable_area < MIN_FIELD_AREA_M2:
        raise FieldError(
            edges_loc,
            f"the sensitive edges' buffers leave {result.sprayable_area:,.1f} m² of "
            f"{result.area:,.0f} m² to spray",
        )
    if result.obstacles:
        left = result.boundary.difference(result.obstacle_footprints()).area
        if left < max(MIN_FIELD_AREA_M2, MIN_SPRAYABLE_FRACTION * result.area):
            covers = [
                float(o.footprint.intersection(result.boundary).area) for o in result.obstacles
            ]
            worst = int(np.argmax(covers))
            raise FieldError(
                f"{obstacles_loc}[{worst}]",
                f"obstacles cover {100 * (1 - left / result.area):.1f} % of the field, leaving "
                f"{left:,.1f} m² to spray (this one covers {covers[worst]:,.0f} m² of "
                f"{result.area:,.0f} m²)",
            )


def load_field_spec(path: str | PathLike[str], **kwargs: Any) -> Field:
    """Read a field spec (or bare GeoJSON) from a JSON file and validate it; see field_from_spec."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        where = f"line {e.lineno} col {e.colno}"
        raise FieldError("", f"{p}: not valid JSON ({e.msg} at {where})") from None
    return field_from_spec(doc, **kwargs)
