"""Run-time gap re-fly (gcs.planning.gaps): from an as-applied map with a vehicle's share
half flown, a re-fly plan that closes the gap with the vehicles that can fly and have spray
left, keeping clearance and separation; nothing when nothing worth a leg is missed."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.planning import refly
from gcs.planning.field_spec import field_from_spec
from gcs.planning.gaps import (
    MIN_RUNTIME_GAIN,
    RUNTIME_GAIN,
    FleetState,
    assign_with_spray,
    closable_missed_m2,
    litres_per_metre,
    plan_gap_refly,
    plan_gap_refly_round,
    round_gains,
)
from gcs.planning.plan import PlanParams
from gcs.planning.plan_metrics import obstacle_clearance
from gcs.planning.planner import plan_field

TREE = {"kind": "tree", "center": [30.0, 20.0], "radius": 2.0, "height": 8}


@pytest.fixture(scope="module")
def flown() -> tuple:
    """A 60 m × 30 m field with a tree, 3 drones; drone 1 went home halfway."""
    fld = field_from_spec(
        {
            "name": "gaps",
            "local": {
                "origin": {"lon": 8.5, "lat": 47.3},
                "exterior": [[0, 0], [60, 0], [60, 30], [0, 30]],
            },
            "obstacles": [TREE],
        }
    )
    plan = plan_field(fld, PlanParams(drones=3, spray_radius=1.5, application_rate_l_ha=20.0))
    tr = plan.trajectories()
    grid = CoverageGrid.from_region(fld.sprayable(), 0.1)
    flags = [t.spray.copy() for t in tr]
    flags[1][len(flags[1]) // 2 :] = False
    count = passes_per_cell(grid, [t.position[:, :2] for t in tr], flags, 1.5)
    return fld, plan, grid, count


def _fleet(n: int, can=None, left=None) -> FleetState:
    home = np.array([[-4.0 - 3.0 * i, -4.0] for i in range(n)])
    return FleetState(
        position=home,
        can_fly=[True] * n if can is None else can,
        spray_left_l=np.full(n, 5.0) if left is None else np.asarray(left, float),
    )


def test_the_half_flown_share_is_closed_by_the_vehicles_that_can_fly(flown) -> None:
    fld, plan, grid, count = flown
    before = figures(grid, count)
    assert before.missed_pct > 10.0
    g = plan_gap_refly(fld, plan, grid, count, _fleet(3, can=[True, False, True]))
    assert g is not None
    assert set(g.flyers) <= {0, 2} and g.flyers
    assert g.missed_before_pct == pytest.approx(before.missed_pct, abs=0.5)
    assert g.gap_m2 > 0.8 * before.missed_m2 - 30.0
    # flown as planned, the legs close every region they were cut for
    tr = g.plan.trajectories()
    after = count + passes_per_cell(
        grid, [tr[i].position[:, :2] for i in g.flyers], [tr[i].spray for i in g.flyers], 1.5
    )
    assert figures(grid, after).missed_pct < 1.5
    # the plan sets a target rate: no leg sprays below the pump's 1 m/s (the open-field legs
    # have a run-in, so the first one starts behind its gap)
    for i in g.flyers:
        assert np.linalg.norm(tr[i].velocity[tr[i].spray, :2], axis=1).min() > 1.0
    # Left: wedges round the tree and a lens beside a detour, where a leg's disc would
    # spray more ground twice than it fills (pump off there: both weigh the same), and the
    # legs beside the tree too short to reach the dose-controlled pump's 1 m/s (a run-in
    # would enter the tree's keep-off ring).
    closable = closable_missed_m2(plan, grid, after)
    assert closable < 0.012 * before.sprayable_m2, closable
    assert g.plan.metrics.predicted_missed_pct == pytest.approx(
        figures(grid, after).missed_pct, abs=0.3
    )
    # the plan document is one the runtime can fly: every drone, times from 0, within limits
    assert len(g.plan.drones) == 3
    for i in g.flyers:
        t = tr[i]
        assert t.t[0] == 0.0 and t.spray.any()
        assert np.linalg.norm(t.velocity, axis=1).max() <= plan.params.v_max * 1.01
        assert obstacle_clearance(fld, t.position[:, :2]).min() >= 1.2 - 0.05
    for i in set(range(3)) - set(g.flyers):
        assert not tr[i].spray.any() and len(tr[i].t) == 2
    if len(g.flyers) == 2:
        a, b = (tr[i].position[:, :2] for i in g.flyers)
        m = min(len(a), len(b))
        gap = np.hypot(*(a[:m] - b[:m]).T)
        assert gap.min() >= 1.5 - 0.05


def test_a_vehicle_without_spray_for_a_region_is_passed_over(flown) -> None:
    fld, plan, grid, count = flown
    # only vehicle 2 has spray; vehicle 0 is nearer but dry
    g = plan_gap_refly(
        fld, plan, grid, count, _fleet(3, left=[0.0, 5.0, 5.0], can=[True, False, True])
    )
    assert g is not None and g.flyers == [2]


def test_regions_nobody_has_spray_for_are_named_and_left(flown) -> None:
    fld, plan, grid, count = flown
    g = plan_gap_refly(fld, plan, grid, count, _fleet(3, left=[0.01, 0.01, 0.01]))
    assert g is None or g.left
    legs = [refly.Leg(np.array([0.0, 0.0]), np.array([50.0, 0.0]), 1)]
    shares, left = assign_with_spray(
        legs, np.zeros((2, 2)), [True, True], np.array([0.01, np.nan]), litres_per_metre(plan)
    )
    assert shares == [[], legs] and not left  # NaN: the level is unknown, taken as enough
    shares, left = assign_with_spray(
        legs, np.zeros((2, 2)), [True, True], np.array([0.01, 0.02]), litres_per_metre(plan)
    )
    assert shares == [[], []] and "50 m of legs" in left[0] and "0.02 l" in left[0]


def test_a_large_gap_is_shared_and_a_near_one_goes_to_the_nearest_drone() -> None:
    long = [refly.Leg(np.array([0.0, y]), np.array([40.0, y]), 1) for y in (1.5, 4.5, 7.5, 10.5)]
    shares, _ = assign_with_spray(
        long, np.array([[0.0, 0.0], [0.0, 12.0]]), [True, True], np.full(2, np.nan), 0.01
    )
    assert all(len(s) == 2 for s in shares)  # 160 m of legs in two pieces
    assert {lg.start[1] for lg in shares[0]} == {1.5, 4.5}  # each the half nearer to it
    near = [refly.Leg(np.array([50.0, 0.0]), np.array([52.0, 0.0]), 7)]
    shares, _ = assign_with_spray(
        near, np.array([[0.0, 0.0], [49.0, 0.0]]), [True, True], np.full(2, np.nan), 0.01
    )
    assert shares == [[], near]


def test_nothing_to_re_fly_when_the_map_is_covered(flown) -> None:
    fld, plan, grid, _ = flown
    full = np.ones(grid.shape, np.int32)
    assert plan_gap_refly(fld, plan, grid, full, _fleet(3)) is None
    with pytest.raises(ValueError, match="3 drones"):
        plan_gap_refly(fld, plan, grid, full, _fleet(2))


def test_a_lower_gain_sprays_what_a_round_left(flown) -> None:
    """The service halves the gain each round: more of the missed ground gets a disc."""
    fld, plan, grid, count = flown
    left = []
    for gain in (0.25, 0.125):
        g = plan_gap_refly(fld, plan, grid, count, _fleet(3), gain=gain)
        assert g is not None
        tr = g.plan.trajectories()
        after = count + passes_per_cell(
            grid, [tr[i].position[:, :2] for i in g.flyers], [tr[i].spray for i in g.flyers], 1.5
        )
        left.append(figures(grid, after).missed_m2)
    assert left[1] < left[0], left


def test_round_gains_halve_from_the_rounds_own_down_to_the_floor() -> None:
    assert round_gains(1) == [RUNTIME_GAIN / 2**j for j in range(5)]
    assert round_gains(2)[0] == RUNTIME_GAIN / 2 and round_gains(2)[-1] == MIN_RUNTIME_GAIN
    assert round_gains(6) == [RUNTIME_GAIN / 32]  # below the floor: the round's own only


def test_lane_end_wedges_too_thin_for_a_rounds_gain_are_flown_at_a_lower_one() -> None:
    """Two wedges where a dry tank stopped a pass 1.5 m short of the field's end (a flown
    case): a leg's disc there is a tenth unsprayed, under round 2's gain, so round 2 must try
    lower gains; at one of them the leg closes both."""
    fld = field_from_spec(
        {
            "name": "wedges",
            "local": {
                "origin": {"lon": 8.5, "lat": 47.4},
                "exterior": [[0, 5], [40, 5], [40, 24.5], [0, 24.5]],
            },
        }
    )
    plan = plan_field(fld, PlanParams(drones=2, spray_radius=2.5, speed=4.0, swath_overlap_m=0.1))
    grid = CoverageGrid.from_region(fld.sprayable(), 0.1)
    ny, nx = grid.shape
    gx, gy = np.meshgrid(grid.origin[0] + (np.arange(nx) + 0.5) * 0.1,
                         grid.origin[1] + (np.arange(ny) + 0.5) * 0.1)  # fmt: skip
    top = Polygon([(38.7, 14.75), (40, 14.75), (40, 13.85)])
    wedges = shapely.union_all([top, Polygon([(38.7, 9.9), (40, 9.9), (40, 10.8)])])
    count = np.where(shapely.contains_xy(wedges, gx, gy), 0, 1)
    before = figures(grid, count)
    assert 0.05 < before.missed_pct < 0.3
    fleet = _fleet(2, left=[0.0, 5.0])
    assert plan_gap_refly(fld, plan, grid, count, fleet, 0.25, round_gains(2)[0]) is None
    g, gain = plan_gap_refly_round(fld, plan, grid, count, fleet, 2, 0.25)
    assert g is not None and g.flyers == [1] and gain < round_gains(2)[0]
    tr = g.plan.trajectories()[1]
    after = count + passes_per_cell(grid, [tr.position[:, :2]], [tr.spray], 2.5)
    assert figures(grid, after).missed_pct < 0.02
