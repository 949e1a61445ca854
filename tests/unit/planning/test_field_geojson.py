"""GeoJSON reading on its own: positions, rings, polygonal objects and their locations."""

from __future__ import annotations

import pytest

from gcs.planning.field import FieldError
from gcs.planning.field_geojson import bare_geojson, geojson_parts, join_loc, position

SQUARE = [[[8.0, 47.0], [8.001, 47.0], [8.001, 47.001], [8.0, 47.001], [8.0, 47.0]]]


def test_a_position_drops_its_altitude_and_swapped_coordinates_are_named() -> None:
    assert position([8.5, 47.4, 430.0], "p") == (8.5, 47.4)
    with pytest.raises(FieldError, match="lon/lat swapped") as e:
        position([8.5, 147.4], "geometry.coordinates[0][2]")
    assert e.value.location == "geometry.coordinates[0][2]"


def test_a_feature_collections_one_polygon_and_its_closing_vertex_dropped() -> None:
    doc = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": {
        "type": "Polygon", "coordinates": SQUARE}, "properties": {"name": "f"}}]}  # fmt: skip
    parts, loc = geojson_parts(doc, "")
    assert loc == "features[0].geometry"
    assert len(parts) == 1 and parts[0][0].pts.shape == (4, 2)
    assert parts[0][0].loc == "features[0].geometry.coordinates[0]"
    spec, remap = bare_geojson(doc)
    assert spec["name"] == "f" and remap["obstacles"] == "features[0].properties.obstacles"


def test_two_features_are_refused_where_they_are() -> None:
    feature = {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": SQUARE}}
    with pytest.raises(FieldError, match="exactly one") as e:
        geojson_parts({"type": "FeatureCollection", "features": [feature, feature]}, "geometry")
    assert e.value.location == "geometry.features"


def test_locations_join_keys_and_indices() -> None:
    assert join_loc("", "type") == "type"
    assert join_loc("geometry", "[0]") == "geometry[0]"
    assert join_loc("features[0]", "geometry") == "features[0].geometry"
