"""PX4's parameter protocol: a realistic subset of its parameters, bytewise-encoded.

Encoding (PARAM_ENCODE_BYTEWISE, px4-wire.md): PARAM_VALUE always carries a float field. A
REAL32 parameter sits there as its value; an INT32 parameter (param_type 6) sits there as its
**bits**: ``struct.unpack('<f', struct.pack('<i', v))``, so MAV_SYS_ID = 1 read naively as a
float is 1.4e-45. PARAM_SET is decoded the same way by the parameter's own type.

Leniency (a deliberate difference): when a PARAM_SET for an INT32 parameter says REAL32 (a
GCS that does not know about bytewise encoding), the float is read as a number and rounded,
instead of PX4's reinterpretation of its bits.

Indices follow PX4: parameters sorted by name, ``param_index`` 0…N−1, ``param_count`` N. PX4
also sends a ``_HASH_CHECK`` pseudo-parameter for GCS caching; the simulator does not.

Defaults are PX4 v1.16's (px4-wire.md for the ones observed), except the airframe-specific
ones (tilt limit, battery, the sprayer's ``SPR_*``), which come from the vehicle's
:class:`gcs.control.model.VehicleParams`. Values persist in memory for the life of the
vehicle (a reboot keeps them, as PX4 keeps its saved parameters).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.model import VehicleParams
from gcs.sim.px4 import MAV

REAL32 = 9  # MAV_PARAM_TYPE_REAL32
INT32 = 6  # MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamDef:
    """One parameter: name (≤ 16 chars), MAVLink type, default, one-line meaning."""

    name: str
    type: int
    default: float
    doc: str


def _f(name: str, default: float, doc: str) -> ParamDef:
    return ParamDef(name, REAL32, float(default), doc)


def _i(name: str, default: int, doc: str) -> ParamDef:
    return ParamDef(name, INT32, int(default), doc)


def param_table(vehicle: VehicleParams, sys_id: int) -> list[ParamDef]:
    """The parameter set of one vehicle, sorted by name as PX4 sends it."""
    defs = [
        _f("BAT1_CAPACITY", vehicle.battery_wh / 51.8 * 1000.0, "battery capacity [mAh]"),
        _i("BAT1_N_CELLS", 14, "battery cells in series"),
        _f("BAT_CRIT_THR", 0.07, "critical battery level (fraction)"),
        _f("BAT_EMERGEN_THR", 0.05, "emergency battery level (fraction)"),
        _f("BAT_LOW_THR", 0.15, "low battery level (fraction)"),
        _i("COM_ARM_WO_GPS", 1, "allow arming without GPS in modes that do not need it"),
        _f("COM_DISARM_LAND", 2.0, "auto-disarm after landing [s]"),
        _f("COM_DISARM_PRFLT", 10.0, "auto-disarm if no takeoff after arming [s]"),
        _i("COM_DLL_EXCEPT", 0, "GCS-loss failsafe exceptions (1 mission, 2 auto, 4 offboard)"),
        _i("COM_DL_LOSS_T", 10, "GCS heartbeat timeout before the link counts as lost [s]"),
        _f("COM_FAIL_ACT_T", 5.0, "Hold for this long before a failsafe action [s]"),
        _i("COM_HOME_EN", 1, "set home on arming"),
        _i("COM_LOW_BAT_ACT", 0, "battery failsafe: 0 warn, 2 land, 3 RTL/land"),
        _i(
            "COM_OBL_RC_ACT",
            0,
            "offboard-loss action: 0 pos, 1 alt, 2 stab, 3 RTL, 4 land, "
            "5 hold, 6 terminate, 7 disarm",
        ),
        _f("COM_OF_LOSS_T", 1.0, "offboard setpoint timeout [s]"),
        _i("COM_RC_IN_MODE", 1, "manual control source (1: MAVLink joystick)"),
        _f("COM_RC_LOSS_T", 0.5, "manual control timeout [s]"),
        _i("GF_ACTION", 2, "geofence breach: 0 none, 1 warn, 2 hold, 3 RTL, 4 terminate, 5 land"),
        _f("GF_MAX_HOR_DIST", 0.0, "max horizontal distance from home [m] (0 off)"),
        _f("GF_MAX_VER_DIST", 0.0, "max height above home [m] (0 off)"),
        _i("MAV_COMP_ID", 1, "MAVLink component id"),
        _i("MAV_SYS_ID", sys_id, "MAVLink system id (takes effect at reboot)"),
        _i("MAV_TYPE", 2, "MAV_TYPE_QUADROTOR"),
        _f("MC_PITCH_P", 6.5, "pitch angle gain [1/s]"),
        _f("MC_PITCHRATE_MAX", 220.0, "max pitch rate [deg/s]"),
        _f("MC_ROLL_P", 6.5, "roll angle gain [1/s]"),
        _f("MC_ROLLRATE_MAX", 220.0, "max roll rate [deg/s]"),
        _f("MC_YAWRATE_MAX", 200.0, "max yaw rate [deg/s]"),
        _f("MC_YAW_P", 2.8, "yaw angle gain [1/s]"),
        _f("MIS_TAKEOFF_ALT", 2.5, "default takeoff altitude above home [m]"),
        _f("MPC_ACC_DOWN_MAX", 3.0, "max downward acceleration [m/s²]"),
        _f("MPC_ACC_HOR", 3.0, "horizontal acceleration in auto modes [m/s²]"),
        _f("MPC_ACC_HOR_MAX", 5.0, "max horizontal acceleration [m/s²]"),
        _f("MPC_ACC_UP_MAX", 4.0, "max upward acceleration [m/s²]"),
        _f("MPC_LAND_ALT1", 10.0, "start slowing the landing descent below [m]"),
        _f("MPC_LAND_ALT2", 5.0, "land at MPC_LAND_SPEED below [m]"),
        _f("MPC_LAND_SPEED", 0.7, "final landing descent speed [m/s]"),
        _f("MPC_MAN_Y_MAX", 150.0, "max yaw rate from the sticks [deg/s]"),
        _f("MPC_THR_HOVER", 0.5, "hover thrust (initial estimate; the estimator adapts)"),
        _f("MPC_THR_MIN", 0.12, "minimum collective thrust in flight (fraction)"),
        _f("MPC_TILTMAX_AIR", math.degrees(vehicle.max_tilt), "max tilt [deg] (airframe)"),
        _f("MPC_TKO_SPEED", 1.5, "takeoff climb rate [m/s]"),
        _f("MPC_VEL_MANUAL", 10.0, "max horizontal speed from the sticks [m/s]"),
        _f("MPC_XY_CRUISE", 5.0, "horizontal cruise speed in auto modes [m/s]"),
        _f("MPC_XY_P", 0.95, "horizontal position gain [1/s]"),
        _f("MPC_XY_VEL_D_ACC", 0.2, "horizontal velocity D gain"),
        _f("MPC_XY_VEL_I_ACC", 0.4, "horizontal velocity I gain [1/s²]"),
        _f("MPC_XY_VEL_MAX", 12.0, "max horizontal speed [m/s]"),
        _f("MPC_XY_VEL_P_ACC", 1.8, "horizontal velocity P gain [1/s]"),
        _f("MPC_YAWRAUTO_MAX", 45.0, "max yaw rate in auto modes [deg/s]"),
        _f("MPC_Z_P", 1.0, "vertical position gain [1/s]"),
        _f("MPC_Z_VEL_D_ACC", 0.0, "vertical velocity D gain"),
        _f("MPC_Z_VEL_I_ACC", 2.0, "vertical velocity I gain [1/s²]"),
        _f("MPC_Z_VEL_MAX_DN", 1.5, "max descent rate [m/s]"),
        _f("MPC_Z_VEL_MAX_UP", 3.0, "max climb rate [m/s]"),
        _f("MPC_Z_VEL_P_ACC", 4.0, "vertical velocity P gain [1/s]"),
        _f("MPC_Z_V_AUTO_DN", 1.5, "descent rate in auto modes [m/s]"),
        _f("MPC_Z_V_AUTO_UP", 3.0, "climb rate in auto modes [m/s]"),
        _f("NAV_ACC_RAD", 2.0, "waypoint acceptance radius [m]"),
        _i(
            "NAV_DLL_ACT", 0, "GCS-link-loss action: 0 off, 1 hold, 2 RTL, 3 land, 5 term, 6 disarm"
        ),
        _f("NAV_MC_ALT_RAD", 0.8, "waypoint altitude acceptance [m]"),
        _i("NAV_RCL_ACT", 2, "manual-control-loss action (as NAV_DLL_ACT)"),
        _i("RTL_CONE_ANG", 45, "half-angle of the return cone [deg] (0: always climb)"),
        _f("RTL_DESCEND_ALT", 10.0, "return: descend to this height before landing [m]"),
        _f("RTL_LAND_DELAY", 0.0, "return: hover above home before landing [s] (−1 forever)"),
        _f("RTL_RETURN_ALT", 30.0, "return altitude above home [m]"),
        _i("RTL_TYPE", 0, "return type (0: straight to home)"),
        _f("SPR_FLOW_MAX", vehicle.pump_flow_lpm, "sprayer pump flow at full command [L/min]"),
        _i("SPR_PUMP_ACT", 1, "actuator index (DO_SET_ACTUATOR param 1-6) of the pump"),
        _i("SPR_PUMP_SRV", 5, "servo output (DO_SET_SERVO instance) of the pump"),
        _i("SPR_PWM_MAX", 2000, "pump PWM at full flow [µs]"),
        _i("SPR_PWM_MIN", 1000, "pump PWM at zero flow [µs]"),
        _f("SPR_RADIUS", 2.5, "spray radius at spray height [m] (swath = 2 × radius)"),
        _f("SPR_TANK_CAP", vehicle.tank_capacity_l, "spray tank capacity [L]"),
        _i("SYS_AUTOSTART", 10040, "airframe (SIH quadrotor x)"),
    ]
    return sorted(defs, key=lambda d: d.name)


def encode_value(value: float, ptype: int) -> float:
    """The float field of PARAM_VALUE for a value of type ``ptype`` (bytewise for INT32)."""
    if ptype == INT32:
        iv = int(value)
        iv = max(-(2**31), min(2**31 - 1, iv))
        return struct.unpack("<f", struct.pack("<i", iv))[0]
    return float(value)


def decode_value(raw: float, sent_type: int, ptype: int) -> float | None:
    """A PARAM_SET float field → the parameter's value, None if PX4 would refuse it.

    ``sent_type`` is what the GCS declared; ``ptype`` the parameter's own type. As PX4
    (``mavlink_parameters.cpp``): the declared type must be the parameter's own, INT32 or
    REAL32, or nothing is written ("[pm] param types mismatch").
    """
    if sent_type != ptype:
        return None
    if ptype == INT32:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    if not math.isfinite(raw):
        return None
    return float(raw)


class ParamStore:
    """Values by name; typed; sorted indices; change callbacks run by the owner."""

    def __init__(self, defs: list[ParamDef]) -> None:
        self._defs = sorted(defs, key=lambda d: d.name)
        self._index = {d.name: i for i, d in enumerate(self._defs)}
        self._values = {d.name: d.default for d in self._defs}

    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def get(self, name: str) -> float:
        return self._values[name]

    def int(self, name: str) -> int:
        return int(self._values[name])

    def definition(self, name: str) -> ParamDef:
        return self._defs[self._index[name]]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def by_index(self, index: int) -> ParamDef | None:
        return self._defs[index] if 0 <= index < len(self._defs) else None

    def set(self, name: str, value: float) -> float:
        """Set a value (rounded for INT32); returns the stored value."""
        d = self._defs[self._index[name]]
        v = float(round(value)) if d.type == INT32 else float(value)
        self._values[name] = v
        return v

    def __iter__(self) -> Iterator[ParamDef]:
        return iter(self._defs)

    def wire(self, name: str) -> tuple[bytes, float, int, int, int]:
        """PARAM_VALUE fields for a parameter: id, encoded value, type, count, index."""
        d = self._defs[self._index[name]]
        return (
            d.name.encode("ascii"),
            encode_value(self._values[name], d.type),
            d.type,
            len(self._defs),
            self._index[name],
        )


class ParamProtocol:
    """The parameter protocol of :class:`gcs.sim.autopilot.Autopilot` (mixed into it).

    PARAM_REQUEST_LIST / _READ (by index or name) answered with PARAM_VALUE, PARAM_SET written
    and echoed (an unknown name or a type it cannot read: a STATUSTEXT and no PARAM_VALUE, as
    PX4), and every write pushed into the physics' gains, limits, pump flow and tank capacity.
    """

    def _param_value(self, name: str) -> None:
        pid, val, ptype, count, index = self.params.wire(name)
        self.send(self.mav.param_value_encode(pid, val, ptype, count, index))

    def _param_msg(self, m: Any, t: str, src: tuple[int, int]) -> None:
        if not self._for_me(m, "target_system", "target_component"):
            return
        if t == "PARAM_REQUEST_LIST":
            for d in self.params:
                self._param_value(d.name)
        elif t == "PARAM_REQUEST_READ":
            if m.param_index >= 0:
                d = self.params.by_index(int(m.param_index))
                if d is not None:
                    self._param_value(d.name)
                return
            name = _cstr(m.param_id)
            if name in self.params:
                self._param_value(name)
        elif t == "PARAM_SET":
            name = _cstr(m.param_id)
            if name not in self.params:
                self.statustext(MAV.MAV_SEVERITY_ERROR, f"[pm] unknown param: {name}")
                return
            d = self.params.definition(name)
            v = decode_value(float(m.param_value), int(m.param_type), d.type)
            if v is None:
                # PX4 writes nothing and sends no PARAM_VALUE back.
                self.statustext(MAV.MAV_SEVERITY_ERROR, "[pm] param types mismatch")
                return
            self.params.set(name, v)
            self._apply_params()
            self._param_value(name)

    def _apply_params(self) -> None:
        """Push parameter values into the physics' per-vehicle gains and limits."""
        p = self.params
        g = self.phys.gains
        i = self.i
        g.pos_p[i] = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        g.vel_p[i] = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        g.vel_i[i] = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        g.vel_d[i] = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        g.vel_max_xy[i] = max(p["MPC_XY_VEL_MAX"], 0.1)
        g.vel_up[i] = max(p["MPC_Z_VEL_MAX_UP"], 0.1)
        g.vel_dn[i] = max(p["MPC_Z_VEL_MAX_DN"], 0.1)
        g.tilt_max[i] = math.radians(float(np.clip(p["MPC_TILTMAX_AIR"], 5.0, 89.0)))
        g.thr_min[i] = float(np.clip(p["MPC_THR_MIN"], 0.0, 0.8))
        g.att_p[i] = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"])
        g.rate_max[i] = np.radians(
            [p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]]
        )
        self.phys.flow_lps[i] = max(p["SPR_FLOW_MAX"], 0.0) / 60.0
        self.phys.tank_capacity[i] = max(p["SPR_TANK_CAP"], 0.0)
        if self.phys.tank_l[i] > self.phys.tank_capacity[i]:
            self.phys.tank_l[i] = self.phys.tank_capacity[i]


def _cstr(v: Any) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", "replace")
    return str(v).split("\x00", 1)[0]
