"""What the mission service observes of a flying mission, and its report (:class:`ObserveMixin`
of :class:`gcs.mission.service.MissionService`).

An :class:`ActiveMission` is a :class:`MissionRuntime` task plus a 10 Hz *observer* that feeds the
as-applied map (:class:`gcs.coverage.live.LiveCoverage`) from telemetry — every position report
since its last round, at the time it arrived, with the pump state the vehicle reported with it
(the commanded state where a vehicle reports none, or a command is newer than the report can
show) — and writes what changed to the store once a second: vehicle phases, new events, each
vehicle's progress τᵢ as its breakpoint (so a service restart can resume every vehicle where it
was), and a coverage snapshot every 10 s. At the end it writes the report (the paper's table).
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import asdict
from typing import Any

import numpy as np

from gcs.mission.active import ActiveMission
from gcs.mission.state import Phase
from gcs.store import NewEvent

# runtime events an operator must see as faults (the rest are information)
FAULT_WORDS = (
    "lost", "failed", "outside a spray segment", "autopilot switched", "not running", "guard:",
    "sent home", "RTL refused",
)  # fmt: skip
PUMP_REPORT_S = 1.5  # mission s: the reported pump state may lag a command this long


class ObserveMixin:
    """The observer: telemetry into the as-applied map, the runtime into the store; the report."""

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
