"""Grid A*: the classic baseline the improved APF planner is benchmarked against.

What it computes
----------------
A shortest path on an occupancy grid between two points in local ENU metres, and a route
through a list of waypoints made of one such path per leg. The paths are what a textbook grid
planner produces: cell centre to cell centre, 8-connected, optimal in grid length and
visibly jagged. It is meant to be a fair, competent baseline, so nothing is deliberately slow
or sloppy, but there is no any-angle search or smoothing either, because the comparison is
with *grid* A*.

Choices
-------
* **Occupancy.** Each circle (centre, radius) and each shapely polygon is inflated by
  ``clearance``. A cell is blocked when its closed square comes within the inflated obstacle
  (distance ≤ radius + clearance for circles, ``shapely.dwithin`` for polygons). That is
  more conservative than testing the cell centre, and it is what makes the result safe: every
  path segment lies in the union of free cells, so **every point of the path**, not just its
  vertices, is more than ``clearance`` from every obstacle. The cost is up to half a cell
  diagonal (0.35 m at 0.5 m/cell) of extra effective clearance. Anything outside ``bounds``
  is blocked.
* **Connectivity.** 8-connected moves costing 1 (straight) and √2 (diagonal) cells. A
  diagonal move is allowed only if both orthogonally adjacent cells are free (no corner
  cutting), so the segment never crosses a blocked cell, even at a corner.
* **Heuristic.** Octile distance ``(dx + dy) + (√2 − 2)·min(dx, dy)``, the exact cost on
  an empty grid, so it is admissible and consistent and the path is optimal on the grid.
  Each cell is expanded at most once (closed set plus lazy deletion of stale heap entries).
* **Tie-breaking.** Open-list entries are ``(f, h, cell)``. When f is equal, the entry with
  the smaller h, and so the larger g (deeper), is expanded first, which avoids expanding the
  many equal-f cells of open ground. The flat cell index breaks the remaining ties, so the
  result is deterministic. Costs are kept as exact integer counts of straight and diagonal
  moves, so equal f-values are bit-identical. With float sums, ULP noise split the ties: a
  160 m diagonal leg expanded 18.7k cells instead of 287.
* **Start and goal.** Each is snapped to the free cell whose centre is nearest (Euclidean).
  That is the cell containing the point whenever that cell is free. When a point lies in its
  own free cell, the path's end vertex is the exact point rather than the cell centre. That
  is still collision-free, because the segment to the adjacent cell centre stays in free
  cells. When a point had to be snapped, the path ends at the snapped cell's centre. If there
  is no free cell, or the goal cell cannot be reached from the start cell,
  :class:`NoPathError` (a ``ValueError``) is raised and the message names both points.
* **Implementation.** Plain Python with :mod:`heapq`, using flat arrays for g, parent and the
  closed set over a grid padded by one blocked cell, so neighbours are ``index ± offset``
  and need no bounds checks. The occupancy grid itself is built with vectorised numpy and
  shapely.

:func:`astar_route` builds one grid and plans *every* leg on it, including legs whose
straight segment happens to be clear, because that is what a grid planner does.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from shapely.geometry.base import BaseGeometry

__all__ = ["NoPathError", "OccupancyGrid", "astar", "astar_route", "astar_waypoints"]

_SQRT2 = math.sqrt(2.0)

Bounds = tuple[float, float, float, float]


class NoPathError(ValueError):
    """No collision-free grid path joins start and goal (or the grid has no free cell)."""


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Blocked/free cells of a regular grid in ENU metres.

    ``blocked[i, j]`` is the cell spanning ``x ∈ [x0 + j·res, x0 + (j+1)·res]`` and
    ``y ∈ [y0 + i·res, y0 + (i+1)·res]``: row ``i`` goes with y, column ``j`` with x, and
    ``origin = (x0, y0)`` is the lower-left corner of cell (0, 0).
    """

    blocked: np.ndarray  # (ny, nx) bool
    origin: tuple[float, float]  # (x0, y0) [m]
    resolution: float  # cell edge [m/cell]

    def __post_init__(self) -> None:
        blocked = np.array(self.blocked, dtype=bool)  # private copy
        if blocked.ndim != 2 or blocked.size == 0:
            raise ValueError(f"blocked must be a non-empty 2-D array, got shape {blocked.shape}")
        blocked.setflags(write=False)
        res = float(self.resolution)
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {res}")
        x0, y0 = (float(v) for v in self.origin)
        if not (math.isfinite(x0) and math.isfinite(y0)):
            raise ValueError(f"origin must be finite, got {self.origin}")
        object.__setattr__(self, "blocked", blocked)
        object.__setattr__(self, "origin", (x0, y0))
        object.__setattr__(self, "resolution", res)

    @classmethod
    def from_obstacles(
        cls,
        circles: np.ndarray | Sequence[Sequence[float]] | None,
        radii: np.ndarray | Sequence[float] | None,
        polygons: Iterable[BaseGeometry] | None,
        clearance: float,
        resolution: float,
        bounds: Bounds,
    ) -> OccupancyGrid:
        """Rasterise circles (centres (M, 2), radii (M,)) and polygons, inflated by clearance.

        The grid starts at ``(xmin, ymin)`` and has ``ceil(extent / resolution)`` cells per
        axis, so it covers ``bounds``, extending past ``xmax``/``ymax`` by less than one cell
        when the extent is not a whole number of cells. A cell is blocked when its closed
        square is within ``clearance`` of an obstacle. See the module docstring for why.
        """
        xmin, ymin, xmax, ymax = (float(v) for v in bounds)
        res = float(resolution)
        c = float(clearance)
        if not all(math.isfinite(v) for v in (xmin, ymin, xmax, ymax)):
            raise ValueError(f"bounds must be finite, got {bounds}")
        if not (xmax > xmin and ymax > ymin):
            raise ValueError(
                f"bounds must be (xmin, ymin, xmax, ymax) with max > min, got {bounds}"
            )
        if not (math.isfinite(res) and res > 0):
            raise ValueError(f"resolution must be a positive number of metres, got {resolution}")
        if not (math.isfinite(c) and c >= 0):
            raise ValueError(f"clearance must be a non-negative number of metres, got {clearance}")
        centers, rad = _check_circles(circles, radii)

        nx = max(1, math.ceil((xmax - xmin) / res - 1e-9))
        ny = max(1, math.ceil((ymax - ymin) / res - 1e-9))
        blocked = np.zeros((ny, nx), dtype=bool)
        xc = xmin + (np.arange(nx) + 0.5) * res  # cell-centre coordinates
        yc = ymin + (np.arange(ny) + 0.5) * res
        half = 0.5 * res

        # Circles: distance from the centre to the nearest point of each cell square, within
        # the window of cells the inflated disc can touch.
        for (cx, cy), r in zip(centers, rad, strict=True):
            reach = r + c
            (i0, i1), (j0, j1) = (
                _window(cy - reach, cy + reach, ymin, res, ny),
                _window(cx - reach, cx + reach, xmin, res, nx),
            )
            if i0 >= i1 or j0 >= j1:
                continue
            dx = np.maximum(np.abs(xc[j0:j1] - cx) - half, 0.0)
            dy = np.maximum(np.abs(yc[i0:i1] - cy) - half, 0.0)
            blocked[i0:i1, j0:j1] |= dy[:, None] ** 2 + dx[None, :] ** 2 <= reach * reach

        # Polygons (any shapely geometry): exact square-to-geometry distance, vectorised.
        for k, geom in enumerate(() if polygons is None else polygons):
            if not isinstance(geom, BaseGeometry):
                raise TypeError(f"polygons[{k}] is {type(geom).__name__}, not a shapely geometry")
            if geom.is_empty:
                continue
            gx0, gy0, gx1, gy1 = geom.bounds
            (i0, i1), (j0, j1) = (
                _window(gy0 - c, gy1 + c, ymin, res, ny),
                _window(gx0 - c, gx1 + c, xmin, res, nx),
            )
            if i0 >= i1 or j0 >= j1:
                continue
            jj, ii = np.meshgrid(np.arange(j0, j1), np.arange(i0, i1))
            boxes = shapely.box(
                xmin + jj * res, ymin + ii * res, xmin + (jj + 1) * res, ymin + (ii + 1) * res
            )
            blocked[i0:i1, j0:j1] |= _near(geom, boxes, c)

        return cls(blocked=blocked, origin=(xmin, ymin), resolution=res)

    # -- geometry ------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx): rows along y, columns along x."""
        return self.blocked.shape  # type: ignore[return-value]

    @property
    def free(self) -> np.ndarray:
        """(ny, nx) bool, True where a path may go."""
        return ~self.blocked

    @property
    def bounds(self) -> Bounds:
        """(xmin, ymin, xmax, ymax) actually covered by the cells [m]."""
        ny, nx = self.shape
        x0, y0 = self.origin
        return (x0, y0, x0 + nx * self.resolution, y0 + ny * self.resolution)

    def cell_index(self, xy: np.ndarray | Sequence[float]) -> np.ndarray:
        """Integer (i, j) of the cell containing each point (..., 2); may be out of range."""
        p = np.asarray(xy, dtype=float)
        x0, y0 = self.origin
        j = np.floor((p[..., 0] - x0) / self.resolution)
        i = np.floor((p[..., 1] - y0) / self.resolution)
        return np.stack([i, j], axis=-1).astype(np.int64)

    def cell_center(self, ij: np.ndarray | Sequence[int]) -> np.ndarray:
        """World (x, y) [m] of the centres of cells (..., 2) given as (i, j)."""
        c = np.asarray(ij, dtype=float)
        x0, y0 = self.origin
        return np.stack(
            [x0 + (c[..., 1] + 0.5) * self.resolution, y0 + (c[..., 0] + 0.5) * self.resolution],
            axis=-1,
        )

    def contains_cell(self, ij: np.ndarray | Sequence[int]) -> bool:
        """Whether (i, j) lies inside the grid."""
        i, j = (int(v) for v in ij)
        ny, nx = self.shape
        return 0 <= i < ny and 0 <= j < nx

    def nearest_free_cell(self, xy: np.ndarray | Sequence[float]) -> tuple[int, int]:
        """The free cell whose centre is nearest to ``xy``: its own cell if that is free."""
        p = np.asarray(xy, dtype=float)
        ij = self.cell_index(p)
        if self.contains_cell(ij) and not self.blocked[ij[0], ij[1]]:
            return int(ij[0]), int(ij[1])
        free_ij = np.argwhere(~self.blocked)
        if free_ij.shape[0] == 0:
            raise NoPathError(
                f"the {self.shape[0]}×{self.shape[1]} grid has no free cell: the obstacles and "
                "clearance cover the whole area"
            )
        d2 = np.sum((self.cell_center(free_ij) - p) ** 2, axis=1)
        i, j = free_ij[int(np.argmin(d2))]
        return int(i), int(j)

    # -- search support --------------------------------------------------------------------

    @cached_property
    def _padded_free(self) -> bytearray:
        """Flat free flags of the grid padded by one blocked cell per side (row width nx+2)."""
        padded = np.zeros((self.shape[0] + 2, self.shape[1] + 2), dtype=np.uint8)
        padded[1:-1, 1:-1] = ~self.blocked
        return bytearray(padded.tobytes())


def astar(
    grid: OccupancyGrid,
    start_xy: np.ndarray | Sequence[float],
    goal_xy: np.ndarray | Sequence[float],
) -> np.ndarray:
    """Shortest 8-connected grid path from start to goal, as (K, 2) world points [m].

    Start and goal are snapped to the nearest free cell. Interior vertices are cell centres,
    and the end vertices are the exact points whenever those lie in a free cell. Consecutive
    vertices are never equal, so a start and goal in the same cell give K ≤ 2.

    Raises :class:`NoPathError` if the grid has no free cell or the goal is unreachable.
    """
    start = _as_point(start_xy, "start_xy")
    goal = _as_point(goal_xy, "goal_xy")
    s_ij = grid.nearest_free_cell(start)
    t_ij = grid.nearest_free_cell(goal)

    ny, nx = grid.shape
    width = nx + 2
    s = (s_ij[0] + 1) * width + s_ij[1] + 1
    t = (t_ij[0] + 1) * width + t_ij[1] + 1
    flat = _search(grid._padded_free, width, s, t)
    if flat is None:
        raise NoPathError(
            f"no collision-free path from start ({start[0]:.3f}, {start[1]:.3f}) m "
            f"(cell {s_ij}) to goal ({goal[0]:.3f}, {goal[1]:.3f}) m (cell {t_ij}) on the "
            f"{ny}×{nx} grid at {grid.resolution:g} m/cell: the goal is walled off from the "
            "start by obstacles (inflated by the clearance) or the area bounds"
        )
    i, j = np.divmod(np.asarray(flat, dtype=np.int64), width)
    cells = np.stack([i - 1, j - 1], axis=1)
    if cells.shape[0] == 1:
        cells = np.repeat(cells, 2, axis=0)
    path = grid.cell_center(cells)
    if tuple(grid.cell_index(start)) == s_ij:
        path[0] = start
    if tuple(grid.cell_index(goal)) == t_ij:
        path[-1] = goal
    return _drop_repeats(path)


def astar_waypoints(
    grid: OccupancyGrid, waypoints: np.ndarray | Sequence[Sequence[float]]
) -> np.ndarray:
    """A* on one grid for each consecutive waypoint pair, concatenated (K, 2) [m].

    A leg's first point is the previous leg's last point (snapping is deterministic), so it
    is dropped, and the route has no consecutive duplicate points.
    """
    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[1] != 2 or wp.shape[0] < 1:
        raise ValueError(f"waypoints must have shape (W, 2) with W ≥ 1, got {wp.shape}")
    if not np.all(np.isfinite(wp)):
        raise ValueError("waypoints must be finite")
    if wp.shape[0] == 1:
        return astar(grid, wp[0], wp[0])
    legs = [astar(grid, a, b) for a, b in itertools.pairwise(wp)]
    return _drop_repeats(np.concatenate(legs, axis=0))


def astar_route(
    waypoints: np.ndarray | Sequence[Sequence[float]],
    circles: np.ndarray | Sequence[Sequence[float]] | None,
    radii: np.ndarray | Sequence[float] | None,
    polygons: Iterable[BaseGeometry] | None,
    clearance: float,
    resolution: float,
    bounds: Bounds,
) -> np.ndarray:
    """Grid A* route through waypoints (W, 2) around inflated obstacles, as (K, 2) [m].

    Builds one :class:`OccupancyGrid` from the obstacles and plans every leg on it. Pass
    the same ``clearance``, ``resolution`` and ``bounds`` the other planner gets. Raises
    :class:`NoPathError` if some leg has no path.
    """
    grid = OccupancyGrid.from_obstacles(circles, radii, polygons, clearance, resolution, bounds)
    return astar_waypoints(grid, waypoints)


# -- internals -------------------------------------------------------------------------------


def _search(free: bytearray, width: int, s: int, t: int) -> list[int] | None:
    """A* over flat indices of a padded grid. Returns the cells from s to t, or None.

    A cost is kept as exact integer counts (straight moves a, diagonal moves b) and compared
    as the float ``a + b·√2`` computed from them. Mathematically equal f-values then have
    identical bits, so the (f, h) tie-break really works. With accumulated float sums,
    ULP noise splits the ties and A* expands the whole parallelogram of equal-cost cells
    between start and goal. Different (a, b) are never equal, because √2 is irrational.
    """
    if s == t:
        return [s]
    n_cells = len(free)
    g = [math.inf] * n_cells
    ga = [0] * n_cells  # straight moves on the best known path
    gb = [0] * n_cells  # diagonal moves on the best known path
    parent = [-1] * n_cells
    closed = bytearray(n_cells)
    ti, tj = divmod(t, width)
    sq2 = _SQRT2
    # (offset, is diagonal, orthogonal neighbours that must be free for a diagonal move)
    moves = (
        (1, False, 0, 0),
        (-1, False, 0, 0),
        (width, False, 0, 0),
        (-width, False, 0, 0),
        (width + 1, True, width, 1),
        (width - 1, True, width, -1),
        (-width + 1, True, -width, 1),
        (-width - 1, True, -width, -1),
    )

    # Octile heuristic as integer counts too: |dx − dy| straight + min(dx, dy) diagonal.
    si, sj = divmod(s, width)
    dx, dy = abs(sj - tj), abs(si - ti)
    h0 = abs(dx - dy) + min(dx, dy) * sq2
    g[s] = 0.0
    open_heap: list[tuple[float, float, int]] = [(h0, h0, s)]
    push, pop = heapq.heappush, heapq.heappop

    while open_heap:
        _, _, n = pop(open_heap)
        if closed[n]:
            continue  # stale entry
        if n == t:
            out = [n]
            while n != s:
                n = parent[n]
                out.append(n)
            out.reverse()
            return out
        closed[n] = 1
        an, bn = ga[n], gb[n]
        for d, diagonal, ca, cb in moves:
            m = n + d
            if not free[m] or closed[m]:
                continue
            if diagonal:
                if not (free[n + ca] and free[n + cb]):
                    continue  # would cut a blocked corner
                a, b = an, bn + 1
            else:
                a, b = an + 1, bn
            ng = a + b * sq2
            if ng < g[m]:
                g[m] = ng
                ga[m] = a
                gb[m] = b
                parent[m] = n
                mi, mj = divmod(m, width)
                dx = mj - tj if mj >= tj else tj - mj
                dy = mi - ti if mi >= ti else ti - mi
                if dx < dy:
                    hs, hd = dy - dx, dx
                else:
                    hs, hd = dx - dy, dy
                push(open_heap, ((a + hs) + (b + hd) * sq2, hs + hd * sq2, m))
    return None


def _window(lo: float, hi: float, origin: float, res: float, n: int) -> tuple[int, int]:
    """Index range [a, b) of cells along one axis whose closed span can meet [lo, hi]."""
    a = max(0, math.floor((lo - origin) / res) - 1)
    b = min(n, math.floor((hi - origin) / res) + 2)
    return a, b


def _near(geom: BaseGeometry, boxes: np.ndarray, clearance: float) -> np.ndarray:
    """Whether each box is within ``clearance`` of ``geom`` (inclusive), prepared for speed."""
    was_prepared = bool(shapely.is_prepared(geom))
    if not was_prepared:
        shapely.prepare(geom)
    try:
        if clearance == 0.0:
            return np.asarray(shapely.intersects(geom, boxes), dtype=bool)
        if hasattr(shapely, "dwithin"):  # shapely ≥ 2.1
            return np.asarray(shapely.dwithin(geom, boxes, clearance), dtype=bool)
        return np.asarray(shapely.distance(geom, boxes) <= clearance, dtype=bool)
    finally:
        if not was_prepared:
            shapely.destroy_prepared(geom)


def _check_circles(circles: object, radii: object) -> tuple[np.ndarray, np.ndarray]:
    centers = np.zeros((0, 2)) if circles is None else np.asarray(circles, dtype=float)
    rad = np.zeros(0) if radii is None else np.asarray(radii, dtype=float)
    if centers.size == 0 and rad.size == 0:
        return np.zeros((0, 2)), np.zeros(0)
    centers = centers.reshape(-1, 2) if centers.ndim == 1 and centers.size == 2 else centers
    rad = rad.reshape(-1)
    if centers.ndim != 2 or centers.shape[1] != 2 or centers.shape[0] != rad.shape[0]:
        raise ValueError(
            f"circles must be centres (M, 2) with radii (M,), got {centers.shape} and {rad.shape}"
        )
    if not (np.all(np.isfinite(centers)) and np.all(np.isfinite(rad))):
        raise ValueError("circle centres and radii must be finite")
    if np.any(rad < 0):
        raise ValueError("circle radii must be non-negative")
    return centers, rad


def _as_point(xy: object, name: str) -> np.ndarray:
    p = np.asarray(xy, dtype=float).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be a finite (x, y) point, got {xy!r}")
    return p


def _drop_repeats(path: np.ndarray) -> np.ndarray:
    """Remove consecutive duplicate vertices (keeps the first)."""
    if path.shape[0] < 2:
        return path
    keep = np.ones(path.shape[0], dtype=bool)
    keep[1:] = np.any(path[1:] != path[:-1], axis=1)
    return path[keep]
