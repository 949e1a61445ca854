"""Normalised per-vehicle telemetry: one :class:`VehicleState`, whatever the backend.

Every backend folds what it hears into a :class:`TelemetryTracker`, which keeps the latest
:class:`VehicleState` and a bounded history (a ``deque`` of snapshots, default 600 ≈ 1 min at
10 Hz: snapshots are taken at most every ``history_dt`` s so a 50 Hz stream does not flush it).

Frames: lat/lon degrees, ``alt_rel`` metres above the vehicle's home, ``enu`` metres about the
*mission origin* (a :class:`gcs.geo.LocalFrame` given by the mission; never the autopilot's own
local frame, which differs per vehicle, DESIGN §3), velocity ENU m/s, attitude ENU/FLU Euler
radians (roll, pitch, yaw with yaw from east CCW). Time: ``last_heard`` is ``time.monotonic()``.
ENU is computed lazily on the reading thread (:meth:`TelemetryTracker.snapshot`,
:meth:`TelemetryTracker.history_states`), never on a backend's receive thread: pyproj's shared
transformer crashed (SIGSEGV) when called from MAVSDK's native callback threads.
Track: every position report is also kept, with the time it arrived and what was known with
it (velocity, reported pump, airborne), in a bounded ring (``track_len``, ≈ 80 s at 50 Hz)
that :meth:`TelemetryTracker.take_track` empties: the as-applied map stamps the swath between
the positions the autopilot reported, not between snapshots polled at the map's own rate (at
10 Hz of wall time a 4 m/s lane got a point every 0.4 m, and every 1.2 m in a 3× simulator,
and a pump switch was located to within that).
Link quality is the fraction of expected heartbeats heard over the last 5 s (1 Hz expected),
clipped to [0, 1]; it is a coarse health figure, not a packet-loss measurement.
Tank: ``tank_l`` is the level the vehicle reports (``tank_source`` "reported": gcs.sim with
``--report-tank``, a sprayer that sends one) and wins wherever there is one; else the
tracker's :class:`gcs.vehicle.tank.TankEstimate` (fed with every pump command the link sends
and with the armed state heard here), "estimated"; else NaN, "unknown".
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from gcs.geo import LocalFrame, wrap_pi
from gcs.vehicle.tank import TankEstimate, TankSource

NAN = math.nan


@dataclass(frozen=True)
class VehicleState:
    """What the ground station knows about one vehicle, at ``last_heard``."""

    sys_id: int = 0
    autopilot: str = "unknown"  # "px4" | "ardupilot" | "unknown"
    lat: float = NAN
    lon: float = NAN
    alt_amsl: float = NAN
    alt_rel: float = NAN
    enu: tuple[float, float, float] = (NAN, NAN, NAN)
    velocity_enu: tuple[float, float, float] = (NAN, NAN, NAN)
    attitude: tuple[float, float, float] = (NAN, NAN, NAN)  # roll, pitch, yaw (ENU/FLU) rad
    mode: str = "UNKNOWN"
    armed: bool = False
    in_air: bool = False
    battery_pct: float = NAN
    battery_v: float = NAN
    tank_l: float = NAN  # litres: reported, else estimated (``tank_source``), else NaN
    tank_source: TankSource = "unknown"
    pump: float = NAN
    wind_enu: tuple[float, float, float] = (NAN, NAN, NAN)  # the autopilot's estimate, m/s
    gps_fix: int = 0  # GPS_FIX_TYPE: 3 = 3D
    armable: bool | None = None  # the autopilot's own pre-arm checks pass (None: not said)
    satellites: int = 0
    home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
    link_quality: float = 0.0
    last_heard: float = -math.inf  # time.monotonic()
    heartbeats: int = 0

    def silent_for(self, now: float | None = None) -> float:
        """Seconds since anything was heard from the vehicle."""
        return (time.monotonic() if now is None else now) - self.last_heard


class TrackBatch(NamedTuple):
    """Position reports taken from a tracker, oldest first (n samples)."""

    t: np.ndarray  # (n,) time.monotonic() at arrival
    xy: np.ndarray  # (n, 2) ENU metres about the mission origin (NaN without a frame)
    alt_rel: np.ndarray  # (n,) metres above home
    speed: np.ndarray  # (n,) horizontal ground speed m/s (the latest velocity report)
    pump: np.ndarray  # (n,) the latest reported pump flow fraction (NaN: none reported)
    airborne: np.ndarray  # (n,) bool: in air or armed

    @property
    def size(self) -> int:
        return int(self.t.size)


@dataclass
class TelemetryTracker:
    """Thread-safe latest state + bounded history for one vehicle."""

    frame: LocalFrame | None = None
    history_len: int = 600
    history_dt: float = 0.1
    state: VehicleState = field(default_factory=VehicleState)
    track_len: int = 4096
    tank: TankEstimate = field(default_factory=TankEstimate)

    def __post_init__(self) -> None:
        self._lock = threading.Lock()
        self.history: deque[VehicleState] = deque(maxlen=self.history_len)
        self._track: deque[tuple[float, float, float, float, float, float, bool]] = deque(
            maxlen=self.track_len
        )
        self._hb_times: deque[float] = deque(maxlen=16)
        self._last_snap = -math.inf
        self._enu_key: tuple[float, float] | None = None
        self._enu_xy = (NAN, NAN)

    def update(self, now: float | None = None, **changes: object) -> VehicleState:
        """Merge ``changes`` into the state, stamp it heard, and maybe snapshot it."""
        now = time.monotonic() if now is None else now
        with self._lock:
            s = replace(self.state, last_heard=now, **changes)  # type: ignore[arg-type]
            self.state = s
            if "armed" in changes:  # outputs (the pump) live only while armed
                self.tank.set_armed(s.armed, now)
            if "lat" in changes:
                v = s.velocity_enu
                self._track.append(
                    (now, s.lat, s.lon, s.alt_rel, math.hypot(v[0], v[1]), s.pump,
                     s.in_air or s.armed)
                )  # fmt: skip
            if now - self._last_snap >= self.history_dt:
                self.history.append(s)
                self._last_snap = now
            return s

    def heartbeat(self, now: float | None = None, **changes: object) -> VehicleState:
        """A heartbeat: count it and refresh link quality."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self._hb_times.append(now)
            recent = [t for t in self._hb_times if now - t <= 5.0]
            q = min(1.0, len(recent) / 5.0)
            n = self.state.heartbeats + 1
        return self.update(now, link_quality=q, heartbeats=n, **changes)

    def snapshot(self) -> VehicleState:
        """The latest state, with ``enu`` computed here (on the caller's thread) and the tank
        level: reported, else estimated, else NaN (``tank_source`` says which)."""
        with self._lock:
            s = self.state
            est = self.tank.level(time.monotonic())
        if math.isfinite(s.tank_l):
            s = replace(s, tank_source="reported")
        elif math.isfinite(est):
            s = replace(s, tank_l=est, tank_source="estimated")
        return self._with_enu(s)

    # -- the tank estimate (gcs.vehicle.tank), under the lock the receive thread takes too --

    def tank_pump(self, fraction: float, now: float | None = None) -> int:
        """A pump command is being sent: the estimate integrates it from now; its number."""
        with self._lock:
            return self.tank.command(fraction, time.monotonic() if now is None else now)

    def tank_refused(self, seq: int, now: float | None = None) -> None:
        """Pump command ``seq`` was refused by the autopilot (the pump kept its state)."""
        with self._lock:
            self.tank.refused(seq, time.monotonic() if now is None else now)

    def tank_fill(self, litres: float, now: float | None = None) -> None:
        """The tank holds ``litres`` now (ValueError if not a volume ≥ 0)."""
        now = time.monotonic() if now is None else now
        with self._lock:
            self.tank.set_armed(self.state.armed, now)
            self.tank.fill(litres, now)

    def tank_model(
        self, flow_max_l_min: float, time_scale: float, now: float | None = None
    ) -> None:
        """The pump's flow at full command [l/min] and mission seconds per wall second."""
        with self._lock:
            self.tank.configure(
                flow_max_l_min, time_scale, time.monotonic() if now is None else now
            )

    def tank_fill_given(self) -> float:
        """The last fill given [l] (NaN: none): what a refill is taken to restore."""
        with self._lock:
            return self.tank.fill_l

    def history_states(self) -> list[VehicleState]:
        """The bounded history, oldest first, ``enu`` filled in (vectorised)."""
        with self._lock:
            hist = list(self.history)
        if self.frame is None or not hist:
            return hist
        lon = [h.lon for h in hist]
        lat = [h.lat for h in hist]
        x, y = self.frame.to_enu(lon, lat)
        return [
            replace(h, enu=(float(a), float(b), h.alt_rel))
            for h, a, b in zip(hist, x, y, strict=True)
        ]

    def take_track(self) -> TrackBatch:
        """The position reports since the last call (at most ``track_len``), ENU computed
        here on the caller's thread; the ring is emptied."""
        with self._lock:
            rows = list(self._track)
            self._track.clear()
        a = np.array(rows, dtype=float).reshape(-1, 7)
        xy = np.full((len(a), 2), NAN)
        if self.frame is not None and len(a):
            x, y = self.frame.to_enu(a[:, 2], a[:, 1])
            xy[:, 0], xy[:, 1] = x, y
        return TrackBatch(a[:, 0], xy, a[:, 3], a[:, 4], a[:, 5], a[:, 6] > 0.5)

    def _with_enu(self, s: VehicleState) -> VehicleState:
        if self.frame is None or not math.isfinite(s.lat):
            return s
        key = (s.lat, s.lon)
        if self._enu_key != key:
            x, y = self.frame.to_enu(s.lon, s.lat)
            self._enu_key, self._enu_xy = key, (float(x), float(y))
        return replace(s, enu=(*self._enu_xy, s.alt_rel))


def yaw_ned_to_enu_rad(yaw_ned: float) -> float:
    """NED yaw (from north, clockwise) → ENU yaw (from east, CCW)."""
    return float(wrap_pi(math.pi / 2 - yaw_ned))
