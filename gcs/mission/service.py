"""The mission service: vehicles, running missions, live coverage and the telemetry feed.

What the API calls; it owns everything that lives longer than a request. All of it runs on the
server's asyncio loop; the database (:class:`gcs.store.Store`, blocking) is called on one
writer thread (:meth:`MissionService._db`) so the 20–50 Hz stream never waits for a disk,
and writes land in the order they were issued: with a pool of threads a vehicle's "returning"
written by the observer could commit after its "landed" written at the mission's end (the
observer is cancelled, its thread is not) and the store kept the stale phase.

Its parts, one concern each:

- :class:`VehiclePool` (:mod:`.pool`): one link per configured vehicle (``Settings.vehicles``,
  each on its backend), connected in the background with retries, so a vehicle switched on after
  the service joins by itself. Vehicle ids: the spec's ``name`` or ``drone<k>``. A link lives as
  long as the service, and with it the vehicle's tank estimate (:mod:`gcs.vehicle.tank`): the
  liquid one mission leaves is what the next starts from, until a fill is given
  (:meth:`MissionService.set_tank`, or the mission's ``tank_fill_l``).
- :class:`ActiveMission` (:mod:`.active`): a :class:`MissionRuntime` task plus a 10 Hz
  *observer*; the observer, the store's writes and the report in :mod:`.service_observe`, gap
  re-fly rounds in :mod:`.service_refly`, tanks, sorties and what is left unflown in
  :mod:`.service_tanks`. The mission's start, its flight and its end (and the operator's
  commands) stay here.
- :class:`TelemetryFeed` (:mod:`.pool`): WebSocket fan-out. A frame of every vehicle's state at
  ``ws_rate_hz`` (≤ 10 Hz) and each mission event go into a bounded queue per client (oldest
  dropped when a client is slow), so no client can slow the flight loop or another client.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from gcs.config import Settings
from gcs.coverage.live import LiveCoverage
from gcs.mission.active import ActiveMission, ServiceError
from gcs.mission.pool import TelemetryFeed, VehiclePool, now_utc
from gcs.mission.preflight import PreflightError
from gcs.mission.runtime import MissionConfig, MissionRuntime, wait_for
from gcs.mission.service_observe import ObserveMixin
from gcs.mission.service_refly import ReflyMixin
from gcs.mission.service_tanks import TanksMixin
from gcs.mission.state import Phase
from gcs.planning.field import Field
from gcs.planning.plan import Plan
from gcs.store import Store
from gcs.vehicle.link import LinkError, VehicleLink
from gcs.vehicle.tlog import TlogWriter

log = logging.getLogger(__name__)


class MissionService(ObserveMixin, ReflyMixin, TanksMixin):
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

    def busy_vehicles(self) -> dict[str, str]:
        """Vehicle id → the active mission flying it."""
        return {v: mid for mid, am in self.active.items() for v in am.vehicle_ids}

    def mission_config(self, overrides: dict[str, Any]) -> MissionConfig:
        base = {
            "rate_hz": self.settings.rate_hz,
            "time_scale": self.settings.time_scale,
            "drone_half_span_m": self.settings.drone_half_span_m,
            "drag_feedforward": self.settings.drag_feedforward,
            "drag_prior_per_s": self.settings.drag_prior_per_s,
            "smc_gains": self.settings.smc_gains,
        }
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
