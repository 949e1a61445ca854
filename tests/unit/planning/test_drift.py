"""Downwind buffers along sensitive edges (gcs.planning.drift): the wind's conventions, which
edges are downwind, the field spec's edges and their errors, and plans that keep the pump off
in the downwind buffers while spraying up to an upwind edge."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.planning import drift
from gcs.planning.field import FieldError
from gcs.planning.field_spec import field_from_spec
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field

LOCAL = {"origin": {"lon": 8.5, "lat": 47.3}, "exterior": [[0, 0], [60, 0], [60, 40], [0, 40]]}
STREAM = {"name": "stream", "line": [[0, 40], [60, 40]], "buffer_m": 6.0}  # north boundary
ROAD = {"name": "road", "line": [[63, -5], [63, 45]], "buffer_m": 5.0}  # 3 m east of the field


def _field(*edges: dict):
    return field_from_spec({"name": "drift", "local": LOCAL, "sensitive_edges": list(edges)})


def test_wind_conventions_are_meteorological() -> None:
    assert drift.wind_toward(0.0) == pytest.approx([0.0, -1.0])  # from north: blows south
    assert drift.wind_toward(90.0) == pytest.approx([-1.0, 0.0])  # from east: blows west
    assert drift.wind_from_deg_of((0.0, -3.0, 0.0)) == pytest.approx(0.0)
    assert drift.wind_from_deg_of((3.0, 0.0, 0.0)) == pytest.approx(270.0)  # blows east
    assert drift.wind_from_deg_of((0.5, 0.5, 0.0)) is None  # calm: direction not trusted
    assert drift.wind_from_deg_of((math.nan, 0.0, 0.0)) is None


def test_normals_point_away_from_the_field_and_pick_the_downwind_edges() -> None:
    fld = _field(STREAM, ROAD)
    (n_stream,), (n_road,) = fld.sensitive_normals()
    assert n_stream == pytest.approx([0.0, 1.0]) and n_road == pytest.approx([1.0, 0.0])
    zone = {w: fld.drift_zone(w) for w in (None, 0.0, 90.0, 45.0, 180.0, 225.0)}
    inside = {w: z.intersection(fld.boundary).area for w, z in zone.items()}
    stream_strip, road_strip = 60 * 6.0, 40 * 2.0  # the road's 5 m reach 2 m into the field
    assert inside[None] == pytest.approx(stream_strip + road_strip - 12.0, rel=0.01)
    assert inside[0.0] == pytest.approx(road_strip, rel=0.01)  # blowing south, along the road
    assert inside[90.0] == pytest.approx(stream_strip, rel=0.01)  # west: along the stream
    assert inside[180.0] == pytest.approx(inside[None], rel=0.01)  # north: stream (+ road along)
    assert inside[225.0] == pytest.approx(inside[None], rel=0.01)  # north-east: both
    assert inside[45.0] == pytest.approx(0.0, abs=1e-6)  # from north-east: away from both
    assert fld.sprayable(45.0).area == pytest.approx(2400.0)
    assert fld.sprayable(0.0).area == pytest.approx(2400.0 - road_strip, rel=0.01)
    assert fld.sprayable().area == fld.sprayable(None).area < fld.sprayable(0.0).area


def test_edges_round_trip_through_geojson_and_bad_ones_are_named() -> None:
    fld = _field(STREAM)
    back = field_from_spec(fld.to_geojson())
    assert back.sensitive[0].name == "stream" and back.sensitive[0].buffer_m == 6.0
    assert np.allclose(back.sensitive[0].line, fld.sensitive[0].line, atol=1e-6)
    for bad, where, what in (
        ({"line": [[0, 40]]}, "sensitive_edges[0].line", "at least 2"),
        ({"line": [[0, 40], [0, 40]]}, "sensitive_edges[0].line", "two distinct points"),
        ({"line": [[0, 40], [9, 9]], "buffer_m": 0}, "sensitive_edges[0].buffer_m", "greater"),
        ({"line": [[0, 400], [60, 400]]}, "sensitive_edges[0].line", "360 m from the field"),
        ({"line": [[0, 20], [60, 20]], "buffer_m": 30}, "sensitive_edges", "leave 0.0 m²"),
    ):
        with pytest.raises(FieldError) as e:
            _field(bad)
        assert e.value.location == where and what in e.value.message, e.value


def _pump_on_xy(plan: Plan) -> np.ndarray:
    return np.concatenate([t.position[t.spray, :2] for t in plan.trajectories()])


def test_the_plan_keeps_its_swath_out_of_the_downwind_buffer_only() -> None:
    fld = _field(STREAM)
    r = 1.5
    north = plan_field(fld, PlanParams(drones=3, spray_radius=r, wind_from_deg=180.0))
    south = plan_field(fld, PlanParams(drones=3, spray_radius=r, wind_from_deg=0.0))
    unknown = plan_field(fld, PlanParams(drones=3, spray_radius=r))
    for plan in (north, unknown):  # the stream is downwind (or may be): swath ≥ 6 m from it
        assert _pump_on_xy(plan)[:, 1].max() <= 40.0 - 6.0 - r + 1e-6
        assert plan.sensitive_edges[0].name == "stream"
    assert _pump_on_xy(south)[:, 1].max() > 40.0 - 6.0 - r + 1.0  # upwind: sprayed to it
    # the buffer is not missed ground: the figures leave it out
    for plan in (north, south):
        p = predict_coverage(fld, plan)
        assert p.metrics.predicted_missed_pct < 3.0, p.metrics
    grid = CoverageGrid.from_region(box(0, 0, 60, 40), 0.25)
    tr = north.trajectories()
    count = passes_per_cell(grid, [t.position for t in tr], [t.spray for t in tr], r)
    strip = grid.sprayable.copy()
    ys = grid.origin[1] + (np.arange(grid.shape[0]) + 0.5) * grid.resolution
    strip[ys < 40.0 - 6.0 + 0.25] = False
    assert figures(CoverageGrid(grid.origin, grid.resolution, strip), count).sprayed_m2 == 0.0
