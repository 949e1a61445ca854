"""The reference trajectories used by tests and the benchmark are self-consistent."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.control import reference


@pytest.mark.parametrize(
    "tr",
    [
        reference.line(),
        reference.u_turn(),
        reference.circle(),
        reference.field_lanes(lanes=3, lane_length=40.0),
    ],
    ids=["line", "u_turn", "circle", "field"],
)
def test_velocity_and_acceleration_are_derivatives_within_limits(tr) -> None:
    v_num = np.gradient(tr.position, tr.t, axis=0)
    assert np.abs(v_num - tr.velocity)[2:-2].max() < 0.05
    a_num = np.gradient(tr.velocity, tr.t, axis=0)
    # Acceleration steps (arc entries) smear over one sample in the numeric derivative.
    assert np.percentile(np.abs(a_num - tr.acceleration), 98) < 0.05
    speed = np.linalg.norm(tr.velocity, axis=1)
    assert speed.max() <= 5.0 + 1e-9
    assert np.linalg.norm(tr.acceleration, axis=1).max() <= 2.0 * np.sqrt(2) + 1e-6
    heading = np.arctan2(tr.velocity[:, 1], tr.velocity[:, 0])
    moving = speed > 0.5
    assert np.allclose(np.cos(heading[moving] - tr.yaw[moving]), 1.0, atol=1e-6)


def test_u_turn_geometry_and_spray() -> None:
    tr = reference.u_turn(lane=60.0, radius=7.5)
    assert np.allclose(tr.position[-1], [0.0, 15.0, 3.0], atol=1e-6)
    assert tr.position[:, 0].max() == pytest.approx(67.5, abs=1e-3)
    turning = tr.position[:, 0] > 60.0 + 1e-6
    assert not tr.spray[turning].any() and tr.spray[~turning].mean() > 0.95
    # Centripetal ≤ a_max: the turn is flown at √(a_max r) = 3.87 m/s.
    assert np.linalg.norm(tr.velocity[turning], axis=1).min() == pytest.approx(np.sqrt(15.0), 1e-3)


def test_paper_field_formation_is_translated_copies() -> None:
    trs = reference.paper_field()
    assert len(trs) == 5
    offs = [tr.position[0, 1] - trs[0].position[0, 1] for tr in trs]
    assert offs == pytest.approx([0.0, 3.0, -3.0, 6.0, -6.0])
    for tr in trs[1:]:
        d = tr.position - trs[0].position
        assert np.allclose(d, d[0])
    lead = trs[0]
    assert lead.position[:, 0].min() == pytest.approx(-7.5, abs=1e-3)
    assert lead.position[:, 0].max() == pytest.approx(157.5, abs=1e-3)
    assert 200.0 < lead.duration < 240.0


def test_step_reference() -> None:
    tr = reference.step(start=(1.0, 2.0, 3.0), jump=(2.0, 0.0, -1.0), t_step=1.0, duration=3.0)
    assert np.allclose(tr.sample(0.5).position, [1, 2, 3])
    assert np.allclose(tr.sample(2.0).position, [3, 2, 2])
    assert np.all(tr.velocity == 0.0)


def test_consistency_flags_a_lagging_velocity_and_rederived_repairs_it() -> None:
    from gcs.planning.trajectory import Trajectory

    good = reference.u_turn(lane=20.0)
    dv, da = reference.consistency(good)
    assert dv < 0.03 and da < 1.0  # da: acceleration steps smear over a sample
    # Velocity and acceleration one sample late (a backward-difference convention).
    late = Trajectory(
        good.t,
        good.position,
        np.vstack([good.velocity[:1], good.velocity[:-1]]),
        np.vstack([good.acceleration[:1], good.acceleration[:-1]]),
        good.yaw,
        good.spray,
    )
    assert reference.consistency(late)[0] > 0.08  # ≈ a·dt = 2 m/s² × 50 ms in the turn
    fixed = reference.rederived(late)
    assert reference.consistency(fixed) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert np.array_equal(fixed.position, late.position)
    assert np.abs(fixed.velocity - good.velocity)[2:-2].max() < 0.05
