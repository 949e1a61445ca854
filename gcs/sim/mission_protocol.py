"""The mission protocol of one simulated PX4: uploads, downloads, clearing, the current item.

Protocol (https://mavlink.io/en/services/mission.html), per mission type (MISSION, FENCE,
RALLY), as PX4 answers it:

- Upload: MISSION_COUNT → the vehicle requests each item with MISSION_REQUEST_INT (or
  MISSION_REQUEST if the GCS sent float MISSION_ITEMs) → MISSION_ITEM_INT … → MISSION_ACK. A
  request unanswered for 0.25 s is repeated, up to 10 times, then the transfer is dropped
  silently. Out-of-order items re-request the expected one. The stored plan is replaced only
  when the whole upload validated (atomic, as PX4's dataman double buffer). COUNT 0 clears.
- Download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT(seq) → MISSION_ITEM_INT.
- MISSION_CLEAR_ALL (type or ALL) → MISSION_ACK accepted.

MISSION_SET_CURRENT and DO_SET_MISSION_CURRENT move the current item (and, flying the mission,
the navigator to it); MISSION_CURRENT is sent whenever it changes. An uploaded fence replaces the
vehicle's geofence.
"""

from __future__ import annotations

from typing import Any

from gcs.sim import telemetry
from gcs.sim.mission import (
    ALL_TYPES,
    FENCE,
    MISSION,
    REQUEST_RETRIES,
    REQUEST_RETRY_S,
    Geofence,
    MissionItem,
    Upload,
    fence_zones,
    validate,
)
from gcs.sim.px4 import MAV, NavState


class MissionProtocol:
    """The mission protocol of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    def _mission_msg(self, m: Any, t: str, src: tuple[int, int], now: float) -> None:
        if not self._for_me(m, "target_system", "target_component"):
            return
        mtype = int(getattr(m, "mission_type", MISSION) or MISSION)
        if t == "MISSION_COUNT":
            if mtype not in self.missions.plans:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_UNSUPPORTED, mtype)
                )
                return
            if m.count == 0:
                self._commit(mtype, [])
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_ACCEPTED, mtype)
                )
                return
            if m.count > 5000:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_NO_SPACE, mtype)
                )
                return
            self.upload = Upload(mtype, int(m.count), src, use_int=True, last_request=now)
            self._request_item()
        elif t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self.upload
            if up is None or up.mission_type != mtype or up.partner != src:
                return
            if t == "MISSION_ITEM":
                up.use_int = False
            if m.seq != up.expected:
                self._request_item()
                return
            up.items.append(MissionItem.from_msg(m, t == "MISSION_ITEM_INT"))
            up.retries = 0
            if up.expected < up.count:
                self._request_item()
                return
            result = validate(up.items, mtype)
            if result == MAV.MAV_MISSION_ACCEPTED:
                self._commit(mtype, up.items)
            self.upload = None
            self.send(self.mav.mission_ack_encode(src[0], src[1], result, mtype))
        elif t == "MISSION_REQUEST_LIST":
            plan = self.missions.plans.get(mtype)
            if plan is None:
                self.send(
                    self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_UNSUPPORTED, mtype)
                )
                return
            self.send(self.mav.mission_count_encode(src[0], src[1], len(plan), mtype))
        elif t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            plan = self.missions.plans.get(mtype)
            if plan is None or not 0 <= m.seq < len(plan):
                self.send(
                    self.mav.mission_ack_encode(
                        src[0], src[1], MAV.MAV_MISSION_INVALID_SEQUENCE, mtype
                    )
                )
                return
            self.send(telemetry.mission_item(self, plan[m.seq], src, t == "MISSION_REQUEST_INT"))
        elif t == "MISSION_ACK":
            pass  # end of a download
        elif t == "MISSION_CLEAR_ALL":
            if mtype == ALL_TYPES:
                for k in list(self.missions.plans):
                    self._commit(k, [])
            elif mtype in self.missions.plans:
                self._commit(mtype, [])
            self.send(self.mav.mission_ack_encode(src[0], src[1], MAV.MAV_MISSION_ACCEPTED, mtype))
        elif t == "MISSION_SET_CURRENT" and not self.set_current_item(int(m.seq), now):
            self.statustext(MAV.MAV_SEVERITY_ERROR, "Mission: invalid item")

    def _request_item(self) -> None:
        up = self.upload
        if up is None:
            return
        up.last_request = self.phys.t
        if up.use_int:
            msg = self.mav.mission_request_int_encode(
                up.partner[0], up.partner[1], up.expected, up.mission_type
            )
        else:
            msg = self.mav.mission_request_encode(
                up.partner[0], up.partner[1], up.expected, up.mission_type
            )
        self.send(msg)

    def _retry_upload(self, now: float) -> None:
        """Re-request the item a stalled upload waits for; drop the upload after the retries."""
        up = self.upload
        if up is not None and now - up.last_request > REQUEST_RETRY_S:
            up.retries += 1
            if up.retries > REQUEST_RETRIES:
                self.upload = None
            else:
                self._request_item()

    def _commit(self, mtype: int, items: list[MissionItem]) -> None:
        self.missions.replace(mtype, list(items))
        if mtype == MISSION:
            self.mission_current = 0
            self.mission_started = False
            self.mission_finished = False
            if self.nav_state == NavState.AUTO_MISSION:
                self.nav.mode = None
            self._send_mission_current()
        elif mtype == FENCE:
            self._rebuild_fence()

    def _rebuild_fence(self) -> None:
        items = self.missions.plans[FENCE]
        self.fence = Geofence(fence_zones(items), self.frame) if items else None
        self.fence_breached = False

    def set_current_item(self, seq: int, now: float) -> bool:
        if not 0 <= seq < len(self.missions.plans[MISSION]):
            return False
        self.set_mission_current(seq)
        self.mission_finished = False
        if self.nav_state == NavState.AUTO_MISSION:
            self.nav.restart_mission_at(seq, now)
        return True

    def set_mission_current(self, seq: int) -> None:
        changed = seq != self.mission_current
        self.mission_current = seq
        if changed:
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        if self.booted(self.phys.t):
            self.send(telemetry.mission_current(self, self.phys.t))

    def send_item_reached(self, seq: int) -> None:
        self.send(self.mav.mission_item_reached_encode(seq))
