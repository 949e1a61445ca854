"""The checks and metrics stage on small geometry, numpy and compiled alike: a circle flown
at 2 m/s, three drones with one close pair, a drone hovering 5 m from home."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from gcs.planning import apf
from gcs.planning.dose import check_dose, pump_run_speed, pump_speed_floor
from gcs.planning.errors import PlanningError
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.plan import PlanParams
from gcs.planning.plan_metrics import (
    LAND_SPEED,
    TAKEOFF_SPEED,
    check_safety,
    closest_pair,
    curvature_metrics,
    fleet_sorties,
    obstacle_clearance,
    operation_time,
)
from gcs.planning.pump import Tracks

TREE = CircleObstacle((0.0, 0.0), 2.0, 5.0, "tree")
FIELD = Field(boundary=box(-20, -20, 20, 20), obstacles=(TREE,))


def _hover(xy: tuple[float, float], n: int = 1, k: int = 11) -> Tracks:
    pos = np.broadcast_to(np.array(xy, float), (k, n, 2)).copy()
    zero = np.zeros_like(pos)
    t = 0.1 * np.arange(k)
    return Tracks(t=t, pos=pos, vel=zero, acc=zero, flags=np.zeros((k, n), bool),
                  k_end=np.full(n, k - 1))  # fmt: skip


@pytest.fixture(params=[True, False], ids=["compiled", "numpy"])
def jit(request, monkeypatch) -> bool:
    monkeypatch.setattr(apf, "USE_JIT", request.param)
    return request.param


def test_clearance_is_to_the_footprints_edge(jit: bool) -> None:
    got = obstacle_clearance(FIELD, np.array([[[5.0, 0.0], [0.0, -3.0]]]))
    np.testing.assert_allclose(got, [[3.0, 1.0]])
    assert np.isinf(obstacle_clearance(Field(boundary=box(0, 0, 1, 1)), np.zeros((2, 1, 2)))).all()


def test_the_closest_pair_names_the_sample_and_both_drones(jit: bool) -> None:
    pos = np.array([[[0, 0], [10, 0], [20, 0]], [[0, 0], [10, 0], [11.5, 0]]], float)
    assert closest_pair(pos) == (1.5, 1, 1, 2)
    assert closest_pair(pos[:, :1]) == (math.inf, 0, 0, 0)


def test_a_circle_has_curvature_one_over_its_radius_and_turns_two_pi(jit: bool) -> None:
    phi = np.linspace(0.0, 2 * math.pi, 721)[:, None]
    vel = 2.0 * np.hstack([-np.sin(phi), np.cos(phi)])[:, None, :]  # 2 m/s round 5 m
    acc = -(4.0 / 5.0) * np.hstack([np.cos(phi), np.sin(phi)])[:, None, :]
    kappa, turned = curvature_metrics(vel, acc, moving=0.5)
    assert kappa == pytest.approx(0.2)
    assert turned == pytest.approx(2 * math.pi)


def test_the_operation_time_adds_climb_transits_spray_phase_descent_and_sorties() -> None:
    params = PlanParams(spray_height=3.0, speed=5.0)
    tracks = _hover((3.0, 4.0))  # 5 m from home, 1 s of spray phase
    want = 3.0 / TAKEOFF_SPEED + 5.0 / 5.0 + 1.0 + 5.0 / 5.0 + 3.0 / LAND_SPEED + 60.0
    assert operation_time(params, tracks, 60.0) == pytest.approx(want)


def test_a_drone_too_close_to_the_tree_is_named() -> None:
    with pytest.raises(PlanningError, match=r"drone 0 passes 0\.50 m from an obstacle"):
        check_safety(FIELD, PlanParams(drones=1), _hover((2.5, 0.0)))
    safety = check_safety(FIELD, PlanParams(drones=1), _hover((10.0, 0.0)))
    assert safety == (pytest.approx(8.0), math.inf)


def test_no_tank_and_no_battery_means_no_sorties() -> None:
    fleet = fleet_sorties(PlanParams(drones=2), _hover((5.0, 5.0), n=2))
    assert fleet.breaks == [[], []] and fleet.added_s == 0.0


def test_the_pumps_speeds_and_a_rate_it_cannot_hold() -> None:
    assert pump_speed_floor(PlanParams()) == 0.2
    assert pump_run_speed(PlanParams()) == pytest.approx(0.24)
    assert pump_speed_floor(PlanParams(application_rate_l_ha=25.0)) == 1.0
    check_dose(PlanParams(application_rate_l_ha=25.0))  # 2.25 l/min over 3 m at 5 m/s
    with pytest.raises(PlanningError, match=r"needs 9\.00 l/min"):
        check_dose(PlanParams(application_rate_l_ha=100.0))
