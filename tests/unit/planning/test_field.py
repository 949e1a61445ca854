"""gcs.planning.field: spec parsing, validation with located errors, the examples."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from gcs.geo import LocalFrame
from gcs.planning.field import (
    MAX_FIELD_AREA_M2,
    CircleObstacle,
    Field,
    FieldError,
    PolygonObstacle,
)
from gcs.planning.field_spec import FieldSpec, field_from_spec, load_field_spec

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
ORIGIN = {"lon": 114.65, "lat": 33.62}
SQUARE = [[0, 0], [100, 0], [100, 100], [0, 100]]


def local(exterior=SQUARE, holes=(), obstacles=(), **extra) -> dict:
    return {
        "local": {"origin": ORIGIN, "exterior": exterior, "holes": list(holes)},
        "obstacles": list(obstacles),
        **extra,
    }


def lonlat_square(side_deg: float = 0.001, lon0: float = 116.4, lat0: float = 39.9) -> list:
    return [
        [lon0, lat0],
        [lon0 + side_deg, lat0],
        [lon0 + side_deg, lat0 + side_deg],
        [lon0, lat0 + side_deg],
        [lon0, lat0],
    ]


def geojson(coords=None, obstacles=(), **extra) -> dict:
    return {
        "geometry": {"type": "Polygon", "coordinates": [coords or lonlat_square()]},
        "obstacles": list(obstacles),
        **extra,
    }


def shoelace(pts) -> float:
    p = np.asarray(pts, float)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def load(name: str) -> Field:
    return load_field_spec(EXAMPLES / name)


# -- the examples ---------------------------------------------------------------------------


def test_paper_field_areas_and_obstacles() -> None:
    f = load("paper_field.json")
    assert f.name == "paper"
    assert f.area == pytest.approx(150 * 90)
    assert f.bounds == (0.0, 0.0, 150.0, 90.0)
    centres, radii = f.circles()
    assert centres.tolist() == [[20, 3], [60, 57], [120, 85]]
    assert radii.tolist() == [3, 7.5, 5]
    assert [o.kind for o in f.obstacles] == ["tree", "tower", "pylon"]
    assert [o.height for o in f.obstacles] == [8, 25, 30]
    # every disc lies inside the field (two are tangent to its edge): sprayable = 13500 − Σ πR0²
    inside = sum(o.footprint.intersection(f.boundary).area for o in f.obstacles)
    assert inside == pytest.approx(math.pi * (3**2 + 7.5**2 + 5**2), rel=1e-3)
    assert f.sprayable_area == pytest.approx(13500 - inside, abs=1e-6)
    assert f.sprayable_area == pytest.approx(13500 - 90.25 * math.pi, rel=1e-4)


def test_l_field_is_concave_with_a_pond_and_a_tree_outside() -> None:
    f = load("l_field_hole.json")
    spec = json.loads((EXAMPLES / "l_field_hole.json").read_text())
    pond = spec["local"]["holes"][0]
    assert len(f.holes) == 1
    assert f.area == pytest.approx(240 * 80 + 100 * 120 - shoelace(pond), abs=1e-6)
    assert 10_000 < f.area < 100_000  # a few hectares
    assert f.boundary.convex_hull.area > 1.2 * (f.area + f.holes[0].area)  # L-shaped
    outside = [o for o in f.obstacles if not o.footprint.within(f.boundary)]
    assert len(outside) == 1 and outside[0].center == (246.0, 20.0)  # kept, it is 2 m away
    expected = f.boundary.difference(shapely.union_all([o.footprint for o in f.obstacles]))
    assert f.sprayable_area == pytest.approx(expected.area)


def test_many_obstacles_has_a_dozen_and_a_tight_pair() -> None:
    f = load("many_obstacles.json")
    assert len(f.obstacles) == 12
    assert len(f.polygon_obstacles()) == 1
    assert f.polygon_obstacles()[0].kind == "building"
    circles = [o for o in f.obstacles if isinstance(o, CircleObstacle)]
    gaps = [
        math.dist(a.center, b.center) - a.radius - b.radius
        for i, a in enumerate(circles)
        for b in circles[i + 1 :]
    ]
    assert 2.0 <= min(gaps) <= 4.0
    assert sum(2.0 <= g <= 4.0 for g in gaps) == 1
    assert all(o.footprint.intersects(f.boundary) for o in f.obstacles)
    assert f.sprayable_area < f.area


def test_geojson_and_local_paper_fields_agree() -> None:
    loc, gj = load("paper_field.json"), load("paper_field.geojson")
    assert gj.name == loc.name
    assert gj.origin == loc.origin
    assert gj.area == pytest.approx(loc.area, rel=1e-3)
    assert gj.area == pytest.approx(loc.area, abs=0.01)  # in fact to 1 cm²
    assert gj.sprayable_area == pytest.approx(loc.sprayable_area, abs=0.01)
    assert gj.boundary.symmetric_difference(loc.boundary).area < 0.01
    for a, b in zip(gj.obstacles, loc.obstacles, strict=True):
        assert math.dist(a.center, b.center) < 0.01
        assert (a.radius, a.height, a.kind) == (b.radius, b.height, b.kind)


def test_geojson_example_is_the_local_example_converted() -> None:
    """examples/paper_field.geojson = load("paper_field.json").to_geojson(decimals=10)."""
    expected = load("paper_field.json").to_geojson(decimals=10)
    actual = json.loads((EXAMPLES / "paper_field.geojson").read_text())
    assert actual["type"] == "Feature"
    assert actual["properties"]["origin"] == expected["properties"]["origin"]
    assert np.allclose(
        actual["geometry"]["coordinates"], expected["geometry"]["coordinates"], atol=1e-10
    )
    for a, b in zip(
        actual["properties"]["obstacles"], expected["properties"]["obstacles"], strict=True
    ):
        assert np.allclose(a["center"], b["center"], atol=1e-10)


@pytest.mark.parametrize("name", ["paper_field.json", "l_field_hole.json", "many_obstacles.json"])
def test_to_geojson_round_trip(name: str) -> None:
    f = load(name)
    g = field_from_spec(f.to_geojson())
    assert g.origin == f.origin
    assert g.area == pytest.approx(f.area, rel=1e-6)
    assert g.sprayable_area == pytest.approx(f.sprayable_area, rel=1e-6)
    assert len(g.holes) == len(f.holes)
    assert [type(o) for o in g.obstacles] == [type(o) for o in f.obstacles]
    assert g.boundary.symmetric_difference(f.boundary).area < 1e-3


# -- accepted variations ---------------------------------------------------------------------


def test_open_closed_and_either_orientation_give_one_field() -> None:
    variants = [SQUARE, [*SQUARE, SQUARE[0]], SQUARE[::-1], [*SQUARE[::-1], SQUARE[-1]]]
    hole = [[40, 40], [60, 40], [60, 60], [40, 60]]
    fields = [field_from_spec(local(v, holes=[hole[::s]])) for v in variants for s in (1, -1)]
    for f in fields:
        assert f.area == pytest.approx(100 * 100 - 20 * 20)
        assert f.boundary.exterior.is_ccw  # normalised: exterior CCW, holes CW
        assert not f.boundary.interiors[0].is_ccw
        assert f.boundary.equals(fields[0].boundary)


def test_default_origin_is_south_west_corner_of_bbox_whatever_the_ring_start() -> None:
    ring = [[116.4005, 39.9], [116.401, 39.9004], [116.4003, 39.901], [116.4, 39.9002]]
    for k in range(4):
        f = field_from_spec(geojson([*ring[k:], *ring[:k]]))
        assert f.origin == (116.4, 39.9)
        assert f.bounds[0] == pytest.approx(0.0, abs=1e-6)
        assert f.bounds[1] == pytest.approx(0.0, abs=1e-3)  # parallels curve north of y = 0


def test_explicit_origin_and_obstacles_in_lonlat() -> None:
    fr = LocalFrame(116.4, 39.9)
    centre = fr.to_lonlat(30.0, 40.0)
    f = field_from_spec(
        geojson(
            origin={"lon": 116.4, "lat": 39.9},
            obstacles=[{"kind": "pylon", "center": list(centre), "radius": 2, "height": 30}],
        )
    )
    assert f.origin == (116.4, 39.9)
    assert f.obstacles[0].center == pytest.approx((30.0, 40.0), abs=1e-6)
    # the field's area equals the ellipsoidal area of the lon/lat polygon
    geod_area, _ = Geod(ellps="WGS84").polygon_area_perimeter(*zip(*lonlat_square(), strict=True))
    assert f.area == pytest.approx(abs(geod_area), rel=1e-6)


def test_bare_geojson_forms() -> None:
    poly = {"type": "Polygon", "coordinates": [lonlat_square()]}
    feature = {
        "type": "Feature",
        "properties": {"name": "north", "farm_id": 7, "obstacles": []},
        "geometry": poly,
    }
    fc = {"type": "FeatureCollection", "features": [feature]}
    wrapped = {"name": "north", "geometry": fc}
    areas = {field_from_spec(d).area for d in (poly, feature, fc, wrapped)}
    assert max(areas) - min(areas) < 1e-9
    assert field_from_spec(feature).name == "north"
    assert field_from_spec(fc).name == "north"


def test_multipolygon_and_3d_positions() -> None:
    a = lonlat_square(0.001, 116.4, 39.9)
    b = lonlat_square(0.001, 116.403, 39.9)
    f = field_from_spec({"geometry": {"type": "MultiPolygon", "coordinates": [[a], [b]]}})
    single = field_from_spec(geojson(a)).area
    assert len(f.polygons) == 2
    assert f.area == pytest.approx(2 * single, rel=1e-4)
    f3 = field_from_spec(geojson([[lon, lat, 120.0] for lon, lat in a]))
    assert f3.area == pytest.approx(single, rel=1e-9)
    assert not f3.boundary.has_z


def test_field_across_the_antimeridian() -> None:
    ring = [[179.9995, -17.0], [-179.9995, -17.0], [-179.9995, -16.999], [179.9995, -16.999]]
    f = field_from_spec(geojson(ring, origin={"lon": 179.9995, "lat": -17.0}))
    assert f.bounds[2] - f.bounds[0] == pytest.approx(106.5, abs=0.5)  # 0.001° at 17° S
    assert f.area == pytest.approx(106.5 * 110.6, rel=0.01)


def test_field_spec_instance_and_area_cap_argument() -> None:
    spec = FieldSpec.model_validate(local([[0, 0], [2000, 0], [2000, 1500], [0, 1500]]))
    with pytest.raises(FieldError) as e:
        field_from_spec(spec)
    assert "300.00 ha" in e.value.message and "200.00 ha" in e.value.message
    assert e.value.location == "local"
    assert field_from_spec(spec, max_area_m2=4e6).area == pytest.approx(3e6)
    assert MAX_FIELD_AREA_M2 == 2e6


def test_obstacle_offset_argument() -> None:
    spec = local(obstacles=[{"kind": "tree", "center": [250, 50], "radius": 5}])
    with pytest.raises(FieldError) as e:
        field_from_spec(spec)
    assert e.value.location == "obstacles[0].center"
    assert "145 m outside" in e.value.message
    f = field_from_spec(spec, max_obstacle_offset_m=200)
    assert f.obstacles[0].center == (250.0, 50.0)


def test_field_helpers() -> None:
    f = load("many_obstacles.json")
    assert isinstance(f.polygon_obstacles()[0], PolygonObstacle)
    assert f.polygon_obstacles()[0].polygon.area == pytest.approx(25 * 22)
    assert f.frame == LocalFrame(10.05, 52.35)
    assert f.obstacle_footprints().area == pytest.approx(
        sum(o.footprint.area for o in f.obstacles)  # none overlap
    )
    assert Field(shapely.box(0, 0, 10, 10)).sprayable_area == 100.0


def test_load_field_spec_bad_json(tmp_path: Path) -> None:
    p = tmp_path / "bad.json"
    p.write_text('{"name": "x",')
    with pytest.raises(FieldError, match="not valid JSON"):
        load_field_spec(p)


@settings(max_examples=40, deadline=None)
@given(
    w=st.floats(5, 900),
    h=st.floats(5, 900),
    theta=st.floats(0, math.pi),
    dx=st.floats(-500, 500),
    dy=st.floats(-500, 500),
)
def test_local_to_geojson_round_trip_property(w, h, theta, dx, dy) -> None:
    c, s = math.cos(theta), math.sin(theta)
    corners = [(0, 0), (w, 0), (w, h), (0, h)]
    ring = [[dx + c * x - s * y, dy + s * x + c * y] for x, y in corners]
    f = field_from_spec(local(ring))
    assert f.area == pytest.approx(w * h, rel=1e-9)
    g = field_from_spec(f.to_geojson())
    # The projection round trip is good to ~10 µm per vertex (a few km out): the area may
    # move by that times the perimeter, however small the field.
    slack = 2 * (w + h) * 1e-4
    assert abs(g.area - w * h) <= slack
    assert g.boundary.symmetric_difference(f.boundary).area <= slack


# -- errors name the problem and where ------------------------------------------------------

NAN, INF = float("nan"), float("inf")
BOWTIE = [[0, 0], [100, 100], [100, 0], [0, 100]]
HOLE = [[40, 40], [60, 40], [60, 60], [40, 60]]


def tree(**kw) -> dict:
    return {"kind": "tree", "center": [50, 50], "radius": 3, **kw}


BAD = {
    # structure
    "not an object": ([1, 2], "", "JSON object"),
    "neither geometry nor local": ({"name": "x"}, "geometry", "exactly one of"),
    "both geometry and local": ({**geojson(), **local()}, "geometry", "exactly one of"),
    "unknown key": (local(obstacle=[]), "obstacle", "Extra inputs"),
    "origin beside local": (local(origin=ORIGIN), "origin", "local.origin"),
    "missing local origin": (
        {"local": {"exterior": SQUARE}},
        "local.origin",
        "Field required",
    ),
    # vertices
    "two distinct vertices": (local([[0, 0], [10, 0], [10, 0], [0, 0]]), "local.exterior", "2"),
    "two vertices geojson": (
        geojson([[116.4, 39.9], [116.401, 39.9], [116.4, 39.9]]),
        "geometry.coordinates[0]",
        "distinct vertices",
    ),
    "nan local": (local([[0, 0], [10, 0], [10, NAN]]), "local.exterior[2][1]", "finite"),
    "inf local hole": (
        local(holes=[[[1, 1], [INF, 1], [2, 2]]]),
        "local.holes[0][1][0]",
        "finite",
    ),
    "nan geojson": (
        geojson([[116.4, 39.9], [116.401, 39.9], [NAN, 39.901]]),
        "geometry.coordinates[0][2]",
        "finite",
    ),
    "latitude out of range": (
        geojson([[116.4, 39.9], [116.401, 39.9], [116.401, 95.0]]),
        "geometry.coordinates[0][2]",
        "latitude 95.0",
    ),
    "longitude out of range": (
        geojson([[116.4, 39.9], [190.0, 39.9], [116.401, 39.901]]),
        "geometry.coordinates[0][1]",
        "longitude 190.0",
    ),
    "bad position": (
        geojson([[116.4, 39.9], [116.401], [116.401, 39.901]]),
        "geometry.coordinates[0][1]",
        "[lon, lat]",
    ),
    "boolean position": (
        geojson([[116.4, 39.9], [True, 39.9], [116.401, 39.901]]),
        "geometry.coordinates[0][1]",
        "[lon, lat]",
    ),
    # shape
    "self-intersection local": (local(BOWTIE), "local.exterior", "(x 50.00 m, y 50.00 m)"),
    "self-intersection geojson": (
        geojson([[116.4, 39.9], [116.401, 39.901], [116.401, 39.9], [116.4, 39.901]]),
        "geometry.coordinates[0]",
        "self-intersects (edges cross) at (lon 116.4005",
    ),
    "collinear": (local([[0, 0], [10, 0], [20, 0]]), "local.exterior", "near-zero area"),
    "sliver": (local([[0, 0], [1000, 0], [1000, 0.001]]), "local.exterior", "near-zero area"),
    "area over the cap": (
        local([[0, 0], [2000, 0], [2000, 1001], [0, 1001]]),
        "local",
        "200.20 ha (2,002,000 m²) exceeds the cap of 200.00 ha",
    ),
    "hole outside": (
        local(holes=[[[200, 0], [210, 0], [210, 10]]]),
        "local.holes[0]",
        "outside the field",
    ),
    "hole crossing the boundary": (
        local(holes=[[[90, 40], [120, 40], [120, 60], [90, 60]]]),
        "local.holes[0]",
        "crosses the field's exterior near (x 100.00 m",
    ),
    "second hole overlaps the first": (
        local(holes=[HOLE, [[50, 50], [70, 50], [70, 70], [50, 70]]]),
        "local.holes[1]",
        "invalid polygon",
    ),
    "holes disconnect the field": (
        local(holes=[[[0, 50], [50, 0], [100, 50], [50, 100]]]),
        "local.holes[0]",
        "disconnected",
    ),
    "self-intersecting hole": (local(holes=[BOWTIE]), "local.holes[0]", "self-intersects"),
    "overlapping multipolygon parts": (
        {
            "geometry": {
                "type": "MultiPolygon",
                "coordinates": [[lonlat_square()], [lonlat_square(0.001, 116.4005, 39.9005)]],
            }
        },
        "geometry.coordinates[1][0]",
        "parts overlap",
    ),
    "origin far from the field": (
        geojson(origin={"lon": 116.7, "lat": 39.9}),
        "origin",
        "25.7 km from the origin",
    ),
    # GeoJSON types
    "wrong geojson type": (
        {"geometry": {"type": "LineString", "coordinates": [[0, 0], [1, 1]]}},
        "geometry.type",
        "got 'LineString'",
    ),
    "feature too large": (
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [lonlat_square(0.02)]}},
        "geometry",
        "exceeds the cap",
    ),
    "collection too large": (
        {
            "type": "FeatureCollection",
            "features": [
                {
                    "type": "Feature",
                    "geometry": {"type": "Polygon", "coordinates": [lonlat_square(0.02)]},
                }
            ],
        },
        "features[0].geometry",
        "exceeds the cap",
    ),
    "wrapped feature too large": (
        {
            "geometry": {
                "type": "Feature",
                "geometry": {"type": "Polygon", "coordinates": [lonlat_square(0.02)]},
            }
        },
        "geometry.geometry",
        "exceeds the cap",
    ),
    "bare wrong type": ({"type": "Point", "coordinates": [1, 2]}, "type", "got 'Point'"),
    "feature with a point": (
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [1, 2]}},
        "geometry.type",
        "Polygon, MultiPolygon",
    ),
    "collection of two": (
        {"type": "FeatureCollection", "features": [{"type": "Feature"}, {"type": "Feature"}]},
        "features",
        "exactly one",
    ),
    "geometry is a list": ({"geometry": [1, 2]}, "geometry", "dictionary"),
    # obstacles
    "unknown kind": (local(obstacles=[tree(kind="cow")]), "obstacles[0].kind", "'tree'"),
    "zero radius": (local(obstacles=[tree(), tree(radius=0)]), "obstacles[1].radius", "> 0"),
    "negative radius": (local(obstacles=[tree(radius=-2)]), "obstacles[0].radius", "> 0"),
    "nan radius": (local(obstacles=[tree(radius=NAN)]), "obstacles[0].radius", "finite"),
    "inf radius": (local(obstacles=[tree(radius=INF)]), "obstacles[0].radius", "finite"),
    "zero height": (local(obstacles=[tree(height=0)]), "obstacles[0].height", "> 0"),
    "neither centre nor polygon": (
        local(obstacles=[{"kind": "tree", "radius": 3}]),
        "obstacles[0]",
        "'center' and 'radius'",
    ),
    "circle without radius": (
        local(obstacles=[{"kind": "tree", "center": [1, 1]}]),
        "obstacles[0].radius",
        "Field required",
    ),
    "obstacle far outside": (
        local(obstacles=[tree(), tree(center=[20, 3000])]),
        "obstacles[1].center",
        "2,897 m outside the field (limit 100 m); this field's obstacle coordinates are metres",
    ),
    "metres given for a geojson field": (
        geojson(obstacles=[tree(center=[20, 3])]),
        "obstacles[0].center",
        "obstacle coordinates are lon/lat degrees",
    ),
    "obstacle latitude out of range": (
        geojson(obstacles=[tree(center=[116.4, 120.0])]),
        "obstacles[0].center",
        "latitude 120.0",
    ),
    "obstacles cover the field": (
        local(obstacles=[tree(radius=1), tree(radius=80)]),
        "obstacles[1]",
        "cover 100.0 % of the field",
    ),
    "polygon obstacle self-intersects": (
        local(
            obstacles=[{"kind": "building", "polygon": [[10, 10], [20, 20], [20, 10], [10, 20]]}]
        ),
        "obstacles[0].polygon",
        "self-intersects",
    ),
    "polygon obstacle degenerate": (
        local(obstacles=[{"kind": "building", "polygon": [[10, 10], [20, 10]]}]),
        "obstacles[0].polygon",
        "distinct vertices",
    ),
    "polygon obstacle nan": (
        local(obstacles=[{"polygon": [[10, 10], [20, 10], [20, NAN]]}]),
        "obstacles[0].polygon[2][1]",
        "finite",
    ),
    "feature property obstacle": (
        {
            "type": "Feature",
            "properties": {"obstacles": [tree(radius=-1)]},
            "geometry": {"type": "Polygon", "coordinates": [lonlat_square()]},
        },
        "properties.obstacles[0].radius",
        "> 0",
    ),
    "collection property obstacle kind": (
        {
            "type": "FeatureCollection",
            "features": [
                {
                    "type": "Feature",
                    "properties": {"obstacles": [tree(kind="dog")]},
                    "geometry": {"type": "Polygon", "coordinates": [lonlat_square()]},
                }
            ],
        },
        "features[0].properties.obstacles[0].kind",
        "'tree'",
    ),
}


@pytest.mark.parametrize("case", BAD, ids=list(BAD))
def test_bad_specs_name_problem_and_location(case: str) -> None:
    spec, location, text = BAD[case]
    with pytest.raises(FieldError) as e:
        field_from_spec(copy.deepcopy(spec))
    err = e.value
    assert isinstance(err, ValueError)
    assert err.location == location, err
    text = text.replace("> 0", "greater than 0")
    assert text in err.message, err
    assert str(err) == (f"{location}: {err.message}" if location else err.message)
