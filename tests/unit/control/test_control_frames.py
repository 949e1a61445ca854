"""Rotations, Euler kinematics and the ENU/FLU → NED/FRD conversion at the MAVLink edge."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.frames import (
    ENU_TO_NED,
    FLU_TO_FRD,
    body_z,
    euler_from_rotation,
    euler_ned_from_euler_enu,
    euler_rate_matrix,
    euler_rate_matrix_inv,
    quat_from_rotation,
    quat_ned_frd_from_euler_enu,
    rotation_from_quat,
    rotation_matrix,
)

angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1)).map(np.array)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_rotation_euler_quaternion_round_trips(att: np.ndarray) -> None:
    r = rotation_matrix(att)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.allclose(rotation_matrix(euler_from_rotation(r)), r, atol=1e-9)
    q = quat_from_rotation(r)
    assert np.isclose(np.linalg.norm(q), 1.0) and q[0] >= 0.0
    assert np.allclose(rotation_from_quat(q), r, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(angles)
def test_body_z_is_the_third_column_of_the_papers_h(att: np.ndarray) -> None:
    phi, theta, psi = att
    paper = np.array(
        [
            np.sin(theta) * np.cos(psi) * np.cos(phi) + np.sin(psi) * np.sin(phi),
            np.sin(theta) * np.sin(psi) * np.cos(phi) - np.cos(psi) * np.sin(phi),
            np.cos(theta) * np.cos(phi),
        ]
    )
    assert np.allclose(body_z(att), paper)
    assert np.allclose(rotation_matrix(att)[:, 2], paper)


@settings(max_examples=100, deadline=None)
@given(angles, st.tuples(*[st.floats(-3, 3)] * 3).map(np.array))
def test_euler_kinematics_match_finite_differences(att: np.ndarray, omega: np.ndarray) -> None:
    """Θ̇ = Wω: rotating by ω in the body for a short time moves Θ by W ω dt."""
    dt = 1e-6
    r = rotation_matrix(att)
    wx = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    r2 = r @ (np.eye(3) + wx * dt)
    att2 = euler_from_rotation(r2)
    d = att2 - att
    d[[0, 2]] = (d[[0, 2]] + np.pi) % (2 * np.pi) - np.pi
    assert np.allclose(d / dt, euler_rate_matrix(att) @ omega, rtol=1e-3, atol=1e-3)
    assert np.allclose(euler_rate_matrix(att) @ euler_rate_matrix_inv(att), np.eye(3), atol=1e-9)


@pytest.mark.parametrize("theta", [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-12])
def test_euler_rate_matrix_is_guarded_at_gimbal_lock(theta: float) -> None:
    w = euler_rate_matrix(np.array([0.3, theta, 0.1]))
    assert np.all(np.isfinite(w))
    assert np.abs(w).max() < 2e3  # 1/COS_THETA_MIN
    assert np.all(np.isfinite(euler_rate_matrix_inv(np.array([0.3, theta, 0.1]))))


@pytest.mark.parametrize(
    ("att_enu", "q_expected"),
    [
        # level, nose east (ENU ψ = 0) → NED yaw +90°: rotation about +z_down by 90°
        ((0.0, 0.0, 0.0), (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))),
        # level, nose north (ENU ψ = 90°) → NED identity
        ((0.0, 0.0, np.pi / 2), (1.0, 0.0, 0.0, 0.0)),
        # level, nose west → NED yaw −90°
        ((0.0, 0.0, np.pi), (np.cos(np.pi / 4), 0.0, 0.0, -np.sin(np.pi / 4))),
        # nose north, pitched nose-down by 10° in FLU (θ = +10°) → NED pitch −10°
        ((0.0, np.radians(10), np.pi / 2), (np.cos(np.radians(5)), 0, -np.sin(np.radians(5)), 0)),
        # nose north, right wing down by 20° (FLU φ = +20°) → NED roll +20°
        ((np.radians(20), 0.0, np.pi / 2), (np.cos(np.radians(10)), np.sin(np.radians(10)), 0, 0)),
    ],
)
def test_mavlink_quaternion_known_cases(att_enu: tuple, q_expected: tuple) -> None:
    q = quat_ned_frd_from_euler_enu(np.array(att_enu, dtype=float))
    assert np.allclose(q, q_expected, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(angles)
def test_mavlink_quaternion_maps_the_same_physical_axes(att: np.ndarray) -> None:
    """Body forward/right/down expressed in NED by the quaternion = the ENU body axes,
    converted; and the Euler form is (φ, −θ, π/2 − ψ)."""
    r_ned = rotation_from_quat(quat_ned_frd_from_euler_enu(att))
    r_enu = rotation_matrix(att)
    for frd_axis, flu_axis in (
        ([1, 0, 0], [1, 0, 0]),
        ([0, 1, 0], [0, -1, 0]),
        ([0, 0, 1], [0, 0, -1]),
    ):
        assert np.allclose(r_ned @ frd_axis, ENU_TO_NED @ (r_enu @ flu_axis), atol=1e-9)
    e = euler_ned_from_euler_enu(att)
    assert np.allclose(rotation_matrix(e), ENU_TO_NED @ r_enu @ FLU_TO_FRD, atol=1e-9)
    # A pitched-forward, accelerating-forward drone has its thrust (−z_FRD) tilted forward.
    thrust_ned = r_ned @ np.array([0, 0, -1.0])
    assert np.allclose(thrust_ned, ENU_TO_NED @ body_z(att), atol=1e-9)


def test_vectorised_over_drones() -> None:
    att = np.random.default_rng(0).uniform(-1, 1, (7, 3))
    q = quat_ned_frd_from_euler_enu(att)
    assert q.shape == (7, 4)
    for i in range(7):
        assert np.allclose(q[i], quat_ned_frd_from_euler_enu(att[i]))


@settings(max_examples=100, deadline=None)
@given(angles)
def test_mavlink_quaternion_inverts_back_to_enu_euler(att: np.ndarray) -> None:
    from gcs.control.frames import euler_enu_from_quat_ned_frd

    back = euler_enu_from_quat_ned_frd(quat_ned_frd_from_euler_enu(att))
    assert np.allclose(rotation_matrix(back), rotation_matrix(att), atol=1e-9)
