"""Tanks, sorties and what a mission leaves unflown, in the mission service (:class:`TanksMixin`
of :class:`gcs.mission.service.MissionService`).

A mission whose main passes leave a breakpoint unflown (given up with ``finish``, or not waited
for) ends ``incomplete``, not ``completed``, unless its gap re-fly met the target; the report's
``left`` has the missed area and those breakpoints, its ``sorties`` what the start planned for
the tanks aboard. The progress also records each tank level, which a resume after a restart
gives back to a vehicle the new process knows no tank of.
"""

from __future__ import annotations

from typing import Any

from gcs.mission.active import ActiveMission, ServiceError


class TanksMixin:
    """Fills, the sorties planned, the area and breakpoints left, a restart's tanks and end."""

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
