"""The mission runtime: one plan flown by N vehicle links, from preflight to landing.

Sequence. ``preflight`` (checks of :mod:`.preflight` polled until all pass or a timeout, then a
:class:`PreflightError` naming each vehicle and check; geofence = the field's convex hull grown
by ``geofence_margin_m``; failsafe parameters from :class:`FailsafeChoice` through the
autopilot's behaviour, with per-vehicle return altitudes) → ``takeoff`` (one vehicle every
``takeoff_stagger_s``, the highest layer first, each arms and climbs to its own transit
altitude ``spray_height + transit_alt_extra + i × transit_alt_step``: altitude separation
while the paths to the formation's slots cross; a vehicle that fails any phase in the air is
sent home, pump off) → ``transit`` (offboard: a carrot moving at
``transit_speed`` to the first sample of its trajectory at transit altitude; when every live
vehicle of the group is there, all descend to the plan's start; when all sit on it, within
``start_tol_m`` and slower than ``start_speed_m_s`` horizontally, the formation is assembled:
a vehicle still settling would fly its first metres off its line, or within ``arrive_tol_m``
once ``start_settle_s`` have passed; the height is judged apart, within
``start_height_tol_m``) → ``spraying`` (the plan at the vehicle's mission time τᵢ) →
``returning`` (RTL, each as soon as its own share is flown) → ``landed``.

Groups and clocks. Vehicles that start the plan together form a *cohort* (the formation at
the start; one vehicle resuming from a breakpoint later). One mission clock ``c`` runs at
``time_scale`` × wall time (the simulator's speed-up; 1 for real vehicles) and is frozen while
paused; vehicle i flies its trajectory at ``τᵢ = c + δᵢ``, with δᵢ fixed when its cohort starts
the plan (the formation shares one δ, so the plan's separation holds). A vehicle resuming from
breakpoint τ_b starts at τ_b; before it descends into the plan the predicted separation from
every other vehicle flying (:mod:`.deconflict`) must be at least ``apf.separation +
resume_margin_m``, else it holds at its transit altitude over the breakpoint and re-checks.

One stream. A single asyncio task streams every vehicle: tick k is due at ``t0 + k/rate`` on the
loop's monotonic clock (not ``sleep(1/rate)`` after the work, which drifts by the work time);
a tick that is late by more than a period is skipped rather than sent in a burst, and counted.

Control modes. ``trajectory`` (default): ``SET_POSITION_TARGET_GLOBAL_INT`` with the plan's
velocity and acceleration feed-forward, altitude above each vehicle's home (sent as home's
AMSL altitude plus it to PX4, :meth:`VehicleLink.setpoint_altitude`): the plan's
ENU about the plan origin goes through :class:`gcs.geo.LocalFrame` to lat/lon, so no vehicle's
local frame is assumed (DESIGN §3); plan z is height above each vehicle's home (flat field).
``smc``: while spraying, the paper's SMC motion loop (:class:`gcs.control.smc.SMCController`,
one per vehicle, mass from the tank level in telemetry) runs on live telemetry (position in the
plan frame, ENU velocity) each tick and sends ``SET_ATTITUDE_TARGET`` (quaternion FRD→NED,
thrust normalised by ``vehicle.max_thrust``, which must be the airframe's true maximum); take-
off, transit and the descent stay position setpoints. Run it at ≥ 40 Hz of mission time.

Pump. At each tick the planned spray flag of a spraying vehicle is compared with the pump state
last commanded; a change fires one ``set_pump`` (a task, so the stream never waits for an ack):
commands land on the plan's segment boundaries to within one tick. With a target rate
(``PlanParams.application_rate_l_ha``) the command is the flow for the vehicle's ground speed
from telemetry (:mod:`gcs.planning.dose`; off below ``pump_min_speed``), re-sent when it moves
by ``PUMP_STEP`` of full flow, at most every ``PUMP_MIN_INTERVAL_S`` of mission time, so the
dose holds through accelerations, detours and slow-downs. Every switch is logged in
``VehicleRun.pump_events`` as (τ, on, accepted), flow updates only counted.

Pump guard. It holds the *reported* pump to the mission: running anywhere but on a spray
segment of a vehicle flying its plan (after a failsafe, a lost command, a link that comes
back) is an event and gets a pump-off every ``pump_retry_s`` until the report agrees, even to
a lost vehicle; not running where it must is an event and the on is repeated. Every way
spraying ends (RTL, abort, pause, a failsafe) commands the pump off unless the vehicle
already reports it off. PX4 has no pump failsafe of
its own: while a link is down, nothing on the ground can stop a pump, and the vehicle's
offboard-loss failsafe flies home with it running until the link is back or it disarms
(disarmed outputs are off).

Wind. The wind at a vehicle is the larger of its autopilot's estimate (``WIND_COV``) and the
mission's ``wind_m_s``. Above ``wind_limit_m_s`` the preflight fails ("wind") and, while
spraying, the mission pauses (pumps off, clock frozen); it resumes once the strongest wind at
the vehicles has stayed 1 m/s below the limit for ``wind_resume_s`` of mission time. Only a
wind pause is resumed that way, never an operator's.

Sensitive edges. Where the plan sprays within the buffer of a sensitive edge
(``Plan.sensitive_edges``) that the wind now blows toward — the vehicle's own estimate, else
the mission's ``wind_from_deg``, else the plan's; a calm or unknown wind puts every edge
downwind — the pump is commanded off (:mod:`gcs.planning.drift`; the swath kept out of the
buffer as out of a hole), with an event on entry. The planner already left out the buffers of
the plan's own wind; this covers a wind that turned.

Operator. :meth:`pause` (pump off, all Hold, clock frozen), :meth:`resume` (re-enter
offboard; the clock stays frozen while the spraying vehicles fly back to their positions at
the frozen τ and settle there, as at the start, then runs on: the stretch Hold braked over,
pump off, is sprayed),
:meth:`abort` (pump off, all RTL, phase ``aborted``),
:meth:`rtl_vehicle` (one vehicle home, a breakpoint recorded), :meth:`resume_vehicle` (a lost
vehicle that is back is streamed and commanded again only through this call),
:meth:`resume_from_breakpoint` (a vehicle that came home on a breakpoint — refilled, battery
swapped — flies its share again from the breakpoint: preflight, take-off, transit, spraying).

Faults. A vehicle silent for ``lost_after_s`` (3 s) is marked lost: it is no longer streamed
(its offboard-loss failsafe brings it home) or commanded, the others carry on; it stays lost
when it is heard again, until :meth:`resume_vehicle`. A vehicle whose autopilot leaves offboard
by itself after it was in it (a geofence, offboard-loss or battery failsafe, or a pilot taking
over) is no longer streamed — a ground station that re-entered offboard would fight the
failsafe — its pump is switched off, a breakpoint recorded if it was spraying, and it is
``returning``; :meth:`rtl_vehicle` commands a return if it only holds. (Lost detection runs
in the stream loop, i.e. from transit on; during take-off a silent vehicle fails its altitude
wait instead.) At the end a still-lost vehicle is ``failed`` ("lost"). While spraying, battery
below ``breakpoint_battery_pct`` or tank below ``breakpoint_tank_l`` sends that vehicle home
and records a :class:`Breakpoint` (τᵢ, ENU position, reason); so does a planned sortie break
(``DronePlan.sortie_breaks``, :mod:`gcs.planning.sorties`) once τᵢ reaches it, and the mission
then waits for that vehicle's refill and resume as with ``hold_for_refill``. With
``hold_for_refill`` the mission does not end while a landed vehicle has an open breakpoint (an
operator resumes it or calls :meth:`finish`); without it, the open breakpoints are in the
summary and a new runtime built with ``start_at`` flies just the rest (e.g. after a service
restart).

Tank. A vehicle that reports no tank level (PX4) has one estimated on its link from the pump
commands sent (:mod:`gcs.vehicle.tank`); ``state().tank_l`` is the reported level where there
is one, else the estimate, so preflight, the dry-tank breakpoint and the SMC's mass use it
alike. A runtime that flies the plan from its start fills each estimate with the mission's
``tank_fill_l`` (one value, or one per drone) at its preflight; an estimate still unknown is
taken as the plan's ``tank_capacity_l``. Once the checks pass, :meth:`tank_sorties` compares
each drone's planned liquid (the pump's planned flow over its spray segments,
:func:`gcs.planning.sorties.litres_along`) with the tank aboard less ``tank_reserve_l``: a
share the tank cannot spray to its next planned break is split into sorties from the start
(:func:`gcs.planning.sorties.plan_sorties`, the first from the tank aboard, the rest from a
refill: the plan's capacity, else the fill given), and the mission says so before it flies
(an event, and :attr:`tank_plan`: per drone the sorties and where they break). A vehicle
home on a planned break or a dry tank ("tank empty") makes the mission wait for its refill
and :meth:`resume_from_breakpoint` (whose preflight re-plans its sorties from the tank it
then has); only a mission with a gap re-fly and no ``hold_for_refill`` leaves a dry tank's
share to the re-fly. :meth:`finish` gives the waiting up: the mission ends once all are
down, its unflown breakpoints in the summary's ``left``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections import deque
from collections.abc import Awaitable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import shapely
from shapely.geometry import shape

from gcs.control.frames import quat_ned_frd_from_euler_enu
from gcs.control.model import VehicleParams
from gcs.control.setpoints import ReferenceSampler, feedforward_acceleration
from gcs.control.smc import SMCController, SMCGains
from gcs.geo import LocalFrame, yaw_enu_to_ned
from gcs.mission.deconflict import Conflict, closest_approach
from gcs.mission.fallback import mission_items
from gcs.mission.preflight import PreflightError, PreflightFailure, check_vehicle
from gcs.mission.state import ALLOWED, TERMINAL, Breakpoint, Phase, Transition, VehicleRun
from gcs.planning import dose, drift, sorties
from gcs.planning.plan import Plan
from gcs.vehicle.autopilot import FailsafeChoice, Mode
from gcs.vehicle.link import LinkError, PositionSetpoint, VehicleLink

log = logging.getLogger(__name__)

ControlMode = Literal["trajectory", "smc"]
SORTIE_DONE = "sortie done:"  # breakpoint reason of a planned break (gcs.planning.sorties)
PUMP_STEP = 0.03  # a flow change of this fraction of full flow is sent (dose control)
PUMP_MIN_INTERVAL_S = 0.2  # mission s: flow updates at most this often per vehicle
TANK_REPORT_WAIT_S = 3.0  # wall s the preflight waits for a level before asking for a fill
# wall s a resume's preflight waits for the autopilot's pre-arm checks alone (PX4 reports
# them again once disarmed, and again after the switch to Hold below)
ARMABLE_SETTLE_S = 5.0
WAIT_NOTE_S = 10.0  # mission s between "still waiting" events of an assembling cohort
GUARD_BRAKE_M_S2 = 2.5  # what the proximity guard counts on Hold to brake at (PX4: 3 m/s²)
RTL_OBSTACLE_MARGIN_M = 3.0  # m: the lowest return altitude above the tallest obstacle
GUARD_HORIZON_S = 0.5  # s: how far ahead the guard extrapolates two vehicles' velocities


@dataclass(frozen=True)
class MissionConfig:
    """The mission's choices (times in wall seconds unless said otherwise)."""

    rate_hz: float = 20.0
    time_scale: float = 1.0
    control: ControlMode = "trajectory"
    smc_gains: str = "tuned"  # SMCGains preset
    vehicle: VehicleParams = field(default_factory=VehicleParams)  # the SMC's nominal model
    preflight_timeout_s: float = 20.0
    min_battery_pct: float = 30.0
    min_tank_l: float = 0.5
    require_tank: bool = True
    # litres in each tank at the mission's start (one for all, or one per drone; None: what
    # the vehicle reports or its estimate holds, else the plan's tank_capacity_l)
    tank_fill_l: float | Sequence[float | None] | None = None
    geofence_margin_m: float = 20.0
    upload_geofence: bool = True
    takeoff_stagger_s: float = 1.0
    takeoff_timeout_s: float = 30.0
    transit_alt_extra: float = 2.0
    # altitude layers: PX4 SITL holds its reported height up to ~1.2 m off the height sent
    # (1.7–3.5 m for 3 m) and its true height as far again off that; at 1.5 m two vehicles
    # in neighbouring layers crossed 0.5 m apart in height while transiting
    transit_alt_step: float = 2.5
    transit_speed: float = 3.0  # m/s, mission time
    arrive_tol_m: float = 1.0  # horizontally
    start_height_tol_m: float = 1.5  # the reported height's tolerance at the start
    # the plan starts once every vehicle of the cohort sits on its start: this close and this
    # slow horizontally (a vehicle still settling from the descent flies its first metres off
    # its line, a sliver unsprayed beside it), or after start_settle_s of mission time anyway
    start_tol_m: float = 0.05
    start_speed_m_s: float = 0.2
    start_settle_s: float = 8.0
    offboard_warmup_s: float = 0.3
    end_hold_s: float = 1.0  # mission time at the last sample before returning
    lost_after_s: float = 3.0
    breakpoint_battery_pct: float = 20.0
    breakpoint_tank_l: float = 0.02
    hold_for_refill: bool = False
    resume_margin_m: float = 0.5
    wind_limit_m_s: float | None = 6.0  # hold at start, pause spraying above it (None: off)
    wind_m_s: float | None = None  # wind measured on the field, if the operator gives one
    wind_from_deg: float | None = None  # its direction (from, ° clockwise from north)
    wind_resume_s: float = 10.0  # mission s below the limit (less 1 m/s) before spraying resumes
    pump_grace_s: float = 2.0  # wall s after a pump command before its report must agree
    pump_retry_s: float = 1.0  # wall s between repeated pump-off commands to a stray pump
    home_retry_s: float = 5.0  # wall s between returns re-sent to a vehicle left holding
    # the guard: a vehicle flying nearer an obstacle's footprint (below its top + 1 m) or a
    # neighbour than this stops the mission (all Hold) with an event, before it touches
    guard_obstacle_m: float = 0.3
    guard_separation_m: float = 1.0
    failsafe: FailsafeChoice = field(default_factory=FailsafeChoice)
    # gap re-fly after the main passes (the service's, gcs.planning.gaps); None: none
    refly_target_missed_pct: float | None = None
    refly_max_rounds: int = 2
    refly_min_area_m2: float = 1.0  # smaller missed regions are left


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


@dataclass
class Cohort:
    """Vehicles that assemble and start the plan together (see the module docstring)."""

    members: list[int]
    stage: str = "takeoff"  # takeoff | transit | descend | plan
    t0: float = 0.0  # loop time the transit carrot started
    holding: str | None = None  # why it waits over its start (separation)
    descend_t0: float = 0.0  # loop time the descent to the plan's start began
    next_check: float = 0.0
    next_note: float = math.inf  # loop time of the next "still waiting for" event


class MissionRuntime:
    """Fly ``plan`` with ``links[i]`` flying ``plan.drones[i]``.

    ``start_at`` (drone → mission time) flies only those drones, each from its time (a
    breakpoint's τ); the others (their link may be None) are not flown by this runtime.
    """

    def __init__(
        self,
        plan: Plan,
        links: Sequence[VehicleLink | None],
        config: MissionConfig | None = None,
        start_at: Mapping[int, float] | None = None,
        obstacles: Sequence[Any] = (),
    ) -> None:
        if len(links) != len(plan.drones):
            raise ValueError(f"{len(links)} links for a plan of {len(plan.drones)} drones")
        self.plan = plan
        self.cfg = config or MissionConfig()
        self.frame = LocalFrame(plan.origin.lon, plan.origin.lat)
        self.trajectories = plan.trajectories()
        self.sampler = ReferenceSampler(self.trajectories)
        self.n = len(links)
        self.t_end = np.array([float(tr.t[-1]) for tr in self.trajectories])
        start = dict(start_at) if start_at is not None else dict.fromkeys(range(self.n), None)
        for i in start:
            if not 0 <= i < self.n:
                raise ValueError(f"start_at: drone {i} is not in the plan (0…{self.n - 1})")
            if links[i] is None:
                raise ValueError(f"start_at: drone {i} has no link")
        self.active = sorted(start)
        if not self.active:
            raise ValueError("no drone to fly")
        self.links: list[VehicleLink] = list(links)  # type: ignore[arg-type]
        self.runs = [VehicleRun(i) for i in range(self.n)]
        for i in self.active:
            self.links[i].set_frame(self.frame)
        self.transitions: list[Transition] = []
        self.breakpoints: list[Breakpoint] = []
        self.open_breakpoint: dict[int, Breakpoint] = {}
        self._resuming: dict[int, Breakpoint] = {}  # resumed, not yet armed
        self.events: list[tuple[float, int | None, str]] = []
        self.stats = StreamStats()
        self.finished = False
        self.paused = False
        self.aborted = False
        self.clock = 0.0  # the mission clock c (mission seconds)
        self._clock_base = 0.0
        self._t_base = 0.0
        # vehicles flying back to where a pause stopped the plan (the clock waits for them)
        self.regrouping: set[int] = set()
        self._regroup_t0 = 0.0
        self._tasks: set[asyncio.Task] = set()
        self._stream_since = [math.inf] * self.n
        self._offboard_asked = [-math.inf] * self.n
        self._offboard_seen = [False] * self.n  # in offboard since its stream (re)started
        # heartbeats that may still show the mode from before the stream (re)started or
        # before the last offboard request: a mode counts from the next one on
        self._hb_mark = [0] * self.n
        self._pump_sent = [-math.inf] * self.n  # time.monotonic() of the last pump command
        self._pump_stray = [False] * self.n  # reported spraying where it must not
        self._pump_idle = [False] * self.n  # reported not spraying where it must
        self._home_sent = [-math.inf] * self.n  # time.monotonic() of the last return sent
        self._wind_paused = False  # paused by the wind limit (not by the operator)
        self._wind_calm_since = math.inf  # time.monotonic() since the wind is low again
        self._transit_from: list[np.ndarray] = [np.zeros(3)] * self.n
        # sensitive edges: per wind direction (5° steps; None: unknown or calm), each edge's
        # downwind buffer grown by what keeps the swath out of it
        self._drift_zones: dict[int | None, list[tuple[str, Any]]] = {}
        self._in_drift = [False] * self.n
        t0 = self.sampler.t_start
        self.start_tau = np.array(
            [
                t0 if start.get(i) is None else min(float(start[i]), self.t_end[i])
                for i in range(self.n)
            ]
        )
        self.delta = np.full(self.n, np.nan)  # τᵢ = clock + δᵢ once in the plan
        self._start = np.zeros((self.n, 3))
        self._start_yaw = np.zeros(self.n)
        for i in range(self.n):
            self._set_start(i, float(self.start_tau[i]))
        self.cohorts = [Cohort(list(self.active))]
        self.cohort_of: dict[int, Cohort] = {i: self.cohorts[0] for i in self.active}
        sh = plan.params.spray_height
        self.transit_alt = [
            sh + self.cfg.transit_alt_extra + i * self.cfg.transit_alt_step for i in range(self.n)
        ]
        self._paused_streaming: list[int] = []
        # the proximity guard's obstacles (plan frame): footprints, tops, names
        self._obstacles: tuple[np.ndarray, np.ndarray, list[str]] | None = None
        if obstacles:
            shapes = np.array([o.footprint for o in obstacles], dtype=object)
            shapely.prepare(shapes)
            tops = np.array([float(o.height) for o in obstacles])
            names = [f"{o.kind} {k}" for k, o in enumerate(obstacles)]
            self._obstacles = (shapes, tops, names)
        tallest = max((float(o.height) for o in obstacles), default=0.0)
        self._rtl_lift = max(0.0, tallest + RTL_OBSTACLE_MARGIN_M - min(self.transit_alt))
        self._smc: dict[int, SMCController] = {}
        self._smc_t: dict[int, float] = {}
        self._gains = SMCGains.preset(self.cfg.smc_gains)
        # the tank (module docstring, "Tank"): each drone's sortie breaks, what the start
        # found aboard, who still gets the mission's fill, what finish() gave up
        self.sortie_breaks = [list(d.sortie_breaks) for d in plan.drones]
        self.tank_plan: dict[int, dict[str, Any]] = {}
        self._fill_pending = set(self.active) if start_at is None else set()
        self.finishing = False
        self.given_up: dict[int, Breakpoint] = {}
        self._refill_told: set[int] = set()

    def _set_start(self, i: int, tau: float) -> None:
        ref = self.sampler.sample(np.full(self.n, tau))
        self._start[i] = ref.position[i]
        self._start_yaw[i] = ref.yaw[i]

    # -- compatibility views of the formation (the first cohort) -------------------------------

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

    @property
    def tau(self) -> float:
        """The formation's mission time (the first live member's τᵢ)."""
        return self.tau_of(self.cohorts[0].members[0])

    def tau_of(self, i: int) -> float:
        """Vehicle i's mission time: where it is in its trajectory (its start before that)."""
        if math.isnan(self.delta[i]):
            return float(self.start_tau[i])
        return float(min(self.clock + self.delta[i], self.t_end[i] + self.cfg.end_hold_s))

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

    def _wind_of(self, i: int, s: Any = None) -> float:
        """Horizontal wind at vehicle i [m/s] (``s``: its state if already read): the larger
        of its autopilot's estimate and the mission's measured wind (0 when neither is known)."""
        w = (s if s is not None else self.links[i].state()).wind_enu
        est = math.hypot(w[0], w[1])
        given = self.cfg.wind_m_s or 0.0
        return max(est, given) if math.isfinite(est) else given

    def _check_wind(self, mono: float, states: Sequence[Any]) -> None:
        """Pause spraying while the wind (the strongest at any flying vehicle) is over the
        limit; resume once it has stayed 1 m/s below it for ``wind_resume_s``. An operator's
        own pause is never resumed by this."""
        c = self.cfg
        if c.wind_limit_m_s is None:
            return
        flying = [i for i in self.cohort_of if self.runs[i].phase == Phase.SPRAYING]
        if not flying and not self._wind_paused:
            return
        wind = max((self._wind_of(i, states[i]) for i in flying or self.cohort_of), default=0.0)
        if wind > c.wind_limit_m_s:
            self._wind_calm_since = math.inf
            if not self.paused:
                self._event(
                    None, f"wind {wind:.1f} m/s over the {c.wind_limit_m_s:g} m/s limit: paused"
                )
                self.pause()
                self._wind_paused = True
        elif self._wind_paused and self.paused:
            if wind > c.wind_limit_m_s - 1.0:
                self._wind_calm_since = math.inf
            elif not math.isfinite(self._wind_calm_since):
                self._wind_calm_since = mono
            elif (mono - self._wind_calm_since) * c.time_scale >= c.wind_resume_s:
                self._event(None, f"wind {wind:.1f} m/s, under the limit again: resumed")
                self._wind_paused = False
                self.resume()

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

    # -- the stream ----------------------------------------------------------------------------

    async def run(self) -> dict[str, Any]:
        """Fly the whole mission (preflight, then :meth:`fly`); returns :meth:`summary`."""
        await self.preflight()
        return await self.fly()

    async def fly(self) -> dict[str, Any]:
        """Everything after a passed :meth:`preflight`: take-off to the last landing."""
        first = self.cohorts[0]
        await self._launch(first)
        if not any(self.runs[i].phase == Phase.TRANSIT for i in first.members):
            raise RuntimeError("no vehicle got airborne")
        loop = asyncio.get_running_loop()
        self._t_base = loop.time()
        try:
            await self._stream()
        finally:
            for t in list(self._tasks):
                t.cancel()
        return self.summary()

    def _start_stream(self, i: int, now: float) -> None:
        self.runs[i].streaming = True
        self._stream_since[i] = now
        self._offboard_seen[i] = False
        self._hb_mark[i] = self.links[i].state().heartbeats + 1  # the next may be in flight

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        dt = 1.0 / self.cfg.rate_hz
        t0 = loop.time()
        k = 0
        while not self.finished:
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

    def _clock_at(self, now: float) -> float:
        if self.paused or self.regrouping:
            return self.clock
        return self._clock_base + (now - self._t_base) * self.cfg.time_scale

    def _tick(self, now: float) -> None:
        c = self.cfg
        mono = time.monotonic()
        states = [self.links[i].state() if i in self.cohort_of else None for i in range(self.n)]
        self.clock = self._clock_at(now)
        for i in self.cohort_of:
            r, s = self.runs[i], states[i]
            watched = not r.lost and r.phase not in (Phase.PLANNED, Phase.PREFLIGHT)
            settled = r.done and not s.armed
            if watched and not settled and s.silent_for(mono) > c.lost_after_s:
                self._mark_lost(i, s.silent_for(mono))
            if s.silent_for(mono) < c.lost_after_s:
                self._guard_pump(i, s, mono)
            if r.lost:
                continue
            if r.streaming and not self.paused and s.heartbeats:
                if s.mode == Mode.OFFBOARD:
                    # only a heartbeat sent after our own request: one from before a pause
                    # still says offboard, and the hold that follows is ours, not a failsafe
                    if s.heartbeats > self._hb_mark[i]:
                        self._offboard_seen[i] = True
                elif self._offboard_seen[i] and s.mode != Mode.UNKNOWN:
                    self._taken_over(i, s)
            if r.phase in (Phase.RETURNING, Phase.ABORTED) and not s.armed and s.heartbeats:
                if r.phase == Phase.RETURNING:
                    self._move(i, Phase.LANDED, "disarmed after return")
                r.streaming = False
            self._keep_commanded(i, s, mono)
            if r.phase == Phase.SPRAYING and not self.paused:
                why = None
                if s.battery_pct < c.breakpoint_battery_pct:
                    why = f"low battery {s.battery_pct:.0f} %"
                elif s.tank_l < c.breakpoint_tank_l:
                    why = f"tank empty {s.tank_l:.2f} L"
                if why:
                    self.rtl_vehicle(i, why)
                elif (due := self._sortie_due(i)) is not None:
                    self.rtl_vehicle(i, due)
                elif self.tau_of(i) >= self.t_end[i] + c.end_hold_s:
                    self._return(i, "plan complete", Phase.RETURNING)
        self._check_wind(mono, states)
        self._guard_proximity(states)
        self._advance_regroup(states, now)
        for cohort in self.cohorts:
            self._advance_cohort(cohort, states, now)
        self._send_all(states, now)
        self._maybe_finish(states)

    def _guard_proximity(self, states: Sequence[Any]) -> None:
        """Stop the mission (all Hold, an event) before a streamed vehicle touches an
        obstacle or a neighbour: when what is left of its distance after braking from the
        speed it closes at (v²/2a at ``GUARD_BRAKE_M_S2``) is under ``guard_obstacle_m`` to an
        obstacle's footprint (below its top + 1 m), or when two vehicles on their present
        velocities would come within ``guard_separation_m`` before they could brake. On
        reported positions: the plan keeps more than this, so what trips it is tracking worse
        than the plan allowed for."""
        if self.paused:
            return
        live = [
            i
            for i in self._live()
            if all(math.isfinite(v) for v in (*states[i].enu[:2], states[i].alt_rel))
        ]
        if not live:
            return
        c = self.cfg
        p = np.array([[*states[i].enu[:2], states[i].alt_rel] for i in live])
        v = np.array([states[i].velocity_enu for i in live], dtype=float)
        v = np.where(np.isfinite(v), v, 0.0)
        brake = 2.0 * GUARD_BRAKE_M_S2
        why: tuple[int, str] | None = None
        if self._obstacles:
            shapes, tops, names = self._obstacles
            pts = shapely.points(p[:, :2])
            d = shapely.distance(shapes[None, :], pts[:, None])  # (vehicles, obstacles)
            near = shapely.shortest_line(shapes[None, :], pts[:, None])
            tip = shapely.get_coordinates(near).reshape(*d.shape, 2, 2)
            n = (tip[..., 1, :] - tip[..., 0, :]) / np.maximum(d, 1e-6)[..., None]
            closing = np.maximum(-(n * v[:, None, :2]).sum(-1), 0.0)
            left = np.where(p[:, 2:3] < tops[None, :] + 1.0, d - closing**2 / brake, np.inf)
            j, k = np.unravel_index(np.argmin(left), left.shape)
            if left[j, k] < c.guard_obstacle_m:
                why = (live[j], f"{d[j, k]:.2f} m from {names[k]}'s footprint at "
                       f"{p[j, 2]:.1f} m, closing at {closing[j, k]:.1f} m/s")  # fmt: skip
        if why is None and len(live) > 1:
            # the closest approach on their present velocities within the time it takes to
            # brake the speed they close at: two layers crossing 2.5 m apart in height close
            # fast, and never come near
            dp = p[:, None, :] - p[None, :, :]
            dv = v[:, None, :] - v[None, :, :]
            d = np.linalg.norm(dp, axis=-1)
            rel = np.linalg.norm(dv, axis=-1)
            # only as far ahead as braking takes, and no more than GUARD_HORIZON_S: a straight
            # line is no forecast of a formation's turn (0.92 m "near" from 3.8 m at 2.8 m/s)
            t_stop = np.minimum(rel / GUARD_BRAKE_M_S2, GUARD_HORIZON_S)
            t_min = np.clip(-(dp * dv).sum(-1) / np.maximum(rel**2, 1e-9), 0.0, t_stop)
            d_min = np.linalg.norm(dp + dv * t_min[..., None], axis=-1)
            np.fill_diagonal(d_min, np.inf)
            j, k = np.unravel_index(np.argmin(d_min), d_min.shape)
            if d_min[j, k] < c.guard_separation_m:
                why = (live[j], f"{d[j, k]:.2f} m from vehicle {live[k]}, would come "
                       f"{d_min[j, k]:.2f} m near at {rel[j, k]:.1f} m/s")  # fmt: skip
        if why is not None:
            self._event(why[0], f"guard: {why[1]}: all hold")
            self.pause()

    def _guard_pump(self, i: int, s: Any, mono: float) -> None:
        """Hold the vehicle's reported pump to what the mission wants.

        The pump may run only while the vehicle sprays its plan (phase ``spraying``, not
        paused, not lost) with the pump commanded on. A pump reported running anywhere else
        (a failsafe took the vehicle off its trajectory, a command was lost, a vehicle heard
        again after a link loss) is an event and is commanded off every ``pump_retry_s``
        until the report agrees, even for a lost vehicle: switching a pump off is the one
        command a lost vehicle still gets. A pump reported idle while commanded on is an
        event and the command is repeated. Vehicles that do not report their pump (NaN) are
        left to the commands alone.
        """
        if not math.isfinite(s.pump) or mono - self._pump_sent[i] < self.cfg.pump_grace_s:
            return
        r = self.runs[i]
        want = r.pump_on and r.phase == Phase.SPRAYING and not r.lost and not self.paused
        running = s.pump > 0.0
        if running and not want:
            if not self._pump_stray[i]:
                self._pump_stray[i] = True
                where = f"{r.phase}{', lost' if r.lost else ''}{', paused' if self.paused else ''}"
                self._event(i, f"spraying outside a spray segment ({where}): pump off")
            if mono - self._pump_sent[i] >= self.cfg.pump_retry_s:
                self._pump(i, False)
        elif not running and self._pump_stray[i]:
            self._pump_stray[i] = False
            self._event(i, "pump off confirmed")
        if want and not running:
            if not self._pump_idle[i]:
                self._pump_idle[i] = True
                self._event(i, "pump not running though commanded on: command repeated")
            if mono - self._pump_sent[i] >= self.cfg.pump_retry_s:
                self._pump(i, True)
        elif running and self._pump_idle[i]:
            self._pump_idle[i] = False

    def _taken_over(self, i: int, s: Any) -> None:
        """The autopilot left offboard by itself (its failsafe: geofence, offboard or
        battery; or a pilot): stop streaming it — fighting its failsafe would be worse —
        switch the pump off, record the breakpoint, and let it come home."""
        r = self.runs[i]
        why = f"autopilot switched to {s.mode} (failsafe or pilot)"
        self._event(i, f"{why}: pump off, no longer streamed")
        if r.phase == Phase.SPRAYING:
            self._breakpoint(i, s.enu, f"autopilot {s.mode}")
        r.streaming = False
        self._pump(i, False)  # also when already off: a failsafe is no time to trust a report
        self._smc.pop(i, None)
        self._smc_t.pop(i, None)
        self._move(i, Phase.RETURNING, why)

    def _mark_lost(self, i: int, silent: float) -> None:
        r = self.runs[i]
        r.lost, r.lost_at, r.streaming = True, time.monotonic(), False
        self._event(i, f"lost: silent for {silent:.1f} s")
        if r.phase == Phase.SPRAYING:
            s = self.links[i].state()
            self._breakpoint(i, s.enu, "lost")

    def _breakpoint(self, i: int, enu: tuple[float, float, float], reason: str) -> None:
        bp = Breakpoint(i, self.tau_of(i), tuple(float(v) for v in enu), reason)
        self.breakpoints.append(bp)
        if bp.mission_time < self.t_end[i]:
            self.open_breakpoint[i] = bp

    def _live(self) -> list[int]:
        return [
            i
            for i in self.cohort_of
            if self.runs[i].streaming
            and not self.runs[i].lost
            and self.runs[i].phase in (Phase.TRANSIT, Phase.SPRAYING)
        ]

    def _transit_point(self, i: int, now: float) -> np.ndarray:
        cohort = self.cohort_of[i]
        target = np.array([*self._start[i, :2], self.transit_alt[i]])
        if cohort.stage == "descend":
            return self._start[i].copy()
        a = self._transit_from[i]
        d = target - a
        length = float(np.linalg.norm(d))
        run = (now - cohort.t0) * self.cfg.transit_speed * self.cfg.time_scale
        return target if length <= run or length < 1e-6 else a + d * (run / length)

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

    def _smc_setpoint(self, i: int, s: Any, tau: float) -> tuple[np.ndarray, float]:
        """SET_ATTITUDE_TARGET (q FRD→NED, normalised thrust) of vehicle i's SMC at τ."""
        ctrl = self._smc.get(i)
        if ctrl is None:
            ctrl = self._smc[i] = SMCController(self.cfg.vehicle, self._gains, True)
        prev = self._smc_t.get(i)
        dt = 1.0 / self.cfg.rate_hz * self.cfg.time_scale if prev is None else tau - prev
        self._smc_t[i] = tau
        times = np.full(self.n, tau)
        ref = self.sampler.sample(times)
        g = ctrl.gains
        a_ff = feedforward_acceleration(self.sampler.sample, times, g.preview, g.ff_window)
        p = np.array([[s.enu[0], s.enu[1], s.alt_rel]])
        v = np.array([s.velocity_enu])
        tank = s.tank_l if math.isfinite(s.tank_l) else self.cfg.vehicle.tank_capacity_l
        out = ctrl.motion(
            p,
            v,
            ref.position[i : i + 1],
            ref.velocity[i : i + 1],
            a_ff[i : i + 1],
            ref.yaw[i : i + 1],
            np.array([tank]),
            dt=float(min(max(dt, 1e-3), 0.1)),
        )
        cmd = out.command
        q = quat_ned_frd_from_euler_enu(cmd.att)[0]
        thrust = float(np.clip(cmd.thrust[0] / self.cfg.vehicle.max_thrust, 0.0, 1.0))
        return q, thrust

    def _send_all(self, states: Sequence[Any], now: float) -> None:
        live = self._live()
        if not live or self.paused:
            return
        in_plan = [i for i in live if self.cohort_of[i].stage == "plan"]
        taus = np.array([self.tau_of(i) for i in range(self.n)])
        ref = self.sampler.sample(taus) if in_plan else None
        pts = np.empty((len(live), 3))
        for j, i in enumerate(live):
            pts[j] = ref.position[i] if i in in_plan else self._transit_point(i, now)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
        for j, i in enumerate(live):
            link, r = self.links[i], self.runs[i]
            if i in in_plan and self.regrouping:
                # the clock waits: fly to the frozen τ's position, pump off
                assert ref is not None
                yaw = float(yaw_enu_to_ned(ref.yaw[i]))
                link.send_setpoint(
                    PositionSetpoint(float(lat[j]), float(lon[j]), float(pts[j, 2]), yaw_ned=yaw)
                )
                if r.phase == Phase.SPRAYING:
                    self._set_flow(i, False, states[i], ref.velocity[i])
            elif i in in_plan:
                assert ref is not None
                if self.cfg.control == "smc" and r.phase == Phase.SPRAYING:
                    q, thrust = self._smc_setpoint(i, states[i], float(taus[i]))
                    link.send_attitude(q, thrust)
                else:
                    v, a = ref.velocity[i], ref.acceleration[i]
                    link.send_setpoint(
                        PositionSetpoint(
                            float(lat[j]),
                            float(lon[j]),
                            float(pts[j, 2]),
                            (float(v[1]), float(v[0]), float(-v[2])),
                            (float(a[1]), float(a[0]), float(-a[2])),
                            float(yaw_enu_to_ned(ref.yaw[i])),
                        )
                    )
                if r.phase == Phase.SPRAYING:
                    planned = bool(ref.spray[i])
                    if planned and self._in_drift_buffer(i, states[i], ref.position[i]):
                        planned = False
                    self._set_flow(i, planned, states[i], ref.velocity[i])
            else:
                yaw = float(yaw_enu_to_ned(self._start_yaw[i]))
                link.send_setpoint(
                    PositionSetpoint(float(lat[j]), float(lon[j]), float(pts[j, 2]), yaw_ned=yaw)
                )
            if (
                states[i].mode != Mode.OFFBOARD
                and now - self._stream_since[i] >= self.cfg.offboard_warmup_s
                and now - self._offboard_asked[i] > 1.5
            ):
                self._offboard_asked[i] = now
                self._hb_mark[i] = states[i].heartbeats
                self._spawn(link.start_offboard(), i, "offboard")

    def _drift_wind(self, s: Any) -> float | None:
        """The wind direction the buffers follow: the vehicle's own estimate (None when it
        is calm), else the operator's, else the plan's (None: every edge keeps its buffer)."""
        if all(math.isfinite(w) for w in s.wind_enu[:2]):
            return drift.wind_from_deg_of(s.wind_enu)
        if self.cfg.wind_from_deg is not None:
            return self.cfg.wind_from_deg
        return self.plan.params.wind_from_deg

    def _in_drift_buffer(self, i: int, s: Any, ref_xy: np.ndarray) -> bool:
        """Vehicle i's swath would reach the buffer of a sensitive edge the wind blows
        toward now (:mod:`gcs.planning.drift`): its pump must be off. An event on entry."""
        edges = self.plan.sensitive_edges
        if not edges:
            return False
        wind = self._drift_wind(s)
        key = None if wind is None else round(wind / 5.0) % 72
        if key not in self._drift_zones:
            p = self.plan.params
            grow = p.spray_radius + p.spray_off_buffer
            zones = []
            for e in edges:
                z = drift.drift_zone(
                    [np.asarray(e.line)],
                    [np.asarray(e.normals)],
                    [e.buffer_m],
                    None if key is None else 5.0 * key,
                    grow,
                )
                if not z.is_empty:
                    shapely.prepare(z)
                    zones.append((e.name, z))
            self._drift_zones[key] = zones
        xy = s.enu[:2] if all(math.isfinite(v) for v in s.enu[:2]) else ref_xy[:2]
        pt = shapely.Point(float(xy[0]), float(xy[1]))
        name = next((n for n, z in self._drift_zones[key] if z.contains(pt)), None)
        inside = name is not None
        if inside and not self._in_drift[i]:
            wind_txt = "unknown or calm" if wind is None else f"from {wind:.0f}°"
            self._event(
                i,
                f"pump off: in the downwind buffer of sensitive edge {name or '(unnamed)'!r} "
                f"(wind {wind_txt})",
            )
        self._in_drift[i] = inside
        return inside

    def _set_flow(self, i: int, planned: bool, s: Any, ref_velocity: np.ndarray) -> None:
        """Pump state and flow of a spraying vehicle: the plan's flag, and with a target
        rate the flow for its ground speed from telemetry (the plan's speed if it reports
        none), re-commanded when it moves by ``PUMP_STEP`` of full flow, at most every
        ``PUMP_MIN_INTERVAL_S``."""
        p, r = self.plan.params, self.runs[i]
        level = 1.0 if planned else 0.0
        if planned and p.application_rate_l_ha is not None:
            v = math.hypot(*s.velocity_enu[:2])
            if not math.isfinite(v):
                v = math.hypot(float(ref_velocity[0]), float(ref_velocity[1]))
            level = float(
                dose.pump_fraction(
                    v,
                    p.application_rate_l_ha,
                    p.swath,
                    p.pump_flow_min_l_min,
                    p.pump_flow_max_l_min,
                    p.pump_min_speed,
                )
            )
        on = level > 0.0
        if on != r.pump_on:
            self._pump(i, on, level)
        elif (
            on
            and abs(level - r.pump_level) >= PUMP_STEP
            and time.monotonic() - self._pump_sent[i] >= PUMP_MIN_INTERVAL_S / self.cfg.time_scale
        ):
            r.pump_updates += 1
            self._pump(i, True, level, log=False)

    def _pump(self, i: int, on: bool, level: float | None = None, log: bool = True) -> None:
        """Command vehicle i's pump (``level``: fraction of full flow; default full or off);
        ``log``: record it in ``pump_events`` (switches, not flow updates)."""
        r = self.runs[i]
        level = (r.pump_level if r.pump_level > 0 else 1.0) if on and level is None else level
        level = float(level) if on else 0.0
        r.pump_on, r.pump_level = on, level
        self._pump_sent[i] = time.monotonic()
        tau = self.tau_of(i)

        async def go() -> bool:
            ok = await self.links[i].set_pump(level)
            if log:
                r.pump_events.append((tau, on, bool(ok)))
            return ok

        self._spawn(go(), i, f"pump {'on' if on else 'off'}")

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

    def _fail(self, i: int, reason: str) -> None:
        """Vehicle i failed its phase: ``failed``, its unflown share a breakpoint (the mission
        ends incomplete, not completed), and never left without a command: armed or in the
        air, its pump goes off and it is sent home (RTL, else land)."""
        r = self.runs[i]
        if Phase.FAILED not in ALLOWED[r.phase]:  # aborted or done meanwhile: said already
            return
        r.streaming = False
        self._smc.pop(i, None)
        self._smc_t.pop(i, None)
        s = self.links[i].state()
        if i not in self.open_breakpoint:  # its share is left: the mission is not complete
            self._breakpoint(i, s.enu, f"failed: {reason}")
        self._move(i, Phase.FAILED, reason)
        if s.in_air or s.armed:
            self._pump(i, False)
            self._event(i, f"{reason}: pump off, sent home")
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

    def _keep_commanded(self, i: int, s: Any, mono: float) -> None:
        """A vehicle the mission no longer streams (failed, returning, aborted) that holds in
        the air — its return was lost or refused, or a failsafe left it in Hold — is sent
        home again every ``home_retry_s``. A pilot's own mode is left alone."""
        r = self.runs[i]
        if r.streaming or r.lost or r.phase not in (Phase.FAILED, Phase.RETURNING, Phase.ABORTED):
            return
        if not (s.in_air and s.armed) or s.mode not in (Mode.HOLD, Mode.OFFBOARD):
            return
        if mono - self._home_sent[i] < self.cfg.home_retry_s:
            return
        self._home_sent[i] = mono
        self._event(i, f"{r.phase} but holding in {s.mode}: sent home again")
        self._spawn(self._send_home(i), i, "return")

    def _sortie_due(self, i: int) -> str | None:
        """The reason to send vehicle i home now if its trajectory reached a planned break
        (``DronePlan.sortie_breaks``) after the one it last resumed from, else None."""
        breaks = self.sortie_breaks[i]
        ahead = [b for b in breaks if b > float(self.start_tau[i]) + 1e-6]
        if not ahead or self.tau_of(i) < ahead[0]:
            return None
        k = len(breaks) - len(ahead) + 1
        return f"{SORTIE_DONE} {k} of {len(breaks) + 1}, refill and resume"

    # -- the tank (module docstring, "Tank") ---------------------------------------------------

    def fill_of(self, i: int) -> float | None:
        """The mission's fill for drone i [l] (``MissionConfig.tank_fill_l``), None: none."""
        f = self.cfg.tank_fill_l
        if f is None or isinstance(f, int | float):
            return None if f is None else float(f)
        return None if i >= len(f) or f[i] is None else float(f[i])

    def _prepare_tanks(self, vehicles: Sequence[int]) -> None:
        """Before the checks: each link's tank estimate integrates the plan's pump at this
        mission's time scale; at the mission's start it holds the mission's fill; an estimate
        still unknown is taken as the plan's tank capacity (each said in an event)."""
        p = self.plan.params
        for i in vehicles:
            link = self.links[i]
            link.set_tank_model(p.pump_flow_max_l_min, self.cfg.time_scale)
            fill = self.fill_of(i) if i in self._fill_pending else None
            self._fill_pending.discard(i)
            if fill is not None:
                link.fill_tank(fill)
                self._event(i, f"tank filled to {fill:.2f} L (the mission's fill)")
            elif link.state().tank_source == "unknown" and p.tank_capacity_l is not None:
                link.fill_tank(p.tank_capacity_l)
                self._event(
                    i,
                    f"tank level unknown: taken as full, the plan's {p.tank_capacity_l:g} L "
                    "(give the mission's tank_fill_l otherwise)",
                )

    def _refill_l(self, i: int, aboard: float) -> float:
        """What a refill puts in drone i's tank [l]: the plan's capacity, else the mission's
        fill, else the last fill given on the vehicle, else what it has now."""
        cap = self.plan.params.tank_capacity_l
        given = self.links[i].tracker.tank_fill_given()
        for v in (cap, self.fill_of(i), given if math.isfinite(given) else None):
            if v is not None:
                return float(v)
        return aboard

    def tank_sorties(self, vehicles: Sequence[int]) -> list[PreflightFailure]:
        """Plan each drone's liquid against its tank aboard (see the module docstring): where
        the tank less its reserve cannot spray the share up to its next planned break, split
        the rest into sorties from here; record it all in :attr:`tank_plan` with an event.
        Returns a ``tank`` failure for a drone no sortie can fly."""
        p = self.plan.params
        out: list[PreflightFailure] = []
        for i in vehicles:
            s = self.links[i].state()
            tr = self.trajectories[i]
            bp = self.open_breakpoint.get(i)  # a resume flies from it
            tau0 = bp.mission_time if bp is not None else float(self.start_tau[i])
            k0 = max(0, int(np.searchsorted(tr.t, tau0, side="right")) - 1)
            t, xy, spray = tr.t[k0:], tr.position[k0:, :2], tr.spray[k0:]
            speed = np.linalg.norm(tr.velocity[k0:], axis=1)
            used = np.cumsum(sorties.litres_along(t, speed, spray, p))
            need = float(used[-1]) if used.size else 0.0
            done = [b for b in self.sortie_breaks[i] if b <= tau0 + 1e-6]
            ahead = [b for b in self.sortie_breaks[i] if b > tau0 + 1e-6]
            first = need if not ahead else float(np.interp(ahead[0], t, used))
            aboard, split = s.tank_l, False
            if math.isfinite(aboard) and aboard - p.tank_reserve_l < first - 1e-9:
                try:
                    so = sorties.plan_sorties(
                        t, xy, speed, spray, p, aboard_l=aboard, refill_l=self._refill_l(i, aboard)
                    )
                except ValueError as e:
                    why = (
                        f"≈{aboard:.2f} L ({s.tank_source}) cannot spray the {need:.2f} L its "
                        f"share needs from τ = {tau0:.1f} s: {e}"
                    )
                    out.append(PreflightFailure(i, s.sys_id, "tank", why))
                    continue
                ahead, split = list(so.breaks), True
            self.sortie_breaks[i] = done + ahead
            at = []
            for b in done + ahead:
                k = min(int(np.searchsorted(tr.t, b)), len(tr.t) - 1)
                x, y = (float(v) for v in tr.position[k, :2])
                lon, lat = self.frame.to_lonlat(x, y)
                at.append(
                    {"mission_time": round(b, 2), "x": round(x, 2), "y": round(y, 2),
                     "lon": float(lon), "lat": float(lat)}
                )  # fmt: skip
            self.tank_plan[i] = {
                "vehicle": i,
                "from_mission_time": round(tau0, 2),
                "liquid_l": round(need, 3),
                "aboard_l": round(aboard, 3) if math.isfinite(aboard) else None,
                "tank_source": s.tank_source,
                "reserve_l": p.tank_reserve_l,
                "sorties": len(done) + len(ahead) + 1,  # of the whole share
                "breaks": at,  # every planned break of the share, those flown included
                "split_for_tank": split,
            }
            have = f"≈{aboard:.2f} L {s.tank_source}" if math.isfinite(aboard) else "unknown"
            if split:
                where = ", ".join(f"τ = {a['mission_time']:.1f} s ({a['x']:.1f}, {a['y']:.1f})"
                                  for a in at[len(done):])  # fmt: skip
                self._event(
                    i,
                    f"tank: {have} less the {p.tank_reserve_l:g} L reserve cannot spray the "
                    f"{need:.2f} L its share needs: split into {len(ahead) + 1} sorties, home "
                    f"to refill at {where}",
                )
            else:
                self._event(
                    i,
                    f"tank: {need:.2f} L planned, {have} aboard"
                    + (f"; {len(ahead) + 1} planned sorties" if ahead else ""),
                )
        return out

    def _only_fills_missing(self, failures: Sequence[PreflightFailure]) -> bool:
        """Every failure is a tank no report changed within ``TANK_REPORT_WAIT_S`` (unknown,
        or a low estimate): only a fill given over the API will, so the preflight need not
        wait out its timeout (a resume's request is answered at once)."""
        return all(
            f.check == "tank" and self.links[f.vehicle].state().tank_source != "reported"
            for f in failures
        )

    def _tank_break(self, bp: Breakpoint) -> bool:
        """A breakpoint a refill closes: a planned sortie break, or a dry tank (unless the
        mission leaves a dry tank's share to its gap re-fly, ``refly_target_missed_pct``)."""
        if bp.reason.startswith(SORTIE_DONE):
            return True
        return bp.reason.startswith("tank empty") and self.cfg.refly_target_missed_pct is None

    def _awaiting_refill(self, i: int) -> bool:
        """The mission waits for vehicle i: landed on an open breakpoint a refill and a
        resume close (any with ``hold_for_refill``), until :meth:`finish` or an abort."""
        r = self.runs[i]
        bp = self.open_breakpoint.get(i)
        return (
            bp is not None
            and (self.cfg.hold_for_refill or self._tank_break(bp))
            and not self.aborted
            and not self.finishing
            and r.phase == Phase.LANDED
            and not r.lost
        )

    def left(self) -> list[dict[str, Any]]:
        """The breakpoints whose rest of the share is unflown: given up by :meth:`finish`, or
        still open (a mission that does not wait for them)."""
        bps = {**self.given_up, **self.open_breakpoint}
        return [
            {**bp.__dict__, "given_up": i in self.given_up and i not in self.open_breakpoint}
            for i, bp in sorted(bps.items())
        ]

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

    # -- operator ------------------------------------------------------------------------------

    def pause(self) -> None:
        """All vehicles Hold; pump off; mission clock frozen."""
        if self.paused:
            return
        self.clock = self._clock_at(asyncio.get_running_loop().time())
        self.paused = True
        self._paused_streaming = self._live()
        for i in self._paused_streaming:
            self.runs[i].streaming = False
            self._pump(i, False)
            self._spawn(self.links[i].hold(), i, "hold")
        self._event(None, f"paused at τ = {self.tau:.2f} s")

    def resume(self) -> None:
        """Stream again from the frozen clock; offboard is re-entered after warm-up."""
        self._wind_paused = False  # an operator's resume overrides a wind pause
        if not self.paused:
            return
        now = asyncio.get_running_loop().time()
        self._clock_base, self._t_base = self.clock, now
        self.paused = False
        for i in self._paused_streaming:
            if not self.runs[i].lost and self.runs[i].phase in (Phase.TRANSIT, Phase.SPRAYING):
                self._start_stream(i, now)
        for i in self._smc_t:  # the SMC's integral restarts from the resumed clock
            self._smc_t[i] = self.tau_of(i)
        for c in self.cohorts:  # a cohort that paused settling gets its settle time again
            if c.stage == "descend":
                c.descend_t0 = now
        # Hold stopped each spraying vehicle a braking distance (v²/2a: 6 m at 5 m/s) past
        # where its pump went off; the clock resumed there left that stretch dry (120 m² at
        # the end of the paper field's last lane). So it waits until they are back.
        self.regrouping = {
            i
            for i in self._paused_streaming
            if self.runs[i].phase == Phase.SPRAYING and not self.runs[i].lost
        }
        self._regroup_t0 = now
        self._event(None, f"resumed at τ = {self.tau:.2f} s")

    def _advance_regroup(self, states: Sequence[Any], now: float) -> None:
        """Start the clock again once every regrouping vehicle sits on its plan position at
        the frozen τ, as the start's rule has it (``start_tol_m``, ``start_speed_m_s``; after
        ``start_settle_s`` within ``arrive_tol_m``). One lost or sent home meanwhile leaves
        the group."""
        if not self.regrouping or self.paused:
            return
        live = set(self._live())
        self.regrouping = {
            i for i in self.regrouping if i in live and self.runs[i].phase == Phase.SPRAYING
        }
        c = self.cfg
        settling = (now - self._regroup_t0) * c.time_scale < c.start_settle_s
        if self.regrouping:
            taus = np.array([self.tau_of(i) for i in range(self.n)])
            ref = self.sampler.sample(taus)
            if not all(
                self._arrived(states[i], ref.position[i], settling) for i in self.regrouping
            ):
                return
        back = sorted(self.regrouping)
        self.regrouping = set()
        self._clock_base, self._t_base = self.clock, now
        for i in self._smc_t:  # the SMC's integral restarts from here
            self._smc_t[i] = self.tau_of(i)
        self._event(None, f"vehicles {back} back where the plan paused; τ = {self.tau:.2f} s on")

    def abort(self, reason: str = "operator abort") -> None:
        """Every vehicle that is not done returns home; phases become ``aborted``."""
        self.aborted = True
        for i in self.cohort_of:
            r = self.runs[i]
            if r.phase in (Phase.TAKEOFF, Phase.TRANSIT, Phase.SPRAYING, Phase.RETURNING):
                if r.lost:
                    self._move(i, Phase.ABORTED, f"{reason} (lost: left to its failsafe)")
                else:
                    self._return(i, reason, Phase.ABORTED)
            elif r.phase in (Phase.PLANNED, Phase.PREFLIGHT):
                self._move(i, Phase.ABORTED, reason)
            elif r.phase == Phase.FAILED and not r.lost:
                s = self.links[i].state()
                if s.armed or s.in_air:  # failed in the air: the abort reaches it too
                    self._pump(i, False)
                    self._home_sent[i] = time.monotonic()
                    self._spawn(self._send_home(i), i, "return")
        self.paused = False

    def finish(self, reason: str = "operator finished") -> None:
        """Give up the open breakpoints, and stop waiting for any that open later (a vehicle
        still on its way to a sortie break): the mission ends once every vehicle is down,
        what is left unflown in :meth:`left`."""
        self.finishing = True
        for i in list(self.open_breakpoint):
            self._event(
                i,
                f"breakpoint τ = {self.open_breakpoint[i].mission_time:.1f} s "
                f"left unflown ({reason})",
            )
            self.given_up[i] = self.open_breakpoint[i]
        self.open_breakpoint.clear()

    def rtl_vehicle(self, i: int, reason: str = "operator RTL") -> None:
        """Send one vehicle home; its breakpoint (τᵢ, position) is recorded."""
        r = self.runs[i]
        if r.phase == Phase.RETURNING and not r.streaming and not r.lost:
            # its autopilot took over (it may be holding): bring it home now
            self._event(i, f"{reason}: return commanded")
            self._pump(i, False)
            self._home_sent[i] = time.monotonic()
            self._spawn(self._send_home(i), i, "return")
            return
        if r.phase not in (Phase.TAKEOFF, Phase.TRANSIT, Phase.SPRAYING):
            return
        self._breakpoint(i, self.links[i].state().enu, reason)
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

    async def resume_from_breakpoint(self, i: int, wait_launch: bool = True) -> None:
        """Fly vehicle i's share again from its open breakpoint (it has landed, been
        refilled): preflight for it alone, take-off, transit over the breakpoint, a separation
        check against the vehicles flying, then the plan from τ_b. Raises ``RuntimeError``
        naming why not (no open breakpoint, not landed, lost, mission over, aborted).
        ``wait_launch=False`` returns once the preflight passed, the take-off under way (an
        API request must not wait the half minute a real vehicle takes to climb)."""
        r = self.runs[i]
        bp = self.open_breakpoint.get(i)
        if bp is None:
            raise RuntimeError(f"vehicle {i} has no open breakpoint")
        if self.finished or self.aborted:
            raise RuntimeError("the mission is over: start a new one from the breakpoint")
        if r.lost or r.phase != Phase.LANDED:
            raise RuntimeError(f"vehicle {i} is {'lost' if r.lost else r.phase}, not landed")
        # A failed check raises PreflightError and leaves it landed, the breakpoint open.
        # an operator's request is answered at once: checks that fail now are said now
        await self._preflight([i], on_fail=Phase.LANDED, wait_s=None if wait_launch else 1.0)
        del self.open_breakpoint[i]
        self._resuming[i] = bp  # until it is armed (a refused arming re-opens it)
        self.start_tau[i] = bp.mission_time
        self.delta[i] = np.nan
        self._set_start(i, bp.mission_time)
        cohort = Cohort([i])
        self.cohorts.append(cohort)
        self.cohort_of[i] = cohort
        self._event(i, f"resuming from breakpoint τ = {bp.mission_time:.2f} s ({bp.reason})")
        if wait_launch:
            await self._launch(cohort)
        else:
            self._spawn(self._launch(cohort), i, "take-off")

    async def upload_fallback(self, i: int) -> bool:
        """Upload vehicle i's share as a standard mission (:mod:`gcs.mission.fallback`), so it
        can fly it in AUTO without the stream."""
        return await self.links[i].upload_mission(mission_items(self.plan, i))

    async def fly_fallback(self, i: int, timeout_s: float = 600.0) -> Phase:
        """Fly vehicle i's share in AUTO (no stream): preflight, upload, arm, Mission mode;
        the mission's own items switch the pump and bring it home; done when it has landed
        and disarmed. Returns the final phase (``landed``, or ``failed`` with the reason in
        the transitions)."""
        await self._preflight([i])
        link = self.links[i]
        if not await self.upload_fallback(i):
            self._move(i, Phase.FAILED, f"fallback mission refused: {link.last_error}")
            return self.runs[i].phase
        self._move(i, Phase.TAKEOFF, "fallback mission uploaded; AUTO")
        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.cfg.takeoff_timeout_s
        while not await link.arm():
            if loop.time() > deadline:
                self._move(i, Phase.FAILED, f"arming refused: {link.last_error}")
                return self.runs[i].phase
            await asyncio.sleep(0.3)
        if not await link.set_mode(Mode.MISSION):
            self._move(i, Phase.FAILED, f"mission mode refused: {link.last_error}")
            return self.runs[i].phase
        await wait_for(lambda: link.state().in_air, self.cfg.takeoff_timeout_s, "airborne")
        self._move(i, Phase.TRANSIT, "airborne in AUTO")
        self._move(i, Phase.SPRAYING, "flying its share in AUTO (no stream)")
        was_armed = True
        deadline = loop.time() + timeout_s
        while was_armed:
            if loop.time() > deadline:
                self.rtl_vehicle(i, "fallback mission timed out")
                break
            await asyncio.sleep(0.1)
            s = link.state()
            was_armed = s.armed or s.in_air
            if self.links[i].state().silent_for() > self.cfg.lost_after_s:
                self._move(i, Phase.FAILED, "lost during the fallback mission")
                return self.runs[i].phase
        if self.runs[i].phase == Phase.SPRAYING:
            self._move(i, Phase.RETURNING, "mission complete: returned home")
        await wait_for(lambda: not link.state().armed, 120, "disarm after the fallback")
        self._move(i, Phase.LANDED, "disarmed after the fallback mission")
        return self.runs[i].phase

    # -- report --------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        return {
            "phases": [str(r.phase) for r in self.runs],
            "lost": [r.lost for r in self.runs],
            "pump_events": [list(r.pump_events) for r in self.runs],
            "breakpoints": [b.__dict__ for b in self.breakpoints],
            "open_breakpoints": {i: b.__dict__ for i, b in self.open_breakpoint.items()},
            "left": self.left(),
            "sorties": [self.tank_plan[i] for i in sorted(self.tank_plan)],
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


__all__ = ["Cohort", "ControlMode", "MissionConfig", "MissionRuntime", "PreflightError", "wait_for"]
