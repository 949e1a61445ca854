"""One simulated PX4: commander, MAVLink protocol handling, failsafes, pump and tank.

This is PX4 v1.16's behaviour on the API link as far as a GCS can see it (px4-wire.md), over
the physics of :mod:`gcs.sim.physics` and the auto modes of :mod:`gcs.sim.navigator`.

Link. The vehicle sends to its default target (127.0.0.1:14540+i) until a valid MAVLink
packet arrives; from then on it sends to the first address:port that spoke to it, until
reboot (PX4's rule; ``sticky_peer=False`` follows the latest sender instead). Only a packet
that parses as MAVLink counts — garbage does not steal the link (a deliberate difference).
Each datagram is parsed on its own (nothing carries over between datagrams), bad packets are
counted in SYS_STATUS.errors_comm and dropped, messages addressed to another system or
component are ignored, a handler error is logged and dropped: no input changes the state
except a well-formed message meant for this vehicle.

Boot (``BootTiming``, px4-wire.md): silent until the heartbeat time (~2 s), global position
and home at ~3.5 s, pre-arm checks pass at ~5.5 s. What SYS_STATUS reports healthy comes from
the checks arming uses (``health_failures``): its GPS bit (MAVSDK's "global position OK") and
PREARM_CHECK turn healthy together at ~5.5 s, so a GCS that arms once it is shown global
position and home OK (MAVSDK's usual sequence) is accepted, and one that arms earlier is
refused while it is shown not OK.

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

Offboard (PX4): SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED,
BODY_OFFSET_NED; type-mask bits honoured per axis, ignored fields become NaN = not
controlled; FORCE_SET is not supported and its acceleration ignored), _GLOBAL_INT (GLOBAL_INT,
RELATIVE_ALT_INT, TERRAIN_ALT_INT ≡ relative) and SET_ATTITUDE_TARGET (quaternion FRD→NED,
body rates, thrust 0..1). Any setpoint refreshes the offboard signal; OFFBOARD can be entered
(and armed in) only while the last setpoint is younger than COM_OF_LOSS_T.

Failsafes (PX4's framework, simplified): offboard loss (COM_OF_LOSS_T, action COM_OBL_RC_ACT:
position/altitude/stabilised cannot run without manual control and end in Land, as PX4
v1.16 SITL does), GCS-link loss (no
GCS heartbeat for COM_DL_LOSS_T, action NAV_DLL_ACT; not while landing or disarmed, exceptions
COM_DLL_EXCEPT), manual-control loss in POSCTL (NAV_RCL_ACT), geofence breach (GF_ACTION),
battery (COM_LOW_BAT_ACT at the critical/emergency levels), position loss (Descend). The
most severe active action wins; Return and Land are preceded by COM_FAIL_ACT_T of Hold
(PX4's user-takeover delay; not for Hold, Terminate, Disarm, or without a position). A user
mode change clears them (not Terminate). Offboard loss turns into the user's mode (it does not
return to offboard when the stream comes back).

Auto-disarm: COM_DISARM_LAND after landing (not amid a mission), COM_DISARM_PRFLT if armed and
never taken off. Home is set at boot, on arming and at takeoff.

Pump: a flow fraction 0..1 from DO_SET_ACTUATOR (value ≤ 0 off, NaN unchanged) or
DO_SET_SERVO (PWM between SPR_PWM_MIN and SPR_PWM_MAX); it only runs armed and is reset on
disarm (PX4 outputs disarmed values). Flow = fraction · SPR_FLOW_MAX; the pump goes out as
NAMED_VALUE_FLOAT "PUMP" (fraction) and, only with ``report_tank`` (``gcs sim --report-tank``),
the tank level as "TANK_L" (litres): PX4 reports no tank, so by default neither does this.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.frames import rotation_from_quat
from gcs.control.model import VehicleParams
from gcs.geo import LocalFrame
from gcs.sim import telemetry, wire
from gcs.sim.faults import FaultKind, FaultSpec, FaultState
from gcs.sim.mission import (
    ALL_TYPES,
    FENCE,
    MISSION,
    REQUEST_RETRIES,
    REQUEST_RETRY_S,
    Geofence,
    MissionItem,
    MissionStore,
    Upload,
    fence_zones,
    validate,
)
from gcs.sim.navigator import Navigator
from gcs.sim.params import ParamStore, decode_value, param_table
from gcs.sim.physics import FleetPhysics
from gcs.sim.px4 import (
    ARM_FORCE_MAGIC,
    COMPONENT_ID,
    DEFAULT_STREAM_RATES,
    LIGHT_STREAM_RATES,
    MAV,
    NAV_STATE_NAMES,
    STREAMABLE,
    NavState,
    decode_custom_mode,
    state_of_mode,
)

log = logging.getLogger(__name__)

GPS_LOSS_GRACE = 1.0  # s of dead reckoning before the global position is invalid
_P_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_F_FLU_FRD = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class BootTiming:
    """Seconds after (re)boot: first heartbeat, global position and home, pre-arm pass."""

    heartbeat: float = 2.0
    position: float = 3.5
    prearm: float = 5.5

    @staticmethod
    def fast() -> BootTiming:
        """For tests that do not exercise the boot sequence."""
        return BootTiming(0.05, 0.1, 0.2)


# failsafe actions, in PX4's order of severity
ACT_WARN, ACT_HOLD, ACT_RTL, ACT_LAND, ACT_DESCEND, ACT_DISARM, ACT_TERMINATE = range(7)
_ACTION_STATE = {
    ACT_HOLD: NavState.AUTO_LOITER,
    ACT_RTL: NavState.AUTO_RTL,
    ACT_LAND: NavState.AUTO_LAND,
    ACT_DESCEND: NavState.DESCEND,
    ACT_TERMINATE: NavState.TERMINATION,
}
_ACTION_NAME = {
    ACT_WARN: "warning",
    ACT_HOLD: "Hold",
    ACT_RTL: "Return",
    ACT_LAND: "Land",
    ACT_DESCEND: "Descend",
    ACT_DISARM: "Disarm",
    ACT_TERMINATE: "Terminate",
}


@dataclass
class Failsafe:
    cause: str
    action: int
    triggered: float
    clear_when_condition_clears: bool = False
    to_user_mode: NavState | None = None  # offboard loss: becomes the user's mode


class _Writer:
    """File-like sink for pymavlink's ``MAVLink.send``."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap

    def write(self, buf: bytes | bytearray) -> None:
        self.ap.transmit(bytes(buf))


class Autopilot:
    """One vehicle (instance ``instance``, system id ``sys_id``) at row ``i`` of the physics."""

    def __init__(
        self,
        *,
        i: int,
        instance: int,
        sys_id: int,
        phys: FleetPhysics,
        home_lat: float,
        home_lon: float,
        origin_alt: float,
        vehicle: VehicleParams,
        boot: BootTiming,
        now: float,
        send: Callable[[bytes, tuple[str, int]], None],
        default_target: tuple[str, int],
        seed: int = 0,
        sticky_peer: bool = True,
        telemetry_profile: str = "px4",
        wall_epoch: float | None = None,
        report_tank: bool = False,
    ) -> None:
        self.i = i
        self.instance = instance
        self.sys_id = sys_id
        self.phys = phys
        self.frame = LocalFrame(home_lon, home_lat)
        self.origin_alt = float(origin_alt)
        self.vehicle = vehicle
        self.boot = boot
        self._send = send
        self.default_target = default_target
        self.sticky_peer = sticky_peer
        self.telemetry_profile = telemetry_profile
        self.report_tank = report_tank  # send NAMED_VALUE_FLOAT "TANK_L" (PX4 sends none)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, instance, 0xA9]))
        self.params = ParamStore(param_table(vehicle, sys_id))
        self.wall_epoch = time.time() - now if wall_epoch is None else wall_epoch
        self.faults = FaultState()
        self.log: deque[tuple[float, int, str]] = deque(maxlen=200)
        self.missions = MissionStore()
        self._boot_state(now)

    # -- lifecycle -----------------------------------------------------------------------------

    def _boot_state(self, now: float) -> None:
        self.boot_t = now
        self.mav = MAV.MAVLink(_Writer(self), srcSystem=self.sys_id, srcComponent=COMPONENT_ID)
        self.parser = MAV.MAVLink(None)
        self.parser.robust_parsing = True
        self.peer: tuple[str, int] | None = None
        self.armed = False
        self.armed_t = 0.0
        self.taken_off = False
        self.user_mode = NavState.AUTO_LOITER
        self.nav_state = NavState.AUTO_LOITER
        self.failsafes: dict[str, Failsafe] = {}
        self._fs_key: tuple[NavState, str | None] = (NavState.AUTO_LOITER, None)
        self.home_set = False
        self.home_enu = np.zeros(3)
        self.home_yaw = 0.0
        self.nav = Navigator(self)
        self.mission_current = 0
        self.mission_started = False
        self.mission_finished = False
        self.upload: Upload | None = None
        self.fence: Geofence | None = None
        self._rebuild_fence()
        self.fence_breached = False
        self.gcs_last_hb: float | None = None
        self.gcs_lost = True
        self.offboard_last: float | None = None
        self.offboard_sp: tuple[str, Any] | None = None
        self.manual: tuple[float, float, float, float] | None = None
        self.manual_last: float | None = None
        self.actuators = [float("nan")] * 6
        self.servo_pwm = [0] * 16
        self.pump_cmd = 0.0
        self.intervals: dict[int, float | None] = {
            k: 1.0 / v
            for k, v in (
                LIGHT_STREAM_RATES if self.telemetry_profile == "light" else DEFAULT_STREAM_RATES
            ).items()
        }
        self.next_due: dict[int, float] = {k: now for k in self.intervals}
        self._next_any = now
        self.gps_lost_since: float | None = None
        self.battery_warning = 0
        self.tank_empty_reported = False
        self.crash_reported = False
        self.rx_packets = 0
        self.rx_errors = 0
        self.tx_packets = 0
        self.tx_dropped = 0
        self.ping_seq = 0
        self.phys.set_off(self.i)
        self.phys.pump[self.i] = 0.0
        self._was_landed = True
        self._landed_since = now
        self._last_fence_check = -1.0
        self._apply_params()

    def reboot(self, now: float) -> None:
        """PREFLIGHT_REBOOT_SHUTDOWN: a new boot with the saved parameters (MAV_SYS_ID applies).

        Clears the crash detection (a failed motor stays failed until the fault is cleared).
        """
        self.sys_id = self.params.int("MAV_SYS_ID")
        self.phys.crashed[self.i] = False
        self._boot_state(now)

    # -- time and estimates ----------------------------------------------------------------------

    def uptime(self, now: float) -> float:
        return now - self.boot_t

    def booted(self, now: float) -> bool:
        return self.uptime(now) >= self.boot.heartbeat

    def gps_fix(self, now: float) -> bool:
        return self.uptime(now) >= self.boot.position and not self.faults.gps_lost(now)

    def global_valid(self, now: float) -> bool:
        if self.uptime(now) < self.boot.position:
            return False
        if self.gps_fix(now):
            return True  # from the moment the fix is back, not from the next tick
        return self.gps_lost_since is None or now - self.gps_lost_since < GPS_LOSS_GRACE

    @property
    def position_valid(self) -> bool:
        return self._position_valid

    def est_enu(self) -> np.ndarray:
        return self.phys.est_p[self.i]

    def est_global(self) -> tuple[float, float, float]:
        """(lat, lon, alt AMSL) of the estimate."""
        p = self.phys.est_p[self.i]
        lon, lat = self.frame.to_lonlat(float(p[0]), float(p[1]))
        return float(lat), float(lon), self.origin_alt + float(p[2])

    def enu_of_global(self, lat: float, lon: float) -> tuple[float, float]:
        x, y = self.frame.to_enu(lon, lat)
        return float(x), float(y)

    def battery_fraction(self) -> float:
        return float(self.phys.battery_wh[self.i] / self.vehicle.battery_wh)

    # -- output ----------------------------------------------------------------------------------

    def transmit(self, buf: bytes) -> None:
        """Called by pymavlink for each packed message."""
        now = self.phys.t
        if self.faults.link_down(now):
            self.tx_dropped += 1
            return
        loss = self.faults.loss_fraction(now)
        if loss > 0.0 and self.rng.random() < loss:
            self.tx_dropped += 1
            return
        self.tx_packets += 1
        self._send(buf, self.peer or self.default_target)

    def send(self, msg: Any) -> None:
        mav = self.mav
        try:
            buf = wire.pack(msg, mav.seq, self.sys_id, COMPONENT_ID)
        except Exception:  # an encoding error must never stop the vehicle
            log.exception("sim vehicle %d: could not send %s", self.sys_id, msg)
            return
        mav.seq = (mav.seq + 1) & 0xFF
        self.transmit(buf)

    def statustext(self, severity: int, text: str) -> None:
        self.log.append((self.phys.t, severity, text))
        if self.booted(self.phys.t):
            self.send(self.mav.statustext_encode(severity, text[:50].encode("ascii", "replace")))

    def ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    # -- input -----------------------------------------------------------------------------------

    def handle_datagram(self, data: bytes, addr: tuple[str, int], now: float) -> None:
        """One UDP datagram from ``addr``. Never raises."""
        if not self.booted(now) or self.faults.link_down(now):
            return
        loss = self.faults.loss_fraction(now)
        if loss > 0.0 and self.rng.random() < loss:
            return
        p = self.parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = MAV.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:
            self.rx_errors += 1
            return
        for m in msgs:
            try:
                if m.get_type() == "BAD_DATA":
                    self.rx_errors += 1
                    continue
                if m.get_srcSystem() == self.sys_id and m.get_srcComponent() == COMPONENT_ID:
                    continue  # our own echo
                if self.peer is None or not self.sticky_peer:
                    self.peer = (addr[0], int(addr[1]))
                self.rx_packets += 1
                self._dispatch(m, now)
            except Exception:
                self.rx_errors += 1
                log.exception("sim vehicle %d: error handling %s", self.sys_id, m)

    def _for_me(self, m: Any, field: str = "target_system", comp: str | None = None) -> bool:
        ts = getattr(m, field, 0)
        if ts not in (0, self.sys_id):
            return False
        if comp is not None:
            tc = getattr(m, comp, 0)
            if tc not in (0, COMPONENT_ID):
                return False
        return True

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

    # -- parameters -----------------------------------------------------------------------------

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

    # -- commands --------------------------------------------------------------------------------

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
        result = self._run_command(c, p, frame, lat, lon, z, src, now)
        if result is not None:
            self.ack(c, result, src)

    def _run_command(
        self,
        c: int,
        p: list[float],
        frame: int,
        lat: float,
        lon: float,
        alt: float,
        src: tuple[int, int],
        now: float,
    ) -> int | None:
        R = MAV
        if c == R.MAV_CMD_COMPONENT_ARM_DISARM:
            action = round(p[0]) if math.isfinite(p[0]) else -1
            forced = math.isfinite(p[1]) and round(p[1]) == ARM_FORCE_MAGIC
            if action == 1:
                return R.MAV_RESULT_ACCEPTED if self.arm(now) else R.MAV_RESULT_TEMPORARILY_REJECTED
            if action == 0:
                ok = self.disarm(now, forced=forced, reason="external command")
                return R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_TEMPORARILY_REJECTED
            self.statustext(R.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
            return R.MAV_RESULT_UNSUPPORTED
        if c == R.MAV_CMD_NAV_TAKEOFF:
            # param7 is the altitude AMSL, taken as given (PX4 v1.16 has no minimum); NaN
            # leaves it to the navigator: MIS_TAKEOFF_ALT above the current altitude
            # (Navigator._takeoff_altitude, which also keeps a target below the vehicle at
            # its current altitude, as PX4's Takeoff::set_takeoff_position)
            target: float | None = None
            if math.isfinite(alt):
                alt_amsl = alt
                if frame not in (R.MAV_FRAME_GLOBAL, R.MAV_FRAME_GLOBAL_INT):
                    alt_amsl = alt + self.origin_alt + self.home_enu[2]
                target = float(alt_amsl - self.origin_alt)
            prev = self.nav.takeoff_alt
            self.nav.takeoff_alt = target
            if self.request_mode(NavState.AUTO_TAKEOFF, now, force_reentry=True):
                return R.MAV_RESULT_ACCEPTED
            self.nav.takeoff_alt = prev
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if c == R.MAV_CMD_NAV_LAND:
            if self.request_mode(NavState.AUTO_LAND, now):
                self.statustext(R.MAV_SEVERITY_INFO, "Landing at current position")
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if c == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self.request_mode(NavState.AUTO_RTL, now):
                self.statustext(R.MAV_SEVERITY_INFO, "Returning to launch")
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if c == R.MAV_CMD_DO_SET_MODE:
            base = int(p[0]) if math.isfinite(p[0]) else 0
            main = int(p[1]) if math.isfinite(p[1]) else 0
            sub = int(p[2]) if math.isfinite(p[2]) else 0
            return self._set_mode_request(base, main, sub, now)
        if c == R.MAV_CMD_DO_REPOSITION:
            flags = int(p[1]) if math.isfinite(p[1]) else 0
            if (flags & 1) == 0 or (flags & ~1) != 0:
                return R.MAV_RESULT_UNSUPPORTED
            if not self.global_valid(now):
                return R.MAV_RESULT_TEMPORARILY_REJECTED
            cur = self.est_enu()
            x, y = float(cur[0]), float(cur[1])
            if math.isfinite(lat) and math.isfinite(lon):
                x, y = self.enu_of_global(lat, lon)
            z = float(cur[2])
            if math.isfinite(alt):
                if frame in (R.MAV_FRAME_GLOBAL_RELATIVE_ALT, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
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
                return R.MAV_RESULT_ACCEPTED
            self.nav.reposition, self.nav.reposition_speed, self.nav.reposition_yaw = prev
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if c == R.MAV_CMD_DO_CHANGE_SPEED:
            kind = int(p[0]) if math.isfinite(p[0]) else 1
            speed = p[1]
            if not math.isfinite(speed):
                return R.MAV_RESULT_DENIED
            if speed < 0:  # −1: no change; −2: back to default
                if speed <= -2:
                    self.nav.speed = None
                return R.MAV_RESULT_ACCEPTED
            if kind in (0, 1):
                self.nav.speed = min(speed, self.params["MPC_XY_VEL_MAX"])
                self.nav.reposition_speed = None
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_DO_SET_ACTUATOR:
            if math.isfinite(p[6]) and round(p[6]) != 0:
                return R.MAV_RESULT_UNSUPPORTED  # only actuator set 0 (actuators 1-6) exists
            self._set_actuators(p[:6])
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_DO_SET_SERVO:
            if not (math.isfinite(p[0]) and math.isfinite(p[1])):
                return R.MAV_RESULT_DENIED
            self._set_servo(int(p[0]), int(p[1]))
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_REQUEST_MESSAGE:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            builder = telemetry.BUILDERS.get(mid)
            if mid == MAV.MAVLINK_MSG_ID_PARAM_VALUE:
                d = self.params.by_index(int(p[1]) if math.isfinite(p[1]) else -1)
                if d is None:
                    return R.MAV_RESULT_DENIED
                self.ack(c, R.MAV_RESULT_ACCEPTED, src)
                self._param_value(d.name)
                return None
            if builder is None:
                return R.MAV_RESULT_UNSUPPORTED
            msg = builder(self, now)
            if msg is None:
                return R.MAV_RESULT_TEMPORARILY_REJECTED
            self.ack(c, R.MAV_RESULT_ACCEPTED, src)
            self.send(msg)
            return None
        if c == R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.ack(c, R.MAV_RESULT_ACCEPTED, src)
            self.send(telemetry.autopilot_version(self, now))
            return None
        if c == R.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid not in STREAMABLE or mid not in telemetry.BUILDERS:
                return R.MAV_RESULT_UNSUPPORTED
            us = p[1]
            if not math.isfinite(us):
                return R.MAV_RESULT_DENIED
            if us < 0:
                self.intervals[mid] = None
            elif us == 0:
                rate = DEFAULT_STREAM_RATES.get(mid)
                self.intervals[mid] = None if rate is None else 1.0 / rate
            else:
                self.intervals[mid] = max(us * 1e-6, 1e-3)
            self.next_due[mid] = now
            self._next_any = now
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = int(p[0]) if math.isfinite(p[0]) else -1
            if mid not in telemetry.BUILDERS:
                return R.MAV_RESULT_UNSUPPORTED
            iv = self.intervals.get(mid)
            self.ack(c, R.MAV_RESULT_ACCEPTED, src)
            self.send(self.mav.message_interval_encode(mid, -1 if iv is None else int(iv * 1e6)))
            return None
        if c == R.MAV_CMD_MISSION_START:
            if not self.missions.plans[MISSION]:
                self.statustext(R.MAV_SEVERITY_CRITICAL, "Mission start denied! No valid mission")
                return R.MAV_RESULT_DENIED
            first = int(p[0]) if math.isfinite(p[0]) and p[0] >= 0 else None
            if first is not None and first >= len(self.missions.plans[MISSION]):
                return R.MAV_RESULT_DENIED
            if first is not None:
                self.set_mission_current(first)
            if self.request_mode(NavState.AUTO_MISSION, now) and (self.armed or self.arm(now)):
                return R.MAV_RESULT_ACCEPTED
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if c == R.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0]) if math.isfinite(p[0]) else -1
            return R.MAV_RESULT_ACCEPTED if self.set_current_item(seq, now) else R.MAV_RESULT_DENIED
        if c == R.MAV_CMD_DO_SET_HOME:
            if math.isfinite(p[0]) and p[0] > 0.5:
                if not self.global_valid(now):
                    return R.MAV_RESULT_TEMPORARILY_REJECTED
                self.set_home()
                return R.MAV_RESULT_ACCEPTED
            if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
                return R.MAV_RESULT_DENIED
            x, y = self.enu_of_global(lat, lon)
            self.home_enu = np.array([x, y, alt - self.origin_alt])
            self.home_set = True
            self._send_home()
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_DO_FLIGHTTERMINATION:
            if not (math.isfinite(p[0]) and p[0] > 0.5):
                return R.MAV_RESULT_DENIED
            if not self.armed:
                return R.MAV_RESULT_DENIED
            self.user_mode = NavState.TERMINATION
            self.statustext(R.MAV_SEVERITY_EMERGENCY, "Flight termination active")
            return R.MAV_RESULT_ACCEPTED
        if c == R.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            what = int(p[0]) if math.isfinite(p[0]) else -1
            if what == 0:
                return R.MAV_RESULT_ACCEPTED
            if what == 1 and not self.armed:
                self.ack(c, R.MAV_RESULT_ACCEPTED, src)
                self.reboot(now)
                return None
            return R.MAV_RESULT_DENIED
        return R.MAV_RESULT_UNSUPPORTED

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

    # -- modes -----------------------------------------------------------------------------------

    def offboard_signal(self, now: float) -> bool:
        return (
            self.offboard_last is not None
            and now - self.offboard_last < self.params["COM_OF_LOSS_T"]
        )

    def manual_signal(self, now: float) -> bool:
        return (
            self.manual_last is not None and now - self.manual_last < self.params["COM_RC_LOSS_T"]
        )

    def mode_can_run(self, state: NavState, now: float) -> str | None:
        """None if ``state`` can run now, else why not."""
        gv = self.global_valid(now)
        if state in (NavState.MANUAL, NavState.ALTCTL, NavState.STAB, NavState.ACRO):
            return "no manual control (the simulator has no RC)"
        if state == NavState.POSCTL:
            if not self.manual_signal(now):
                return "no manual control"
            return None if gv else "no valid position"
        if state == NavState.OFFBOARD:
            if not self.offboard_signal(now):
                return "no offboard signal"
            if self.offboard_sp is not None and self.offboard_sp[0] == "traj" and not gv:
                return "no valid position"
            return None
        if state in (NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF):
            return None if gv else "no valid global position"
        if state == NavState.AUTO_RTL:
            if not gv:
                return "no valid global position"
            return None if self.home_set else "no home position"
        if state == NavState.AUTO_MISSION:
            if not gv:
                return "no valid global position"
            if not self.home_set:
                return "no home position"
            return None if self.missions.plans[MISSION] else "no valid mission"
        if state in (NavState.AUTO_LAND, NavState.DESCEND):
            return None if self.uptime(now) >= self.boot.position else "estimator not ready"
        if state == NavState.TERMINATION:
            return None
        return "unsupported mode"

    def request_mode(self, state: NavState, now: float, force_reentry: bool = False) -> bool:
        """A commanded mode change (user intention). False (with a STATUSTEXT) if refused."""
        reason = self.mode_can_run(state, now)
        if reason is not None:
            self.statustext(
                MAV.MAV_SEVERITY_CRITICAL,
                f"Switching to {NAV_STATE_NAMES[state]} is currently not possible",
            )
            log.debug("vehicle %d: mode %s refused: %s", self.sys_id, state.name, reason)
            return False
        if any(f.action == ACT_TERMINATE for f in self.failsafes.values()):
            return False
        self.failsafes = {k: f for k, f in self.failsafes.items() if f.clear_when_condition_clears}
        if state == NavState.AUTO_MISSION and self.user_mode != NavState.AUTO_MISSION:
            self.mission_finished = False
        self.user_mode = state
        if force_reentry or state == NavState.OFFBOARD:
            self.nav.mode = None
        if state == NavState.OFFBOARD:
            self._apply_offboard()
        return True

    # -- arming ----------------------------------------------------------------------------------

    def estimator_ready(self, now: float) -> bool:
        """The estimator's start-up checks have passed (``BootTiming.prearm`` after boot).

        Before that the position and home already exist (from ``BootTiming.position``), as on
        PX4, but the GNSS checks that arming waits for have not passed yet.
        """
        return self.uptime(now) >= self.boot.prearm

    def health_failures(self, now: float) -> dict[int, str]:
        """The components failing their checks now: SYS_STATUS sensor bit → why.

        PX4's health-and-arming checks, in the one place both of their outputs come from:
        :func:`gcs.sim.telemetry.sys_status` reports a component healthy exactly when it is
        not here, and :meth:`prearm_failure` refuses arming for these same failures. So what a
        GCS is told is what arming does — MAVSDK's ``health()`` takes global position OK from
        SYS_STATUS's GPS bit (present and healthy), home OK from any HOME_POSITION, armable
        from the PREARM_CHECK bit: until the estimator is ready the GPS bit is unhealthy
        ("estimator not ready"), so "global position and home OK" is never shown while arming
        would be refused for it (PX4 files its GNSS arming checks under the GPS component).
        """
        S = MAV
        out: dict[int, str] = {}
        if not self.estimator_ready(now):
            out[S.MAV_SYS_STATUS_SENSOR_GPS] = "estimator not ready"
        elif not self.gps_fix(now):
            out[S.MAV_SYS_STATUS_SENSOR_GPS] = "no GPS fix"
        if not self._position_valid:
            out[S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL] = "no valid position"
        if self.phys.motor_failed[self.i]:
            out[S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS] = "motor failure detected"
        frac = self.battery_fraction()
        if frac <= self.params["BAT_CRIT_THR"]:
            out[S.MAV_SYS_STATUS_SENSOR_BATTERY] = f"battery critically low ({frac * 100:.0f}%)"
        outside = self.fence is not None and not self.fence.empty and not self._inside_fence()
        if self.fence_breached or outside:
            out[S.MAV_SYS_STATUS_GEOFENCE] = "vehicle outside geofence"
        return out

    def prearm_failure(self, now: float, state: NavState | None = None) -> str | None:
        """Why arming would be refused now in ``state`` (default: the current mode), or None.

        The component checks come from :meth:`health_failures` (what SYS_STATUS reports), the
        rest are about the mode and the links; the same answer is SYS_STATUS's PREARM_CHECK.
        """
        S = MAV
        state = self.user_mode if state is None else state
        failing = self.health_failures(now)
        if not self.estimator_ready(now):
            return failing[S.MAV_SYS_STATUS_SENSOR_GPS]
        if self.phys.crashed[self.i]:
            return "crash detected, reboot required"
        needs_pos = state not in (NavState.AUTO_LAND, NavState.DESCEND)
        if state == NavState.OFFBOARD and self.offboard_sp is not None:
            needs_pos = self.offboard_sp[0] == "traj"
        gps = failing.get(S.MAV_SYS_STATUS_SENSOR_GPS)
        if gps is not None and (needs_pos or self.params.int("COM_ARM_WO_GPS") == 0):
            return gps
        if not self.home_set and state in (NavState.AUTO_RTL, NavState.AUTO_MISSION):
            return "home position not set"
        for bit in (S.MAV_SYS_STATUS_SENSOR_BATTERY, S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS):
            if bit in failing:
                return failing[bit]
        if self.params.int("NAV_DLL_ACT") != 0 and self.gcs_lost:
            return "no connection to the ground station"
        if state in (NavState.AUTO_RTL, NavState.AUTO_LAND, NavState.DESCEND, NavState.TERMINATION):
            return f"not possible in {NAV_STATE_NAMES[state]} mode"
        reason = self.mode_can_run(state, now)
        if reason is not None:
            return f"{NAV_STATE_NAMES[state]} mode not available: {reason}"
        return failing.get(S.MAV_SYS_STATUS_GEOFENCE)

    def arm(self, now: float) -> bool:
        if self.armed:
            return True
        why = self.prearm_failure(now)
        if why is not None:
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, f"Arming denied: {why}")
            return False
        self.armed = True
        self.armed_t = now
        self.taken_off = False
        self.phys.reset_controller(self.i)
        self.nav.mode = None
        if self.params.int("COM_HOME_EN"):
            self.set_home()
        self.statustext(MAV.MAV_SEVERITY_INFO, "Armed by external command")
        return True

    def disarm(self, now: float, forced: bool = False, reason: str = "external command") -> bool:
        if not self.armed:
            return True
        landed = bool(self.phys.landed[self.i] or self.phys.pinned[self.i])
        if not landed and not forced:
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return False
        self.armed = False
        self.taken_off = False
        self.failsafes = {}
        self._set_pump(0.0)
        self.actuators = [float("nan")] * 6
        self.phys.set_off(self.i)
        if self.user_mode in (
            NavState.AUTO_TAKEOFF,
            NavState.AUTO_LAND,
            NavState.AUTO_RTL,
            NavState.DESCEND,
            NavState.TERMINATION,
        ):
            self.user_mode = NavState.AUTO_LOITER
        self.nav.mode = None
        self.statustext(MAV.MAV_SEVERITY_INFO, f"Disarmed by {reason}")
        return True

    def set_home(self) -> None:
        self.home_enu = self.est_enu().copy()
        self.home_yaw = float(self.phys.att[self.i, 2])
        self.home_set = True
        self._send_home()

    def _send_home(self) -> None:
        msg = telemetry.home_position(self, self.phys.t)
        if msg is not None and self.booted(self.phys.t):
            self.send(msg)

    # -- pump ------------------------------------------------------------------------------------

    def _set_pump(self, fraction: float) -> None:
        self.pump_cmd = float(np.clip(fraction, 0.0, 1.0))
        self.phys.pump[self.i] = self.pump_cmd if self.armed else 0.0

    def _set_actuators(self, values: list[float]) -> None:
        pump_idx = self.params.int("SPR_PUMP_ACT") - 1
        for k, v in enumerate(values[:6]):
            if math.isfinite(v):
                self.actuators[k] = float(np.clip(v, -1.0, 1.0))
                if k == pump_idx:
                    self._set_pump(max(0.0, float(v)))

    def _set_servo(self, servo: int, pwm: int) -> None:
        if 1 <= servo <= 16:
            self.servo_pwm[servo - 1] = int(pwm)
        if servo == self.params.int("SPR_PUMP_SRV"):
            lo, hi = self.params["SPR_PWM_MIN"], self.params["SPR_PWM_MAX"]
            self._set_pump((pwm - lo) / (hi - lo) if hi > lo else 0.0)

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

    # -- missions --------------------------------------------------------------------------------

    def _mission_msg(self, m: Any, t: str, src: tuple[int, int], now: float) -> None:
        if not self._for_me(m, "target_system", "target_component"):
            return
        mtype = int(getattr(m, "mission_type", MISSION) or MISSION)
        if t == "MISSION_COUNT":
            if mtype not in self.missions.plans:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_UNSUPPORTED, mtype)
                )
                return
            if m.count == 0:
                self._commit(mtype, [])
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_ACCEPTED, mtype)
                )
                return
            if m.count > 5000:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_NO_SPACE, mtype)
                )
                return
            self.upload = Upload(mtype, int(m.count), src, use_int=True, last_request=now)
            self._request_item()
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self.upload
            if up is None or up.mission_type != mtype or up.partner != src:
                return
            if t == "MISSION_ITEM":
                up.use_int = False
            if m.seq != up.expected:
                self._request_item()
                return
            up.items.append(MissionItem.from_msg(m, t == "MISSION_ITEM_INT"))
            up.retries = 0
            if up.expected < up.count:
                self._request_item()
                return
            result = validate(up.items, mtype)
            if result == MAV.MAV_MISSION_ACCEPTED:
                self._commit(mtype, up.items)
            self.upload = None
            self.send(self.mav.mission_ack_encode(src[0], src[1], result, mtype))
        elif t == "MISSION_REQUEST_LIST":
            plan = self.missions.plans.get(mtype)
            if plan is None:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_UNSUPPORTED, mtype)
                )
                return
            self.send(self.mav.mission_count_encode(src[0], src[1], len(plan), mtype))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            plan = self.missions.plans.get(mtype)
            if plan is None or not 0 <= m.seq < len(plan):
                self.send(
                    self.mav.mission_ack_encode(
                        src[0], src[1], MAV.MAV_MISSION_INVALID_SEQUENCE, mtype
                    )
                )
                return
            self.send(telemetry.mission_item(self, plan[m.seq], src, t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_ACK":
            pass  # end of a download
        elif t == "MISSION_CLEAR_ALL":
            if mtype == ALL_TYPES:
                for k in list(self.missions.plans):
                    self._commit(k, [])
            elif mtype in self.missions.plans:
                self._commit(mtype, [])
            self.send(self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_ACCEPTED, mtype))
        elif t == "MISSION_SET_CURRENT" and not self.set_current_item(int(m.seq), now):
            self.statustext(MAV.MAV_SEVERITY_ERROR, "Mission: invalid item")

    def _request_item(self) -> None:
        up = self.upload
        if up is None:
            return
        up.last_request = self.phys.t
        if up.use_int:
            msg = self.mav.mission_request_int_encode(
                up.partner[0], up.partner[1], up.expected, up.mission_type
            )
        else:
            msg = self.mav.mission_request_encode(
                up.partner[0], up.partner[1], up.expected, up.mission_type
            )
        self.send(msg)

    def _commit(self, mtype: int, items: list[MissionItem]) -> None:
        self.missions.replace(mtype, list(items))
        if mtype == MISSION:
            self.mission_current = 0
            self.mission_started = False
            self.mission_finished = False
            if self.nav_state == NavState.AUTO_MISSION:
                self.nav.mode = None
            self._send_mission_current()
        elif mtype == FENCE:
            self._rebuild_fence()

    def _rebuild_fence(self) -> None:
        items = self.missions.plans[FENCE]
        self.fence = Geofence(fence_zones(items), self.frame) if items else None
        self.fence_breached = False

    def set_current_item(self, seq: int, now: float) -> bool:
        if not 0 <= seq < len(self.missions.plans[MISSION]):
            return False
        self.set_mission_current(seq)
        self.mission_finished = False
        if self.nav_state == NavState.AUTO_MISSION:
            self.nav.restart_mission_at(seq, now)
        return True

    def set_mission_current(self, seq: int) -> None:
        changed = seq != self.mission_current
        self.mission_current = seq
        if changed:
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        if self.booted(self.phys.t):
            self.send(telemetry.mission_current(self, self.phys.t))

    def send_item_reached(self, seq: int) -> None:
        self.send(self.mav.mission_item_reached_encode(seq))

    def on_mission_finished(self) -> None:
        self.mission_finished = True
        self._send_mission_current()
        if self.user_mode == NavState.AUTO_MISSION and not self.phys.landed[self.i]:
            self.nav.reposition = None
            self.user_mode = NavState.AUTO_LOITER

    def mission_rtl(self) -> None:
        self.mission_finished = True
        self.user_mode = NavState.AUTO_RTL
        self.nav.mode = None

    def on_takeoff_done(self) -> None:
        if self.user_mode == NavState.AUTO_TAKEOFF:
            self.nav.reposition = None
            self.user_mode = NavState.AUTO_LOITER

    # -- offboard setpoints ------------------------------------------------------------------------

    def _offboard(self, kind: str, data: Any, now: float) -> None:
        self.offboard_last = now
        self.offboard_sp = (kind, data)
        if self.nav_state == NavState.OFFBOARD:
            self._apply_offboard()

    def _apply_offboard(self) -> None:
        if self.offboard_sp is None or not self.armed:
            return
        kind, d = self.offboard_sp
        if kind == "traj":
            pos, vel, acc, yaw, yawrate = d
            self.phys.set_traj(self.i, pos, vel, acc, yaw, yawrate)
        else:
            rot, thrust, rates = d
            self.phys.set_attitude(self.i, rot, thrust, rates)

    def _sp_local(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        frame = int(m.coordinate_frame)
        if frame not in (
            MAV.MAV_FRAME_LOCAL_NED,
            MAV.MAV_FRAME_LOCAL_OFFSET_NED,
            MAV.MAV_FRAME_BODY_NED,
            MAV.MAV_FRAME_BODY_OFFSET_NED,
        ):
            return
        ned_p = _masked([m.x, m.y, m.z], tm, 0)
        ned_v = _masked([m.vx, m.vy, m.vz], tm, 3)
        ned_a = _masked([m.afx, m.afy, m.afz], tm, 6)
        if tm & MAV.POSITION_TARGET_TYPEMASK_FORCE_SET:
            ned_a = np.full(3, np.nan)
        yaw_ned = float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
        yawrate = (
            float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
        )
        if not (np.isfinite(ned_p).any() or np.isfinite(ned_v).any() or np.isfinite(ned_a).any()):
            return
        pos = _ned_to_enu(ned_p)
        vel = _ned_to_enu(ned_v)
        acc = _ned_to_enu(ned_a)
        psi = float(self.phys.att[self.i, 2])
        if frame in (MAV.MAV_FRAME_BODY_NED, MAV.MAV_FRAME_BODY_OFFSET_NED):
            # body x forward, y right: NED (f, r) → ENU via the heading
            vel = _body_to_enu(ned_v, psi)
            acc = _body_to_enu(ned_a, psi)
            if frame == MAV.MAV_FRAME_BODY_OFFSET_NED:
                pos = _body_to_enu(ned_p, psi)
        if frame in (MAV.MAV_FRAME_LOCAL_OFFSET_NED, MAV.MAV_FRAME_BODY_OFFSET_NED):
            pos = pos + self.est_enu()
        self._offboard("traj", (pos, vel, acc, _yaw_ned_to_enu(yaw_ned), -yawrate), now)

    def _sp_global(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        frame = int(m.coordinate_frame)
        if frame not in (
            MAV.MAV_FRAME_GLOBAL_INT,
            MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            MAV.MAV_FRAME_GLOBAL,
            MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ):
            return
        pos = np.full(3, np.nan)
        if not tm & (MAV.POSITION_TARGET_TYPEMASK_X_IGNORE | MAV.POSITION_TARGET_TYPEMASK_Y_IGNORE):
            pos[0], pos[1] = self.enu_of_global(m.lat_int * 1e-7, m.lon_int * 1e-7)
        if not tm & MAV.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            if frame in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL):
                pos[2] = float(m.alt) - self.origin_alt
            else:
                pos[2] = float(m.alt) + self.home_enu[2]
        vel = _ned_to_enu(_masked([m.vx, m.vy, m.vz], tm, 3))
        acc = _ned_to_enu(_masked([m.afx, m.afy, m.afz], tm, 6))
        if tm & MAV.POSITION_TARGET_TYPEMASK_FORCE_SET:
            acc = np.full(3, np.nan)
        if not (np.isfinite(pos).any() or np.isfinite(vel).any() or np.isfinite(acc).any()):
            return
        yaw_ned = float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
        yawrate = (
            float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
        )
        self._offboard("traj", (pos, vel, acc, _yaw_ned_to_enu(yaw_ned), -yawrate), now)

    def _sp_attitude(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        rot = None
        if not tm & MAV.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = np.asarray(m.q, dtype=float)
            if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
                return
            rot = _P_ENU_NED @ rotation_from_quat(q) @ _F_FLU_FRD
        frd = [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate]
        rates = np.array(
            [float(frd[k]) if not tm & (1 << k) else np.nan for k in range(3)]
        ) * np.array([1.0, -1.0, -1.0])
        if rot is None and not np.isfinite(rates).any():
            return
        if tm & MAV.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            thrust = float(self.phys.thrust_norm[self.i])
        else:
            thrust = float(m.thrust)
            if not math.isfinite(thrust):
                return
        self._offboard("att", (rot, thrust, rates if np.isfinite(rates).any() else None), now)

    # -- faults ------------------------------------------------------------------------------------

    def inject(self, spec: FaultSpec, now: float) -> None:
        self.faults.add(spec, now)

    def clear_faults(self, kind: FaultKind | None = None) -> None:
        self.faults.clear(kind)
        if kind in (None, FaultKind.MOTOR_FAILURE):
            self.phys.motor_failed[self.i] = 0

    def refill(self, tank_l: float | None = None, battery: float | None = None) -> None:
        cap = float(self.phys.tank_capacity[self.i])
        self.phys.tank_l[self.i] = cap if tank_l is None else float(np.clip(tank_l, 0.0, cap))
        if battery is not None:
            self.phys.battery_wh[self.i] = (
                float(np.clip(battery, 0.0, 1.0)) * self.vehicle.battery_wh
            )
            self.battery_warning = 0
        self.tank_empty_reported = False

    def _apply_one_shot_faults(self, now: float) -> None:
        for spec in self.faults.due_once(now):
            if spec.kind == FaultKind.LOW_BATTERY:
                self.phys.battery_wh[self.i] = spec.effective_value * self.vehicle.battery_wh
            elif spec.kind == FaultKind.EMPTY_TANK:
                self.phys.tank_l[self.i] = 0.0
            elif spec.kind == FaultKind.MOTOR_FAILURE:
                self.phys.motor_failed[self.i] = int(spec.effective_value)
        self.faults.prune(now)

    # -- the navigation tick -----------------------------------------------------------------------

    def tick(self, now: float, dt: float) -> None:
        """Commander + navigator at the navigation rate (50 Hz)."""
        self._apply_one_shot_faults(now)
        gps_ok = self.gps_fix(now)
        if not gps_ok and self.uptime(now) >= self.boot.position:
            if self.gps_lost_since is None:
                self.gps_lost_since = now
                self.statustext(MAV.MAV_SEVERITY_WARNING, "GPS fix lost")
        elif gps_ok and self.gps_lost_since is not None:
            self.gps_lost_since = None
            self.statustext(MAV.MAV_SEVERITY_INFO, "GPS fix regained")
        self._position_valid = self.global_valid(now)
        if not self.home_set and self._position_valid:
            self.set_home()
        # links
        hb_age = math.inf if self.gcs_last_hb is None else now - self.gcs_last_hb
        if not self.gcs_lost and hb_age > self.params["COM_DL_LOSS_T"]:
            self.gcs_lost = True
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Connection to ground station lost")
        self._monitor(now)
        self._failsafe(now)
        self._auto_disarm(now)
        # retries of a stalled upload
        up = self.upload
        if up is not None and now - up.last_request > REQUEST_RETRY_S:
            up.retries += 1
            if up.retries > REQUEST_RETRIES:
                self.upload = None
            else:
                self._request_item()
        # navigation
        state = self.nav_state
        if not self.armed or state == NavState.TERMINATION or self.phys.crashed[self.i]:
            self.phys.set_off(self.i)
            if not self.armed:
                self.nav.mode = None
        elif state == NavState.OFFBOARD:
            self.nav.mode = NavState.OFFBOARD
            self._apply_offboard()
        else:
            if state == NavState.AUTO_MISSION:
                self.mission_started = True
            self.nav.update(state, now, dt)
        self.phys.pump[self.i] = self.pump_cmd if self.armed else 0.0

    def _monitor(self, now: float) -> None:
        """Land detector events, geofence, battery and tank levels."""
        landed = bool(self.phys.landed[self.i])
        if self.armed and landed != self._was_landed:
            if landed:
                self.statustext(MAV.MAV_SEVERITY_INFO, "Landing detected")
            else:
                self.statustext(MAV.MAV_SEVERITY_INFO, "Takeoff detected")
                self.taken_off = True
                if self.params.int("COM_HOME_EN"):
                    self.set_home()
        if landed and not self._was_landed:
            self._landed_since = now
        self._was_landed = landed
        if self.phys.crashed[self.i] and not self.crash_reported:
            self.crash_reported = True
            self.statustext(MAV.MAV_SEVERITY_EMERGENCY, "Crash detected, motors stopped")
        # geofence at 10 Hz
        if now - self._last_fence_check >= 0.1:
            self._last_fence_check = now
            inside = self._inside_fence()
            if not inside and not self.fence_breached and self.armed and not landed:
                self.fence_breached = True
                self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Geofence breached")
            elif inside and self.fence_breached:
                self.fence_breached = False
        # battery levels
        frac = self.battery_fraction()
        level = 0
        if frac <= self.params["BAT_EMERGEN_THR"]:
            level = 3
        elif frac <= self.params["BAT_CRIT_THR"]:
            level = 2
        elif frac <= self.params["BAT_LOW_THR"]:
            level = 1
        if level > self.battery_warning:
            text = {
                1: "Low battery level! Return advised",
                2: "Critical battery level! Land or return",
                3: "Emergency battery level! Land immediately",
            }[level]
            self.statustext(
                MAV.MAV_SEVERITY_CRITICAL if level > 1 else MAV.MAV_SEVERITY_WARNING, text
            )
        self.battery_warning = level
        if self.phys.tank_l[self.i] <= 0.0 and not self.tank_empty_reported:
            self.tank_empty_reported = True
            self.statustext(MAV.MAV_SEVERITY_WARNING, "Spray tank empty")

    def _inside_fence(self) -> bool:
        p = self.est_enu()
        if (
            self.fence is not None
            and not self.fence.empty
            and not self.fence.contains(float(p[0]), float(p[1]))
        ):
            return False
        hmax = self.params["GF_MAX_HOR_DIST"]
        if hmax > 0 and float(np.hypot(*(p[:2] - self.home_enu[:2]))) > hmax:
            return False
        vmax = self.params["GF_MAX_VER_DIST"]
        return not (vmax > 0 and float(p[2] - self.home_enu[2]) > vmax)

    def _conditions(self, now: float) -> dict[str, tuple[int, bool, NavState | None]]:
        """Active failsafe conditions: cause → (action, clears when it clears, user fallback)."""
        out: dict[str, tuple[int, bool, NavState | None]] = {}
        if not self.armed:
            return out
        um = self.user_mode
        p = self.params
        if um == NavState.OFFBOARD and not self.offboard_signal(now):
            act = p.int("COM_OBL_RC_ACT")
            if act in (0, 1, 2):
                # PX4 v1.16: a manual mode without manual control cannot run, and its
                # fallbacks end in Land where the vehicle is (seen on SITL: it landed in the
                # crop), not in Return
                manual = self.manual_signal(now)
                fallback = NavState.POSCTL if manual else NavState.AUTO_LAND
                action = ACT_HOLD if manual else ACT_LAND
            else:
                action, fallback = {
                    3: (ACT_RTL, NavState.AUTO_RTL),
                    4: (ACT_LAND, NavState.AUTO_LAND),
                    5: (ACT_HOLD, NavState.AUTO_LOITER),
                    6: (ACT_TERMINATE, NavState.TERMINATION),
                    7: (ACT_DISARM, None),
                }.get(act, (ACT_RTL, NavState.AUTO_RTL))
            out["offboard"] = (action, False, fallback)
        dll = p.int("NAV_DLL_ACT")
        if dll in (1, 2, 3, 5, 6) and self.gcs_lost and self.gcs_last_hb is not None:
            exc = p.int("COM_DLL_EXCEPT")
            excepted = (
                (um == NavState.AUTO_MISSION and exc & 1)
                or (
                    um in (NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF, NavState.AUTO_RTL)
                    and exc & 2
                )
                or (um == NavState.OFFBOARD and exc & 4)
                or um == NavState.AUTO_LAND
            )
            if not excepted:
                action = {1: ACT_HOLD, 2: ACT_RTL, 3: ACT_LAND, 5: ACT_TERMINATE, 6: ACT_DISARM}[
                    dll
                ]
                out["gcs"] = (action, False, None)
        if um == NavState.POSCTL and not self.manual_signal(now):
            rcl = p.int("NAV_RCL_ACT")
            action = {1: ACT_HOLD, 2: ACT_RTL, 3: ACT_LAND, 5: ACT_TERMINATE, 6: ACT_DISARM}.get(
                rcl, ACT_HOLD
            )
            out["manual"] = (action, False, None)
        if self.fence_breached:
            gf = p.int("GF_ACTION")
            action = {1: ACT_WARN, 2: ACT_HOLD, 3: ACT_RTL, 4: ACT_TERMINATE, 5: ACT_LAND}.get(gf)
            if action is not None:
                out["geofence"] = (action, False, None)
        if self.battery_warning >= 2:
            lba = p.int("COM_LOW_BAT_ACT")
            if self.battery_warning == 2:
                action = {2: ACT_LAND, 3: ACT_RTL}.get(lba, ACT_WARN)
            else:
                action = {2: ACT_LAND, 3: ACT_LAND}.get(lba, ACT_WARN)
            out[f"battery{self.battery_warning}"] = (action, False, None)
        needs_pos = um in (
            NavState.AUTO_LOITER,
            NavState.AUTO_TAKEOFF,
            NavState.AUTO_RTL,
            NavState.AUTO_MISSION,
            NavState.POSCTL,
        ) or (
            um == NavState.OFFBOARD
            and self.offboard_sp is not None
            and self.offboard_sp[0] == "traj"
        )
        if needs_pos and not self._position_valid:
            out["position"] = (ACT_DESCEND, True, None)
        return out

    def _failsafe(self, now: float) -> None:
        conds = self._conditions(now)
        for cause, (action, clears, fallback) in conds.items():
            if cause not in self.failsafes:
                self.failsafes[cause] = Failsafe(cause, action, now, clears, fallback)
                self._announce_failsafe(cause, action)
        for cause, f in list(self.failsafes.items()):
            if cause not in conds and (f.clear_when_condition_clears or cause == "offboard"):
                del self.failsafes[cause]
        delay = max(self.params["COM_FAIL_ACT_T"], 0.0)
        # offboard loss: after the hold delay, the fallback becomes the user's mode
        ob = self.failsafes.get("offboard")
        if ob is not None and now - ob.triggered >= delay:
            del self.failsafes["offboard"]
            if ob.action == ACT_DISARM:
                self.disarm(now, forced=True, reason="failsafe")
                return
            if ob.to_user_mode is not None:
                self.user_mode = ob.to_user_mode
                self.nav.mode = None
        active = [f for f in self.failsafes.values() if f.action > ACT_WARN]
        state = self.user_mode
        if state == NavState.TERMINATION:  # commanded termination is final
            active = []
        if active:
            worst = max(active, key=lambda f: f.action)
            if worst.action == ACT_DISARM:
                self.disarm(now, forced=True, reason="failsafe")
                return
            target = _ACTION_STATE[worst.action]
            delayed = worst.action in (ACT_RTL, ACT_LAND) or worst.cause == "offboard"
            if delayed and now - worst.triggered < delay and self._position_valid:
                target = NavState.AUTO_LOITER
            if target in (NavState.AUTO_LOITER, NavState.AUTO_RTL) and not self._position_valid:
                target = NavState.DESCEND
            state = target
        key = (state, worst.cause if active else None)
        if key != self._fs_key:
            # a failsafe (or its end) re-enters the mode: a failsafe Hold brakes where it is,
            # it does not carry on to an earlier reposition target
            if active and state == NavState.AUTO_LOITER:
                self.nav.reposition = None
            if key[1] != self._fs_key[1]:
                self.nav.mode = None
            self._fs_key = key
        self.nav_state = state

    def _announce_failsafe(self, cause: str, action: int) -> None:
        what = {
            "offboard": "no offboard signal",
            "gcs": "no connection to the GCS",
            "manual": "manual control lost",
            "geofence": "geofence breach",
            "battery2": "critical battery",
            "battery3": "emergency battery",
            "position": "no global position",
        }.get(cause, cause)
        delay = self.params["COM_FAIL_ACT_T"]
        if action in (ACT_RTL, ACT_LAND) or cause == "offboard":
            text = f"Failsafe: {what}, Hold then {_ACTION_NAME[action]} in {delay:.0f}s"
        else:
            text = f"Failsafe: {what}, {_ACTION_NAME[action]}"
        self.statustext(MAV.MAV_SEVERITY_CRITICAL, text)

    def _auto_disarm(self, now: float) -> None:
        if not self.armed:
            return
        landed = bool(self.phys.landed[self.i])
        if self.phys.crashed[self.i] and self.phys.pinned[self.i]:
            self.disarm(now, forced=True, reason="crash")
            return
        if self.taken_off:
            amid_mission = self.nav_state == NavState.AUTO_MISSION and not self.mission_finished
            t_land = self.params["COM_DISARM_LAND"]
            if landed and not amid_mission and t_land > 0 and now - self._landed_since >= t_land:
                self.disarm(now, reason="landing")
        else:
            t_pre = self.params["COM_DISARM_PRFLT"]
            if t_pre > 0 and now - self.armed_t >= t_pre and landed:
                self.disarm(now, reason="auto preflight disarming")

    # -- telemetry ---------------------------------------------------------------------------------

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
                    for msg in telemetry.tank_values(self, now):
                        self.send(msg)
                else:
                    builder = telemetry.BUILDERS.get(mid)
                    msg = None if builder is None else builder(self, now)
                    if msg is not None:
                        self.send(msg)
            if due < nxt:
                nxt = due
        self._next_any = nxt

    # -- snapshot ----------------------------------------------------------------------------------

    def snapshot(self, now: float) -> dict[str, Any]:
        """A JSON-friendly view of the vehicle (for tests and the control interface)."""
        lat, lon, alt = self.est_global()
        p = self.phys
        i = self.i
        return {
            "instance": self.instance,
            "sys_id": self.sys_id,
            "armed": self.armed,
            "mode": NAV_STATE_NAMES[self.nav_state],
            "user_mode": NAV_STATE_NAMES[self.user_mode],
            "landed": bool(p.landed[i]),
            "crashed": bool(p.crashed[i]),
            "lat": lat,
            "lon": lon,
            "alt_amsl": alt,
            "alt_rel": float(p.est_p[i, 2] - self.home_enu[2]),
            "enu_true": [float(v) for v in p.p[i]],
            "enu_est": [float(v) for v in p.est_p[i]],
            "vel_enu": [float(v) for v in p.v[i]],
            "yaw_enu": float(p.att[i, 2]),
            "tank_l": float(p.tank_l[i]),
            "tank_capacity_l": float(p.tank_capacity[i]),
            "pump": float(p.pump[i]),
            "mass_kg": float(p.mass()[i]),
            "battery": self.battery_fraction(),
            "home_enu": [float(v) for v in self.home_enu],
            "home_set": self.home_set,
            "failsafes": sorted(self.failsafes),
            "faults": self.faults.describe(now),
            "mission_current": self.mission_current,
            "mission_count": len(self.missions.plans[MISSION]),
            "mission_finished": self.mission_finished,
            "fence_breached": self.fence_breached,
            "gcs_connected": not self.gcs_lost,
            "offboard_signal": self.offboard_signal(now),
            "peer": list(self.peer) if self.peer else None,
            "rx_packets": self.rx_packets,
            "rx_errors": self.rx_errors,
            "tx_packets": self.tx_packets,
            "prearm": self.prearm_failure(now),
            "uptime": self.uptime(now),
        }

    _position_valid: bool = False


def _cstr(v: Any) -> str:
    if isinstance(v, bytes):
        v = v.decode("ascii", "replace")
    return str(v).split("\x00", 1)[0]


def _masked(vals: list[float], mask: int, shift: int) -> np.ndarray:
    return np.array(
        [float(v) if not mask & (1 << (shift + k)) else np.nan for k, v in enumerate(vals)]
    )


def _ned_to_enu(v: np.ndarray) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]])


def _body_to_enu(v: np.ndarray, psi: float) -> np.ndarray:
    """(forward, right, down) in the heading frame → ENU (NaN preserved per axis)."""
    f, r, d = v
    c, s = math.cos(psi), math.sin(psi)
    return np.array([f * c + r * s, f * s - r * c, -d])


def _yaw_ned_to_enu(y: float) -> float:
    if not math.isfinite(y):
        return float("nan")
    return (math.pi / 2 - y + math.pi) % (2 * math.pi) - math.pi
