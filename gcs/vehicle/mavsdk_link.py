"""MAVSDK v4 (native binding) backend of :class:`gcs.vehicle.link.VehicleLink`.

One :class:`MavsdkHub` holds the process's single ``Mavsdk`` object (ground-station identity);
each :class:`MavsdkLink` adds its URL to it and claims the first *new* autopilot system that
appears (or the one with the given ``sys_id``); plugins are made per system (``Action``,
``Offboard``, ``Telemetry``, ``Param``, ``MissionRaw``, ``MavlinkDirect``). MAVSDK's calls are
blocking C calls, so commands run in ``asyncio.to_thread``; telemetry arrives on MAVSDK's own
threads through subscriptions and is folded into the same :class:`TelemetryTracker` as the
pymavlink backend. Connects through one hub are serialised (claiming "the new system" needs it).

Mapping (where MAVSDK's API decides):
- modes: Hold/RTL/Land through ``Action``; offboard through ``Offboard.start/stop``
  (MAVSDK itself refuses to start without a setpoint);
- takeoff: ``Action.set_takeoff_altitude`` (PX4's MIS_TAKEOFF_ALT) then ``Action.takeoff``;
- pump: ``Action.set_actuator(1, value)``, i.e. DO_SET_ACTUATOR with the pump's index
  (gcs.sim's SPR_PUMP_ACT = 1), the same command the pymavlink backend sends;
- global setpoint: ``Offboard.set_position_global`` (relative to home) carries position and yaw
  only: MAVSDK's global setpoint type has no velocity/acceleration feed-forward, so the
  trajectory's feed-forward is dropped on this backend (documented limit);
- attitude: ``Offboard.set_attitude`` takes Euler degrees + thrust, converted from the
  quaternion (ZYX, FRD→NED);
- parameters: the type is learnt by reading (float, or int on WRONG_TYPE) and cached, then
  the typed setter is used (MAVSDK handles PX4's byte-wise encoding);
- tank level, pump, wind estimate and heartbeats: ``MavlinkDirect`` subscriptions
  (NAMED_VALUE_FLOAT, WIND_COV, HEARTBEAT), their rates asked for with
  SET_MESSAGE_INTERVAL sent through ``MavlinkDirect`` (10 Hz and 1 Hz).

Recording limit. MAVSDK owns the sockets, so its .tlog records what this backend sees, not the
wire. Received: every message MAVSDK parsed, delivered as JSON by ``MavlinkDirect`` and
**re-encoded** with pymavlink (same fields and source ids; fresh sequence numbers and CRC; JSON
null → NaN). Sent: MAVSDK's raw-bytes hook (with a ``raw://`` connection added) yields only
its *broadcast* packets (its HEARTBEAT, PING) — exact bytes; messages MAVSDK addresses to a
system are not exposed, so each offboard setpoint is recorded as the
SET_POSITION_TARGET_GLOBAL_INT MAVSDK sends for it (encoded here, source 245/190), and commands
(arm, mode, takeoff, pump, parameters, mission items) appear only through their replies
(COMMAND_ACK, PARAM_VALUE, MISSION_ACK). The pymavlink backend records the exact wire both ways.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

from mavsdk import Autopilot, ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action.action import Action, ActionError
from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage
from mavsdk.plugins.mission_raw.mission_raw import MissionItem as RawItem
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw, MissionRawError
from mavsdk.plugins.offboard.offboard import (
    AccelerationNed,
    Attitude,
    Offboard,
    OffboardError,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityNedYaw,
)
from mavsdk.plugins.param.param import Param, ParamError, ParamResult
from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry
from pymavlink.dialects.v20 import common as mav

from gcs.geo import LocalFrame
from gcs.vehicle.autopilot import PX4, ArduPilot, AutopilotBehaviour, Mode
from gcs.vehicle.link import Identity, LinkError, MissionItem, PositionSetpoint, VehicleLink
from gcs.vehicle.telemetry import TelemetryTracker, VehicleState
from gcs.vehicle.tlog import TlogWriter

_MODES = {
    FlightMode.HOLD: Mode.HOLD,
    FlightMode.OFFBOARD: Mode.OFFBOARD,
    FlightMode.RETURN_TO_LAUNCH: Mode.RTL,
    FlightMode.LAND: Mode.LAND,
    FlightMode.TAKEOFF: Mode.TAKEOFF,
    FlightMode.MISSION: Mode.MISSION,
    FlightMode.MANUAL: Mode.MANUAL,
}

MAV_CMD_SET_MESSAGE_INTERVAL = 511
NAMED_VALUE_FLOAT_ID = 251
WIND_COV_ID = 231
# PX4's navigator took a MIS_TAKEOFF_ALT written less than this before NAV_TAKEOFF too late
TAKEOFF_PARAM_SETTLE_S = 1.5


class MavsdkHub:
    """The single ``Mavsdk`` instance of the process (or of one mission) and its tlog."""

    def __init__(self, tlog: TlogWriter | None = None) -> None:
        self.mavsdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        self.tlog = tlog
        self.claimed: set[int] = set()
        self.lock = asyncio.Lock()
        self._encoder = mav.MAVLink(None)
        self._enc_lock = threading.Lock()
        self.reencode_failures = 0
        self.reencode_errors: dict[str, str] = {}
        if tlog is not None:
            # MAVSDK hands out the bytes it sends only with a raw:// connection present
            self.mavsdk.add_any_connection("raw://")
            self.mavsdk.subscribe_raw_bytes_to_be_sent(lambda b: tlog.write(bytes(b)))

    def record_received(self, msg: Any) -> None:
        """Re-encode a MavlinkDirect message into the tlog (see the module's recording limit)."""
        if self.tlog is None:
            return
        try:
            cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{msg.message_name}")]
            fields = json.loads(msg.fields_json)
            args = []
            for name in cls.fieldnames:
                v = fields.get(name, 0)
                if isinstance(v, str):
                    v = v.encode()
                elif v is None:  # JSON has no NaN: MAVSDK writes null
                    v = math.nan
                elif isinstance(v, list):
                    v = [math.nan if x is None else x for x in v]
                args.append(v)
            m = cls(*args)
            with self._enc_lock:
                self._encoder.srcSystem = msg.system_id
                self._encoder.srcComponent = msg.component_id
                buf = m.pack(self._encoder)
            self.tlog.write(bytes(buf))
        except Exception as e:  # a message we cannot re-encode is counted, not fatal
            self.reencode_failures += 1
            self.reencode_errors[msg.message_name] = repr(e)

    def record_sent(self, m: Any) -> None:
        """Encode a message this backend asked MAVSDK to send (as the GCS, 245/190)."""
        if self.tlog is None:
            return
        with self._enc_lock:
            self._encoder.srcSystem, self._encoder.srcComponent = 245, 190
            buf = m.pack(self._encoder)
        self.tlog.write(bytes(buf))

    def close(self) -> None:
        self.mavsdk.destroy()
        if self.tlog is not None:
            self.tlog.close()


class MavsdkLink(VehicleLink):
    """One vehicle over MAVSDK (``udpin://``, ``udpout://``, ``tcpout://``, ``serial://``)."""

    def __init__(
        self,
        hub: MavsdkHub,
        url: str,
        frame: LocalFrame | None = None,
        sys_id: int | None = None,
        history_len: int = 600,
    ) -> None:
        self.hub = hub
        self.url = url
        self.sys_id = sys_id
        self.tracker = TelemetryTracker(frame=frame, history_len=history_len)
        self.behaviour: AutopilotBehaviour = PX4()
        self.system: Any = None
        self._conn: Any = None
        self._home_amsl = math.nan
        self._ptypes: dict[str, str] = {}
        self._written: dict[str, float] = {}  # parameter → time.monotonic() of its last write

    async def connect(self, timeout: float = 10.0) -> None:
        async with self.hub.lock:
            m = self.hub.mavsdk
            before = {s.get_system_id() for s in m.get_systems()}
            self._conn = await asyncio.to_thread(m.add_any_connection_with_handle, self.url)
            loop = asyncio.get_running_loop()
            deadline = loop.time() + timeout
            while self.system is None:
                for s in m.get_systems():
                    sid = s.get_system_id()
                    fresh = sid not in before if self.sys_id is None else sid == self.sys_id
                    if fresh and sid not in self.hub.claimed and s.has_autopilot():
                        self.system, self.sys_id = s, sid
                        self.hub.claimed.add(sid)
                        break
                if self.system is None:
                    if loop.time() > deadline:
                        raise LinkError(f"{self.url}: no autopilot within {timeout} s")
                    await asyncio.sleep(0.05)
        s = self.system
        self.action, self.offboard = Action(s), Offboard(s)
        self.telemetry, self.param = Telemetry(s), Param(s)
        self.mission_raw, self.direct = MissionRaw(s), MavlinkDirect(s)
        self._subscribe()
        await self._trim_rates()

    async def _trim_rates(self) -> None:
        """Lower the subscribed streams to what the state needs (as the pymavlink link does):
        every message MAVSDK hands to Python costs the GIL that the setpoint stream needs."""
        tel = self.telemetry
        for setter, hz in (
            (tel.set_rate_position, 20.0),
            (tel.set_rate_velocity_ned, 20.0),
            (tel.set_rate_attitude_euler, 10.0),
        ):
            with contextlib.suppress(Exception):  # refused or unsupported: keep the default
                await asyncio.to_thread(setter, hz)
        # Streams MAVSDK has no setter for, asked as the pymavlink link asks for them
        # (SET_MESSAGE_INTERVAL through MavlinkDirect; no ack is read: a refusal keeps the
        # autopilot's default): the pump and tank report at 10 Hz, for the as-applied map
        # (PX4's 1 Hz is 4 m of lane), and the wind estimate at 1 Hz, for the wind limit.
        for msg_id, hz in ((NAMED_VALUE_FLOAT_ID, 10.0), (WIND_COV_ID, 1.0)):
            with contextlib.suppress(Exception):
                await asyncio.to_thread(self._set_message_interval, msg_id, hz)

    def _set_message_interval(self, msg_id: int, hz: float) -> None:
        fields = {
            "target_system": int(self.sys_id or 0),
            "target_component": 1,
            "command": MAV_CMD_SET_MESSAGE_INTERVAL,
            "confirmation": 0,
            "param1": float(msg_id),
            "param2": 1e6 / hz,
            **{f"param{k}": 0.0 for k in range(3, 8)},
        }
        msg = MavlinkMessage(
            message_name="COMMAND_LONG",
            system_id=0,
            component_id=0,
            target_system_id=int(self.sys_id or 0),
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        self.direct.send_message(msg)

    def _subscribe(self) -> None:
        tel, tr = self.telemetry, self.tracker

        def pos(p: Any, _: Any) -> None:
            tr.update(
                lat=p.latitude_deg,
                lon=p.longitude_deg,
                alt_amsl=p.absolute_altitude_m,
                alt_rel=p.relative_altitude_m,
            )

        tel.subscribe_position(pos)
        tel.subscribe_velocity_ned(
            lambda v, _: tr.update(velocity_enu=(v.east_m_s, v.north_m_s, -v.down_m_s))
        )
        tel.subscribe_attitude_euler(
            lambda a, _: tr.update(
                attitude=(
                    math.radians(a.roll_deg),
                    -math.radians(a.pitch_deg),
                    math.remainder(math.pi / 2 - math.radians(a.yaw_deg), 2 * math.pi),
                )
            )
        )
        tel.subscribe_flight_mode(lambda f, _: tr.update(mode=str(_MODES.get(f, Mode.UNKNOWN))))
        tel.subscribe_armed(lambda a, _: tr.update(armed=bool(a)))
        tel.subscribe_health(lambda h, _: tr.update(armable=bool(h.is_armable)))
        tel.subscribe_in_air(lambda a, _: tr.update(in_air=bool(a)))
        tel.subscribe_battery(
            lambda b, _: tr.update(battery_pct=b.remaining_percent, battery_v=b.voltage_v)
        )
        tel.subscribe_gps_info(
            lambda g, _: tr.update(gps_fix=int(g.fix_type), satellites=g.num_satellites)
        )

        def home(h: Any, _: Any) -> None:
            self._home_amsl = h.absolute_altitude_m
            tr.update(home=(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m))

        tel.subscribe_home(home)

        def nvf(msg: Any, _: Any) -> None:
            f = json.loads(msg.fields_json)
            name = str(f.get("name", "")).rstrip("\x00")
            if name == "TANK_L":
                tr.update(tank_l=float(f["value"]))
            elif name == "PUMP":
                tr.update(pump=float(f["value"]))

        def any_msg(msg: Any, _: Any) -> None:
            if msg.system_id != self.sys_id:
                return
            self.hub.record_received(msg)
            if msg.component_id != 1:
                return
            if msg.message_name == "HEARTBEAT":
                tr.heartbeat(sys_id=self.sys_id, autopilot=self.behaviour.name)
            elif msg.message_name == "NAMED_VALUE_FLOAT":
                nvf(msg, None)
            elif msg.message_name == "WIND_COV":  # NED: x north, y east, z down
                f = json.loads(msg.fields_json)
                tr.update(wind_enu=(float(f["wind_y"]), float(f["wind_x"]), -float(f["wind_z"])))

        if self.hub.tlog is not None:
            self.direct.subscribe_message("", any_msg)
        else:
            self.direct.subscribe_message("HEARTBEAT", any_msg)
            self.direct.subscribe_message("NAMED_VALUE_FLOAT", any_msg)
            self.direct.subscribe_message("WIND_COV", any_msg)

    def state(self) -> VehicleState:
        return self.tracker.snapshot()

    def history(self) -> Sequence[VehicleState]:
        return self.tracker.history_states()

    async def identify(self, timeout: float = 5.0) -> Identity:
        if self.system is None:
            raise LinkError(f"{self.url}: not connected")
        ap = await asyncio.to_thread(self.system.autopilot_type)
        self.behaviour = ArduPilot() if ap == Autopilot.ARDUPILOT else PX4()
        vt = await asyncio.to_thread(self.system.vehicle_type)
        self.tracker.update(sys_id=self.sys_id, autopilot=self.behaviour.name)
        return Identity(int(self.sys_id or 0), 1, self.behaviour.name, int(vt), None)

    async def _call(self, fn: Any, *args: Any) -> bool:
        try:
            await asyncio.to_thread(fn, *args)
            return True
        except (ActionError, OffboardError, MissionRawError) as e:
            self.last_error = str(e)
            return False

    async def arm(self) -> bool:
        return await self._call(self.action.arm)

    async def disarm(self) -> bool:
        return await self._call(self.action.disarm)

    async def takeoff(self, rel_alt: float) -> bool:
        """Action.takeoff climbs to MIS_TAKEOFF_ALT: it is checked (the mission writes it at
        preflight) and, where it differs, written, read back and given a second. PX4 v1.16's
        navigator read a value written just before the take-off late and climbed to its
        2.5 m default ("Using default takeoff altitude: 2.5 m"), also when it was written at
        preflight an instant before the first take-off: the take-off waits
        ``TAKEOFF_PARAM_SETTLE_S`` after the write."""
        want, name = float(rel_alt), self.behaviour.takeoff_alt_param
        if name is None:  # this autopilot's take-off altitude is no parameter of ours to set
            return await self._call(self.action.takeoff)
        off = not abs(await self.param_get(name) - want) <= 0.01  # NaN: off
        if off and not abs(await self.param_set(name, want) - want) <= 0.01:
            self.last_error = f"{name} did not take {want:.2f} m"
            return False
        settle = TAKEOFF_PARAM_SETTLE_S - (time.monotonic() - self._written.get(name, -math.inf))
        if settle > 0:  # written at preflight an instant ago (the first to take off)
            await asyncio.sleep(settle)
        return await self._call(self.action.takeoff)

    async def set_mode(self, mode: Mode, timeout: float = 5.0) -> bool:
        fn = {
            Mode.HOLD: self.action.hold,
            Mode.RTL: self.action.return_to_launch,
            Mode.LAND: self.action.land,
            Mode.OFFBOARD: self.offboard.start,
        }.get(mode)
        if fn is None:
            self.last_error = f"mode {mode} is not available through MAVSDK's API here"
            return False
        if not await self._call(fn):
            return False
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout
        while self.state().mode != str(mode):
            if loop.time() > deadline:
                raise LinkError(f"{self.url}: mode {mode} not seen within {timeout} s")
            await asyncio.sleep(0.05)
        return True

    async def _send_pump(self, fraction: float) -> bool:
        return await self._call(self.action.set_actuator, 1, float(fraction))

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        if not (math.isfinite(sp.lat) and math.isfinite(sp.lon) and math.isfinite(sp.alt_rel)):
            self.last_error = f"setpoint not finite: {sp}"
            return
        yaw = math.degrees(sp.yaw_ned) if math.isfinite(sp.yaw_ned) else math.nan
        amsl, alt = self.setpoint_altitude(sp.alt_rel)
        types = PositionGlobalYaw.AltitudeType
        kind = types.AMSL if amsl else types.REL_HOME
        self.offboard.set_position_global(PositionGlobalYaw(sp.lat, sp.lon, alt, yaw, kind))
        if self.hub.tlog is not None:
            mask = 8 | 16 | 32 | 64 | 128 | 256 | 2048 | (0 if math.isfinite(yaw) else 1024)
            self.hub.record_sent(
                mav.MAVLink_set_position_target_global_int_message(
                    int(time.monotonic() * 1000) & 0xFFFFFFFF,
                    self.sys_id or 1,
                    1,
                    mav.MAV_FRAME_GLOBAL_INT if amsl else mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    mask,
                    round(sp.lat * 1e7),
                    round(sp.lon * 1e7),
                    float(alt),
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    sp.yaw_ned if math.isfinite(sp.yaw_ned) else 0.0,
                    0.0,
                )
            )

    def send_local_setpoint(
        self,
        position_ned: tuple[float, float, float],
        velocity_ned: tuple[float, float, float] | None = None,
        accel_ned: tuple[float, float, float] | None = None,
        yaw_ned: float = math.nan,
    ) -> None:
        yaw = math.degrees(yaw_ned) if math.isfinite(yaw_ned) else 0.0
        p = PositionNedYaw(*map(float, position_ned), yaw)
        if velocity_ned is None and accel_ned is None:
            self.offboard.set_position_ned(p)
            return
        v = VelocityNedYaw(*map(float, velocity_ned or (0.0, 0.0, 0.0)), yaw)
        a = AccelerationNed(*map(float, accel_ned or (0.0, 0.0, 0.0)))
        self.offboard.set_position_velocity_acceleration_ned(p, v, a)

    def send_attitude(self, q_ned_frd: Sequence[float], thrust: float) -> None:
        w, x, y, z = map(float, q_ned_frd)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        self.offboard.set_attitude(
            Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(thrust))
        )

    async def upload_mission(self, items: Sequence[MissionItem], mission_type: int = 0) -> bool:
        raw = [
            RawItem(
                k, it.frame, it.command, int(k == 0), 1, *it.params, it.x, it.y, it.z, mission_type
            )
            for k, it in enumerate(items)
        ]
        if mission_type == 1:
            return await self._call(self.mission_raw.upload_geofence, raw)
        if mission_type == 2:
            return await self._call(self.mission_raw.upload_rally_points, raw)
        return await self._call(self.mission_raw.upload_mission, raw)

    async def _param_type(self, name: str) -> str:
        """'float' or 'int', learnt from a read (MAVSDK answers WRONG_TYPE for the other)."""
        if name in self._ptypes:
            return self._ptypes[name]
        try:
            await asyncio.to_thread(self.param.get_param_float, name)
            self._ptypes[name] = "float"
        except ParamError as e:
            if e.result != ParamResult.WRONG_TYPE:
                raise LinkError(f"{self.url}: parameter {name}: {e}") from e
            self._ptypes[name] = "int"
        return self._ptypes[name]

    async def param_get(self, name: str, timeout: float = 3.0) -> float:
        kind = await self._param_type(name)
        fn = self.param.get_param_float if kind == "float" else self.param.get_param_int
        try:
            return float(await asyncio.to_thread(fn, name))
        except ParamError as e:
            raise LinkError(f"{self.url}: parameter {name}: {e}") from e

    async def param_set(self, name: str, value: float, timeout: float = 3.0) -> float:
        kind = await self._param_type(name)
        try:
            if kind == "float":
                await asyncio.to_thread(self.param.set_param_float, name, float(value))
            else:
                await asyncio.to_thread(self.param.set_param_int, name, int(value))
        except ParamError as e:
            raise LinkError(f"{self.url}: PARAM_SET {name}: {e}") from e
        self._written[name] = time.monotonic()
        return await self.param_get(name, timeout)

    async def close(self) -> None:
        with contextlib.suppress(Exception):
            if self._conn is not None:
                self.hub.mavsdk.remove_connection(self._conn)
        self._conn = None
        if self.sys_id is not None:
            self.hub.claimed.discard(self.sys_id)
