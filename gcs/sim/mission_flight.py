"""The navigator's Mission mode: PX4's mission items flown in order.

Mixed into :class:`gcs.sim.navigator.Navigator` (its carrot, tracking and landing; see there
for the carrot and the other auto modes).

Items in order. DO items (DO_CHANGE_SPEED, DO_SET_ACTUATOR, DO_SET_SERVO, DO_JUMP) run
instantly; NAV_WAYPOINT (param1 hold, param2 acceptance radius, param4 yaw), NAV_LOITER_TIME,
NAV_LOITER_UNLIM, NAV_DELAY, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH. Reached = within
NAV_ACC_RAD (or param2) horizontally and NAV_MC_ALT_RAD vertically; MISSION_ITEM_REACHED is
sent then. Started on the ground, it first climbs vertically to max(MIS_TAKEOFF_ALT, first
item's altitude), as PX4 inserts a takeoff. A waypoint passed without a hold is flown through
at the corner speed (:mod:`gcs.sim.navigator`'s carrot).
"""

from __future__ import annotations

import math

import numpy as np

from gcs.sim.mission import AMSL_FRAMES, MissionItem
from gcs.sim.px4 import MAV


class MissionFlight:
    """Mission execution of :class:`gcs.sim.navigator.Navigator` (mixed into it)."""

    def _items(self) -> list[MissionItem]:
        return self.ap.missions.plans[0]

    def item_target(self, it: MissionItem) -> np.ndarray:
        """A positional item → ENU target in this vehicle's frame (0, 0 = current position)."""
        p = self._est_p
        if it.x == 0 and it.y == 0:
            xy = p[:2].copy()
        else:
            x, y = self.ap.frame.to_enu(it.lon, it.lat)
            xy = np.array([float(x), float(y)])
        if not math.isfinite(it.z):
            z = float(p[2])
        elif it.frame in AMSL_FRAMES:
            z = it.z - self.ap.origin_alt
        else:
            z = it.z + self.ap.home_enu[2]
        return np.array([xy[0], xy[1], z])

    def _enter_mission(self, now: float) -> None:
        self.finished = False
        self.item_seq = -1
        self.jumps = {}
        self.need_takeoff = bool(self.ap.phys.landed[self.ap.i])
        self._start_item(self.ap.mission_current, now)

    def _start_item(self, seq: int, now: float) -> None:
        """Run DO items from ``seq`` until a NAV item (which becomes current)."""
        items = self._items()
        guard = 0
        while 0 <= seq < len(items) and guard < 1000:
            guard += 1
            it = items[seq]
            if it.command == MAV.MAV_CMD_DO_JUMP:
                target = int(it.param1)
                repeat = int(it.param2)
                done = self.jumps.get(seq, 0)
                if (repeat < 0 or done < repeat) and 0 <= target < len(items):
                    self.jumps[seq] = done + 1
                    seq = target
                else:
                    seq += 1
                continue
            if it.command not in (
                MAV.MAV_CMD_NAV_WAYPOINT,
                MAV.MAV_CMD_NAV_LOITER_UNLIM,
                MAV.MAV_CMD_NAV_LOITER_TIME,
                MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                MAV.MAV_CMD_NAV_LAND,
                MAV.MAV_CMD_NAV_TAKEOFF,
                MAV.MAV_CMD_NAV_DELAY,
            ):
                self.ap.run_mission_do_item(it)
                self.ap.set_mission_current(seq + 1 if seq + 1 < len(items) else seq)
                seq += 1
                continue
            break
        if not 0 <= seq < len(items):
            self.finished = True
            self.ap.on_mission_finished()
            return
        self.item_seq = seq
        self.item_reached = False
        self.hold_until = None
        self.phase = "item"
        self.phase_t = now
        it = items[seq]
        self.ap.set_mission_current(seq)
        if it.command in (MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV.MAV_CMD_NAV_DELAY):
            self.target = self._est_p.copy()
        elif it.command == MAV.MAV_CMD_NAV_LAND:
            t = self.item_target(it)
            self.target = np.array([t[0], t[1], self._est_p[2]])
        else:
            self.target = self.item_target(it)
        if self.need_takeoff and it.command != MAV.MAV_CMD_NAV_LAND:
            alt = max(self._default_takeoff(), self.target[2])
            self.takeoff_target = np.array([*self._est_p[:2], alt])
            self.phase = "takeoff"
        if it.command == MAV.MAV_CMD_NAV_TAKEOFF:
            self.target = np.array([*self._est_p[:2], self.target[2]])

    def _next_leg_speed(self, seq: int) -> float:
        """Corner speed at the current waypoint: cruise · max(0, cos θ) (0 if it stops there)."""
        items = self._items()
        it = items[seq]
        if it.command != MAV.MAV_CMD_NAV_WAYPOINT or (math.isfinite(it.param1) and it.param1 > 0):
            return 0.0
        nxt = None
        for k in range(seq + 1, len(items)):
            if items[k].command == MAV.MAV_CMD_NAV_WAYPOINT:
                nxt = items[k]
                break
            if items[k].command in (
                MAV.MAV_CMD_NAV_LOITER_UNLIM,
                MAV.MAV_CMD_NAV_LOITER_TIME,
                MAV.MAV_CMD_NAV_LAND,
                MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                MAV.MAV_CMD_NAV_DELAY,
                MAV.MAV_CMD_DO_JUMP,
            ):
                return 0.0
        if nxt is None:
            return 0.0
        a = self.target[:2] - self.carrot.p[:2]
        b = self.item_target(nxt)[:2] - self.target[:2]
        na, nb = float(np.hypot(*a)), float(np.hypot(*b))
        if na < 1e-3 or nb < 1e-3:
            return 0.0
        cos_t = float(np.dot(a, b) / (na * nb))
        return self.cruise() * max(0.0, cos_t)

    def _mission(self, now: float, dt: float, landed: bool) -> None:
        items = self._items()
        if self.finished or not 0 <= self.item_seq < len(items):
            if landed:
                self._ground_idle()
            else:
                self._track(self.carrot.p, self.cruise(), dt)
                self._emit()
            return
        it = items[self.item_seq]
        if self.phase == "takeoff":
            if not self.ap.armed:
                self._ground_idle()
                return
            self._track(self.takeoff_target, self.cruise(), dt, v_up=self._p("MPC_TKO_SPEED"))
            self._emit()
            if self._est_p[2] >= self.takeoff_target[2] - self._p("NAV_MC_ALT_RAD"):
                self.need_takeoff = False
                self.phase = "item"
                if it.command == MAV.MAV_CMD_NAV_TAKEOFF:
                    self._item_done(now)
            return
        if landed and it.command != MAV.MAV_CMD_NAV_LAND:
            self._ground_idle()
            return
        cmd = it.command
        if cmd == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.ap.send_item_reached(self.item_seq)
            self.finished = True
            self.ap.mission_rtl()
            return
        if cmd == MAV.MAV_CMD_NAV_DELAY:
            self._track(self.target, self.cruise(), dt)
            self._emit()
            if self.hold_until is None:
                self.hold_until = now + max(0.0, it.param1 if math.isfinite(it.param1) else 0.0)
            if now >= self.hold_until:
                self._item_done(now)
            return
        if cmd == MAV.MAV_CMD_NAV_LAND:
            if self.phase == "item":
                self._face(self.target, dt)
                self._track(self.target, self.cruise(), dt)
                self._emit()
                if float(np.hypot(*(self._est_p[:2] - self.target[:2]))) < self._p("NAV_ACC_RAD"):
                    self.phase = "land"
            else:
                self._land(dt)
                if landed:
                    self.ap.send_item_reached(self.item_seq)
                    self.finished = True
                    self.ap.on_mission_finished()
            return
        # waypoint-like items
        yaw_item = it.param4 if cmd == MAV.MAV_CMD_NAV_WAYPOINT else float("nan")
        yaw_enu = math.pi / 2 - math.radians(yaw_item) if math.isfinite(yaw_item) else float("nan")
        v_end = 0.0 if self.item_reached else self._next_leg_speed(self.item_seq)
        self._face(self.target, dt, yaw_enu)
        self._track(self.target, self.cruise(), dt, v_end=v_end)
        self._emit()
        if not self.item_reached:
            rad = self._p("NAV_ACC_RAD")
            if cmd == MAV.MAV_CMD_NAV_WAYPOINT and math.isfinite(it.param2) and it.param2 > 0:
                rad = it.param2
            dxy = float(np.hypot(*(self._est_p[:2] - self.target[:2])))
            dz = abs(float(self._est_p[2] - self.target[2]))
            if dxy < rad and dz < self._p("NAV_MC_ALT_RAD"):
                self.item_reached = True
                self.ap.send_item_reached(self.item_seq)
                hold = (
                    it.param1
                    if cmd in (MAV.MAV_CMD_NAV_WAYPOINT, MAV.MAV_CMD_NAV_LOITER_TIME)
                    else 0.0
                )
                if cmd == MAV.MAV_CMD_NAV_LOITER_UNLIM:
                    self.hold_until = float("inf")
                else:
                    self.hold_until = now + (hold if math.isfinite(hold) and hold > 0 else 0.0)
        if self.item_reached and self.hold_until is not None and now >= self.hold_until:
            self._advance(now)

    def _item_done(self, now: float) -> None:
        self.ap.send_item_reached(self.item_seq)
        self._advance(now)

    def _advance(self, now: float) -> None:
        self._start_item(self.item_seq + 1, now)

    def restart_mission_at(self, seq: int, now: float) -> None:
        """MISSION_SET_CURRENT while flying the mission."""
        self.finished = False
        self.need_takeoff = bool(self.ap.phys.landed[self.ap.i])
        self._start_item(seq, now)
