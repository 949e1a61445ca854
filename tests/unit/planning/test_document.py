"""The plan document from the stages' output: each drone's own share of samples, the yaw held
past the route, the lanes and the band's offsets; and the lanes stage's band."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from gcs.planning.apf import Obstacles
from gcs.planning.document import plan_document, plan_drones
from gcs.planning.errors import PlanningError
from gcs.planning.field import Field
from gcs.planning.flight import apf_config, fly_slowing_where_needed
from gcs.planning.lanes import plan_band
from gcs.planning.plan import PlanParams
from gcs.planning.plan_metrics import FleetSorties, check_safety, plan_metrics
from gcs.planning.pump import Tracks, pump_tracks, sprayable_region
from gcs.planning.route import band_route

FIELD = Field(boundary=box(0, 0, 40, 6), origin=(8.5, 47.4), name="strip")
PARAMS = PlanParams(drones=2, spray_radius=1.5)


def _stages():
    band = plan_band(FIELD, PARAMS)
    none = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    cfg = apf_config(PARAMS, band.spacing)
    route = band_route(band, PARAMS, none, cfg)
    flight = fly_slowing_where_needed(route, band.slot_off, none, cfg, PARAMS)
    tracks = pump_tracks(FIELD, PARAMS, band, flight, sprayable_region(FIELD, 0.5, 1.5))
    return band, route, flight, tracks


def test_the_band_for_two_drones_and_a_swath_overlap_of_half_the_swath_refused() -> None:
    band = plan_band(FIELD, PARAMS)
    assert band.spacing == 3.0 and band.lanes.band_width == 6.0
    np.testing.assert_array_equal(band.slot_off, [[0.0, 1.5], [0.0, -1.5]])
    with pytest.raises(PlanningError, match="half or more"):
        plan_band(FIELD, PARAMS.model_copy(update={"swath_overlap_m": 1.5}))


def test_each_drone_ends_at_its_own_share_and_the_yaw_is_held_past_the_route() -> None:
    band, route, flight, tracks = _stages()
    k = len(tracks.t)
    extra = 5  # a drone hovering 5 samples past the route (a re-fly leg's wait)
    longer = Tracks(
        t=np.concatenate([tracks.t, tracks.t[-1] + 0.1 * np.arange(1, extra + 1)]),
        pos=np.concatenate([tracks.pos, np.repeat(tracks.pos[-1:], extra, axis=0)]),
        vel=np.concatenate([tracks.vel, np.zeros((extra, 2, 2))]),
        acc=np.concatenate([tracks.acc, np.zeros((extra, 2, 2))]),
        flags=np.concatenate([tracks.flags, np.zeros((extra, 2), bool)]),
        k_end=np.array([k + extra - 1, k - 1]),
    )
    drones = plan_drones(FIELD, PARAMS, band, route, flight, longer, FleetSorties([[], []], 0.0))
    assert [len(d.samples.t) for d in drones] == [k + extra, k]
    assert [d.role for d in drones] == ["leader", "follower"]
    assert [d.offset for d in drones] == [(0.0, 1.5), (0.0, -1.5)]
    yaw = drones[0].samples.yaw
    assert yaw[-extra:] == [yaw[k - 1]] * extra
    assert drones[1].samples.z == [3.0] * k


def test_the_document_carries_the_lanes_metrics_and_frame() -> None:
    band, route, flight, tracks = _stages()
    fleet = FleetSorties([[], []], 0.0)
    drones = plan_drones(FIELD, PARAMS, band, route, flight, tracks, fleet)
    safety = check_safety(FIELD, PARAMS, tracks)
    metrics = plan_metrics(FIELD, PARAMS, band, route, tracks, safety, fleet, 0.0)
    plan = plan_document(FIELD, PARAMS, band, drones, metrics)
    assert plan.field_name == "strip" and (plan.origin.lon, plan.origin.lat) == (8.5, 47.4)
    assert [(ln.start, ln.end) for ln in plan.lanes] == [((0.0, 3.0), (40.0, 3.0))]
    assert plan.metrics.lane_count == 1 and plan.metrics.turn_count == 0
    assert plan.metrics.min_obstacle_clearance_m is None
    assert plan.metrics.min_separation_m == 3.0
    assert plan.metrics.sprayable_area_m2 == 240.0
