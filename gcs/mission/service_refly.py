"""Gap re-fly rounds after a mission's main passes (:class:`ReflyMixin` of
:class:`gcs.mission.service.MissionService`).

With ``refly_target_missed_pct``, the main passes are followed by gap re-fly rounds
(:mod:`gcs.planning.gaps`): each a runtime of its own over the vehicles it needs, its paths
added to the map's plan for the deviation; the store keeps the main plan's progress (a resume
flies the plan, not a re-fly), closed once the target is met.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from typing import Any

import numpy as np

from gcs.mission.active import ActiveMission
from gcs.mission.preflight import PreflightError
from gcs.mission.runtime import MissionRuntime
from gcs.mission.state import Phase
from gcs.planning.gaps import FleetState, closable_missed_m2, plan_gap_refly_round
from gcs.vehicle.link import LinkError

log = logging.getLogger("gcs.mission.service")  # the service's log, as before the split


class ReflyMixin:
    """Round after round of re-fly over what the as-applied map shows missed."""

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
