"""Operator commands (:class:`CommandsMixin` of :class:`gcs.mission.runtime.MissionRuntime`).

Operator. :meth:`pause` (pump off, all Hold, clock frozen), :meth:`resume` (re-enter
offboard; the clock stays frozen while the spraying vehicles fly back to their positions at
the frozen τ and settle there, as at the start, then runs on: the stretch Hold braked over,
pump off, is sprayed),
:meth:`abort` (pump off, all RTL, phase ``aborted``),
:meth:`rtl_vehicle` (one vehicle home, a breakpoint recorded), :meth:`resume_vehicle` (a lost
vehicle that is back is streamed and commanded again only through this call),
:meth:`resume_from_breakpoint` (a vehicle that came home on a breakpoint — refilled, battery
swapped — flies its share again from the breakpoint: preflight, take-off, transit, spraying).

Fallback. :meth:`upload_fallback` and :meth:`fly_fallback` fly one vehicle's share in AUTO as a
standard mission (:mod:`gcs.mission.fallback`), without the stream.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from gcs.mission.fallback import mission_items
from gcs.mission.phases import Cohort
from gcs.mission.state import Phase
from gcs.mission.stream import wait_for
from gcs.vehicle.autopilot import Mode


class CommandsMixin:
    """What an operator (or the service) asks of a running mission."""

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
        self._set_start(i, bp.mission_time)  # its transit (checked in preflight) ends there
        await self._preflight([i], on_fail=Phase.LANDED, wait_s=None if wait_launch else 1.0)
        del self.open_breakpoint[i]
        self._resuming[i] = bp  # until it is armed (a refused arming re-opens it)
        self.start_tau[i] = bp.mission_time
        self.delta[i] = np.nan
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
