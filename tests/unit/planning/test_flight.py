"""The formation's flight on small geometry: two drones along a 60 m line, a tree of 2 m
(grown) dead on the leader's line at x = 30 m; where the APF acts, where it is blocked, the
bypass cap, and the flight laid into one timeline."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.planning.apf import ApfConfig, Obstacles
from gcs.planning.errors import PlanningError
from gcs.planning.flight import (
    YAW_RATE,
    apf_config,
    bypass_cap,
    bypass_speed,
    fly_formation,
    formation_yaw,
)
from gcs.planning.plan import PlanParams
from gcs.planning.route import resample_route, speed_profile
from gcs.planning.windows import blocked_slots, slot_reach

ROUTE = resample_route(np.array([[0.0, 0.0], [60.0, 0.0]]), np.zeros(2, int))
SLOTS = np.array([[0.0, 0.0], [0.0, -3.0]])  # leader on the line, follower 3 m to its right
TREE = Obstacles(centers=np.array([[30.0, 0.0]]), radii=np.array([2.0]))
NONE = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
CFG = ApfConfig(bypass_speed=1.5)


def test_the_leaders_slot_is_blocked_inside_the_grown_tree_only() -> None:
    blocked = blocked_slots(ROUTE, SLOTS, TREE)
    assert blocked[:, 1].sum() == 0
    s = ROUTE.s[blocked[:, 0]]
    assert (s.min(), s.max(), len(s)) == (28.25, 31.75, 15)  # |x − 30| < 2 on a 0.25 m grid


def test_one_window_round_the_tree_and_the_next_free_point_past_it() -> None:
    v = speed_profile(ROUTE, 5.0, 2.0)
    reach = slot_reach(ROUTE, v, SLOTS, TREE, CFG, 0.1)
    assert [(float(a), float(b)) for a, b in reach.windows] == [(16.75, 35.75)]
    assert reach.next_free[100].tolist() == [100, 100]  # s = 25 m: clear
    assert reach.next_free[115].tolist() == [128, 115]  # s = 28.75 m: the leader's is 32 m
    empty = slot_reach(ROUTE, v, SLOTS, NONE, CFG, 0.1)
    assert empty.windows == [] and (empty.next_free[:, 0] == np.arange(len(ROUTE.s))).all()


def test_the_bypass_cap_covers_the_blocked_stretch_and_two_metres_each_side() -> None:
    cap = bypass_cap(ROUTE, SLOTS, TREE, CFG)
    capped = ROUTE.s[np.isfinite(cap)]
    assert (capped.min(), capped.max()) == (26.25, 33.75)
    assert set(cap[np.isfinite(cap)]) == {1.5}
    assert np.isinf(bypass_cap(ROUTE, SLOTS, TREE, ApfConfig())).all()  # no bypass speed


def test_the_bypass_speed_is_the_turn_on_its_radius_within_the_profiles_a_n() -> None:
    params = PlanParams()  # bypass_radius 4 m, a_max 2 m/s²: √(0.65·2·4)
    assert bypass_speed(params) == pytest.approx(math.sqrt(5.2))
    slow = PlanParams(max_accel=0.01)  # the turn is a crawl: the pump's run speed, 0.24 m/s
    assert bypass_speed(slow) == pytest.approx(0.24)
    off = PlanParams(apf=PlanParams().apf.model_copy(update={"bypass_radius": 0.0}))
    assert bypass_speed(off) == math.inf


def test_without_obstacles_the_drones_are_exactly_on_their_slots() -> None:
    v = speed_profile(ROUTE, 5.0, 2.0)
    flight = fly_formation(ROUTE, v, SLOTS, NONE, ApfConfig(), 0.1)
    np.testing.assert_allclose(np.diff(flight.t), 0.1)
    assert np.array_equal(flight.pos, flight.slots)
    assert flight.s[-1] == pytest.approx(60.0, abs=0.01)
    assert (np.linalg.norm(flight.vel, axis=-1) <= 5.0 + 1e-9).all()


def test_the_leader_goes_round_the_tree_at_the_bypass_speed_and_rejoins_its_slot() -> None:
    cap = bypass_cap(ROUTE, SLOTS, TREE, CFG)
    v = speed_profile(ROUTE, 5.0, 2.0, cap)
    flight = fly_formation(ROUTE, v, SLOTS, TREE, CFG, 0.1)
    gap = np.hypot(*(flight.pos - [30.0, 0.0]).transpose(2, 0, 1)) - 2.0  # (K, N)
    assert gap[:, 0].min() > 0.1 and gap[:, 1].min() > 1.3
    blocked = np.hypot(*(flight.slots[:, 0] - [30.0, 0.0]).T) < 2.0  # its slot in the tree
    assert blocked.sum() > 20
    assert np.linalg.norm(flight.vel[blocked, 0], axis=-1).max() <= 1.5 + 1e-6
    far = (flight.s < 10.0) | (flight.s > 50.0)  # outside the window: on the slots exactly
    assert np.array_equal(flight.pos[far], flight.slots[far])


def test_the_formation_yaws_along_the_route_within_its_rate() -> None:
    corner = resample_route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), np.zeros(3, int))
    s = np.linspace(0.0, corner.s[-1], 300)
    yaw = formation_yaw(corner, s, 0.1, YAW_RATE)
    assert yaw[0] == 0.0 and yaw[-1] == pytest.approx(math.pi / 2)
    assert np.abs(np.diff(np.unwrap(yaw))).max() <= YAW_RATE * 0.1 + 1e-12


def test_neighbours_closer_than_the_separation_are_refused() -> None:
    with pytest.raises(PlanningError, match=r"1\.40 m apart"):
        apf_config(PlanParams(spray_radius=0.7))
