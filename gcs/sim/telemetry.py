"""Telemetry messages of a simulated PX4, built from the physics and the autopilot's state.

Frames and units at the MAVLink edge: positions and velocities NED (LOCAL_POSITION_NED about the
vehicle's own EKF origin), attitude as the FRD → NED rotation (``φ, −θ, π/2 − ψ`` from the
model's ENU/FLU Euler angles), angles in radians except where MAVLink says degrees/centidegrees,
GLOBAL_POSITION_INT in degE7 / mm / cm/s, altitudes AMSL with relative_alt above home.

What each message carries where PX4 differs in detail:

- GLOBAL_POSITION_INT / LOCAL_POSITION_NED / HOME_POSITION: only while the position is valid
  (PX4 stops them too).
- GPS_RAW_INT: the estimate's error plus white noise (σ = ``NoiseConfig.gps_sigma``), fix 3 with
  16 satellites, fix 1 (no fix) during a GPS-loss fault.
- SYS_STATUS health: a component is healthy unless ``Autopilot.health_failures`` names it, and
  PREARM_CHECK unless ``Autopilot.prearm_failure`` refuses: the checks arming itself uses, so
  the GPS bit turns healthy (MAVSDK's "global position OK") when arming would accept, not at
  the first fix.
- BATTERY_STATUS: the pack voltage in ``voltages[0]`` (mV, cells unknown: PX4's convention when
  it does not measure cells), 14S from a linear 3.5–4.2 V/cell curve on the model's energy.
- HIGHRES_IMU: specific force from the last physics step, gyro exact, the magnetic field a
  fixed NED vector rotated into the body.
- ODOMETRY: pose in LOCAL_NED, velocity in BODY_FRD (PX4's choice), covariances unknown (NaN).
- The spray tank: NAMED_VALUE_FLOAT ``TANK_L`` (litres left; only with ``--report-tank``, as
  PX4 reports no tank) and ``PUMP`` (flow fraction 0..1),
  at 1 Hz by default (SET_MESSAGE_INTERVAL on id 251 changes both). Why this message: common.xml
  has no tank or fuel-level message in this MAVLink version (FUEL_STATUS is not in it), PX4 has no
  sprayer module, and BATTERY_STATUS with a second instance would be read as a battery by every
  GCS (MAVSDK would report it as one). NAMED_VALUE_FLOAT is the standard carrier for a vendor
  scalar, PX4 itself emits it (``debug_key_value`` → "debug" streams), and pymavlink, MAVSDK's
  MavlinkDirect and QGC's inspector read it without a dialect change. The pump's PWM also shows in
  SERVO_OUTPUT_RAW (servo 4+SPR_PUMP_ACT, or the SPR_PUMP_SRV channel).
- WIND_COV (1 Hz, not in PX4's onboard set): the true wind plus a little noise, as the estimate
  PX4's EKF would give in steady flight.
- ESTIMATOR_STATUS, VIBRATION, SCALED_PRESSURE, DISTANCE_SENSOR (flat ground, 0.1–40 m):
  plausible values.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.control.frames import euler_from_rotation
from gcs.control.model import rotor_power
from gcs.sim.mission import GLOBAL_FRAMES
from gcs.sim.px4 import (
    CAPABILITIES,
    FLIGHT_CUSTOM_VERSION,
    FLIGHT_SW_VERSION,
    MAV,
    MAVLINK_VERSION,
    PUMP_VALUE_NAME,
    TANK_VALUE_NAME,
    NavState,
    base_mode_of,
    custom_mode_of,
)

if TYPE_CHECKING:
    from gcs.sim.autopilot import Autopilot
    from gcs.sim.mission import MissionItem

_MAG_NED = np.array([0.21, 0.015, 0.42])  # gauss, roughly central Europe
N_CELLS = 14


def _ms(ap: Autopilot, now: float) -> int:
    return int(ap.uptime(now) * 1000.0) & 0xFFFFFFFF


def _us(ap: Autopilot, now: float) -> int:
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


def _pack_voltage(ap: Autopilot) -> float:
    frac = max(0.0, min(1.0, ap.battery_fraction()))
    return N_CELLS * (3.5 + 0.7 * frac)


def _current_a(ap: Autopilot) -> float:
    p = ap.phys
    power = (
        float(rotor_power(np.array([p.state.x[ap.i, 12]]), ap.vehicle)[0])
        if ap.armed
        else (ap.vehicle.avionics_w)
    )
    power += p.pump[ap.i] * ap.vehicle.pump_w
    return power / _pack_voltage(ap)


def _landed_state(ap: Autopilot) -> int:
    if ap.phys.landed[ap.i] or not ap.armed:
        return MAV.MAV_LANDED_STATE_ON_GROUND
    if ap.nav_state == NavState.AUTO_TAKEOFF:
        return MAV.MAV_LANDED_STATE_TAKEOFF
    land = ap.nav_state in (NavState.AUTO_LAND, NavState.DESCEND) or (
        ap.nav_state == NavState.AUTO_RTL and ap.nav.phase == "land"
    )
    return MAV.MAV_LANDED_STATE_LANDING if land else MAV.MAV_LANDED_STATE_IN_AIR


# -- builders -------------------------------------------------------------------------------------


def heartbeat(ap: Autopilot, now: float) -> Any:
    if not ap.armed:
        status = MAV.MAV_STATE_STANDBY
    elif ap.nav_state == NavState.TERMINATION or ap.phys.crashed[ap.i]:
        status = MAV.MAV_STATE_EMERGENCY
    elif any(f.action > 0 for f in ap.failsafes.values()):
        status = MAV.MAV_STATE_CRITICAL
    else:
        status = MAV.MAV_STATE_ACTIVE
    return ap.mav.heartbeat_encode(
        MAV.MAV_TYPE_QUADROTOR,
        MAV.MAV_AUTOPILOT_PX4,
        base_mode_of(ap.nav_state, ap.armed),
        custom_mode_of(ap.nav_state),
        status,
        MAVLINK_VERSION,
    )


def sys_status(ap: Autopilot, now: float) -> Any:
    S = MAV
    present = (
        S.MAV_SYS_STATUS_SENSOR_3D_GYRO
        | S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | S.MAV_SYS_STATUS_SENSOR_3D_MAG
        | S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | S.MAV_SYS_STATUS_SENSOR_GPS
        | S.MAV_SYS_STATUS_SENSOR_LASER_POSITION
        | S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | S.MAV_SYS_STATUS_AHRS
        | S.MAV_SYS_STATUS_LOGGING
        | S.MAV_SYS_STATUS_SENSOR_BATTERY
        | S.MAV_SYS_STATUS_PREARM_CHECK
    )
    if ap.fence is not None and not ap.fence.empty:
        present |= S.MAV_SYS_STATUS_GEOFENCE
    enabled = present
    health = present
    # the same checks that gate arming (Autopilot.health_failures / prearm_failure)
    for bit in ap.health_failures(now):
        health &= ~bit
    if ap.prearm_failure(now) is not None:
        health &= ~S.MAV_SYS_STATUS_PREARM_CHECK
    total = ap.rx_packets + ap.rx_errors
    drop = int(10000 * ap.rx_errors / total) if total else 0
    return ap.mav.sys_status_encode(
        present,
        enabled,
        health,
        250,
        int(_pack_voltage(ap) * 1000),
        int(_current_a(ap) * 100),
        round(ap.battery_fraction() * 100),
        drop,
        min(ap.rx_errors, 65535),
        0,
        0,
        0,
        0,
    )


def battery_status(ap: Autopilot, now: float) -> Any:
    frac = ap.battery_fraction()
    used_wh = ap.vehicle.battery_wh - float(ap.phys.battery_wh[ap.i])
    charge = {
        0: MAV.MAV_BATTERY_CHARGE_STATE_OK,
        1: MAV.MAV_BATTERY_CHARGE_STATE_LOW,
        2: MAV.MAV_BATTERY_CHARGE_STATE_CRITICAL,
        3: MAV.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
    }[ap.battery_warning]
    current = _current_a(ap)
    remaining_s = int(
        float(ap.phys.battery_wh[ap.i]) / max(current * _pack_voltage(ap), 1.0) * 3600.0
    )
    volts = [int(_pack_voltage(ap) * 1000)] + [65535] * 9
    return ap.mav.battery_status_encode(
        0,
        MAV.MAV_BATTERY_FUNCTION_ALL,
        MAV.MAV_BATTERY_TYPE_LIPO,
        32767,
        volts,
        int(current * 100),
        int(used_wh / (N_CELLS * 3.7) * 1000),
        int(used_wh * 36.0),
        round(frac * 100),
        remaining_s,
        charge,
        [0, 0, 0, 0],
        0,
        0,
    )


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
            _us(ap, now),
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
        _us(ap, now),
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
        _ms(ap, now),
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
        _ms(ap, now), float(p[1]), float(p[0]), -float(p[2]), vn, ve, vd
    )


def attitude(ap: Autopilot, now: float) -> Any:
    r, p, y = _euler_ned(ap)
    wr, wp, wy = _rates_frd(ap)
    return ap.mav.attitude_encode(_ms(ap, now), r, p, y, wr, wp, wy)


def attitude_quaternion(ap: Autopilot, now: float) -> Any:
    q = quat_from_euler(*_euler_ned(ap))
    wr, wp, wy = _rates_frd(ap)
    return ap.mav.attitude_quaternion_encode(_ms(ap, now), *q, wr, wp, wy, [0.0, 0.0, 0.0, 0.0])


def altitude(ap: Autopilot, now: float) -> Any:
    z = float(ap.phys.est_p[ap.i, 2])
    amsl = ap.origin_alt + z
    h = max(float(ap.phys.p[ap.i, 2]), 0.0)
    return ap.mav.altitude_encode(
        _us(ap, now), amsl, amsl, z, z - float(ap.home_enu[2]), ap.origin_alt, h
    )


def vfr_hud(ap: Autopilot, now: float) -> Any:
    v = ap.phys.v[ap.i]
    air = float(np.linalg.norm(v - ap.phys.wind()[ap.i]))
    gs = math.hypot(float(v[0]), float(v[1]))
    _, _, alt = ap.est_global()
    heading = round(math.degrees(_euler_ned(ap)[2]) % 360.0) % 360
    throttle = round(float(ap.phys.thrust_norm[ap.i]) * 100)
    return ap.mav.vfr_hud_encode(air, gs, heading, throttle, alt, float(ap.phys.est_v[ap.i, 2]))


def extended_sys_state(ap: Autopilot, now: float) -> Any:
    return ap.mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, _landed_state(ap))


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
        _us(ap, now),
    )


def gps_global_origin(ap: Autopilot, now: float) -> Any:
    if not ap.position_valid:
        return None
    return ap.mav.gps_global_origin_encode(
        round(ap.frame.lat0 * 1e7),
        round(ap.frame.lon0 * 1e7),
        round(ap.origin_alt * 1000),
        _us(ap, now),
    )


def mission_current(ap: Autopilot, now: float) -> Any:
    items = ap.missions.plans[0]
    if not items:
        state = MAV.MISSION_STATE_NO_MISSION
    elif ap.mission_finished:
        state = MAV.MISSION_STATE_COMPLETE
    elif ap.nav_state == NavState.AUTO_MISSION:
        state = MAV.MISSION_STATE_ACTIVE
    elif ap.mission_started:
        state = MAV.MISSION_STATE_PAUSED
    else:
        state = MAV.MISSION_STATE_NOT_STARTED
    mode = 1 if ap.nav_state == NavState.AUTO_MISSION else 0
    return ap.mav.mission_current_encode(ap.mission_current, len(items), state, mode)


def mission_item(ap: Autopilot, it: MissionItem, dst: tuple[int, int], as_int: bool) -> Any:
    if as_int:
        return ap.mav.mission_item_int_encode(
            dst[0],
            dst[1],
            it.seq,
            it.frame,
            it.command,
            it.current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            it.mission_type,
        )
    scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1e-4  # degrees, or local metres
    return ap.mav.mission_item_encode(
        dst[0],
        dst[1],
        it.seq,
        it.frame,
        it.command,
        it.current,
        it.autocontinue,
        it.param1,
        it.param2,
        it.param3,
        it.param4,
        it.x * scale,
        it.y * scale,
        it.z,
        it.mission_type,
    )


def autopilot_version(ap: Autopilot, now: float) -> Any:
    return ap.mav.autopilot_version_encode(
        CAPABILITIES,
        FLIGHT_SW_VERSION,
        FLIGHT_SW_VERSION,
        0,
        0,
        list(FLIGHT_CUSTOM_VERSION),
        [0] * 8,
        [0] * 8,
        0,
        0,
        0x53494D0000000000 | (ap.instance << 8) | (ap.sys_id & 0xFF),
        [0] * 18,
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
        _us(ap, now),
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
        _us(ap, now),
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
        _ms(ap, now), 0, q, 0.0, 0.0, 0.0, float(ap.phys.thrust_norm[ap.i])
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
        _ms(ap, now), MAV.MAV_FRAME_LOCAL_NED, mask, *ned(pos), *ned(vel), *ned(acc), yaw, 0.0
    )


def servo_output_raw(ap: Autopilot, now: float) -> Any:
    out = list(ap.servo_pwm)
    quarter = ap.vehicle.max_thrust / 4.0
    for k in range(4):
        out[k] = (
            int(1000 + 1000 * float(ap.phys.motor_thrust[ap.i, k]) / quarter) if ap.armed else 900
        )
    for k, v in enumerate(ap.actuators):
        if math.isfinite(v):
            out[4 + k] = int(1500 + 500 * v)
    pump_srv = ap.params.int("SPR_PUMP_SRV")
    if 1 <= pump_srv <= 16 and pump_srv > 4:
        lo, hi = ap.params["SPR_PWM_MIN"], ap.params["SPR_PWM_MAX"]
        out[pump_srv - 1] = int(lo + (hi - lo) * float(ap.phys.pump[ap.i]))
    out = [max(0, min(65535, int(v))) for v in out]
    return ap.mav.servo_output_raw_encode(_us(ap, now) & 0xFFFFFFFF, 0, *out)


def system_time(ap: Autopilot, now: float) -> Any:
    return ap.mav.system_time_encode(int((ap.wall_epoch + now) * 1e6), _ms(ap, now))


def timesync(ap: Autopilot, now: float) -> Any:
    return ap.mav.timesync_encode(0, int(ap.uptime(now) * 1e9))


def ping(ap: Autopilot, now: float) -> Any:
    ap.ping_seq = (ap.ping_seq + 1) & 0xFFFFFFFF
    return ap.mav.ping_encode(_us(ap, now), ap.ping_seq, 0, 0)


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
        _us(ap, now),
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
    return ap.mav.scaled_pressure_encode(_ms(ap, now), press, 0.0, 2500, 0)


def vibration(ap: Autopilot, now: float) -> Any:
    k = 0.02 if ap.armed else 0.001
    return ap.mav.vibration_encode(_us(ap, now), k, k, k, 0, 0, 0)


def distance_sensor(ap: Autopilot, now: float) -> Any:
    p = ap.phys
    h = max(float(p.p[ap.i, 2]), 0.0)
    tilt = math.cos(float(p.att[ap.i, 0])) * math.cos(float(p.att[ap.i, 1]))
    d = h / max(tilt, 0.1) + 0.1
    cm = int(d * 100) if d <= 40.0 else 4001
    return ap.mav.distance_sensor_encode(
        _ms(ap, now),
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
        _us(ap, now), float(w[1]), float(w[0]), -float(w[2]), 0.05, 0.05, alt, 0.3, 0.3
    )


def tank_values(ap: Autopilot, now: float) -> list[Any]:
    """The sprayer's NAMED_VALUE_FLOATs: "PUMP", and "TANK_L" first only with
    ``Autopilot.report_tank`` (PX4 reports no tank: the ground station estimates it)."""
    ms = _ms(ap, now)
    pump = ap.mav.named_value_float_encode(ms, PUMP_VALUE_NAME.encode(), float(ap.phys.pump[ap.i]))
    if not ap.report_tank:
        return [pump]
    tank = float(ap.phys.tank_l[ap.i])
    return [ap.mav.named_value_float_encode(ms, TANK_VALUE_NAME.encode(), tank), pump]


def _tank_first(ap: Autopilot, now: float) -> Any:
    return tank_values(ap, now)[0]


BUILDERS: dict[int, Callable[[Autopilot, float], Any]] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    MAV.MAVLINK_MSG_ID_ATTITUDE: attitude,
    MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    MAV.MAVLINK_MSG_ID_ALTITUDE: altitude,
    MAV.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    MAV.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    MAV.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
    MAV.MAVLINK_MSG_ID_ODOMETRY: odometry,
    MAV.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    MAV.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    MAV.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    MAV.MAVLINK_MSG_ID_TIMESYNC: timesync,
    MAV.MAVLINK_MSG_ID_PING: ping,
    MAV.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status,
    MAV.MAVLINK_MSG_ID_SCALED_PRESSURE: scaled_pressure,
    MAV.MAVLINK_MSG_ID_VIBRATION: vibration,
    MAV.MAVLINK_MSG_ID_DISTANCE_SENSOR: distance_sensor,
    MAV.MAVLINK_MSG_ID_WIND_COV: wind_cov,
    MAV.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: _tank_first,
    MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: gps_global_origin,
}
