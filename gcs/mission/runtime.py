"""The mission runtime: one plan flown by N vehicle links, from preflight to landing.

Sequence. ``preflight`` (checks of :mod:`.preflight` polled until all pass or a timeout, then a
:class:`PreflightError` naming each vehicle and check; geofence = the field's convex hull grown
by ``geofence_margin_m``; failsafe parameters from :class:`FailsafeChoice` through the
autopilot's behaviour, with per-vehicle return altitudes) → ``takeoff`` (vehicle i arms and
climbs ``i × takeoff_stagger_s`` after the first, to its own transit altitude
``spray_height + transit_alt_extra + i × transit_alt_step``: altitude separation while the
paths to the formation's slots cross) → ``transit`` (offboard: a carrot moving at
``transit_speed`` to the first sample of its trajectory at transit altitude; when every live
vehicle is there, all descend to the plan's start; when all are there the formation is
assembled) → ``spraying`` (the plan at mission time τ) → ``returning`` (RTL) → ``landed``.

One clock. A single asyncio task streams every vehicle: tick k is due at ``t0 + k/rate`` on the
loop's monotonic clock (not ``sleep(1/rate)`` after the work, which drifts by the work time);
a tick that is late by more than a period is skipped rather than sent in a burst, and counted.
Mission time is ``τ = τ_base + (now − t_base) × time_scale`` (``time_scale`` = the simulator's
speed-up; 1 for real vehicles), frozen while paused. Setpoints are global
(``SET_POSITION_TARGET_GLOBAL_INT``, altitude relative to each vehicle's home): the plan's ENU
about the plan origin goes through :class:`gcs.geo.LocalFrame` to lat/lon, so no vehicle's local
frame is assumed (DESIGN §3). Plan z is taken as height above each vehicle's home (flat field).

Pump. At each tick the planned spray flag of a spraying vehicle is compared with the pump state
last commanded; a change fires one ``set_pump`` (a task, so the stream never waits for an ack):
commands land on the plan's segment boundaries to within one tick. Every command is logged in
``VehicleRun.pump_events`` as (τ, on, accepted).

Operator. :meth:`pause` (pump off, all Hold, τ frozen), :meth:`resume` (stream from the frozen
τ, re-enter offboard), :meth:`abort` (pump off, all RTL, phase ``aborted``), :meth:`rtl_vehicle`
(one vehicle home, a breakpoint recorded), :meth:`resume_vehicle` (a lost vehicle that is back is
streamed and commanded again only through this call).

Faults. A vehicle silent for ``lost_after_s`` (3 s) is marked lost: it is no longer streamed
(its offboard-loss failsafe brings it home) or commanded, the others carry on; it stays lost
when it is heard again, until :meth:`resume_vehicle`. (Lost detection runs in the stream loop,
i.e. from transit on; during take-off a silent vehicle fails its altitude wait instead.) At
the end a still-lost vehicle is ``failed`` ("lost"). While spraying, battery below
``breakpoint_battery_pct`` or tank below ``breakpoint_tank_l`` sends that vehicle home and
records a :class:`Breakpoint` (τ, ENU position, reason) for a later resume after refill (the
resume-from-breakpoint flight itself is not implemented yet).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import shapely
from shapely.geometry import shape

from gcs.control.setpoints import ReferenceSampler
from gcs.geo import LocalFrame, yaw_enu_to_ned
from gcs.mission.fallback import mission_items
from gcs.mission.preflight import PreflightError, PreflightFailure, check_vehicle
from gcs.mission.state import TERMINAL, Breakpoint, Phase, Transition, VehicleRun
from gcs.planning.plan import Plan
from gcs.vehicle.autopilot import FailsafeChoice, Mode
from gcs.vehicle.link import LinkError, PositionSetpoint, VehicleLink

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MissionConfig:
    """The mission's choices (times in wall seconds unless said otherwise)."""

    rate_hz: float = 20.0
    time_scale: float = 1.0
    preflight_timeout_s: float = 20.0
    min_battery_pct: float = 30.0
    min_tank_l: float = 0.5
    require_tank: bool = True
    geofence_margin_m: float = 20.0
    upload_geofence: bool = True
    takeoff_stagger_s: float = 1.0
    takeoff_timeout_s: float = 30.0
    transit_alt_extra: float = 2.0
    transit_alt_step: float = 1.5
    transit_speed: float = 3.0  # m/s, mission time
    arrive_tol_m: float = 1.0
    offboard_warmup_s: float = 0.3
    end_hold_s: float = 1.0  # mission time at the last sample before returning
    lost_after_s: float = 3.0
    breakpoint_battery_pct: float = 20.0
    breakpoint_tank_l: float = 0.02
    failsafe: FailsafeChoice = field(default_factory=FailsafeChoice)


@dataclass
class StreamStats:
    ticks: int = 0
    skipped: int = 0
    lateness: deque[float] = field(default_factory=lambda: deque(maxlen=20000))

    def summary(self) -> dict[str, float]:
        a = np.asarray(self.lateness) if self.lateness else np.zeros(1)
        return {
            "ticks": self.ticks,
            "skipped": self.skipped,
            "late_p50_ms": float(np.percentile(a, 50) * 1e3),
            "late_p99_ms": float(np.percentile(a, 99) * 1e3),
            "late_max_ms": float(a.max() * 1e3),
        }


class MissionRuntime:
    """Fly ``plan`` with ``links[i]`` flying ``plan.drones[i]``."""

    def __init__(
        self, plan: Plan, links: Sequence[VehicleLink], config: MissionConfig | None = None
    ) -> None:
        if len(links) != len(plan.drones):
            raise ValueError(f"{len(links)} links for a plan of {len(plan.drones)} drones")
        self.plan = plan
        self.links = list(links)
        self.cfg = config or MissionConfig()
        self.frame = LocalFrame(plan.origin.lon, plan.origin.lat)
        self.sampler = ReferenceSampler(plan.trajectories())
        self.n = len(links)
        self.runs = [VehicleRun(i) for i in range(self.n)]
        for link in self.links:
            link.set_frame(self.frame)
        self.transitions: list[Transition] = []
        self.breakpoints: list[Breakpoint] = []
        self.events: list[tuple[float, int | None, str]] = []
        self.stats = StreamStats()
        self.stage = "planned"  # planned | transit | descend | plan | return | done
        self.paused = False
        self.tau = self.sampler.t_start
        self._tau_base = self.sampler.t_start
        self._t_base = 0.0
        self._tasks: set[asyncio.Task] = set()
        self._stream_since = [math.inf] * self.n
        self._offboard_asked = [-math.inf] * self.n
        self._transit_from: list[np.ndarray] = [np.zeros(3)] * self.n
        self._transit_t0 = 0.0
        first = self.sampler.sample(self.sampler.t_start)
        self._start = first.position.copy()
        self._start_yaw = first.yaw.copy()
        sh = plan.params.spray_height
        self.transit_alt = [
            sh + self.cfg.transit_alt_extra + i * self.cfg.transit_alt_step for i in range(self.n)
        ]
        self._paused_streaming: list[int] = []

    # -- bookkeeping ---------------------------------------------------------------------------

    def _move(self, i: int, dst: Phase, reason: str) -> None:
        r = self.runs[i]
        if r.phase == dst:
            return
        r.move(dst, reason, self.transitions)
        log.info("vehicle %d: %s (%s)", i, dst, reason)

    def _event(self, vehicle: int | None, text: str) -> None:
        self.events.append((time.monotonic(), vehicle, text))
        log.info("vehicle %s: %s", vehicle, text)

    def _spawn(self, coro: Awaitable[Any], i: int | None, what: str) -> asyncio.Task:
        async def guarded() -> Any:
            try:
                return await coro
            except (TimeoutError, LinkError) as e:
                self._event(i, f"{what} failed: {e}")
                return False

        task = asyncio.get_running_loop().create_task(guarded())
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return task

    # -- preflight and take-off ----------------------------------------------------------------

    def preflight_failures(self) -> list[PreflightFailure]:
        now = time.monotonic()
        c = self.cfg
        out: list[PreflightFailure] = []
        for i, link in enumerate(self.links):
            out += check_vehicle(
                i, link.state(), now, c.min_battery_pct, c.min_tank_l, c.require_tank
            )
        return out

    def geofence_latlon(self) -> list[tuple[float, float]]:
        """The field's convex hull grown by the margin, as (lat, lon) vertices."""
        geom = shape(self.plan.boundary)
        lon, lat = shapely.get_coordinates(geom).T
        x, y = self.frame.to_enu(lon, lat)
        hull = shapely.MultiPoint(np.column_stack([x, y])).convex_hull
        ring = hull.buffer(self.cfg.geofence_margin_m, quad_segs=2).exterior.coords[:-1]
        xs, ys = np.asarray(ring).T
        lo, la = self.frame.to_lonlat(xs, ys)
        return [(float(a), float(o)) for a, o in zip(la, lo, strict=True)]

    async def preflight(self) -> None:
        for i in range(self.n):
            self._move(i, Phase.PREFLIGHT, "mission started")
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.preflight_timeout_s
        while (failures := self.preflight_failures()) and loop.time() < deadline:
            await asyncio.sleep(0.2)
        if failures:
            for f in failures:
                self._move(f.vehicle, Phase.FAILED, f"preflight: {f.check}: {f.detail}")
            raise PreflightError(failures)
        fence = self.geofence_latlon()

        async def setup(i: int, link: VehicleLink) -> None:
            fs = self.cfg.failsafe
            alt = self.transit_alt[i]
            choice = FailsafeChoice(
                fs.offboard_loss_s, fs.gcs_loss_s, fs.gcs_loss_action, alt, alt, fs.takeoff_speed
            )
            for name, value in link.behaviour.failsafe_params(choice).items():
                await link.param_set(name, value)
            if self.cfg.upload_geofence and not await link.upload_geofence(fence):
                raise LinkError(f"geofence refused: {link.last_error}")

        await asyncio.gather(*(setup(i, link) for i, link in enumerate(self.links)))
        self._event(None, "preflight passed; failsafes set, geofence uploaded")

    async def _takeoff_one(self, i: int) -> None:
        link, c = self.links[i], self.cfg
        await asyncio.sleep(i * c.takeoff_stagger_s)
        if self.runs[i].phase != Phase.PREFLIGHT:  # aborted while waiting for its slot
            return
        self._move(i, Phase.TAKEOFF, f"staggered take-off slot {i}")
        loop = asyncio.get_running_loop()
        deadline = loop.time() + c.takeoff_timeout_s
        while not await link.arm():
            if self.runs[i].phase != Phase.TAKEOFF:
                return
            if loop.time() > deadline:
                self._move(i, Phase.FAILED, f"arming refused: {link.last_error}")
                return
            await asyncio.sleep(0.3)
        alt = self.transit_alt[i]
        if not await link.takeoff(alt):
            self._move(i, Phase.FAILED, f"take-off refused: {link.last_error}")
            return
        while link.state().alt_rel < alt - 1.0 and self.runs[i].phase == Phase.TAKEOFF:
            if loop.time() > deadline:
                self._move(i, Phase.FAILED, f"take-off did not reach {alt:.1f} m")
                return
            await asyncio.sleep(0.05)
        s = link.state()
        self._transit_from[i] = np.array([s.enu[0], s.enu[1], alt])
        if self.runs[i].phase == Phase.TAKEOFF:  # not aborted / sent home meanwhile
            self._move(i, Phase.TRANSIT, f"airborne at {s.alt_rel:.1f} m")

    # -- the stream ----------------------------------------------------------------------------

    async def run(self) -> dict[str, Any]:
        """Fly the whole mission; returns :meth:`summary`."""
        await self.preflight()
        await asyncio.gather(*(self._takeoff_one(i) for i in range(self.n)))
        if not any(r.phase == Phase.TRANSIT for r in self.runs):
            raise RuntimeError("no vehicle got airborne")
        loop = asyncio.get_running_loop()
        self._transit_t0 = loop.time()
        if self.stage == "planned":  # an abort during take-off already set "return"
            self.stage = "transit"
        for i, r in enumerate(self.runs):
            if r.phase == Phase.TRANSIT:
                self._start_stream(i, loop.time())
        try:
            await self._stream()
        finally:
            for t in list(self._tasks):
                t.cancel()
        return self.summary()

    def _start_stream(self, i: int, now: float) -> None:
        self.runs[i].streaming = True
        self._stream_since[i] = now

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        dt = 1.0 / self.cfg.rate_hz
        t0 = loop.time()
        k = 0
        while self.stage != "done":
            now = loop.time()
            due = t0 + k * dt
            self.stats.lateness.append(max(0.0, now - due))
            self._tick(now)
            self.stats.ticks += 1
            k += 1
            if loop.time() > t0 + k * dt + dt:  # more than a period late: skip, do not burst
                missed = int((loop.time() - t0) / dt) - k + 1
                self.stats.skipped += missed
                k += missed
            await asyncio.sleep(max(0.0, t0 + k * dt - loop.time()))

    def _mission_time(self, now: float) -> float:
        if self.stage != "plan" or self.paused:
            return self.tau
        return self._tau_base + (now - self._t_base) * self.cfg.time_scale

    def _tick(self, now: float) -> None:
        c = self.cfg
        mono = time.monotonic()
        states = [link.state() for link in self.links]
        for i, (r, s) in enumerate(zip(self.runs, states, strict=True)):
            watched = not r.lost and r.phase not in (Phase.PLANNED, Phase.PREFLIGHT)
            settled = r.done and not s.armed
            if watched and not settled and s.silent_for(mono) > c.lost_after_s:
                self._mark_lost(i, s.silent_for(mono))
            if r.lost:
                continue
            if r.phase in (Phase.RETURNING, Phase.ABORTED) and not s.armed and s.heartbeats:
                if r.phase == Phase.RETURNING:
                    self._move(i, Phase.LANDED, "disarmed after return")
                r.streaming = False
            if r.phase == Phase.SPRAYING and not self.paused:
                why = None
                if s.battery_pct < c.breakpoint_battery_pct:
                    why = f"low battery {s.battery_pct:.0f} %"
                elif s.tank_l < c.breakpoint_tank_l:
                    why = f"tank empty {s.tank_l:.2f} L"
                if why:
                    self.rtl_vehicle(i, why)
        self.tau = self._mission_time(now)
        self._advance_stage(states, now)
        self._send_all(states, now)
        self._maybe_finish(states)

    def _mark_lost(self, i: int, silent: float) -> None:
        r = self.runs[i]
        r.lost, r.lost_at, r.streaming = True, time.monotonic(), False
        self._event(i, f"lost: silent for {silent:.1f} s")
        if r.phase == Phase.SPRAYING:
            s = self.links[i].state()
            self.breakpoints.append(Breakpoint(i, self.tau, s.enu, "lost"))

    def _live(self) -> list[int]:
        return [
            i
            for i, r in enumerate(self.runs)
            if r.streaming and not r.lost and r.phase in (Phase.TRANSIT, Phase.SPRAYING)
        ]

    def _transit_point(self, i: int, now: float) -> np.ndarray:
        target = np.array([*self._start[i, :2], self.transit_alt[i]])
        if self.stage == "descend":
            return np.array([*self._start[i, :2], self._start[i, 2]])
        a = self._transit_from[i]
        d = target - a
        length = float(np.linalg.norm(d))
        run = (now - self._transit_t0) * self.cfg.transit_speed * self.cfg.time_scale
        return target if length <= run or length < 1e-6 else a + d * (run / length)

    def _advance_stage(self, states: Sequence[Any], now: float) -> None:
        live = self._live()
        if self.stage in ("transit", "descend") and not self.paused:
            if not live:
                return
            want = "transit" if self.stage == "transit" else "descend"
            ok = True
            for i in live:
                p = np.array([*states[i].enu[:2], states[i].alt_rel])
                goal = (
                    np.array([*self._start[i, :2], self.transit_alt[i]])
                    if want == "transit"
                    else self._start[i]
                )
                ok &= bool(np.linalg.norm(p - goal) < self.cfg.arrive_tol_m)
            if ok and self.stage == "transit":
                self.stage = "descend"
                self._event(None, "formation slots reached; descending to spray height")
            elif ok:
                self.stage = "plan"
                self._tau_base, self._t_base = self.sampler.t_start, now
                self.tau = self.sampler.t_start
                for i in live:
                    self._move(i, Phase.SPRAYING, "formation assembled at the first lane")
                self._event(None, "formation assembled; plan started")
        elif self.stage == "plan" and self.tau > self.sampler.t_end + self.cfg.end_hold_s:
            self.stage = "return"
            for i in live:
                self._return(i, "plan complete", Phase.RETURNING)

    def _send_all(self, states: Sequence[Any], now: float) -> None:
        live = self._live()
        if not live or self.paused:
            return
        ref = self.sampler.sample(self.tau) if self.stage == "plan" else None
        pts = np.empty((len(live), 3))
        for j, i in enumerate(live):
            pts[j] = ref.position[i] if ref is not None else self._transit_point(i, now)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
        for j, i in enumerate(live):
            link = self.links[i]
            if ref is not None:
                v, a = ref.velocity[i], ref.acceleration[i]
                sp = PositionSetpoint(
                    float(lat[j]),
                    float(lon[j]),
                    float(pts[j, 2]),
                    (float(v[1]), float(v[0]), float(-v[2])),
                    (float(a[1]), float(a[0]), float(-a[2])),
                    float(yaw_enu_to_ned(ref.yaw[i])),
                )
            else:
                yaw = float(yaw_enu_to_ned(self._start_yaw[i]))
                sp = PositionSetpoint(float(lat[j]), float(lon[j]), float(pts[j, 2]), yaw_ned=yaw)
            link.send_setpoint(sp)
            r = self.runs[i]
            if ref is not None and r.phase == Phase.SPRAYING and bool(ref.spray[i]) != r.pump_on:
                self._pump(i, bool(ref.spray[i]))
            if (
                states[i].mode != Mode.OFFBOARD
                and now - self._stream_since[i] >= self.cfg.offboard_warmup_s
                and now - self._offboard_asked[i] > 1.5
            ):
                self._offboard_asked[i] = now
                self._spawn(link.start_offboard(), i, "offboard")

    def _pump(self, i: int, on: bool) -> None:
        r = self.runs[i]
        r.pump_on = on
        tau = self.tau

        async def go() -> bool:
            ok = await self.links[i].set_pump(1.0 if on else 0.0)
            r.pump_events.append((tau, on, bool(ok)))
            return ok

        self._spawn(go(), i, f"pump {'on' if on else 'off'}")

    def _return(self, i: int, reason: str, phase: Phase) -> None:
        r = self.runs[i]
        r.streaming = False
        if r.pump_on:
            self._pump(i, False)
        self._move(i, phase, reason)
        self._spawn(self.links[i].rtl(), i, "rtl")

    def _maybe_finish(self, states: Sequence[Any]) -> None:
        def settled(i: int) -> bool:
            r = self.runs[i]
            return r.lost or (r.phase in TERMINAL and not states[i].armed)

        if all(settled(i) for i in range(self.n)):
            for i, r in enumerate(self.runs):
                if r.lost and r.phase not in TERMINAL:
                    self._move(i, Phase.FAILED, "lost, not recovered")
            self.stage = "done"

    # -- operator ------------------------------------------------------------------------------

    def pause(self) -> None:
        """All vehicles Hold; pump off; mission time frozen."""
        if self.paused:
            return
        self.tau = self._mission_time(asyncio.get_running_loop().time())
        self.paused = True
        self._paused_streaming = self._live()
        for i in self._paused_streaming:
            self.runs[i].streaming = False
            if self.runs[i].pump_on:
                self._pump(i, False)
            self._spawn(self.links[i].hold(), i, "hold")
        self._event(None, f"paused at τ = {self.tau:.2f} s")

    def resume(self) -> None:
        """Stream again from the frozen mission time; offboard is re-entered after warm-up."""
        if not self.paused:
            return
        now = asyncio.get_running_loop().time()
        self._tau_base, self._t_base = self.tau, now
        self.paused = False
        for i in self._paused_streaming:
            if not self.runs[i].lost and self.runs[i].phase in (Phase.TRANSIT, Phase.SPRAYING):
                self._start_stream(i, now)
        self._event(None, f"resumed at τ = {self.tau:.2f} s")

    def abort(self, reason: str = "operator abort") -> None:
        """Every vehicle that is not done returns home; phases become ``aborted``."""
        for i, r in enumerate(self.runs):
            if r.phase in (Phase.TAKEOFF, Phase.TRANSIT, Phase.SPRAYING, Phase.RETURNING):
                if r.lost:
                    self._move(i, Phase.ABORTED, f"{reason} (lost: left to its failsafe)")
                else:
                    self._return(i, reason, Phase.ABORTED)
            elif r.phase in (Phase.PLANNED, Phase.PREFLIGHT):
                self._move(i, Phase.ABORTED, reason)
        self.stage = "return" if self.stage != "done" else "done"
        self.paused = False

    def rtl_vehicle(self, i: int, reason: str = "operator RTL") -> None:
        """Send one vehicle home; its breakpoint (τ, position) is recorded."""
        r = self.runs[i]
        if r.phase not in (Phase.TAKEOFF, Phase.TRANSIT, Phase.SPRAYING):
            return
        s = self.links[i].state()
        self.breakpoints.append(Breakpoint(i, self.tau, s.enu, reason))
        self._return(i, reason, Phase.RETURNING)

    def resume_vehicle(self, i: int) -> None:
        """An operator's resume of a lost vehicle that is heard again: stream it again."""
        r = self.runs[i]
        if not r.lost:
            return
        if self.links[i].state().silent_for() > self.cfg.lost_after_s:
            raise RuntimeError(f"vehicle {i} is still silent")
        r.lost = False
        self._event(i, "resumed by operator")
        if r.phase in (Phase.TRANSIT, Phase.SPRAYING) and not self.paused:
            self._start_stream(i, asyncio.get_running_loop().time())

    async def upload_fallback(self, i: int) -> bool:
        """Upload vehicle i's share as a standard mission (:mod:`gcs.mission.fallback`), so it
        can fly it in AUTO without the stream."""
        return await self.links[i].upload_mission(mission_items(self.plan, i))

    # -- report --------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        return {
            "phases": [str(r.phase) for r in self.runs],
            "lost": [r.lost for r in self.runs],
            "pump_events": [list(r.pump_events) for r in self.runs],
            "breakpoints": [b.__dict__ for b in self.breakpoints],
            "transitions": [t.__dict__ for t in self.transitions],
            "stream": self.stats.summary(),
        }


async def wait_for(cond: Any, timeout: float, what: str) -> None:
    """Poll ``cond()`` every 50 ms on the running loop; TimeoutError naming ``what``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise TimeoutError(f"{what}: not within {timeout} s")
        await asyncio.sleep(0.05)


__all__ = ["MissionConfig", "MissionRuntime", "PreflightError", "wait_for"]
