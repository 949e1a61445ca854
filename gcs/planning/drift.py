"""Downwind buffers along sensitive edges: where the pump stays off so drift does not cross.

A field may mark edges where spray must not drift — a stream, a road, a neighbour's crop, bee
hives — each a polyline in the field's frame with a buffer ``b`` [m]. When the wind blows
toward such an edge, the ground within ``b`` of it is not sprayed.

Toward. Each segment of an edge has an *outward* unit normal ``n``: from the field toward the
segment (for a segment off the field, from the field's nearest point to its midpoint; for one
on or inside the boundary, the side of it the field is not on, or for a segment with field on
both sides, either). With the wind blowing toward ``ŵ`` (unit, ENU; meteorological
``from`` degrees, clockwise from north, turned round), the segment is downwind when
``ŵ·n > −sin 10°``: a wind along the edge counts too, as gusts turn it by that much. An unknown
direction, or a wind under ``CALM_M_S`` whose direction means little, makes every segment
downwind: the buffer is kept everywhere.

Zone. The union of ``segment.buffer(b)`` over downwind segments: the ground to leave
unsprayed (``Field.sprayable`` excludes it, so the coverage figures do not count it missed).
The pump is off where the drone's centre is within that zone grown by the spray radius plus
the planner's spray-off buffer, as for holes. The planner applies the zone of the plan's
``wind_from_deg`` (all edges without one); the runtime re-checks each tick against the wind
the vehicles estimate, so an edge that turns downwind during the flight gets its buffer too.
Pure functions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Point
from shapely.ops import nearest_points

TOWARD_COS = -math.sin(math.radians(10.0))  # ŵ·n above this: the segment is downwind
CALM_M_S = 1.0  # below this the wind's direction is not trusted: every edge gets its buffer


def wind_toward(wind_from_deg: float) -> np.ndarray:
    """Unit ENU vector the wind blows toward, from the meteorological direction it comes
    from (degrees clockwise from north)."""
    a = math.radians(wind_from_deg)
    return np.array([-math.sin(a), -math.cos(a)])


def wind_from_deg_of(wind_enu: Sequence[float]) -> float | None:
    """The meteorological direction [deg] of an ENU wind velocity (where the air goes), or
    None when it is calm (under ``CALM_M_S``) or unknown."""
    e, n = float(wind_enu[0]), float(wind_enu[1])
    if not (math.isfinite(e) and math.isfinite(n)) or math.hypot(e, n) < CALM_M_S:
        return None
    return math.degrees(math.atan2(-e, -n)) % 360.0


def outward_normals(line: np.ndarray, field_geom: shapely.Geometry) -> np.ndarray:
    """(K − 1, 2) unit normals of a polyline's segments, pointing away from the field."""
    pts = np.asarray(line, float)
    d = np.diff(pts, axis=0)
    length = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-12)
    u = np.column_stack([-d[:, 1], d[:, 0]]) / length[:, None]  # left of each segment
    mids = 0.5 * (pts[1:] + pts[:-1])
    out = np.empty_like(u)
    for k, (m, n) in enumerate(zip(mids, u, strict=True)):
        mid = Point(m)
        if field_geom.distance(mid) > 1e-6:  # off the field: away from its nearest point
            q = nearest_points(field_geom, mid)[0]
            v = np.array([m[0] - q.x, m[1] - q.y])
            out[k] = v / np.hypot(*v)
            continue
        probe = max(1e-3, min(0.5, 0.25 * float(length[k])))
        left_in = field_geom.covers(Point(m + probe * n))
        out[k] = -n if left_in else n
    return out


def downwind(normals: np.ndarray, wind_from_deg: float | None) -> np.ndarray:
    """(K − 1,) bool: segments the wind blows toward (all when the direction is unknown)."""
    if wind_from_deg is None:
        return np.ones(len(normals), bool)
    return normals @ wind_toward(wind_from_deg) > TOWARD_COS


def drift_zone(
    lines: Sequence[np.ndarray],
    normals: Sequence[np.ndarray],
    buffers: Sequence[float],
    wind_from_deg: float | None,
    grow: float = 0.0,
) -> shapely.Geometry:
    """Union of the downwind segments' buffers (each edge's ``b`` plus ``grow``); empty when
    no edge is downwind."""
    parts = []
    for line, nrm, b in zip(lines, normals, buffers, strict=True):
        pts = np.asarray(line, float)
        for k in np.flatnonzero(downwind(np.asarray(nrm, float), wind_from_deg)):
            parts.append(LineString(pts[k : k + 2]).buffer(b + grow))
    return shapely.union_all(parts) if parts else shapely.Polygon()


__all__ = [
    "CALM_M_S",
    "downwind",
    "drift_zone",
    "outward_normals",
    "wind_from_deg_of",
    "wind_toward",
]
