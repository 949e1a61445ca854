"""Gap re-fly legs (gcs.planning.refly): legs on the lane lines over missed regions, slivers
left alone, rest-to-rest motion within the limits, transits clear of obstacles, and drones
placed so that they keep their separation."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Point, box

from gcs.coverage.raster import CoverageGrid
from gcs.planning import refly
from gcs.planning.astar import NoPathError
from gcs.planning.refly_flight import place as _place


def _grid_with_gap(gap: shapely.Geometry) -> tuple[CoverageGrid, np.ndarray]:
    grid = CoverageGrid.from_region(box(0, 0, 20, 12), 0.1)
    ny, nx = grid.shape
    xs = grid.origin[0] + (np.arange(nx) + 0.5) * 0.1
    ys = grid.origin[1] + (np.arange(ny) + 0.5) * 0.1
    gx, gy = np.meshgrid(xs, ys)
    count = np.where(shapely.contains_xy(gap, gx, gy), 0, 1)
    return grid, count


def test_legs_run_on_the_lane_lines_over_the_gap() -> None:
    grid, count = _grid_with_gap(box(5, 3, 12, 6))
    lines = np.array([1.5, 4.5, 7.5, 10.5])
    legs = refly.gap_legs(grid, count, 0.0, 1.5, box(0, 0, 20, 12), lines=lines)
    assert len(legs) == 1
    (leg,) = legs
    assert leg.start[1] == pytest.approx(4.5) and leg.end[1] == pytest.approx(4.5)
    xs = sorted([leg.start[0], leg.end[0]])
    assert xs[0] == pytest.approx(5.0, abs=0.15) and xs[1] == pytest.approx(12.0, abs=0.15)


def test_a_tall_gap_gets_one_leg_per_lane_strip_and_legs_are_clipped() -> None:
    grid, count = _grid_with_gap(box(5, 1, 12, 8))
    lines = np.array([1.5, 4.5, 7.5, 10.5])
    allowed = box(0, 0, 20, 12).difference(Point(8, 4.5).buffer(1.0))
    legs = refly.gap_legs(grid, count, 0.0, 1.5, allowed, lines=lines)
    ys = sorted({round(float(lg.start[1]), 3) for lg in legs})
    assert ys == [1.5, 4.5, 7.5]
    on_mid = [lg for lg in legs if abs(lg.start[1] - 4.5) < 1e-6]
    assert len(on_mid) == 2  # cut in two where the centre may not go
    for lg in legs:
        assert allowed.buffer(1e-6).contains(shapely.LineString([lg.start, lg.end]))


def test_with_overlapping_swaths_a_gap_gets_a_leg_on_one_line_only() -> None:
    """Lines 2.8 m apart with a 2 m radius (swaths overlapping by 1.2 m): a gap 5.0–5.55 m
    across is within both the 4.2 and the 7.0 line's reach, but on the 4.2 line's side of the
    half-way line, so only that line gets a leg (strips of line ± r gave both)."""
    grid, count = _grid_with_gap(box(5, 5.0, 12, 5.55))
    lines = np.array([1.4, 4.2, 7.0, 9.8])
    legs = refly.gap_legs(grid, count, 0.0, 2.0, box(0, 0, 20, 12), lines=lines, min_width=0.3)
    assert {round(float(lg.start[1]), 3) for lg in legs} == {4.2}


def test_slivers_and_specks_are_left_alone() -> None:
    grid, count = _grid_with_gap(box(2, 5.9, 18, 6.1))  # 16 m long, 0.2 m wide
    assert refly.gap_legs(grid, count, 0.0, 1.5, box(0, 0, 20, 12)) == []
    grid, count = _grid_with_gap(box(2, 2, 3, 3))  # 1 m²
    assert refly.gap_legs(grid, count, 0.0, 1.5, box(0, 0, 20, 12), min_area=2.0) == []


@pytest.mark.parametrize("length", [0.5, 3.0, 40.0])
def test_trapezoid_is_rest_to_rest_within_limits(length: float) -> None:
    t, s, v, a = refly.trapezoid(length, 5.0, 1.3, 0.1)
    assert s[0] == 0 and s[-1] == pytest.approx(length) and v[0] == v[-1] == 0
    assert v.max() <= 5.0 + 1e-9 and np.abs(a).max() <= 1.3 + 1e-9
    assert np.all(np.diff(s) >= -1e-12)
    # velocity is the derivative of position
    assert np.allclose(np.gradient(s, t)[1:-1], v[1:-1], atol=0.07)


def _open_transits() -> refly.Transits:
    circles = (np.zeros((0, 2)), np.zeros(0))
    return refly.Transits(shapely.GeometryCollection(), 1.5, (-5, -5, 25, 15), circles, [])


def test_a_straight_leg_gets_a_run_in_and_out_with_the_pump_on_only_over_the_leg() -> None:
    """Flown rest to rest, a leg is slow at both ends, where a dose-controlled pump stays
    off; with a run-in the drone is at speed where the leg starts and still where it ends."""
    leg = refly.Leg(np.array([5.0, 5.0]), np.array([15.0, 5.0]), 0)
    run_in = 1.2**2 / (2 * 1.3)
    e = refly.fly_legs(np.array([0.0, 5.0]), [leg], _open_transits(), 4.0, 1.3, 0.05,
                       run_in=run_in)  # fmt: skip
    speed = np.linalg.norm(e.vel, axis=1)
    x_on = e.pos[e.spray, 0]
    assert x_on.min() == pytest.approx(5.0, abs=0.25)
    assert x_on.max() == pytest.approx(15.0, abs=0.25)
    assert speed[e.spray].min() >= 1.1  # the run-in brought it to ≥ 1.2 m/s before x = 5
    assert e.pos[-1, 0] == pytest.approx(15 + run_in)  # run out past the leg's end
    # without a run-in the same leg is sprayed from 0.2 m/s
    bare = refly.fly_legs(np.array([0.0, 5.0]), [leg], _open_transits(), 4.0, 1.3, 0.05)
    assert np.linalg.norm(bare.vel, axis=1)[bare.spray].min() < 0.5
    assert bare.pos[-1, 0] == pytest.approx(15.0)


def test_a_run_in_is_left_out_where_it_may_not_fly() -> None:
    """Toward an obstacle's keep-off ring the leg starts (or ends) where it is cut."""
    leg = refly.Leg(np.array([5.0, 5.0]), np.array([15.0, 5.0]), 0)
    e = refly.fly_legs(np.array([5.0, 5.0]), [leg], _open_transits(), 4.0, 1.3, 0.05,
                       run_in=0.6, may_fly=lambda xy: float(xy[0]) > 4.9)  # fmt: skip
    assert e.pos[:, 0].min() >= 5.0 - 1e-9  # no run-in before x = 5
    assert e.pos[-1, 0] == pytest.approx(15.6)  # the run-out past x = 15 is allowed
    a, b, span = refly.leg_ends(leg, 0.6, lambda xy: float(xy[0]) > 4.9)
    assert np.allclose(a, leg.start) and np.allclose(b, [15.6, 5.0]) and span == (0.0, 10.0)


def test_transits_go_round_an_obstacle_with_clearance() -> None:
    tree = Point(10, 5).buffer(2.0)
    tr = refly.Transits(tree, 1.5, (-5, -5, 25, 15), (np.array([[10.0, 5.0]]), np.array([2.0])), [])
    path = tr.path(np.array([0.0, 5.0]), np.array([20.0, 5.0]))
    line = shapely.LineString(path)
    assert line.distance(Point(10, 5)) >= 2.0 + 1.5 - 1e-6
    assert len(path) >= 3 and line.length < 26.0
    straight = tr.path(np.array([0.0, 0.0]), np.array([20.0, 0.0]))
    assert len(straight) == 2


def test_a_transit_to_where_the_drone_is_is_no_move_even_inside_the_margin() -> None:
    """A leg that starts where the last one ended, inside the transits' margin round a tree
    (contour legs run there): no transit is needed, so none is refused."""
    tree = Point(10.0, 5.0).buffer(2.0)
    circles = (np.array([[10.0, 5.0]]), np.array([2.0]))
    tr = refly.Transits(tree, 1.5, (-5, -5, 25, 15), circles, [])
    here = np.array([10.0, 8.4])  # 3.4 m from the centre: inside 2 + 1.5
    assert not tr.clear(here, here)
    assert np.array_equal(tr.path(here, here.copy()), [here, here])


def test_a_transit_a_star_cannot_resolve_is_no_path_not_an_index_error(monkeypatch) -> None:
    """Both grids give one vertex (both ends snapped to one free cell) and the segment is
    not clear: that is "no transit" (the caller drops the leg), not an IndexError."""
    tree = Point(10.0, 5.0).buffer(2.0)
    circles = (np.array([[10.0, 5.0]]), np.array([2.0]))
    tr = refly.Transits(tree, 1.5, (-5, -5, 25, 15), circles, [])
    a, b = np.array([10.0, 8.4]), np.array([10.2, 8.4])
    monkeypatch.setattr(refly, "astar", lambda grid, s, g: np.array([s]))
    with pytest.raises(NoPathError, match="closer than the A\\* grid"):
        tr.path(a, b)


def test_a_transit_walled_off_on_the_coarse_grid_tries_the_fine_one(monkeypatch) -> None:
    tree = Point(10.0, 5.0).buffer(2.0)
    circles = (np.array([[10.0, 5.0]]), np.array([2.0]))
    tr = refly.Transits(tree, 1.5, (-5, -5, 25, 15), circles, [])
    tried: list[float] = []
    real = refly.astar

    def astar(grid, s, g):
        tried.append(grid.resolution)
        if grid.resolution > 0.3:
            raise NoPathError("walled off")
        return real(grid, s, g)

    monkeypatch.setattr(refly, "astar", astar)
    path = tr.path(np.array([0.0, 5.0]), np.array([20.0, 5.0]))
    assert tried == [0.5, 0.25]
    # clear of the tree grown by 1.5 m (as a 64-gon: up to 5 mm inside the true circle)
    assert shapely.LineString(path).distance(Point(10, 5)) >= 2.0 + 1.5 - 0.005


def _closest_approach(
    ext: list[refly.Extension], ends: np.ndarray, starts: np.ndarray, extra: int
) -> float:
    """The two drones' closest approach when each hovers at its end, flies its extension
    from its start step, and hovers at the extension's last point."""
    tracks = [np.repeat(ends[i][None], extra + 1, axis=0) for i in range(2)]
    for tr, e, d in zip(tracks, ext, starts, strict=True):
        tr[d : d + len(e.pos)] = e.pos
        tr[d + len(e.pos) :] = e.pos[-1]
    return float(np.linalg.norm(tracks[0] - tracks[1], axis=1).min())


def test_placement_delays_a_drone_that_would_cross_another() -> None:
    # Drone 1 (the longer extension, placed first) leaves (0, 3) eastward; drone 0 goes north
    # through (0, 3): it must wait until drone 1 is clear of its path.
    ends = np.array([[0.0, 0.0], [0.0, 3.0]])
    k0, k1 = np.arange(1, 61) * 0.1, np.arange(1, 81) * 0.1
    north = refly.Extension(
        np.column_stack([0.0 * k0, k0]), np.zeros((60, 2)), np.zeros((60, 2)), np.zeros(60, bool)
    )
    east = refly.Extension(
        np.column_stack([0.5 * k1, 3.0 + 0.0 * k1]), np.zeros((80, 2)), np.zeros((80, 2)),
        np.zeros(80, bool),
    )  # fmt: skip
    placed = _place([north, east], ends, 1.5, 200)
    assert placed is not None
    starts, extra = placed
    assert starts[1] == 0 and starts[0] > 0  # drone 0 waited
    assert _closest_approach([north, east], ends, starts, extra) >= 1.5
    # nothing can make it: drone 0 would end where drone 1 hovers
    onto = refly.Extension(np.full((5, 2), [0.0, 3.0]), np.zeros((5, 2)), np.zeros((5, 2)),
                           np.zeros(5, bool))  # fmt: skip
    hover = refly.Extension(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, bool))
    assert _place([onto, hover], ends, 1.5, 20) is None


def test_placement_sends_first_a_drone_whose_wait_is_in_the_way() -> None:
    """Drone 0 (the longer extension, placed first) flies east past drone 1's start at (3, 1);
    drone 1's leg goes south across drone 0's path. Starting at once, drone 1 meets drone 0
    on the crossing; waiting, it hovers 1 m from drone 0's path as drone 0 goes by: no delay
    of drone 1 works. Drone 1 goes first and drone 0 waits (the many-obstacles field lost
    its shared re-fly this way and flew every leg with one drone, 900 s longer)."""
    ends = np.array([[0.0, 0.0], [3.0, 1.0]])
    k0, k1 = np.arange(1, 101), np.arange(1, 61)
    east = refly.Extension(np.column_stack([0.3 * k0, 0.0 * k0]), np.zeros((100, 2)),
                           np.zeros((100, 2)), np.zeros(100, bool))  # fmt: skip
    south = refly.Extension(np.column_stack([3.0 + 0.0 * k1, 1.0 - 0.1 * k1]), np.zeros((60, 2)),
                            np.zeros((60, 2)), np.zeros(60, bool))  # fmt: skip
    placed = _place([east, south], ends, 1.5, 200)
    assert placed is not None
    starts, extra = placed
    assert starts[1] == 0 and starts[0] > 0
    assert _closest_approach([east, south], ends, starts, extra) >= 1.5


def test_a_contour_leg_circles_the_obstacle_at_the_offset() -> None:
    tree = Point(10, 6).buffer(2.0, quad_segs=32)
    legs = refly.contour_legs([tree], 1.6, box(0, 0, 30, 20), lambda xy: np.ones(len(xy), bool), 7)
    (leg,) = legs
    assert leg.region == 7 and leg.path is not None
    r = np.hypot(*(leg.path - [10, 6]).T)
    assert np.allclose(r, 3.6, atol=0.01)
    assert leg.length == pytest.approx(2 * np.pi * 3.6, rel=0.01)
    assert np.allclose(leg.path[0], leg.path[-1])  # the whole ring, closed


def test_a_contour_leg_is_trimmed_to_where_the_pump_is_wanted_and_clipped() -> None:
    tree = Point(10, 6).buffer(2.0, quad_segs=32)
    # wanted on the northern half only: one open leg over that half, opened in the south
    (leg,) = refly.contour_legs([tree], 1.6, box(0, 0, 30, 20), lambda xy: xy[:, 1] > 6.0, 0)
    assert leg.length == pytest.approx(np.pi * 3.6, abs=1.5)
    assert (leg.path[:, 1] > 6.0 - 0.6).all()
    # a field edge through the ring: the legs stay inside where the pump may be on
    allowed = box(0, 4.5, 30, 20)
    legs = refly.contour_legs([tree], 1.6, allowed, lambda xy: np.ones(len(xy), bool), 0)
    assert legs
    for lg in legs:
        assert allowed.buffer(1e-6).contains(shapely.LineString(lg.path))
    # nothing wanted: no leg
    assert refly.contour_legs([tree], 1.6, box(0, 0, 30, 20), lambda xy: xy[:, 0] > 99, 0) == []


def test_the_re_fly_pump_sprays_missed_ground_and_spares_sprayed_ground() -> None:
    grid, count = _grid_with_gap(box(0, 3, 10, 6))  # west half of a strip missed
    covered = count >= 1
    x = np.arange(0.5, 19.5, 0.25)
    track = np.column_stack([x, np.full(len(x), 4.5)])
    on = refly.greedy_pump(grid, covered, track, np.ones(len(x), bool), 1.5)
    assert on[x < 8.0].all() and not on[x > 11.0].any()
    # what it sprayed is marked for the tracks after it (all but the gap's edge rows, which
    # lie at the swath's very edge)
    assert (grid.sprayable & ~covered).sum() * grid.cell_area < 0.02 * 30.0
    # the same track again: everything is sprayed now, the pump stays off
    again = refly.greedy_pump(grid, covered, track, np.ones(len(x), bool), 1.5)
    assert not again.any()
    # and never where it may not
    may = x > 4.0
    grid, count = _grid_with_gap(box(0, 3, 10, 6))
    assert not refly.greedy_pump(grid, count >= 1, track, may, 1.5)[~may].any()


def test_two_regions_on_one_lane_line_get_one_leg() -> None:
    # the two horns of a crescent at a lane's end: two regions, one strip line between them
    horns = box(15, 3, 18, 4.4).union(box(15, 4.6, 18, 6))
    grid, count = _grid_with_gap(horns)
    lines = np.array([1.5, 4.5, 7.5, 10.5])
    legs = refly.gap_legs(grid, count, 0.0, 1.5, box(0, 0, 20, 12), lines=lines)
    on_line = [lg for lg in legs if lg.start[1] == pytest.approx(4.5)]
    assert len(on_line) == 1, legs
    xs = sorted([on_line[0].start[0], on_line[0].end[0]])
    assert xs[0] == pytest.approx(15.0, abs=0.15) and xs[1] == pytest.approx(18.0, abs=0.15)
