"""The route stage on small geometry: two lanes joined by a semicircle, a straight line's
speed profile in closed form, the profile in time, rest-to-rest flight along a polyline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.planning.apf import ApfConfig, Obstacles
from gcs.planning.lanes import LanePlan, LaneSegment
from gcs.planning.plan import PlanParams
from gcs.planning.route import (
    PROFILE_SHARE,
    ROUTE_DS,
    build_route,
    fly_path,
    profile_at,
    resample_route,
    run_in_length,
    speed_profile,
    trim_route,
)

# Two 10 m lanes of one cell, 4 m apart: east along y = 0, back west along y = 4.
TWO_LANES = LanePlan(
    heading=0.0,
    band_width=4.0,
    lanes=(
        LaneSegment(0, 0, 0, (0.0, 0.0), (10.0, 0.0), (0.0, 10.0), (-2.0, 2.0)),
        LaneSegment(1, 0, 1, (10.0, 4.0), (0.0, 4.0), (0.0, 10.0), (2.0, 6.0)),
    ),
    cell_count=1,
    region_area=80.0,
    headland_area=0.0,
)


def straight(length: float = 100.0):
    return resample_route(np.array([[0.0, 0.0], [length, 0.0]]), np.zeros(2, int))


def test_two_lanes_are_joined_by_a_semicircle_of_half_the_band() -> None:
    route = build_route(TWO_LANES)
    assert route.turns == 1
    # 10 m + a semicircle of radius 2 (its polygon: 26 chords) + 10 m
    assert route.s[-1] == pytest.approx(20.0 + 2.0 * math.pi, abs=5e-3)
    assert np.diff(route.s).max() <= ROUTE_DS + 1e-12
    assert (route.lane[:40] == 0).all() and (route.lane[-40:] == 1).all()
    mid = len(route.s) // 2  # the turn's apex: (12, 2), heading north, turning left at 1/2 m
    np.testing.assert_allclose(route.xy[mid], [12.0, 2.0], atol=1e-9)
    np.testing.assert_allclose(route.tangent[mid], [0.0, 1.0], atol=1e-9)
    assert route.curvature[mid] == pytest.approx(0.5, abs=0.01)
    assert route.lane[mid] == -1


def test_the_run_in_extends_the_first_and_last_lane() -> None:
    route = build_route(TWO_LANES, run_in=3.0)
    np.testing.assert_allclose(route.xy[0], [-3.0, 0.0])
    np.testing.assert_allclose(route.xy[-1], [-3.0, 4.0])
    assert route.lane[0] == -1 and route.lane[-1] == -1
    assert route.s[-1] == pytest.approx(build_route(TWO_LANES).s[-1] + 6.0)


def test_run_in_is_the_distance_to_spray_speed_within_the_headland() -> None:
    assert run_in_length(PlanParams(speed=5.0, max_accel=2.0)) == pytest.approx(25 / 2.6)
    assert run_in_length(PlanParams(speed=5.0, max_accel=2.0, headland=3.0)) == 3.0


def test_a_straight_lines_profile_is_the_closed_form() -> None:
    """v(s) = √min(2·a_t·s, v_max², 2·a_t·(L − s)) with a_t = 0.65·a_max, to rounding."""
    route = straight()
    v = speed_profile(route, 5.0, 2.0)
    a_t = PROFILE_SHARE * 2.0
    s = route.s
    expected = np.sqrt(np.minimum(np.minimum(2 * a_t * s, 25.0), 2 * a_t * (100.0 - s)))
    np.testing.assert_allclose(v, expected, atol=1e-12)
    assert v[0] == v[-1] == 0.0


def test_a_cap_holds_and_is_braked_into() -> None:
    route = straight()
    cap = np.full(len(route.s), np.inf)
    near = (route.s > 40.0) & (route.s < 60.0)
    cap[near] = 2.0
    v = speed_profile(route, 5.0, 2.0, cap)
    assert v[near].max() == pytest.approx(2.0)
    i = int(np.argmax(near)) - 20  # 5 m before the cap: braking at a_t from 2 m/s
    assert v[i] == pytest.approx(math.sqrt(4.0 + 2 * 1.3 * (route.s[i + 20] - route.s[i])))


def test_the_profile_in_time_is_constant_acceleration_between_samples() -> None:
    route = straight()
    v = speed_profile(route, 5.0, 2.0)
    ds = route.s[1] - route.s[0]
    tau = np.concatenate([[0.0], np.cumsum(2 * ds / np.maximum(v[:-1] + v[1:], 1e-9))])
    s, speed, acc = profile_at(np.array([1.0, 2.0]), route, v, tau)
    np.testing.assert_allclose(s, [0.65, 2.6])  # ½·1.3·t²
    np.testing.assert_allclose(speed, [1.3, 2.6])
    np.testing.assert_allclose(acc, [1.3, 1.3])
    # accelerate to 5 m/s (5/1.3 s, 9.615 m), cruise 80.77 m, brake: 23.846 s in all
    assert tau[-1] == pytest.approx(2 * 5 / 1.3 + (100 - 25 / 1.3) / 5, abs=1e-3)


def test_fly_path_is_rest_to_rest_within_the_limits() -> None:
    xy, vel, acc = fly_path(np.array([[0.0, 0.0], [10.0, 0.0]]), 3.0, 2.0, 0.1)
    assert len(xy) == 57
    np.testing.assert_allclose(xy[-1], [10.0, 0.0])
    np.testing.assert_allclose(vel[-1], [0.0, 0.0], atol=1e-12)
    assert np.linalg.norm(vel, axis=1).max() == pytest.approx(3.0)
    assert np.abs(acc).max() == pytest.approx(1.3)


def test_a_slot_resting_in_a_zone_trims_the_routes_end() -> None:
    """A tree 1 m past the line's end: the slot is inside its zone (ρ0 = 2 m × 1.3) near the
    end, so the route ends at its last sample with the slot clear."""
    route = straight(20.0)
    tree = Obstacles(centers=np.array([[21.0, 0.0]]), radii=np.array([1.0]))
    cfg = ApfConfig()
    trimmed = trim_route(route, np.zeros((1, 2)), tree, cfg)
    end = trimmed.xy[-1, 0]
    assert 21.0 - 1.0 - 1.3 * cfg.rho0 - ROUTE_DS < end <= 21.0 - 1.0 - 1.3 * cfg.rho0
    assert trimmed.s[0] == 0.0 and trimmed.turns == route.turns
    none = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    assert trim_route(route, np.zeros((1, 2)), none, cfg) is route
