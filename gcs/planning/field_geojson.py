"""GeoJSON positions, rings and polygonal objects as a field spec reads them (input frame).

A position is ``[lon, lat]`` or ``[lon, lat, alt]`` (the altitude dropped), finite and in range; a
ring's closing vertex is dropped; a Feature's geometry, or a FeatureCollection's one feature,
must be a Polygon or MultiPolygon. Every error is a :class:`gcs.planning.field.FieldError` at its
JSON-path location (``geometry.coordinates[0][3]``). Where a bare GeoJSON document carries the
spec's keys in its ``properties``, :func:`bare_geojson` says where they live.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.planning.field import FieldError


def join_loc(prefix: str, suffix: str) -> str:
    if not prefix:
        return suffix
    if not suffix:
        return prefix
    return prefix + suffix if suffix.startswith("[") else f"{prefix}.{suffix}"


@dataclass
class Ring:
    """A ring as given (closing vertex dropped) and where it sits in the document."""

    pts: np.ndarray  # (n, 2), input frame
    loc: str


def open_ring(pts: np.ndarray) -> np.ndarray:
    if len(pts) >= 2 and np.array_equal(pts[0], pts[-1]):
        return pts[:-1]
    return pts


POLYGONAL = ("Polygon", "MultiPolygon")
GEOJSON_TYPES = (*POLYGONAL, "Feature", "FeatureCollection")


def is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def position(v: Any, loc: str) -> tuple[float, float]:
    if not isinstance(v, list | tuple) or len(v) not in (2, 3) or not all(map(is_number, v)):
        raise FieldError(loc, f"a position is [lon, lat] or [lon, lat, alt], got {v!r}")
    lon, lat = float(v[0]), float(v[1])
    check_lonlat(lon, lat, loc)
    return lon, lat


def check_lonlat(lon: float, lat: float, loc: str) -> None:
    if not (math.isfinite(lon) and math.isfinite(lat)):
        raise FieldError(loc, f"coordinates must be finite, got [{lon}, {lat}]")
    if not -180.0 <= lon <= 180.0:
        raise FieldError(loc, f"longitude {lon} is outside [-180, 180]")
    if not -90.0 <= lat <= 90.0:
        raise FieldError(loc, f"latitude {lat} is outside [-90, 90] (lon/lat swapped?)")


def geojson_rings(coords: Any, loc: str) -> list[Ring]:
    if not isinstance(coords, list) or not coords:
        raise FieldError(loc, "a Polygon's coordinates are a non-empty list of rings")
    rings = []
    for j, ring in enumerate(coords):
        rloc = f"{loc}[{j}]"
        if not isinstance(ring, list):
            raise FieldError(rloc, f"a ring is a list of positions, got {type(ring).__name__}")
        pts = np.array([position(p, f"{rloc}[{k}]") for k, p in enumerate(ring)], float)
        rings.append(Ring(open_ring(pts.reshape(-1, 2)), rloc))
    return rings


def geojson_parts(
    doc: Any, loc: str, allowed: tuple[str, ...] = GEOJSON_TYPES
) -> tuple[list[list[Ring]], str]:
    """Polygon parts (exterior first, then holes) of a polygonal GeoJSON object, and the
    location of the Polygon/MultiPolygon itself."""
    if not isinstance(doc, Mapping):
        raise FieldError(loc, f"expected a GeoJSON object, got {type(doc).__name__}")
    kind = doc.get("type")
    if kind not in allowed:
        raise FieldError(
            join_loc(loc, "type"), f"expected GeoJSON {', '.join(allowed)}, got {kind!r}"
        )
    if kind == "Feature":
        return geojson_parts(doc.get("geometry"), join_loc(loc, "geometry"), POLYGONAL)
    if kind == "FeatureCollection":
        features = doc.get("features")
        if not isinstance(features, list) or len(features) != 1:
            n = len(features) if isinstance(features, list) else 0
            raise FieldError(
                join_loc(loc, "features"),
                f"expected exactly one (polygonal) feature, found {n}; "
                "list obstacles under 'obstacles'",
            )
        return geojson_parts(features[0], join_loc(loc, "features[0]"), ("Feature",))
    cloc = join_loc(loc, "coordinates")
    coords = doc.get("coordinates")
    if kind == "Polygon":
        return [geojson_rings(coords, cloc)], loc
    if not isinstance(coords, list) or not coords:
        raise FieldError(cloc, "a MultiPolygon's coordinates are a non-empty list of polygons")
    return [geojson_rings(c, f"{cloc}[{i}]") for i, c in enumerate(coords)], loc


def bare_geojson(doc: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, str]]:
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
    remap = {k: join_loc(where, k) for k in ("name", "origin", "obstacles", "sensitive_edges")}
    remap["geometry"] = ""
    return spec, remap
