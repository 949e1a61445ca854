"""gcs.geo: WGS84 ⇄ ENU (aeqd about the origin) and ENU ⇄ NED conventions."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from pyproj import Geod

from gcs.geo import (
    LocalFrame,
    enu_to_ned,
    ned_to_enu,
    wrap_pi,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

GEOD = Geod(ellps="WGS84")

lons = st.floats(-180, 180)
lats = st.floats(-85, 85)
offsets = st.floats(-5000, 5000)
angles = st.floats(-20, 20)


# -- LocalFrame ------------------------------------------------------------------------------


def test_origin_maps_to_zero_and_axes_point_east_north() -> None:
    fr = LocalFrame(114.65, 33.62)
    assert fr.to_enu(114.65, 33.62) == pytest.approx((0.0, 0.0), abs=1e-9)
    x, y = fr.to_enu(114.651, 33.62)
    assert x > 90 and abs(y) < 0.01  # east of the origin is +x
    x, y = fr.to_enu(114.65, 33.621)
    assert y > 110 and abs(x) < 1e-6  # north is +y


def test_one_degree_of_latitude_is_about_111_km() -> None:
    # WGS84 meridian arc for one degree: 110 574 m at the equator, 111 694 m at the pole.
    _, y = LocalFrame(0.0, 0.0).to_enu(0.0, 1.0)
    assert y == pytest.approx(110_574.4, abs=1.0)
    _, y = LocalFrame(10.0, 45.0).to_enu(10.0, 46.0)
    assert 111_000 < y < 111_300
    # along the equator (a geodesic), one degree of longitude is a / 57.29578 = 111 319.49 m
    x, y = LocalFrame(0.0, 0.0).to_enu(1.0, 0.0)
    assert x == pytest.approx(111_319.49, abs=0.01)
    assert y == pytest.approx(0.0, abs=1e-6)


@given(lon0=lons, lat0=lats, x=offsets, y=offsets)
def test_round_trip_enu_lonlat_enu_below_a_millimetre(lon0, lat0, x, y) -> None:
    fr = LocalFrame(lon0, lat0)
    lon, lat = fr.to_lonlat(x, y)
    x2, y2 = fr.to_enu(lon, lat)
    assert math.hypot(x2 - x, y2 - y) < 1e-3


@given(lon0=lons, lat0=lats, x=offsets, y=offsets)
def test_round_trip_lonlat_enu_lonlat_below_a_millimetre(lon0, lat0, x, y) -> None:
    fr = LocalFrame(lon0, lat0)
    lon, lat = fr.to_lonlat(x, y)  # a point within ~7 km of the origin
    lon2, lat2 = fr.to_lonlat(*fr.to_enu(lon, lat))
    assert GEOD.inv(lon, lat, lon2, lat2)[2] < 1e-3


@given(lon0=lons, lat0=lats, x=offsets, y=offsets)
def test_range_and_bearing_from_origin_are_geodesic(lon0, lat0, x, y) -> None:
    """aeqd: the plane distance/azimuth from the origin are the geodesic ones."""
    fr = LocalFrame(lon0, lat0)
    lon, lat = fr.to_lonlat(x, y)
    az, _, dist = GEOD.inv(lon0, lat0, lon, lat)
    # abs 1e-4: Geod.inv rounds sub-millimetre distances to 0 (a random seed found 1e-5 m)
    assert dist == pytest.approx(math.hypot(x, y), abs=1e-4)
    if dist > 1.0:
        bearing = math.degrees(math.atan2(x, y))
        assert abs(wrap_pi(math.radians(az - bearing))) < 1e-6


@settings(max_examples=200)
@given(lon0=lons, lat0=lats, a=st.tuples(offsets, offsets), b=st.tuples(offsets, offsets))
def test_distances_between_any_two_points_match_geodesic(lon0, lat0, a, b) -> None:
    """Documented error: plane lengths at most ~1e-7 × length too long within 5 km."""
    fr = LocalFrame(lon0, lat0)
    (lon_a, lon_b), (lat_a, lat_b) = fr.to_lonlat([a[0], b[0]], [a[1], b[1]])
    geodesic = GEOD.inv(lon_a, lat_a, lon_b, lat_b)[2]
    plane = math.hypot(a[0] - b[0], a[1] - b[1])
    assert abs(plane - geodesic) <= 2.1e-7 * plane + 1e-4  # Geod.inv rounds sub-mm to 0


def test_arrays_broadcast_and_keep_shape_scalars_stay_float() -> None:
    fr = LocalFrame(10.05, 52.35)
    x, y = fr.to_enu(10.05, 52.35)
    assert isinstance(x, float) and isinstance(y, float)
    lon = np.full((3, 4), 10.06)
    x, y = fr.to_enu(lon, 52.36)
    assert x.shape == (3, 4) and y.shape == (3, 4)
    assert np.allclose(x, x[0, 0]) and x[0, 0] > 600
    pts = fr.points_to_enu([[10.06, 52.36, 7.0], [10.05, 52.35, -1.0]])
    assert pts.shape == (2, 3)
    assert pts[:, 2].tolist() == [7.0, -1.0]  # altitude passes through
    back = fr.points_to_lonlat(pts)
    assert np.allclose(back, [[10.06, 52.36, 7.0], [10.05, 52.35, -1.0]], atol=1e-10)


def test_geometry_transforms_keep_holes_and_z_and_area() -> None:
    fr = LocalFrame(114.65, 33.62)
    hole = [(10, 10), (10, 20), (20, 20), (20, 10)]
    poly = shapely.Polygon([(0, 0), (150, 0), (150, 90), (0, 90)], [hole])
    ll = fr.geometry_to_lonlat(poly)
    assert len(ll.interiors) == 1
    area, _ = GEOD.geometry_area_perimeter(ll)  # ellipsoidal area of the lon/lat polygon
    assert abs(area) == pytest.approx(13500 - 100, abs=0.01)
    back = fr.geometry_to_enu(ll)
    assert shapely.equals_exact(back, poly, tolerance=1e-6)
    line = shapely.LineString([(0, 0, 3), (100, 50, 4)])
    line_ll = fr.geometry_to_lonlat(line)
    assert line_ll.has_z
    assert shapely.get_coordinates(line_ll, include_z=True)[:, 2].tolist() == [3.0, 4.0]


def test_frame_value_semantics_and_bad_origin() -> None:
    assert LocalFrame(1.0, 2.0) == LocalFrame(1, 2)
    assert hash(LocalFrame(1.0, 2.0)) == hash(LocalFrame(1, 2))
    assert LocalFrame(1.0, 2.0) != LocalFrame(1.0, 2.5)
    assert LocalFrame(1.0, 2.0).origin == (1.0, 2.0)
    for lon, lat in [(0.0, 91.0), (181.0, 0.0), (float("nan"), 0.0), (0.0, float("inf"))]:
        with pytest.raises(ValueError):
            LocalFrame(lon, lat)


# -- NED --------------------------------------------------------------------------------------


def test_enu_to_ned_swaps_axes_and_flips_up() -> None:
    assert enu_to_ned([1.0, 2.0, 3.0]).tolist() == [2.0, 1.0, -3.0]
    assert enu_to_ned([0.0, 1.0, 0.0]).tolist() == [1.0, 0.0, 0.0]  # north is NED n
    assert enu_to_ned([0.0, 0.0, 10.0])[2] == -10.0  # 10 m up is d = −10
    v = np.arange(12.0).reshape(2, 2, 3)
    assert enu_to_ned(v).shape == (2, 2, 3)
    assert ned_to_enu([2.0, 1.0, -3.0]).tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError):
        enu_to_ned([1.0, 2.0])


@given(st.lists(st.floats(-1e6, 1e6), min_size=3, max_size=3))
def test_ned_round_trip(v) -> None:
    assert np.array_equal(ned_to_enu(enu_to_ned(v)), np.asarray(v))


def test_yaw_known_headings() -> None:
    # ENU yaw from east CCW → NED yaw from north CW
    assert yaw_enu_to_ned(0.0) == pytest.approx(math.pi / 2)  # east
    assert yaw_enu_to_ned(math.pi / 2) == pytest.approx(0.0)  # north
    assert yaw_enu_to_ned(math.pi) == pytest.approx(-math.pi / 2)  # west
    assert yaw_enu_to_ned(-math.pi / 2) == pytest.approx(math.pi)  # south, π not −π
    assert yaw_ned_to_enu(0.0) == pytest.approx(math.pi / 2)
    out = yaw_enu_to_ned(np.array([0.0, math.pi / 2]))
    assert out.shape == (2,)


@given(angles)
def test_yaw_conversion_agrees_with_vector_conversion(psi) -> None:
    """The heading vector converted to NED points where the NED yaw says."""
    n, e, _ = enu_to_ned([math.cos(psi), math.sin(psi), 0.0])
    psi_ned = yaw_enu_to_ned(psi)
    assert -math.pi < psi_ned <= math.pi
    assert abs(wrap_pi(psi_ned - math.atan2(e, n))) < 1e-9
    assert abs(wrap_pi(yaw_ned_to_enu(psi_ned) - psi)) < 1e-9


def test_wrap_pi_half_open_interval() -> None:
    assert wrap_pi(math.pi) == math.pi
    assert wrap_pi(-math.pi) == math.pi
    assert wrap_pi(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_pi(2 * math.pi) == pytest.approx(0.0)
    assert wrap_pi(-0.5) == -0.5
    w = wrap_pi(np.linspace(-50, 50, 1001))
    assert np.all((w > -math.pi) & (w <= math.pi))


@pytest.mark.parametrize("lon0", [8.5, 179.9995, -179.9999])
@pytest.mark.parametrize("lat0", [0.0, 47.4, 79.9])
def test_track_to_lonlat_is_the_projection_to_micrometres(lon0: float, lat0: float) -> None:
    """The lattice shortcut a plan's samples take: within 20 µm of the exact projection,
    also across the antimeridian (no wrap jump)."""
    fr = LocalFrame(lon0, lat0)
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-50, 250, 20_000), rng.uniform(-70, 90, 20_000)
    lon, lat = fr.track_to_lonlat(x, y)
    lon_ref, lat_ref = fr.to_lonlat(x, y)
    err = GEOD.inv(lon, lat, lon_ref, lat_ref)[2]
    assert np.max(err) < 2e-5 and np.all(np.abs(lon) <= 180.0)
    # few points, or a pole's neighbourhood: the exact projection itself
    few = fr.track_to_lonlat(x[:10], y[:10])
    assert np.array_equal(few[0], fr.to_lonlat(x[:10], y[:10])[0])
