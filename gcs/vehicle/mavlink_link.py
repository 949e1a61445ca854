"""pymavlink backend of :class:`gcs.vehicle.link.VehicleLink`.

Threads and asyncio. pymavlink is blocking, so each link runs one reader thread (``recv_match``
with a 50 ms timeout) that folds every message into the :class:`TelemetryTracker` and resolves
asyncio futures waiting for acks, parameter values or mission requests
(``loop.call_soon_threadsafe``: no polling in the async methods), plus a 1 Hz GCS heartbeat
thread (PX4's GCS-link-loss failsafe counts these). Sends are one ``sendto`` each under a lock
(pymavlink's sequence counter is not thread-safe), so a setpoint send never blocks on the
network.

Recording. With ``tlog`` set, every message received (any system on the socket) and every
message sent is appended to the :class:`~gcs.vehicle.tlog.TlogWriter` as its exact wire bytes:
received via ``msg.get_msgbuf()``, sent via pymavlink's send callback. Several links may share
one writer (one mission, one file).

Only messages from the target system's autopilot component (comp 1) update the state; the
target system is the first autopilot heartbeat heard unless ``sys_id`` is given. Commands are
COMMAND_LONG with 3 attempts × ``ack_timeout`` (the ``confirmation`` field counts retries, as
MAVLink's command protocol asks); IN_PROGRESS acks extend the wait.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import asyncio
import contextlib
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from gcs.geo import LocalFrame
from gcs.vehicle.autopilot import PX4, AutopilotBehaviour, Mode, behaviour_for
from gcs.vehicle.link import (
    Identity,
    LinkError,
    MissionItem,
    PositionSetpoint,
    VehicleLink,
)
from gcs.vehicle.telemetry import TelemetryTracker, VehicleState, yaw_ned_to_enu_rad
from gcs.vehicle.tlog import TlogWriter

GCS_SYS, GCS_COMP = 245, 190
_LANDED_IN_AIR = {2, 3, 4}  # MAV_LANDED_STATE IN_AIR, TAKEOFF, LANDING

Predicate = Callable[[Any], bool]

# What the mission needs, at rates the GIL can afford. PX4 sends ≈ 380 messages/s on the API
# link (px4-wire.md); parsing them in Python for 5 vehicles is ~1 900 messages/s and, measured
# by bench/dispatch.py, pushes the 50 Hz setpoint stream's p99 jitter past 5 ms. So the link
# asks for fewer of the ones the state does not use (SET_MESSAGE_INTERVAL, as QGC and MAVSDK
# do). ``stream_rates={}`` keeps the autopilot's defaults.
DEFAULT_STREAM_RATES: dict[str, float] = {
    "ATTITUDE": 10.0,
    "HIGHRES_IMU": 0.0,
    "ATTITUDE_QUATERNION": 0.0,
    "ODOMETRY": 0.0,
    "LOCAL_POSITION_NED": 5.0,
    "GLOBAL_POSITION_INT": 20.0,
    "ALTITUDE": 0.0,
    "DISTANCE_SENSOR": 0.0,
    "ATTITUDE_TARGET": 0.0,
    "POSITION_TARGET_LOCAL_NED": 0.0,
    "SERVO_OUTPUT_RAW": 0.0,
    # the pump and tank (gcs.sim and a sprayer that reports them): the as-applied map needs
    # the pump's switching to a tenth of a second, not the 1 Hz default (4 m at spray speed)
    "NAMED_VALUE_FLOAT": 10.0,
    # the autopilot's wind estimate, for the mission's wind limit (not in PX4's onboard set)
    "WIND_COV": 1.0,
}


class MavlinkLink(VehicleLink):
    """One vehicle over pymavlink (``udpin:``, ``udpout:``, ``tcp:``, serial device URLs)."""

    def __init__(
        self,
        url: str,
        frame: LocalFrame | None = None,
        tlog: TlogWriter | None = None,
        sys_id: int | None = None,
        source_system: int = GCS_SYS,
        source_component: int = GCS_COMP,
        ack_timeout: float = 1.0,
        history_len: int = 600,
        stream_rates: dict[str, float] | None = None,
    ) -> None:
        self.url = url
        self.tracker = TelemetryTracker(frame=frame, history_len=history_len)
        self.tlog = tlog
        self.sys_id = sys_id
        self.behaviour: AutopilotBehaviour = PX4()
        self.ack_timeout = ack_timeout
        self._src = (source_system, source_component)
        self._conn: Any = None
        self._send_lock = threading.Lock()
        self._wait_lock = threading.Lock()
        self._waiters: list[tuple[Predicate, asyncio.AbstractEventLoop, asyncio.Future]] = []
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t0 = time.monotonic()
        self._param_types: dict[str, int] = {}
        self._identity: Identity | None = None
        self.sent = 0
        self.received = 0
        self.on_send: Callable[[Any], None] | None = None
        self.stream_rates = DEFAULT_STREAM_RATES if stream_rates is None else stream_rates

    # -- plumbing -------------------------------------------------------------------------------

    async def connect(self, timeout: float = 10.0) -> None:
        self._conn = mavutil.mavlink_connection(
            self.url,
            source_system=self._src[0],
            source_component=self._src[1],
            dialect="common",
            autoreconnect=True,
        )
        self._conn.mav.set_send_callback(self._on_sent)
        for fn in (self._read, self._beat):
            th = threading.Thread(target=fn, daemon=True, name=f"mavlink-{fn.__name__}")
            th.start()
            self._threads.append(th)
        hb = await self._wait(self._is_autopilot_hb, timeout, "autopilot HEARTBEAT")
        if self.sys_id is None:
            self.sys_id = hb.get_srcSystem()
        if self.stream_rates:
            await self.set_stream_rates(self.stream_rates)

    async def set_stream_rates(self, rates: dict[str, float]) -> None:
        """SET_MESSAGE_INTERVAL per message name (Hz; ≤ 0 disables); a refusal is ignored."""
        for name, hz in rates.items():
            msg_id = getattr(mav, f"MAVLINK_MSG_ID_{name}")
            interval = 1e6 / hz if hz > 0 else -1
            with contextlib.suppress(LinkError):
                await self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval)

    def _is_autopilot_hb(self, m: Any) -> bool:
        return (
            m.get_type() == "HEARTBEAT"
            and m.get_srcComponent() == 1
            and m.type != mav.MAV_TYPE_GCS
            and (self.sys_id is None or m.get_srcSystem() == self.sys_id)
        )

    def _on_sent(self, msg: Any) -> None:
        self.sent += 1
        if self.tlog is not None:
            self.tlog.write(bytes(msg.get_msgbuf()))
        if self.on_send is not None:
            self.on_send(msg)

    def _send(self, name: str, *args: Any) -> None:
        if self._conn is None:
            raise LinkError(f"{self.url}: not connected")
        with self._send_lock:
            try:
                getattr(self._conn.mav, f"{name}_send")(*args)
            except OSError as e:  # a UDP send to a vanished peer is not fatal
                self.last_error = f"send failed: {e}"

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                m = self._conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if m is None or m.get_type() == "BAD_DATA":
                continue
            self.received += 1
            if self.tlog is not None:
                self.tlog.write(bytes(m.get_msgbuf()))
            if self.sys_id is None or m.get_srcSystem() == self.sys_id:
                if m.get_srcComponent() == 1:
                    self._fold(m)
                self._resolve(m)
            elif self._is_autopilot_hb(m):
                self._resolve(m)

    def _beat(self) -> None:
        while not self._stop.wait(1.0):
            self._send("heartbeat", mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def _resolve(self, m: Any) -> None:
        with self._wait_lock:
            hits = [w for w in self._waiters if self._safe(w[0], m)]
            for w in hits:
                self._waiters.remove(w)
        for _, loop, fut in hits:
            loop.call_soon_threadsafe(_set_result, fut, m)

    @staticmethod
    def _safe(pred: Predicate, m: Any) -> bool:
        try:
            return bool(pred(m))
        except AttributeError:
            return False

    def _expect(self, pred: Predicate) -> asyncio.Future:
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        with self._wait_lock:
            self._waiters.append((pred, loop, fut))
        return fut

    def _cancel(self, fut: asyncio.Future) -> None:
        with self._wait_lock:
            self._waiters = [w for w in self._waiters if w[2] is not fut]

    async def _wait(self, pred: Predicate, timeout: float, what: str) -> Any:
        fut = self._expect(pred)
        try:
            return await asyncio.wait_for(fut, timeout)
        except TimeoutError as e:
            raise LinkError(f"{self.url}: no {what} within {timeout} s") from e
        finally:
            self._cancel(fut)

    # -- telemetry ------------------------------------------------------------------------------

    def _fold(self, m: Any) -> None:
        t = m.get_type()
        tr = self.tracker
        if t == "HEARTBEAT":
            if m.type == mav.MAV_TYPE_GCS:
                return
            tr.heartbeat(
                sys_id=m.get_srcSystem(),
                autopilot=self.behaviour.name,
                mode=str(self.behaviour.decode_mode(m.custom_mode, m.base_mode)),
                armed=bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
            )
        elif t == "GLOBAL_POSITION_INT":
            tr.update(
                lat=m.lat / 1e7,
                lon=m.lon / 1e7,
                alt_amsl=m.alt / 1e3,
                alt_rel=m.relative_alt / 1e3,
                velocity_enu=(m.vy / 100.0, m.vx / 100.0, -m.vz / 100.0),
            )
        elif t == "ATTITUDE":
            tr.update(attitude=(m.roll, -m.pitch, yaw_ned_to_enu_rad(m.yaw)))
        elif t == "SYS_STATUS":
            pct = float(m.battery_remaining) if m.battery_remaining >= 0 else math.nan
            prearm = mav.MAV_SYS_STATUS_PREARM_CHECK
            armable = bool(m.onboard_control_sensors_health & prearm) if (
                m.onboard_control_sensors_present & prearm) else None  # fmt: skip
            tr.update(battery_pct=pct, battery_v=m.voltage_battery / 1e3, armable=armable)
        elif t == "GPS_RAW_INT":
            tr.update(gps_fix=int(m.fix_type), satellites=int(m.satellites_visible))
        elif t == "HOME_POSITION":
            tr.update(home=(m.latitude / 1e7, m.longitude / 1e7, m.altitude / 1e3))
        elif t == "EXTENDED_SYS_STATE":
            tr.update(in_air=m.landed_state in _LANDED_IN_AIR)
        elif t == "WIND_COV":  # NED: x north, y east, z down
            tr.update(wind_enu=(float(m.wind_y), float(m.wind_x), -float(m.wind_z)))
        elif t == "NAMED_VALUE_FLOAT":
            name = m.name.rstrip("\x00") if isinstance(m.name, str) else m.name
            if name == "TANK_L":
                tr.update(tank_l=float(m.value))
            elif name == "PUMP":
                tr.update(pump=float(m.value))
        else:
            tr.update()  # anything heard refreshes last_heard

    def state(self) -> VehicleState:
        return self.tracker.snapshot()

    def history(self) -> Sequence[VehicleState]:
        return self.tracker.history_states()

    async def identify(self, timeout: float = 5.0) -> Identity:
        hb = await self._wait(self._is_autopilot_hb, timeout, "HEARTBEAT")
        self.behaviour = behaviour_for(hb.autopilot)
        version = None
        with contextlib.suppress(LinkError):
            fut = self._expect(lambda m: m.get_type() == "AUTOPILOT_VERSION")
            await self.command(mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            try:
                version = (await asyncio.wait_for(fut, timeout)).flight_sw_version
            except TimeoutError:
                pass
            finally:
                self._cancel(fut)
        self._identity = Identity(
            hb.get_srcSystem(), hb.get_srcComponent(), self.behaviour.name, hb.type, version
        )
        self.tracker.update(autopilot=self.behaviour.name)
        return self._identity

    # -- commands -------------------------------------------------------------------------------

    async def command(self, cmd: int, *params: float, timeout: float | None = None) -> bool:
        """COMMAND_LONG with retries; True iff ACCEPTED (reason in ``last_error`` otherwise)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        per_try = self.ack_timeout if timeout is None else timeout
        for confirmation in range(3):
            fut = self._expect(lambda m, c=cmd: m.get_type() == "COMMAND_ACK" and m.command == c)
            self._send("command_long", self.sys_id or 1, 1, cmd, confirmation, *p)
            try:
                ack = await asyncio.wait_for(fut, per_try)
                while ack.result == mav.MAV_RESULT_IN_PROGRESS:
                    fut = self._expect(
                        lambda m, c=cmd: m.get_type() == "COMMAND_ACK" and m.command == c
                    )
                    ack = await asyncio.wait_for(fut, per_try * 5)
            except TimeoutError:
                continue
            finally:
                self._cancel(fut)
            if ack.result == mav.MAV_RESULT_ACCEPTED:
                return True
            self.last_error = f"command {cmd} refused: result {ack.result}"
            return False
        raise LinkError(f"{self.url}: no COMMAND_ACK for command {cmd}")

    async def set_mode(self, mode: Mode, timeout: float = 5.0) -> bool:
        mc = self.behaviour.mode_command(mode)
        if not await self.command(mav.MAV_CMD_DO_SET_MODE, mc.p1, mc.p2, mc.p3):
            return False
        if self.state().mode == str(mode):
            return True
        await self._wait(
            lambda m: (
                self._is_autopilot_hb(m)
                and self.behaviour.decode_mode(m.custom_mode, m.base_mode) == mode
            ),
            timeout,
            f"mode {mode}",
        )
        return True

    async def arm(self) -> bool:
        return await self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    async def disarm(self) -> bool:
        return await self.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    async def takeoff(self, rel_alt: float) -> bool:
        s = self.state()
        rel = s.alt_rel if math.isfinite(s.alt_rel) else 0.0
        home_amsl = s.home[2] if s.home else s.alt_amsl - rel
        nan = math.nan
        p7 = self.behaviour.takeoff_param7(rel_alt, home_amsl)
        return await self.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, p7)

    async def _send_pump(self, fraction: float) -> bool:
        cmd, p = self.behaviour.pump_command(fraction)
        return await self.command(cmd, *p)

    # -- setpoints ------------------------------------------------------------------------------

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    @staticmethod
    def _mask(vel: object, acc: object, yaw: float) -> int:
        m = 2048  # yaw rate ignored
        if vel is None:
            m |= 8 | 16 | 32
        if acc is None:
            m |= 64 | 128 | 256
        if not math.isfinite(yaw):
            m |= 1024
        return m

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        if not (math.isfinite(sp.lat) and math.isfinite(sp.lon) and math.isfinite(sp.alt_rel)):
            self.last_error = f"setpoint not finite: {sp}"
            return
        v = sp.velocity_ned or (0.0, 0.0, 0.0)
        a = sp.accel_ned or (0.0, 0.0, 0.0)
        yaw = sp.yaw_ned if math.isfinite(sp.yaw_ned) else 0.0
        amsl, alt = self.setpoint_altitude(sp.alt_rel)
        self._send(
            "set_position_target_global_int",
            self._boot_ms(),
            self.sys_id or 1,
            1,
            mav.MAV_FRAME_GLOBAL_INT if amsl else mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            self._mask(sp.velocity_ned, sp.accel_ned, sp.yaw_ned),
            round(sp.lat * 1e7),
            round(sp.lon * 1e7),
            float(alt),
            *map(float, v),
            *map(float, a),
            float(yaw),
            0.0,
        )

    def send_local_setpoint(
        self,
        position_ned: tuple[float, float, float],
        velocity_ned: tuple[float, float, float] | None = None,
        accel_ned: tuple[float, float, float] | None = None,
        yaw_ned: float = math.nan,
    ) -> None:
        v = velocity_ned or (0.0, 0.0, 0.0)
        a = accel_ned or (0.0, 0.0, 0.0)
        self._send(
            "set_position_target_local_ned",
            self._boot_ms(),
            self.sys_id or 1,
            1,
            mav.MAV_FRAME_LOCAL_NED,
            self._mask(velocity_ned, accel_ned, yaw_ned),
            *map(float, position_ned),
            *map(float, v),
            *map(float, a),
            float(yaw_ned) if math.isfinite(yaw_ned) else 0.0,
            0.0,
        )

    def send_attitude(self, q_ned_frd: Sequence[float], thrust: float) -> None:
        self._send(
            "set_attitude_target",
            self._boot_ms(),
            self.sys_id or 1,
            1,
            7,  # body rates ignored
            [float(x) for x in q_ned_frd],
            0.0,
            0.0,
            0.0,
            float(thrust),
        )

    # -- mission, params ------------------------------------------------------------------------

    async def upload_mission(self, items: Sequence[MissionItem], mission_type: int = 0) -> bool:
        def relevant(m: Any) -> bool:
            return (
                m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK")
                and getattr(m, "mission_type", 0) == mission_type
            )

        for _attempt in range(3):
            fut = self._expect(relevant)
            self._send("mission_count", self.sys_id or 1, 1, len(items), mission_type)
            try:
                while True:
                    m = await asyncio.wait_for(fut, 2.0)
                    if m.get_type() == "MISSION_ACK":
                        if m.type == mav.MAV_MISSION_ACCEPTED:
                            return True
                        self.last_error = f"mission upload refused: {m.type}"
                        return False
                    fut = self._expect(relevant)
                    it = items[m.seq]
                    self._send(
                        "mission_item_int",
                        self.sys_id or 1,
                        1,
                        m.seq,
                        it.frame,
                        it.command,
                        int(m.seq == 0),
                        1,
                        *it.params,
                        it.x,
                        it.y,
                        float(it.z),
                        mission_type,
                    )
            except TimeoutError:
                continue
            finally:
                self._cancel(fut)
        raise LinkError(f"{self.url}: mission upload (type {mission_type}) did not finish")

    async def param_get(self, name: str, timeout: float = 3.0) -> float:
        def match(m: Any) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.param_id == name

        for _ in range(3):
            fut = self._expect(match)
            self._send("param_request_read", self.sys_id or 1, 1, name.encode(), -1)
            try:
                m = await asyncio.wait_for(fut, timeout / 3)
            except TimeoutError:
                continue
            finally:
                self._cancel(fut)
            self._param_types[name] = m.param_type
            return self.behaviour.decode_param(m.param_value, m.param_type)
        raise LinkError(f"{self.url}: parameter {name} not answered")

    async def param_set(self, name: str, value: float, timeout: float = 3.0) -> float:
        if name not in self._param_types:
            await self.param_get(name, timeout)
        ptype = self._param_types[name]
        raw = self.behaviour.encode_param(value, ptype)

        def match(m: Any) -> bool:
            return m.get_type() == "PARAM_VALUE" and m.param_id == name

        for _ in range(3):
            fut = self._expect(match)
            self._send("param_set", self.sys_id or 1, 1, name.encode(), raw, ptype)
            try:
                m = await asyncio.wait_for(fut, timeout / 3)
            except TimeoutError:
                continue
            finally:
                self._cancel(fut)
            return self.behaviour.decode_param(m.param_value, m.param_type)
        raise LinkError(f"{self.url}: PARAM_SET {name} not answered")

    async def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            await asyncio.to_thread(th.join, 2.0)
        self._threads.clear()
        if self._conn is not None:
            with contextlib.suppress(OSError):
                self._conn.close()
        with self._wait_lock:
            for _, loop, fut in self._waiters:
                loop.call_soon_threadsafe(fut.cancel)
            self._waiters.clear()


def _set_result(fut: asyncio.Future, value: Any) -> None:
    if not fut.done():
        fut.set_result(value)
