"""Gap re-fly legs: after the main passes, fly straight spray legs over what they left unsprayed.

Why. Round every obstacle the formation's drones leave their lanes (the APF's detour) and their
pumps go off; the ground in the obstacle's shadow stays unsprayed (the paper reports 0.34 %
missed; the main passes alone leave a few % on its field). So the plan is completed the way an
operator would: the main passes' coverage is predicted on a grid, and each unsprayed region
becomes straight legs along the lane direction, flown after the main passes.

Legs. A missed region (a connected set of grid cells, ``min_area`` m² or more and on average
``min_width`` m wide: a sliver along a lane edge would cost a whole swath of over-spray) is cut
into the strips of the main passes' own lane lines (``lines``: each strip is a lane line ± r,
so a leg's swath meets its neighbours' coverage edge to edge; with a swath overlap it ends
half-way to the neighbouring line), or, without lines, into
``⌈w / 2r⌉`` equal strips across its width ``w``; each strip's leg runs along its line over the
strip's extent of the region, clipped to where the drone's centre may be with the pump on
(``allowed``: field minus holes and obstacles, grown by buffers) and kept if ≥ ``min_leg`` m.
The caller switches the pump on along a leg only where enough of the spray disc is unsprayed.

Contour legs. Lane-line legs stop where their line meets an obstacle's clearance, so the
ring between their ends and the obstacle stays unsprayed; ``contour_legs`` adds one leg per
obstacle along its footprint grown by the keep-off, clipped to where the pump may be on and
trimmed to where it is wanted. It is flown with the planner's curvature-limited speed
profile (``fly_path``), and its pump is decided after the straight legs' by ``greedy_pump``:
on where the ground its disc adds is more missed than already sprayed (missed and
over-sprayed area weigh the same in the mission's figures).

Who flies them. Each region goes to the drone whose end of the main passes is nearest; each
drone flies its regions' legs in greedy nearest-endpoint order, transits included, with the
pump on along legs only. Transits go straight where the segment keeps ``clearance`` from every
obstacle, else along the grid A* path (``gcs.planning.astar``, same clearance), shortened by
string-pulling. Every straight piece is flown rest-to-rest with a trapezoidal speed profile
(``|a| ≤ a_t``, ``v ≤ speed``), so the legs keep the plan's speed and acceleration limits
exactly and a corner is a stop, not a curve. A straight leg is flown from a run-in before
its start to a run-out past its end (where the caller's ``may_fly`` allows: not into an
obstacle's keep-off ring), the pump on only between its ends: the drone is at speed where the
gap begins and ends, as a dose-controlled pump needs (off below ``pump_min_speed``). Yaw is
held (a sprayer's nozzles need no heading). The caller checks clearance and separation of the
result as for any plan, and falls back to one drone flying every leg, or to no legs, when a
check fails.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from gcs.coverage.raster import CoverageGrid, runs, stamp_pass
from gcs.planning.astar import NoPathError, OccupancyGrid, astar

TRANSIT_GRIDS = (0.5, 0.25)  # m: A* cell sizes tried in turn for a transit


@dataclass(frozen=True)
class Leg:
    """One spray leg (ENU metres): straight from ``start`` to ``end``, or along ``path``."""

    start: np.ndarray  # (2,)
    end: np.ndarray  # (2,)
    region: int
    path: np.ndarray | None = None  # (K, 2) polyline from start to end (a contour leg)

    def reversed(self) -> Leg:
        """The same leg flown the other way."""
        path = None if self.path is None else self.path[::-1].copy()
        return Leg(self.end, self.start, self.region, path)

    @property
    def length(self) -> float:
        if self.path is None:
            return float(np.linalg.norm(self.end - self.start))
        return float(np.hypot(*np.diff(self.path, axis=0).T).sum())


def contour_legs(
    footprints: Sequence[shapely.Geometry],
    offset: float,
    allowed: shapely.Geometry,
    wanted: Callable[[np.ndarray], np.ndarray],
    first_region: int,
    min_leg: float = 1.0,
    step: float = 0.25,
) -> list[Leg]:
    """Legs along each obstacle's contour ``offset`` metres out, where the pump is wanted.

    Straight legs along lane lines end where a lane meets an obstacle's clearance, so they
    cannot reach the ring between the lanes' ends and the obstacle; a drone circling the
    obstacle at the clearance sprays exactly that ring. Each contour is clipped to ``allowed``
    (where the pump may be on), sampled every ``step`` m, and trimmed to the stretch from the
    first to the last sample where ``wanted`` (True where the pump would be on); a closed
    contour is opened at its longest unwanted stretch first.
    """
    legs: list[Leg] = []
    region = first_region
    for fp in footprints:
        ring = shapely.LineString(fp.buffer(offset, quad_segs=64).exterior.coords)
        piece = ring.intersection(allowed)
        parts = [g for g in getattr(piece, "geoms", [piece]) if isinstance(g, shapely.LineString)]
        if len(parts) > 1:  # the ring's start point may split one stretch in two
            merged = shapely.line_merge(shapely.MultiLineString(parts))
            parts = list(getattr(merged, "geoms", [merged]))
        for part in parts:
            if part.length < min_leg:
                continue
            n = max(2, math.ceil(part.length / step) + 1)
            xy = np.asarray(shapely.line_interpolate_point(part, np.linspace(0, part.length, n)))
            xy = np.column_stack([shapely.get_x(xy), shapely.get_y(xy)])
            want = np.asarray(wanted(xy), bool)
            if not want.any():
                continue
            if part.is_closed and not want.all():
                # open the loop at its longest unwanted stretch: the leg then runs from the
                # first wanted sample after it round to the last one before it
                k = int(np.argmax(want[:-1]))
                w, ring_xy = np.roll(want[:-1], -k), np.roll(xy[:-1], -k, axis=0)
                edges = np.diff(np.concatenate([[0], (~w).astype(np.int8), [0]]))
                on, off = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
                j = int(np.argmax(off - on))
                order = np.concatenate([np.arange(off[j], len(w)), np.arange(0, on[j])])
                xy, want = ring_xy[order], w[order]
            if part.is_closed and want.all():
                path = xy
            else:
                idx = np.flatnonzero(want)
                path = xy[max(int(idx[0]) - 2, 0) : min(int(idx[-1]) + 2, len(xy) - 1) + 1]
            if np.hypot(*np.diff(path, axis=0).T).sum() >= min_leg:
                legs.append(Leg(path[0].copy(), path[-1].copy(), region, path))
                region += 1
    return legs


def missed_regions(
    grid: CoverageGrid,
    count: np.ndarray,
    heading: float,
    min_area: float = 2.0,
    min_width: float = 0.4,
) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """The missed regions worth a leg: connected unsprayed sprayable cells of ``min_area`` m²
    or more and on average ``min_width`` m wide across ``heading`` (a sliver along a lane
    edge costs a whole swath of over-spray to close; it is left). Each as (label, along,
    across): its cells' centres in the lane frame [m]."""
    missed = grid.sprayable & (count == 0)
    labels, n = ndimage.label(missed, structure=np.ones((3, 3), bool))
    if n == 0:
        return []
    areas = ndimage.sum_labels(missed, labels, index=np.arange(1, n + 1)) * grid.cell_area
    c, s = math.cos(heading), math.sin(heading)
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    x = grid.origin[0] + (cols + 0.5) * grid.resolution
    y = grid.origin[1] + (rows + 0.5) * grid.resolution
    along, across = x * c + y * s, -x * s + y * c
    order = np.argsort(lab, kind="stable")
    bounds = np.searchsorted(lab[order], np.arange(1, n + 2))
    out = []
    for region in np.flatnonzero(areas >= min_area) + 1:
        sel = order[bounds[region - 1] : bounds[region]]
        a, b = along[sel], across[sel]
        if areas[region - 1] / (float(a.max() - a.min()) + grid.resolution) < min_width:
            continue
        out.append((int(region), a, b))
    return out


def missed_area(
    grid: CoverageGrid,
    count: np.ndarray,
    heading: float,
    min_area: float = 2.0,
    min_width: float = 0.4,
) -> float:
    """Area [m²] of the :func:`missed_regions`: what re-fly legs can close."""
    regions = missed_regions(grid, count, heading, min_area, min_width)
    return sum(len(a) for _, a, _ in regions) * grid.cell_area


def gap_legs(
    grid: CoverageGrid,
    count: np.ndarray,
    heading: float,
    spray_radius: float,
    allowed: shapely.Geometry,
    min_area: float = 2.0,
    min_leg: float = 1.0,
    min_width: float = 0.4,
    lines: np.ndarray | None = None,
) -> list[Leg]:
    """Straight legs along ``heading`` covering the missed regions (see the module docstring)."""
    legs: list[Leg] = []
    half = 0.5 * grid.resolution
    c, s = math.cos(heading), math.sin(heading)
    for region, a, b in missed_regions(grid, count, heading, min_area, min_width):
        lo, hi = float(b.min()) - half, float(b.max()) + half
        if lines is not None and len(lines):
            # the main passes' own lane lines: a leg's swath is then exactly its lane's strip
            # and meets its neighbours' coverage edge to edge (no over-spray across lanes)
            # With a designed swath overlap the lines are closer than 2r: each strip ends
            # half-way to its neighbour's line, so no missed ground gets legs on two lines.
            every = np.sort(np.asarray(lines, float))
            half_way = 0.5 * (every[1:] + every[:-1])
            below = np.concatenate([[-np.inf], half_way])
            above = np.concatenate([half_way, [np.inf]])
            near = (every > lo - spray_radius) & (every < hi + spray_radius)
            strips = [
                (max(m - spray_radius, b0), min(m + spray_radius, b1), m)
                for m, b0, b1 in zip(every[near], below[near], above[near], strict=True)
            ]
        else:
            m = max(1, math.ceil((hi - lo) / (2.0 * spray_radius) - 1e-9))
            width = (hi - lo) / m
            strips = [(lo + k * width, lo + (k + 1) * width, lo + (k + 0.5) * width)
                      for k in range(m)]  # fmt: skip
        for b0, b1, mid in strips:
            in_strip = (b >= b0) & (b <= b1)
            if not in_strip.any():
                continue
            a0, a1 = float(a[in_strip].min()) - half, float(a[in_strip].max()) + half
            p0 = (a0 * c - mid * s, a0 * s + mid * c)
            p1 = (a1 * c - mid * s, a1 * s + mid * c)
            piece = shapely.LineString([p0, p1]).intersection(allowed)
            for part in getattr(piece, "geoms", [piece]):
                if isinstance(part, shapely.LineString) and part.length >= min_leg:
                    xy = np.asarray(part.coords)
                    legs.append(Leg(xy[0], xy[-1], int(region)))
    return _merge_on_lines(legs, heading)


def _merge_on_lines(legs: list[Leg], heading: float) -> list[Leg]:
    """Legs of two regions on one strip line that overlap (the two horns of a crescent at a
    lane's end) flown once: their union, under the first one's region."""
    c, s = math.cos(heading), math.sin(heading)
    by_line: dict[float, list[tuple[float, float, Leg]]] = {}
    for lg in legs:
        a = sorted((float(lg.start @ (c, s)), float(lg.end @ (c, s))))
        mid = round(float(-lg.start[0] * s + lg.start[1] * c), 3)
        by_line.setdefault(mid, []).append((a[0], a[1], lg))
    out: list[Leg] = []
    for mid, items in by_line.items():
        items.sort(key=lambda x: x[0])
        lo, hi, first = items[0]
        for a0, a1, lg in items[1:]:
            if a0 <= hi + 1e-6:
                hi = max(hi, a1)
                continue
            out.append(_leg_on(lo, hi, mid, c, s, first.region))
            lo, hi, first = a0, a1, lg
        out.append(_leg_on(lo, hi, mid, c, s, first.region))
    return out


def _leg_on(a0: float, a1: float, mid: float, c: float, s: float, region: int) -> Leg:
    """The leg from along-track ``a0`` to ``a1`` on the line ``mid`` across the lanes."""
    p0 = np.array([a0 * c - mid * s, a0 * s + mid * c])
    p1 = np.array([a1 * c - mid * s, a1 * s + mid * c])
    return Leg(p0, p1, region)


def greedy_pump(
    grid: CoverageGrid,
    covered: np.ndarray,
    pos: np.ndarray,
    may: np.ndarray,
    radius: float,
    window: int = 5,
) -> np.ndarray:
    """Pump state along one re-fly track: on where it sprays more missed ground than it
    sprays twice.

    Missed and over-sprayed area weigh the same in the mission's figures. Each sample's
    gain is the ground its disc adds to the previous sample's (the crescent ahead): +1 per
    unsprayed sprayable cell, −1 per sprayed one; ground beside an obstacle counts for
    neither. The gain is summed over ``window`` samples (on a curve the outer side sweeps
    more than the inner one, and a per-sample rule flickers) and the pump is on (where
    ``may``) where that sum is positive. ``covered`` (ny, nx) bool is updated in place, so
    later tracks see what this one sprayed.
    """
    on = np.zeros(len(pos), bool)
    if not may.any():
        return on
    res = grid.resolution
    rr = int(np.ceil(radius / res))
    dy, dx = np.mgrid[-rr : rr + 1, -rr : rr + 1]
    keep = (dx * dx + dy * dy) * res * res <= radius * radius
    dy, dx = dy[keep], dx[keep]
    ny, nx = grid.shape
    rc = grid.cell_of(pos)
    r, c = rc[:, :1] + dy[None], rc[:, 1:] + dx[None]  # (M, D) disc cells of every sample
    ok = (r >= 0) & (r < ny) & (c >= 0) & (c < nx)
    r, c = np.clip(r, 0, ny - 1), np.clip(c, 0, nx - 1)
    ok &= grid.sprayable[r, c]
    # cells of disc k outside disc k − 1 (the whole disc at a run's first sample)
    cx = grid.origin[0] + (c + 0.5) * res
    cy = grid.origin[1] + (r + 0.5) * res
    prev = np.vstack([pos[:1] + 2 * radius + 1.0, pos[:-1]])
    ahead = np.hypot(cx - prev[:, :1], cy - prev[:, 1:2]) > radius
    gain = ((ok & ahead) * np.where(covered[r, c], -1, 1)).sum(axis=1)
    summed = np.convolve(np.where(may, gain, 0), np.ones(window), mode="same")
    on = may & (summed > 0)
    for a, b in runs(on):
        stamp = np.zeros(grid.shape, np.int16)
        stamp_pass(grid, pos[a:b], radius, stamp)
        covered |= (stamp > 0) & grid.sprayable
    return on


def trapezoid(length: float, v_max: float, a: float, dt: float) -> tuple[np.ndarray, ...]:
    """Rest-to-rest motion over ``length``: (t, s, v, a) samples every ``dt`` (t from 0)."""
    if length <= 1e-9:
        z = np.zeros(1)
        return z, z, z, z
    t_acc = v_max / a
    if a * t_acc**2 >= length:  # triangular: never reaches v_max
        t_acc = math.sqrt(length / a)
        v_top, t_flat = a * t_acc, 0.0
    else:
        v_top, t_flat = v_max, (length - a * t_acc**2) / v_max
    total = 2 * t_acc + t_flat
    steps = max(1, math.ceil(total / dt))
    t = np.linspace(0.0, total, steps + 1)
    t1, t2 = t_acc, t_acc + t_flat
    s = np.where(
        t < t1,
        0.5 * a * t**2,
        np.where(t < t2, 0.5 * a * t1**2 + v_top * (t - t1), length - 0.5 * a * (total - t) ** 2),
    )
    v = np.where(t < t1, a * t, np.where(t < t2, v_top, a * (total - t)))
    acc = np.where(t < t1, a, np.where(t < t2, 0.0, -a))
    return t, np.clip(s, 0.0, length), np.clip(v, 0.0, v_top), acc


class Transits:
    """Obstacle-clear straight or A* polylines between two points."""

    def __init__(
        self,
        obstacles: shapely.Geometry,
        clearance: float,
        bounds: tuple[float, float, float, float],
        circles: tuple[np.ndarray, np.ndarray],
        polygons: Sequence[shapely.Geometry],
    ) -> None:
        self.grown = obstacles.buffer(clearance) if not obstacles.is_empty else obstacles
        shapely.prepare(self.grown)
        self._grids: dict[float, OccupancyGrid] = {}
        self._args = (circles, polygons, clearance, bounds)

    def clear(self, a: np.ndarray, b: np.ndarray) -> bool:
        if self.grown.is_empty:
            return True
        return not self.grown.intersects(shapely.LineString([a, b]))

    def path(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(K, 2) polyline from a to b; raises NoPathError if there is none.

        A* runs on a 0.5 m grid, then on a 0.25 m one where the coarse grid cannot resolve
        the way (no path, both ends in one cell, or its end pieces cut a grown obstacle):
        between two obstacles close together every coarse cell may count as occupied.
        """
        if np.linalg.norm(np.subtract(b, a)) < 1e-6 or self.clear(a, b):
            return np.array([a, b], float)  # already there (a leg that starts where one ends)
        why = ""
        for resolution in TRANSIT_GRIDS:
            if resolution not in self._grids:
                (centres, radii), polygons, clearance, bounds = self._args
                self._grids[resolution] = OccupancyGrid.from_obstacles(
                    centres, radii, polygons, clearance, resolution, bounds
                )
            try:
                pts = astar(self._grids[resolution], a, b)
            except NoPathError as e:  # walled off at this cell size: a finer grid may pass
                why = str(e)
                continue
            if len(pts) < 2:  # both ends in one cell, the segment still not clear
                why = "the ends are closer than the A* grid resolves"
                continue
            pts[0], pts[-1] = a, b
            if not (self.clear(pts[0], pts[1]) and self.clear(pts[-2], pts[-1])):
                why = "the A* path's end pieces are not clear"
                continue
            break
        else:
            raise NoPathError(why)
        # string pulling: from each kept point, jump to the farthest point still in view
        out, i = [pts[0]], 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and not self.clear(pts[i], pts[j]):
                j -= 1
            out.append(pts[j])
            i = j
        return np.asarray(out)


@dataclass
class Extension:
    """Samples appended to one drone: positions, velocities, accelerations, pump."""

    pos: np.ndarray  # (K, 2)
    vel: np.ndarray
    acc: np.ndarray
    spray: np.ndarray  # (K,) bool: on a leg and moving
    contour: np.ndarray | None = None  # (K,) bool: on a contour leg (default: nowhere)

    def __post_init__(self) -> None:
        if self.contour is None:
            self.contour = np.zeros(len(self.pos), bool)


# (points (P, 2), speed) → positions, velocities, accelerations every dt after the start
PathFlyer = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def leg_ends(
    lg: Leg, run_in: float = 0.0, may_fly: Callable[[np.ndarray], bool] | None = None
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Where a leg is flown from and to, and the span [m from there] the pump is on: a
    straight leg ``run_in`` metres longer at each end where ``may_fly`` allows that point."""
    a, b, span = lg.start, lg.end, (0.0, lg.length)
    if lg.path is None and run_in > 0.0 and lg.length > 1e-6:
        u = (lg.end - lg.start) / lg.length
        before, after = lg.start - run_in * u, lg.end + run_in * u
        if may_fly is None or may_fly(before):
            a, span = before, (run_in, run_in + lg.length)
        if may_fly is None or may_fly(after):
            b = after
    return a, b, span


def fly_legs(
    start: np.ndarray,
    legs: Sequence[Leg],
    transits: Transits,
    speed: float,
    accel: float,
    dt: float,
    transit_speed: float | None = None,
    fly_path: PathFlyer | None = None,
    run_in: float = 0.0,
    may_fly: Callable[[np.ndarray], bool] | None = None,
) -> Extension:
    """One drone from ``start`` over ``legs`` in greedy nearest-endpoint order (legs at
    ``speed``, transits at ``transit_speed``, default ``speed``). Contour legs are flown by
    ``fly_path`` (the planner's curvature-limited speed profile).

    A straight leg is flown from ``run_in`` metres before its start to as far past its end,
    on its own line, where ``may_fly`` allows that point, with the pump on only between its
    ends: a leg flown rest to rest is slow at both ends, where a dose-controlled pump stays
    off (below ``PlanParams.pump_min_speed``)."""
    todo = list(legs)
    here = np.asarray(start, float)
    # (from, to, pump-on span along the piece in metres or None, contour polyline)
    pieces: list[tuple[np.ndarray, np.ndarray, tuple[float, float] | None, np.ndarray | None]]
    pieces = []
    while todo:
        d = [min(np.linalg.norm(lg.start - here), np.linalg.norm(lg.end - here)) for lg in todo]
        lg = todo.pop(int(np.argmin(d)))
        if np.linalg.norm(lg.end - here) < np.linalg.norm(lg.start - here):
            lg = lg.reversed()
        a, b, span = leg_ends(lg, run_in, may_fly)
        path = transits.path(here, a)
        pieces += [(p, q, None, None) for p, q in itertools.pairwise(path)]
        pieces.append((a, b, span, lg.path))
        here = b
    chunks: list[tuple[np.ndarray, ...]] = []
    for p, q, span, poly in pieces:
        if poly is not None:
            if fly_path is None:
                raise ValueError("a contour leg needs fly_path")
            pos, vel, acc = fly_path(poly, speed)
            v = np.linalg.norm(vel, axis=1)
            chunks.append((pos, vel, acc, v > 0.2, np.ones(len(pos), bool)))
            continue
        length = float(np.linalg.norm(q - p))
        if length < 1e-6:
            continue
        u = (q - p) / length
        top = speed if span is not None else (transit_speed or speed)
        _, s, v, a = trapezoid(length, top, accel, dt)
        s, v, a = s[1:], v[1:], a[1:]  # the first sample is the previous piece's last
        on = np.zeros(len(s), bool)
        if span is not None:
            on = (v > 0.2) & (s >= span[0] - 1e-9) & (s <= span[1] + 1e-9)
        straight = (p + s[:, None] * u, v[:, None] * u, a[:, None] * u, on)
        chunks.append((*straight, np.zeros(len(s), bool)))
    if not chunks:
        e = np.zeros((0, 2))
        return Extension(e, e, e, np.zeros(0, bool), np.zeros(0, bool))
    return Extension(*(np.concatenate(c) for c in zip(*chunks, strict=True)))


def assign(legs: Sequence[Leg], ends: np.ndarray) -> list[list[Leg]]:
    """Regions to drones, balancing the work: the largest region first, each to the drone
    that would finish it soonest (its work so far + the distance from where it last was +
    the region's leg length, all in metres); that drone then is at the region."""
    n = len(ends)
    out: list[list[Leg]] = [[] for _ in range(n)]
    regions: dict[int, list[Leg]] = {}
    for lg in legs:
        regions.setdefault(lg.region, []).append(lg)
    load = np.zeros(n)
    where = np.asarray(ends, float).copy()
    order = sorted(regions.values(), key=lambda g: -sum(_length(lg) for lg in g))
    for group in order:
        centre = np.mean([0.5 * (lg.start + lg.end) for lg in group], axis=0)
        work = sum(_length(lg) for lg in group)
        cost = load + np.linalg.norm(where - centre, axis=1) + work
        i = int(np.argmin(cost))
        out[i] += group
        load[i], where[i] = cost[i], centre
    return out


def _length(lg: Leg) -> float:
    return lg.length


__all__ = [
    "Extension",
    "Leg",
    "Transits",
    "assign",
    "contour_legs",
    "fly_legs",
    "gap_legs",
    "greedy_pump",
    "leg_ends",
    "missed_area",
    "missed_regions",
    "trapezoid",
]
