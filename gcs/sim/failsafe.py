"""Failsafes of one simulated PX4: what it watches, and what it does when a link or a level fails.

Failsafes (PX4's framework, simplified): offboard loss (COM_OF_LOSS_T, action COM_OBL_RC_ACT:
position/altitude/stabilised cannot run without manual control and end in Land, as PX4 v1.16
SITL does), GCS-link loss (no GCS heartbeat for COM_DL_LOSS_T, action NAV_DLL_ACT; not while
landing or disarmed, exceptions COM_DLL_EXCEPT), manual-control loss in POSCTL (NAV_RCL_ACT),
geofence breach (GF_ACTION), battery (COM_LOW_BAT_ACT at the critical/emergency levels),
position loss (Descend). The most severe active action wins; Return and Land are preceded by
COM_FAIL_ACT_T of Hold (PX4's user-takeover delay; not for Hold, Terminate, Disarm, or without a
position). A user mode change clears them (not Terminate). Offboard loss turns into the user's
mode (it does not return to offboard when the stream comes back).

Watched at the navigation rate: the geofence (10 Hz), the battery's low / critical / emergency
levels (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR) and the tank running dry (a warning only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.sim.px4 import MAV, NavState

# failsafe actions, in PX4's order of severity
ACT_WARN, ACT_HOLD, ACT_RTL, ACT_LAND, ACT_DESCEND, ACT_DISARM, ACT_TERMINATE = range(7)
_ACTION_STATE = {
    ACT_HOLD: NavState.AUTO_LOITER,
    ACT_RTL: NavState.AUTO_RTL,
    ACT_LAND: NavState.AUTO_LAND,
    ACT_DESCEND: NavState.DESCEND,
    ACT_TERMINATE: NavState.TERMINATION,
}

_ACTION_NAME = {
    ACT_WARN: "warning",
    ACT_HOLD: "Hold",
    ACT_RTL: "Return",
    ACT_LAND: "Land",
    ACT_DESCEND: "Descend",
    ACT_DISARM: "Disarm",
    ACT_TERMINATE: "Terminate",
}


@dataclass
class Failsafe:
    cause: str
    action: int
    triggered: float
    clear_when_condition_clears: bool = False
    to_user_mode: NavState | None = None  # offboard loss: becomes the user's mode


class Failsafes:
    """Monitoring and failsafes of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    def _monitor(self, now: float) -> None:
        """Geofence, battery and tank levels: what the failsafes act on."""
        landed = bool(self.phys.landed[self.i])
        # geofence at 10 Hz
        if now - self._last_fence_check >= 0.1:
            self._last_fence_check = now
            inside = self._inside_fence()
            if not inside and not self.fence_breached and self.armed and not landed:
                self.fence_breached = True
                self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Geofence breached")
            elif inside and self.fence_breached:
                self.fence_breached = False
        # battery levels
        frac = self.battery_fraction()
        level = 0
        if frac <= self.params["BAT_EMERGEN_THR"]:
            level = 3
        elif frac <= self.params["BAT_CRIT_THR"]:
            level = 2
        elif frac <= self.params["BAT_LOW_THR"]:
            level = 1
        if level > self.battery_warning:
            text = {
                1: "Low battery level! Return advised",
                2: "Critical battery level! Land or return",
                3: "Emergency battery level! Land immediately",
            }[level]
            self.statustext(
                MAV.MAV_SEVERITY_CRITICAL if level > 1 else MAV.MAV_SEVERITY_WARNING, text
            )
        self.battery_warning = level
        if self.phys.tank_l[self.i] <= 0.0 and not self.tank_empty_reported:
            self.tank_empty_reported = True
            self.statustext(MAV.MAV_SEVERITY_WARNING, "Spray tank empty")

    def _inside_fence(self) -> bool:
        p = self.est_enu()
        if (
            self.fence is not None
            and not self.fence.empty
            and not self.fence.contains(float(p[0]), float(p[1]))
        ):
            return False
        hmax = self.params["GF_MAX_HOR_DIST"]
        if hmax > 0 and float(np.hypot(*(p[:2] - self.home_enu[:2]))) > hmax:
            return False
        vmax = self.params["GF_MAX_VER_DIST"]
        return not (vmax > 0 and float(p[2] - self.home_enu[2]) > vmax)

    def _conditions(self, now: float) -> dict[str, tuple[int, bool, NavState | None]]:
        """Active failsafe conditions: cause → (action, clears when it clears, user fallback)."""
        out: dict[str, tuple[int, bool, NavState | None]] = {}
        if not self.armed:
            return out
        um = self.user_mode
        p = self.params
        if um == NavState.OFFBOARD and not self.offboard_signal(now):
            act = p.int("COM_OBL_RC_ACT")
            if act in (0, 1, 2):
                # PX4 v1.16: a manual mode without manual control cannot run, and its
                # fallbacks end in Land where the vehicle is (seen on SITL: it landed in the
                # crop), not in Return
                manual = self.manual_signal(now)
                fallback = NavState.POSCTL if manual else NavState.AUTO_LAND
                action = ACT_HOLD if manual else ACT_LAND
            else:
                action, fallback = {
                    3: (ACT_RTL, NavState.AUTO_RTL),
                    4: (ACT_LAND, NavState.AUTO_LAND),
                    5: (ACT_HOLD, NavState.AUTO_LOITER),
                    6: (ACT_TERMINATE, NavState.TERMINATION),
                    7: (ACT_DISARM, None),
                }.get(act, (ACT_RTL, NavState.AUTO_RTL))
            out["offboard"] = (action, False, fallback)
        dll = p.int("NAV_DLL_ACT")
        if dll in (1, 2, 3, 5, 6) and self.gcs_lost and self.gcs_last_hb is not None:
            exc = p.int("COM_DLL_EXCEPT")
            excepted = (
                (um == NavState.AUTO_MISSION and exc & 1)
                or (
                    um in (NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF, NavState.AUTO_RTL)
                    and exc & 2
                )
                or (um == NavState.OFFBOARD and exc & 4)
                or um == NavState.AUTO_LAND
            )
            if not excepted:
                action = {1: ACT_HOLD, 2: ACT_RTL, 3: ACT_LAND, 5: ACT_TERMINATE, 6: ACT_DISARM}[
                    dll
                ]
                out["gcs"] = (action, False, None)
        if um == NavState.POSCTL and not self.manual_signal(now):
            rcl = p.int("NAV_RCL_ACT")
            action = {1: ACT_HOLD, 2: ACT_RTL, 3: ACT_LAND, 5: ACT_TERMINATE, 6: ACT_DISARM}.get(
                rcl, ACT_HOLD
            )
            out["manual"] = (action, False, None)
        if self.fence_breached:
            gf = p.int("GF_ACTION")
            action = {1: ACT_WARN, 2: ACT_HOLD, 3: ACT_RTL, 4: ACT_TERMINATE, 5: ACT_LAND}.get(gf)
            if action is not None:
                out["geofence"] = (action, False, None)
        if self.battery_warning >= 2:
            lba = p.int("COM_LOW_BAT_ACT")
            if self.battery_warning == 2:
                action = {2: ACT_LAND, 3: ACT_RTL}.get(lba, ACT_WARN)
            else:
                action = {2: ACT_LAND, 3: ACT_LAND}.get(lba, ACT_WARN)
            out[f"battery{self.battery_warning}"] = (action, False, None)
        needs_pos = um in (
            NavState.AUTO_LOITER,
            NavState.AUTO_TAKEOFF,
            NavState.AUTO_RTL,
            NavState.AUTO_MISSION,
            NavState.POSCTL,
        ) or (
            um == NavState.OFFBOARD
            and self.offboard_sp is not None
            and self.offboard_sp[0] == "traj"
        )
        if needs_pos and not self._position_valid:
            out["position"] = (ACT_DESCEND, True, None)
        return out

    def _failsafe(self, now: float) -> None:
        conds = self._conditions(now)
        for cause, (action, clears, fallback) in conds.items():
            if cause not in self.failsafes:
                self.failsafes[cause] = Failsafe(cause, action, now, clears, fallback)
                self._announce_failsafe(cause, action)
        for cause, f in list(self.failsafes.items()):
            if cause not in conds and (f.clear_when_condition_clears or cause == "offboard"):
                del self.failsafes[cause]
        delay = max(self.params["COM_FAIL_ACT_T"], 0.0)
        # offboard loss: after the hold delay, the fallback becomes the user's mode
        ob = self.failsafes.get("offboard")
        if ob is not None and now - ob.triggered >= delay:
            del self.failsafes["offboard"]
            if ob.action == ACT_DISARM:
                self.disarm(now, forced=True, reason="failsafe")
                return
            if ob.to_user_mode is not None:
                self.user_mode = ob.to_user_mode
                self.nav.mode = None
        active = [f for f in self.failsafes.values() if f.action > ACT_WARN]
        state = self.user_mode
        if state == NavState.TERMINATION:  # commanded termination is final
            active = []
        if active:
            worst = max(active, key=lambda f: f.action)
            if worst.action == ACT_DISARM:
                self.disarm(now, forced=True, reason="failsafe")
                return
            target = _ACTION_STATE[worst.action]
            delayed = worst.action in (ACT_RTL, ACT_LAND) or worst.cause == "offboard"
            if delayed and now - worst.triggered < delay and self._position_valid:
                target = NavState.AUTO_LOITER
            if target in (NavState.AUTO_LOITER, NavState.AUTO_RTL) and not self._position_valid:
                target = NavState.DESCEND
            state = target
        key = (state, worst.cause if active else None)
        if key != self._fs_key:
            # a failsafe (or its end) re-enters the mode: a failsafe Hold brakes where it is,
            # it does not carry on to an earlier reposition target
            if active and state == NavState.AUTO_LOITER:
                self.nav.reposition = None
            if key[1] != self._fs_key[1]:
                self.nav.mode = None
            self._fs_key = key
        self.nav_state = state

    def _announce_failsafe(self, cause: str, action: int) -> None:
        what = {
            "offboard": "no offboard signal",
            "gcs": "no connection to the GCS",
            "manual": "manual control lost",
            "geofence": "geofence breach",
            "battery2": "critical battery",
            "battery3": "emergency battery",
            "position": "no global position",
        }.get(cause, cause)
        delay = self.params["COM_FAIL_ACT_T"]
        if action in (ACT_RTL, ACT_LAND) or cause == "offboard":
            text = f"Failsafe: {what}, Hold then {_ACTION_NAME[action]} in {delay:.0f}s"
        else:
            text = f"Failsafe: {what}, {_ACTION_NAME[action]}"
        self.statustext(MAV.MAV_SEVERITY_CRITICAL, text)
