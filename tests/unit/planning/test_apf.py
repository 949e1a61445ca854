"""The improved APF on its own: forces, the local-minimum trap and the loop force."""

import numpy as np
import pytest

from gcs.planning.apf import ApfConfig, Obstacles, new_state, repulsion_magnitude, step


def one_obstacle(radius: float = 3.0) -> Obstacles:
    return Obstacles(centers=np.array([[0.0, 0.0]]), radii=np.array([radius]))


def fly(cfg: ApfConfig, start, goal, seconds: float = 60.0, dt: float = 0.05) -> np.ndarray:
    """A single drone toward a fixed goal; returns the positions."""
    obs = one_obstacle()
    state = new_state(np.array([start], float), np.zeros((1, 2)), obs.count)
    g = np.array([goal], float)
    out = []
    for _ in range(int(seconds / dt)):
        step(state, g, np.zeros((1, 2)), obs, cfg, dt)
        out.append(state.p[0, 0].copy())
    return np.array(out)


def test_repulsion_is_zero_at_the_zone_edge_and_grows_toward_the_surface() -> None:
    d = np.array([2.0, 1.0, 0.5, 0.1, 3.0])
    mag = repulsion_magnitude(d, rho=2.0, b=1.0)
    assert mag[0] == pytest.approx(0.0, abs=1e-12)  # zero slope of U at d = ρ0
    assert mag[4] == 0.0  # outside the zone
    assert mag[1] < mag[2] < mag[3]
    # F = (2b/ρ0)(ρ0/d − d/ρ0): at d = 1, ρ0 = 2, b = 1 → 1·(2 − 0.5)
    assert mag[1] == pytest.approx(1.5)


def test_symmetric_obstacle_traps_plain_apf_and_the_loop_force_frees_it() -> None:
    """Obstacle dead on the start–goal line: the classic local minimum."""
    start, goal = (-12.0, 0.0), (12.0, 0.0)
    plain = fly(ApfConfig(use_loop=False, v_max=5.0), start, goal)
    improved = fly(ApfConfig(use_loop=True, v_max=5.0), start, goal)
    # Without the loop force the drone stalls in front of the obstacle, on the axis.
    assert np.linalg.norm(plain[-1] - goal) > 10.0
    assert abs(plain[-1, 1]) < 1e-6 and plain[-1, 0] < -3.0
    assert np.linalg.norm(plain[-1] - plain[-200]) < 1e-3  # it has stopped moving
    # With it the drone goes round and reaches the goal.
    assert np.linalg.norm(improved[-1] - goal) < 0.05
    # Never inside the obstacle (radius 3 m) on the way.
    assert np.min(np.linalg.norm(improved, axis=1)) >= 3.0


def test_loop_side_is_kept_through_the_encounter() -> None:
    """Side chosen once: the path goes round one side only (y keeps one sign)."""
    path = fly(ApfConfig(v_max=5.0), (-12.0, 0.0), (12.0, 0.0))
    ys = path[np.abs(path[:, 0]) < 3.0, 1]
    assert len(ys) > 0
    assert np.all(ys > 0) or np.all(ys < 0)


def test_goal_off_axis_goes_round_on_the_goal_side() -> None:
    path = fly(ApfConfig(v_max=5.0), (-12.0, 0.5), (12.0, 1.0))
    beside = path[np.abs(path[:, 0]) < 1.0]
    assert np.all(beside[:, 1] > 0)


def test_speed_and_acceleration_limits_hold() -> None:
    cfg = ApfConfig(v_max=4.0, a_max=1.5)
    path = fly(cfg, (-12.0, 0.2), (12.0, 0.0), dt=0.05)
    v = np.diff(path, axis=0) / 0.05
    assert np.linalg.norm(v, axis=1).max() <= 4.0 + 1e-6
    a = np.diff(v, axis=0) / 0.05
    # Braking may exceed a_max only to keep out of the obstacle; here it never needs to.
    assert np.linalg.norm(a, axis=1).max() <= 1.5 * 1.05


def test_drones_repel_each_other_below_the_separation_reach() -> None:
    cfg = ApfConfig(separation=1.5, separation_rho=1.5, b_sep=3.0)
    obs = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    # Two drones whose goals coincide: they settle apart, not on top of each other.
    state = new_state(np.array([[-1.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2)), 0)
    goal = np.zeros((2, 2))
    for _ in range(2000):
        step(state, goal, np.zeros((2, 2)), obs, cfg, 0.02)
    assert np.linalg.norm(state.p[0, 0] - state.p[0, 1]) > 1.5


def test_formations_in_one_batch_do_not_see_each_other() -> None:
    """Two formations flown as one batch behave as if flown alone."""
    cfg = ApfConfig(v_max=5.0)
    obs = one_obstacle()
    alone = new_state(np.array([[-12.0, 0.5]]), np.zeros((1, 2)), 1)
    both = new_state(np.array([[[-12.0, 0.5]], [[-12.0, 0.5]]]), np.zeros((2, 1, 2)), 1)
    goal = np.array([[12.0, 0.0]])
    for _ in range(400):
        step(alone, goal, np.zeros((1, 2)), obs, cfg, 0.05)
        step(both, np.stack([goal, goal]), np.zeros((2, 1, 2)), obs, cfg, 0.05)
    assert np.allclose(both.p[0], alone.p[0]) and np.allclose(both.p[1], alone.p[0])
