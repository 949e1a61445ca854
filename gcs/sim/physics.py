"""Physics of the simulated fleet: PX4's control cascade driving :mod:`gcs.control.model`.

All vehicles are stepped together, numpy-vectorised over N (the per-call overhead, not N,
dominates below a few hundred vehicles). Each vehicle lives in its **own** local frame: ENU
metres about its EKF origin (its spawn point on the ground, z = 0 is the ground), exactly as
each PX4 has its own local NED origin. MAVLink NED is produced at the edge.

Control cascade as PX4's ``PositionControl`` / ``AttitudeControl`` / rate controller, in ENU
(physics and attitude/rate loops at 250 Hz by default, position/velocity loop at ≈ 100 Hz;
gains from the PX4 parameters MPC_*/MC_*, rate gains PX4's rescaled to this airframe's J)::

    v_sp = v_ff + K_p (p_sp − p̂)                    per axis; NaN p_sp: velocity control
    |v_sp,xy| ≤ v_max,xy;  −v_dn ≤ v_sp,z ≤ v_up
    a_sp = a_ff + K_v (v_sp − v̂) + ∫K_i(v_sp − v̂) − K_d v̂̇    NaN v_sp: acceleration only
    f = m̂ (a_sp + g ẑ);  f_z ∈ [T_min, T_max] first,
    then |f_xy| ≤ min(f_z tan θ_max, √(T_max² − f_z²))
    T = ‖f‖,  R_d = [b₁ b₂ b₃] with b₃ = f/T and heading ψ_sp        (PX4's bodyzToAttitude)
    ω_sp = −K_att ⊙ ½(R_dᵀR − RᵀR_d)^∨ + ω_ff,   |ω_sp| ≤ rate limits
    Γ = J (K_ω (ω_sp − ω) + ∫K_ωi(ω_sp − ω) − K_ωd ω̇) + ω × Jω

Anti-windup as PX4: the vertical integrator stops when the thrust saturates in the error's
direction; the horizontal one uses tracking anti-windup with gain 2/K_v. ``m̂`` is a hover-thrust
estimate: the true mass (tank level) through a 2 s first-order lag — PX4's hover-thrust
estimator, simplified. Attitude setpoints (SET_ATTITUDE_TARGET) bypass the first three lines
with ``T = thrust · T_max``.

Estimator. The controllers see ``p̂ = p + b`` and ``v̂ = v + n_v``: ``b`` a seeded Gauss–Markov
bias (σ_h, σ_v, τ) standing for GNSS/baro error after EKF fusion (px4-wire.md: altitude wanders
±0.5 m at rest), ``n_v`` a small white noise. Attitude and rates are exact. Raw GPS adds white
noise on top (see :mod:`gcs.sim.telemetry`).

Ground. ``model.step`` has no ground; here a vehicle below z = 0 is put back on it. Touching
down faster than 3 m/s or more than 60° tilted is a crash (motors stop). On the ground, with
less thrust than weight, it is pinned: level, still, yaw kept. *Landed* is pinned for ≥ 1 s
(PX4's land detector, simplified). Armed and landed with no climb requested, the motors idle at
5 % thrust and the integrators are reset (PX4's takeoff state machine, without spool-up).

Consumables. ``model.step`` drains the tank only on/off at the model's flow; the simulator
needs a proportional pump and per-vehicle flow (SPR_FLOW_MAX), so it calls ``step`` with the pump
off and drains the tank and the pump's battery share itself. Mass follows the tank through
``VehicleParams.mass``.

Motor failure. Nominally thrust and torques are limited independently (as the model does). For
a vehicle with a failed motor, the commands go through an X-quad mixer whose geometry is derived
from the model's limits (lever ``Γ_max,x / (T_max/2)``, yaw coefficient ``Γ_max,z / (T_max/2)``),
each motor clipped to ``[0, T_max/4]`` and the failed one forced to zero: the vehicle cannot
hold attitude and comes down, as a PX4 quad does.

Wind: the mean wind plus a seeded first-order Gauss–Markov turbulence per vehicle and axis.

Light mode (``mode="light"``, for 20–100+ vehicles): the same outer loops, but the attitude
follows ``R_d`` through a first-order lag of 0.1 s instead of the rotational dynamics, and the
translational dynamics (thrust along body z, quadratic drag, wind) are integrated by
semi-implicit Euler; run it at 50 Hz. ``gcs.control.model`` supplies mass and drag constants
but not the integration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.control.frames import euler_from_rotation, rotation_matrix
from gcs.control.model import (
    AIR_DENSITY,
    GRAVITY,
    Environment,
    VehicleParams,
    VehicleState,
    rotor_power,
    step,
)

KIND_OFF = 0
"""Motors stopped (disarmed, terminated, crashed)."""
KIND_TRAJ = 1
"""Position / velocity / acceleration setpoints (NaN = not controlled)."""
KIND_ATT = 2
"""Attitude (rotation) and normalised thrust setpoints."""

IDLE_THRUST_FRACTION = 0.05
CRASH_SPEED = 3.0  # m/s vertical at touchdown
CRASH_TILT = np.radians(60.0)
LANDED_TIME = 1.0  # s pinned before "landed"
HOVER_EST_TAU = 2.0  # s
D_FILTER_HZ = 20.0


@dataclass(frozen=True)
class NoiseConfig:
    """Estimator and sensor noise (σ in SI units); ``NoiseConfig.none()`` turns it all off."""

    pos_bias_h: float = 0.1  # m, horizontal estimate bias σ
    pos_bias_v: float = 0.2  # m, vertical (baro) bias σ
    bias_tau: float = 20.0  # s
    vel_sigma: float = 0.02  # m/s, white
    gps_sigma: float = 0.3  # m, raw GPS white noise on top of the bias

    @staticmethod
    def none() -> NoiseConfig:
        return NoiseConfig(0.0, 0.0, 20.0, 0.0, 0.0)


@dataclass(frozen=True)
class WindConfig:
    """Mean wind (speed, meteorological direction it blows *from*) and turbulence σ."""

    speed: float = 0.0  # m/s
    from_deg: float = 0.0  # deg clockwise from north (METAR convention)
    turbulence: float | None = None  # m/s σ per horizontal axis; None: 0.15 × speed
    turbulence_tau: float = 5.0  # s

    def mean_enu(self) -> np.ndarray:
        """The air's velocity in ENU (it blows *toward* from_deg + 180°)."""
        to = np.radians(self.from_deg + 180.0)
        return np.array([self.speed * np.sin(to), self.speed * np.cos(to), 0.0])

    @property
    def sigma(self) -> float:
        return 0.15 * self.speed if self.turbulence is None else float(self.turbulence)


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


class FleetPhysics:
    """N vehicles' dynamics, onboard controllers, estimator, ground, tank, battery, motors."""

    def __init__(
        self,
        n: int,
        params: VehicleParams,
        *,
        yaw: np.ndarray | float = 0.0,
        dt: float = 0.004,
        mode: str = "full",
        wind: WindConfig | None = None,
        noise: NoiseConfig | None = None,
        seed: int = 0,
    ) -> None:
        if mode not in ("full", "light"):
            raise ValueError(f"physics mode must be 'full' or 'light', not {mode!r}")
        self.n = n
        self.params = params
        self.dt = float(dt)
        self.mode = mode
        self.wind_cfg = wind or WindConfig()
        self.noise = noise or NoiseConfig()
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED]))
        att = np.zeros((n, 3))
        att[:, 2] = yaw
        self.state = VehicleState.create(
            params, np.zeros((n, 3)), att=att, thrust=np.zeros(n), tank_l=params.tank_capacity_l
        )
        self.t = 0.0
        self.gains = Gains.defaults(n, params)
        # setpoints (ENU)
        self.kind = np.zeros(n, dtype=np.int8)
        self.sp_pos = np.full((n, 3), np.nan)
        self.sp_vel = np.full((n, 3), np.nan)
        self.sp_acc = np.full((n, 3), np.nan)
        self.sp_yaw = np.full(n, np.nan)
        self.sp_yawrate = np.full(n, np.nan)
        self.sp_rot = np.tile(np.eye(3), (n, 1, 1))
        self.sp_rates = np.full((n, 3), np.nan)
        self.sp_thrust = np.zeros(n)
        self.sp_att_ignore = np.zeros(n, dtype=bool)
        self.ground_idle = np.zeros(n, dtype=bool)  # navigator asks to stay on the ground
        self.yaw_hold = np.asarray(att[:, 2], dtype=float).copy()
        # controller state
        self.vel_int = np.zeros((n, 3))
        self.rate_int = np.zeros((n, 3))
        self.acc_f = np.zeros((n, 3))
        self.domega_f = np.zeros((n, 3))
        self._v_prev = np.zeros((n, 3))
        self._omega_prev = np.zeros((n, 3))
        self.m_hat = params.mass(self.state.tank_l)
        # estimator
        self.bias = np.zeros((n, 3))
        self.vel_noise = np.zeros((n, 3))
        self.est_p = np.zeros((n, 3))
        self.est_v = np.zeros((n, 3))
        # environment
        self.turb = np.zeros((n, 3))
        self.wind_mean = np.tile(self.wind_cfg.mean_enu(), (n, 1))
        # ground and landing
        self.pinned = np.ones(n, dtype=bool)
        self.landed = np.ones(n, dtype=bool)
        self._pinned_time = np.full(n, LANDED_TIME)
        self.crashed = np.zeros(n, dtype=bool)
        # consumables and actuators
        self.pump = np.zeros(n)  # command 0..1
        self.flow_lps = np.full(n, params.pump_flow_lps)
        self.tank_capacity = np.full(n, params.tank_capacity_l)
        self.motor_failed = np.zeros(n, dtype=np.int8)  # 0 none, 1..4 failed motor
        # outputs for telemetry
        self.thrust_norm = np.zeros(n)
        self.rot_d = np.tile(np.eye(3), (n, 1, 1))
        self.accel = np.zeros((n, 3))  # world ENU, last step
        self.rot = np.tile(np.eye(3), (n, 1, 1))
        self._cmd_thrust = np.zeros(n)
        self._cmd_torque = np.zeros((n, 3))
        self._zero3 = np.zeros((n, 3))
        self._zero_n = np.zeros(n)
        self._nan3 = np.full((n, 3), np.nan)
        self.pos_every = max(1, round(0.01 / self.dt))
        self._pos_count = 0
        self._pos_thrust: np.ndarray | None = None
        self._pos_rot: np.ndarray | None = None
        self._hover_gain = 1.0 - np.exp(-self.dt / HOVER_EST_TAU)
        self._mixer, self._mixer_inv = self._build_mixer(params)
        self._light_att_tau = 0.1

    # -- views ------------------------------------------------------------------------------

    @property
    def p(self) -> np.ndarray:
        return self.state.x[:, 0:3]

    @property
    def v(self) -> np.ndarray:
        return self.state.x[:, 3:6]

    @property
    def att(self) -> np.ndarray:
        return self.state.x[:, 6:9]

    @property
    def omega(self) -> np.ndarray:
        return self.state.x[:, 9:12]

    def _update_estimate(self) -> None:
        self.est_p = self.p + self.bias
        self.est_v = self.v + self.vel_noise

    @property
    def tank_l(self) -> np.ndarray:
        return self.state.tank_l

    @property
    def battery_wh(self) -> np.ndarray:
        return self.state.battery_wh

    def mass(self) -> np.ndarray:
        return self.params.mass(self.state.tank_l)

    def wind(self) -> np.ndarray:
        return self.wind_mean + self.turb

    # -- commands from the autopilots ---------------------------------------------------------

    def set_off(self, i: int) -> None:
        self.kind[i] = KIND_OFF

    def set_traj(
        self,
        i: int,
        pos: np.ndarray | None = None,
        vel: np.ndarray | None = None,
        acc: np.ndarray | None = None,
        yaw: float = float("nan"),
        yawrate: float = float("nan"),
        idle: bool = False,
    ) -> None:
        """Trajectory setpoint for vehicle i (ENU; None or NaN entries are not controlled)."""
        self.kind[i] = KIND_TRAJ
        self.sp_pos[i] = np.nan if pos is None else pos
        self.sp_vel[i] = np.nan if vel is None else vel
        self.sp_acc[i] = np.nan if acc is None else acc
        self.sp_yaw[i] = yaw
        self.sp_yawrate[i] = yawrate
        self.ground_idle[i] = idle

    def set_attitude(
        self,
        i: int,
        rot: np.ndarray | None,
        thrust: float,
        rates: np.ndarray | None = None,
    ) -> None:
        """Attitude setpoint: body FLU → ENU rotation (None: rates only), thrust 0..1."""
        self.kind[i] = KIND_ATT
        self.sp_att_ignore[i] = rot is None
        if rot is not None:
            self.sp_rot[i] = rot
        self.sp_rates[i] = np.nan if rates is None else rates
        self.sp_thrust[i] = float(np.clip(thrust, 0.0, 1.0))
        self.ground_idle[i] = False

    def reset_controller(self, i: int) -> None:
        self.vel_int[i] = 0.0
        self.rate_int[i] = 0.0
        self.yaw_hold[i] = self.att[i, 2]

    # -- the step -----------------------------------------------------------------------------

    def update_noise(self, dt: float) -> None:
        """Advance the estimator bias and velocity noise (called at the navigation rate)."""
        nz = self.noise
        a = np.exp(-dt / nz.bias_tau) if nz.bias_tau > 0 else 0.0
        sig = np.array([nz.pos_bias_h, nz.pos_bias_h, nz.pos_bias_v])
        self.bias = a * self.bias + sig * np.sqrt(1.0 - a * a) * self.rng.standard_normal(
            (self.n, 3)
        )
        self.vel_noise = nz.vel_sigma * self.rng.standard_normal((self.n, 3))
        self._update_estimate()

    def _turbulence(self, dt: float) -> None:
        s = self.wind_cfg.sigma
        if s <= 0.0:
            return
        a = np.exp(-dt / self.wind_cfg.turbulence_tau)
        sig = np.array([s, s, 0.5 * s])
        self.turb = a * self.turb + sig * np.sqrt(1.0 - a * a) * self.rng.standard_normal(
            (self.n, 3)
        )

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
        self.vel_int[:, :2] = np.clip(self.vel_int[:, :2], -5.0, 5.0)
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

    def step(self, armed: np.ndarray) -> None:
        """Advance every vehicle by ``dt``; ``armed`` (N,) enables the motors.

        The position/velocity loop runs every ``pos_every`` steps (≈ 100 Hz, as PX4's runs at
        its local-position rate); the attitude and rate loops and the model every step.
        """
        dt = self.dt
        pp = self.params
        self._turbulence(dt)
        self.m_hat += self._hover_gain * (self.mass() - self.m_hat)
        rot = rotation_matrix(self.att)
        self.rot = rot
        active = armed & ~self.crashed & (self.kind != KIND_OFF)
        traj = active & (self.kind == KIND_TRAJ)
        if self._pos_count % self.pos_every == 0 or self._pos_thrust is None:
            self._pos_thrust, self._pos_rot = self._position_velocity_control(
                dt * self.pos_every, traj
            )
        self._pos_count += 1
        thrust, rot_d = self._pos_thrust, self._pos_rot
        rates_ff = self._nan3
        att_rows = active & (self.kind == KIND_ATT)
        if np.any(att_rows):
            thrust = np.where(att_rows, self.sp_thrust * pp.max_thrust, thrust)
            # attitude ignored: hold the current attitude as reference, rates feed forward
            sp_rot = np.where(self.sp_att_ignore[:, None, None], rot, self.sp_rot)
            rot_d = np.where(att_rows[:, None, None], sp_rot, rot_d)
            rates_ff = np.where(att_rows[:, None], self.sp_rates, rates_ff)
        thrust = np.where(active, thrust, 0.0)
        self.rot_d = rot_d
        self.thrust_norm = thrust / pp.max_thrust
        v_before = self.v.copy()
        if self.mode == "full":
            torque = self._attitude_control(rot_d, rates_ff, rot, dt)
            torque = np.where(active[:, None], torque, 0.0)
            if not np.all(active):
                self.rate_int[~active] = 0.0
            if np.any(self.motor_failed > 0):
                thrust, torque = self._mix_failed(thrust, torque)
            self._cmd_thrust, self._cmd_torque = thrust, torque
            new = step(self.state, thrust, torque, dt, pp, self._env(), pump_on=False)
        else:
            self._cmd_thrust, self._cmd_torque = thrust, self._zero3
            new = self._light_step(thrust, rot_d, dt)
        self.state = new
        self._consumables(dt)
        self._ground(dt, armed)
        self.accel = (self.v - v_before) / dt
        self._update_estimate()
        self.t += dt

    def _env(self) -> Environment:
        return Environment(self.wind(), self._zero3, self._zero_n)

    @property
    def motor_thrust(self) -> np.ndarray:
        """(N, 4) per-motor thrust [N] of the last command (for SERVO_OUTPUT_RAW)."""
        cmd = np.column_stack([self._cmd_thrust, self._cmd_torque])
        out = np.clip(cmd @ self._mixer_inv.T, 0.0, self.params.max_thrust / 4.0)
        rows = np.nonzero(self.motor_failed > 0)[0]
        if rows.size:
            out[rows, self.motor_failed[rows] - 1] = 0.0
        return out

    def _light_step(self, thrust: np.ndarray, rot_d: np.ndarray, dt: float) -> VehicleState:
        pp = self.params
        s = self.state
        x = s.x.copy()
        att_d = euler_from_rotation(rot_d)
        k = 1.0 - np.exp(-dt / self._light_att_tau)
        d_att = (att_d - x[:, 6:9] + np.pi) % (2 * np.pi) - np.pi
        x[:, 9:12] = d_att * (k / dt)  # body-rate stand-in for telemetry
        x[:, 6:9] = x[:, 6:9] + k * d_att
        b3 = rotation_matrix(x[:, 6:9])[:, :, 2]
        m = pp.mass(s.tank_l)
        vrel = x[:, 3:6] - self.wind()
        drag = -0.5 * AIR_DENSITY * np.asarray(pp.drag_area) * np.abs(vrel) * vrel
        alive = s.battery_wh > 0.0
        t_eff = np.where(alive, np.clip(thrust, 0.0, pp.max_thrust), 0.0)
        acc = b3 * (t_eff / m)[:, None] + drag / m[:, None]
        acc[:, 2] -= GRAVITY
        x[:, 3:6] += acc * dt
        x[:, 0:3] += x[:, 3:6] * dt
        x[:, 12] = t_eff
        power = rotor_power(t_eff, pp)
        batt = np.maximum(s.battery_wh - power * dt / 3600.0, 0.0)
        return VehicleState(x, s.tank_l.copy(), batt, s.t + dt, t_eff)

    def _consumables(self, dt: float) -> None:
        s = self.state
        flowing = (self.pump > 0.0) & (s.tank_l > 0.0)
        if np.any(flowing):
            s.tank_l[:] = np.maximum(
                s.tank_l - np.where(flowing, self.pump * self.flow_lps * dt, 0.0), 0.0
            )
            s.battery_wh[:] = np.maximum(
                s.battery_wh - np.where(flowing, self.pump * self.params.pump_w * dt / 3600.0, 0.0),
                0.0,
            )

    def _ground(self, dt: float, armed: np.ndarray) -> None:
        x = self.state.x
        below = x[:, 2] < 0.0
        if np.any(below):
            tilt = np.arccos(np.clip(np.cos(x[:, 6]) * np.cos(x[:, 7]), -1.0, 1.0))
            impact = below & ((x[:, 5] < -CRASH_SPEED) | (tilt > CRASH_TILT))
            self.crashed |= impact
            x[below, 2] = 0.0
            x[below, 5] = np.maximum(x[below, 5], 0.0)
        on_ground = x[:, 2] <= 1e-6
        b3z = np.cos(x[:, 6]) * np.cos(x[:, 7])
        lift = x[:, 12] * b3z / self.mass() - GRAVITY
        pinned = on_ground & ((lift <= 0.0) | self.crashed)
        if np.any(pinned):
            x[pinned, 3:6] = 0.0
            x[pinned, 6:8] = 0.0
            x[pinned, 9:12] = 0.0
            x[pinned, 13:16] = 0.0
        self.pinned = pinned
        self._pinned_time = np.where(pinned, self._pinned_time + dt, 0.0)
        self.landed = np.where(pinned, self._pinned_time >= LANDED_TIME, False)
        self.landed |= ~armed & pinned
