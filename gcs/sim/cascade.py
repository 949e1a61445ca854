"""PX4's control cascade for the simulated fleet: position and velocity, attitude, rates, mixer.

Mixed into :class:`gcs.sim.physics.FleetPhysics` (its state arrays, all vehicles at once).

As PX4's ``PositionControl`` / ``AttitudeControl`` / rate controller, in ENU (physics and
attitude/rate loops at 250 Hz by default, position/velocity loop at ≈ 100 Hz; gains from the
PX4 parameters MPC_*/MC_*, rate gains PX4's rescaled to this airframe's J)::

    v_sp = v_ff + K_p (p_sp − p̂)                    per axis; NaN p_sp: velocity control
    |v_sp,xy| ≤ v_max,xy;  −v_dn ≤ v_sp,z ≤ v_up
    a_sp = a_ff + K_v (v_sp − v̂) + ∫K_i(v_sp − v̂) − K_d v̂̇    NaN v_sp: acceleration only
    f = m̂ (a_sp + g ẑ);  f_z ∈ [T_min, T_max] first,
    then |f_xy| ≤ min(f_z tan θ_max, √(T_max² − f_z²))
    T = ‖f‖,  R_d = [b₁ b₂ b₃] with b₃ = f/T and heading ψ_sp        (PX4's bodyzToAttitude)
    ω_sp = −K_att ⊙ ½(R_dᵀR − RᵀR_d)^∨ + ω_ff,   |ω_sp| ≤ rate limits
    Γ = J (K_ω (ω_sp − ω) + ∫K_ωi(ω_sp − ω) − K_ωd ω̇) + ω × Jω

Anti-windup as PX4: the vertical integrator stops when the thrust saturates in the error's
direction; the horizontal one uses tracking anti-windup with gain 2/K_v, each component also
bounded by ``Gains.vel_int_max_xy`` (5 m/s² by default; PX4 has no such bound, and the PX4
profile's linear drag needs ≈ 5 m/s² of it at 5 m/s, so there it is g). ``m̂`` is a hover-thrust
estimate: the true mass (tank level) through a 2 s first-order lag — PX4's hover-thrust
estimator, simplified. Attitude setpoints (SET_ATTITUDE_TARGET) bypass the first three lines
with ``T = thrust · T_max``.

Motor failure. Nominally thrust and torques are limited independently (as the model does). For
a vehicle with a failed motor, the commands go through an X-quad mixer whose geometry is derived
from the model's limits (lever ``Γ_max,x / (T_max/2)``, yaw coefficient ``Γ_max,z / (T_max/2)``),
each motor clipped to ``[0, T_max/4]`` and the failed one forced to zero: the vehicle cannot
hold attitude and comes down, as a PX4 quad does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.control.model import GRAVITY, VehicleParams

IDLE_THRUST_FRACTION = 0.05
VEL_INT_MAX_XY = 5.0  # m/s²; PX4 bounds it only by its tracking anti-windup
D_FILTER_HZ = 20.0


@dataclass
class Gains:
    """Per-vehicle controller gains and limits (filled from PX4 parameters)."""

    pos_p: np.ndarray  # (N, 3)
    vel_p: np.ndarray
    vel_i: np.ndarray
    vel_d: np.ndarray
    vel_max_xy: np.ndarray  # (N,)
    vel_up: np.ndarray
    vel_dn: np.ndarray
    tilt_max: np.ndarray  # rad
    thr_min: np.ndarray  # fraction of T_max
    att_p: np.ndarray  # (N, 3)
    rate_max: np.ndarray  # (N, 3) rad/s
    vel_int_max_xy: np.ndarray  # (N,) m/s², bound of each horizontal integrator component

    @staticmethod
    def defaults(n: int, params: VehicleParams) -> Gains:
        def rep(v: tuple[float, float, float]) -> np.ndarray:
            return np.tile(np.asarray(v, dtype=float), (n, 1))

        return Gains(
            pos_p=rep((0.95, 0.95, 1.0)),
            vel_p=rep((1.8, 1.8, 4.0)),
            vel_i=rep((0.4, 0.4, 2.0)),
            vel_d=rep((0.2, 0.2, 0.0)),
            vel_max_xy=np.full(n, 12.0),
            vel_up=np.full(n, 3.0),
            vel_dn=np.full(n, 1.5),
            tilt_max=np.full(n, params.max_tilt),
            thr_min=np.full(n, 0.12),
            att_p=rep((6.5, 6.5, 2.8)),
            rate_max=rep(tuple(np.radians([220.0, 220.0, 200.0]))),
            vel_int_max_xy=np.full(n, VEL_INT_MAX_XY),
        )


RATE_P = np.array([18.0, 18.0, 10.0])

RATE_I = np.array([4.0, 4.0, 2.0])

RATE_D = np.array([0.3, 0.3, 0.0])

RATE_I_MAX = 5.0


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b for (N, 3) arrays (np.cross is ~10× slower at small N)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _heading_rotation(b3: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 3) thrust axis and ENU heading → (N, 3, 3) rotation [b₁ b₂ b₃] (Lee / PX4)."""
    cy, sy = np.cos(yaw), np.sin(yaw)
    # b₂ = b₃ × x_c with x_c = (cos ψ, sin ψ, 0)
    b2 = np.empty_like(b3)
    b2[:, 0] = -b3[:, 2] * sy
    b2[:, 1] = b3[:, 2] * cy
    b2[:, 2] = b3[:, 0] * sy - b3[:, 1] * cy
    n2 = np.sqrt(np.einsum("ij,ij->i", b2, b2))
    ok = n2 > 1e-6
    b2 /= np.where(ok, n2, 1.0)[:, None]
    if not np.all(ok):  # b₃ horizontal along the heading: fall back to world y
        b2[~ok] = (0.0, 1.0, 0.0)
    b1 = _cross(b2, b3)
    r = np.empty((b3.shape[0], 3, 3))
    r[:, :, 0] = b1
    r[:, :, 1] = b2
    r[:, :, 2] = b3
    return r


def _vee_error(r_d: np.ndarray, r: np.ndarray) -> np.ndarray:
    m = np.einsum("nji,njk->nik", r_d, r) - np.einsum("nji,njk->nik", r, r_d)
    return 0.5 * np.column_stack([m[:, 2, 1], m[:, 0, 2], m[:, 1, 0]])


class Cascade:
    """The onboard controllers of :class:`gcs.sim.physics.FleetPhysics` (mixed into it)."""

    def _position_velocity_control(
        self, dt: float, armed_traj: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """TRAJ rows → (thrust [N], R_d); rows not in TRAJ get garbage that is not used."""
        g = self.gains
        pp = self.params
        est_p, est_v = self.est_p, self.est_v
        has_pos = np.isfinite(self.sp_pos)
        has_vff = np.isfinite(self.sp_vel)
        vel_sp = np.where(has_vff, self.sp_vel, 0.0) + np.where(
            has_pos, g.pos_p * (np.where(has_pos, self.sp_pos, 0.0) - est_p), 0.0
        )
        has_vel = has_pos | has_vff
        vel_sp = np.where(has_vel, vel_sp, np.nan)
        h = np.hypot(vel_sp[:, 0], vel_sp[:, 1])
        scale = np.where(
            np.isfinite(h) & (h > g.vel_max_xy), g.vel_max_xy / np.maximum(h, 1e-9), 1.0
        )
        vel_sp[:, :2] *= scale[:, None]
        vel_sp[:, 2] = np.clip(vel_sp[:, 2], -g.vel_dn, g.vel_up)

        # filtered velocity derivative for the D term
        acc = (est_v - self._v_prev) / dt
        self._v_prev = est_v.copy()
        alpha = 1.0 - np.exp(-2 * np.pi * D_FILTER_HZ * dt)
        self.acc_f += alpha * (acc - self.acc_f)

        vel_err = np.where(has_vel, vel_sp - est_v, 0.0)
        a_sp = np.where(np.isfinite(self.sp_acc), self.sp_acc, 0.0) + np.where(
            has_vel, g.vel_p * vel_err + self.vel_int - g.vel_d * self.acc_f, 0.0
        )
        m = self.m_hat
        f = m[:, None] * a_sp
        f[:, 2] += m * GRAVITY
        t_max = pp.max_thrust
        t_min = g.thr_min * t_max
        fz = np.clip(f[:, 2], t_min, t_max)
        h_cap = np.minimum(fz * np.tan(g.tilt_max), np.sqrt(np.maximum(t_max**2 - fz**2, 0.0)))
        fh = f[:, :2]
        hn = np.hypot(fh[:, 0], fh[:, 1])
        hs = np.where(hn > h_cap, h_cap / np.maximum(hn, 1e-12), 1.0)
        force = np.column_stack([fh * hs[:, None], fz])
        thrust = np.linalg.norm(force, axis=1)
        b3 = force / np.maximum(thrust, 1e-9)[:, None]

        # anti-windup: vertical freeze on saturation, horizontal tracking
        sat_lo = (f[:, 2] <= t_min) & (vel_err[:, 2] < 0.0)
        sat_hi = (f[:, 2] >= t_max) & (vel_err[:, 2] > 0.0)
        ev = vel_err.copy()
        ev[sat_lo | sat_hi, 2] = 0.0
        produced = force[:, :2] / m[:, None]
        wanted = a_sp[:, :2]
        limited = np.where(
            (np.einsum("ij,ij->i", wanted, wanted) > np.einsum("ij,ij->i", produced, produced))[
                :, None
            ],
            produced,
            wanted,
        )
        ev[:, :2] -= (2.0 / np.maximum(g.vel_p[:, :2], 1e-6)) * (wanted - limited)
        grow = np.where(has_vel & armed_traj[:, None], g.vel_i * ev * dt, 0.0)
        self.vel_int = self.vel_int + grow
        lim = g.vel_int_max_xy[:, None]
        self.vel_int[:, :2] = np.clip(self.vel_int[:, :2], -lim, lim)
        self.vel_int[:, 2] = np.clip(self.vel_int[:, 2], -GRAVITY, GRAVITY)

        # heading: explicit yaw, else integrate the yaw rate, else hold
        yaw_given = np.isfinite(self.sp_yaw)
        rate_given = np.isfinite(self.sp_yawrate) & ~yaw_given
        self.yaw_hold = np.where(yaw_given, self.sp_yaw, self.yaw_hold)
        self.yaw_hold = np.where(
            rate_given,
            self.yaw_hold + np.where(rate_given, self.sp_yawrate, 0.0) * dt,
            self.yaw_hold,
        )
        self.yaw_hold = (self.yaw_hold + np.pi) % (2 * np.pi) - np.pi
        rot_d = _heading_rotation(b3, self.yaw_hold)

        # ground: idle unless a climb is asked for (PX4's takeoff handling)
        climb = (
            has_pos[:, 2] & (np.where(has_pos[:, 2], self.sp_pos[:, 2], 0.0) > est_p[:, 2] + 0.2)
        ) | (has_vff[:, 2] & (np.where(has_vff[:, 2], self.sp_vel[:, 2], 0.0) > 0.3))
        idle = self.landed & (self.ground_idle | ~climb)
        if np.any(idle):
            thrust = np.where(idle, IDLE_THRUST_FRACTION * t_max, thrust)
            level = _heading_rotation(np.tile([0.0, 0.0, 1.0], (self.n, 1)), self.att[:, 2])
            rot_d = np.where(idle[:, None, None], level, rot_d)
            self.vel_int[idle] = 0.0
            self.yaw_hold = np.where(idle & ~yaw_given, self.att[:, 2], self.yaw_hold)
        return thrust, rot_d

    def _attitude_control(
        self, rot_d: np.ndarray, rates_ff: np.ndarray, rot: np.ndarray, dt: float
    ) -> np.ndarray:
        g = self.gains
        omega = self.omega
        omega_sp = -g.att_p * _vee_error(rot_d, rot)
        omega_sp = np.where(np.isfinite(rates_ff), omega_sp + np.nan_to_num(rates_ff), omega_sp)
        omega_sp = np.clip(omega_sp, -g.rate_max, g.rate_max)
        dw = (omega - self._omega_prev) / dt
        self._omega_prev = omega.copy()
        alpha = 1.0 - np.exp(-2 * np.pi * D_FILTER_HZ * dt)
        self.domega_f += alpha * (dw - self.domega_f)
        err = omega_sp - omega
        self.rate_int = np.clip(self.rate_int + RATE_I * err * dt, -RATE_I_MAX, RATE_I_MAX)
        ang_acc = RATE_P * err + self.rate_int - RATE_D * self.domega_f
        j = np.asarray(self.params.inertia, dtype=float)
        return j * ang_acc + _cross(omega, j * omega)

    @staticmethod
    def _build_mixer(params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
        """X-quad allocation [T; Γx; Γy; Γz] = A · [T₁..T₄] from the model's limits."""
        half = params.max_thrust / 2.0
        d = params.max_torque[0] / half  # lever (per axis, X arms at 45°)
        c = params.max_torque[2] / half  # yaw moment per newton of thrust
        # PX4 quad-x: 1 front-right (CCW), 2 rear-left (CCW), 3 front-left (CW), 4 rear-right (CW)
        xs = np.array([d, -d, d, -d])
        ys = np.array([-d, d, d, -d])
        ks = np.array([-c, -c, c, c])
        a = np.vstack([np.ones(4), ys, -xs, ks])
        return a, np.linalg.inv(a)

    def _mix_failed(self, thrust: np.ndarray, torque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = np.nonzero(self.motor_failed > 0)[0]
        cmd = np.column_stack([thrust[rows], torque[rows]])
        motors = np.clip(cmd @ self._mixer_inv.T, 0.0, self.params.max_thrust / 4.0)
        motors[np.arange(rows.size), self.motor_failed[rows] - 1] = 0.0
        out = motors @ self._mixer.T
        thrust = thrust.copy()
        torque = torque.copy()
        thrust[rows] = out[:, 0]
        torque[rows] = out[:, 1:]
        return thrust, torque

    @property
    def motor_thrust(self) -> np.ndarray:
        """(N, 4) per-motor thrust [N] of the last command (for SERVO_OUTPUT_RAW)."""
        cmd = np.column_stack([self._cmd_thrust, self._cmd_torque])
        out = np.clip(cmd @ self._mixer_inv.T, 0.0, self.params.max_thrust / 4.0)
        rows = np.nonzero(self.motor_failed > 0)[0]
        if rows.size:
            out[rows, self.motor_failed[rows] - 1] = 0.0
        return out
