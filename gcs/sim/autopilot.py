"""One simulated PX4: the vehicle's state, its boot, and the navigation tick that runs it.

This is PX4 v1.16's behaviour on the API link as far as a GCS can see it (px4-wire.md), over
the physics of :mod:`gcs.sim.physics` and the auto modes of :mod:`gcs.sim.navigator`.

:class:`Autopilot` holds one vehicle's state and ties its parts; what it does is kept apart by
concern, one module each, mixed into it — as a MAVLink driver keeps its connection handling,
its message handlers and each protocol apart behind one interface:

- :mod:`gcs.sim.link`: whom it talks to, what it accepts, sending (:class:`~gcs.sim.link.Link`);
- :mod:`gcs.sim.commands`: messages routed by type and one handler a MAVLink command;
- :mod:`gcs.sim.offboard`: offboard setpoints into the physics;
- :mod:`gcs.sim.commander`: the mode machine, arming, home, auto-disarm;
- :mod:`gcs.sim.failsafe`: what it watches and the failsafes;
- :mod:`gcs.sim.params` (``ParamProtocol``) and :mod:`gcs.sim.mission_protocol`: the
  parameter and mission protocols;
- :mod:`gcs.sim.pump`: the sprayer; :mod:`gcs.sim.faults` (``FaultEffects``): injected faults;
- :mod:`gcs.sim.telemetry` (``Streams``): the telemetry streams.

Boot (``BootTiming``, px4-wire.md): silent until the heartbeat time (~2 s), global position
and home at ~3.5 s, pre-arm checks pass at ~5.5 s.

The tick (50 Hz, :meth:`Autopilot.tick`), in order: due one-shot faults; GPS loss (the global
position stays valid ``GPS_LOSS_GRACE`` s); home at the first valid position; GCS-link loss
after COM_DL_LOSS_T; the land detector, the monitors, the failsafes and auto-disarm; a stalled
mission upload's retry; then the navigator (or the offboard setpoint, or motors off) and the
pump's output.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.model import VehicleParams
from gcs.geo import LocalFrame
from gcs.sim.commander import Commander
from gcs.sim.commands import Commands
from gcs.sim.failsafe import Failsafe, Failsafes
from gcs.sim.faults import FaultEffects, FaultState
from gcs.sim.link import Link, LinkWriter
from gcs.sim.mission import MISSION, Geofence, MissionStore, Upload
from gcs.sim.mission_protocol import MissionProtocol
from gcs.sim.navigator import Navigator
from gcs.sim.offboard import Offboard
from gcs.sim.params import ParamProtocol, ParamStore, param_table
from gcs.sim.physics import FleetPhysics
from gcs.sim.pump import Sprayer
from gcs.sim.px4 import (
    COMPONENT_ID,
    DEFAULT_STREAM_RATES,
    LIGHT_STREAM_RATES,
    MAV,
    NAV_STATE_NAMES,
    NavState,
)
from gcs.sim.telemetry import Streams

GPS_LOSS_GRACE = 1.0  # s of dead reckoning before the global position is invalid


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


class Autopilot(
    Link,
    Commands,
    Offboard,
    Commander,
    Failsafes,
    ParamProtocol,
    MissionProtocol,
    Sprayer,
    FaultEffects,
    Streams,
):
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
        self.mav = MAV.MAVLink(LinkWriter(self), srcSystem=self.sys_id, srcComponent=COMPONENT_ID)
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
        self._land_detector(now)
        self._monitor(now)
        self._failsafe(now)
        self._auto_disarm(now)
        self._retry_upload(now)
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
