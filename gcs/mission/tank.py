"""The tank: fills, sorties and the refills a mission waits for (:class:`TankMixin` of
:class:`gcs.mission.runtime.MissionRuntime`).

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

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from gcs.mission.preflight import PreflightFailure
from gcs.mission.state import Breakpoint, Phase
from gcs.planning import sorties

SORTIE_DONE = "sortie done:"  # breakpoint reason of a planned break (gcs.planning.sorties)
TANK_REPORT_WAIT_S = 3.0  # wall s the preflight waits for a level before asking for a fill


class TankMixin:
    """Each drone's liquid against its tank, its planned breaks, the refills awaited."""

    def _sortie_due(self, i: int) -> str | None:
        """The reason to send vehicle i home now if its trajectory reached a planned break
        (``DronePlan.sortie_breaks``) after the one it last resumed from, else None."""
        breaks = self.sortie_breaks[i]
        ahead = [b for b in breaks if b > float(self.start_tau[i]) + 1e-6]
        if not ahead or self.tau_of(i) < ahead[0]:
            return None
        k = len(breaks) - len(ahead) + 1
        return f"{SORTIE_DONE} {k} of {len(breaks) + 1}, refill and resume"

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
