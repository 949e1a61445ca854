"""Offboard setpoints of one simulated PX4: the three SET_* messages into physics setpoints.

Offboard (PX4): SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED,
BODY_OFFSET_NED; type-mask bits honoured per axis, ignored fields become NaN = not
controlled; FORCE_SET is not supported and its acceleration ignored), _GLOBAL_INT (GLOBAL_INT,
RELATIVE_ALT_INT, TERRAIN_ALT_INT ≡ relative) and SET_ATTITUDE_TARGET (quaternion FRD→NED,
body rates, thrust 0..1). Any setpoint refreshes the offboard signal; OFFBOARD can be entered
(and armed in) only while the last setpoint is younger than COM_OF_LOSS_T.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from gcs.control.frames import rotation_from_quat
from gcs.sim.px4 import MAV, NavState

_P_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

_F_FLU_FRD = np.diag([1.0, -1.0, -1.0])


class Offboard:
    """Offboard control of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    def _offboard(self, kind: str, data: Any, now: float) -> None:
        self.offboard_last = now
        self.offboard_sp = (kind, data)
        if self.nav_state == NavState.OFFBOARD:
            self._apply_offboard()

    def _apply_offboard(self) -> None:
        if self.offboard_sp is None or not self.armed:
            return
        kind, d = self.offboard_sp
        if kind == "traj":
            pos, vel, acc, yaw, yawrate = d
            self.phys.set_traj(self.i, pos, vel, acc, yaw, yawrate)
        else:
            rot, thrust, rates = d
            self.phys.set_attitude(self.i, rot, thrust, rates)

    def _sp_local(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        frame = int(m.coordinate_frame)
        if frame not in (
            MAV.MAV_FRAME_LOCAL_NED,
            MAV.MAV_FRAME_LOCAL_OFFSET_NED,
            MAV.MAV_FRAME_BODY_NED,
            MAV.MAV_FRAME_BODY_OFFSET_NED,
        ):
            return
        ned_p = _masked([m.x, m.y, m.z], tm, 0)
        ned_v = _masked([m.vx, m.vy, m.vz], tm, 3)
        ned_a = _masked([m.afx, m.afy, m.afz], tm, 6)
        if tm & MAV.POSITION_TARGET_TYPEMASK_FORCE_SET:
            ned_a = np.full(3, np.nan)
        yaw_ned = float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
        yawrate = (
            float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
        )
        if not (np.isfinite(ned_p).any() or np.isfinite(ned_v).any() or np.isfinite(ned_a).any()):
            return
        pos = _ned_to_enu(ned_p)
        vel = _ned_to_enu(ned_v)
        acc = _ned_to_enu(ned_a)
        psi = float(self.phys.att[self.i, 2])
        if frame in (MAV.MAV_FRAME_BODY_NED, MAV.MAV_FRAME_BODY_OFFSET_NED):
            # body x forward, y right: NED (f, r) → ENU via the heading
            vel = _body_to_enu(ned_v, psi)
            acc = _body_to_enu(ned_a, psi)
            if frame == MAV.MAV_FRAME_BODY_OFFSET_NED:
                pos = _body_to_enu(ned_p, psi)
        if frame in (MAV.MAV_FRAME_LOCAL_OFFSET_NED, MAV.MAV_FRAME_BODY_OFFSET_NED):
            pos = pos + self.est_enu()
        self._offboard("traj", (pos, vel, acc, _yaw_ned_to_enu(yaw_ned), -yawrate), now)

    def _sp_global(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        frame = int(m.coordinate_frame)
        if frame not in (
            MAV.MAV_FRAME_GLOBAL_INT,
            MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            MAV.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
            MAV.MAV_FRAME_GLOBAL,
            MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ):
            return
        pos = np.full(3, np.nan)
        if not tm & (MAV.POSITION_TARGET_TYPEMASK_X_IGNORE | MAV.POSITION_TARGET_TYPEMASK_Y_IGNORE):
            pos[0], pos[1] = self.enu_of_global(m.lat_int * 1e-7, m.lon_int * 1e-7)
        if not tm & MAV.POSITION_TARGET_TYPEMASK_Z_IGNORE:
            if frame in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL):
                pos[2] = float(m.alt) - self.origin_alt
            else:
                pos[2] = float(m.alt) + self.home_enu[2]
        vel = _ned_to_enu(_masked([m.vx, m.vy, m.vz], tm, 3))
        acc = _ned_to_enu(_masked([m.afx, m.afy, m.afz], tm, 6))
        if tm & MAV.POSITION_TARGET_TYPEMASK_FORCE_SET:
            acc = np.full(3, np.nan)
        if not (np.isfinite(pos).any() or np.isfinite(vel).any() or np.isfinite(acc).any()):
            return
        yaw_ned = float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE else float(m.yaw)
        yawrate = (
            float("nan") if tm & MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else float(m.yaw_rate)
        )
        self._offboard("traj", (pos, vel, acc, _yaw_ned_to_enu(yaw_ned), -yawrate), now)

    def _sp_attitude(self, m: Any, now: float) -> None:
        tm = int(m.type_mask)
        rot = None
        if not tm & MAV.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = np.asarray(m.q, dtype=float)
            if not np.all(np.isfinite(q)) or np.linalg.norm(q) < 1e-6:
                return
            rot = _P_ENU_NED @ rotation_from_quat(q) @ _F_FLU_FRD
        frd = [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate]
        rates = np.array(
            [float(frd[k]) if not tm & (1 << k) else np.nan for k in range(3)]
        ) * np.array([1.0, -1.0, -1.0])
        if rot is None and not np.isfinite(rates).any():
            return
        if tm & MAV.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            thrust = float(self.phys.thrust_norm[self.i])
        else:
            thrust = float(m.thrust)
            if not math.isfinite(thrust):
                return
        self._offboard("att", (rot, thrust, rates if np.isfinite(rates).any() else None), now)


def _masked(vals: list[float], mask: int, shift: int) -> np.ndarray:
    return np.array(
        [float(v) if not mask & (1 << (shift + k)) else np.nan for k, v in enumerate(vals)]
    )


def _ned_to_enu(v: np.ndarray) -> np.ndarray:
    return np.array([v[1], v[0], -v[2]])


def _body_to_enu(v: np.ndarray, psi: float) -> np.ndarray:
    """(forward, right, down) in the heading frame → ENU (NaN preserved per axis)."""
    f, r, d = v
    c, s = math.cos(psi), math.sin(psi)
    return np.array([f * c + r * s, f * s - r * c, -d])


def _yaw_ned_to_enu(y: float) -> float:
    if not math.isfinite(y):
        return float("nan")
    return (math.pi / 2 - y + math.pi) % (2 * math.pi) - math.pi
