"""The pump stage on small geometry: one lane along a 40 m × 6 m field for two drones
(lines at y = 4.5 and 1.5, spray radius 1.5 m), the lane rule sample by sample, the
sprayable region, short runs and segments."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from gcs.planning.apf import Obstacles
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.flight import apf_config, fly_slowing_where_needed
from gcs.planning.lanes import plan_band
from gcs.planning.plan import PlanParams
from gcs.planning.pump import (
    ON_EDGE,
    disc_share,
    drop_short_runs,
    pump_tracks,
    segments,
    spray_flags,
    sprayable_region,
)
from gcs.planning.route import band_route

FIELD = Field(boundary=box(0, 0, 40, 6))
PARAMS = PlanParams(drones=2, spray_radius=1.5)
BAND = plan_band(FIELD, PARAMS)


def test_the_band_is_one_lane_with_the_drones_a_swath_apart() -> None:
    (lane,) = BAND.lanes.lanes
    assert (lane.start, lane.end, lane.spray_span, lane.fresh) == (
        (0.0, 3.0),
        (40.0, 3.0),
        (0.0, 40.0),
        (0.0, 6.0),
    )
    assert BAND.lateral.tolist() == [1.5, -1.5]


def test_the_lane_rule_sample_by_sample() -> None:
    """Drone 0 (line y = 4.5): on its line moving along the lane; moving back; 0.8 m off its
    line (tolerance 0.75 m); at 0.1 m/s; past the lane's end; before the first lane."""
    pos = np.array([[10, 4.5], [10, 4.5], [10, 5.3], [10, 4.5], [41, 4.5], [10, 4.5]], float)
    vel = np.array([[5, 0], [-5, 0], [5, 0], [0.1, 0], [5, 0], [5, 0]], float)
    follower = np.array([10.0, 1.5])
    p = np.stack([pos, np.broadcast_to(follower, pos.shape)], axis=1)
    v = np.stack([vel, np.broadcast_to([5.0, 0.0], vel.shape)], axis=1)
    ref_lane = np.array([0, 0, 0, 0, 0, -1])
    region = sprayable_region(FIELD, 0.5, 1.5)
    flags = spray_flags(p, v, ref_lane, BAND.lanes, BAND.lateral, region, 0.75, 1.5)
    assert flags[:, 0].tolist() == [True, False, False, False, False, False]
    assert flags[:, 1].tolist() == [True, True, True, True, True, False]


def test_a_line_along_the_edge_sprays_to_within_on_edge() -> None:
    """Lines 3.03 m and 3.1 m left of the lane: 3 cm and 10 cm outside the field's edge."""
    region = sprayable_region(FIELD, 0.5, 1.5)
    for lateral, sprays in ((3.0 + 0.6 * ON_EDGE, True), (3.1, False)):
        p = np.array([[[20.0, 3.0 + lateral]]])
        v = np.array([[[5.0, 0.0]]])
        flags = spray_flags(p, v, np.array([0]), BAND.lanes, np.array([lateral]), region, 0.75, 1.5)
        assert bool(flags[0, 0]) is sprays


def test_the_sprayable_region_cuts_obstacles_by_the_buffer_and_holes_by_the_swath_too() -> None:
    tree = CircleObstacle((20.0, 3.0), 1.0, 5.0, "tree")
    region = sprayable_region(Field(boundary=box(0, 0, 40, 6), obstacles=(tree,)), 0.5, 1.5)
    assert region.area == pytest.approx(240.0 - math.pi * 1.5**2, rel=2e-3)
    pond = Polygon(box(0, 0, 40, 20).exterior.coords, [box(18, 8, 22, 12).exterior.coords])
    region = sprayable_region(Field(boundary=pond), 0.5, 1.5)
    grown = 16.0 + 4 * 4 * 2.0 + math.pi * 2.0**2  # the 4 m square grown by 0.5 + 1.5 m
    assert region.area == pytest.approx(800.0 - grown, rel=2e-3)


def test_short_runs_are_dropped_and_segments_run_first_to_last_sample() -> None:
    flags = np.array([1, 1, 0, 1, 1, 1, 0, 1], bool)
    assert drop_short_runs(flags[:, None], 3)[:, 0].astype(int).tolist() == [0, 0, 0, 1, 1, 1, 0, 0]
    assert np.array_equal(drop_short_runs(flags[:, None], 1)[:, 0], flags)
    t = np.arange(8) * 0.5
    assert segments(t, flags) == [(0.0, 0.5), (1.5, 2.5)]  # the single sample at 3.5 s: none


def test_the_disc_share_is_one_inside_and_a_half_on_a_straight_edge() -> None:
    from gcs.coverage.raster import CoverageGrid

    grid = CoverageGrid.from_region(box(0, 0, 20, 20), 0.25)
    ny, nx = grid.shape
    half = np.zeros(grid.shape, bool)
    half[:, : nx // 2] = True
    share = disc_share(grid, half, 1.5)
    assert share[ny // 2, 10] == pytest.approx(1.0)
    assert share[ny // 2, nx // 2 - 1 : nx // 2 + 1].mean() == pytest.approx(0.5, abs=1e-9)


def test_the_stage_sprays_the_lane_once_per_drone_and_ends_every_drone_at_the_last_sample() -> None:
    none = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    cfg = apf_config(PARAMS, BAND.spacing)
    flight = fly_slowing_where_needed(band_route(BAND, PARAMS, none, cfg), BAND.slot_off, none,
                                      cfg, PARAMS)  # fmt: skip
    region = sprayable_region(FIELD, 0.5, 1.5)
    tracks = pump_tracks(FIELD, PARAMS, BAND, flight, region)
    assert tracks.k_end.tolist() == [len(flight.t) - 1] * 2
    assert tracks.t is flight.t and tracks.pos is flight.pos
    for i in range(2):
        on = tracks.flags[:, i]
        assert len(segments(tracks.t, on)) == 1
        x = tracks.pos[on, i, 0]
        assert 0.0 <= x.min() < 0.5 and 39.5 < x.max() <= 40.0
