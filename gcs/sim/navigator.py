"""PX4's navigator and flight tasks, simplified: what each auto mode asks the controller for.

Every auto mode drives a **carrot**: a position/velocity/acceleration setpoint that moves toward
the mode's target with the mode's speed and acceleration limits, and is handed to the position
controller as feed-forward (PX4's jerk-limited trajectory generator, without the jerk limit)::

    d = target − p_c;   v_des = d̂ · min(v_max, √(v_end² + 2 a_max ‖d‖))   (xy and z separately)
    v_c ← v_c + clip(v_des − v_c, a_max dt);   p_c ← p_c + v_c dt;   a_c = Δv_c / dt

so it brakes to stop at a target (``v_end`` = 0) or passes a waypoint at the corner speed
``v_end = v_cruise · max(0, cos θ)`` (θ the turn angle to the next leg), cutting the corner inside
the acceptance radius as PX4 does.

Modes, with PX4's parameters:

- Hold (AUTO.LOITER): stop at the braking point ``p + v|v|/(2a)``, or fly to a DO_REPOSITION
  target at its speed (default MPC_XY_CRUISE) and hold there.
- Takeoff: climb at MPC_TKO_SPEED above the start point to the target altitude (NAV_TAKEOFF's
  AMSL altitude as given, else MIS_TAKEOFF_ALT above the current altitude; never below the
  current altitude, as PX4 v1.16, which has no minimum take-off altitude); done within
  NAV_MC_ALT_RAD of it, then Hold at the braking point — which is why a 10 m takeoff settles
  at ≈ 9.5 m (px4-wire.md: 9.3–9.7 m).
- Land: hold the entry point horizontally, descend at MPC_Z_V_AUTO_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, linear between (velocity control in z, as PX4).
- Descend (no position): level attitude, no horizontal control, the landing descent profile.
- Return (RTL_TYPE 0): climb to the return altitude (RTL_RETURN_ALT, lowered to the cone
  RTL_CONE_ANG near home but not below RTL_DESCEND_ALT; never below the current altitude), fly
  home at MPC_XY_CRUISE, descend to RTL_DESCEND_ALT, wait RTL_LAND_DELAY (−1: forever), land.
- Mission: items in order (:mod:`gcs.sim.mission_flight`).
- Position (POSCTL) from MANUAL_CONTROL: sticks → horizontal velocity (MPC_VEL_MANUAL) in the
  heading frame, throttle → climb rate, r → yaw rate; centred sticks brake and hold.

Heading: toward the target in missions, Return and repositions farther than 2 m (PX4's
MPC_YAW_MODE 0), an item's param4 if given, else kept; rate-limited by MPC_YAWRAUTO_MAX.

Simplifications: no jerk limit, no terrain (flat ground at each vehicle's origin), no rally
points in Return, no VTOL items, takeoff and land ignore their latitude/longitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from gcs.sim.mission_flight import MissionFlight
from gcs.sim.px4 import MAV, NavState

if TYPE_CHECKING:
    from gcs.sim.autopilot import Autopilot


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass
class Carrot:
    """The moving setpoint of the auto modes (ENU)."""

    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    a: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def reset(self, p: np.ndarray, v: np.ndarray | None = None) -> None:
        self.p = np.array(p, dtype=float)
        self.v = np.zeros(3) if v is None else np.array(v, dtype=float)
        self.a = np.zeros(3)

    def track(
        self,
        target: np.ndarray,
        v_xy: float,
        v_up: float,
        v_dn: float,
        a_xy: float,
        a_z: float,
        dt: float,
        v_end_xy: float = 0.0,
    ) -> None:
        v_old = self.v.copy()
        # horizontal
        d = target[:2] - self.p[:2]
        dist = float(np.hypot(d[0], d[1]))
        if dist > 1e-9:
            speed = min(v_xy, math.sqrt(v_end_xy * v_end_xy + 2.0 * a_xy * dist))
            v_des = d / dist * speed
        else:
            v_des = np.zeros(2)
        dv = v_des - self.v[:2]
        n = float(np.hypot(dv[0], dv[1]))
        lim = a_xy * dt
        if n > lim:
            dv *= lim / n
        self.v[:2] += dv
        stepv = self.v[:2] * dt
        if float(np.hypot(stepv[0], stepv[1])) >= dist:
            self.p[:2] = target[:2]
            if v_end_xy <= 0.0:
                self.v[:2] = 0.0
        else:
            self.p[:2] += stepv
        # vertical
        dz = float(target[2] - self.p[2])
        vmax = v_up if dz > 0 else v_dn
        vz_des = math.copysign(min(vmax, math.sqrt(2.0 * a_z * abs(dz))), dz) if dz else 0.0
        dvz = float(np.clip(vz_des - self.v[2], -a_z * dt, a_z * dt))
        self.v[2] += dvz
        if abs(self.v[2] * dt) >= abs(dz):
            self.p[2] = target[2]
            self.v[2] = 0.0
        else:
            self.p[2] += self.v[2] * dt
        self.a = (self.v - v_old) / dt


class Navigator(MissionFlight):
    """Per-vehicle auto-mode logic; writes trajectory setpoints into the fleet physics."""

    def __init__(self, ap: Autopilot) -> None:
        self.ap = ap
        self.carrot = Carrot()
        self.mode: NavState | None = None
        self.phase = ""
        self.target = np.zeros(3)
        self.speed: float | None = None  # DO_CHANGE_SPEED / reposition override
        self.yaw_sp = float("nan")
        self.phase_t = 0.0
        self.reposition: np.ndarray | None = None
        self.reposition_speed: float | None = None
        self.reposition_yaw = float("nan")
        self.takeoff_alt: float | None = None
        # mission execution
        self.item_seq = -1
        self.item_reached = False
        self.hold_until: float | None = None
        self.jumps: dict[int, int] = {}
        self.need_takeoff = False
        self.finished = False

    # -- helpers -------------------------------------------------------------------------------

    @property
    def _est_p(self) -> np.ndarray:
        return self.ap.phys.est_p[self.ap.i]

    @property
    def _est_v(self) -> np.ndarray:
        return self.ap.phys.est_v[self.ap.i]

    def _yaw(self) -> float:
        return float(self.ap.phys.att[self.ap.i, 2])

    def _p(self, name: str) -> float:
        return self.ap.params.get(name)

    def cruise(self) -> float:
        v = self.speed if self.speed is not None else self._p("MPC_XY_CRUISE")
        return max(0.1, min(v, self._p("MPC_XY_VEL_MAX")))

    def braking_point(self) -> np.ndarray:
        p, v = self._est_p.copy(), self._est_v
        a_xy = max(self._p("MPC_ACC_HOR"), 0.1)
        p[:2] += v[:2] * np.hypot(v[0], v[1]) / (2.0 * a_xy)
        a_z = max(self._p("MPC_ACC_UP_MAX") if v[2] > 0 else self._p("MPC_ACC_DOWN_MAX"), 0.1)
        p[2] += v[2] * abs(v[2]) / (2.0 * a_z)
        return p

    def _track(
        self,
        target: np.ndarray,
        v_xy: float,
        dt: float,
        v_end: float = 0.0,
        v_up: float | None = None,
        v_dn: float | None = None,
    ) -> None:
        self.carrot.track(
            target,
            v_xy,
            self._p("MPC_Z_V_AUTO_UP") if v_up is None else v_up,
            self._p("MPC_Z_V_AUTO_DN") if v_dn is None else v_dn,
            max(self._p("MPC_ACC_HOR"), 0.1),
            max(min(self._p("MPC_ACC_UP_MAX"), self._p("MPC_ACC_DOWN_MAX")), 0.1),
            dt,
            v_end,
        )

    def _face(self, target: np.ndarray, dt: float, fixed_yaw: float = float("nan")) -> None:
        if math.isfinite(fixed_yaw):
            desired = fixed_yaw
        else:
            d = target[:2] - self._est_p[:2]
            if float(np.hypot(d[0], d[1])) > 2.0:
                desired = math.atan2(d[1], d[0])
            else:
                desired = self.yaw_sp if math.isfinite(self.yaw_sp) else self._yaw()
        cur = self.yaw_sp if math.isfinite(self.yaw_sp) else self._yaw()
        lim = math.radians(max(self._p("MPC_YAWRAUTO_MAX"), 1.0)) * dt
        self.yaw_sp = wrap(cur + float(np.clip(wrap(desired - cur), -lim, lim)))

    def _emit(
        self, idle: bool = False, z_velocity: float | None = None, level: bool = False
    ) -> None:
        c = self.carrot
        if level:  # Descend: no horizontal position or velocity control
            self.ap.phys.set_traj(
                self.ap.i,
                pos=np.array([np.nan, np.nan, np.nan]),
                vel=np.array([np.nan, np.nan, z_velocity or 0.0]),
                acc=np.array([0.0, 0.0, np.nan]),
                yaw=self.yaw_sp,
                idle=idle,
            )
            return
        pos = c.p.copy()
        vel = c.v.copy()
        acc = c.a.copy()
        if z_velocity is not None:
            pos[2] = np.nan
            vel[2] = z_velocity
            acc[2] = np.nan
        self.ap.phys.set_traj(self.ap.i, pos=pos, vel=vel, acc=acc, yaw=self.yaw_sp, idle=idle)

    def landing_speed(self) -> float:
        h = float(self._est_p[2])
        hi, lo = self._p("MPC_LAND_ALT1"), self._p("MPC_LAND_ALT2")
        fast, slow = self._p("MPC_Z_V_AUTO_DN"), self._p("MPC_LAND_SPEED")
        if h >= hi:
            return fast
        if h <= lo or hi <= lo:
            return slow
        return slow + (fast - slow) * (h - lo) / (hi - lo)

    # -- mode entry ----------------------------------------------------------------------------

    def enter(self, mode: NavState, now: float) -> None:
        self.mode = mode
        self.phase_t = now
        self.carrot.reset(self._est_p, self._est_v)
        self.yaw_sp = self._yaw()
        if mode == NavState.AUTO_LOITER:
            self.phase = "hold"
            self.target = self.braking_point()
            if self.reposition is not None:
                self.target = self.reposition.copy()
                self.phase = "reposition"
        elif mode == NavState.AUTO_TAKEOFF:
            self.phase = "climb"
            self.target = np.array([*self._est_p[:2], self._takeoff_altitude()])
        elif mode in (NavState.AUTO_LAND, NavState.DESCEND):
            self.phase = "land"
            self.target = self.braking_point()
        elif mode == NavState.AUTO_RTL:
            self._enter_rtl()
        elif mode == NavState.AUTO_MISSION:
            self._enter_mission(now)
        elif mode == NavState.POSCTL:
            self.phase = "manual"
            self.target = self.braking_point()

    def _default_takeoff(self) -> float:
        """The take-off a mission started on the ground inserts: MIS_TAKEOFF_ALT above home."""
        return self.ap.home_enu[2] + self._p("MIS_TAKEOFF_ALT")

    def _takeoff_altitude(self) -> float:
        """PX4 v1.16's Takeoff::set_takeoff_position: the commanded altitude as given, else
        MIS_TAKEOFF_ALT above the current altitude; never below the current altitude."""
        here = float(self._est_p[2])
        alt = self.takeoff_alt
        if alt is None:
            default = self._p("MIS_TAKEOFF_ALT")
            alt = here + default
            self.ap.statustext(
                MAV.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {default:.1f} m"
            )
        if alt < here:
            alt = here
            self.ap.statustext(MAV.MAV_SEVERITY_CRITICAL, "Already higher than takeoff altitude")
        return alt

    # -- per tick ------------------------------------------------------------------------------

    def update(self, mode: NavState, now: float, dt: float) -> None:
        """One navigation tick in ``mode`` (not called for OFFBOARD or with motors off)."""
        if mode != self.mode:
            self.enter(mode, now)
        landed = bool(self.ap.phys.landed[self.ap.i])
        if mode == NavState.AUTO_LOITER:
            if landed:
                self._ground_idle()
                return
            v = self.cruise()
            if self.phase == "reposition" and self.reposition_speed:
                v = max(0.1, min(self.reposition_speed, self._p("MPC_XY_VEL_MAX")))
            self._face(
                self.target, dt, self.reposition_yaw if self.phase == "reposition" else float("nan")
            )
            self._track(self.target, v, dt)
            self._emit()
        elif mode == NavState.AUTO_TAKEOFF:
            self._track(self.target, self.cruise(), dt, v_up=self._p("MPC_TKO_SPEED"))
            self._emit()
            if self._est_p[2] >= self.target[2] - self._p("NAV_MC_ALT_RAD"):
                self.ap.on_takeoff_done()
        elif mode in (NavState.AUTO_LAND, NavState.DESCEND):
            self._land(dt, level=mode == NavState.DESCEND or not self.ap.position_valid)
        elif mode == NavState.AUTO_RTL:
            self._rtl(now, dt, landed)
        elif mode == NavState.AUTO_MISSION:
            self._mission(now, dt, landed)
        elif mode == NavState.POSCTL:
            self._manual(dt, landed)

    def _ground_idle(self) -> None:
        self.carrot.reset(self._est_p)
        self.yaw_sp = self._yaw()
        self._emit(idle=True)

    def _land(self, dt: float, level: bool = False) -> None:
        if bool(self.ap.phys.landed[self.ap.i]):
            self._ground_idle()
            return
        speed = self.landing_speed()
        if level:
            self._emit(z_velocity=-speed, level=True)
            return
        tgt = np.array([self.target[0], self.target[1], self._est_p[2]])
        self._track(tgt, self.cruise(), dt)
        self.carrot.p[2] = self._est_p[2]
        self._emit(z_velocity=-speed)

    # -- return --------------------------------------------------------------------------------

    def _enter_rtl(self) -> None:
        home = self.ap.home_enu
        p = self._est_p
        dist = float(np.hypot(*(p[:2] - home[:2])))
        ret = self._p("RTL_RETURN_ALT")
        cone = self._p("RTL_CONE_ANG")
        if 0.0 < cone < 90.0:
            ret = min(ret, max(self._p("RTL_DESCEND_ALT"), dist / math.tan(math.radians(cone))))
        self.rtl_alt = max(float(p[2]), home[2] + ret)
        self.phase = "climb" if p[2] < self.rtl_alt - 0.5 else "return"
        self.target = np.array([p[0], p[1], self.rtl_alt])

    def _rtl(self, now: float, dt: float, landed: bool) -> None:
        home = self.ap.home_enu
        if landed and self.phase != "land":
            self._ground_idle()
            return
        alt_rad = self._p("NAV_MC_ALT_RAD")
        if self.phase == "climb":
            self._track(self.target, self.cruise(), dt)
            self._emit()
            if self._est_p[2] >= self.rtl_alt - alt_rad:
                self.phase = "return"
        elif self.phase == "return":
            self.target = np.array([home[0], home[1], self.rtl_alt])
            self._face(self.target, dt)
            self._track(self.target, self.cruise(), dt)
            self._emit()
            if float(np.hypot(*(self._est_p[:2] - home[:2]))) < self._p("NAV_ACC_RAD"):
                self.phase = "descend"
                desc = home[2] + self._p("RTL_DESCEND_ALT")
                self.target = np.array([home[0], home[1], min(self.rtl_alt, desc)])
        elif self.phase == "descend":
            self._track(self.target, self.cruise(), dt)
            self._emit()
            if abs(self._est_p[2] - self.target[2]) < alt_rad:
                self.phase = "loiter"
                self.phase_t = now
        elif self.phase == "loiter":
            self._track(self.target, self.cruise(), dt)
            self._emit()
            delay = self._p("RTL_LAND_DELAY")
            if delay >= 0.0 and now - self.phase_t >= delay:
                self.phase = "land"
                self.ap.statustext(MAV.MAV_SEVERITY_INFO, "RTL: land at home")
        else:
            self.target = np.array([home[0], home[1], self._est_p[2]])
            self._land(dt)

    # -- position mode -------------------------------------------------------------------------

    def _manual(self, dt: float, landed: bool) -> None:
        mc = self.ap.manual
        x, y, z, r = mc if mc is not None else (0.0, 0.0, 0.5, 0.0)
        if landed and z <= 0.6:
            self._ground_idle()
            return
        vmax = self._p("MPC_VEL_MANUAL")
        yaw = self.yaw_sp if math.isfinite(self.yaw_sp) else self._yaw()
        fwd, right = x * vmax, y * vmax
        ve = fwd * math.cos(yaw) + right * math.sin(yaw)
        vn = fwd * math.sin(yaw) - right * math.cos(yaw)
        dz = (z - 0.5) * 2.0
        vz = dz * (self._p("MPC_Z_VEL_MAX_UP") if dz > 0 else self._p("MPC_Z_VEL_MAX_DN"))
        if abs(dz) < 0.1:
            vz = 0.0
        self.yaw_sp = wrap(yaw + r * math.radians(self._p("MPC_MAN_Y_MAX")) * dt)
        if abs(x) < 0.05 and abs(y) < 0.05 and vz == 0.0:
            self._track(self.target, vmax, dt)
        else:
            a = max(self._p("MPC_ACC_HOR_MAX"), 0.1)
            dv = np.array([ve, vn, vz]) - self.carrot.v
            dv[:2] = np.clip(dv[:2], -a * dt, a * dt)
            self.carrot.v = self.carrot.v + dv
            self.carrot.p = self.carrot.p + self.carrot.v * dt
            self.carrot.a = dv / dt
            self.target = self.carrot.p + np.append(
                self.carrot.v[:2] * np.hypot(*self.carrot.v[:2]) / (2 * a), 0.0
            )
        self._emit()
