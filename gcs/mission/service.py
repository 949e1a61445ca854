"""The mission service: vehicles, running missions, live coverage and the telemetry feed.

What the API calls; it owns everything that lives longer than a request. All of it runs on the
server's asyncio loop; the database (:class:`gcs.store.Store`, blocking) is called on one
writer thread (:meth:`MissionService._db`) so the 20–50 Hz stream never waits for a disk,
and writes land in the order they were issued: with a pool of threads a vehicle's "returning"
written by the observer could commit after its "landed" written at the mission's end (the
observer is cancelled, its thread is not) and the store kept the stale phase.

- :class:`VehiclePool`: one link per configured vehicle (``Settings.vehicles``, each on its
  backend), connected in the background with retries, so a vehicle switched on after the
  service joins by itself. Vehicle ids: the spec's ``name`` or ``drone<k>``. A link lives as
  long as the service, and with it the vehicle's tank estimate (:mod:`gcs.vehicle.tank`): the
  liquid one mission leaves is what the next starts from, until a fill is given
  (:meth:`MissionService.set_tank`, or the mission's ``tank_fill_l``).
- :class:`ActiveMission`: a :class:`MissionRuntime` task plus a 10 Hz *observer* that feeds the
  as-applied map (:class:`gcs.coverage.live.LiveCoverage`) from telemetry — every position
  report since its last round, at the time it arrived, with the pump state the vehicle
  reported with it (the commanded state where a vehicle reports none, or a command is newer
  than the report can show) — and
  writes what changed to the store once a second: vehicle phases, new events, each vehicle's
  progress τᵢ as its breakpoint (so a service restart can resume every vehicle where it was),
  and a coverage snapshot every 10 s. At the end it writes the report (the paper's table).
  With ``refly_target_missed_pct``, the main passes are followed by gap re-fly rounds
  (:mod:`gcs.planning.gaps`): each a runtime of its own over the vehicles it needs, its
  paths added to the map's plan for the deviation; the store keeps the main plan's
  progress (a resume flies the plan, not a re-fly), closed once the target is met. A mission
  whose main passes leave a breakpoint unflown (given up with ``finish``, or not waited for)
  ends ``incomplete``, not ``completed``, unless its gap re-fly met the target; the report's
  ``left`` has the missed area and those breakpoints, its ``sorties`` what the start planned
  for the tanks aboard. The progress also records each tank level, which a resume after a
  restart gives back to a vehicle the new process knows no tank of.
- :class:`TelemetryFeed`: WebSocket fan-out. A frame of every vehicle's state at
  ``ws_rate_hz`` (≤ 10 Hz) and each mission event go into a bounded queue per client (oldest
  dropped when a client is slow), so no client can slow the flight loop or another client.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import math
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from gcs.config import Settings, VehicleSpec, pymavlink_url
from gcs.coverage.live import LiveCoverage
from gcs.mission.preflight import PreflightError
from gcs.mission.runtime import MissionConfig, MissionRuntime, wait_for
from gcs.mission.state import Phase
from gcs.planning.field import Field
from gcs.planning.gaps import FleetState, closable_missed_m2, plan_gap_refly_round
from gcs.planning.plan import Plan
from gcs.store import NewEvent, Store
from gcs.vehicle.link import LinkError, VehicleLink
from gcs.vehicle.mavlink_link import MavlinkLink
from gcs.vehicle.mavsdk_link import MavsdkHub, MavsdkLink
from gcs.vehicle.telemetry import VehicleState
from gcs.vehicle.tlog import TlogWriter

log = logging.getLogger(__name__)

# runtime events an operator must see as faults (the rest are information)
FAULT_WORDS = (
    "lost", "failed", "outside a spray segment", "autopilot switched", "not running", "guard:",
    "sent home", "RTL refused",
)  # fmt: skip
PUMP_REPORT_S = 1.5  # mission s: the reported pump state may lag a command this long


class ServiceError(RuntimeError):
    """A request the service refuses (the API turns it into 409/422): ``status`` and text."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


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


@dataclass
class ActiveMission:
    """A mission flying in this process."""

    id: str
    plan: Plan
    field: Field
    vehicle_ids: list[str]
    runtime: MissionRuntime
    coverage: LiveCoverage
    tlog: TlogWriter | None
    tlog_path: Path | None
    task: asyncio.Task | None = None
    observer: asyncio.Task | None = None
    events_seen: int = 0
    transitions_seen: int = 0
    phases: list[str] = field(default_factory=list)
    state: str = "preflight"
    main_runtime: MissionRuntime | None = None  # the main passes (``runtime`` while re-flying)
    refly: list[dict[str, Any]] = field(default_factory=list)  # one entry per re-fly round

    def __post_init__(self) -> None:
        if self.main_runtime is None:
            self.main_runtime = self.runtime

    @property
    def main(self) -> MissionRuntime:
        assert self.main_runtime is not None
        return self.main_runtime


class MissionService:
    """Missions flown by this process, the vehicles they fly and the telemetry feed."""

    def __init__(self, settings: Settings, store: Store) -> None:
        self.settings = settings
        self.store = store
        self.data_dir = Path(settings.data_dir)
        self.pool = VehiclePool(settings, self.data_dir / "tlogs")
        self.feed = TelemetryFeed()
        self.active: dict[str, ActiveMission] = {}
        self._tasks: list[asyncio.Task] = []
        self.started = time.monotonic()
        self._msg_rate = (time.monotonic(), 0, 0.0)
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gcs-store")

    async def _db(self, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """Run a store call on the writer thread: in issue order, off the loop.

        Shielded: a caller cancelled while its call is queued or running (the observer at a
        mission's end) leaves the call to run, before any call issued after it; unshielded,
        a queued call was dropped, and with it a phase the caller had already noted down.
        """
        loop = asyncio.get_running_loop()
        job = loop.run_in_executor(self._writer, functools.partial(call, *args, **kwargs))
        return await asyncio.shield(job)

    # -- life cycle ----------------------------------------------------------------------------

    async def start(self) -> list[str]:
        """Connect the vehicles, start the feed; missions in flight at a crash → interrupted."""
        interrupted = await self._db(self.store.mark_interrupted)
        for mid in interrupted:
            log.warning("mission %s was in flight when the service stopped: interrupted", mid)
        self.pool.start()
        loop = asyncio.get_running_loop()
        self._tasks.append(loop.create_task(self._broadcast()))
        return interrupted

    async def close(self) -> None:
        for am in list(self.active.values()):
            for t in (am.task, am.observer):
                if t is not None:
                    t.cancel()
        for t in self._tasks:
            t.cancel()
        for am in list(self.active.values()):
            for t in (am.task, am.observer):
                if t is not None:
                    with contextlib.suppress(asyncio.CancelledError, Exception):
                        await t
            with contextlib.suppress(Exception):  # latest progress and map, for a resume
                await self._sync(am)
                await self._snapshot(am)
            if am.tlog is not None:
                am.tlog.close()
        await self.pool.close()
        await asyncio.to_thread(self._writer.shutdown, True)  # the queued writes land first

    async def _broadcast(self) -> None:
        period = 1.0 / self.settings.ws_rate_hz
        while True:
            await asyncio.sleep(period)
            if self.feed.clients:
                self.feed.publish(
                    {"type": "telemetry", "utc": now_utc(), "vehicles": self.pool.states()}
                )

    # -- missions ------------------------------------------------------------------------------

    def busy_vehicles(self) -> dict[str, str]:
        """Vehicle id → the active mission flying it."""
        return {v: mid for mid, am in self.active.items() for v in am.vehicle_ids}

    def mission_config(self, overrides: dict[str, Any]) -> MissionConfig:
        base = {"rate_hz": self.settings.rate_hz, "time_scale": self.settings.time_scale}
        return MissionConfig(**{**base, **overrides})

    async def start_mission(
        self,
        mission_id: str,
        plan: Plan,
        fld: Field,
        vehicle_ids: list[str],
        config: dict[str, Any],
        start_at: dict[int, float] | None = None,
    ) -> ActiveMission:
        """Check the vehicles, then fly (a task); raises :class:`ServiceError` naming why not."""
        restored = None
        if start_at is not None:  # a resume: continue the as-applied map where it was left
            snap = await self._db(self.store.latest_coverage, mission_id)
            if snap is not None and snap.raster is not None:
                restored = LiveCoverage.restore(snap.raster)
        if mission_id in self.active:
            raise ServiceError(409, f"mission {mission_id} is already running")
        for vid in vehicle_ids:
            if vid not in self.pool.specs:
                raise ServiceError(422, f"vehicle_ids: {vid!r} is not a configured vehicle")
            if not self.pool.connected.get(vid) or vid not in self.pool.links:
                why = self.pool.errors.get(vid, "no heartbeat")
                raise ServiceError(409, f"vehicle {vid} is not connected ({why})")
            if vid in self.busy_vehicles():
                other = self.busy_vehicles()[vid]
                raise ServiceError(409, f"vehicle {vid} is flying mission {other}")
        if start_at is not None:
            await self._restore_tanks(mission_id, vehicle_ids, start_at)
        links: list[VehicleLink | None] = [self.pool.links[v] for v in vehicle_ids]
        cfg = self.mission_config(config)
        self.check_clearance(plan, cfg.control)
        runtime = MissionRuntime(plan, links, cfg, start_at=start_at, obstacles=fld.obstacles)
        # Samples are stamped in mission seconds but taken on the wall clock: a telemetry gap
        # is 1 s of wall time (at time_scale 3, 1 mission second is a mere 3 samples).
        cov = restored or LiveCoverage.from_plan(
            plan,
            fld.sprayable(plan.params.wind_from_deg),
            resolution=self.settings.coverage_resolution_m,
            max_gap_s=1.0 * self.settings.time_scale,
        )
        tlog_path = self.data_dir / "tlogs" / f"{mission_id}-{int(time.time())}.tlog"
        tlog = TlogWriter(tlog_path)
        self.pool.attach_tlog(vehicle_ids, tlog)
        am = ActiveMission(
            mission_id, plan, fld, vehicle_ids, runtime, cov, tlog, tlog_path,
            phases=["planned"] * len(vehicle_ids),
        )  # fmt: skip
        self.active[mission_id] = am
        await self._db(self.store.set_tlog_path, mission_id, str(tlog_path))
        await self._set_state(am, "preflight")
        loop = asyncio.get_running_loop()
        am.task = loop.create_task(self._fly(am))
        am.observer = loop.create_task(self._observe(am))
        return am

    def check_clearance(self, plan: Plan, control: str) -> None:
        """Refuse (422) a plan whose closest pass of an obstacle is nearer than what this
        control mode strays on these vehicles (``tracking_allowance_m``, measured) plus the
        drone's half-span: the plan's clearance must hold for the tracking the vehicles
        achieve, not for a perfect flight."""
        strays = self.settings.tracking_allowance_m.get(control)  # type: ignore[call-overload]
        kept = plan.metrics.min_obstacle_clearance_m
        if strays is None or kept is None:
            return
        need = strays + self.settings.drone_half_span_m
        if kept < need:
            clearance = plan.params.apf.clearance + need - kept
            raise ServiceError(
                422,
                f"plan passes {kept:.2f} m from an obstacle; {control} control strays up to "
                f"{strays:.2f} m on these vehicles (tracking_allowance_m) and a drone spans "
                f"{self.settings.drone_half_span_m:.2f} m: re-plan with apf.clearance ≥ "
                f"{clearance:.2f} m, or fly a control mode that tracks closer",
            )

    async def _set_state(self, am: ActiveMission, state: str, text: str | None = None) -> None:
        am.state = state
        await self._db(self.store.set_mission_state, am.id, state)
        msg = text or f"mission {state}"
        await self._db(self.store.add_event, am.id, "transition", msg, data=None)
        self.feed.publish({"type": "event", "mission": am.id, "kind": "transition", "text": msg})

    async def _fly(self, am: ActiveMission) -> None:
        rt = am.runtime
        try:
            await rt.preflight()
            await self._set_state(am, "running")
            try:
                await rt.fly()
            except RuntimeError as e:  # "no vehicle got airborne": aborted during take-off
                if not rt.aborted or isinstance(e, LinkError):
                    raise
                # No stream runs to see them down, and a take-off acked after the abort's RTL
                # leaves a vehicle hovering: send the armed ones home again, then wait.
                for i in rt.active:
                    if rt.links[i].state().armed:
                        await rt.links[i].rtl()
                await wait_for(
                    lambda: not any(rt.links[i].state().armed for i in rt.active),
                    120,
                    "every vehicle disarmed after the abort",
                )
            final = "aborted" if rt.aborted else "completed"
            if all(r.phase == Phase.FAILED for i, r in enumerate(rt.runs) if i in rt.active):
                final = "failed"
            text = None
            if final == "completed":
                await self._gap_refly(am)
                if (left := self.area_left(am)) is not None:  # a dry field is never completed
                    final = "incomplete"
                    who = ", ".join(b["vehicle_id"] for b in left["open_breakpoints"])
                    text = (
                        f"mission incomplete: {left['missed_m2']:.0f} m² "
                        f"({left['missed_pct']:.1f} %) missed; left unflown from the "
                        f"breakpoints of {who}"
                    )
            await self._finish(am, final, text)
        except PreflightError as e:
            await self._finish(am, "failed", f"preflight refused: {e}")
        except asyncio.CancelledError:
            raise
        except Exception as e:
            log.exception("mission %s failed", am.id)
            await self._finish(am, "failed", f"mission failed: {e}")

    async def _note(self, am: ActiveMission, text: str, kind: str = "info") -> None:
        """A mission event of the service's own (not of a runtime)."""
        await self._db(self.store.add_event, am.id, kind, text, data=None)
        self.feed.publish({"type": "event", "mission": am.id, "kind": kind, "text": text})

    def fleet_state(self, am: ActiveMission) -> FleetState:
        """Where each of the mission's vehicles is, whether it can fly a re-fly (connected,
        landed after the main passes, not lost or failed, battery and tank over the
        preflight's minimums) and the spray it has above the tank reserve."""
        main, cfg = am.main, am.main.cfg
        n = len(am.vehicle_ids)
        pos = np.zeros((n, 2))
        can = [False] * n
        left = np.full(n, np.nan)
        for i, vid in enumerate(am.vehicle_ids):
            link = self.pool.links.get(vid)
            if link is None:
                continue
            s = link.state()
            if math.isfinite(s.lat):
                pos[i] = s.enu[:2]
            if math.isfinite(s.tank_l):
                left[i] = s.tank_l - am.plan.params.tank_reserve_l
            r = main.runs[i]
            can[i] = (
                i in main.active
                and bool(self.pool.connected.get(vid))
                and math.isfinite(s.lat)
                and r.phase == Phase.LANDED
                and not r.lost
                and not (math.isfinite(s.battery_pct) and s.battery_pct < cfg.min_battery_pct)
                and not (cfg.require_tank and math.isfinite(s.tank_l) and s.tank_l < cfg.min_tank_l)
            )
        return FleetState(position=pos, can_fly=can, spray_left_l=left)

    def closable_m2(self, am: ActiveMission) -> float:
        """Missed area in regions a re-fly would fly (not slivers between swaths) [m²]."""
        cfg = am.main.cfg
        return closable_missed_m2(
            am.plan, am.coverage.grid, am.coverage.passes, cfg.refly_min_area_m2
        )

    async def _gap_refly(self, am: ActiveMission) -> None:
        """After the main passes, re-fly what the as-applied map shows missed
        (:mod:`gcs.planning.gaps`), round after round, until missed ≤ the mission's
        ``refly_target_missed_pct``, no region of ``refly_min_area_m2`` is left that a
        vehicle with spray can fly, ``refly_max_rounds`` are flown, or the operator aborts a
        round (its vehicles go home; the mission still completes: the main passes are
        done). Each round is a runtime of its own over the vehicles it needs."""
        cfg = am.main.cfg
        target = cfg.refly_target_missed_pct
        if target is None:
            return
        for k in range(1, cfg.refly_max_rounds + 1):
            before = am.coverage.coverage()
            if before.missed_pct <= target:
                await self._note(
                    am, f"gap re-fly: missed {before.missed_pct:.2f} % is within the "
                    f"{target:g} % target"
                )  # fmt: skip
                break
            g, gain = await asyncio.to_thread(
                plan_gap_refly_round,
                am.field,
                am.plan,
                am.coverage.grid,
                np.array(am.coverage.passes),
                self.fleet_state(am),
                k,  # each round sprays what the last left
                cfg.refly_min_area_m2,
            )
            if g is None:
                await self._note(
                    am, f"gap re-fly: missed {before.missed_pct:.2f} % (target {target:g} %), "
                    f"but no missed region of {cfg.refly_min_area_m2:g} m² or more yields a "
                    "leg a vehicle with spray left can fly"
                )  # fmt: skip
                break
            for why in g.left:
                await self._note(am, f"gap re-fly {k}: left unflown: {why}", "fault")
            names = ", ".join(am.vehicle_ids[i] for i in g.flyers)
            await self._note(
                am, f"gap re-fly {k}: {g.gap_m2:.1f} m² missed ({before.missed_pct:.2f} %, "
                f"target {target:g} %): {g.legs} legs by {names}, predicted missed "
                f"{g.plan.metrics.predicted_missed_pct:.2f} %"
            )  # fmt: skip
            links = [
                self.pool.links.get(vid) if i in g.flyers else None
                for i, vid in enumerate(am.vehicle_ids)
            ]
            rt = MissionRuntime(
                g.plan,
                links,
                cfg,
                start_at=dict.fromkeys(g.flyers, 0.0),
                obstacles=am.field.obstacles,
            )
            await self._sync(am)  # the previous runtime's last events, before the switch
            for i in g.flyers:
                tr = rt.trajectories[i]
                am.coverage.add_planned_path(i, tr.position, tr.spray)
            am.runtime, am.events_seen, am.transitions_seen = rt, 0, 0
            entry: dict[str, Any] = {
                "round": k,
                "closable_before_m2": round(self.closable_m2(am), 2),
                "vehicles": [am.vehicle_ids[i] for i in g.flyers],
                "legs": g.legs,
                "gap_m2": round(g.gap_m2, 2),
                "missed_before_pct": round(before.missed_pct, 3),
                "over_sprayed_before_pct": round(before.over_sprayed_pct, 3),
                "predicted_missed_pct": g.plan.metrics.predicted_missed_pct,
                "pump_gain": gain,
                "left": g.left,
            }
            am.refly.append(entry)
            try:
                await rt.preflight()
                await rt.fly()
            except PreflightError as e:
                await self._note(am, f"gap re-fly {k} refused: {e}", "fault")
                break
            except RuntimeError as e:  # a LinkError, or aborted during take-off
                log.warning("mission %s: gap re-fly %d: %s", am.id, k, e)
                await self._note(am, f"gap re-fly {k} failed: {e}", "fault")
                for i in rt.active:  # no stream sees them down: home any still armed
                    if rt.links[i].state().armed:
                        with contextlib.suppress(LinkError):
                            await rt.links[i].rtl()
                break
            finally:
                await self._sync(am)
                after = am.coverage.coverage()
                entry["missed_after_pct"] = round(after.missed_pct, 3)
                entry["over_sprayed_after_pct"] = round(after.over_sprayed_pct, 3)
                entry["closable_after_m2"] = round(self.closable_m2(am), 2)
            if rt.aborted:
                await self._note(am, f"gap re-fly {k} stopped by the operator")
                break
        if am.refly and am.coverage.coverage().missed_pct <= target:
            # the field is done: nothing of the main passes' open breakpoints is left to fly
            done = [{**self.progress_of(am, i), "remaining": False} for i in am.main.active]
            await self._db(self.store.set_breakpoints, am.id, done)

    async def _finish(self, am: ActiveMission, state: str, text: str | None = None) -> None:
        if am.observer is not None:
            am.observer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await am.observer
        await self._sync(am)
        report = self.report(am)
        await self._db(self.store.set_report, am.id, report)
        await self._snapshot(am)
        self.pool.attach_tlog(am.vehicle_ids, None)
        if am.tlog is not None:
            am.tlog.close()
        # Store first (event, then state), then leave ``active``: a reader that sees the
        # final state also sees its event, a closed tlog and ``flying`` false.
        msg = text or f"mission {state}"
        await self._db(self.store.add_event, am.id, "transition", msg, data=None)
        await self._db(self.store.set_mission_state, am.id, state)
        self.active.pop(am.id, None)
        am.state = state
        self.feed.publish({"type": "event", "mission": am.id, "kind": "transition", "text": msg})

    async def _observe(self, am: ActiveMission) -> None:
        """10 Hz: telemetry → as-applied map; 1 Hz: phases/events/progress → store."""
        for link in am.runtime.links:
            link.take_track()  # what was reported before the mission is not its map
        k = 0
        while True:
            await asyncio.sleep(0.1)
            self._sample(am)
            k += 1
            if k % 10 == 0:
                await self._sync(am)
            if k % 100 == 0:
                await self._snapshot(am)

    def _sample(self, am: ActiveMission) -> None:
        """Feed the as-applied map every position report since the last call, each at the
        time it arrived, with the pump state of that moment."""
        rt = am.runtime
        now = time.monotonic()
        scale = rt.cfg.time_scale
        q_max = rt.plan.params.pump_flow_max_l_min
        for i in rt.active:
            batch = rt.links[i].take_track()
            if batch.size == 0:
                continue
            r = rt.runs[i]
            reported = np.isfinite(batch.pump)
            pump = np.where(reported, batch.pump > 0.05, r.pump_on)
            level = np.where(reported, batch.pump, r.pump_level)
            # The reported pump lags an accepted command by up to one report period (10 Hz
            # on the pymavlink link, which asks for it; PX4's 1 Hz default on MAVSDK, a 4 m
            # strip at spray speed), so a command counts from its time until the report can
            # follow it (or the next command).
            tau = rt.tau_of(i) - (now - batch.t) * scale  # each report's mission time
            events = [e for e in r.pump_events[-8:] if e[2]]
            for k, (tau_e, on, _) in enumerate(events):
                until = tau_e + PUMP_REPORT_S
                if k + 1 < len(events):
                    until = min(until, events[k + 1][0])
                window = (tau >= tau_e) & (tau < until)
                pump = np.where(window, on, pump)
                level = np.where(window, r.pump_level, level)
            flying_plan = r.phase == Phase.SPRAYING and not rt.paused and i not in rt.regrouping
            am.coverage.add_many(
                i,
                batch.t * scale,
                batch.xy,
                pump,
                airborne=batch.airborne,
                on_plan=flying_plan,
                # l per minute of mission time, the time the map is kept in (the simulator's)
                flow_l_min=np.where(pump, level * q_max, 0.0),
                speed_m_s=batch.speed,
            )

    async def _sync(self, am: ActiveMission) -> None:
        rt = am.runtime
        events: list[NewEvent] = []
        for tr in rt.transitions[am.transitions_seen :]:
            text = f"vehicle {am.vehicle_ids[tr.vehicle]}: {tr.src} → {tr.dst} ({tr.reason})"
            events.append(NewEvent(am.id, "transition", text, vehicle=tr.vehicle, utc=tr.utc))
        am.transitions_seen = len(rt.transitions)
        for _mono, vehicle, text in rt.events[am.events_seen :]:
            kind = "fault" if any(w in text for w in FAULT_WORDS) else "info"
            events.append(NewEvent(am.id, kind, text, vehicle=vehicle))
        am.events_seen = len(rt.events)
        if events:
            await self._db(self.store.add_events, events)
            for e in events:
                self.feed.publish(
                    {"type": "event", "mission": am.id, "kind": e.kind, "text": e.text,
                     "vehicle": e.vehicle}
                )  # fmt: skip
        for i in rt.active:
            r = rt.runs[i]
            if am.phases[i] != str(r.phase) or r.lost:
                am.phases[i] = str(r.phase)
                await self._db(self.store.update_vehicle, am.id, i, phase=str(r.phase), lost=r.lost)
        if rt is am.main:  # a re-fly's progress is not the plan's (a resume flies the plan)
            progress = [self.progress_of(am, i) for i in rt.active]
            await self._db(self.store.set_breakpoints, am.id, progress)
        if am.state in ("running", "paused"):
            want = "paused" if rt.paused else "running"
            if want != am.state:
                await self._set_state(am, want)

    async def _restore_tanks(
        self, mission_id: str, vehicle_ids: list[str], start_at: dict[int, float]
    ) -> None:
        """A resume after a service restart: a vehicle whose tank this process knows nothing
        of (new link, no report) gets the level its estimate had when the mission's progress
        was last recorded (``progress_of``), with an event; a fresher estimate is kept."""
        rec = await self._db(self.store.get_mission, mission_id)
        stored = {
            int(b["vehicle"]): b
            for b in (rec.breakpoints if rec is not None else [])
            if isinstance(b, dict) and isinstance(b.get("tank_l"), int | float)
        }
        for i in start_at:
            link = self.pool.links.get(vehicle_ids[i])
            b = stored.get(i)
            if link is None or b is None or link.state().tank_source != "unknown":
                continue
            if b.get("tank_source") != "estimated" or not b["tank_l"] >= 0:
                continue
            link.fill_tank(float(b["tank_l"]))
            text = (
                f"vehicle {vehicle_ids[i]}: tank estimate restored to {b['tank_l']:.2f} L "
                "(its last recorded level)"
            )
            await self._db(self.store.add_event, mission_id, "info", text, vehicle=i)

    def area_left(self, am: ActiveMission) -> dict[str, Any] | None:
        """What the main passes left unflown: the breakpoints given up or still open
        (:meth:`MissionRuntime.left`) and the missed area; None when nothing is, or a gap
        re-fly brought missed within its target (the field is done)."""
        bps = am.main.left()
        if not bps:
            return None
        cov = am.coverage.coverage()
        target = am.main.cfg.refly_target_missed_pct
        if am.refly and target is not None and cov.missed_pct <= target:
            return None
        return {
            "missed_m2": round(cov.missed_m2, 2),
            "missed_pct": round(cov.missed_pct, 3),
            "open_breakpoints": [{**b, "vehicle_id": am.vehicle_ids[b["vehicle"]]} for b in bps],
        }

    async def finish_interrupted(self, mission_id: str) -> None:
        """End a mission a service restart interrupted without flying the rest: ``incomplete``
        where its recorded progress has a share left (``completed`` where none), the report
        from its last coverage snapshot with what is left."""
        rec = await self._db(self.store.get_mission, mission_id)
        if rec is None or rec.state != "interrupted":
            raise ServiceError(409, f"mission {mission_id} is not interrupted")
        bps = [b for b in rec.breakpoints if isinstance(b, dict) and b.get("remaining")]
        snap = await self._db(self.store.latest_coverage, mission_id)
        figs = dict(snap.figures) if snap is not None else {}
        left = None
        if bps:
            left = {
                "missed_m2": figs.get("missed_m2"),
                "missed_pct": figs.get("missed_pct"),
                "open_breakpoints": [
                    {
                        **{k: v for k, v in b.items() if k != "sorties"},
                        "given_up": True,
                        "vehicle_id": rec.vehicle_ids[int(b["vehicle"])],
                    }
                    for b in bps
                ],
            }
        recorded = [
            b["sorties"] for b in rec.breakpoints if isinstance(b, dict) and b.get("sorties")
        ]
        report = {**(rec.report or {}), **figs, "left": left, "sorties": recorded or None}
        state = "incomplete" if bps else "completed"
        await self._db(self.store.set_report, mission_id, report)
        text = f"mission {state}: finished after the interruption"
        if left is not None:
            text += f", {len(bps)} vehicle share(s) left unflown"
        await self._db(self.store.add_event, mission_id, "transition", text, data=None)
        await self._db(self.store.set_mission_state, mission_id, state)
        self.feed.publish({"type": "event", "mission": mission_id, "kind": "transition",
                           "text": text})  # fmt: skip

    def sorties_of(self, am: ActiveMission) -> list[dict[str, Any]] | None:
        """Per vehicle of the main passes, its sorties as the start planned them for the tank
        aboard (:attr:`MissionRuntime.tank_plan`), None before its preflight passed."""
        plan = am.main.tank_plan
        if not plan:
            return None
        return [{**plan[i], "vehicle_id": am.vehicle_ids[i]} for i in sorted(plan)]

    async def set_tank(self, vid: str, litres: float) -> dict[str, Any]:
        """The operator's or the farm system's word that vehicle ``vid``'s tank holds
        ``litres`` now (a refill): its estimate starts there. ServiceError: unknown (404),
        not connected or armed (409), more than the tank of the mission flying it (422)."""
        if vid not in self.pool.specs:
            raise ServiceError(404, f"vehicle {vid!r} is not configured")
        link = self.pool.links.get(vid)
        if link is None or not self.pool.connected.get(vid):
            why = self.pool.errors.get(vid, "no heartbeat")
            raise ServiceError(409, f"vehicle {vid} is not connected ({why}): no tank to fill")
        s = link.state()
        if s.armed:
            raise ServiceError(409, f"vehicle {vid} is armed: refill it on the ground")
        mid = self.busy_vehicles().get(vid)
        am = self.active.get(mid) if mid is not None else None
        cap = am.plan.params.tank_capacity_l if am is not None else None
        if cap is not None and litres > cap + 1e-9:
            raise ServiceError(
                422, f"fill_l: {litres:g} L is more than the {cap:g} L tank of mission {mid}"
            )
        link.fill_tank(litres)
        text = f"vehicle {vid}: tank filled to {litres:.2f} L"
        if am is not None:
            await self._note(am, text)
        else:
            await self._db(self.store.add_event, None, "operator", text, data=None)
        return self.pool.state(vid)

    def progress_of(self, am: ActiveMission, i: int) -> dict[str, Any]:
        """Where vehicle i stands in its share: τᵢ and whether the rest is still to fly, with
        its tank (so a resume after a restart starts from the level it had) and its sorties."""
        rt = am.main
        r = rt.runs[i]
        bp = rt.open_breakpoint.get(i) or rt.given_up.get(i)
        tau = bp.mission_time if bp is not None else rt.tau_of(i)
        done = r.phase == Phase.LANDED and bp is None and tau >= rt.t_end[i]
        return {
            "vehicle": i,
            "mission_time": tau,
            "remaining": not done and r.phase != Phase.FAILED,
            "phase": str(r.phase),
            "reason": bp.reason if bp is not None else "progress",
            "tank_l": tank if math.isfinite(tank := rt.links[i].state().tank_l) else None,
            "tank_source": rt.links[i].state().tank_source,
            "sorties": rt.tank_plan.get(i),
        }

    async def _snapshot(self, am: ActiveMission) -> None:
        figs = self.coverage_figures(am)
        raster = am.coverage.snapshot()
        await self._db(self.store.add_coverage_snapshot, am.id, figs, raster, keep_last=3)

    def coverage_figures(self, am: ActiveMission) -> dict[str, Any]:
        return am.coverage.figures().to_dict()

    def pump_commands(self, am: ActiveMission) -> list[dict[str, Any]]:
        """Per vehicle: pump switches commanded and acknowledged, main passes and the last
        re-fly round (flow updates under dose control are not counted)."""
        rts = [am.main] if am.runtime is am.main else [am.main, am.runtime]
        out = []
        for i in range(len(am.vehicle_ids)):
            ev = [e for rt in rts for e in rt.runs[i].pump_events]
            out.append({
                "commands": len(ev),
                "accepted": sum(1 for e in ev if e[2]),
                "on_at_end": bool(ev and ev[-1][1]),
            })  # fmt: skip
        return out

    def report(self, am: ActiveMission) -> dict[str, Any]:
        """The paper's table for this flight."""
        figs = self.coverage_figures(am)
        main = am.main
        return {
            **figs,
            "stream": main.stats.summary(),
            "phases": [str(main.runs[i].phase) for i in main.active],
            "breakpoints": [asdict(b) for b in main.breakpoints],
            "refly": am.refly,
            "pump": self.pump_commands(am),
            "sorties": self.sorties_of(am),
            "left": self.area_left(am),
            "predicted": {
                "missed_pct": am.plan.metrics.predicted_missed_pct,
                "over_sprayed_pct": am.plan.metrics.predicted_over_sprayed_pct,
                "operation_time_s": am.plan.metrics.predicted_operation_time_s,
            },
        }

    # -- operator commands ---------------------------------------------------------------------

    def _get(self, mission_id: str) -> ActiveMission:
        am = self.active.get(mission_id)
        if am is None:
            raise ServiceError(409, f"mission {mission_id} is not flying")
        return am

    async def command(self, mission_id: str, what: str, vehicle: int | None = None) -> None:
        am = self._get(mission_id)
        rt = am.runtime
        if what == "pause":
            if am.state != "running":
                raise ServiceError(409, f"mission {mission_id} is {am.state}, not running")
            rt.pause()
        elif what == "resume":
            if am.state != "paused":
                raise ServiceError(409, f"mission {mission_id} is {am.state}, not paused")
            rt.resume()
        elif what == "abort":
            rt.abort("operator abort")
        elif what == "finish":
            rt.finish("finished by the operator or the farm system")
        elif what in ("rtl", "resume_vehicle"):
            if vehicle is None or vehicle not in rt.active:
                raise ServiceError(404, f"vehicle index {vehicle} is not in mission {mission_id}")
            if what == "rtl":
                rt.rtl_vehicle(vehicle, "operator RTL")
            elif rt.runs[vehicle].lost:
                try:
                    rt.resume_vehicle(vehicle)
                except RuntimeError as e:
                    raise ServiceError(409, str(e)) from None
            else:
                try:
                    await rt.resume_from_breakpoint(vehicle, wait_launch=False)
                except (RuntimeError, PreflightError) as e:
                    raise ServiceError(409, str(e)) from None
        else:
            raise ServiceError(422, f"unknown command {what!r}")
        await self._db(
            self.store.add_event, mission_id, "operator", f"operator: {what}", vehicle=vehicle
        )
        await self._sync(am)


__all__ = ["ActiveMission", "MissionService", "ServiceError", "TelemetryFeed", "VehiclePool"]
