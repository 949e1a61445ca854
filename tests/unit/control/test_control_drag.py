"""The linear drag identified from attitude and velocity telemetry (gcs.control.drag)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.control.drag import DragEstimator
from gcs.control.frames import euler_from_rotation
from gcs.control.model import GRAVITY


def attitude_for(accel_xy: np.ndarray, yaw: float) -> np.ndarray:
    """ENU/FLU Euler angles of a vehicle whose thrust gives ``accel_xy`` horizontally."""
    b3 = np.array([accel_xy[0], accel_xy[1], GRAVITY])
    b3 /= np.linalg.norm(b3)
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    b2 = np.cross(b3, heading)
    b2 /= np.linalg.norm(b2)
    b1 = np.cross(b2, b3)
    return euler_from_rotation(np.column_stack([b1, b2, b3]))


def lanes(
    est: DragEstimator,
    k: float,
    wind: np.ndarray,
    directions: list[float],
    speed: float = 5.0,
    wind_estimate: np.ndarray | None = None,
) -> None:
    """Steady lanes at ``speed`` along each heading (10 s each, 10 Hz) of an airframe with
    drag k in a wind; between lanes the velocity jumps (a turn: not steady, not used)."""
    t = 0.0
    for heading in directions:
        v = speed * np.array([np.cos(heading), np.sin(heading), 0.0])
        for _ in range(100):
            est.add(t, v, attitude_for(k * (v[:2] - wind), heading), wind_estimate)
            t += 0.1


def test_drag_identified_in_a_wind_once_the_velocity_has_turned() -> None:
    est = DragEstimator(k0=0.0)
    lanes(est, k=1.0, wind=np.array([2.0, -1.0]), directions=[0.0, np.pi, 0.0, np.pi])
    assert est.identified == "wind apart"
    assert est.k == pytest.approx(1.0, abs=0.03)
    assert est.samples > 150
    ff = est.feedforward(np.array([4.0, -2.0, 1.0]), t=50.0)
    np.testing.assert_allclose(ff, [4 * est.k, -2 * est.k, 0])  # not fed before: all of it


def test_one_direction_alone_leaves_the_prior() -> None:
    """A transit: the drag and the wind's share cannot be told apart, so k stays at k0."""
    est = DragEstimator(k0=0.4)
    lanes(est, k=1.0, wind=np.array([3.0, 0.0]), directions=[0.0])
    assert est.samples > 30
    assert est.identified is None
    assert est.k == pytest.approx(0.4, abs=0.02)


def test_one_direction_with_the_wind_estimate_identifies_it() -> None:
    """A transit with the autopilot's wind estimate: k known before the plan's first lane."""
    wind = np.array([3.0, 0.0])
    est = DragEstimator(k0=0.0)
    lanes(est, k=1.0, wind=wind, directions=[np.pi / 2], speed=5.0, wind_estimate=wind)
    assert est.identified == "wind given"
    assert est.k == pytest.approx(1.0, abs=0.03)
    wrong = DragEstimator(k0=0.0)  # an estimate without the wind says less drag
    lanes(wrong, k=1.0, wind=wind, directions=[0.0], speed=5.0, wind_estimate=np.zeros(2))
    assert wrong.k == pytest.approx(0.4, abs=0.03)


def test_headings_apart_identify_it_without_a_reversal() -> None:
    est = DragEstimator(k0=0.0)
    lanes(est, k=0.3, wind=np.zeros(2), directions=[0.0, np.pi / 2])
    assert est.k == pytest.approx(0.3, abs=0.03)


def test_unsteady_slow_and_missing_samples_are_not_used() -> None:
    est = DragEstimator(k0=0.2)
    level = np.zeros(3)
    assert not est.add(0.0, np.array([5.0, 0, 0]), level)  # the first sets the reference
    assert not est.add(0.05, np.array([5.0, 0, 0]), level)  # closer than the sample period
    assert not est.add(0.3, np.array([0.5, 0, 0]), level)  # slow (and accelerating)
    assert not est.add(0.6, np.array([3.0, 0, 0]), level)  # accelerating 8 m/s²
    assert not est.add(0.9, np.array([np.nan, 0, 0]), level)  # no velocity
    assert not est.add(1.2, np.array([3.0, 0, 0]), np.array([1.2, 0.0, 0.0]))  # 69° of roll
    assert est.add(1.5, np.array([3.0, 0, 0]), level)
    assert est.samples == 1
    assert est.k == 0.2  # one sample: nothing told of k yet


def test_the_estimate_stays_within_its_bounds() -> None:
    est = DragEstimator(k0=0.0, k_max=2.0)
    lanes(est, k=5.0, wind=np.zeros(2), directions=[0.0, np.pi], speed=3.0)
    assert est.k == 2.0


def test_while_fed_forward_a_new_figure_is_taken_at_max_rate() -> None:
    """The autopilot's integrator holds the drag the feed-forward did not: a new figure is
    handed over slowly while in use, at once after a pause in its use (a transit)."""
    est = DragEstimator(k0=0.0, max_rate=0.03)
    v = np.array([5.0, 0.0, 0.0])
    assert est.feedforward(v, t=0.0)[0] == 0.0
    lanes(est, k=1.0, wind=np.zeros(2), directions=[0.0, np.pi])
    for step in range(1, 21):  # 10 s in use at 2 Hz
        ff = est.feedforward(v, t=0.5 * step)
    assert est.fed == pytest.approx(0.3, abs=1e-6)
    np.testing.assert_allclose(ff, [5.0 * 0.3, 0.0, 0.0], atol=1e-6)
    est.feedforward(v, t=20.0)  # not in use for 10 s
    assert est.fed == pytest.approx(est.k)
