"""Live as-applied coverage against exact geometry, and its sample rules."""

from collections.abc import Callable

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon, box

import gcs.coverage.live as live
from gcs.coverage.live import LiveCoverage
from gcs.coverage.raster import runs

R = 2.5  # spray radius [m]
STEP = 0.1  # sample spacing: 5 m/s at 50 Hz
SPEED = 5.0


def fly(vertices: list[tuple[float, float]], on: list[bool], t0: float = 0.0):
    """Samples every STEP along a polyline whose segment i has the pump ``on[i]``.

    A vertex sample has the pump on if a segment either side of it has, so the pump runs
    exactly along the on segments (it stamps between consecutive pump-on samples).
    """
    v = np.asarray(vertices, float)
    pts, flags = [v[0]], [on[0]]
    for i in range(len(v) - 1):
        n = max(1, int(np.ceil(np.linalg.norm(v[i + 1] - v[i]) / STEP)))
        f = np.arange(1, n + 1)[:, None] / n
        pts.extend(v[i] + f * (v[i + 1] - v[i]))
        nxt = on[i + 1] if i + 1 < len(on) else False
        flags.extend([on[i]] * (n - 1) + [on[i] or nxt])
    xy = np.asarray(pts)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    return t0 + s / SPEED, xy, np.asarray(flags)


def pass_lines(vertices: list[tuple[float, float]], on: list[bool]) -> list[LineString]:
    """The exact pass centre lines: maximal runs of pump-on segments."""
    return [LineString(vertices[a : b + 1]) for a, b in runs(np.asarray(on, bool))]


def exact(region: shapely.Geometry, lines: list[LineString]) -> dict[str, float]:
    fps = [ln.buffer(R, quad_segs=64) for ln in lines]
    covered = shapely.union_all(fps)
    pairs = [fps[i].intersection(fps[j]) for i in range(len(fps)) for j in range(i + 1, len(fps))]
    over = shapely.union_all(pairs) if pairs else Polygon()
    return {
        "sprayable": region.area,
        "sprayed": region.intersection(covered).area,
        "missed": region.difference(covered).area,
        "over": region.intersection(over).area,
    }


def lanes(ys: list[float], x0: float, x1: float) -> tuple[list, list]:
    """Boustrophedon over lanes at ``ys``, pump off on the turns."""
    verts, on = [], []
    for i, y in enumerate(ys):
        a, b = (x0, x1) if i % 2 == 0 else (x1, x0)
        verts += [(a, y), (b, y)]
        on += [True, False]
    return verts, on[:-1]


Scenario = tuple[shapely.Geometry, list[tuple[list, list]]]


def rotated(scenario: Scenario, deg: float) -> Scenario:
    """The scenario turned about the origin, so no edge lies along the grid."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    region, vehicles = scenario
    turn = [([(c * x - s * y, s * x + c * y) for x, y in verts], on) for verts, on in vehicles]
    return affinity.rotate(region, deg, origin=(0, 0)), turn


# Each scenario: region, and per vehicle (vertices, pump on per segment).
SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "lanes": lambda: (box(0, 0, 60, 20), [lanes([2.5, 7.0, 12.0, 17.5], -3, 63)]),
    "lanes_rotated": lambda: rotated(
        (box(0, 0, 60, 20), [lanes([2.5, 7.0, 12.0, 17.5], -3, 63)]), 23.0
    ),
    "l_turn": lambda: (box(0, 0, 40, 40), [([(-3, 5), (30, 5), (30, 43)], [True, True])]),
    "u_turn_one_pass": lambda: (
        box(0, 0, 40, 25),
        [([(-3, 10), (43, 10), (43, 13), (-3, 13)], [True, True, True])],
    ),
    "u_turn_two_passes": lambda: (
        box(0, 0, 40, 25),
        [([(-3, 10), (43, 10), (43, 13), (-3, 13)], [True, False, True])],
    ),
    "two_vehicles": lambda: (
        box(0, 0, 40, 15),
        [([(-3, 5), (43, 5)], [True]), ([(43, 8), (-3, 8)], [True])],
    ),
    "leave_and_reenter": lambda: (
        box(0, 0, 40, 30).difference(box(10, 15, 30, 40)),
        [([(-3, 20), (43, 20), (43, 5), (-3, 27)], [True, False, True])],
    ),
    "hole": lambda: (
        box(0, 0, 40, 40).difference(Point(20, 20).buffer(6)),
        [lanes([2.5, 7.3, 12.1, 16.9, 21.7, 26.5, 31.3, 36.1], -3, 43)],
    ),
}


def run(region: shapely.Geometry, vehicles: list[tuple[list, list]], **kw) -> LiveCoverage:
    cov = LiveCoverage(region, spray_radius=R, n_vehicles=len(vehicles), **kw)
    for v, (verts, on) in enumerate(vehicles):
        t, xy, pump = fly(verts, on)
        cov.add_many(v, t, xy, pump)
    return cov


@pytest.mark.parametrize("name", list(SCENARIOS))
def test_areas_match_exact_geometry(name: str) -> None:
    region, vehicles = SCENARIOS[name]()
    cov = run(region, vehicles)
    want = exact(region, [ln for verts, on in vehicles for ln in pass_lines(verts, on)])
    got = cov.figures().coverage
    a = want["sprayable"]
    assert got.sprayable_m2 == pytest.approx(a, rel=0.005)
    assert got.sprayed_m2 == pytest.approx(want["sprayed"], rel=0.005)
    assert abs(got.missed_m2 - want["missed"]) <= 0.005 * a
    assert abs(got.over_sprayed_m2 - want["over"]) <= 0.005 * a
    assert got.missed_pct == pytest.approx(100 * got.missed_m2 / got.sprayable_m2)


def test_a_pass_crossing_itself_is_not_over_sprayed_but_two_passes_are() -> None:
    one = run(*SCENARIOS["u_turn_one_pass"]())
    assert one.passes.max() == 1
    assert one.figures().coverage.over_sprayed_m2 == 0.0
    assert one.figures().passes == 1
    two = run(*SCENARIOS["u_turn_two_passes"]())
    assert two.passes.max() == 2
    # The two swaths 3 m apart overlap by 2 m along the 40 m of field: 80 m².
    assert two.figures().coverage.over_sprayed_m2 == pytest.approx(80.0, rel=0.01)
    assert two.figures().passes == 2


def test_flying_a_plan_matches_exact_geometry() -> None:
    from gcs.planning.field import CircleObstacle, Field
    from gcs.planning.plan import PlanParams
    from gcs.planning.planner import plan_field

    field = Field(
        Polygon([(0, 0), (50, 0), (45, 30), (0, 24)]),
        obstacles=(CircleObstacle(center=(20.0, 12.0), radius=2.0, height=8.0),),
        origin=(114.65, 33.62),
    )
    plan = plan_field(field, PlanParams(drones=2))
    cov = LiveCoverage.from_plan(plan, field.sprayable())
    lines, r = [], plan.params.spray_radius
    for v, tr in enumerate(plan.trajectories()):
        cov.add_many(v, tr.t, tr.position, tr.spray, airborne=tr.position[:, 2] > 0.5)
        lines += [tr.position[a:b, :2] for a, b in runs(tr.spray)]
    fps = [(LineString(p) if len(p) > 1 else Point(p[0])).buffer(r, quad_segs=64) for p in lines]
    region = field.sprayable()
    over = shapely.union_all(
        [fps[i].intersection(fps[j]) for i in range(len(fps)) for j in range(i + 1, len(fps))]
    )
    fig = cov.figures()
    assert fig.coverage.missed_m2 == pytest.approx(
        region.difference(shapely.union_all(fps)).area, abs=0.005 * region.area
    )
    assert fig.coverage.over_sprayed_m2 == pytest.approx(
        region.intersection(over).area, abs=0.005 * region.area
    )
    assert fig.deviation.max_m == pytest.approx(0.0, abs=1e-9)
    assert fig.spray_deviation is not None and fig.spray_deviation.samples > 0
    assert fig.operation_time_s is not None and fig.operation_time_s > 0


# -- incremental = batch ----------------------------------------------------------------------


def feed_one_by_one(cov: LiveCoverage, v: int, t, xy, pump) -> int:
    return sum(cov.add(v, ti, p, bool(o)) for ti, p, o in zip(t, xy, pump, strict=True))


def test_incremental_equals_batch() -> None:
    region, vehicles = SCENARIOS["lanes"]()
    verts, on = vehicles[0]
    t, xy, pump = fly(verts, on)
    t[500:] += 3.0  # a telemetry gap mid-lane
    a = LiveCoverage(region, spray_radius=R, n_vehicles=1)
    b = LiveCoverage(region, spray_radius=R, n_vehicles=1)
    assert feed_one_by_one(a, 0, t, xy, pump) == b.add_many(0, t, xy, pump) == len(t)
    assert np.array_equal(a.passes, b.passes)
    assert a.figures() == b.figures()


@settings(max_examples=25)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 1.5),  # time step
            st.floats(-3.0, 3.0),  # dx
            st.floats(-3.0, 3.0),  # dy
            st.booleans(),  # pump
            st.sampled_from([False, False, False, False, True]),  # NaN position
        ),
        min_size=1,
        max_size=40,
    ),
    st.integers(1, 39),
)
def test_incremental_equals_batch_for_any_stream(steps: list, split: int) -> None:
    dt, dx, dy, pump, bad = (np.array(c) for c in zip(*steps, strict=True))
    t = np.cumsum(dt)
    t[::7] -= 0.5  # some samples out of order
    xy = np.column_stack([10 + np.cumsum(dx), 10 + np.cumsum(dy)])
    xy[bad.astype(bool)] = np.nan
    region = box(0, 0, 20, 20)
    a = LiveCoverage(region, spray_radius=1.0, n_vehicles=1, resolution=0.25)
    b = LiveCoverage(region, spray_radius=1.0, n_vehicles=1, resolution=0.25)
    na = feed_one_by_one(a, 0, t, xy, pump)
    nb = b.add_many(0, t[:split], xy[:split], pump[:split])
    nb += b.add_many(0, t[split:], xy[split:], pump[split:])
    assert na == nb
    assert np.array_equal(a.passes, b.passes)
    assert a.figures() == b.figures()


# -- sample rules -----------------------------------------------------------------------------


def cover(cov: LiveCoverage, x: float, y: float) -> int:
    """Passes of the cell containing (x, y)."""
    r, c = cov.grid.cell_of(np.array([x, y]))
    return int(cov.passes[r, c])


def test_a_single_pump_on_sample_stamps_a_disc() -> None:
    cov = LiveCoverage(box(0, 0, 20, 20), spray_radius=R, n_vehicles=1)
    cov.add(0, 0.0, (10, 10), True)
    cov.add(0, 0.02, (10.1, 10), False)
    # Exactly the cells whose centre lies within R (the disc is exact, not approximated).
    g = cov.grid
    cx = g.origin[0] + (np.arange(g.shape[1]) + 0.5) * g.resolution
    cy = g.origin[1] + (np.arange(g.shape[0]) + 0.5) * g.resolution
    inside = (cx[None, :] - 10) ** 2 + (cy[:, None] - 10) ** 2 <= R**2
    assert np.array_equal(cov.passes == 1, inside)
    assert cov.figures().coverage.sprayed_m2 == pytest.approx(np.pi * R**2, rel=0.01)


def test_pump_off_samples_stamp_nothing() -> None:
    cov = LiveCoverage(box(0, 0, 20, 20), spray_radius=R, n_vehicles=1)
    t, xy, _ = fly([(0, 10), (20, 10)], [True])
    assert cov.add_many(0, t, xy, False) == len(t)
    assert cov.passes.max() == 0 and cov.figures().passes == 0
    assert cov.figures().coverage.missed_pct == pytest.approx(100.0)


def test_a_telemetry_gap_stamps_no_segment_and_keeps_the_pass() -> None:
    cov = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1, max_gap_s=1.0)
    cov.add(0, 0.0, (5, 10), True)
    cov.add(0, 0.5, (5.2, 10), True)  # within the gap limit: stamped
    cov.add(0, 3.0, (30, 10), True)  # 2.5 s later: a disc, no stripe across
    cov.add(0, 4.0, (5.3, 10), True)  # back (within max_speed): the same pass, not re-counted
    assert cover(cov, 17, 10) > 0  # the segment back is stamped
    assert cov.passes.max() == 1
    assert cov.figures().passes == 1
    gap = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1)
    gap.add_many(0, [0.0, 0.5, 3.0], [(5, 10), (5.2, 10), (30, 10)], True)
    assert cover(gap, 17, 10) == 0
    assert cover(gap, 30, 10) == 1 and cover(gap, 5, 10) == 1
    assert gap.figures().coverage.sprayed_m2 == pytest.approx(
        LineString([(5, 10), (5.2, 10)]).buffer(R, quad_segs=64).area + np.pi * R**2, rel=0.01
    )


def test_a_jump_faster_than_max_speed_is_a_gap() -> None:
    cov = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1, max_speed=20.0)
    cov.add_many(0, [0.0, 0.1], [(5, 10), (35, 10)], True)  # 300 m/s: a glitch
    assert cover(cov, 20, 10) == 0 and cover(cov, 35, 10) == 1
    slow = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1, max_speed=None)
    slow.add_many(0, [0.0, 0.1], [(5, 10), (35, 10)], True)
    assert cover(slow, 20, 10) == 1


def test_an_unknown_vehicle_raises_naming_it() -> None:
    cov = LiveCoverage(box(0, 0, 10, 10), spray_radius=R, n_vehicles=2)
    for bad in (2, -1, "0", 1.5, True):
        with pytest.raises(ValueError, match=f"unknown vehicle {bad!r}"):
            cov.add(bad, 0.0, (1, 1), True)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown vehicle 7"):
        cov.add_many(7, [0.0], [(1, 1)], [True])
    assert cov.add(np.int64(1), 0.0, (1, 1), True)


def test_non_finite_and_out_of_order_samples_are_skipped() -> None:
    cov = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1)
    ref = LiveCoverage(box(0, 0, 40, 20), spray_radius=R, n_vehicles=1)
    assert cov.add(0, 0.0, (5, 10), True)
    assert not cov.add(0, 0.1, (np.nan, 10), True)
    assert not cov.add(0, np.inf, (6, 10), True)
    assert not cov.add(0, -1.0, (30, 10), True)  # older than the last accepted sample
    assert cov.add(0, 0.2, (6, 10), True)  # joins (5, 10): the chain survives a skip
    ref.add_many(0, [0.0, 0.2], [(5, 10), (6, 10)], True)
    assert np.array_equal(cov.passes, ref.passes)
    fig = cov.figures()
    assert (fig.samples, fig.skipped, fig.passes) == (2, 3, 1)
    assert cov.add_many(0, [0.3, 0.4], [(np.nan, 1), (7, 10)], True) == 1
    assert cov.add_many(0, [], [], True) == 0
    assert cov.figures().skipped == 4


def test_pass_ids_restart_exactly(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(live, "_PID_MAX", 3)
    cov = LiveCoverage(box(0, 0, 20, 20), spray_radius=R, n_vehicles=1)
    t, xy, pump = fly([(2, 5), (18, 5), (18, 10), (2, 10)], [True, True, True])
    for k in range(8):  # 8 passes of the same U-turn, each crossing itself
        cov.add_many(0, t + 100 * k, xy, pump)
        cov.add(0, 100 * k + 99, (0, 0), False)
    assert cov.passes.max() == 8
    assert cov.figures().passes == 8


def test_rejects_bad_configuration() -> None:
    region = box(0, 0, 10, 10)
    with pytest.raises(ValueError, match="resolution"):
        LiveCoverage(region, spray_radius=R, n_vehicles=1, resolution=0)
    with pytest.raises(ValueError, match="spray_radius"):
        LiveCoverage(region, spray_radius=0, n_vehicles=1)
    with pytest.raises(ValueError, match="n_vehicles"):
        LiveCoverage(region, spray_radius=R, n_vehicles=0)
    with pytest.raises(ValueError, match="empty"):
        LiveCoverage(Polygon(), spray_radius=R, n_vehicles=1)
    with pytest.raises(ValueError, match="max_cells"):
        LiveCoverage(box(0, 0, 2000, 2000), spray_radius=R, n_vehicles=1)
    with pytest.raises(ValueError, match="planned_paths has 1 entries for 2"):
        LiveCoverage(region, spray_radius=R, n_vehicles=2, planned_paths=[[(0, 0), (1, 1)]])
    with pytest.raises(ValueError, match=r"vehicle 0 must be \(n, 2\|3\)"):
        LiveCoverage(region, spray_radius=R, n_vehicles=1, planned_paths=[[0, 1, 2]])
    with pytest.raises(ValueError, match="spray flags of vehicle 0"):
        LiveCoverage(
            region,
            spray_radius=R,
            n_vehicles=1,
            planned_paths=[[(0, 0), (1, 1)]],
            planned_spray=[[True]],
        )
    cov = LiveCoverage(region, spray_radius=R, n_vehicles=1)
    with pytest.raises(ValueError, match=r"xy must be \(2, 2\|3\)"):
        cov.add_many(0, [0.0, 1.0], [(1, 1)], True)


# -- deviation and operation time -------------------------------------------------------------


def test_deviation_of_an_offset_track() -> None:
    plan_a = np.array([(0, 5), (40, 5), (40, 15), (0, 15)], float)  # a U with two corners
    plan_b = np.column_stack([np.linspace(0, 40, 9), np.full(9, 2.0), np.full(9, 3.0)])  # (n, 3)
    cov = LiveCoverage(
        box(0, 0, 40, 20), spray_radius=R, n_vehicles=2, planned_paths=[plan_a, plan_b]
    )
    flown = LineString(plan_a).offset_curve(0.3, join_style="round")  # 0.3 m everywhere
    pts = shapely.get_coordinates(flown.segmentize(0.1))
    cov.add_many(0, np.arange(len(pts)) * 0.02, pts, True)
    cov.add(0, 1e3, (100, 100), False, on_plan=False)  # off the plan: not measured
    xs = np.linspace(0, 40, 401)
    cov.add_many(1, xs / SPEED, np.column_stack([xs, np.full_like(xs, 1.7)]), False)
    fig = cov.figures()
    for d in (*fig.deviation_by_vehicle, fig.deviation):
        assert d.max_m == pytest.approx(0.3, abs=0.01)
        assert d.p95_m == pytest.approx(0.3, abs=0.01)
    assert fig.deviation.samples == len(pts) + len(xs)
    assert fig.spray_deviation is None


def test_a_re_fly_path_added_to_the_plan_is_measured_and_survives_a_snapshot() -> None:
    main = np.array([(0, 5), (40, 5)], float)
    cov = LiveCoverage(
        box(0, 0, 40, 20), spray_radius=R, n_vehicles=1, planned_paths=[main],
        planned_spray=[[True, True]],
    )  # fmt: skip
    xs = np.linspace(0, 40, 201)
    cov.add_many(0, xs / SPEED, np.column_stack([xs, np.full_like(xs, 5.2)]), True)
    # the re-fly: a leg along y = 15, flown 0.4 m off; no segment joins it to the plan
    cov.add_planned_path(0, np.array([(40, 15, 3), (0, 15, 3)], float), [True, True])
    t0 = 40 / SPEED + 10
    cov.add_many(0, t0 + xs / SPEED, np.column_stack([xs[::-1], np.full_like(xs, 15.4)]), True)
    fig = cov.figures()
    assert fig.deviation.max_m == pytest.approx(0.4, abs=0.01)
    assert fig.spray_deviation.max_m == pytest.approx(0.4, abs=0.01)
    # a point between the two paths is far from both (it would be 0 on a joining segment)
    cov.add(0, t0 + 20, (20, 10), True)
    assert cov.figures().deviation.max_m == pytest.approx(5.0, abs=0.01)
    back = LiveCoverage.restore(cov.snapshot())
    back.add(0, t0 + 21, (10, 14.0), True)
    assert back.figures().deviation.max_m == pytest.approx(5.0, abs=0.01)
    assert back.figures().deviation.samples == cov.figures().deviation.samples + 1
    with pytest.raises(ValueError, match="non-finite"):
        cov.add_planned_path(0, [(0, np.nan)])
    with pytest.raises(ValueError, match="2 spray flags for 1 path points"):
        cov.add_planned_path(0, [(0, 1)], [True, False])


def test_spray_deviation_measures_against_the_planned_pump_on_part() -> None:
    path = np.array([(0, 5), (40, 5), (40, 15), (0, 15)], float)
    spray = np.array([True, True, False, False])  # only the first lane sprays
    cov = LiveCoverage(
        box(0, 0, 40, 20),
        spray_radius=R,
        n_vehicles=1,
        planned_paths=[path],
        planned_spray=[spray],
    )
    cov.add(0, 0.0, (10, 5.2), True)
    cov.add(0, 1.0, (10, 14), True)  # pump on over the unsprayed lane: 9 m from the spray part
    cov.add(0, 2.0, (20, 15.5), False)  # pump off: whole-path deviation only
    fig = cov.figures()
    assert fig.deviation.max_m == pytest.approx(1.0)
    assert fig.spray_deviation is not None
    assert fig.spray_deviation.samples == 2
    assert fig.spray_deviation.max_m == pytest.approx(9.0)


def test_operation_time_spans_the_airborne_samples() -> None:
    cov = LiveCoverage(box(0, 0, 20, 20), spray_radius=R, n_vehicles=2)
    assert cov.figures().operation_time_s is None
    cov.add(0, 1.0, (1, 1), False, airborne=False)
    cov.add(0, 2.0, (1, 1), False, airborne=True)
    cov.add_many(1, [3.0, 9.5, 12.0], [(2, 2)] * 3, False, airborne=[True, True, False])
    cov.add(0, 5.0, (1, 1), False, airborne=True)
    fig = cov.figures()
    assert (fig.first_airborne_t, fig.last_airborne_t) == (2.0, 9.5)
    assert fig.operation_time_s == pytest.approx(7.5)
    d = fig.to_dict()
    assert d["operation_time_s"] == pytest.approx(7.5) and d["deviation"]["max_m"] is None


# -- snapshots --------------------------------------------------------------------------------


def test_snapshot_round_trip_continues_the_map_exactly() -> None:
    region, vehicles = SCENARIOS["u_turn_one_pass"]()
    verts, on = vehicles[0]
    t, xy, pump = fly(verts, on)
    plan = [np.asarray(verts, float), np.array([(0, 2), (40, 2)], float)]
    spray = [np.array([True, True, True, True]), None]

    def new() -> LiveCoverage:
        return LiveCoverage(
            region, spray_radius=R, n_vehicles=2, planned_paths=plan, planned_spray=spray
        )

    whole, split = new(), new()
    whole.add_many(0, t, xy + 0.05, pump)
    whole.add_many(1, t, xy, pump)
    half = len(t) // 2  # mid-pass: the restored map must not count the U-turn twice
    split.add_many(0, t[:half], xy[:half] + 0.05, pump[:half])
    split.add_many(1, t[:half], xy[:half], pump[:half])
    data = split.snapshot()
    assert len(data) < 100_000
    back = LiveCoverage.restore(data)
    assert np.array_equal(back.passes, split.passes)
    assert back.figures() == split.figures()
    back.add_many(0, t[half:], xy[half:] + 0.05, pump[half:])
    back.add_many(1, t[half:], xy[half:], pump[half:])
    assert np.array_equal(back.passes, whole.passes)
    assert back.figures() == whole.figures()
    assert back.passes.max() == 2  # two vehicles, one pass each
    assert np.array_equal(back.grid.sprayable, whole.grid.sprayable)
    with pytest.raises(ValueError):
        LiveCoverage.restore(b"not a snapshot")
