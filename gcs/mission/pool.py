"""The vehicles and the telemetry feed of the mission service (:mod:`gcs.mission.service`).

- :class:`VehiclePool`: one link per configured vehicle (``Settings.vehicles``, each on its
  backend), connected in the background with retries, so a vehicle switched on after the
  service joins by itself. Vehicle ids: the spec's ``name`` or ``drone<k>``. A link lives as
  long as the service, and with it the vehicle's tank estimate (:mod:`gcs.vehicle.tank`): the
  liquid one mission leaves is what the next starts from, until a fill is given
  (:meth:`MissionService.set_tank`, or the mission's ``tank_fill_l``).
- :class:`TelemetryFeed`: WebSocket fan-out. A frame of every vehicle's state at
  ``ws_rate_hz`` (≤ 10 Hz) and each mission event go into a bounded queue per client (oldest
  dropped when a client is slow), so no client can slow the flight loop or another client.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from gcs.config import Settings, VehicleSpec, pymavlink_url
from gcs.vehicle.link import VehicleLink
from gcs.vehicle.mavlink_link import MavlinkLink
from gcs.vehicle.mavsdk_link import MavsdkHub, MavsdkLink
from gcs.vehicle.telemetry import VehicleState
from gcs.vehicle.tlog import TlogWriter

log = logging.getLogger("gcs.mission.service")  # the service's log, as before the split


def now_utc() -> str:
    return datetime.now(UTC).isoformat()


def state_dict(vehicle_id: str, s: VehicleState, connected: bool) -> dict[str, Any]:
    """A vehicle's state as JSON (NaN → None), as the API and the WebSocket send it."""

    def num(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    return {
        "id": vehicle_id,
        "connected": connected,
        "sys_id": s.sys_id,
        "autopilot": s.autopilot,
        "lat": num(s.lat),
        "lon": num(s.lon),
        "alt_rel": num(s.alt_rel),
        "velocity_enu": [num(v) for v in s.velocity_enu],
        "speed": num(math.hypot(*s.velocity_enu[:2])),
        "heading_deg": num((90.0 - math.degrees(s.attitude[2])) % 360.0),
        "mode": s.mode,
        "armed": s.armed,
        "in_air": s.in_air,
        "battery_pct": num(s.battery_pct),
        "tank_l": num(s.tank_l),
        "tank_source": s.tank_source,
        "pump": num(s.pump),
        "gps_fix": s.gps_fix,
        "satellites": s.satellites,
        "link_quality": s.link_quality,
        "last_heard_s": num(s.silent_for()) if s.heartbeats else None,
    }


class VehiclePool:
    """The configured vehicles' links, connected (and reconnected) in the background."""

    def __init__(self, settings: Settings, tlog_dir: Path) -> None:
        self.settings = settings
        self.specs: dict[str, VehicleSpec] = {}
        for k, spec in enumerate(settings.vehicles):
            vid = spec.name or f"drone{k + 1}"
            if vid in self.specs:
                raise ValueError(f"GCS_VEHICLES: vehicle name {vid!r} is used twice")
            self.specs[vid] = spec
        self.hub: MavsdkHub | None = None
        self.links: dict[str, VehicleLink] = {}
        self.connected: dict[str, bool] = dict.fromkeys(self.specs, False)
        self.errors: dict[str, str] = {}
        self._tasks: list[asyncio.Task] = []
        self.tlog_dir = tlog_dir

    def _make(self, vid: str) -> VehicleLink:
        spec = self.specs[vid]
        if self.settings.backend_of(spec) == "mavsdk":
            if self.hub is None:
                self.hub = MavsdkHub()
            return MavsdkLink(self.hub, spec.url, sys_id=spec.sys_id)
        return MavlinkLink(pymavlink_url(spec.url), sys_id=spec.sys_id)

    async def _keep_connected(self, vid: str) -> None:
        while True:
            link = self.links.get(vid)
            if link is None:
                link = self.links[vid] = self._make(vid)
                try:
                    await link.connect(timeout=10.0)
                    await link.identify()
                    self.connected[vid] = True
                    self.errors.pop(vid, None)
                    log.info("vehicle %s connected (%s)", vid, self.specs[vid].url)
                except Exception as e:
                    self.errors[vid] = str(e)
                    with contextlib.suppress(Exception):
                        await link.close()
                    del self.links[vid]
                    await asyncio.sleep(2.0)
                    continue
            self.connected[vid] = link.state().silent_for() < 5.0
            await asyncio.sleep(1.0)

    def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._tasks = [loop.create_task(self._keep_connected(v)) for v in self.specs]

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        for link in self.links.values():
            with contextlib.suppress(Exception):
                await link.close()
        if self.hub is not None:
            self.hub.close()

    def state(self, vid: str) -> dict[str, Any]:
        link = self.links.get(vid)
        s = link.state() if link is not None else VehicleState()
        return state_dict(vid, s, self.connected.get(vid, False))

    def states(self) -> list[dict[str, Any]]:
        return [self.state(v) for v in self.specs]

    def attach_tlog(self, vids: list[str], tlog: TlogWriter | None) -> None:
        """Record these vehicles' traffic to ``tlog`` (None: stop recording)."""
        for vid in vids:
            link = self.links.get(vid)
            if isinstance(link, MavlinkLink):
                link.tlog = tlog
        if self.hub is not None and any(isinstance(self.links.get(v), MavsdkLink) for v in vids):
            self.hub.tlog = tlog

    def messages_received(self) -> int:
        return sum(int(getattr(link, "received", 0)) for link in self.links.values())


class TelemetryFeed:
    """Bounded per-client queues; frames and events are dropped for a slow client only."""

    def __init__(self, maxsize: int = 50) -> None:
        self.clients: set[asyncio.Queue[dict[str, Any]]] = set()
        self.maxsize = maxsize
        self.dropped = 0

    def subscribe(self) -> asyncio.Queue[dict[str, Any]]:
        q: asyncio.Queue[dict[str, Any]] = asyncio.Queue(self.maxsize)
        self.clients.add(q)
        return q

    def unsubscribe(self, q: asyncio.Queue[dict[str, Any]]) -> None:
        self.clients.discard(q)

    def publish(self, msg: dict[str, Any]) -> None:
        for q in list(self.clients):
            if q.full():
                with contextlib.suppress(asyncio.QueueEmpty):
                    q.get_nowait()
                self.dropped += 1
            q.put_nowait(msg)


__all__ = ["TelemetryFeed", "VehiclePool", "now_utc", "state_dict"]
