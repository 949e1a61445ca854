"""The MAVLink messages and commands a ground station sends one simulated PX4, and their answers.

Messages are routed by type (:meth:`Commands._dispatch`): GCS heartbeats keep the data link,
commands go to their handler in :data:`HANDLERS` (one per command, as a driver keeps one per
message), setpoints to :mod:`gcs.sim.offboard`, PARAM_* to :mod:`gcs.sim.params`, MISSION_* to
:mod:`gcs.sim.mission_protocol`. A handler returns the MAV_RESULT to ack, or None when it has
acked itself (it answers with a message right after its ack).

Commands (COMMAND_LONG and COMMAND_INT; each gets a COMMAND_ACK addressed to the sender):
ARM_DISARM (pre-arm checks: estimator ready, GNSS fix when the mode needs a position, home
set, battery above BAT_CRIT_THR, mode can run, inside the geofence, motors healthy, GCS
present when NAV_DLL_ACT is on; a refusal is TEMPORARILY_REJECTED with a STATUSTEXT saying
why; as in PX4 v1.16 the force magic 21196 skips the checks only for disarm when the command
is external), NAV_TAKEOFF (param7 AMSL as given, NaN → MIS_TAKEOFF_ALT above the current
altitude, never below it; no minimum, as PX4 v1.16), NAV_LAND, NAV_RETURN_TO_LAUNCH,
DO_SET_MODE (custom main/sub), DO_REPOSITION (param2 bit 0 required as PX4 checks;
lat/lon/alt NaN keep the current value), DO_CHANGE_SPEED, DO_SET_ACTUATOR and
DO_SET_SERVO (the pump: SPR_PUMP_ACT / SPR_PUMP_SRV), MISSION_START, DO_SET_MISSION_CURRENT,
DO_SET_HOME, DO_FLIGHTTERMINATION, PREFLIGHT_REBOOT_SHUTDOWN (reboot when disarmed),
REQUEST_MESSAGE, SET/GET_MESSAGE_INTERVAL, REQUEST_AUTOPILOT_CAPABILITIES. Anything else
is UNSUPPORTED. Also SET_MODE (acked as DO_SET_MODE), MANUAL_CONTROL (POSCTL only — manual
attitude modes are refused: the simulator has no RC), TIMESYNC and PING answered.

Mission DO items (DO_CHANGE_SPEED, DO_SET_ACTUATOR, DO_SET_SERVO) do what the commands do
(:meth:`Commands.run_mission_do_item`, called by the navigator).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.sim import telemetry
from gcs.sim.mission import MISSION, MissionItem
from gcs.sim.px4 import (
    ARM_FORCE_MAGIC,
    DEFAULT_STREAM_RATES,
    MAV,
    STREAMABLE,
    NavState,
    decode_custom_mode,
    state_of_mode,
)


@dataclass(frozen=True)
class Command:
    """One COMMAND_LONG or COMMAND_INT, as its handler reads it.

    ``p`` holds param1..7 (COMMAND_INT: x and y as integers, z as given); ``lat`` / ``lon`` are
    degrees (NaN when not given), ``alt`` param7 or z, in ``frame`` (GLOBAL for COMMAND_LONG).
    """

    id: int
    p: list[float]
    frame: int
    lat: float
    lon: float
    alt: float
    src: tuple[int, int]


class Commands:
    """Message routing and command handling of :class:`gcs.sim.autopilot.Autopilot` (mixed in)."""

    def _dispatch(self, m: Any, now: float) -> None:
        t = m.get_type()
        src = (m.get_srcSystem(), m.get_srcComponent())
        if t == "HEARTBEAT":
            if m.type == MAV.MAV_TYPE_GCS:
                if self.gcs_lost and self.gcs_last_hb is not None:
                    self.statustext(MAV.MAV_SEVERITY_INFO, "Data link regained")
                self.gcs_last_hb = now
                self.gcs_lost = False
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            if not self._for_me(m, "target_system", "target_component"):
                return
            self._command(m, t == "COMMAND_INT", src, now)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            if self._for_me(m, "target_system", "target_component"):
                self._sp_local(m, now)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            if self._for_me(m, "target_system", "target_component"):
                self._sp_global(m, now)
        elif t == "SET_ATTITUDE_TARGET":
            if self._for_me(m, "target_system", "target_component"):
                self._sp_attitude(m, now)
        elif t == "MANUAL_CONTROL":
            if self._for_me(m, "target"):
                self.manual = (
                    float(np.clip(m.x / 1000.0, -1, 1)),
                    float(np.clip(m.y / 1000.0, -1, 1)),
                    float(np.clip(m.z / 1000.0, 0, 1)),
                    float(np.clip(m.r / 1000.0, -1, 1)),
                )
                self.manual_last = now
        elif t == "SET_MODE":
            if self._for_me(m):
                main, sub = decode_custom_mode(int(m.custom_mode))
                ok = self._set_mode_request(int(m.base_mode), main, sub, now)
                self.ack(MAV.MAV_CMD_DO_SET_MODE, ok, src)
        elif t.startswith("PARAM_"):
            self._param_msg(m, t, src)
        elif t.startswith("MISSION_"):
            self._mission_msg(m, t, src, now)
        elif t == "TIMESYNC":
            if m.tc1 == 0:
                self.send(self.mav.timesync_encode(int(self.uptime(now) * 1e9), m.ts1))
        elif t == "PING" and m.target_system == 0 and m.target_component == 0:
            self.send(self.mav.ping_encode(m.time_usec, m.seq, src[0], src[1]))

    def _command(self, m: Any, is_int: bool, src: tuple[int, int], now: float) -> None:
        c = int(m.command)
        p = [float(m.param1), float(m.param2), float(m.param3), float(m.param4)]
        if is_int:
            frame = int(m.frame)
            x, y, z = int(m.x), int(m.y), float(m.z)
            lat = x * 1e-7 if x != 0 or y != 0 else float("nan")
            lon = y * 1e-7 if x != 0 or y != 0 else float("nan")
            p += [float(x), float(y), z]
        else:
            frame = MAV.MAV_FRAME_GLOBAL
            p += [float(m.param5), float(m.param6), float(m.param7)]
            lat, lon, z = p[4], p[5], p[6]
        cmd = Command(c, p, frame, lat, lon, z, src)
        handler = HANDLERS.get(c)
        result = MAV.MAV_RESULT_UNSUPPORTED if handler is None else handler(self, cmd, now)
        if result is not None:
            self.ack(c, result, src)

    def _set_mode_request(self, base: int, main: int, sub: int, now: float) -> int:
        if not base & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if base & MAV.MAV_MODE_FLAG_AUTO_ENABLED:
                state: NavState | None = NavState.AUTO_MISSION
            elif base & MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
                state = (
                    NavState.POSCTL if base & MAV.MAV_MODE_FLAG_GUIDED_ENABLED else NavState.STAB
                )
            else:
                state = None
            if state is None:
                return MAV.MAV_RESULT_ACCEPTED
        else:
            state = state_of_mode(main, sub)
            if state is None:
                self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Unsupported auto mode")
                return MAV.MAV_RESULT_TEMPORARILY_REJECTED
        if state == NavState.AUTO_TAKEOFF:
            self.nav.takeoff_alt = None
        if state == NavState.AUTO_LOITER:
            self.nav.reposition = None
        ok = self.request_mode(state, now, force_reentry=state == NavState.AUTO_TAKEOFF)
        return MAV.MAV_RESULT_ACCEPTED if ok else MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def run_mission_do_item(self, it: MissionItem) -> None:
        R = MAV
        c = it.command
        speed_ok = math.isfinite(it.param2) and it.param2 > 0 and int(it.param1) in (0, 1)
        if c == R.MAV_CMD_DO_CHANGE_SPEED and speed_ok:
            self.nav.speed = min(it.param2, self.params["MPC_XY_VEL_MAX"])
        elif c == R.MAV_CMD_DO_SET_ACTUATOR:
            self._set_actuators([it.param1, it.param2, it.param3, it.param4, it.x, it.y])
        elif c == R.MAV_CMD_DO_SET_SERVO and math.isfinite(it.param1) and math.isfinite(it.param2):
            self._set_servo(int(it.param1), int(it.param2))

    # -- command handlers ------------------------------------------------------------------------

    def _cmd_arm_disarm(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        action = round(p[0]) if math.isfinite(p[0]) else -1
        forced = math.isfinite(p[1]) and round(p[1]) == ARM_FORCE_MAGIC
        if action == 1:
            return MAV.MAV_RESULT_ACCEPTED if self.arm(now) else MAV.MAV_RESULT_TEMPORARILY_REJECTED
        if action == 0:
            ok = self.disarm(now, forced=forced, reason="external command")
            return MAV.MAV_RESULT_ACCEPTED if ok else MAV.MAV_RESULT_TEMPORARILY_REJECTED
        self.statustext(MAV.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
        return MAV.MAV_RESULT_UNSUPPORTED

    def _cmd_takeoff(self, cmd: Command, now: float) -> int | None:
        # param7 is the altitude AMSL, taken as given (PX4 v1.16 has no minimum); NaN
        # leaves it to the navigator: MIS_TAKEOFF_ALT above the current altitude
        # (Navigator._takeoff_altitude, which also keeps a target below the vehicle at
        # its current altitude, as PX4's Takeoff::set_takeoff_position)
        target: float | None = None
        if math.isfinite(cmd.alt):
            alt_amsl = cmd.alt
            if cmd.frame not in (MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT):
                alt_amsl = cmd.alt + self.origin_alt + self.home_enu[2]
            target = float(alt_amsl - self.origin_alt)
        prev = self.nav.takeoff_alt
        self.nav.takeoff_alt = target
        if self.request_mode(NavState.AUTO_TAKEOFF, now, force_reentry=True):
            return MAV.MAV_RESULT_ACCEPTED
        self.nav.takeoff_alt = prev
        return MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_land(self, cmd: Command, now: float) -> int | None:
        if self.request_mode(NavState.AUTO_LAND, now):
            self.statustext(MAV.MAV_SEVERITY_INFO, "Landing at current position")
            return MAV.MAV_RESULT_ACCEPTED
        return MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_return(self, cmd: Command, now: float) -> int | None:
        if self.request_mode(NavState.AUTO_RTL, now):
            self.statustext(MAV.MAV_SEVERITY_INFO, "Returning to launch")
            return MAV.MAV_RESULT_ACCEPTED
        return MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_set_mode(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        base = int(p[0]) if math.isfinite(p[0]) else 0
        main = int(p[1]) if math.isfinite(p[1]) else 0
        sub = int(p[2]) if math.isfinite(p[2]) else 0
        return self._set_mode_request(base, main, sub, now)

    def _cmd_reposition(self, cmd: Command, now: float) -> int | None:
        p, lat, lon, alt = cmd.p, cmd.lat, cmd.lon, cmd.alt
        flags = int(p[1]) if math.isfinite(p[1]) else 0
        if (flags & 1) == 0 or (flags & ~1) != 0:
            return MAV.MAV_RESULT_UNSUPPORTED
        if not self.global_valid(now):
            return MAV.MAV_RESULT_TEMPORARILY_REJECTED
        cur = self.est_enu()
        x, y = float(cur[0]), float(cur[1])
        if math.isfinite(lat) and math.isfinite(lon):
            x, y = self.enu_of_global(lat, lon)
        z = float(cur[2])
        if math.isfinite(alt):
            if cmd.frame in (
                MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            ):
                z = alt + self.home_enu[2]
            else:
                z = alt - self.origin_alt
        prev = (self.nav.reposition, self.nav.reposition_speed, self.nav.reposition_yaw)
        self.nav.reposition = np.array([x, y, z])
        self.nav.reposition_speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else None
        self.nav.reposition_yaw = (
            math.pi / 2 - math.radians(p[3]) if math.isfinite(p[3]) else float("nan")
        )
        if self.request_mode(NavState.AUTO_LOITER, now, force_reentry=True):
            return MAV.MAV_RESULT_ACCEPTED
        self.nav.reposition, self.nav.reposition_speed, self.nav.reposition_yaw = prev
        return MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_change_speed(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        kind = int(p[0]) if math.isfinite(p[0]) else 1
        speed = p[1]
        if not math.isfinite(speed):
            return MAV.MAV_RESULT_DENIED
        if speed < 0:  # −1: no change; −2: back to default
            if speed <= -2:
                self.nav.speed = None
            return MAV.MAV_RESULT_ACCEPTED
        if kind in (0, 1):
            self.nav.speed = min(speed, self.params["MPC_XY_VEL_MAX"])
            self.nav.reposition_speed = None
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_set_actuator(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        if math.isfinite(p[6]) and round(p[6]) != 0:
            return MAV.MAV_RESULT_UNSUPPORTED  # only actuator set 0 (actuators 1-6) exists
        self._set_actuators(p[:6])
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_set_servo(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return MAV.MAV_RESULT_DENIED
        self._set_servo(int(p[0]), int(p[1]))
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, cmd: Command, now: float) -> int | None:
        p, c, src = cmd.p, cmd.id, cmd.src
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        builder = telemetry.BUILDERS.get(mid)
        if mid == MAV.MAVLINK_MSG_ID_PARAM_VALUE:
            d = self.params.by_index(int(p[1]) if math.isfinite(p[1]) else -1)
            if d is None:
                return MAV.MAV_RESULT_DENIED
            self.ack(c, MAV.MAV_RESULT_ACCEPTED, src)
            self._param_value(d.name)
            return None
        if builder is None:
            return MAV.MAV_RESULT_UNSUPPORTED
        msg = builder(self, now)
        if msg is None:
            return MAV.MAV_RESULT_TEMPORARILY_REJECTED
        self.ack(c, MAV.MAV_RESULT_ACCEPTED, src)
        self.send(msg)
        return None

    def _cmd_capabilities(self, cmd: Command, now: float) -> int | None:
        self.ack(cmd.id, MAV.MAV_RESULT_ACCEPTED, cmd.src)
        self.send(telemetry.autopilot_version(self, now))
        return None

    def _cmd_set_interval(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if mid not in STREAMABLE or mid not in telemetry.BUILDERS:
            return MAV.MAV_RESULT_UNSUPPORTED
        us = p[1]
        if not math.isfinite(us):
            return MAV.MAV_RESULT_DENIED
        if us < 0:
            self.intervals[mid] = None
        elif us == 0:
            rate = DEFAULT_STREAM_RATES.get(mid)
            self.intervals[mid] = None if rate is None else 1.0 / rate
        else:
            self.intervals[mid] = max(us * 1e-6, 1e-3)
        self.next_due[mid] = now
        self._next_any = now
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_get_interval(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        mid = int(p[0]) if math.isfinite(p[0]) else -1
        if mid not in telemetry.BUILDERS:
            return MAV.MAV_RESULT_UNSUPPORTED
        iv = self.intervals.get(mid)
        self.ack(cmd.id, MAV.MAV_RESULT_ACCEPTED, cmd.src)
        self.send(self.mav.message_interval_encode(mid, -1 if iv is None else int(iv * 1e6)))
        return None

    def _cmd_mission_start(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        if not self.missions.plans[MISSION]:
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Mission start denied! No valid mission")
            return MAV.MAV_RESULT_DENIED
        first = int(p[0]) if math.isfinite(p[0]) and p[0] >= 0 else None
        if first is not None and first >= len(self.missions.plans[MISSION]):
            return MAV.MAV_RESULT_DENIED
        if first is not None:
            self.set_mission_current(first)
        if self.request_mode(NavState.AUTO_MISSION, now) and (self.armed or self.arm(now)):
            return MAV.MAV_RESULT_ACCEPTED
        return MAV.MAV_RESULT_TEMPORARILY_REJECTED

    def _cmd_set_mission_current(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        seq = int(p[0]) if math.isfinite(p[0]) else -1
        return MAV.MAV_RESULT_ACCEPTED if self.set_current_item(seq, now) else MAV.MAV_RESULT_DENIED

    def _cmd_set_home(self, cmd: Command, now: float) -> int | None:
        p, lat, lon, alt = cmd.p, cmd.lat, cmd.lon, cmd.alt
        if math.isfinite(p[0]) and p[0] > 0.5:
            if not self.global_valid(now):
                return MAV.MAV_RESULT_TEMPORARILY_REJECTED
            self.set_home()
            return MAV.MAV_RESULT_ACCEPTED
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
            return MAV.MAV_RESULT_DENIED
        x, y = self.enu_of_global(lat, lon)
        self.home_enu = np.array([x, y, alt - self.origin_alt])
        self.home_set = True
        self._send_home()
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_terminate(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        if not (math.isfinite(p[0]) and p[0] > 0.5):
            return MAV.MAV_RESULT_DENIED
        if not self.armed:
            return MAV.MAV_RESULT_DENIED
        self.user_mode = NavState.TERMINATION
        self.statustext(MAV.MAV_SEVERITY_EMERGENCY, "Flight termination active")
        return MAV.MAV_RESULT_ACCEPTED

    def _cmd_reboot(self, cmd: Command, now: float) -> int | None:
        p = cmd.p
        what = int(p[0]) if math.isfinite(p[0]) else -1
        if what == 0:
            return MAV.MAV_RESULT_ACCEPTED
        if what == 1 and not self.armed:
            self.ack(cmd.id, MAV.MAV_RESULT_ACCEPTED, cmd.src)
            self.reboot(now)
            return None
        return MAV.MAV_RESULT_DENIED


HANDLERS: dict[int, Callable[[Any, Command, float], int | None]] = {
    MAV.MAV_CMD_COMPONENT_ARM_DISARM: Commands._cmd_arm_disarm,
    MAV.MAV_CMD_NAV_TAKEOFF: Commands._cmd_takeoff,
    MAV.MAV_CMD_NAV_LAND: Commands._cmd_land,
    MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH: Commands._cmd_return,
    MAV.MAV_CMD_DO_SET_MODE: Commands._cmd_set_mode,
    MAV.MAV_CMD_DO_REPOSITION: Commands._cmd_reposition,
    MAV.MAV_CMD_DO_CHANGE_SPEED: Commands._cmd_change_speed,
    MAV.MAV_CMD_DO_SET_ACTUATOR: Commands._cmd_set_actuator,
    MAV.MAV_CMD_DO_SET_SERVO: Commands._cmd_set_servo,
    MAV.MAV_CMD_REQUEST_MESSAGE: Commands._cmd_request_message,
    MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Commands._cmd_capabilities,
    MAV.MAV_CMD_SET_MESSAGE_INTERVAL: Commands._cmd_set_interval,
    MAV.MAV_CMD_GET_MESSAGE_INTERVAL: Commands._cmd_get_interval,
    MAV.MAV_CMD_MISSION_START: Commands._cmd_mission_start,
    MAV.MAV_CMD_DO_SET_MISSION_CURRENT: Commands._cmd_set_mission_current,
    MAV.MAV_CMD_DO_SET_HOME: Commands._cmd_set_home,
    MAV.MAV_CMD_DO_FLIGHTTERMINATION: Commands._cmd_terminate,
    MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: Commands._cmd_reboot,
}
"""Command id → its handler (anything else is UNSUPPORTED)."""
