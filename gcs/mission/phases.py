"""The phase machine of a mission: preflight, take-off, transit, assembly, spraying, return
(:class:`PhasesMixin` of :class:`gcs.mission.runtime.MissionRuntime`).

Sequence. ``preflight`` (checks of :mod:`.preflight` polled until all pass or a timeout, then a
:class:`PreflightError` naming each vehicle and check; geofence = the field's convex hull grown
by ``geofence_margin_m``; failsafe parameters from :class:`FailsafeChoice` through the
autopilot's behaviour, with per-vehicle return altitudes) → ``takeoff`` (one vehicle every
``takeoff_stagger_s``, the highest layer first, each arms and climbs to its own transit
altitude ``spray_height + transit_alt_extra + i × transit_alt_step``: altitude separation
while the paths to the formation's slots cross, all lifted together where a straight transit
line would pass an obstacle taller than its layer; a vehicle that fails any phase in the air is
sent home, pump off) → ``transit`` (offboard: a carrot moving at
``transit_speed`` to the first sample of its trajectory at transit altitude; when every live
vehicle of the group is there, all descend to the plan's start; when all sit on it, within
``start_tol_m`` and slower than ``start_speed_m_s`` horizontally, the formation is assembled:
a vehicle still settling would fly its first metres off its line, or within ``arrive_tol_m``
once ``start_settle_s`` have passed; the height is judged apart, within
``start_height_tol_m``) → ``spraying`` (the plan at the vehicle's mission time τᵢ) →
``returning`` (RTL, each as soon as its own share is flown) → ``landed``.

Assembly. A cohort (:mod:`.stream`, "Groups and clocks") assembles as above. A vehicle
resuming from breakpoint τ_b starts at τ_b; before it descends into the plan the predicted
separation from every other vehicle flying (:mod:`.deconflict`) must be at least
``apf.separation + resume_margin_m``, else it holds at its transit altitude over the breakpoint
and re-checks.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import shapely
from shapely.geometry import shape

from gcs.mission.deconflict import Conflict, closest_approach
from gcs.mission.failsafe import RTL_OBSTACLE_MARGIN_M
from gcs.mission.preflight import PreflightError, PreflightFailure, check_vehicle
from gcs.mission.state import TERMINAL, Phase
from gcs.mission.tank import TANK_REPORT_WAIT_S
from gcs.planning import dose
from gcs.vehicle.autopilot import FailsafeChoice, Mode
from gcs.vehicle.link import LinkError, VehicleLink

# wall s a resume's preflight waits for the autopilot's pre-arm checks alone (PX4 reports
# them again once disarmed, and again after the switch to Hold below)
ARMABLE_SETTLE_S = 5.0
TRANSIT_CLEARANCE_M = 1.0  # m: beyond the half-span, a transit line's berth round an obstacle
WAIT_NOTE_S = 10.0  # mission s between "still waiting" events of an assembling cohort


@dataclass
class Cohort:
    """Vehicles that assemble and start the plan together (the module docstring, and
    :mod:`.stream`'s "Groups and clocks")."""

    members: list[int]
    stage: str = "takeoff"  # takeoff | transit | descend | plan
    t0: float = 0.0  # loop time the transit carrot started
    holding: str | None = None  # why it waits over its start (separation)
    descend_t0: float = 0.0  # loop time the descent to the plan's start began
    next_check: float = 0.0
    next_note: float = math.inf  # loop time of the next "still waiting for" event


class PhasesMixin:
    """Each vehicle from preflight through its cohort's assembly to its return; the end."""

    def _set_start(self, i: int, tau: float) -> None:
        ref = self.sampler.sample(np.full(self.n, tau))
        self._start[i] = ref.position[i]
        self._start_yaw[i] = ref.yaw[i]

    @property
    def stage(self) -> str:
        """The formation's stage: planned | transit | descend | plan | return | done."""
        if self.finished:
            return "done"
        c = self.cohorts[0]
        if self.aborted or all(
            self.runs[i].phase in (*TERMINAL, Phase.RETURNING) for i in c.members
        ):
            return "return"
        return {"takeoff": "planned"}.get(c.stage, c.stage)

    def preflight_failures(self, vehicles: Sequence[int] | None = None) -> list[PreflightFailure]:
        now = time.monotonic()
        c = self.cfg
        out: list[PreflightFailure] = []
        for i in self.active if vehicles is None else vehicles:
            out += check_vehicle(
                i, self.links[i].state(), now, c.min_battery_pct, c.min_tank_l, c.require_tank
            )
            wind = self._wind_of(i)
            if c.wind_limit_m_s is not None and wind > c.wind_limit_m_s:
                why = f"{wind:.1f} m/s over the {c.wind_limit_m_s:g} m/s limit"
                out.append(PreflightFailure(i, self.links[i].state().sys_id, "wind", why))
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

    async def _preflight(
        self, vehicles: Sequence[int], on_fail: Phase = Phase.FAILED, wait_s: float | None = None
    ) -> None:
        for i in vehicles:
            self._move(i, Phase.PREFLIGHT, "mission started")
        for i in vehicles:
            s = self.links[i].state()
            if not s.armed and s.mode == Mode.OFFBOARD:
                # PX4 v1.16 left a vehicle its return had landed disarmed in OFFBOARD (the
                # mode it was in when sent home), where it will not arm without a stream
                # ("Resolve system health failures first"): Hold first
                await self.links[i].set_mode(Mode.HOLD)
        self._prepare_tanks(vehicles)
        self._lift_transit_over_obstacles(vehicles)
        loop = asyncio.get_running_loop()
        deadline = loop.time() + (self.cfg.preflight_timeout_s if wait_s is None else wait_s)
        settled = max(deadline, loop.time() + ARMABLE_SETTLE_S)
        reports_due = loop.time() + TANK_REPORT_WAIT_S  # a tank that reports has by then
        while (
            (failures := self.preflight_failures(vehicles))
            and (
                loop.time() < deadline
                or (loop.time() < settled and all(f.check == "armable" for f in failures))
            )
            and not (loop.time() > reports_due and self._only_fills_missing(failures))
        ):
            await asyncio.sleep(0.2)
        if not failures:
            failures = self.tank_sorties(vehicles)
        if failures:
            for f in failures:
                if self.runs[f.vehicle].phase == Phase.PREFLIGHT:
                    self._move(f.vehicle, on_fail, f"preflight: {f.check}: {f.detail}")
            raise PreflightError(failures)
        fence = self.geofence_latlon()

        async def setup(i: int, link: VehicleLink) -> None:
            fs = self.cfg.failsafe
            alt = self.transit_alt[i]
            # the autopilot's own return flies straight home at its return altitude: above
            # every obstacle (its layer lifted by the tallest top's excess), descending over
            # home to its layer. At the layer itself PX4 returned through an 8 m tree at 7.1 m.
            choice = FailsafeChoice(
                fs.offboard_loss_s,
                fs.gcs_loss_s,
                fs.gcs_loss_action,
                alt + self._rtl_lift,
                alt,
                fs.takeoff_speed,
            )
            params = link.behaviour.failsafe_params(choice)
            # a take-off without an altitude (MAVSDK's) climbs to this; written here, long
            # before the take-off: PX4's navigator read it late and climbed to its 2.5 m
            # default when it was written just before
            if link.behaviour.takeoff_alt_param is not None:
                params[link.behaviour.takeoff_alt_param] = alt
            params.update(link.behaviour.sprayer_params(*self._sprayer_rate()))
            for name, value in params.items():
                await link.param_set(name, value)
            if self.cfg.upload_geofence and not await link.upload_geofence(fence):
                raise LinkError(f"geofence refused: {link.last_error}")

        await asyncio.gather(*(setup(i, self.links[i]) for i in vehicles))
        self._event(None, f"preflight passed for {list(vehicles)}; failsafes set, geofence up")

    def _lift_transit_over_obstacles(self, vehicles: Sequence[int]) -> None:
        """Each vehicle transits straight from over its home to over its start, at its layer.
        Where that line passes an obstacle (within the half-span and ``TRANSIT_CLEARANCE_M``
        of its footprint) whose top is less than ``RTL_OBSTACLE_MARGIN_M`` below the layer,
        every layer of ``vehicles`` is lifted by the largest shortfall (their order and
        spacing kept), with an event: the guard would otherwise hold the formation in transit
        before a tower taller than its layers."""
        if self._obstacles is None:
            return
        shapes, tops, names = self._obstacles
        lift, why = 0.0, ""
        for i in vehicles:
            home = self.links[i].state().enu[:2]
            if not all(math.isfinite(v) for v in home):
                continue
            line = shapely.LineString([home, self._start[i, :2]])
            near = shapely.distance(shapes, line) < self.cfg.drone_half_span_m + TRANSIT_CLEARANCE_M
            short = np.where(near, tops + RTL_OBSTACLE_MARGIN_M - self.transit_alt[i], 0.0)
            k = int(np.argmax(short))
            if short[k] > lift:
                lift = float(short[k])
                why = f"vehicle {i}'s line to its start passes {names[k]} ({tops[k]:g} m tall)"
        if lift > 0.0:
            for i in vehicles:
                self.transit_alt[i] += lift
            # the returns' lift (above the tallest top) counts from the lifted layers
            tallest = float(tops.max()) + RTL_OBSTACLE_MARGIN_M
            self._rtl_lift = max(0.0, tallest - min(self.transit_alt))
            self._event(None, f"transit: {why}: the layers of {list(vehicles)} lifted {lift:.1f} m")

    def _sprayer_rate(self) -> tuple[float, float, float]:
        """For an autopilot's own sprayer: % of full flow per m/s (the target rate's, or full
        flow at spray speed), the pump's least %, and the speed below which it is off."""
        p = self.plan.params
        if p.application_rate_l_ha is None:
            return 100.0 / p.speed, 0.0, p.pump_min_speed
        per = float(dose.flow_for(p.application_rate_l_ha, p.swath, 1.0))
        return (
            100.0 * per / p.pump_flow_max_l_min,
            100.0 * p.pump_flow_min_l_min / p.pump_flow_max_l_min,
            p.pump_min_speed,
        )

    async def preflight(self) -> None:
        """Checks, failsafe parameters and geofence for every vehicle this runtime flies."""
        await self._preflight(self.active)

    async def _takeoff_one(self, i: int, slot: int) -> None:
        """Vehicle i's take-off (:meth:`_climb`); a link that stops answering fails it, and
        it is sent home, rather than failing its whole cohort's launch."""
        try:
            await self._climb(i, slot)
        except (LinkError, TimeoutError) as e:
            if self.runs[i].phase == Phase.TAKEOFF:
                self._fail(i, f"take-off: {e}")

    async def _climb(self, i: int, slot: int) -> None:
        link, c = self.links[i], self.cfg
        await asyncio.sleep(slot * c.takeoff_stagger_s)
        if self.runs[i].phase != Phase.PREFLIGHT:  # aborted while waiting for its slot
            return
        self._move(i, Phase.TAKEOFF, f"staggered take-off slot {slot}")
        loop = asyncio.get_running_loop()
        deadline = loop.time() + c.takeoff_timeout_s
        while not await link.arm():
            if self.runs[i].phase != Phase.TAKEOFF:
                return
            if loop.time() > deadline:
                self._arming_refused(i)
                return
            await asyncio.sleep(0.3)
        self._resuming.pop(i, None)
        if self.runs[i].phase != Phase.TAKEOFF:  # aborted while arming: stay on the ground
            await link.disarm()
            return
        alt = self.transit_alt[i]
        accepted = await link.takeoff(alt)
        if self.runs[i].phase != Phase.TAKEOFF:  # aborted meanwhile: the abort sent it home
            return
        if not accepted:
            self._fail(i, f"take-off refused: {link.last_error}")
            return
        low = alt - min(1.0, c.start_height_tol_m)
        while link.state().alt_rel < low and self.runs[i].phase == Phase.TAKEOFF:
            if loop.time() > deadline:
                self._fail(i, f"take-off did not reach {alt:.1f} m")
                return
            await asyncio.sleep(0.05)
        s = link.state()
        self._transit_from[i] = np.array([s.enu[0], s.enu[1], alt])
        if self.runs[i].phase == Phase.TAKEOFF:  # not aborted / sent home meanwhile
            self._move(i, Phase.TRANSIT, f"airborne at {s.alt_rel:.1f} m")

    def _arming_refused(self, i: int) -> None:
        """The autopilot would not arm vehicle i within the take-off's time. A resumed
        vehicle never left the ground: it is landed again with its breakpoint open, to be
        resumed once the autopilot is armable; at a mission's start it fails."""
        link, bp = self.links[i], self._resuming.pop(i, None)
        s = link.state()
        if bp is None or s.armed or s.in_air:
            self._fail(i, f"arming refused: {link.last_error}")
            return
        self.open_breakpoint[i] = bp
        self._move(
            i,
            Phase.LANDED,
            f"arming refused: {link.last_error}; on the ground, its breakpoint "
            f"τ = {bp.mission_time:.2f} s stays open: resume it once the autopilot is armable",
        )

    async def _launch(self, cohort: Cohort) -> None:
        """Take-off of a cohort (staggered, the highest altitude layer first: a vehicle
        climbing to its layer then only passes layers nobody flies yet, while those already
        in transit are above it), then its transit starts on the stream."""
        order = sorted(cohort.members, key=lambda i: -self.transit_alt[i])
        await asyncio.gather(*(self._takeoff_one(i, slot) for slot, i in enumerate(order)))
        loop = asyncio.get_running_loop()
        cohort.t0 = loop.time()
        cohort.stage = "transit"
        for i in cohort.members:
            if self.runs[i].phase == Phase.TRANSIT:
                self._start_stream(i, loop.time())

    def _live(self) -> list[int]:
        return [
            i
            for i in self.cohort_of
            if self.runs[i].streaming
            and not self.runs[i].lost
            and self.runs[i].phase in (Phase.TRANSIT, Phase.SPRAYING)
        ]

    def _in_plan(self) -> dict[int, float]:
        """Vehicles flying the plan now (not lost, not returned) → their δ."""
        return {
            i: float(self.delta[i])
            for i in self.cohort_of
            if not math.isnan(self.delta[i])
            and self.runs[i].phase == Phase.SPRAYING
            and not self.runs[i].lost
        }

    def conflict(self, cohort: Cohort) -> Conflict | None:
        """The closest predicted approach of the cohort, started now, to the vehicles
        already flying the plan (None if it keeps the separation)."""
        flying = self._in_plan()
        if not flying:
            return None
        need = self.plan.params.apf.separation + self.cfg.resume_margin_m
        worst: Conflict | None = None
        for i in cohort.members:
            offsets = {**flying, i: float(self.start_tau[i]) - self.clock}
            c = closest_approach(self.trajectories, i, offsets, self.clock)
            if (
                c is not None
                and c.distance < need
                and (worst is None or c.distance < worst.distance)
            ):
                worst = c
        return worst

    def _arrived(self, s: Any, goal: np.ndarray, settle: bool) -> bool:
        """Whether a vehicle in state ``s`` is at ``goal`` (ENU, height above home): within
        ``arrive_tol_m`` horizontally and ``start_height_tol_m`` in height, and with
        ``settle`` also within ``start_tol_m`` of it horizontally and slower than
        ``start_speed_m_s`` (the plan's start rule). Height and plane are apart: PX4 holds
        its reported height up to a metre off the one sent, and a 3-D tolerance of 1 m kept
        a formation over its start for 400 s."""
        off = float(np.hypot(s.enu[0] - goal[0], s.enu[1] - goal[1]))
        c = self.cfg
        if not (off < c.arrive_tol_m and abs(s.alt_rel - goal[2]) < c.start_height_tol_m):
            return False
        if not settle:
            return True
        speed = float(np.hypot(*s.velocity_enu[:2]))
        return off < c.start_tol_m and not speed >= c.start_speed_m_s

    def _note_waiting(
        self,
        cohort: Cohort,
        waiting: list[tuple[int, np.ndarray]],
        states: Sequence[Any],
        now: float,
    ) -> None:
        """Every ``WAIT_NOTE_S`` of mission time a cohort waits for vehicles to reach their
        slots, an event names them and how far off they are (an operator sees why nothing
        starts; a 400 s silent wait was how PX4's height offset showed)."""
        if not math.isfinite(cohort.next_note):
            cohort.next_note = now + WAIT_NOTE_S / self.cfg.time_scale
            return
        if now < cohort.next_note:
            return
        cohort.next_note = now + WAIT_NOTE_S / self.cfg.time_scale
        where = "; ".join(
            f"{i}: {math.hypot(states[i].enu[0] - g[0], states[i].enu[1] - g[1]):.2f} m off, "
            f"height {states[i].alt_rel:.2f} m for {g[2]:.2f} m, "
            f"{math.hypot(*states[i].velocity_enu[:2]):.2f} m/s"
            for i, g in waiting
        )
        self._event(None, f"{cohort.stage}: still waiting for {where}")

    def _advance_cohort(self, cohort: Cohort, states: Sequence[Any], now: float) -> None:
        if cohort.stage not in ("transit", "descend") or self.paused:
            return
        live = [i for i in self._live() if i in cohort.members]
        if not live:
            return
        settling = (now - cohort.descend_t0) * self.cfg.time_scale < self.cfg.start_settle_s
        waiting = []
        for i in live:
            goal = (
                np.array([*self._start[i, :2], self.transit_alt[i]])
                if cohort.stage == "transit"
                else self._start[i]
            )
            if not self._arrived(states[i], goal, cohort.stage == "descend" and settling):
                waiting.append((i, goal))
        if waiting:
            self._note_waiting(cohort, waiting, states, now)
            return
        cohort.next_note = math.inf
        if cohort.stage == "transit":
            if now < cohort.next_check:
                return
            clash = self.conflict(cohort)
            if clash is not None:
                cohort.next_check = now + 1.0
                why = (
                    f"holding over its start: would pass {clash.distance:.1f} m from vehicle "
                    f"{clash.other}"
                )
                if cohort.holding != why:
                    cohort.holding = why
                    self._event(clash.vehicle, why)
                return
            cohort.holding = None
            cohort.stage = "descend"
            cohort.descend_t0 = now
            self._event(None, f"vehicles {live} at their slots; descending to spray height")
        else:
            cohort.stage = "plan"
            for i in live:
                self.delta[i] = float(self.start_tau[i]) - self.clock
                self._move(i, Phase.SPRAYING, "formation assembled at its start")
            self._event(
                None,
                f"vehicles {live} assembled; plan started at τ = "
                f"{[round(float(self.start_tau[i]), 2) for i in live]}",
            )

    def _step(self, i: int, s: Any, mono: float) -> None:
        """Each tick, a vehicle that is not lost: landed once disarmed after its return; one
        left holding is sent home again (:meth:`_keep_commanded`); a spraying one goes home on
        a breakpoint that is due (:meth:`_home_due`) or once its share is flown."""
        r, c = self.runs[i], self.cfg
        if r.phase in (Phase.RETURNING, Phase.ABORTED) and not s.armed and s.heartbeats:
            if r.phase == Phase.RETURNING:
                self._move(i, Phase.LANDED, "disarmed after return")
            r.streaming = False
        self._keep_commanded(i, s, mono)
        if r.phase == Phase.SPRAYING and not self.paused:
            why = self._home_due(i, s)
            if why:
                self.rtl_vehicle(i, why)
            elif self.tau_of(i) >= self.t_end[i] + c.end_hold_s:
                self._return(i, "plan complete", Phase.RETURNING)

    def _return(self, i: int, reason: str, phase: Phase) -> None:
        r = self.runs[i]
        r.streaming = False
        reported = self.links[i].state().pump
        if r.pump_on or not (math.isfinite(reported) and reported <= 0.0):
            self._pump(i, False)  # also when on or unknown: the last command may be lost
        self._move(i, phase, reason)
        self._smc.pop(i, None)
        self._smc_t.pop(i, None)
        self._home_sent[i] = time.monotonic()
        self._spawn(self._send_home(i), i, "return")

    async def _send_home(self, i: int) -> bool:
        """RTL; where the autopilot refuses it (PX4 does on the ground), land. Never a
        disarm: a land detector that has not seen the take-off yet would cut the motors."""
        link = self.links[i]
        if await link.rtl():
            return True
        self._event(i, f"RTL refused ({link.last_error}): landing")
        return await link.land()

    def _maybe_finish(self, states: Sequence[Any]) -> None:
        def settled(i: int) -> bool:
            r = self.runs[i]
            if self._awaiting_refill(i):
                if i not in self._refill_told and not states[i].armed:
                    self._refill_told.add(i)
                    bp = self.open_breakpoint[i]
                    self._event(
                        i,
                        f"landed at its breakpoint τ = {bp.mission_time:.1f} s ({bp.reason}): "
                        "waiting for its refill and resume, or the mission's finish",
                    )
                return False
            return r.lost or (r.phase in TERMINAL and not states[i].armed)

        if all([settled(i) for i in self.cohort_of]):  # every one runs: each tells its wait
            for i in self.cohort_of:
                r = self.runs[i]
                if r.lost and r.phase not in TERMINAL:
                    self._move(i, Phase.FAILED, "lost, not recovered")
            self.finished = True
