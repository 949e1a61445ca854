"""PX4's identity on the wire: modes, base-mode flags, capabilities, stream rates, versions.

Everything here is a fact about PX4 v1.16 as observed on SITL (``/work/shared/px4-wire.md``)
or read from its source, kept in one place so the simulator and the tests agree on it.

Modes. PX4 reports ``custom_mode = main << 16 | sub << 24`` in HEARTBEAT. Its internal
navigation states map onto (main, sub) pairs; DESCEND (a land without position) shows as
AUTO/LAND and TERMINATION as MANUAL, as ``get_px4_custom_mode`` does.

Base mode. CUSTOM_MODE_ENABLED always; AUTO | GUIDED | STABILIZE for the auto modes and
offboard (0x1d on the ground in Hold, as observed), MANUAL_INPUT | STABILIZE | GUIDED for
POSCTL; +SAFETY_ARMED (128) while armed.
"""

from __future__ import annotations

from enum import IntEnum

from pymavlink.dialects.v20 import common as mavlink

MAV = mavlink


class NavState(IntEnum):
    """The simulator's navigation states (a subset of PX4's ``vehicle_status.nav_state``)."""

    MANUAL = 0
    ALTCTL = 1
    POSCTL = 2
    AUTO_MISSION = 3
    AUTO_LOITER = 4
    AUTO_RTL = 5
    ACRO = 10
    DESCEND = 12
    TERMINATION = 13
    OFFBOARD = 14
    STAB = 15
    AUTO_TAKEOFF = 17
    AUTO_LAND = 18


MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STAB = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6
SUB_FOLLOW_TARGET, SUB_PRECLAND = 8, 9

_MODE_OF_STATE: dict[NavState, tuple[int, int]] = {
    NavState.MANUAL: (MAIN_MANUAL, 0),
    NavState.ALTCTL: (MAIN_ALTCTL, 0),
    NavState.POSCTL: (MAIN_POSCTL, 0),
    NavState.AUTO_MISSION: (MAIN_AUTO, SUB_MISSION),
    NavState.AUTO_LOITER: (MAIN_AUTO, SUB_LOITER),
    NavState.AUTO_RTL: (MAIN_AUTO, SUB_RTL),
    NavState.ACRO: (MAIN_ACRO, 0),
    NavState.DESCEND: (MAIN_AUTO, SUB_LAND),
    NavState.TERMINATION: (MAIN_MANUAL, 0),
    NavState.OFFBOARD: (MAIN_OFFBOARD, 0),
    NavState.STAB: (MAIN_STAB, 0),
    NavState.AUTO_TAKEOFF: (MAIN_AUTO, SUB_TAKEOFF),
    NavState.AUTO_LAND: (MAIN_AUTO, SUB_LAND),
}

NAV_STATE_NAMES: dict[NavState, str] = {
    NavState.MANUAL: "Manual",
    NavState.ALTCTL: "Altitude",
    NavState.POSCTL: "Position",
    NavState.AUTO_MISSION: "Mission",
    NavState.AUTO_LOITER: "Hold",
    NavState.AUTO_RTL: "Return",
    NavState.ACRO: "Acro",
    NavState.DESCEND: "Descend",
    NavState.TERMINATION: "Termination",
    NavState.OFFBOARD: "Offboard",
    NavState.STAB: "Stabilized",
    NavState.AUTO_TAKEOFF: "Takeoff",
    NavState.AUTO_LAND: "Land",
}

AUTO_STATES = frozenset(
    {
        NavState.AUTO_MISSION,
        NavState.AUTO_LOITER,
        NavState.AUTO_RTL,
        NavState.AUTO_TAKEOFF,
        NavState.AUTO_LAND,
        NavState.DESCEND,
    }
)


def custom_mode_of(state: NavState) -> int:
    """HEARTBEAT custom_mode for a navigation state."""
    main, sub = _MODE_OF_STATE[state]
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """custom_mode → (main, sub)."""
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def state_of_mode(main: int, sub: int) -> NavState | None:
    """A DO_SET_MODE request (custom main/sub) → the navigation state, None if unsupported.

    Main AUTO with sub 0 means AUTO.MISSION, as PX4's commander reads it.
    """
    if main == MAIN_AUTO:
        return {
            0: NavState.AUTO_MISSION,
            SUB_TAKEOFF: NavState.AUTO_TAKEOFF,
            SUB_LOITER: NavState.AUTO_LOITER,
            SUB_MISSION: NavState.AUTO_MISSION,
            SUB_RTL: NavState.AUTO_RTL,
            SUB_LAND: NavState.AUTO_LAND,
        }.get(sub)
    return {
        MAIN_MANUAL: NavState.MANUAL,
        MAIN_ALTCTL: NavState.ALTCTL,
        MAIN_POSCTL: NavState.POSCTL,
        MAIN_ACRO: NavState.ACRO,
        MAIN_OFFBOARD: NavState.OFFBOARD,
        MAIN_STAB: NavState.STAB,
    }.get(main)


_AUTO_FLAGS = (
    MAV.MAV_MODE_FLAG_AUTO_ENABLED
    | MAV.MAV_MODE_FLAG_GUIDED_ENABLED
    | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
)


def base_mode_of(state: NavState, armed: bool) -> int:
    """HEARTBEAT base_mode: 0x1d in Hold on the ground, +128 armed."""
    flags = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if state in AUTO_STATES or state == NavState.OFFBOARD:
        flags |= _AUTO_FLAGS
    elif state == NavState.POSCTL:
        flags |= (
            MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
            | MAV.MAV_MODE_FLAG_GUIDED_ENABLED
        )
    elif state in (NavState.ALTCTL, NavState.STAB, NavState.MANUAL):
        flags |= MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        flags |= MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if armed:
        flags |= MAV.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


# -- identity -------------------------------------------------------------------------------

FLIGHT_SW_VERSION = 0x011000FF  # 1.16.0, release (px4-wire.md)
FLIGHT_CUSTOM_VERSION = bytes.fromhex("5e1a4f0c9b3d7a21")
"""The 8-byte git-hash slot; PX4 puts its commit there, the simulator a fixed made-up one."""
MAVLINK_VERSION = 3
COMPONENT_ID = MAV.MAV_COMP_ID_AUTOPILOT1

CAPABILITIES = (
    MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | MAV.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | MAV.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""PX4's set minus FTP (the simulator has no file server, so it does not claim one) plus
SET_POSITION_TARGET_GLOBAL_INT (which PX4 does accept but does not advertise)."""

# -- streams on the API ("onboard") link, Hz -------------------------------------------------

ARM_FORCE_MAGIC = 21196

DEFAULT_STREAM_RATES: dict[int, float] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 93.0,
    MAV.MAVLINK_MSG_ID_HIGHRES_IMU: 46.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 46.0,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 46.0,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 28.0,
    MAV.MAVLINK_MSG_ID_ODOMETRY: 28.0,
    MAV.MAVLINK_MSG_ID_TIMESYNC: 9.0,
    MAV.MAVLINK_MSG_ID_ALTITUDE: 9.0,
    MAV.MAVLINK_MSG_ID_DISTANCE_SENSOR: 9.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_TARGET: 9.0,
    MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 9.0,
    MAV.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 9.0,
    MAV.MAVLINK_MSG_ID_VFR_HUD: 9.0,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 7.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    MAV.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,
    MAV.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    MAV.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    MAV.MAVLINK_MSG_ID_PING: 1.0,
    MAV.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    MAV.MAVLINK_MSG_ID_VIBRATION: 0.5,
    # Not in PX4's onboard set: the sprayer's tank level and the wind estimate (issue 9).
    MAV.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,
    MAV.MAVLINK_MSG_ID_WIND_COV: 1.0,
}
"""Measured on PX4 v1.16 SITL (px4-wire.md), each stream at its observed rate."""

LIGHT_STREAM_RATES: dict[int, float] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    MAV.MAVLINK_MSG_ID_VFR_HUD: 2.0,
    MAV.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    MAV.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: 1.0,
}
"""A reduced telemetry profile for very large fleets (opt-in, ``telemetry="light"``)."""

STREAMABLE = frozenset(DEFAULT_STREAM_RATES) | {
    MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
}
"""Messages the simulator can send (periodically or on REQUEST_MESSAGE)."""

TANK_VALUE_NAME = "TANK_L"
PUMP_VALUE_NAME = "PUMP"
