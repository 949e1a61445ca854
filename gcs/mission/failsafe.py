"""Failsafes, lost vehicles and the proximity guard (:class:`FailsafeMixin` of
:class:`gcs.mission.runtime.MissionRuntime`).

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

Guard. Each tick the streamed vehicles' reported positions and velocities are checked: one
whose centre could not brake (at ``GUARD_BRAKE_M_S2``) before coming within
``guard_obstacle_m`` of an obstacle's footprint (below its top + 1 m), or two whose centres
would come within ``guard_separation_m`` on their present velocities (looking ahead no more than
``GUARD_HORIZON_S``), stop the mission: all Hold, with an event. The plan keeps more than
this, so what trips it is tracking worse than the plan allowed for. The margins are the
centres', not the rotor tips': the planner's own separation (``apf.separation`` 1.5 m between
centres; 1.65 m flown on ``many_obstacles.json``) is below two 0.75 m half-spans, so an
airframe rule would hold the plans themselves; and from the tips (the half-span beyond the
centre) it held PX4 SITL 1.69 m from a tree closing at 2.1 m/s on a plan whose clearance the
service had checked against PX4's measured tracking.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from gcs.mission.state import ALLOWED, Breakpoint, Phase
from gcs.vehicle.autopilot import Mode

GUARD_BRAKE_M_S2 = 2.5  # what the proximity guard counts on Hold to brake at (PX4: 3 m/s²)
RTL_OBSTACLE_MARGIN_M = 3.0  # m: the lowest return altitude above the tallest obstacle
GUARD_HORIZON_S = 0.5  # s: how far ahead the guard extrapolates two vehicles' velocities


class FailsafeMixin:
    """Lost vehicles, autopilots taking over, failed phases, breakpoints, the guard."""

    def _watch_link(self, i: int, s: Any, mono: float) -> None:
        """Each tick, vehicle i's link: silent for ``lost_after_s`` marks it lost; heard, its
        pump is held to the mission (:meth:`_guard_pump`); streamed and seen in offboard, an
        autopilot that leaves offboard by itself has taken over (:meth:`_taken_over`)."""
        c, r = self.cfg, self.runs[i]
        watched = not r.lost and r.phase not in (Phase.PLANNED, Phase.PREFLIGHT)
        settled = r.done and not s.armed
        if watched and not settled and s.silent_for(mono) > c.lost_after_s:
            self._mark_lost(i, s.silent_for(mono))
        if s.silent_for(mono) < c.lost_after_s:
            self._guard_pump(i, s, mono)
        if r.lost:
            return
        if r.streaming and not self.paused and s.heartbeats:
            if s.mode == Mode.OFFBOARD:
                # only a heartbeat sent after our own request: one from before a pause
                # still says offboard, and the hold that follows is ours, not a failsafe
                if s.heartbeats > self._hb_mark[i]:
                    self._offboard_seen[i] = True
            elif self._offboard_seen[i] and s.mode != Mode.UNKNOWN:
                self._taken_over(i, s)

    def _home_due(self, i: int, s: Any) -> str | None:
        """Why a spraying vehicle i must go home now, its breakpoint recorded: battery below
        ``breakpoint_battery_pct``, tank below ``breakpoint_tank_l``, or a planned sortie
        break reached (:meth:`_sortie_due`); None: it flies on."""
        c = self.cfg
        if s.battery_pct < c.breakpoint_battery_pct:
            return f"low battery {s.battery_pct:.0f} %"
        if s.tank_l < c.breakpoint_tank_l:
            return f"tank empty {s.tank_l:.2f} L"
        return self._sortie_due(i)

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

    def _guard_proximity(self, states: Sequence[Any]) -> None:
        """Stop the mission (all Hold, an event) before a streamed vehicle touches an
        obstacle or a neighbour: when what is left of its distance after braking from the
        speed it closes at (v²/2a at ``GUARD_BRAKE_M_S2``) is under ``guard_obstacle_m`` from
        its centre to an obstacle's footprint (below its top + 1 m), or when two vehicles'
        centres on their present velocities would come within ``guard_separation_m`` before
        they could brake. On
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
