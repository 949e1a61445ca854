"""Telemetry of where a simulated PX4 is and what its sensors read: position, attitude, GPS, IMU.

Built from the physics (the estimate the controllers see, :mod:`gcs.sim.physics`); the
vehicle's own state (heartbeat, health, battery, mission, tank) is :mod:`gcs.sim.telemetry`.

Frames and units at the MAVLink edge: positions and velocities NED (LOCAL_POSITION_NED about the
vehicle's own EKF origin), attitude as the FRD → NED rotation (``φ, −θ, π/2 − ψ`` from the
model's ENU/FLU Euler angles), angles in radians except where MAVLink says degrees/centidegrees,
GLOBAL_POSITION_INT in degE7 / mm / cm/s, altitudes AMSL with relative_alt above home.

What each message carries where PX4 differs in detail:

- GLOBAL_POSITION_INT / LOCAL_POSITION_NED / HOME_POSITION: only while the position is valid
  (PX4 stops them too).
- GPS_RAW_INT: the estimate's error plus white noise (σ = ``NoiseConfig.gps_sigma``), fix 3 with
  16 satellites, fix 1 (no fix) during a GPS-loss fault.
- HIGHRES_IMU: specific force from the last physics step, gyro exact, the magnetic field a
  fixed NED vector rotated into the body.
- ODOMETRY: pose in LOCAL_NED, velocity in BODY_FRD (PX4's choice), covariances unknown (NaN).
- WIND_COV (1 Hz, not in PX4's onboard set): the true wind plus a little noise, as the estimate
  PX4's EKF would give in steady flight.
- ESTIMATOR_STATUS, VIBRATION, SCALED_PRESSURE, DISTANCE_SENSOR (flat ground, 0.1–40 m):
  plausible values.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.control.frames import euler_from_rotation
from gcs.sim.px4 import MAV

if TYPE_CHECKING:
    from gcs.sim.autopilot import Autopilot

_MAG_NED = np.array([0.21, 0.015, 0.42])  # gauss, roughly central Europe


def time_boot_ms(ap: Autopilot, now: float) -> int:
    """Milliseconds since boot, as MAVLink's ``time_boot_ms`` (wraps at 2³²)."""
    return int(ap.uptime(now) * 1000.0) & 0xFFFFFFFF


def time_usec(ap: Autopilot, now: float) -> int:
    """Microseconds since boot, as MAVLink's ``time_usec``."""
    return int(ap.uptime(now) * 1e6)


def _euler_ned(ap: Autopilot) -> tuple[float, float, float]:
    phi, theta, psi = (float(v) for v in ap.phys.att[ap.i])
    yaw = (math.pi / 2 - psi + math.pi) % (2 * math.pi) - math.pi
    return phi, -theta, yaw


def _rates_frd(ap: Autopilot) -> tuple[float, float, float]:
    p, q, r = (float(v) for v in ap.phys.omega[ap.i])
    return p, -q, -r


def quat_from_euler(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX Euler → (w, x, y, z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def _rot_enu_flu(ap: Autopilot) -> np.ndarray:
    phi, theta, psi = (float(v) for v in ap.phys.att[ap.i])
    cf, sf, ct, st, cp, sp = (
        math.cos(phi),
        math.sin(phi),
        math.cos(theta),
        math.sin(theta),
        math.cos(psi),
        math.sin(psi),
    )
    return np.array(
        [
            [cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf],
            [sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf],
            [-st, ct * sf, ct * cf],
        ]
    )


def _vel_ned(ap: Autopilot) -> tuple[float, float, float]:
    v = ap.phys.est_v[ap.i]
    return float(v[1]), float(v[0]), -float(v[2])


def _heading_cdeg(ap: Autopilot) -> int:
    yaw = _euler_ned(ap)[2]
    return round(math.degrees(yaw) % 360.0 * 100.0) % 36000


def gps_raw_int(ap: Autopilot, now: float) -> Any:
    fix = ap.gps_fix(now)
    p = ap.phys.est_p[ap.i] + (
        ap.rng.standard_normal(3) * ap.phys.noise.gps_sigma * np.array([1.0, 1.0, 1.5])
        if fix
        else 0.0
    )
    lon, lat = ap.frame.to_lonlat(float(p[0]), float(p[1]))
    v = ap.phys.v[ap.i]
    gs = math.hypot(float(v[0]), float(v[1]))
    cog = round(math.degrees(math.atan2(float(v[0]), float(v[1]))) % 360.0 * 100) % 36000
    alt_mm = int((ap.origin_alt + float(p[2])) * 1000)
    if not fix:
        return ap.mav.gps_raw_int_encode(
            time_usec(ap, now),
            MAV.GPS_FIX_TYPE_NO_FIX,
            0,
            0,
            0,
            65535,
            65535,
            65535,
            65535,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
        )
    return ap.mav.gps_raw_int_encode(
        time_usec(ap, now),
        MAV.GPS_FIX_TYPE_3D_FIX,
        round(float(lat) * 1e7),
        round(float(lon) * 1e7),
        alt_mm,
        70,
        100,
        int(gs * 100),
        cog if gs > 0.3 else 65535,
        16,
        alt_mm + 47000,
        int(max(ap.phys.noise.gps_sigma, 0.05) * 1000 * 2),
        int(max(ap.phys.noise.gps_sigma, 0.05) * 1000 * 3),
        150,
        0,
        0,
    )


def global_position_int(ap: Autopilot, now: float) -> Any:
    if not ap.position_valid:
        return None
    lat, lon, alt = ap.est_global()
    vn, ve, vd = _vel_ned(ap)
    rel = float(ap.phys.est_p[ap.i, 2] - ap.home_enu[2])
    return ap.mav.global_position_int_encode(
        time_boot_ms(ap, now),
        round(lat * 1e7),
        round(lon * 1e7),
        round(alt * 1000),
        round(rel * 1000),
        round(vn * 100),
        round(ve * 100),
        round(vd * 100),
        _heading_cdeg(ap),
    )


def local_position_ned(ap: Autopilot, now: float) -> Any:
    if not ap.position_valid:
        return None
    p = ap.phys.est_p[ap.i]
    vn, ve, vd = _vel_ned(ap)
    return ap.mav.local_position_ned_encode(
        time_boot_ms(ap, now), float(p[1]), float(p[0]), -float(p[2]), vn, ve, vd
    )


def attitude(ap: Autopilot, now: float) -> Any:
    r, p, y = _euler_ned(ap)
    wr, wp, wy = _rates_frd(ap)
    return ap.mav.attitude_encode(time_boot_ms(ap, now), r, p, y, wr, wp, wy)


def attitude_quaternion(ap: Autopilot, now: float) -> Any:
    q = quat_from_euler(*_euler_ned(ap))
    wr, wp, wy = _rates_frd(ap)
    return ap.mav.attitude_quaternion_encode(
        time_boot_ms(ap, now), *q, wr, wp, wy, [0.0, 0.0, 0.0, 0.0]
    )


def altitude(ap: Autopilot, now: float) -> Any:
    z = float(ap.phys.est_p[ap.i, 2])
    amsl = ap.origin_alt + z
    h = max(float(ap.phys.p[ap.i, 2]), 0.0)
    return ap.mav.altitude_encode(
        time_usec(ap, now), amsl, amsl, z, z - float(ap.home_enu[2]), ap.origin_alt, h
    )


def vfr_hud(ap: Autopilot, now: float) -> Any:
    v = ap.phys.v[ap.i]
    air = float(np.linalg.norm(v - ap.phys.wind()[ap.i]))
    gs = math.hypot(float(v[0]), float(v[1]))
    _, _, alt = ap.est_global()
    heading = round(math.degrees(_euler_ned(ap)[2]) % 360.0) % 360
    throttle = round(float(ap.phys.thrust_norm[ap.i]) * 100)
    return ap.mav.vfr_hud_encode(air, gs, heading, throttle, alt, float(ap.phys.est_v[ap.i, 2]))


def home_position(ap: Autopilot, now: float) -> Any:
    if not ap.home_set:
        return None
    h = ap.home_enu
    lon, lat = ap.frame.to_lonlat(float(h[0]), float(h[1]))
    yaw_ned = (math.pi / 2 - ap.home_yaw + math.pi) % (2 * math.pi) - math.pi
    return ap.mav.home_position_encode(
        round(float(lat) * 1e7),
        round(float(lon) * 1e7),
        round((ap.origin_alt + float(h[2])) * 1000),
        float(h[1]),
        float(h[0]),
        -float(h[2]),
        quat_from_euler(0.0, 0.0, yaw_ned),
        0.0,
        0.0,
        0.0,
        time_usec(ap, now),
    )


def gps_global_origin(ap: Autopilot, now: float) -> Any:
    if not ap.position_valid:
        return None
    return ap.mav.gps_global_origin_encode(
        round(ap.frame.lat0 * 1e7),
        round(ap.frame.lon0 * 1e7),
        round(ap.origin_alt * 1000),
        time_usec(ap, now),
    )


def highres_imu(ap: Autopilot, now: float) -> Any:
    r = _rot_enu_flu(ap)
    f_enu = ap.phys.accel[ap.i] + np.array([0.0, 0.0, 9.80665])
    f_flu = r.T @ f_enu
    wr, wp, wy = _rates_frd(ap)
    r_ned_frd = (
        np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        @ r
        @ np.diag([1.0, -1.0, -1.0])
    )
    mag = r_ned_frd.T @ _MAG_NED
    alt = ap.origin_alt + float(ap.phys.est_p[ap.i, 2])
    press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
    return ap.mav.highres_imu_encode(
        time_usec(ap, now),
        float(f_flu[0]),
        -float(f_flu[1]),
        -float(f_flu[2]),
        wr,
        wp,
        wy,
        float(mag[0]),
        float(mag[1]),
        float(mag[2]),
        press,
        0.0,
        alt,
        25.0,
        0x1FFF,
        0,
    )


def odometry(ap: Autopilot, now: float) -> Any:
    if not ap.position_valid:
        return None
    p = ap.phys.est_p[ap.i]
    q = quat_from_euler(*_euler_ned(ap))
    r = _rot_enu_flu(ap)
    v_flu = r.T @ ap.phys.est_v[ap.i]
    wr, wp, wy = _rates_frd(ap)
    nan21 = [float("nan")] + [0.0] * 20
    return ap.mav.odometry_encode(
        time_usec(ap, now),
        MAV.MAV_FRAME_LOCAL_NED,
        MAV.MAV_FRAME_BODY_FRD,
        float(p[1]),
        float(p[0]),
        -float(p[2]),
        q,
        float(v_flu[0]),
        -float(v_flu[1]),
        -float(v_flu[2]),
        wr,
        wp,
        wy,
        nan21,
        nan21,
        0,
        MAV.MAV_ESTIMATOR_TYPE_AUTOPILOT,
        100,
    )


def attitude_target(ap: Autopilot, now: float) -> Any:
    att_d = euler_from_rotation(ap.phys.rot_d[ap.i])
    yaw = (math.pi / 2 - float(att_d[2]) + math.pi) % (2 * math.pi) - math.pi
    q = quat_from_euler(float(att_d[0]), -float(att_d[1]), yaw)
    return ap.mav.attitude_target_encode(
        time_boot_ms(ap, now), 0, q, 0.0, 0.0, 0.0, float(ap.phys.thrust_norm[ap.i])
    )


def position_target_local_ned(ap: Autopilot, now: float) -> Any:
    ph = ap.phys
    i = ap.i
    pos, vel, acc = ph.sp_pos[i], ph.sp_vel[i], ph.sp_acc[i]
    mask = 0
    for k, arr in enumerate((pos, vel, acc)):
        for j in range(3):
            if not math.isfinite(float(arr[j])):
                mask |= 1 << (3 * k + j)

    def ned(a: np.ndarray) -> tuple[float, float, float]:
        return (
            float(np.nan_to_num(a[1])),
            float(np.nan_to_num(a[0])),
            -float(np.nan_to_num(a[2])),
        )

    yaw = (math.pi / 2 - float(ph.yaw_hold[i]) + math.pi) % (2 * math.pi) - math.pi
    mask |= MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
    return ap.mav.position_target_local_ned_encode(
        time_boot_ms(ap, now),
        MAV.MAV_FRAME_LOCAL_NED,
        mask,
        *ned(pos),
        *ned(vel),
        *ned(acc),
        yaw,
        0.0,
    )


def estimator_status(ap: Autopilot, now: float) -> Any:
    E = MAV
    flags = E.ESTIMATOR_ATTITUDE | E.ESTIMATOR_VELOCITY_VERT | E.ESTIMATOR_POS_VERT_ABS
    flags |= E.ESTIMATOR_POS_VERT_AGL
    if ap.position_valid:
        flags |= (
            E.ESTIMATOR_VELOCITY_HORIZ
            | E.ESTIMATOR_POS_HORIZ_REL
            | E.ESTIMATOR_POS_HORIZ_ABS
            | E.ESTIMATOR_PRED_POS_HORIZ_REL
            | E.ESTIMATOR_PRED_POS_HORIZ_ABS
        )
    nz = ap.phys.noise
    return ap.mav.estimator_status_encode(
        time_usec(ap, now),
        flags,
        0.1,
        0.1,
        0.1,
        0.05,
        0.0,
        0.0,
        max(nz.pos_bias_h, 0.05),
        max(nz.pos_bias_v, 0.05),
    )


def scaled_pressure(ap: Autopilot, now: float) -> Any:
    alt = ap.origin_alt + float(ap.phys.est_p[ap.i, 2])
    press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
    return ap.mav.scaled_pressure_encode(time_boot_ms(ap, now), press, 0.0, 2500, 0)


def vibration(ap: Autopilot, now: float) -> Any:
    k = 0.02 if ap.armed else 0.001
    return ap.mav.vibration_encode(time_usec(ap, now), k, k, k, 0, 0, 0)


def distance_sensor(ap: Autopilot, now: float) -> Any:
    p = ap.phys
    h = max(float(p.p[ap.i, 2]), 0.0)
    tilt = math.cos(float(p.att[ap.i, 0])) * math.cos(float(p.att[ap.i, 1]))
    d = h / max(tilt, 0.1) + 0.1
    cm = int(d * 100) if d <= 40.0 else 4001
    return ap.mav.distance_sensor_encode(
        time_boot_ms(ap, now),
        10,
        4000,
        cm,
        MAV.MAV_DISTANCE_SENSOR_LASER,
        0,
        MAV.MAV_SENSOR_ROTATION_PITCH_270,
        255,
    )


def wind_cov(ap: Autopilot, now: float) -> Any:
    w = ap.phys.wind()[ap.i] + ap.rng.standard_normal(3) * 0.1
    _, _, alt = ap.est_global()
    return ap.mav.wind_cov_encode(
        time_usec(ap, now), float(w[1]), float(w[0]), -float(w[2]), 0.05, 0.05, alt, 0.3, 0.3
    )
