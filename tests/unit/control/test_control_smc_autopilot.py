"""The ``autopilot`` SMC preset: per-axis motion gains, and the service's smc mode flown
through gcs.sim's PX4 cascade (SET_ATTITUDE_TARGET's path: PX4's attitude and rate loops).

The motion loop runs at the service's 20 Hz on telemetry at GLOBAL_POSITION_INT's 20 Hz, 10 ms
late, as the service flies it; the reference is a lane's start, 0 → 5 m/s at 1.3 m/s² as the
planner accelerates, then 5 m/s.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.control.frames import quat_ned_frd_from_euler_enu, rotation_from_quat
from gcs.control.model import VehicleParams
from gcs.control.smc import SMCController, SMCGains, motion_law
from gcs.sim.physics import FleetPhysics

ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_FROM_FRD = np.diag([1.0, -1.0, -1.0])
DT = 0.004  # gcs.sim's physics step
ACCEL, SPEED, HEIGHT = 1.3, 5.0, 3.0


def lane_start(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration along +x at t [s]."""
    t_ramp = SPEED / ACCEL
    if t < t_ramp:
        x, v, a = 0.5 * ACCEL * t * t, ACCEL * t, ACCEL
    else:
        x, v, a = 0.5 * ACCEL * t_ramp**2 + SPEED * (t - t_ramp), SPEED, 0.0
    return np.array([x, 0.0, HEIGHT]), np.array([v, 0.0, 0.0]), np.array([a, 0.0, 0.0])


def fly_lane(gains: SMCGains, duration: float = 12.0) -> tuple[float, float]:
    """(max position error [m] after the first 2 s, max tilt [deg]) of the SMC through the
    simulated PX4 cascade."""
    params = VehicleParams()
    phys = FleetPhysics(1, params, dt=DT)
    armed = np.array([True])
    phys.state.x[0, 2] = HEIGHT
    phys.pinned[:] = False
    phys.landed[:] = False
    phys.set_traj(0, pos=np.array([0.0, 0.0, HEIGHT]), yaw=0.0)
    for _ in range(int(6.0 / DT)):  # settle in position control
        phys.step(armed)
    ctrl = SMCController(params, gains, True)
    seen: list[tuple[float, np.ndarray, np.ndarray]] = []
    t, next_control, next_telemetry = 0.0, 0.0, 0.0
    errors, tilts = [], []
    while t < duration:
        if t >= next_telemetry:  # GLOBAL_POSITION_INT at 20 Hz
            seen.append((t, phys.est_p[0].copy(), phys.est_v[0].copy()))
            next_telemetry += 0.05
        if t >= next_control:  # the service's stream at 20 Hz, on what arrived 10 ms late
            arrived = [s for s in seen[-3:] if s[0] + 0.01 <= t]
            if arrived:
                _, p, v = arrived[-1]
                p_d, v_d, _ = lane_start(t)
                a_d = lane_start(t + gains.preview)[2]
                out = ctrl.motion(
                    p[None], v[None], p_d[None], v_d[None], a_d[None], np.zeros(1),
                    np.array([params.tank_capacity_l]), dt=0.05,
                )  # fmt: skip
                q = quat_ned_frd_from_euler_enu(out.command.att)[0]
                rot = ENU_FROM_NED @ rotation_from_quat(q) @ FLU_FROM_FRD
                phys.set_attitude(0, rot, float(out.command.thrust[0] / params.max_thrust))
            next_control += 0.05
        phys.step(armed)
        t += DT
        if t > 2.0:
            errors.append(float(np.linalg.norm(phys.p[0] - lane_start(t)[0])))
        tilts.append(float(np.hypot(phys.att[0, 0], phys.att[0, 1])))
    return max(errors), float(np.degrees(max(tilts)))


def test_autopilot_preset_flies_a_lane_through_px4s_attitude_loop() -> None:
    """Behind the simulated 25 kg sprayer's attitude lag the tuned preset's horizontal loop
    limit-cycles (it rocked ±35° and the guard held the paper field); the autopilot preset
    tracks the lane's start."""
    err, tilt = fly_lane(SMCGains.autopilot())
    assert err < 0.3, f"autopilot preset strays {err:.2f} m"
    # 1.3 m/s² needs 7.6° of lean; a limit cycle swings far past it
    assert tilt < 20.0, f"autopilot preset tilts {tilt:.0f}°"
    err_tuned, tilt_tuned = fly_lane(SMCGains.tuned())
    assert tilt_tuned > 30.0 and err_tuned > 2.0 * err, (err_tuned, tilt_tuned)


def test_motion_gains_per_axis_act_per_axis() -> None:
    """Per-axis gains: an error on one axis gets that axis's gain, as the scalar law with it."""
    t = SMCGains.tuned()
    mixed = replace(
        t, c1=(0.75, 0.75, 2.0), k1=(0.75, 0.75, 2.0), k2=(1.0, 1.0, 2.0),
        layer_gain1=(2.0, 2.0, 4.0), ki1=(0.0, 0.0, 4.0),
    )  # fmt: skip
    horizontal = replace(t, c1=0.75, k1=0.75, k2=1.0, layer_gain1=2.0, ki1=0.0)
    zero = np.zeros((1, 3))
    for axis, scalar in ((0, horizontal), (1, horizontal), (2, t)):
        e = np.zeros((1, 3))
        e[0, axis] = 0.2
        de = np.zeros((1, 3))
        de[0, axis] = -0.1
        u_mixed, s_mixed, _ = motion_law(e, de, zero, zero, zero, mixed, np.zeros((1, 3)))
        u_scalar, s_scalar, _ = motion_law(e, de, zero, zero, zero, scalar, np.zeros((1, 3)))
        assert u_mixed[0, axis] == pytest.approx(u_scalar[0, axis])
        assert s_mixed[0, axis] == pytest.approx(s_scalar[0, axis])
    assert mixed.integrates and not horizontal.integrates
    assert SMCGains.preset("autopilot") == SMCGains.autopilot()


def test_the_smc_preset_is_a_setting_that_reaches_the_mission(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """GCS_SMC_GAINS picks the preset the runtime builds its controllers from; a name that is
    no preset is refused, naming the choices."""
    from pydantic import ValidationError

    from gcs.config import Settings
    from gcs.mission.service import MissionService

    monkeypatch.setenv("GCS_SMC_GAINS", "autopilot")
    service = MissionService(Settings(vehicles=[]), store=None)  # type: ignore[arg-type]
    assert service.mission_config({}).smc_gains == "autopilot"
    explicit = MissionService(Settings(vehicles=[], smc_gains="tuned"), None)  # type: ignore[arg-type]
    assert explicit.mission_config({}).smc_gains == "tuned"
    monkeypatch.setenv("GCS_SMC_GAINS", "fast")
    with pytest.raises(ValidationError, match="autopilot"):
        Settings(vehicles=[])
