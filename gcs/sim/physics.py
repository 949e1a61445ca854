"""Physics of the simulated fleet: PX4's control cascade driving :mod:`gcs.control.model`.

All vehicles are stepped together, numpy-vectorised over N (the per-call overhead, not N,
dominates below a few hundred vehicles). Each vehicle lives in its **own** local frame: ENU
metres about its EKF origin (its spawn point on the ground, z = 0 is the ground), exactly as
each PX4 has its own local NED origin. MAVLink NED is produced at the edge.

The control cascade (PX4's position, velocity, attitude and rate loops, and the mixer a
failed motor goes through) is :mod:`gcs.sim.cascade`; here are its inputs and the world.

Estimator. The controllers see ``p̂ = p + b + h₀ ẑ`` and ``v̂ = v + n_v``: ``b`` a seeded
Gauss–Markov bias per axis, ``b_k+1 = a b_k + σ √(1 − a²) w_k`` with ``a = e^(−Δt/τ)`` (σ_h, τ
horizontally; σ_v, τ_v vertically) standing for GNSS/baro error after EKF fusion (px4-wire.md:
altitude wanders ±0.5 m at rest), a share ρ of its variance common to the fleet (its driving
noise ``w = √(1−ρ) wᵢ + √ρ w_c``, so two vehicles' biases correlate by ρ: nearby GNSS
receivers share most of their error, and PX4 SITL instances draw the very same sensor noise
from an unseeded ``rand()``); ``h₀`` a constant height offset per vehicle, drawn once
from N(0, σ_h0²) (PX4's baro offset at boot: a 10 m take-off settles at 9.3–9.7 m); ``n_v`` a
small white noise. Attitude and rates are exact. Raw GPS adds white noise on top (see
:mod:`gcs.sim.telemetry`). The controllers track the estimate, so the truth is off the
setpoint by about −b: what the sprayed ground sees.

Linear drag. ``linear_drag`` k [1/s] adds ``a = −k (v − w)`` on every axis (SIH's
``D = −SIH_KDV·v`` per unit mass), applied after each model step as the exact decay of the
air-relative velocity, ``v − w ← (v − w) e^(−kΔt)``, with the position moved by half the
change times Δt (trapezoidal). The model's own drag is quadratic and small for this airframe;
:mod:`gcs.sim.profiles` says why the PX4 profile needs this one.

Ground. ``model.step`` has no ground; here a vehicle below z = 0 is put back on it. Touching
down faster than 3 m/s or more than 60° tilted is a crash (motors stop). On the ground, with
less thrust than weight, it is pinned: level, still, yaw kept. *Landed* is pinned for ≥ 1 s
(PX4's land detector, simplified). Armed and landed with no climb requested, the motors idle at
5 % thrust and the integrators are reset (PX4's takeoff state machine, without spool-up).

Consumables. ``model.step`` drains the tank only on/off at the model's flow; the simulator
needs a proportional pump and per-vehicle flow (SPR_FLOW_MAX), so it calls ``step`` with the pump
off and drains the tank and the pump's battery share itself. Mass follows the tank through
``VehicleParams.mass``.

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
from gcs.sim.cascade import Cascade, Gains

KIND_OFF = 0
"""Motors stopped (disarmed, terminated, crashed)."""
KIND_TRAJ = 1
"""Position / velocity / acceleration setpoints (NaN = not controlled)."""
KIND_ATT = 2
"""Attitude (rotation) and normalised thrust setpoints."""

CRASH_SPEED = 3.0  # m/s vertical at touchdown
CRASH_TILT = np.radians(60.0)
LANDED_TIME = 1.0  # s pinned before "landed"
HOVER_EST_TAU = 2.0  # s


@dataclass(frozen=True)
class NoiseConfig:
    """Estimator and sensor noise (σ in SI units); ``NoiseConfig.none()`` turns it all off."""

    pos_bias_h: float = 0.1  # m, horizontal estimate bias σ
    pos_bias_v: float = 0.2  # m, vertical (baro) bias σ
    bias_tau: float = 20.0  # s
    vel_sigma: float = 0.02  # m/s, white
    gps_sigma: float = 0.3  # m, raw GPS white noise on top of the bias
    bias_tau_v: float | None = None  # s, vertical bias correlation time (None: bias_tau)
    height_offset: float = 0.0  # m, σ of the constant per-vehicle height offset h₀
    bias_common: float = 0.0  # share ρ of the bias variance all vehicles have in common

    @staticmethod
    def none() -> NoiseConfig:
        return NoiseConfig(0.0, 0.0, 20.0, 0.0, 0.0)

    @property
    def taus(self) -> np.ndarray:
        """(3,) correlation times of the bias per ENU axis."""
        tv = self.bias_tau if self.bias_tau_v is None else self.bias_tau_v
        return np.array([self.bias_tau, self.bias_tau, tv], dtype=float)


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


class FleetPhysics(Cascade):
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
        linear_drag: float = 0.0,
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
        self.linear_drag = float(linear_drag)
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
        # its own stream, so the other draws are the same with or without it
        h0 = np.random.default_rng(np.random.SeedSequence([seed, 0x4E16])).standard_normal(n)
        self.height_offset = self.noise.height_offset * h0
        self._common_rng = np.random.default_rng(np.random.SeedSequence([seed, 0xC033]))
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
        if self.noise.height_offset:
            self.est_p[:, 2] += self.height_offset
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
        taus = nz.taus
        a = np.where(taus > 0, np.exp(-dt / np.where(taus > 0, taus, 1.0)), 0.0)
        sig = np.array([nz.pos_bias_h, nz.pos_bias_h, nz.pos_bias_v])
        w = self.rng.standard_normal((self.n, 3))
        if nz.bias_common > 0.0:
            rho = nz.bias_common
            w = np.sqrt(1.0 - rho) * w + np.sqrt(rho) * self._common_rng.standard_normal(3)
        self.bias = a * self.bias + sig * np.sqrt(1.0 - a * a) * w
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
        if self.linear_drag > 0.0:
            self._linear_drag(dt)
        self._consumables(dt)
        self._ground(dt, armed)
        self.accel = (self.v - v_before) / dt
        self._update_estimate()
        self.t += dt

    def _linear_drag(self, dt: float) -> None:
        """``v̇ = −k (v − w)`` over ``dt``, exactly, after the model's step (module docstring)."""
        x = self.state.x
        rel = x[:, 3:6] - self.wind()
        dv = rel * (np.exp(-self.linear_drag * dt) - 1.0)
        x[:, 3:6] += dv
        x[:, 0:3] += (0.5 * dt) * dv

    def _env(self) -> Environment:
        return Environment(self.wind(), self._zero3, self._zero_n)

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
