"""Per-autopilot behaviour behind one interface, so mission code never branches on the brand.

An :class:`AutopilotBehaviour` answers "how do I ask *this* autopilot for X": which custom mode
means Hold/Offboard/RTL/Land, how to decode a HEARTBEAT's ``custom_mode``, how to encode
parameters, how to start a takeoff, and how the pump is driven. Backends call it; the mission
runtime only sees the abstract verbs of :class:`gcs.vehicle.link.VehicleLink`.

PX4 (px4-wire.md): ``custom_mode = main << 16 | sub << 24``; Hold = AUTO/LOITER (4/3), Offboard
= main 6, RTL = AUTO/RTL (4/5), Land = AUTO/LAND (4/6), Takeoff = AUTO/TAKEOFF (4/2), Mission =
AUTO/MISSION (4/4); DO_SET_MODE param1 = 1, param2 = main, param3 = sub; INT32 parameters are
byte-wise in the float field; NAV_TAKEOFF param7 is AMSL. Pump: DO_SET_ACTUATOR param1
(``SPR_PUMP_ACT`` = 1 in gcs.sim).

ArduPilot Copter (where it differs): ``custom_mode`` is a flat number (GUIDED 4, LOITER 5,
RTL 6, LAND 9, AUTO 3, BRAKE 17); offboard setpoints need GUIDED; takeoff is GUIDED + arm +
NAV_TAKEOFF with param7 *relative* altitude; parameters are sent as plain floats (C-cast);
the pump is its sprayer library's (DO_SPRAYER on/off; the library scales the flow with ground
speed from SPRAY_PUMP_RATE, which the mission sets from the target rate). Hold maps to
BRAKE/LOITER → LOITER here.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import StrEnum
from typing import ClassVar

from pymavlink.dialects.v20 import common as mav

MAV_CMD_DO_SPRAYER = 216  # ardupilotmega.xml (not in common.xml)


class Mode(StrEnum):
    """Abstract flight modes the mission runtime asks for."""

    HOLD = "HOLD"
    OFFBOARD = "OFFBOARD"
    RTL = "RTL"
    LAND = "LAND"
    TAKEOFF = "TAKEOFF"
    MISSION = "MISSION"
    MANUAL = "MANUAL"
    UNKNOWN = "UNKNOWN"


@dataclass(frozen=True)
class ModeCommand:
    """A DO_SET_MODE: (param1, param2, param3)."""

    p1: float
    p2: float
    p3: float


@dataclass(frozen=True)
class FailsafeChoice:
    """A mission's failsafe choices, brand-neutral.

    ``offboard_loss_s``: setpoint silence before the autopilot acts (then it returns home);
    ``gcs_loss_s``: GCS heartbeat silence before ``gcs_loss_action`` ("none" | "hold" | "rtl" |
    "land"); ``rtl_alt`` / ``rtl_descend_alt``: return and descend heights above home [m]
    (per vehicle, so returns are altitude-separated); ``takeoff_speed`` m/s.
    """

    offboard_loss_s: float = 1.0
    gcs_loss_s: float = 10.0
    gcs_loss_action: str = "rtl"
    rtl_alt: float = 10.0
    rtl_descend_alt: float = 5.0
    takeoff_speed: float = 2.0


_DLL = {"none": 0, "hold": 1, "rtl": 2, "land": 3}


class AutopilotBehaviour:
    """What differs between autopilots (subclass per brand)."""

    name = "generic"
    # the parameter a take-off without an altitude climbs to (MAVSDK's takeoff uses it)
    takeoff_alt_param: str | None = None
    # global setpoints with their altitude above mean sea level (home's + the height) rather
    # than relative to home: where the autopilot's relative frame is not to be trusted
    setpoint_alt_amsl = False

    def mode_command(self, mode: Mode) -> ModeCommand:
        raise NotImplementedError

    def decode_mode(self, custom_mode: int, base_mode: int) -> Mode:
        raise NotImplementedError

    def encode_param(self, value: float, param_type: int) -> float:
        return float(value)

    def decode_param(self, value: float, param_type: int) -> float:
        return float(value)

    def takeoff_param7(self, rel_alt: float, home_amsl: float) -> float:
        """NAV_TAKEOFF's param7 for ``rel_alt`` metres above a home at ``home_amsl``."""
        return home_amsl + rel_alt

    def pump_command(self, fraction: float) -> tuple[int, list[float]]:
        """(command id, params 1..7) that set the pump flow fraction 0..1."""
        p = [math.nan] * 7
        p[0] = float(fraction)
        p[6] = 0.0
        return mav.MAV_CMD_DO_SET_ACTUATOR, p

    def sprayer_params(
        self, pct_per_m_s: float, min_pct: float, min_speed_m_s: float
    ) -> dict[str, float]:
        """Parameters of the autopilot's own sprayer, if it has one: pump ``pct_per_m_s`` %
        of full flow per m/s of ground speed, never under ``min_pct`` %, off below
        ``min_speed_m_s``. PX4 has no sprayer library: none (the runtime scales the pump)."""
        return {}

    @property
    def offboard_mode(self) -> Mode:
        return Mode.OFFBOARD

    def failsafe_params(self, f: FailsafeChoice) -> dict[str, float]:
        """Parameter values that implement the mission's failsafe choices on this autopilot."""
        raise NotImplementedError


def _int_bits_in_float(value: float) -> float:
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def _float_bits_as_int(value: float) -> int:
    return struct.unpack("<i", struct.pack("<f", value))[0]


_INT_TYPES = {
    mav.MAV_PARAM_TYPE_INT8,
    mav.MAV_PARAM_TYPE_INT16,
    mav.MAV_PARAM_TYPE_INT32,
    mav.MAV_PARAM_TYPE_UINT8,
    mav.MAV_PARAM_TYPE_UINT16,
    mav.MAV_PARAM_TYPE_UINT32,
}


class PX4(AutopilotBehaviour):
    name = "px4"
    # PX4 v1.16 turns a MAV_FRAME_GLOBAL_RELATIVE_ALT_INT setpoint into local z as
    # (home_alt − ref_alt) − h where ref_alt − home_alt − h is right (mavlink_receiver.cpp):
    # the vehicle held 2 × (home − EKF origin) off the height sent, 7.4 m for 10 m in SITL
    setpoint_alt_amsl = True
    takeoff_alt_param = "MIS_TAKEOFF_ALT"
    _MODES: ClassVar[dict[Mode, tuple[int, int]]] = {
        Mode.HOLD: (4, 3),
        Mode.OFFBOARD: (6, 0),
        Mode.RTL: (4, 5),
        Mode.LAND: (4, 6),
        Mode.TAKEOFF: (4, 2),
        Mode.MISSION: (4, 4),
        Mode.MANUAL: (1, 0),
    }

    def mode_command(self, mode: Mode) -> ModeCommand:
        main, sub = self._MODES[mode]
        return ModeCommand(1.0, float(main), float(sub))

    def decode_mode(self, custom_mode: int, base_mode: int) -> Mode:
        main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
        for m, (mm, ss) in self._MODES.items():
            if mm == main and (ss == sub or mm != 4):
                return m
        return Mode.UNKNOWN

    def encode_param(self, value: float, param_type: int) -> float:
        return _int_bits_in_float(value) if param_type in _INT_TYPES else float(value)

    def decode_param(self, value: float, param_type: int) -> float:
        return float(_float_bits_as_int(value)) if param_type in _INT_TYPES else float(value)

    def failsafe_params(self, f: FailsafeChoice) -> dict[str, float]:
        return {
            "COM_OF_LOSS_T": f.offboard_loss_s,
            # Return: with 0 (position mode) and no RC, PX4 v1.16 SITL fell to position mode,
            # could not run it ("Matching flight task was not able to run") and landed where
            # it was, in the crop
            "COM_OBL_RC_ACT": 3,
            "COM_DL_LOSS_T": f.gcs_loss_s,
            "NAV_DLL_ACT": _DLL[f.gcs_loss_action],
            "RTL_RETURN_ALT": f.rtl_alt,
            "RTL_DESCEND_ALT": f.rtl_descend_alt,
            "MPC_TKO_SPEED": f.takeoff_speed,
        }


class ArduPilot(AutopilotBehaviour):
    name = "ardupilot"
    _MODES: ClassVar[dict[Mode, int]] = {
        Mode.HOLD: 5,
        Mode.OFFBOARD: 4,
        Mode.RTL: 6,
        Mode.LAND: 9,
        Mode.TAKEOFF: 4,
        Mode.MISSION: 3,
        Mode.MANUAL: 0,
    }

    def mode_command(self, mode: Mode) -> ModeCommand:
        return ModeCommand(float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), self._MODES[mode], 0.0)

    def decode_mode(self, custom_mode: int, base_mode: int) -> Mode:
        for m, n in self._MODES.items():
            if n == custom_mode:
                return m
        return Mode.UNKNOWN

    def takeoff_param7(self, rel_alt: float, home_amsl: float) -> float:
        return rel_alt

    def pump_command(self, fraction: float) -> tuple[int, list[float]]:
        # ArduPilot's sprayer library (AC_Sprayer): on/off; it scales the pump with ground
        # speed itself, from SPRAY_PUMP_RATE (see sprayer_params)
        on = 1.0 if fraction > 0.0 else 0.0
        return MAV_CMD_DO_SPRAYER, [on, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    def sprayer_params(
        self, pct_per_m_s: float, min_pct: float, min_speed_m_s: float
    ) -> dict[str, float]:
        return {
            "SPRAY_ENABLE": 1.0,
            "SPRAY_PUMP_RATE": max(0.0, min(100.0, pct_per_m_s)),  # % at 1 m/s
            "SPRAY_PUMP_MIN": max(0.0, min(100.0, min_pct)),  # %
            "SPRAY_SPEED_MIN": max(0.0, min_speed_m_s * 100.0),  # cm/s
        }

    def failsafe_params(self, f: FailsafeChoice) -> dict[str, float]:
        fs_gcs = {"none": 0, "hold": 5, "rtl": 1, "land": 5}[f.gcs_loss_action]
        return {
            "FS_GCS_ENABLE": fs_gcs,
            "FS_GCS_TIMEOUT": f.gcs_loss_s,
            "GUID_TIMEOUT": f.offboard_loss_s,
            "RTL_ALT": f.rtl_alt * 100.0,  # centimetres
            "PILOT_TKOFF_ALT": 0.0,
            "WPNAV_SPEED_UP": f.takeoff_speed * 100.0,
        }


def behaviour_for(autopilot: int) -> AutopilotBehaviour:
    """The behaviour for a HEARTBEAT ``autopilot`` field (MAV_AUTOPILOT_*)."""
    if autopilot == mav.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ArduPilot()
    return PX4()
