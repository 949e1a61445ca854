"""The commander of one simulated PX4: its mode machine, arming, home and auto-disarm.

A mode is requested (a command, SET_MODE, a mission's end or a take-off done) and runs only if
it can (:meth:`Commander.mode_can_run`: a position, home, a mission, an offboard stream, manual
control); the failsafes (:mod:`gcs.sim.failsafe`) may then fly another mode than the user's.

Health. What SYS_STATUS reports healthy comes from the checks arming uses
(``health_failures``): its GPS bit (MAVSDK's "global position OK") and PREARM_CHECK turn
healthy together at ~5.5 s (``BootTiming.prearm``), so a GCS that arms once it is shown global
position and home OK (MAVSDK's usual sequence) is accepted, and one that arms earlier is
refused while it is shown not OK.

Auto-disarm: COM_DISARM_LAND after landing (not amid a mission), COM_DISARM_PRFLT if armed and
never taken off. Home is set at boot, on arming and at takeoff.
"""

from __future__ import annotations

import logging

from gcs.sim.failsafe import ACT_TERMINATE
from gcs.sim.mission import MISSION
from gcs.sim.px4 import MAV, NAV_STATE_NAMES, NavState
from gcs.sim.sensors import home_position

log = logging.getLogger(__name__)


class Commander:
    """Modes, arming and home of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    # -- modes -----------------------------------------------------------------------------------

    def offboard_signal(self, now: float) -> bool:
        return (
            self.offboard_last is not None
            and now - self.offboard_last < self.params["COM_OF_LOSS_T"]
        )

    def manual_signal(self, now: float) -> bool:
        return (
            self.manual_last is not None and now - self.manual_last < self.params["COM_RC_LOSS_T"]
        )

    def mode_can_run(self, state: NavState, now: float) -> str | None:
        """None if ``state`` can run now, else why not."""
        gv = self.global_valid(now)
        if state in (NavState.MANUAL, NavState.ALTCTL, NavState.STAB, NavState.ACRO):
            return "no manual control (the simulator has no RC)"
        if state == NavState.POSCTL:
            if not self.manual_signal(now):
                return "no manual control"
            return None if gv else "no valid position"
        if state == NavState.OFFBOARD:
            if not self.offboard_signal(now):
                return "no offboard signal"
            if self.offboard_sp is not None and self.offboard_sp[0] == "traj" and not gv:
                return "no valid position"
            return None
        if state in (NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF):
            return None if gv else "no valid global position"
        if state == NavState.AUTO_RTL:
            if not gv:
                return "no valid global position"
            return None if self.home_set else "no home position"
        if state == NavState.AUTO_MISSION:
            if not gv:
                return "no valid global position"
            if not self.home_set:
                return "no home position"
            return None if self.missions.plans[MISSION] else "no valid mission"
        if state in (NavState.AUTO_LAND, NavState.DESCEND):
            return None if self.uptime(now) >= self.boot.position else "estimator not ready"
        if state == NavState.TERMINATION:
            return None
        return "unsupported mode"

    def request_mode(self, state: NavState, now: float, force_reentry: bool = False) -> bool:
        """A commanded mode change (user intention). False (with a STATUSTEXT) if refused."""
        reason = self.mode_can_run(state, now)
        if reason is not None:
            self.statustext(
                MAV.MAV_SEVERITY_CRITICAL,
                f"Switching to {NAV_STATE_NAMES[state]} is currently not possible",
            )
            log.debug("vehicle %d: mode %s refused: %s", self.sys_id, state.name, reason)
            return False
        if any(f.action == ACT_TERMINATE for f in self.failsafes.values()):
            return False
        self.failsafes = {k: f for k, f in self.failsafes.items() if f.clear_when_condition_clears}
        if state == NavState.AUTO_MISSION and self.user_mode != NavState.AUTO_MISSION:
            self.mission_finished = False
        self.user_mode = state
        if force_reentry or state == NavState.OFFBOARD:
            self.nav.mode = None
        if state == NavState.OFFBOARD:
            self._apply_offboard()
        return True

    def on_takeoff_done(self) -> None:
        if self.user_mode == NavState.AUTO_TAKEOFF:
            self.nav.reposition = None
            self.user_mode = NavState.AUTO_LOITER

    def on_mission_finished(self) -> None:
        self.mission_finished = True
        self._send_mission_current()
        if self.user_mode == NavState.AUTO_MISSION and not self.phys.landed[self.i]:
            self.nav.reposition = None
            self.user_mode = NavState.AUTO_LOITER

    def mission_rtl(self) -> None:
        self.mission_finished = True
        self.user_mode = NavState.AUTO_RTL
        self.nav.mode = None

    # -- arming ----------------------------------------------------------------------------------

    def estimator_ready(self, now: float) -> bool:
        """The estimator's start-up checks have passed (``BootTiming.prearm`` after boot).

        Before that the position and home already exist (from ``BootTiming.position``), as on
        PX4, but the GNSS checks that arming waits for have not passed yet.
        """
        return self.uptime(now) >= self.boot.prearm

    def health_failures(self, now: float) -> dict[int, str]:
        """The components failing their checks now: SYS_STATUS sensor bit → why.

        PX4's health-and-arming checks, in the one place both of their outputs come from:
        :func:`gcs.sim.telemetry.sys_status` reports a component healthy exactly when it is
        not here, and :meth:`prearm_failure` refuses arming for these same failures. So what a
        GCS is told is what arming does — MAVSDK's ``health()`` takes global position OK from
        SYS_STATUS's GPS bit (present and healthy), home OK from any HOME_POSITION, armable
        from the PREARM_CHECK bit: until the estimator is ready the GPS bit is unhealthy
        ("estimator not ready"), so "global position and home OK" is never shown while arming
        would be refused for it (PX4 files its GNSS arming checks under the GPS component).
        """
        S = MAV
        out: dict[int, str] = {}
        if not self.estimator_ready(now):
            out[S.MAV_SYS_STATUS_SENSOR_GPS] = "estimator not ready"
        elif not self.gps_fix(now):
            out[S.MAV_SYS_STATUS_SENSOR_GPS] = "no GPS fix"
        if not self._position_valid:
            out[S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL] = "no valid position"
        if self.phys.motor_failed[self.i]:
            out[S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS] = "motor failure detected"
        frac = self.battery_fraction()
        if frac <= self.params["BAT_CRIT_THR"]:
            out[S.MAV_SYS_STATUS_SENSOR_BATTERY] = f"battery critically low ({frac * 100:.0f}%)"
        outside = self.fence is not None and not self.fence.empty and not self._inside_fence()
        if self.fence_breached or outside:
            out[S.MAV_SYS_STATUS_GEOFENCE] = "vehicle outside geofence"
        return out

    def prearm_failure(self, now: float, state: NavState | None = None) -> str | None:
        """Why arming would be refused now in ``state`` (default: the current mode), or None.

        The component checks come from :meth:`health_failures` (what SYS_STATUS reports), the
        rest are about the mode and the links; the same answer is SYS_STATUS's PREARM_CHECK.
        """
        S = MAV
        state = self.user_mode if state is None else state
        failing = self.health_failures(now)
        if not self.estimator_ready(now):
            return failing[S.MAV_SYS_STATUS_SENSOR_GPS]
        if self.phys.crashed[self.i]:
            return "crash detected, reboot required"
        needs_pos = state not in (NavState.AUTO_LAND, NavState.DESCEND)
        if state == NavState.OFFBOARD and self.offboard_sp is not None:
            needs_pos = self.offboard_sp[0] == "traj"
        gps = failing.get(S.MAV_SYS_STATUS_SENSOR_GPS)
        if gps is not None and (needs_pos or self.params.int("COM_ARM_WO_GPS") == 0):
            return gps
        if not self.home_set and state in (NavState.AUTO_RTL, NavState.AUTO_MISSION):
            return "home position not set"
        for bit in (S.MAV_SYS_STATUS_SENSOR_BATTERY, S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS):
            if bit in failing:
                return failing[bit]
        if self.params.int("NAV_DLL_ACT") != 0 and self.gcs_lost:
            return "no connection to the ground station"
        if state in (NavState.AUTO_RTL, NavState.AUTO_LAND, NavState.DESCEND, NavState.TERMINATION):
            return f"not possible in {NAV_STATE_NAMES[state]} mode"
        reason = self.mode_can_run(state, now)
        if reason is not None:
            return f"{NAV_STATE_NAMES[state]} mode not available: {reason}"
        return failing.get(S.MAV_SYS_STATUS_GEOFENCE)

    def arm(self, now: float) -> bool:
        if self.armed:
            return True
        why = self.prearm_failure(now)
        if why is not None:
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, f"Arming denied: {why}")
            return False
        self.armed = True
        self.armed_t = now
        self.taken_off = False
        self.phys.reset_controller(self.i)
        self.nav.mode = None
        if self.params.int("COM_HOME_EN"):
            self.set_home()
        self.statustext(MAV.MAV_SEVERITY_INFO, "Armed by external command")
        return True

    def disarm(self, now: float, forced: bool = False, reason: str = "external command") -> bool:
        if not self.armed:
            return True
        landed = bool(self.phys.landed[self.i] or self.phys.pinned[self.i])
        if not landed and not forced:
            self.statustext(MAV.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return False
        self.armed = False
        self.taken_off = False
        self.failsafes = {}
        self._set_pump(0.0)
        self.actuators = [float("nan")] * 6
        self.phys.set_off(self.i)
        if self.user_mode in (
            NavState.AUTO_TAKEOFF,
            NavState.AUTO_LAND,
            NavState.AUTO_RTL,
            NavState.DESCEND,
            NavState.TERMINATION,
        ):
            self.user_mode = NavState.AUTO_LOITER
        self.nav.mode = None
        self.statustext(MAV.MAV_SEVERITY_INFO, f"Disarmed by {reason}")
        return True

    def _land_detector(self, now: float) -> None:
        """Land detector events: landing, takeoff (home set again), a crash."""
        landed = bool(self.phys.landed[self.i])
        if self.armed and landed != self._was_landed:
            if landed:
                self.statustext(MAV.MAV_SEVERITY_INFO, "Landing detected")
            else:
                self.statustext(MAV.MAV_SEVERITY_INFO, "Takeoff detected")
                self.taken_off = True
                if self.params.int("COM_HOME_EN"):
                    self.set_home()
        if landed and not self._was_landed:
            self._landed_since = now
        self._was_landed = landed
        if self.phys.crashed[self.i] and not self.crash_reported:
            self.crash_reported = True
            self.statustext(MAV.MAV_SEVERITY_EMERGENCY, "Crash detected, motors stopped")

    def _auto_disarm(self, now: float) -> None:
        if not self.armed:
            return
        landed = bool(self.phys.landed[self.i])
        if self.phys.crashed[self.i] and self.phys.pinned[self.i]:
            self.disarm(now, forced=True, reason="crash")
            return
        if self.taken_off:
            amid_mission = self.nav_state == NavState.AUTO_MISSION and not self.mission_finished
            t_land = self.params["COM_DISARM_LAND"]
            if landed and not amid_mission and t_land > 0 and now - self._landed_since >= t_land:
                self.disarm(now, reason="landing")
        else:
            t_pre = self.params["COM_DISARM_PRFLT"]
            if t_pre > 0 and now - self.armed_t >= t_pre and landed:
                self.disarm(now, reason="auto preflight disarming")

    # -- home ------------------------------------------------------------------------------------

    def set_home(self) -> None:
        self.home_enu = self.est_enu().copy()
        self.home_yaw = float(self.phys.att[self.i, 2])
        self.home_set = True
        self._send_home()

    def _send_home(self) -> None:
        msg = home_position(self, self.phys.t)
        if msg is not None and self.booted(self.phys.t):
            self.send(msg)
