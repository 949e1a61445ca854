"""Trajectory: validation, interpolation, yaw wrap, pump timing, clamping, vectorised sampling."""

import numpy as np
import pytest

from gcs.planning.trajectory import Trajectory, TrajectorySample


def make(
    t=(0.0, 1.0, 3.0),
    position=None,
    velocity=None,
    acceleration=None,
    yaw=None,
    spray=None,
) -> Trajectory:
    t = np.asarray(t, float)
    k = len(t)
    rng = np.arange(k, dtype=float)[:, None]
    return Trajectory(
        t=t,
        position=np.hstack([rng * 2.0, -rng, 10.0 + 0 * rng]) if position is None else position,
        velocity=np.hstack([rng, 3.0 - rng, 0.5 * rng]) if velocity is None else velocity,
        acceleration=np.hstack([0 * rng, rng, -rng]) if acceleration is None else acceleration,
        yaw=np.linspace(0.0, 1.0, k) if yaw is None else yaw,
        spray=np.zeros(k, bool) if spray is None else spray,
    )


def wrap(a: float) -> float:
    return (a + np.pi) % (2 * np.pi) - np.pi


# --- Validation ----------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [0, 1])
def test_fewer_than_two_samples_is_rejected(k: int) -> None:
    with pytest.raises(ValueError, match="at least 2"):
        Trajectory(
            t=np.arange(k, dtype=float),
            position=np.zeros((k, 3)),
            velocity=np.zeros((k, 3)),
            acceleration=np.zeros((k, 3)),
            yaw=np.zeros(k),
            spray=np.zeros(k, bool),
        )


@pytest.mark.parametrize("field", ["position", "velocity", "acceleration"])
@pytest.mark.parametrize("shape", [(3, 2), (2, 3), (3,), (3, 3, 1), (3, 4)])
def test_vector_fields_must_be_k_by_3(field: str, shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match=field):
        make(**{field: np.zeros(shape)})


@pytest.mark.parametrize("field", ["yaw", "spray"])
@pytest.mark.parametrize("shape", [(2,), (4,), (3, 1)])
def test_yaw_and_spray_must_be_k_long(field: str, shape: tuple[int, ...]) -> None:
    value = np.zeros(shape, bool if field == "spray" else float)
    with pytest.raises(ValueError, match="shape"):
        make(**{field: value})


@pytest.mark.parametrize("t", [(0.0, 1.0, 1.0), (0.0, 2.0, 1.0), (3.0, 2.0, 1.0)])
def test_time_must_be_strictly_increasing(t) -> None:
    with pytest.raises(ValueError, match="increasing"):
        make(t=t)


def test_a_valid_trajectory_reports_its_duration() -> None:
    traj = make(t=(2.5, 3.0, 7.25))
    assert traj.duration == pytest.approx(4.75)
    assert isinstance(traj.duration, float)


# --- sample() ------------------------------------------------------------------------------------


def test_sample_at_the_knots_returns_the_samples() -> None:
    traj = make()
    for k, tk in enumerate(traj.t):
        s = traj.sample(float(tk))
        assert isinstance(s, TrajectorySample)
        assert s.t == tk
        np.testing.assert_allclose(s.position, traj.position[k])
        np.testing.assert_allclose(s.velocity, traj.velocity[k])
        np.testing.assert_allclose(s.acceleration, traj.acceleration[k])
        assert s.yaw == pytest.approx(traj.yaw[k])


@pytest.mark.parametrize(
    ("t", "i", "w"), [(0.25, 0, 0.25), (0.5, 0, 0.5), (1.5, 1, 0.25), (2.7, 1, 0.85)]
)
def test_sample_interpolates_linearly_between_the_bracketing_samples(t, i, w) -> None:
    traj = make()  # knots at 0, 1, 3: uneven steps
    s = traj.sample(t)
    assert s.t == pytest.approx(t)
    for name in ("position", "velocity", "acceleration"):
        arr = getattr(traj, name)
        np.testing.assert_allclose(getattr(s, name), (1 - w) * arr[i] + w * arr[i + 1], atol=1e-12)
        assert getattr(s, name).shape == (3,)
    assert s.yaw == pytest.approx((1 - w) * traj.yaw[i] + w * traj.yaw[i + 1])


@pytest.mark.parametrize(
    ("y0", "y1"),
    [(3.0, -3.0), (-3.0, 3.0), (np.pi - 0.1, -np.pi + 0.3), (-np.pi + 0.05, np.pi - 0.05)],
)
def test_yaw_interpolates_the_short_way_across_pi(y0: float, y1: float) -> None:
    traj = make(t=(0.0, 1.0), yaw=np.array([y0, y1]))
    short = wrap(y1 - y0)  # signed short-way difference, |short| < π/2 here
    assert abs(short) < 0.5
    for w in np.linspace(0.0, 1.0, 11):
        yaw = traj.sample(float(w)).yaw
        assert -np.pi <= yaw < np.pi  # wrapped
        assert wrap(yaw - (y0 + w * short)) == pytest.approx(0.0, abs=1e-12)
    # The long way would pass through 0 at the midpoint; the short way is near ±π.
    assert abs(traj.sample(0.5).yaw) > np.pi - 0.5


def test_yaw_far_apart_still_follows_the_signed_short_difference() -> None:
    traj = make(t=(0.0, 2.0), yaw=np.array([0.2, 0.2 + 2.5]))  # 2.5 rad, < π: no wrap
    assert traj.sample(1.0).yaw == pytest.approx(0.2 + 1.25)
    traj = make(t=(0.0, 2.0), yaw=np.array([0.2, 0.2 + 3.5]))  # 3.5 rad: the short way is −2.78
    assert traj.sample(1.0).yaw == pytest.approx(wrap(0.2 + 0.5 * (3.5 - 2 * np.pi)))


def test_pump_runs_from_the_first_to_the_last_pump_on_sample() -> None:
    """Between two samples only when both are on: never past a planned switch-off."""
    t = (0.0, 1.0, 2.0, 3.0)
    traj = make(t=t, spray=np.array([False, True, True, False]))
    expect = {
        0.0: False,
        0.5: False,
        0.999999: False,  # never switched on early
        1.0: True,  # on at the first pump-on sample
        1.5: True,
        2.0: True,  # the last pump-on sample
        2.000001: False,  # off right after it: never runs on toward the next, off sample
        2.5: False,
        3.0: False,
    }
    for tq, on in expect.items():
        assert traj.sample(tq).spray is on, tq


def test_sample_clamps_outside_the_span() -> None:
    traj = make(t=(1.0, 2.0, 4.0), spray=np.array([True, False, True]))
    for tq, k in ((-10.0, 0), (1.0, 0), (4.0, 2), (100.0, 2)):
        s = traj.sample(tq)
        assert s.t == traj.t[k]
        np.testing.assert_allclose(s.position, traj.position[k])
        np.testing.assert_allclose(s.velocity, traj.velocity[k])
        np.testing.assert_allclose(s.acceleration, traj.acceleration[k])
        assert s.yaw == pytest.approx(traj.yaw[k])
        assert s.spray is bool(traj.spray[k])


# --- sample_many() -------------------------------------------------------------------------------


def test_sample_many_matches_sample_inside_and_outside_the_span() -> None:
    rng = np.random.default_rng(7)
    t = np.cumsum(rng.uniform(0.1, 1.0, 12))
    traj = make(
        t=t,
        position=rng.normal(size=(12, 3)),
        velocity=rng.normal(size=(12, 3)),
        acceleration=rng.normal(size=(12, 3)),
    )
    times = np.concatenate([rng.uniform(t[0] - 2, t[-1] + 2, 60), t, [t[0] - 5, t[-1] + 5]])
    pos, vel, acc = traj.sample_many(times)
    assert pos.shape == vel.shape == acc.shape == (len(times), 3)
    for n, tq in enumerate(times):
        s = traj.sample(float(tq))
        np.testing.assert_allclose(pos[n], s.position, atol=1e-12)
        np.testing.assert_allclose(vel[n], s.velocity, atol=1e-12)
        np.testing.assert_allclose(acc[n], s.acceleration, atol=1e-12)


def test_sample_many_accepts_a_list() -> None:
    traj = make()
    pos, _, _ = traj.sample_many([0.5, 2.0])
    np.testing.assert_allclose(pos, [traj.sample(0.5).position, traj.sample(2.0).position])
