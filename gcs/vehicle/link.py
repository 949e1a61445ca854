"""The :class:`VehicleLink` interface: everything the mission runtime may ask of one vehicle.

Async throughout (the mission runtime is one asyncio task per mission). Backends:
:class:`gcs.vehicle.mavlink_link.MavlinkLink` (pymavlink) and, later, MAVSDK v4.

Setpoints never assume a shared local frame (DESIGN §3): a :class:`PositionSetpoint` is
global (lat/lon degrees, altitude relative to the vehicle's home, sent as
``SET_POSITION_TARGET_GLOBAL_INT`` / ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``), with optional NED
velocity / acceleration feed-forward and NED yaw. :meth:`VehicleLink.send_local_setpoint`
exists for callers that hold a position in *that vehicle's own* NED frame about its home.

Commands return ``True`` when the autopilot accepted them (COMMAND_ACK ACCEPTED or, for mode
changes, the mode seen in a heartbeat) and raise :class:`LinkError` on a timeout; a refusal is
``False`` with the reason in :attr:`VehicleLink.last_error`. Setpoint sends are fire-and-forget
and non-blocking (one UDP datagram), so a 50 Hz × N stream never waits on the network.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.geo import LocalFrame
from gcs.vehicle.autopilot import AutopilotBehaviour, Mode
from gcs.vehicle.telemetry import TelemetryTracker, TrackBatch, VehicleState

NAN = math.nan


class LinkError(RuntimeError):
    """The vehicle did not answer in time (or the link is closed)."""


@dataclass(frozen=True)
class PositionSetpoint:
    """A global offboard setpoint (NaN fields are not controlled / ignored)."""

    lat: float
    lon: float
    alt_rel: float
    velocity_ned: tuple[float, float, float] | None = None
    accel_ned: tuple[float, float, float] | None = None
    yaw_ned: float = NAN


@dataclass(frozen=True)
class Identity:
    """Who answered: system id, autopilot brand, vehicle type, firmware version."""

    sys_id: int
    comp_id: int
    autopilot: str
    vehicle_type: int
    sw_version: int | None = None


@dataclass(frozen=True)
class MissionItem:
    """One item of a standard mission (frame, command, params, x/y as degE7 ints, z)."""

    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: int
    y: int
    z: float


class VehicleLink(abc.ABC):
    """One vehicle over one connection URL."""

    url: str
    behaviour: AutopilotBehaviour
    tracker: TelemetryTracker
    last_error: str = ""

    def set_frame(self, frame: LocalFrame) -> None:
        """The mission origin's frame: :attr:`VehicleState.enu` is expressed about it."""
        self.tracker.frame = frame
        self.tracker._enu_key = None

    @abc.abstractmethod
    async def connect(self, timeout: float = 10.0) -> None:
        """Open the URL and wait for the first autopilot heartbeat."""

    @abc.abstractmethod
    async def identify(self, timeout: float = 5.0) -> Identity:
        """System id, autopilot brand (sets :attr:`behaviour`), firmware version."""

    @abc.abstractmethod
    def state(self) -> VehicleState:
        """The latest normalised telemetry (never blocks)."""

    @abc.abstractmethod
    def history(self) -> Sequence[VehicleState]:
        """The bounded state history, oldest first."""

    def take_track(self) -> TrackBatch:
        """Every position report since the last call, with its arrival time (one consumer:
        the as-applied map)."""
        return self.tracker.take_track()

    @abc.abstractmethod
    async def arm(self) -> bool: ...

    @abc.abstractmethod
    async def disarm(self) -> bool: ...

    @abc.abstractmethod
    async def takeoff(self, rel_alt: float) -> bool:
        """Climb to ``rel_alt`` m above home and hold."""

    @abc.abstractmethod
    async def set_mode(self, mode: Mode, timeout: float = 5.0) -> bool: ...

    async def land(self) -> bool:
        return await self.set_mode(Mode.LAND)

    async def rtl(self) -> bool:
        return await self.set_mode(Mode.RTL)

    async def hold(self) -> bool:
        return await self.set_mode(Mode.HOLD)

    async def start_offboard(self, timeout: float = 5.0) -> bool:
        """Enter offboard; the caller must already be streaming setpoints (PX4 requires it)."""
        return await self.set_mode(self.behaviour.offboard_mode, timeout)

    async def stop_offboard(self) -> bool:
        """Leave offboard into Hold."""
        return await self.hold()

    def setpoint_altitude(self, alt_rel: float) -> tuple[bool, float]:
        """(AMSL?, altitude) to send for ``alt_rel`` m above home: home's AMSL altitude plus
        it where the autopilot's relative frame is not to be trusted (the behaviour says) and
        home is known, else ``alt_rel`` itself."""
        home = self.tracker.state.home
        if self.behaviour.setpoint_alt_amsl and home is not None and math.isfinite(home[2]):
            return True, home[2] + alt_rel
        return False, alt_rel

    @abc.abstractmethod
    def send_setpoint(self, sp: PositionSetpoint) -> None:
        """A global position (+ velocity/accel feed-forward, yaw) setpoint; non-blocking."""

    @abc.abstractmethod
    def send_local_setpoint(
        self,
        position_ned: tuple[float, float, float],
        velocity_ned: tuple[float, float, float] | None = None,
        accel_ned: tuple[float, float, float] | None = None,
        yaw_ned: float = NAN,
    ) -> None:
        """A setpoint in this vehicle's own local NED frame (about its EKF origin)."""

    @abc.abstractmethod
    def send_attitude(self, q_ned_frd: Sequence[float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET: quaternion (w, x, y, z) FRD→NED and normalised thrust."""

    async def set_pump(self, fraction: float) -> bool:
        """Pump flow fraction 0 (off) … 1. Every command goes through here so the tank
        estimate (:mod:`gcs.vehicle.tank`) counts it from when it is sent; one the autopilot
        refuses is taken back. The backend sends it (:meth:`_send_pump`)."""
        seq = self.tracker.tank_pump(fraction)
        ok = await self._send_pump(fraction)
        if not ok:
            self.tracker.tank_refused(seq)
        return ok

    @abc.abstractmethod
    async def _send_pump(self, fraction: float) -> bool:
        """Send the pump command (the backend's part of :meth:`set_pump`)."""

    def fill_tank(self, litres: float) -> None:
        """The operator's or the farm system's word: the tank holds ``litres`` now (a refill,
        or the fill a mission starts from). ValueError if not a volume ≥ 0."""
        self.tracker.tank_fill(litres)

    def set_tank_model(self, flow_max_l_min: float, time_scale: float) -> None:
        """What the tank estimate integrates with: the pump's flow at full command [l/min]
        and mission seconds per wall second (a simulator's speed-up)."""
        self.tracker.tank_model(flow_max_l_min, time_scale)

    @abc.abstractmethod
    async def upload_mission(self, items: Sequence[MissionItem], mission_type: int = 0) -> bool:
        """Upload a mission (0), geofence (1) or rally (2) list."""

    async def upload_geofence(self, polygon_latlon: Sequence[tuple[float, float]]) -> bool:
        """An inclusion polygon of (lat, lon) vertices (NAV_FENCE_POLYGON_VERTEX_INCLUSION)."""
        n = len(polygon_latlon)
        items = [
            MissionItem(3, 5001, (float(n), 0.0, 0.0, 0.0), round(lat * 1e7), round(lon * 1e7), 0)
            for lat, lon in polygon_latlon
        ]
        return await self.upload_mission(items, mission_type=1)

    @abc.abstractmethod
    async def param_get(self, name: str, timeout: float = 3.0) -> float: ...

    @abc.abstractmethod
    async def param_set(self, name: str, value: float, timeout: float = 3.0) -> float:
        """Set and return the value the autopilot echoes back."""

    @abc.abstractmethod
    async def close(self) -> None: ...
