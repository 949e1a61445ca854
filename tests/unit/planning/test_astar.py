"""Grid A* baseline: safety against inflated obstacles, optimality, snapping, failure modes.

Optimality is checked against a plain Dijkstra written here. Its edges are built
independently with numpy, and it is checked in turn against scipy's csgraph when scipy is
installed. Safety is checked in continuous space (analytic segment distances plus densified
points), not on the grid.
"""

from __future__ import annotations

import heapq
import itertools
import math

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Polygon, box

from gcs.planning.astar import NoPathError, OccupancyGrid, astar, astar_route, astar_waypoints
from gcs.planning.metrics import path_length, total_heading_change

SQ2 = math.sqrt(2.0)

# -- oracles and checks ----------------------------------------------------------------------


def _grid_edges(free: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All 8-connected edges (u, v, cost in cells) between free cells, no corner cutting."""
    ny, nx = free.shape
    ii, jj = np.mgrid[0:ny, 0:nx]
    us, vs, ws = [], [], []
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di == 0 and dj == 0:
                continue
            ti, tj = ii + di, jj + dj
            ok = (ti >= 0) & (ti < ny) & (tj >= 0) & (tj < nx)
            ok &= free
            ok[ok] &= free[ti[ok], tj[ok]]
            if di and dj:  # both orthogonal cells must be free
                ok[ok] &= free[ii[ok] + di, jj[ok]] & free[ii[ok], jj[ok] + dj]
            us.append((ii[ok] * nx + jj[ok]).ravel())
            vs.append((ti[ok] * nx + tj[ok]).ravel())
            ws.append(np.full(int(ok.sum()), SQ2 if di and dj else 1.0))
    return np.concatenate(us), np.concatenate(vs), np.concatenate(ws)


def dijkstra_cost(grid: OccupancyGrid, s_ij: tuple[int, int], t_ij: tuple[int, int]) -> float:
    """Shortest grid cost in cells from s to t (inf if unreachable), plain Dijkstra."""
    ny, nx = grid.shape
    u, v, w = _grid_edges(grid.free)
    order = np.argsort(u, kind="stable")
    u, v, w = u[order], v[order], w[order]
    starts = np.searchsorted(u, np.arange(ny * nx + 1))
    s, t = s_ij[0] * nx + s_ij[1], t_ij[0] * nx + t_ij[1]
    dist = np.full(ny * nx, np.inf)
    dist[s] = 0.0
    heap = [(0.0, s)]
    while heap:
        d, n = heapq.heappop(heap)
        if n == t:
            return d
        if d > dist[n]:
            continue
        for k in range(starts[n], starts[n + 1]):
            nd = d + w[k]
            if nd < dist[v[k]]:
                dist[v[k]] = nd
                heapq.heappush(heap, (nd, int(v[k])))
    return math.inf


def path_cells(grid: OccupancyGrid, path: np.ndarray) -> np.ndarray:
    return grid.cell_index(path)


def grid_cost(grid: OccupancyGrid, path: np.ndarray) -> float:
    """Cost in cells of the cell sequence the path visits (end points may be off-centre)."""
    cells = path_cells(grid, path)
    return float(np.sum(np.linalg.norm(np.diff(cells, axis=0), axis=1)))


def assert_valid_moves(grid: OccupancyGrid, path: np.ndarray) -> None:
    """Consecutive cells are distinct 8-neighbours, all free, and diagonals cut no corner."""
    cells = path_cells(grid, path)
    assert np.all(grid.free[cells[:, 0], cells[:, 1]])
    steps = np.diff(cells, axis=0)
    assert np.all(np.abs(steps) <= 1)
    assert np.all(np.any(steps != 0, axis=1))
    for (i, j), (di, dj) in zip(cells[:-1], steps, strict=True):
        if di and dj:
            assert grid.free[i + di, j] and grid.free[i, j + dj], "corner cut"


def seg_point_distance(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Distance from each point p (M, 2) to each segment a→b (S, 2): (S, M)."""
    ab = (b - a)[:, None, :]
    ap = p[None, :, :] - a[:, None, :]
    denom = np.maximum(np.sum(ab * ab, axis=-1), 1e-300)
    tt = np.clip(np.sum(ap * ab, axis=-1) / denom, 0.0, 1.0)
    return np.linalg.norm(ap - tt[..., None] * ab, axis=-1)


def densify(path: np.ndarray, step: float) -> np.ndarray:
    pts = [path[:1]]
    for a, b in itertools.pairwise(path):
        n = max(1, math.ceil(np.linalg.norm(b - a) / step))
        tt = np.linspace(0.0, 1.0, n + 1)[1:, None]
        pts.append(a + tt * (b - a))
    return np.concatenate(pts)


def assert_clear_of_circles(path, centers, radii, clearance) -> None:
    centers = np.asarray(centers, float).reshape(-1, 2)
    radii = np.asarray(radii, float).reshape(-1)
    if centers.shape[0] == 0:
        return
    need = radii + clearance
    # every vertex and densified point
    pts = densify(path, 0.05)
    d = np.linalg.norm(pts[:, None, :] - centers[None, :, :], axis=-1)
    assert np.all(d > need), f"point within clearance: margin {np.min(d - need)}"
    # and every segment exactly
    if path.shape[0] >= 2:
        ds = seg_point_distance(path[:-1], path[1:], centers)
        assert np.all(ds > need), f"segment within clearance: margin {np.min(ds - need)}"


# -- occupancy grid --------------------------------------------------------------------------


def test_grid_shape_covers_bounds_and_cell_geometry() -> None:
    g = OccupancyGrid.from_obstacles(None, None, None, 0.0, 0.5, (-2.0, 1.0, 3.2, 4.0))
    assert g.shape == (6, 11)  # 3.0/0.5 = 6 rows, ceil(5.2/0.5) = 11 columns
    x0, y0, x1, y1 = g.bounds
    assert (x0, y0) == (-2.0, 1.0) and x1 >= 3.2 and y1 == 4.0
    assert not g.blocked.any()
    np.testing.assert_allclose(g.cell_center([0, 0]), [-1.75, 1.25])
    np.testing.assert_array_equal(g.cell_index([[-1.75, 1.25], [3.1, 3.99]]), [[0, 0], [5, 10]])
    with pytest.raises(ValueError):
        g.blocked[0, 0] = True  # read-only


def test_circle_rasterisation_matches_bruteforce_cell_distance() -> None:
    centers = np.array([[3.1, 2.2], [7.77, 4.05], [0.2, 5.9]])
    radii = np.array([1.3, 0.4, 0.9])
    clearance, res, bounds = 0.6, 0.5, (0.0, 0.0, 10.0, 6.0)
    g = OccupancyGrid.from_obstacles(centers, radii, None, clearance, res, bounds)
    expect = np.zeros(g.shape, bool)
    for i in range(g.shape[0]):
        for j in range(g.shape[1]):
            cell = box(j * res, i * res, (j + 1) * res, (i + 1) * res)
            expect[i, j] = any(
                cell.distance(shapely.Point(c)) <= r + clearance
                for c, r in zip(centers, radii, strict=True)
            )
    np.testing.assert_array_equal(g.blocked, expect)
    assert expect.any()


def test_polygon_rasterisation_matches_bruteforce_and_keeps_holes_free() -> None:
    ring = Polygon([(1, 1), (7, 1), (7, 5), (1, 5)], holes=[[(2.5, 2.0), (5.5, 2.0), (5.5, 4.0)]])
    tri = Polygon([(8, 0.5), (9.5, 0.5), (8.7, 2.5)])
    clearance, res, bounds = 0.3, 0.5, (0.0, 0.0, 10.0, 6.0)
    g = OccupancyGrid.from_obstacles(None, None, [ring, tri], clearance, res, bounds)
    expect = np.zeros(g.shape, bool)
    for i in range(g.shape[0]):
        for j in range(g.shape[1]):
            cell = box(j * res, i * res, (j + 1) * res, (i + 1) * res)
            expect[i, j] = min(cell.distance(ring), cell.distance(tri)) <= clearance
    np.testing.assert_array_equal(g.blocked, expect)
    assert (~expect).any() and not shapely.is_prepared(ring)  # caller's geometry untouched


@pytest.mark.parametrize(
    "kwargs",
    [
        {"resolution": 0.0},
        {"resolution": -1.0},
        {"bounds": (0, 0, 0, 5)},
        {"bounds": (0, 0, 5, float("nan"))},
        {"clearance": -0.1},
        {"circles": [[1, 1], [2, 2]], "radii": [1.0]},
        {"circles": [[1, 1]], "radii": [-1.0]},
    ],
)
def test_grid_rejects_bad_input(kwargs) -> None:
    args = {
        "circles": None,
        "radii": None,
        "polygons": None,
        "clearance": 0.0,
        "resolution": 0.5,
        "bounds": (0, 0, 5, 5),
    } | kwargs
    with pytest.raises(ValueError):
        OccupancyGrid.from_obstacles(**args)


def test_grid_rejects_non_geometry_polygon() -> None:
    with pytest.raises(TypeError, match="shapely"):
        OccupancyGrid.from_obstacles(None, None, [[(0, 0), (1, 0), (1, 1)]], 0.0, 0.5, (0, 0, 5, 5))


# -- A* ----------------------------------------------------------------------------------------


def open_grid(nx: int = 20, ny: int = 12, res: float = 0.5) -> OccupancyGrid:
    return OccupancyGrid.from_obstacles(None, None, None, 0.0, res, (0, 0, nx * res, ny * res))


def test_straight_path_on_open_grid_is_exact_and_straight() -> None:
    g = open_grid()
    path = astar(g, [0.75, 2.25], [8.25, 2.25])  # cell centres in the same row
    assert path[0].tolist() == [0.75, 2.25] and path[-1].tolist() == [8.25, 2.25]
    assert path_length(path) == pytest.approx(7.5, abs=1e-12)
    assert total_heading_change(path) == 0.0
    assert path.shape == (16, 2)


def test_diagonal_and_octile_costs_on_open_grid() -> None:
    g = open_grid()
    diag = astar(g, g.cell_center([1, 1]), g.cell_center([9, 9]))
    assert path_length(diag) == pytest.approx(8 * SQ2 * 0.5)
    octile = astar(g, g.cell_center([0, 0]), g.cell_center([3, 17]))  # 3 diagonal + 14 straight
    assert path_length(octile) == pytest.approx((3 * SQ2 + 14) * 0.5)
    assert_valid_moves(g, octile)


def test_exact_end_points_are_kept_when_in_a_free_cell() -> None:
    g = open_grid()
    start, goal = np.array([0.61, 0.93]), np.array([7.02, 4.4])
    path = astar(g, start, goal)
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    assert_valid_moves(g, path)


def test_same_cell_and_same_point() -> None:
    g = open_grid()
    p = astar(g, [1.1, 1.1], [1.4, 1.2])
    np.testing.assert_array_equal(p, [[1.1, 1.1], [1.4, 1.2]])
    q = astar(g, [1.1, 1.1], [1.1, 1.1])
    np.testing.assert_array_equal(q, [[1.1, 1.1]])


def test_path_avoids_inflated_circles_and_reaches_goal_cell() -> None:
    centers = np.array([[10.0, 8.0], [16.0, 4.0], [16.0, 12.5], [5.0, 3.0]])
    radii = np.array([3.0, 1.5, 2.0, 1.0])
    clearance = 1.2
    g = OccupancyGrid.from_obstacles(centers, radii, None, clearance, 0.5, (0, 0, 24, 16))
    start, goal = np.array([1.0, 8.0]), np.array([23.0, 8.3])
    path = astar(g, start, goal)
    np.testing.assert_array_equal(path[0], start)
    np.testing.assert_array_equal(path[-1], goal)
    assert tuple(g.cell_index(path[-1])) == g.nearest_free_cell(goal)
    assert_valid_moves(g, path)
    assert_clear_of_circles(path, centers, radii, clearance)
    assert grid_cost(g, path) == pytest.approx(
        dijkstra_cost(g, g.nearest_free_cell(start), g.nearest_free_cell(goal))
    )


def test_path_keeps_clearance_from_polygons() -> None:
    wall = Polygon([(6, -1), (7, -1), (7, 9), (6, 9)])  # leaves a gap at the top
    block = box(12, 3, 15, 12)
    clearance = 0.8
    g = OccupancyGrid.from_obstacles(None, None, [wall, block], clearance, 0.5, (0, 0, 20, 12))
    path = astar(g, [2.0, 2.0], [18.0, 2.0])
    line = LineString(path)
    assert line.distance(wall) > clearance and line.distance(block) > clearance
    assert path[:, 1].max() > 9.0 + clearance  # went through the gap above the wall
    assert_valid_moves(g, path)


def test_no_corner_cutting_between_diagonal_blocked_cells() -> None:
    blocked = np.zeros((3, 3), bool)
    blocked[0, 1] = blocked[1, 0] = True  # (0,0) can only leave diagonally, through a corner
    g = OccupancyGrid(blocked=blocked, origin=(0.0, 0.0), resolution=1.0)
    with pytest.raises(NoPathError):
        astar(g, [0.5, 0.5], [2.5, 2.5])
    blocked[1, 0] = False  # now (0,0) → (1,0) → ... is possible, but not (0,0) → (1,1)
    g = OccupancyGrid(blocked=blocked, origin=(0.0, 0.0), resolution=1.0)
    path = astar(g, [0.5, 0.5], [1.5, 1.5])
    np.testing.assert_array_equal(path, [[0.5, 0.5], [0.5, 1.5], [1.5, 1.5]])


def test_walled_off_goal_raises_no_path_error_naming_both_points() -> None:
    moat = Polygon(
        [(10, 2), (18, 2), (18, 10), (10, 10)], holes=[[(12, 4), (16, 4), (16, 8), (12, 8)]]
    )
    g = OccupancyGrid.from_obstacles(None, None, [moat], 0.5, 0.5, (0, 0, 20, 12))
    with pytest.raises(NoPathError) as err:
        astar(g, [2.0, 3.0], [14.0, 6.0])
    assert isinstance(err.value, ValueError)
    msg = str(err.value)
    assert "start (2.000, 3.000)" in msg and "goal (14.000, 6.000)" in msg
    # the goal is reachable from inside the moat, and so is the start from outside
    assert astar(g, [13.0, 5.0], [14.0, 6.0]).shape[0] >= 2
    assert astar_route([[2.0, 3.0], [19.0, 11.0]], None, None, [moat], 0.5, 0.5, (0, 0, 20, 12))[
        -1
    ].tolist() == [19.0, 11.0]


def test_fully_blocked_grid_raises() -> None:
    g = OccupancyGrid.from_obstacles([[2.0, 2.0]], [10.0], None, 0.0, 0.5, (0, 0, 4, 4))
    with pytest.raises(NoPathError, match="no free cell"):
        astar(g, [1.0, 1.0], [3.0, 3.0])


def test_start_inside_obstacle_and_goal_outside_bounds_are_snapped() -> None:
    centers, radii, clearance = np.array([[5.0, 5.0]]), np.array([2.0]), 0.5
    g = OccupancyGrid.from_obstacles(centers, radii, None, clearance, 0.5, (0, 0, 12, 10))
    start, goal = np.array([5.2, 5.1]), np.array([15.0, 4.9])
    path = astar(g, start, goal)
    free_ij = np.argwhere(g.free)
    for p, q in ((start, path[0]), (goal, path[-1])):
        nearest = np.min(np.linalg.norm(g.cell_center(free_ij) - p, axis=1))
        assert np.linalg.norm(q - p) == pytest.approx(nearest)
        np.testing.assert_allclose(q, g.cell_center(g.cell_index(q)))  # a cell centre
    assert_clear_of_circles(path, centers, radii, clearance)


@pytest.mark.parametrize("bad", [[1.0], [1.0, 2.0, 3.0], [np.nan, 1.0], "ab"])
def test_astar_rejects_bad_points(bad) -> None:
    with pytest.raises(ValueError):
        astar(open_grid(), bad, [1.0, 1.0])


def test_octile_tie_breaking_is_deterministic() -> None:
    g = open_grid(40, 30)
    a = astar(g, [0.3, 0.4], [19.1, 8.2])
    b = astar(g, [0.3, 0.4], [19.1, 8.2])
    np.testing.assert_array_equal(a, b)


# -- route -----------------------------------------------------------------------------------


def test_route_chains_legs_on_one_grid_without_duplicates(monkeypatch) -> None:
    centers = np.array([[8.0, 5.0], [20.0, 7.0]])
    radii = np.array([2.0, 2.5])
    clearance, res, bounds = 1.0, 0.5, (0.0, 0.0, 30.0, 14.0)
    wps = np.array([[1.0, 5.0], [14.2, 5.1], [28.0, 8.0], [14.0, 12.5]])

    builds = []
    real = OccupancyGrid.from_obstacles

    def counting(*args, **kwargs):
        builds.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(OccupancyGrid, "from_obstacles", counting)
    route = astar_route(wps, centers, radii, None, clearance, res, bounds)
    assert len(builds) == 1

    grid = real(centers, radii, None, clearance, res, bounds)
    legs = [astar(grid, a, b) for a, b in itertools.pairwise(wps)]
    expect = np.concatenate([legs[0]] + [leg[1:] for leg in legs[1:]])
    np.testing.assert_array_equal(route, expect)
    np.testing.assert_array_equal(route, astar_waypoints(grid, wps))
    assert np.all(np.any(np.diff(route, axis=0) != 0, axis=1))  # no consecutive duplicates
    for w in wps:
        assert np.any(np.all(route == w, axis=1))  # passes exactly through each waypoint
    assert_clear_of_circles(route, centers, radii, clearance)


def test_route_plans_even_a_clear_leg_on_the_grid() -> None:
    # A clear 30° leg: a grid planner gives an octile staircase, not the straight segment.
    wps = [[1.0, 1.0], [11.0, 1.0 + 10.0 / math.sqrt(3)]]
    route = astar_route(wps, None, None, None, 0.0, 0.5, (0, 0, 12, 8))
    assert route.shape[0] > 2 and total_heading_change(route) > 0


def test_route_rejects_bad_waypoints() -> None:
    with pytest.raises(ValueError):
        astar_route(np.zeros((3, 3)), None, None, None, 0.0, 0.5, (0, 0, 5, 5))


# -- properties ------------------------------------------------------------------------------

coord = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def scenes(draw):
    res = draw(st.sampled_from([0.5, 1.0]))
    w, h = 24.0, 16.0
    m = draw(st.integers(0, 12))
    centers = np.array([[draw(coord) * w, draw(coord) * h] for _ in range(m)]).reshape(-1, 2)
    radii = np.array([draw(st.floats(0.2, 3.5)) for _ in range(m)])
    clearance = draw(st.floats(0.0, 1.5))
    start = np.array([draw(coord) * w, draw(coord) * h])
    goal = np.array([draw(coord) * w, draw(coord) * h])
    return centers, radii, clearance, res, (0.0, 0.0, w, h), start, goal


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenes())
def test_property_random_circles_safe_and_optimal(scene) -> None:
    centers, radii, clearance, res, bounds, start, goal = scene
    g = OccupancyGrid.from_obstacles(centers, radii, None, clearance, res, bounds)
    if not g.free.any():
        event("no free cell")
        with pytest.raises(NoPathError):
            astar(g, start, goal)
        return
    s_ij, t_ij = g.nearest_free_cell(start), g.nearest_free_cell(goal)
    best = dijkstra_cost(g, s_ij, t_ij)
    try:
        path = astar(g, start, goal)
    except NoPathError:
        event("walled off")
        assert best == math.inf
        return
    assert best < math.inf
    event("path" if grid_cost(g, path) > 0 else "same cell")
    assert tuple(g.cell_index(path[0])) == s_ij and tuple(g.cell_index(path[-1])) == t_ij
    assert grid_cost(g, path) == pytest.approx(best, rel=1e-12, abs=1e-12)
    if grid_cost(g, path) > 0:  # else start and goal share a cell
        assert_valid_moves(g, path)
    assert_clear_of_circles(path, centers, radii, clearance)


def test_reference_dijkstra_agrees_with_scipy() -> None:
    csgraph = pytest.importorskip("scipy.sparse.csgraph")
    sparse = pytest.importorskip("scipy.sparse")
    rng = np.random.default_rng(7)
    centers = rng.uniform([0, 0], [24, 16], size=(8, 2))
    radii = rng.uniform(0.5, 2.5, size=8)
    g = OccupancyGrid.from_obstacles(centers, radii, None, 0.7, 0.5, (0, 0, 24, 16))
    u, v, w = _grid_edges(g.free)
    n = g.shape[0] * g.shape[1]
    s_ij = g.nearest_free_cell([0.2, 0.2])
    s = s_ij[0] * g.shape[1] + s_ij[1]
    dist = csgraph.dijkstra(sparse.csr_matrix((w, (u, v)), shape=(n, n)), indices=s)
    for target in ([23.0, 15.0], [12.0, 1.0], [3.0, 14.0]):
        t_ij = g.nearest_free_cell(target)
        ours = dijkstra_cost(g, s_ij, t_ij)
        ref = dist[t_ij[0] * g.shape[1] + t_ij[1]]
        assert ours == pytest.approx(ref) or (ours == math.inf and ref == math.inf)
        if ref < math.inf:
            path = astar(g, g.cell_center(s_ij), g.cell_center(t_ij))
            assert path_length(path) / 0.5 == pytest.approx(ref)
