"""Coverage lanes for a formation band: heading, boustrophedon cells, visiting order.

Method (all in a frame rotated so that lanes run along ``+x'``):

1. Lane region = the field's exteriors with holes filled, shrunk by the headland. Holes are
   no-spray zones, not walls: the formation flies over them with the pump off (each drone's
   pump is switched by the exact geometry later), which keeps lanes long and turns few. This
   is a deliberate departure from decomposing round holes: a pond in mid-field costs no turns.
2. Heading = direction of the longest edge of the largest exterior after merging collinear
   edges (a GeoJSON ring often carries mid-edge vertices), or given: lanes parallel to the
   longest edge minimise the number of turns for near-convex fields.
3. Bands of width ``B = N·w`` tile the region across ``y'``, the first aligned to the lowest
   edge (so a rectangle of height ``k·B`` is tiled exactly, to ``BAND_TOLERANCE``) and the last
   flush with the highest: the remainder becomes an overlap with the previous band, where the
   drones whose lines that band already sprayed keep the pump off (``fresh``), rather than a
   missed strip. A field narrower than one band gets one band centred on it. With an
   ``inset`` (a swath overlap, :func:`fitted_spacing`) the bands tile the width less the
   inset at each side, which is a whole number of line spacings: a flush last band's lines
   then fall on the previous band's.
4. A band's lanes are where its drones' lines cross the region: the union over the drone
   lines of each line ∩ region, as ``x'`` intervals; intervals closer than ``B`` are joined
   (crossing a narrow notch with the pumps off beats two more turns), wider gaps split the
   band. So a lane never spans a gap of the field wider than a band (an E-shaped field gets
   one lane per tooth), and a drone line is in the field wherever its lane is flown with the
   pump on.
5. Cells (boustrophedon cell decomposition, Choset 2000): lanes of neighbouring bands that
   overlap in ``x'`` one-to-one belong to one cell; a split or a merge starts new cells.
   Within a cell lanes alternate direction. Cells are visited greedily, nearest entry first
   (each cell may be entered at its first or last lane, at either end).
6. Between consecutive lanes of one cell whose ends differ by at most ``B/2`` both ends are
   pushed out to the farther one, so the turn is a clean semicircle of radius ``B/2``; ends
   further apart are left where they are and joined by a straight transit instead of flying
   a long leg outside the field.

With no headland the turns lie beyond the lane ends, outside the field by up to ``B/2`` (the
geofence must allow it). The headland strip (``headland > 0``) is left unsprayed by the
lanes and reported as ``headland_area``.

The band for a plan (:func:`plan_band`): lines one swath apart, or with ``swath_overlap_m`` > 0
spaced evenly across the field so that neighbours overlap by at least that and the outer swaths
hang half of it past the edges (:func:`fitted_spacing`). A line the flush band shares with the
previous one is stale up to half the overlap into the fresh strip (it still overlaps only by
design).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon

from gcs.planning.errors import PlanningError
from gcs.planning.field import Field, FieldError
from gcs.planning.formation import band_width, formation_offsets, swath_width
from gcs.planning.plan import PlanParams


@dataclass(frozen=True)
class LaneSegment:
    """One pass of the band centre from ``start`` to ``end`` (ENU metres)."""

    index: int  # visiting order
    cell: int
    band: int  # band number across the field (0 = lowest y')
    start: tuple[float, float]
    end: tuple[float, float]
    spray_span: tuple[float, float]  # x' interval of the field inside this band piece
    fresh: tuple[float, float]  # y' interval not sprayed by another band: pump off outside


@dataclass(frozen=True)
class LanePlan:
    """Lanes in visiting order and the frame they were made in."""

    heading: float  # rad, ENU, direction of +x'
    band_width: float
    lanes: tuple[LaneSegment, ...]
    cell_count: int
    region_area: float
    headland_area: float

    def to_lane_frame(self, xy: np.ndarray) -> np.ndarray:
        """ENU (…, 2) → lane frame (x' along lanes, y' across)."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([c * x + s * y, -s * x + c * y], axis=-1)

    def from_lane_frame(self, xy: np.ndarray) -> np.ndarray:
        """Lane frame (…, 2) → ENU."""
        c, s = math.cos(self.heading), math.sin(self.heading)
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def _parts(geom: Polygon | MultiPolygon) -> list[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon) and not g.is_empty]


def filled(boundary: Polygon | MultiPolygon) -> Polygon | MultiPolygon:
    """The boundary with its holes filled."""
    return shapely.union_all([Polygon(p.exterior) for p in _parts(boundary)])


def longest_edge_heading(boundary: Polygon | MultiPolygon) -> float:
    """Direction [rad, ENU, in (−π/2, π/2]] of the longest edge of the largest exterior."""
    largest = max(_parts(boundary), key=lambda p: p.area)
    # Merge collinear edges: simplify drops vertices that lie within a centimetre of the line.
    ring = np.asarray(largest.exterior.simplify(0.01).coords)
    d = np.diff(ring, axis=0)
    k = int(np.argmax(np.hypot(d[:, 0], d[:, 1])))
    ang = math.atan2(d[k, 1], d[k, 0])
    # A lane direction is an axis, not a vector: fold into (−π/2, π/2].
    if ang <= -math.pi / 2:
        ang += math.pi
    elif ang > math.pi / 2:
        ang -= math.pi
    return ang


BAND_TOLERANCE = 0.05  # m: a field this much wider than k bands still gets k bands


def lane_region(boundary: Polygon | MultiPolygon, headland: float = 0.0) -> Polygon | MultiPolygon:
    """The region lanes are laid over: the field with holes filled, less the headland."""
    region = filled(boundary)
    if headland > 0:
        region = region.buffer(-headland, join_style="mitre")
    if region.is_empty or region.area <= 0:
        raise FieldError("params.headland", f"a headland of {headland} m leaves no field to spray")
    return region


def field_height(
    boundary: Polygon | MultiPolygon, heading: float | None = None, headland: float = 0.0
) -> float:
    """Width [m] of the lane region across the lanes (``heading`` as :func:`plan_lanes`)."""
    ang = longest_edge_heading(boundary) if heading is None else float(heading)
    rot = affinity.rotate(lane_region(boundary, headland), -ang, origin=(0, 0), use_radians=True)
    return float(rot.bounds[3] - rot.bounds[1])


FIT_MIN_SHARE = 0.9  # lines spread evenly only if that keeps them ≥ 0.9 of (swath − overlap)


def fitted_spacing(height: float, swath: float, overlap: float) -> tuple[float, float]:
    """Line spacing and tiling inset for lines across ``height`` whose neighbouring swaths
    overlap by at least ``overlap`` and whose outer swaths hang ``overlap``/2 past each edge.

    ``m`` lines from ``r − overlap/2`` inside one edge to as far inside the other are
    ``s = (height + overlap − swath)/(m − 1)`` apart, with the fewest ``m`` that makes
    ``s ≤ swath − overlap``: the remainder a field leaves over whole swaths is spread over
    every boundary instead of one flush band's strip; unless that puts them closer than
    ``FIT_MIN_SHARE`` of ``swath − overlap`` (few lines), when they stay that far apart. The
    inset ``r − overlap/2 − s/2`` is where the first band's edge lies inside the field
    (:func:`plan_lanes` tiles between the insets, ``m·s``, so a last band laid flush puts its
    lines on the others').
    """
    r = swath / 2
    span = height + overlap - swath  # first to last line
    step = swath - overlap
    if step <= 0:
        raise ValueError(f"an overlap of {overlap:g} m leaves no swath of {swath:g} m")
    if span <= 1e-9:
        return step, 0.0  # one line: centred by plan_lanes
    m = 1 + math.ceil(span / step - 1e-9)
    spacing = span / (m - 1)
    if spacing < FIT_MIN_SHARE * step:
        # few lines: spread, the remainder would overlap every boundary by much more than
        # asked (a field 1.1 steps wide: two lines half a step apart), so the lines stay one
        # step apart and the last band is laid flush (or one band centred on a narrow field)
        return step, 0.0
    return spacing, max(0.0, r - overlap / 2 - spacing / 2)


def plan_lanes(
    boundary: Polygon | MultiPolygon,
    band: float,
    heading: float | None = None,
    headland: float = 0.0,
    start: tuple[float, float] = (0.0, 0.0),
    line_offsets: np.ndarray | None = None,
    inset: float = 0.0,
) -> LanePlan:
    """Lanes for a band of width ``band`` over the field ``boundary`` (ENU metres).

    ``line_offsets`` are the drones' lateral offsets from the band centre (left positive);
    by default the band's centre line alone. ``inset``: the bands tile the region's width
    less this at each side (:func:`fitted_spacing`).
    """
    if not math.isfinite(band) or band <= 0:
        raise ValueError(f"band width must be a positive number of metres, got {band}")
    if heading is not None and not math.isfinite(heading):
        raise FieldError("params.lane_heading_deg", f"lane heading must be finite, got {heading}")
    region = lane_region(boundary, headland)
    headland_area = float(filled(boundary).area - region.area)
    ang = longest_edge_heading(boundary) if heading is None else float(heading)
    rot = affinity.rotate(region, -ang, origin=(0, 0), use_radians=True)
    minx, miny, maxx, maxy = rot.bounds
    if 0 < inset < (maxy - miny) / 2:
        miny, maxy = miny + inset, maxy - inset
    height = maxy - miny
    n_bands = max(1, math.ceil((height - BAND_TOLERANCE) / band))
    centres = miny + band * (np.arange(n_bands) + 0.5)
    fresh = [(c - band / 2, c + band / 2) for c in centres]
    if n_bands == 1:
        centres[0] = miny + height / 2  # narrower than a band: centre the band on it
        fresh[0] = (centres[0] - band / 2, centres[0] + band / 2)
    elif centres[-1] + band / 2 > maxy + 1e-9:
        # The last band would hang over the far edge and leave a strip up to one swath wide
        # unsprayed there; instead it is laid flush with that edge, and the pump stays off on
        # the lines that the previous band already sprayed.
        centres[-1] = maxy - band / 2
        fresh[-1] = (centres[-2] + band / 2, maxy)
    offsets = np.zeros(1) if line_offsets is None else np.asarray(line_offsets, float)

    # Lanes per band, in x' order: (x0, x1).
    pieces: list[list[tuple[float, float]]] = []
    for k in range(n_bands):
        c = float(centres[k])
        lines = shapely.MultiLineString(
            [[(minx - 1.0, c + o), (maxx + 1.0, c + o)] for o in offsets]
        )
        inside = rot.intersection(lines)
        spans = sorted(
            (g.bounds[0], g.bounds[2])
            for g in getattr(inside, "geoms", [inside])
            if not g.is_empty and g.length > 1e-6
        )
        pieces.append(_join(spans, band))

    cells = _decompose(pieces)
    c0, s0 = math.cos(ang), math.sin(ang)
    sx, sy = c0 * start[0] + s0 * start[1], -s0 * start[0] + c0 * start[1]
    ordered = _order_cells(cells, centres, (sx, sy))

    lanes: list[LaneSegment] = []
    for cell_id, cell_lanes in enumerate(ordered):
        # cell_lanes: list of (band k, x0, x1, direction +1/-1) in flying order.
        ends = [list(_lane_ends(x0, x1, d)) for _, x0, x1, d in cell_lanes]
        for j in range(len(cell_lanes) - 1):
            if abs(ends[j][1] - ends[j + 1][0]) > band / 2:
                continue  # far apart: a straight transit, not a leg outside the field
            # Push the shared turn side out to the farther of the two ends.
            d = cell_lanes[j][3]
            turn_x = max(ends[j][1], ends[j + 1][0]) if d > 0 else min(ends[j][1], ends[j + 1][0])
            ends[j][1] = turn_x
            ends[j + 1][0] = turn_x
        for (k, x0, x1, _), (xs, xe) in zip(cell_lanes, ends, strict=True):
            c = float(centres[k])
            p = np.array([[xs, c], [xe, c]])
            enu = np.stack([c0 * p[:, 0] - s0 * p[:, 1], s0 * p[:, 0] + c0 * p[:, 1]], axis=1)
            lanes.append(
                LaneSegment(
                    index=len(lanes),
                    cell=cell_id,
                    band=k,
                    start=(float(enu[0, 0]), float(enu[0, 1])),
                    end=(float(enu[1, 0]), float(enu[1, 1])),
                    spray_span=(float(x0), float(x1)),
                    fresh=(float(fresh[k][0]), float(fresh[k][1])),
                )
            )
    return LanePlan(
        heading=ang,
        band_width=band,
        lanes=tuple(lanes),
        cell_count=len(ordered),
        region_area=float(region.area),
        headland_area=headland_area,
    )


def _join(spans: list[tuple[float, float]], gap: float) -> list[tuple[float, float]]:
    """Merge sorted, possibly overlapping intervals whose gaps are shorter than ``gap``."""
    out: list[tuple[float, float]] = []
    for a, b in spans:
        if out and a - out[-1][1] < gap:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def _lane_ends(x0: float, x1: float, direction: int) -> tuple[float, float]:
    return (x0, x1) if direction > 0 else (x1, x0)


def _decompose(pieces: list[list[tuple[float, float]]]) -> list[list[tuple[int, float, float]]]:
    """Group band pieces into cells: one-to-one x'-overlap between neighbouring bands."""

    def overlaps(a: tuple[float, float], b: tuple[float, float]) -> bool:
        return min(a[1], b[1]) - max(a[0], b[0]) > 0

    cells: list[list[tuple[int, float, float]]] = []
    open_cell: dict[int, int] = {}  # piece index in previous band → cell id
    for k, band_pieces in enumerate(pieces):
        prev = pieces[k - 1] if k > 0 else []
        new_open: dict[int, int] = {}
        for i, piece in enumerate(band_pieces):
            below = [j for j, q in enumerate(prev) if overlaps(piece, q)]
            if len(below) == 1:
                j = below[0]
                above_of_j = [m for m, r in enumerate(band_pieces) if overlaps(r, prev[j])]
                if len(above_of_j) == 1 and j in open_cell:
                    cid = open_cell[j]
                    cells[cid].append((k, *piece))
                    new_open[i] = cid
                    continue
            cells.append([(k, *piece)])
            new_open[i] = len(cells) - 1
        open_cell = new_open
    return cells


def _order_cells(
    cells: list[list[tuple[int, float, float]]],
    centres: np.ndarray,
    start: tuple[float, float],
) -> list[list[tuple[int, float, float, int]]]:
    """Greedy nearest-entry order of cells; boustrophedon inside each (lane frame)."""
    remaining = list(range(len(cells)))
    pos = np.array(start, dtype=float)
    out: list[list[tuple[int, float, float, int]]] = []
    while remaining:
        best = None
        for cid in remaining:
            lanes = cells[cid]
            for reverse in (False, True):
                seq = lanes[::-1] if reverse else lanes
                for first_dir in (1, -1):
                    k, x0, x1 = seq[0]
                    entry = np.array([x0 if first_dir > 0 else x1, centres[k]])
                    dist = float(np.hypot(*(entry - pos)))
                    if best is None or dist < best[0] - 1e-9:
                        best = (dist, cid, reverse, first_dir)
        assert best is not None
        _, cid, reverse, direction = best
        seq = cells[cid][::-1] if reverse else cells[cid]
        flown = []
        for k, x0, x1 in seq:
            flown.append((k, x0, x1, direction))
            direction = -direction
        k, x0, x1, d = flown[-1]
        pos = np.array([x1 if d > 0 else x0, centres[k]])
        out.append(flown)
        remaining.remove(cid)
    return out


@dataclass(frozen=True)
class Band:
    """The lanes stage's output: the formation's lanes and where each drone sits in the band."""

    lanes: LanePlan
    offsets: np.ndarray  # (N, 2) lane frame (along, left) of each drone's slot
    spacing: float  # m between neighbouring drones' lines
    slot_off: np.ndarray  # (N, 2) the same offsets in ENU

    @property
    def lateral(self) -> np.ndarray:
        """(N,) each drone's line, left of the band centre [m]."""
        return self.offsets[:, 1]


def plan_band(field: Field, params: PlanParams) -> Band:
    """The lanes stage: line spacing (fitted to a swath overlap), formation offsets, lanes."""
    swath = swath_width(params.spray_radius)
    heading = None if params.lane_heading_deg is None else math.radians(params.lane_heading_deg)
    spacing, inset = swath, 0.0
    if params.swath_overlap_m > 0:
        if params.swath_overlap_m >= 0.5 * swath:
            raise PlanningError(
                f"a swath overlap of {params.swath_overlap_m:g} m is half or more of the "
                f"{swath:g} m swath: every strip would be sprayed twice"
            )
        height = field_height(field.boundary, heading, params.headland)
        spacing, inset = fitted_spacing(height, swath, params.swath_overlap_m)
    offsets = formation_offsets(params.drones, spacing)
    lanes = plan_lanes(
        field.boundary,
        band_width(params.drones, spacing),
        heading,
        params.headland,
        line_offsets=offsets[:, 1],
        inset=inset,
    )
    if not lanes.lanes:
        raise PlanningError("the field yields no lanes for this formation")
    c, s = math.cos(lanes.heading), math.sin(lanes.heading)
    fwd, left = np.array([c, s]), np.array([-s, c])
    slot_off = offsets[:, 0:1] * fwd + offsets[:, 1:2] * left  # (N, 2) ENU
    return Band(lanes=lanes, offsets=offsets, spacing=spacing, slot_off=slot_off)
