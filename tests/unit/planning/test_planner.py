"""The whole planner on real fields: safety, coverage, limits, and the plan document."""

from pathlib import Path

import numpy as np
import pytest
import shapely
import shapely.ops
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import MultiPolygon, Polygon, box

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.planning import flight as planner_module
from gcs.planning.apf import ApfConfig, Obstacles
from gcs.planning.errors import PlanningError
from gcs.planning.field import CircleObstacle, Field, PolygonObstacle
from gcs.planning.field_spec import load_field_spec
from gcs.planning.plan import ApfParams, Plan, PlanParams, effective_apf
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field
from gcs.planning.pump import ON_EDGE, sprayable_region
from gcs.planning.route import resample_route

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"


@pytest.fixture(scope="module")
def paper() -> tuple[Field, Plan]:
    field = load_field_spec(EXAMPLES / "paper_field.json")
    return field, plan_field(field, PlanParams())


def check_invariants(field: Field, plan: Plan) -> None:
    """What every plan must satisfy, whatever the field."""
    params = plan.params
    apf = effective_apf(params)
    trajs = plan.trajectories()
    # Drones share one clock; a drone whose share ends early (no re-fly legs) is held at its
    # last sample for the check, as the planner checks it (it really climbs and goes home).
    grid = max((t.t for t in trajs), key=len)
    for t in trajs:
        assert np.allclose(t.t, grid[: len(t.t)])
    pos = np.stack(
        [np.concatenate([t.position[:, :2], np.repeat(t.position[-1:, :2],
                         len(grid) - len(t.t), axis=0)]) for t in trajs], axis=1
    )  # fmt: skip  # (K, N, 2)
    # No sample inside an obstacle grown by the safety clearance.
    for obs in field.obstacles:
        d = shapely.distance(obs.footprint, shapely.points(pos.reshape(-1, 2)))
        assert d.min() >= apf.clearance - 0.05
    # Separation never below the set minimum.
    if len(trajs) > 1:
        rel = pos[:, :, None, :] - pos[:, None, :, :]
        dist = np.linalg.norm(rel, axis=-1)
        iu = np.triu_indices(len(trajs), 1)
        assert dist[:, iu[0], iu[1]].min() >= apf.separation - 0.05
    region = sprayable_region(field, 0.0)
    for t in trajs:
        # Sprayed samples lie inside the sprayable part of the field, to within ON_EDGE (a
        # drone line may run along the boundary, and its drone settle onto it from outside)
        # and the plan's 0.1 mm rounding.
        on = t.position[t.spray, :2]
        if len(on):
            assert shapely.contains_xy(region.buffer(ON_EDGE + 1e-3), on[:, 0], on[:, 1]).all()
        # Within v_max, and a_max but where braking alone needs more (rare, ≤ 10 %).
        speed = np.linalg.norm(t.velocity, axis=1)
        assert speed.max() <= params.v_max + 1e-3
        assert np.linalg.norm(t.acceleration, axis=1).max() <= 1.1 * params.max_accel
        # Yaw turns at PX4's auto yaw rate at most (45°/s), never flips with a detour.
        dyaw = (np.diff(t.yaw) + np.pi) % (2 * np.pi) - np.pi
        assert np.abs(dyaw / np.diff(t.t)).max() <= np.radians(45.0) * 1.01
        assert np.all(np.diff(t.t) > 0)


def test_refly_closes_the_obstacle_shadows_safely(paper) -> None:
    field, base = paper
    plan = predict_coverage(field, plan_field(field, PlanParams(refly_gaps=True)))
    check_invariants(field, plan)
    base = predict_coverage(field, base)
    m, m0 = plan.metrics, base.metrics
    assert m.predicted_missed_pct < 1.0 < m0.predicted_missed_pct
    assert m.predicted_over_sprayed_pct < 2.0
    # a contour leg sprays the ring round the water tower that no lane-line leg reaches
    ring = [
        t.position[t.spray, :2]
        for t in plan.trajectories()
        if (np.abs(np.hypot(*(t.position[t.spray, :2] - [60.0, 57.0]).T) - 9.15) < 0.1).sum() > 20
    ]
    assert ring
    assert m.spray_phase_time_s > m0.spray_phase_time_s
    # the main passes are the same; legs come after them, for some drones only
    t_main = len(base.drones[0].samples.t)
    lengths = [len(d.samples.t) for d in plan.drones]
    assert min(lengths) >= t_main and max(lengths) > t_main
    for d, d0 in zip(plan.drones, base.drones, strict=True):
        assert d.samples.x[:t_main] == d0.samples.x


def sprayed_swaths(plan: Plan) -> shapely.Geometry:
    """The union of every drone's pump-on swaths (flat-ended, spray radius wide)."""
    r = plan.params.spray_radius
    capsules = []
    for t in plan.trajectories():
        xy = t.position[:, :2]
        edges = np.diff(np.concatenate([[0], t.spray.astype(int), [0]]))
        for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True):
            if b - a >= 2:
                capsules.append(shapely.LineString(xy[a:b]).buffer(r, cap_style="flat"))
    return shapely.union_all(capsules)


def coverage_of_lanes(field: Field, plan: Plan) -> float:
    """Share of what the lanes are to spray, away from obstacles, inside some pump-on swath.

    What a lane is to spray: the swath along each of its drone lines wherever that line is
    in the sprayable region (the pump's rule: the drone's centre in the field, off over
    obstacles and holes; a piece shorter than the pump's shortest run is not sprayed),
    less one sample step at each end of each piece (the pump switches
    on the sample grid, so a swath ends within ``speed·dt`` of the boundary it crosses). The
    corner a flat swath cannot reach where a lane meets an oblique edge is not the lane's.
    "Away" is 20 m beyond the grown surface of every obstacle: the detour and the rejoin of
    drones round an obstacle leave gaps there (re-flown by ``refly_gaps`` and the coverage
    layer); everywhere else every lane must be sprayed. 1.0 when nothing is left to check
    (0.0 if the lanes reach nothing of a field wider than a few swaths away from obstacles).
    """
    params = plan.params
    r = params.spray_radius
    step = params.speed * params.dt
    shortest = params.speed * params.min_spray_on  # a shorter piece keeps its pump off
    region = sprayable_region(field, params.spray_off_buffer, r, params.wind_from_deg)
    offsets = [d.offset[1] for d in plan.drones]
    reach = []
    for lane in plan.lanes:
        a, b = np.array(lane.start), np.array(lane.end)
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])
        for o in offsets:
            far = 1e4 * u  # the whole line: its lane's turns may lie outside the field
            cut = shapely.LineString([a + o * n - far, b + o * n + far]).intersection(region)
            for g in getattr(cut, "geoms", [cut]):
                if isinstance(g, shapely.LineString) and g.length > max(2 * step, shortest):
                    inner = shapely.ops.substring(g, step, g.length - step)
                    reach.append(inner.buffer(r, cap_style="flat"))
    sprayed = sprayed_swaths(plan)
    apf = effective_apf(params)
    near = shapely.union_all([o.footprint.buffer(apf.clearance + 20.0) for o in field.obstacles])
    away = field.sprayable().difference(near)
    target = shapely.union_all(reach).intersection(away)
    if target.area < 1.0:  # nothing to check; but lanes that reach none of the field are wrong
        return 1.0 if away.area < 1.0 or plan.params.drones * 2 * r * 10 > away.area else 0.0
    return float(target.intersection(sprayed).area / target.area)


def test_paper_field_plan_is_safe_and_covers_every_lane(paper) -> None:
    field, plan = paper
    check_invariants(field, plan)
    assert len(plan.drones) == 5 and plan.metrics.lane_count == 6
    assert coverage_of_lanes(field, plan) > 0.99
    m = plan.metrics
    assert m.min_obstacle_clearance_m >= effective_apf(plan.params).clearance - 0.05
    assert 200.0 < m.spray_phase_time_s < 300.0
    for t in plan.trajectories():
        assert np.linalg.norm(t.acceleration, axis=1).max() <= 1.02 * plan.params.max_accel
        # Samples are consistent: position advances by the mean velocity of each step.
        v_fd = np.diff(t.position, axis=0) / np.diff(t.t)[:, None]
        v_mid = 0.5 * (t.velocity[1:] + t.velocity[:-1])
        assert np.linalg.norm(v_fd - v_mid, axis=1).max() < 0.08


def test_predicted_coverage_is_filled_in_and_bounded(paper) -> None:
    field, plan = paper
    assert plan.metrics.predicted_missed_pct is None  # not part of planning itself
    m = predict_coverage(field, plan).metrics
    # Today's figures on the paper's field are 1.2 % missed (round the obstacles) and 0.6 %
    # over-sprayed (3.9 % and 0.7 % before the blocked drones went round at the bypass
    # speed): guard against regressions.
    assert 0.0 < m.predicted_missed_pct < 1.5
    assert 0.0 <= m.predicted_over_sprayed_pct < 0.8
    # fill_gaps sprays what a wide detour leaves (the bypass at full speed)
    wide = ApfParams(bypass_radius=0)
    loose = predict_coverage(field, plan_field(field, PlanParams(apf=wide))).metrics
    filled = predict_coverage(field, plan_field(field, PlanParams(apf=wide, fill_gaps=True)))
    assert m.predicted_missed_pct < loose.predicted_missed_pct - 2.0
    assert filled.metrics.predicted_missed_pct < loose.predicted_missed_pct


def test_plan_round_trips_through_json_and_lonlat_matches_xy(paper) -> None:
    field, plan = paper
    again = Plan.model_validate_json(plan.model_dump_json())
    assert again.metrics == plan.metrics
    d = again.drones[2].samples
    x, y = field.frame.to_enu(np.array(d.lon), np.array(d.lat))
    assert np.abs(x - np.array(d.x)).max() < 0.01
    assert np.abs(y - np.array(d.y)).max() < 0.01
    assert Plan.model_json_schema()["title"] == "Plan"


def test_spray_is_off_on_turns_and_over_holes() -> None:
    field = load_field_spec(EXAMPLES / "l_field_hole.json")
    plan = plan_field(field, PlanParams())
    check_invariants(field, plan)
    r = plan.params.spray_radius
    for t in plan.trajectories():
        on = t.position[t.spray, :2]
        for hole in field.holes:
            # No part of a swath lands in a no-spray hole.
            assert shapely.distance(hole, shapely.points(on)).min() >= r - 1e-6
        assert shapely.contains_xy(field.boundary.buffer(1e-6), on[:, 0], on[:, 1]).all()
    assert coverage_of_lanes(field, plan) > 0.97


def test_a_drone_line_along_the_fields_edge_sprays() -> None:
    """An L whose arm is 5½ swaths wide: band 0's outer line runs exactly along the arm's
    edge, and the next band does not spray that strip (it is band 0's). Found by the random
    fields: the interior-only region test kept that pump off and a 1.5 m strip went dry."""
    field = Field(
        boundary=box(0, 0, 97, 30).difference(box(48.5, 16.5, 98, 31)), origin=(8.5, 47.4)
    )
    plan = plan_field(field, PlanParams(drones=6))
    check_invariants(field, plan)
    shares = []
    for t in plan.trajectories():
        xy = t.position[:, :2]
        along = (np.abs(xy[:, 1] - 16.5) < 0.01) & (xy[:, 0] > 52) & (xy[:, 0] < 94)
        if along.sum() > 20:
            shares.append(float(t.spray[along].mean()))
    assert sorted(shares) == [0.0, 1.0]  # band 1's line there is not fresh; band 0's sprays
    assert coverage_of_lanes(field, plan) > 0.999


@pytest.mark.parametrize("drones", [1, 2, 3])
def test_any_formation_size_plans(drones: int) -> None:
    field = Field(boundary=box(0, 0, 60, 40), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(drones=drones))
    check_invariants(field, plan)
    assert coverage_of_lanes(field, plan) > 0.99


@st.composite
def fields(draw) -> Field:
    """Convex and concave fields of random size and heading, with holes and obstacles.

    Shapes: rectangles, triangles, L- and U-shapes; optionally a pond (hole); up to three
    trees anywhere in the field (even close to its edge or to each other, as long as a drone
    fits between them) and optionally a rectangular building.
    """
    w = draw(st.floats(40, 120))
    h = draw(st.floats(30, 80))
    kind = draw(st.sampled_from(["rect", "triangle", "L", "U"]))
    if kind == "triangle":
        shape = Polygon([(0, 0), (w, 0), (draw(st.floats(0, w)), h)])
    else:
        shape = box(0, 0, w, h)
        if kind == "L":
            shape = shape.difference(box(w * 0.5, h * 0.55, w + 1, h + 1))
        elif kind == "U":
            shape = shape.difference(box(w * 0.35, h * 0.4, w * 0.65, h + 1))
    if draw(st.booleans()):
        pond = shapely.Point(shape.centroid).buffer(draw(st.floats(2.0, 6.0)))
        if shape.buffer(-3).contains(pond):
            shape = shape.difference(pond)
    shape = affinity.rotate(shape, draw(st.floats(0, 180)), origin=(0, 0))
    minx, miny, maxx, maxy = shape.bounds
    obstacles: list = []
    for _ in range(draw(st.integers(0, 3))):
        centre = shapely.Point(draw(st.floats(minx, maxx)), draw(st.floats(miny, maxy)))
        tree = CircleObstacle((centre.x, centre.y), draw(st.floats(1.0, 4.0)), 8.0, "tree")
        if not shape.contains(centre):
            continue
        # Two obstacles closer than a drone can pass between are a separate case.
        if all(o.footprint.distance(tree.footprint) > 5.0 for o in obstacles):
            obstacles.append(tree)
    if draw(st.booleans()):
        bx, by = draw(st.floats(minx, maxx)), draw(st.floats(miny, maxy))
        barn = box(bx, by, bx + draw(st.floats(4, 15)), by + draw(st.floats(4, 10)))
        if shape.contains(barn) and all(o.footprint.distance(barn) > 5.0 for o in obstacles):
            obstacles.append(PolygonObstacle(barn, 6.0, "building"))
    return Field(boundary=shape, obstacles=tuple(obstacles), origin=(8.5, 47.4))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(field=fields(), drones=st.integers(1, 8))
def test_random_fields_give_safe_plans(field: Field, drones: int) -> None:
    plan = plan_field(field, PlanParams(drones=drones))
    check_invariants(field, plan)
    # 7,200 random fields of this generator (24 seeds × 300): no failure; lowest 0.953,
    # each seed's 1 % quantile ≥ 0.983, median 1.0; what is left is drones rejoining their
    # lines late after a detour.
    assert coverage_of_lanes(field, plan) > 0.93


def test_an_obstacle_dead_on_the_leaders_lane_needs_the_loop_force() -> None:
    """The local minimum at plan level: a tree centred on the leader's line."""
    tree = CircleObstacle((75.0, 7.5), 3.0, 8.0, "tree")
    field = Field(boundary=box(0, 0, 150, 30), obstacles=(tree,), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams())
    check_invariants(field, plan)
    stuck = PlanParams(apf=PlanParams().apf.model_copy(update={"mu": 0.0}))
    with pytest.raises(PlanningError, match="stuck"):
        plan_field(field, stuck)


# Fields the random-field sweep (the generator above, 7,200 examples) found; their
# coordinates as drawn, so that the flight is the one that failed.


def test_a_barn_near_a_turn_does_not_hold_a_drone_by_its_walls_adding_up() -> None:
    """Five drones turn at a triangle's corner; drone 3's goal lies behind a barn. Each wall
    and corner of the barn is a braking-envelope term; their corrections added up cancelled
    the drone's whole command 2.9 m from the barn, outside the loop force's reach, and it
    stood there ("stuck"). Met nearest first, the walls behind the first are already met."""
    outline = Polygon([(-1.1146774134044588, 52.12782005020348),
                       (59.98628702691379, 1.2827192696433638), (0.0, 0.0)])  # fmt: skip
    pond = shapely.Point(19.62386987116978, 17.803513106615615).buffer(4.045079888252584)
    barn = PolygonObstacle(box(16.164, 0.93, 23.571, 6.756), 6.0, "building")
    field = Field(boundary=outline.difference(pond), obstacles=(barn,), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(drones=5))
    check_invariants(field, plan)
    assert coverage_of_lanes(field, plan) > 0.99


def test_drones_in_file_on_a_turn_past_a_tree_keep_within_a_max() -> None:
    """Seven drones in file on a turn, a tree on it: drone 2 stopped in front of the tree and
    drone 4, following its slot, closed on it; keeping the separation then needed 2.29 m/s²
    and the plan was refused. (Now the stretch would be flown again slower; with the
    repulsion gated to the drones the tree stands in the way of, it no longer comes to it.)"""
    outline = Polygon([(120.0, 60.831923502403214), (120.0, 0.0), (0.0, 0.0),
                       (0.0, 60.831923502403214), (42.0, 60.831923502403214),
                       (42.0, 24.332769400961286), (78.0, 24.332769400961286),
                       (78.0, 60.831923502403214)])  # fmt: skip
    trees = (
        CircleObstacle((0.001, 38.81098712478313), 2.7142460916481768, 8.0, "tree"),
        CircleObstacle((3.3, 0.0), 3.248883299167418, 8.0, "tree"),
    )
    field = Field(boundary=outline, obstacles=trees, origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(drones=7))
    check_invariants(field, plan)
    assert coverage_of_lanes(field, plan) > 0.99


def test_a_stretch_needing_more_than_a_max_is_flown_again_slower(monkeypatch) -> None:
    """The mechanism on its own: a flight that needs 5 m/s² wherever the reference passes
    s = 50 m faster than 2 m/s is flown again with the speed capped there (0.6 × 5 = 3 m/s,
    then 1.8 m/s), and only there."""
    route = resample_route(np.array([[0.0, 0.0], [200.0, 0.0]]), np.zeros(2))
    params = PlanParams(drones=1)
    profiles = []

    def flight_needing_less_speed(route, v, slot_off, obs, cfg, dt):
        profiles.append(v)
        acc = np.zeros((len(route.s), 1, 2))
        acc[(np.abs(route.s - 50.0) < 5.0) & (v > 2.0), 0, 1] = 5.0
        xy = route.xy[:, None, :]
        return planner_module.Flight(
            t=route.s / 5.0, s=route.s, ref_xy=route.xy, lane=route.lane, slots=xy, pos=xy,
            vel=np.zeros_like(xy), acc=acc,
        )  # fmt: skip

    monkeypatch.setattr(planner_module, "fly_formation", flight_needing_less_speed)
    none = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    flight = planner_module.fly_slowing_where_needed(
        route, np.zeros((1, 2)), none, ApfConfig(), params
    )
    assert np.abs(flight.acc).max() == 0.0
    assert len(profiles) == 3  # as planned, at 3 m/s there, at 1.8 m/s there
    near = np.abs(route.s - 50.0) < 5.0
    assert profiles[-1][near].max() <= 0.6**2 * params.speed + 1e-9
    far = (route.s < 5.0) | (route.s > 80.0)  # beyond the braking into and out of the cap
    np.testing.assert_array_equal(profiles[-1][far], profiles[0][far])


def test_a_drone_settling_onto_its_line_along_the_edge_sprays() -> None:
    """One drone; lane 5 runs along the L's inner edge. After the tree's detour the drone
    comes out of the turn a few cm outside the field and settles onto its line; with the
    region test at 0.1 mm its pump stayed off for the lane's first 8 m."""
    outline = Polygon([(-30.807953556643604, 25.5121539202728), (0.0, 0.0),
                       (-19.1341154402046, -23.1059651674827),
                       (-34.5380922185264, -10.3498882073463),
                       (-25.92774027043433, 0.04779611802091388),
                       (-41.33171704875613, 12.803873078157315)])  # fmt: skip
    tree = CircleObstacle((-17.739434365147876, 0.0), 1.3, 8.0, "tree")
    field = Field(boundary=outline, obstacles=(tree,), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(drones=1))
    check_invariants(field, plan)
    assert coverage_of_lanes(field, plan) > 0.99


def test_the_flush_band_sprays_where_the_other_bands_line_leaves_the_field() -> None:
    """Eight drones, two bands over an L 40 m wide: the second band is laid flush with the
    far edge and keeps off the lines the first band sprays. Beside the notch (x > 20,
    y > 28.5) the first band's line at x = 20.5 is out of the field, so the flush band's line
    at 19.5 must spray the strip between 19 and the edge; it did not, and it went dry."""
    outline = Polygon([(0, 0), (0, 51.86), (20, 51.86), (20, 28.52), (40, 28.52), (40, 0)])
    field = Field(boundary=outline, origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(drones=8))
    check_invariants(field, plan)
    strip = box(19.0, 30.0, 20.0, 50.0)
    assert strip.intersection(sprayed_swaths(plan)).area > 0.99 * strip.area
    assert coverage_of_lanes(field, plan) > 0.999


E2E_FIELD = Field(boundary=box(0, 5, 40, 35), origin=(8.5, 47.4),
                  obstacles=(CircleObstacle((22.0, 19.0), 1.5, 8.0, "tree"),))  # fmt: skip
E2E_PARAMS = {"drones": 5, "spray_radius": 2.5, "speed": 4.0, "refly_gaps": True}


def test_the_e2e_field_with_re_fly_is_planned_within_one_percent() -> None:
    """The field the flown end-to-end test sprays (#8 asks ≤ 1 % missed and over-sprayed):
    the plan's own prediction leaves margin for the flight. Neighbours keep their lines past
    the tree (the repulsion gate); the drone whose lane it blocks goes round it close at the
    bypass speed. Going round at full speed, 3 m out, left 0.84 % missed and 0.73 %
    over-sprayed even with its gap re-flown."""
    plan = predict_coverage(E2E_FIELD, plan_field(E2E_FIELD, PlanParams(**E2E_PARAMS)))
    check_invariants(E2E_FIELD, plan)
    m = plan.metrics
    assert m.predicted_missed_pct < 0.5 and m.predicted_over_sprayed_pct < 0.5, m
    wide = PlanParams(**E2E_PARAMS, apf=ApfParams(bypass_radius=0))
    old = predict_coverage(E2E_FIELD, plan_field(E2E_FIELD, wide)).metrics
    assert old.predicted_missed_pct > m.predicted_missed_pct + 0.2
    assert old.predicted_operation_time_s > m.predicted_operation_time_s + 10.0


def test_a_drone_whose_lane_a_tree_blocks_goes_round_it_close_at_the_bypass_speed() -> None:
    """The blocked drone (lane y = 17.5 m, 1.5 m beside the tree's centre) slows to the
    speed at which it turns on the bypass radius, and the formation with it: it keeps
    within 2 m of its line (the grown tree needs 1.2 m; at full speed it went 2.9 m out)
    and is back on it within 5 m of the tree's grown edge. Only the stretch by the tree
    is flown slower."""
    plan = plan_field(E2E_FIELD, PlanParams(**E2E_PARAMS))
    v_bypass = planner_module.bypass_speed(plan.params)
    assert v_bypass == pytest.approx((0.65 * 2.0 * 4.0) ** 0.5)
    trs = plan.trajectories()
    grown = 1.5 + plan.params.apf.clearance
    blocked = 0
    for tr in trs:
        xy, speed = tr.position[:, :2], np.linalg.norm(tr.velocity[:, :2], axis=1)
        d = np.hypot(*(xy - [22.0, 19.0]).T)
        assert d.min() > grown - 0.05
        by = d < grown + 1.0  # beside the grown tree, every drone that passes is slowed
        if by.any():
            # the command is capped; the braking envelope's push at the bypass's entry adds
            # up to a tenth (at full speed it went round at 4.1 m/s)
            assert speed[by].max() < 1.15 * v_bypass, speed[by].max()
        on_lane = np.abs(xy[:, 1] - 17.5) < 2.5  # flying the blocked lane
        if (by & on_lane).any():
            blocked += 1
            near = on_lane & (np.abs(xy[:, 0] - 22.0) < 15.0)
            assert 17.5 - xy[near, 1].min() < 2.0
            back = near & (np.abs(xy[:, 0] - 22.0) > (grown**2 - 1.5**2) ** 0.5 + 5.0)
            assert np.abs(xy[back, 1] - 17.5).max() < 0.05
        far = np.abs(xy[:, 0] - 22.0) > 15.0
        assert speed[far].max() > 0.95 * plan.params.speed
    assert blocked >= 1


def test_the_bypass_speed_keeps_the_pumps_running_and_a_crawl_is_refused() -> None:
    """The whole formation flies the blocked stretch at the bypass speed, so it never falls
    below where the pump runs (1.2 × its floor); a bypass radius that would crawl is refused
    by name, and 0 turns the limit off."""
    bypass_speed = planner_module.bypass_speed
    assert bypass_speed(PlanParams()) == pytest.approx((0.65 * 2.0 * 4.0) ** 0.5)
    slow = PlanParams(max_accel=0.5, application_rate_l_ha=20.0, pump_min_speed=1.5)
    assert bypass_speed(slow) == pytest.approx(1.2 * 1.5)  # the turn alone: 1.14 m/s
    assert bypass_speed(PlanParams(speed=1.5)) == 1.5  # never above the spray speed
    assert bypass_speed(PlanParams(apf=ApfParams(bypass_radius=0))) == float("inf")
    with pytest.raises(ValueError, match=r"bypass_radius 0.01 m: 0 \(no limit\) or at least 1 m"):
        ApfParams(bypass_radius=0.01)


def test_a_dose_controlled_pump_is_planned_off_below_its_min_speed() -> None:
    """Under dose control the runtime keeps the pump off below ``pump_min_speed``; the plan
    does too, so what it predicts is what is flown. With the blocked drone going round the
    e2e field's tree at full speed, a re-fly leg starts at rest by its keep-off ring (no
    run-in fits there): without a target rate its pump is on from 0.2 m/s."""
    kw = {**E2E_PARAMS, "apf": ApfParams(bypass_radius=0)}

    def slowest_spraying(plan: Plan) -> float:
        return min(
            float(np.linalg.norm(tr.velocity[tr.spray, :2], axis=1).min())
            for tr in plan.trajectories()
            if tr.spray.any()
        )

    dosed = plan_field(E2E_FIELD, PlanParams(**kw, application_rate_l_ha=20))
    check_invariants(E2E_FIELD, dosed)
    assert slowest_spraying(dosed) > dosed.params.pump_min_speed == 1.0
    assert slowest_spraying(plan_field(E2E_FIELD, PlanParams(**kw))) < 0.5
    # at the bypass speed no re-fly leg is needed there: the dosed plan's own figures
    default = plan_field(E2E_FIELD, PlanParams(**E2E_PARAMS, application_rate_l_ha=20))
    m = predict_coverage(E2E_FIELD, default).metrics
    assert m.predicted_missed_pct < 0.6 and m.predicted_over_sprayed_pct < 0.6, m


@pytest.mark.parametrize(("height", "overlap"), [(20.0, 0.0), (19.5, 0.1)])
def test_a_swath_overlap_leaves_no_sliver_where_the_drones_stray_off_their_lines(
    height: float, overlap: float
) -> None:
    """Two drones, 5 m swaths: one flown 5 cm north of its lines, the other 5 cm south (the
    reported-position noise of a flown mission) leaves slivers between them without an
    overlap; with 0.1 m (lines 4.87 m apart over 19.5 m, the outer swaths 5 cm past the
    edges) nothing is missed, and the overlap is what is sprayed twice."""
    field = Field(boundary=box(0, 5, 40, 5 + height), origin=(8.5, 47.4))
    params = PlanParams(drones=2, spray_radius=2.5, speed=4.0, swath_overlap_m=overlap)
    plan = plan_field(field, params)
    check_invariants(field, plan)
    lateral = sorted(d.offset[1] for d in plan.drones)
    assert lateral[1] - lateral[0] == pytest.approx(5.0 if overlap == 0 else 14.6 / 3)
    grid = CoverageGrid.from_region(field.sprayable(), 0.1)
    trs = plan.trajectories()
    exact = figures(
        grid, passes_per_cell(grid, [t.position for t in trs], [t.spray for t in trs], 2.5)
    )
    stray = []
    for i, tr in enumerate(trs):
        p = tr.position.copy()
        p[:, 1] += 0.05 * (1 if plan.drones[i].offset[1] > 0 else -1)
        stray.append(p)
    flown = figures(grid, passes_per_cell(grid, stray, [t.spray for t in trs], 2.5))
    assert exact.missed_pct < 0.02
    if overlap == 0:
        assert flown.missed_pct > 0.3  # a 10 cm sliver along the boundary between the bands
    else:
        assert flown.missed_pct < 0.02
        assert 1.0 < exact.over_sprayed_pct < 2.5, exact  # 3 boundaries × 0.13 m × 40 m


def test_a_swath_overlap_of_half_the_swath_is_refused() -> None:
    field = Field(boundary=box(0, 0, 40, 20), origin=(8.5, 47.4))
    with pytest.raises(PlanningError, match="half or more of the 3 m swath"):
        plan_field(field, PlanParams(swath_overlap_m=1.5))


def test_refly_legs_reach_between_the_close_obstacles() -> None:
    """On the many-obstacles field a re-fly transit starts between two obstacles close
    together, where every 0.5 m A* cell counts as occupied: the finer grid finds the way
    (without it every re-fly attempt was dropped and the plan had no legs at all)."""
    field = load_field_spec(EXAMPLES / "many_obstacles.json")
    base = predict_coverage(field, plan_field(field, PlanParams()))
    plan = predict_coverage(field, plan_field(field, PlanParams(refly_gaps=True)))
    check_invariants(field, plan)
    assert plan.metrics.spray_phase_time_s > base.metrics.spray_phase_time_s + 100
    # 1.30 % against 1.70 %: the main passes leave less since the blocked drones go round
    # close at the bypass speed (half of it was a stricter bound when they went round wide)
    assert plan.metrics.predicted_missed_pct < 0.85 * base.metrics.predicted_missed_pct


@pytest.mark.parametrize("drones", [1, 3, 8])
def test_many_obstacles_example_plans_for_any_formation(drones: int) -> None:
    field = load_field_spec(EXAMPLES / "many_obstacles.json")
    plan = plan_field(field, PlanParams(drones=drones))
    check_invariants(field, plan)


CONCAVE = {
    "U": Polygon([(0, 0), (120, 0), (120, 90), (80, 90), (80, 30), (40, 30), (40, 90), (0, 90)]),
    "E": Polygon(
        [
            (0, 0),
            (100, 0),
            (100, 20),
            (30, 20),
            (30, 40),
            (100, 40),
            (100, 60),
            (30, 60),
            (30, 80),
            (100, 80),
            (100, 100),
            (0, 100),
        ]
    ),
    "L": Polygon([(0, 0), (240, 0), (240, 80), (100, 80), (100, 200), (0, 200)]),
    "triangle": Polygon([(0, 0), (200, 0), (60, 90)]),
    "two parcels": MultiPolygon([box(0, 0, 60, 40), box(90, 0, 150, 40)]),
}


@pytest.mark.parametrize("name", sorted(CONCAVE))
def test_lanes_stay_in_the_field_and_drones_spray_only_inside(name: str) -> None:
    field = Field(boundary=CONCAVE[name], origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams())
    check_invariants(field, plan)
    band = 5 * plan.params.swath
    offsets = [d.offset[1] for d in plan.drones]  # symmetric for 5 drones
    for lane in plan.lanes:
        a, b = np.array(lane.start), np.array(lane.end)
        u = (b - a) / np.linalg.norm(b - a)
        n = np.array([-u[1], u[0]])
        # Where some drone line of the lane is inside the field, projected on the lane axis.
        covered = shapely.union_all(
            [
                shapely.LineString([a + o * n, b + o * n]).intersection(field.boundary)
                for o in offsets
            ]
        )
        spans = [
            sorted(float(np.dot(np.array(c) - a, u)) for c in g.coords)
            for g in getattr(covered, "geoms", [covered])
            if not g.is_empty
        ]
        length = float(np.linalg.norm(b - a))
        flown_outside = (
            length
            - shapely.union_all(
                [
                    shapely.LineString([(lo, 0), (hi, 0)])
                    for lo, hi in (sp[:: len(sp) - 1] for sp in spans)
                ]
            ).length
        )
        # No lane is flown where none of its drones is over the field, but for the joins of
        # gaps narrower than a band and the push-out of a U-turn at each end.
        assert flown_outside <= 2 * band + 1e-6, (name, lane, flown_outside)
    assert coverage_of_lanes(field, plan) > 0.97


def test_a_headland_wide_enough_keeps_every_turn_inside_the_field() -> None:
    field = Field(boundary=box(0, 0, 150, 90), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(headland=8.0))
    inside = field.boundary.buffer(1e-6)
    for t in plan.trajectories():
        assert shapely.contains_xy(inside, t.position[:, 0], t.position[:, 1]).all()
    assert plan.metrics.headland_area_m2 == pytest.approx(150 * 90 - 134 * 74, rel=1e-6)


def test_a_target_rate_is_checked_against_the_pump_at_the_spray_speed() -> None:
    field = Field(boundary=box(0, 0, 60, 40), origin=(8.5, 47.4))
    plan = plan_field(field, PlanParams(application_rate_l_ha=25.0))
    assert plan.params.application_rate_l_ha == 25.0
    with pytest.raises(PlanningError, match=r"needs 5\.40 l/min.*between 0\.3 and 3\.1 m/s"):
        plan_field(field, PlanParams(application_rate_l_ha=60.0))
    with pytest.raises(PlanningError, match=r"needs 0\.09 l/min"):
        plan_field(field, PlanParams(application_rate_l_ha=1.0))
    with pytest.raises(PlanningError, match="flow range"):
        plan_field(
            field,
            PlanParams(application_rate_l_ha=25, pump_flow_min_l_min=3, pump_flow_max_l_min=2),
        )
