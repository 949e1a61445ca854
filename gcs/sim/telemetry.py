"""Telemetry of a simulated PX4: its streams, and the messages about the vehicle's own state.

Which message goes out how often (``Streams``: PX4's rates, changed by SET_MESSAGE_INTERVAL)
and the messages built from the autopilot's state: HEARTBEAT, SYS_STATUS, BATTERY_STATUS,
EXTENDED_SYS_STATE, MISSION_CURRENT, mission items, AUTOPILOT_VERSION, SERVO_OUTPUT_RAW, the
clocks and the tank. Position, attitude and sensor messages are :mod:`gcs.sim.sensors`.

What each message carries where PX4 differs in detail:

- SYS_STATUS health: a component is healthy unless ``Autopilot.health_failures`` names it, and
  PREARM_CHECK unless ``Autopilot.prearm_failure`` refuses: the checks arming itself uses, so
  the GPS bit turns healthy (MAVSDK's "global position OK") when arming would accept, not at
  the first fix.
- BATTERY_STATUS: the pack voltage in ``voltages[0]`` (mV, cells unknown: PX4's convention when
  it does not measure cells), 14S from a linear 3.5–4.2 V/cell curve on the model's energy.
- The spray tank: NAMED_VALUE_FLOAT ``TANK_L`` (litres left; only with ``--report-tank``, as
  PX4 reports no tank) and ``PUMP`` (flow fraction 0..1),
  at 1 Hz by default (SET_MESSAGE_INTERVAL on id 251 changes both). Why this message: common.xml
  has no tank or fuel-level message in this MAVLink version (FUEL_STATUS is not in it), PX4 has no
  sprayer module, and BATTERY_STATUS with a second instance would be read as a battery by every
  GCS (MAVSDK would report it as one). NAMED_VALUE_FLOAT is the standard carrier for a vendor
  scalar, PX4 itself emits it (``debug_key_value`` → "debug" streams), and pymavlink, MAVSDK's
  MavlinkDirect and QGC's inspector read it without a dialect change. The pump's PWM also shows in
  SERVO_OUTPUT_RAW (servo 4+SPR_PUMP_ACT, or the SPR_PUMP_SRV channel).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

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
from gcs.sim.sensors import (
    altitude,
    attitude,
    attitude_quaternion,
    attitude_target,
    distance_sensor,
    estimator_status,
    global_position_int,
    gps_global_origin,
    gps_raw_int,
    highres_imu,
    home_position,
    local_position_ned,
    odometry,
    position_target_local_ned,
    scaled_pressure,
    time_boot_ms,
    time_usec,
    vfr_hud,
    vibration,
    wind_cov,
)

if TYPE_CHECKING:
    from gcs.sim.autopilot import Autopilot
    from gcs.sim.mission import MissionItem

N_CELLS = 14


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


def extended_sys_state(ap: Autopilot, now: float) -> Any:
    return ap.mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, _landed_state(ap))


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
    return ap.mav.servo_output_raw_encode(time_usec(ap, now) & 0xFFFFFFFF, 0, *out)


def system_time(ap: Autopilot, now: float) -> Any:
    return ap.mav.system_time_encode(int((ap.wall_epoch + now) * 1e6), time_boot_ms(ap, now))


def timesync(ap: Autopilot, now: float) -> Any:
    return ap.mav.timesync_encode(0, int(ap.uptime(now) * 1e9))


def ping(ap: Autopilot, now: float) -> Any:
    ap.ping_seq = (ap.ping_seq + 1) & 0xFFFFFFFF
    return ap.mav.ping_encode(time_usec(ap, now), ap.ping_seq, 0, 0)


def tank_values(ap: Autopilot, now: float) -> list[Any]:
    """The sprayer's NAMED_VALUE_FLOATs: "PUMP", and "TANK_L" first only with
    ``Autopilot.report_tank`` (PX4 reports no tank: the ground station estimates it)."""
    ms = time_boot_ms(ap, now)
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


class Streams:
    """The telemetry streams of :class:`gcs.sim.autopilot.Autopilot` (mixed into it).

    Each message at its interval (``Autopilot.intervals``: PX4's rates, or the light profile's,
    until SET_MESSAGE_INTERVAL changes one).
    """

    def tick_telemetry(self, now: float) -> None:
        """Send every stream that is due."""
        if now + 1e-9 < self._next_any or not self.booted(now):
            return
        nxt = math.inf
        for mid, interval in self.intervals.items():
            if interval is None:
                continue
            due = self.next_due.get(mid, now)
            if now + 1e-9 >= due:
                due += interval
                if due <= now:
                    due = now + interval
                self.next_due[mid] = due
                if mid == MAV.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT:
                    for msg in tank_values(self, now):
                        self.send(msg)
                else:
                    builder = BUILDERS.get(mid)
                    msg = None if builder is None else builder(self, now)
                    if msg is not None:
                        self.send(msg)
            if due < nxt:
                nxt = due
        self._next_any = nxt
