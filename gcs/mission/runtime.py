"""The mission runtime: one plan flown by N vehicle links, from preflight to landing.

:class:`MissionRuntime` holds the mission's state and ties its parts, one concern each (each
module's docstring has its behaviour and its choices):

- :mod:`.stream`: the one mission clock, the setpoint stream and its tick, the control modes;
- :mod:`.phases`: preflight, take-off, transit, assembly of a cohort, spraying, return;
- :mod:`.pump`: the pump commands (spray flags, dose) and the guard on the reported pump;
- :mod:`.wind`: the wind limit's pause and resume, the sensitive edges' downwind buffers;
- :mod:`.commands`: the operator's pause, resume, abort, finish, one vehicle's RTL or resume;
- :mod:`.failsafe`: lost vehicles, autopilots that take over, failed phases, breakpoints, the
  proximity guard;
- :mod:`.tank`: fills, the sorties a tank allows, the refills a mission waits for;
- :mod:`.config`: :class:`MissionConfig`, the mission's choices.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Awaitable, Mapping, Sequence
from typing import Any

import numpy as np
import shapely

from gcs.control.drag import DragEstimator
from gcs.control.setpoints import ReferenceSampler
from gcs.control.smc import SMCController, SMCGains
from gcs.geo import LocalFrame
from gcs.mission.commands import CommandsMixin
from gcs.mission.config import ControlMode, MissionConfig
from gcs.mission.failsafe import RTL_OBSTACLE_MARGIN_M, FailsafeMixin
from gcs.mission.phases import Cohort, PhasesMixin
from gcs.mission.preflight import PreflightError
from gcs.mission.pump import PumpMixin
from gcs.mission.state import Breakpoint, Phase, Transition, VehicleRun
from gcs.mission.stream import StreamMixin, StreamStats, wait_for
from gcs.mission.tank import TankMixin
from gcs.mission.wind import WindMixin
from gcs.planning.plan import Plan
from gcs.vehicle.link import LinkError, VehicleLink

log = logging.getLogger(__name__)


class MissionRuntime(
    StreamMixin, PhasesMixin, PumpMixin, WindMixin, CommandsMixin, FailsafeMixin, TankMixin
):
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
        self._drag = [DragEstimator(k0=self.cfg.drag_prior_per_s) for _ in range(self.n)]
        self._drag_told: dict[int, str] = {}
        # the tank (:mod:`.tank`): each drone's sortie breaks, what the start
        # found aboard, who still gets the mission's fill, what finish() gave up
        self.sortie_breaks = [list(d.sortie_breaks) for d in plan.drones]
        self.tank_plan: dict[int, dict[str, Any]] = {}
        self._fill_pending = set(self.active) if start_at is None else set()
        self.finishing = False
        self.given_up: dict[int, Breakpoint] = {}
        self._refill_told: set[int] = set()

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
            "drag_per_s": [round(d.k, 3) for d in self._drag],
        }


__all__ = ["Cohort", "ControlMode", "MissionConfig", "MissionRuntime", "PreflightError", "wait_for"]
