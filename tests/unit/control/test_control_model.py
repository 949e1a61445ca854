"""The multirotor model: equilibria, integration accuracy, consumables, actuator limits."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.control.model import (
    GRAVITY,
    Environment,
    VehicleParams,
    VehicleState,
    rotor_power,
    step,
)

P = VehicleParams()
IDEAL = replace(P, motor_tau=0.0)
VACUUM = replace(IDEAL, drag_area=(0.0, 0.0, 0.0))


def fly(state, thrust, torque, seconds, params=P, env=None, dt=0.004, pump=False):
    env = env or Environment.calm(state.n)
    for _ in range(round(seconds / dt)):
        state = step(state, thrust, torque, dt, params, env, pump)
    return state


def test_hover_is_an_equilibrium() -> None:
    s0 = VehicleState.hover(P, np.array([[1.0, 2.0, 3.0], [0, 0, 10]]), yaw=[0.3, -2.0])
    m = P.mass(s0.tank_l)
    s = fly(s0, m * GRAVITY, np.zeros((2, 3)), 5.0)
    assert np.allclose(s.p, s0.p, atol=1e-9)
    assert np.allclose(s.att, s0.att, atol=1e-12)


def test_free_fall_and_step_does_not_modify_its_input() -> None:
    s0 = VehicleState.hover(VACUUM, np.zeros((1, 3)))
    x0 = s0.x.copy()
    s = fly(s0, np.zeros(1), np.zeros((1, 3)), 2.0, params=VACUUM)
    assert np.array_equal(s0.x, x0)
    assert s.p[0, 2] == pytest.approx(-0.5 * GRAVITY * 4.0, rel=1e-9)
    assert s.v[0, 2] == pytest.approx(-GRAVITY * 2.0, rel=1e-9)


def test_tilted_thrust_accelerates_along_body_z() -> None:
    """θ > 0 (ZYX, FLU) tilts thrust toward +x_body: with ψ = 90° that is north (+y)."""
    theta = np.radians(10)
    s0 = VehicleState.create(IDEAL, np.zeros((1, 3)), att=np.array([[0.0, theta, np.pi / 2]]))
    m = IDEAL.full_mass
    thrust = m * GRAVITY / np.cos(theta)
    s = fly(s0, np.array([thrust]), np.zeros((1, 3)), 1.0, params=VACUUM)
    assert s.p[0, 1] == pytest.approx(0.5 * GRAVITY * np.tan(theta), rel=1e-6)
    assert abs(s.p[0, 0]) < 1e-9 and abs(s.p[0, 2]) < 1e-9


def test_rk4_is_fourth_order() -> None:
    """Error vs a fine reference drops ≈ 16× when dt halves (tumbling, thrusting drone)."""
    s0 = VehicleState.create(
        IDEAL,
        np.zeros((1, 3)),
        v=np.array([[3.0, -1.0, 0.5]]),
        att=np.array([[0.2, -0.3, 1.0]]),
        omega=np.array([[1.0, -2.0, 0.7]]),
    )
    tq = np.array([[3.0, -2.0, 1.0]])
    th = np.array([350.0])

    def run(dt):
        return fly(s0, th, tq, 1.0, params=IDEAL, dt=dt).x[0, :12]

    ref = run(0.0005)
    e1 = np.abs(run(0.02) - ref).max()
    e2 = np.abs(run(0.01) - ref).max()
    assert 10.0 < e1 / e2 < 22.0


def test_torque_free_rotation_conserves_energy_and_momentum() -> None:
    s0 = VehicleState.create(IDEAL, np.zeros((1, 3)), omega=np.array([[2.0, 0.5, 1.5]]))
    j = np.array(IDEAL.inertia)
    s = fly(s0, np.zeros(1), np.zeros((1, 3)), 3.0, params=IDEAL, dt=0.002)

    def energy_and_momentum(st):
        w = st.omega[0]
        return 0.5 * np.sum(j * w * w), np.linalg.norm(j * w)

    e0, h0 = energy_and_momentum(s0)
    e, h = energy_and_momentum(s)
    assert e == pytest.approx(e0, rel=1e-6) and h == pytest.approx(h0, rel=1e-6)
    assert not np.allclose(s.omega, s0.omega)  # it did precess (J is not spherical)


def test_actuator_limits_clip_commands() -> None:
    s0 = VehicleState.hover(IDEAL, np.zeros((1, 3)))
    tmax = np.array(IDEAL.max_torque)
    big = fly(s0, np.array([1e5]), np.array([[1e4, -1e4, 1e4]]), 0.2, params=IDEAL)
    lim = fly(s0, np.array([IDEAL.max_thrust]), (tmax * [1, -1, 1])[None], 0.2, params=IDEAL)
    assert np.allclose(big.x, lim.x)
    assert big.thrust_cmd[0] == IDEAL.max_thrust
    neg = fly(s0, np.array([-500.0]), np.zeros((1, 3)), 0.5, params=VACUUM)
    assert neg.p[0, 2] == pytest.approx(-0.5 * GRAVITY * 0.25, rel=1e-6)  # thrust ≥ 0


def test_motor_lag_is_first_order() -> None:
    s0 = VehicleState.hover(P, np.zeros((1, 3)))
    t0 = s0.thrust[0]
    s = fly(s0, np.array([t0 + 100.0]), np.zeros((1, 3)), 0.032)  # 8 steps of 4 ms
    assert s.thrust[0] - t0 == pytest.approx(100.0 * (1 - np.exp(-0.032 / P.motor_tau)), rel=1e-4)


def test_pump_drains_tank_to_empty_and_mass_falls() -> None:
    params = replace(IDEAL, pump_flow_lpm=60.0)  # 1 L/s
    s0 = VehicleState.hover(params, np.zeros((2, 3)))
    s = s0
    m0 = params.mass(s0.tank_l)
    for _ in range(1000):  # 4 s, pump on for drone 0 only
        s = step(
            s,
            params.mass(s.tank_l) * GRAVITY,
            np.zeros((2, 3)),
            0.004,
            params,
            Environment.calm(2),
            np.array([True, False]),
        )
    assert s.tank_l[0] == pytest.approx(params.tank_capacity_l - 4.0, abs=1e-9)
    assert s.tank_l[1] == params.tank_capacity_l
    for _ in range(5000):  # 20 s more: the tank empties and stays empty
        s = step(
            s,
            params.mass(s.tank_l) * GRAVITY,
            np.zeros((2, 3)),
            0.004,
            params,
            Environment.calm(2),
            True,
        )
    assert s.tank_l[0] == 0.0
    assert params.mass(s.tank_l)[0] == pytest.approx(params.dry_mass)
    assert params.mass(s.tank_l)[0] / m0[0] == pytest.approx(20.0 / 30.0)


def test_battery_drains_with_power_and_empty_battery_stops_the_motors() -> None:
    params = replace(IDEAL, battery_wh=1.0)
    s0 = VehicleState.hover(params, np.zeros((1, 3)))
    hover = params.full_mass * GRAVITY
    p_w = rotor_power(np.array([hover]), params)[0]
    assert 2500.0 < p_w < 6000.0  # a 30 kg agricultural quad hovers on a few kW
    s = s0
    t = 0.0
    while s.battery_wh[0] > 0.0:
        s = step(s, np.array([hover]), np.zeros((1, 3)), 0.004, params, Environment.calm(1))
        t += 0.004
    assert t == pytest.approx(3600.0 / p_w, rel=0.01)
    z0 = s.p[0, 2]
    s = fly(s, np.array([hover]), np.zeros((1, 3)), 1.0, params=params)
    assert s.p[0, 2] < z0 - 4.0  # motors off: falling


def test_wind_drags_a_hovering_drone_downwind_and_mass_offset_is_felt() -> None:
    s0 = VehicleState.hover(IDEAL, np.zeros((1, 3)))
    env = Environment(np.array([[5.0, 0.0, 0.0]]), np.zeros((1, 3)), np.zeros(1))
    hover = IDEAL.full_mass * GRAVITY
    s = fly(s0, np.array([hover]), np.zeros((1, 3)), 1.0, params=IDEAL, env=env)
    drag = 0.5 * 1.225 * IDEAL.drag_area[0] * 25.0 / IDEAL.full_mass
    assert s.v[0, 0] == pytest.approx(drag * 1.0, rel=0.05)
    heavy = Environment(np.zeros((1, 3)), np.zeros((1, 3)), np.array([3.0]))
    s = fly(s0, np.array([hover]), np.zeros((1, 3)), 1.0, params=VACUUM, env=heavy)
    assert s.v[0, 2] == pytest.approx(-GRAVITY * 3.0 / 33.0, rel=1e-6)


def test_inertia_error_builds_the_true_plant() -> None:
    true = P.with_inertia_error((0.1, -0.2, 0.0))
    assert true.inertia == pytest.approx((2.2, 1.6, 3.5))
    assert P.inertia == (2.0, 2.0, 3.5)
