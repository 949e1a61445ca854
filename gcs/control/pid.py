"""Cascaded PID baseline, PX4-like: position P → velocity PID → attitude P → rate PID.

As implemented (per axis unless noted; PX4 ``MulticopterPositionControl`` and
``mc_att_control``/``mc_rate_control`` structure, world ENU, body FLU)::

    v_sp = ṗ_d + K_p (p_d − p)                          |v_sp − ṗ_d|_xy ≤ v_corr_max
    a_sp = p̈_d + K_v (v_sp − v) + K_i ∫(v_sp − v) − K_d v̇_f     (∫ clamped, v̇_f filtered)
    T, Θ_d = allocation(a_sp, ψ_d, m̂)                   same tilt/thrust limits as the SMC
    ω_sp   = −K_att ⊙ e_R,   e_R = ½ (R_dᵀR − RᵀR_d)^∨    (rotation error, no Euler singularity)
    α      = K_ω (ω_sp − ω) + K_ωi ∫(ω_sp − ω) − K_ωd ω̇_f
    Γ      = J α + ω × Jω

PX4 scales its rate-loop output to normalised torque through the mixer; multiplying the
angular-acceleration command by the nominal J is the same thing for this model. The mass m̂
is fed forward exactly as for the SMC (PX4 gets it from its hover-thrust estimator), so the
comparison isolates the control law.

Presets: :meth:`PIDGains.px4_default` (PX4 v1.14 position/attitude defaults, rate gains
rescaled for a 2 kg·m² airframe, no preview) and :meth:`PIDGains.tuned`, the fair baseline:
the best of a grid search with the same objective, rejection rule and extras (80 ms
feed-forward preview; the integrators are PID's own) as :meth:`SMCGains.tuned`
(``bench/tracking.py --tune`` re-runs both searches).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gcs.control.allocation import ThrustAttitude, acceleration_to_thrust_attitude
from gcs.control.frames import rotation_matrix
from gcs.control.model import VehicleParams
from gcs.control.smc import inertia_torque


@dataclass(frozen=True)
class PIDGains:
    """Gains per axis (x, y, z) or (roll, pitch, yaw)."""

    pos_p: tuple[float, float, float] = (0.95, 0.95, 1.0)
    vel_p: tuple[float, float, float] = (1.8, 1.8, 4.0)
    vel_i: tuple[float, float, float] = (0.4, 0.4, 2.0)
    vel_d: tuple[float, float, float] = (0.2, 0.2, 0.0)
    vel_i_max: float = 3.0  # m/s², integrator clamp
    vel_corr_max: float = 3.0  # m/s, horizontal velocity correction limit
    att_p: tuple[float, float, float] = (6.5, 6.5, 2.8)
    rate_p: tuple[float, float, float] = (18.0, 18.0, 10.0)
    rate_i: tuple[float, float, float] = (4.0, 4.0, 2.0)
    rate_d: tuple[float, float, float] = (0.3, 0.3, 0.0)
    rate_i_max: float = 5.0  # rad/s²
    d_filter_hz: float = 20.0
    preview: float = 0.0  # feed-forward p̈_d(t + preview) [s], as for the SMC
    ff_window: float = 0.0  # feed-forward = mean of p̈_d over this window around it [s]

    @staticmethod
    def px4_default() -> PIDGains:
        """PX4 v1.14 defaults (MPC_XY_P 0.95, MPC_XY_VEL_P_ACC 1.8, MC_ROLL_P 6.5, …)."""
        return PIDGains()

    @staticmethod
    def tuned() -> PIDGains:
        """The fair baseline: the same grid search, objective and additions (integrators are
        PID's own; the 80 ms feed-forward preview) as :meth:`SMCGains.tuned`."""
        return PIDGains(
            pos_p=(3.0, 3.0, 3.0),
            vel_p=(10.0, 10.0, 10.0),
            vel_i=(6.0, 6.0, 6.0),
            vel_d=(0.3, 0.3, 0.0),
            att_p=(12.0, 12.0, 6.0),
            rate_p=(30.0, 30.0, 15.0),
            rate_i=(7.5, 7.5, 3.75),
            rate_d=(0.4, 0.4, 0.0),
            preview=0.08,
        )

    @staticmethod
    def preset(name: str) -> PIDGains:
        """``"px4-default"`` or ``"tuned"``."""
        if name == "px4-default":
            return PIDGains.px4_default()
        if name == "tuned":
            return PIDGains.tuned()
        raise ValueError(f"unknown PID preset {name!r}; choose 'px4-default' or 'tuned'")


def _vee_rotation_error(r_d: np.ndarray, r: np.ndarray) -> np.ndarray:
    m = np.einsum("nji,njk->nik", r_d, r) - np.einsum("nji,njk->nik", r, r_d)
    return 0.5 * np.column_stack([m[:, 2, 1], m[:, 0, 2], m[:, 1, 0]])


@dataclass
class PIDController:
    """The cascade for N drones; integrators and derivative filters are its state."""

    params: VehicleParams
    gains: PIDGains = field(default_factory=PIDGains.tuned)
    mass_feedforward: bool = True
    n: int = 1
    _vel_int: np.ndarray | None = None
    _vel_prev: np.ndarray | None = None
    _acc_f: np.ndarray | None = None
    _rate_int: np.ndarray | None = None
    _omega_prev: np.ndarray | None = None
    _domega_f: np.ndarray | None = None
    _att_d: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        z = np.zeros((self.n, 3))
        self._vel_int, self._acc_f, self._rate_int, self._domega_f = (
            z.copy(),
            z.copy(),
            z.copy(),
            z.copy(),
        )
        self._vel_prev = None
        self._omega_prev = None

    def mass_estimate(self, tank_l: np.ndarray) -> np.ndarray:
        tank_l = np.asarray(tank_l, dtype=float)
        if self.mass_feedforward:
            return self.params.mass(tank_l)
        return np.full(tank_l.shape, self.params.full_mass)

    def _lowpass(self, dt: float) -> float:
        return 1.0 - np.exp(-2 * np.pi * self.gains.d_filter_hz * dt)

    def motion(
        self,
        p: np.ndarray,
        v: np.ndarray,
        p_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        yaw_d: np.ndarray,
        tank_l: np.ndarray,
        dt: float,
    ) -> ThrustAttitude:
        """Position and velocity loops → thrust [N] and Θ_d."""
        g = self.gains
        assert self._vel_int is not None and self._acc_f is not None
        corr = np.asarray(g.pos_p) * (p_d - p)
        h = np.hypot(corr[:, 0], corr[:, 1])
        corr[:, :2] *= np.minimum(1.0, g.vel_corr_max / np.maximum(h, 1e-9))[:, None]
        v_err = v_d + corr - v
        if self._vel_prev is not None:
            acc = (v - self._vel_prev) / dt
            self._acc_f = self._acc_f + self._lowpass(dt) * (acc - self._acc_f)
        self._vel_prev = v.copy()
        a_sp = a_d + np.asarray(g.vel_p) * v_err - np.asarray(g.vel_d) * self._acc_f
        cmd = acceleration_to_thrust_attitude(
            a_sp + self._vel_int, yaw_d, self.mass_estimate(tank_l), self.params
        )
        # Anti-windup: integrate only while the allocation is not saturated.
        grow = np.where(cmd.saturated[:, None], 0.0, np.asarray(g.vel_i) * v_err * dt)
        self._vel_int = np.clip(self._vel_int + grow, -g.vel_i_max, g.vel_i_max)
        self._att_d = cmd.att
        return cmd

    def attitude(
        self, att: np.ndarray, omega: np.ndarray, dt: float, att_d: np.ndarray | None = None
    ) -> np.ndarray:
        """Attitude P and rate PID toward Θ_d → torque [N·m] within the limits.

        Θ_d is the last :meth:`motion` output, or ``att_d`` (N, 3) when given — e.g. an
        attitude target received over MAVLink, which makes this the PX4-like autopilot's
        inner loop of a simulated vehicle.
        """
        if att_d is not None:
            self._att_d = np.asarray(att_d, dtype=float)
        if self._att_d is None:
            raise RuntimeError("call motion() before attitude(), or pass att_d")
        g = self.gains
        assert self._rate_int is not None and self._domega_f is not None
        e_r = _vee_rotation_error(rotation_matrix(self._att_d), rotation_matrix(att))
        omega_sp = -np.asarray(g.att_p) * e_r
        if self._omega_prev is not None:
            dw = (omega - self._omega_prev) / dt
            self._domega_f = self._domega_f + self._lowpass(dt) * (dw - self._domega_f)
        self._omega_prev = omega.copy()
        w_err = omega_sp - omega
        self._rate_int = np.clip(
            self._rate_int + np.asarray(g.rate_i) * w_err * dt, -g.rate_i_max, g.rate_i_max
        )
        alpha = (
            np.asarray(g.rate_p) * w_err + self._rate_int - np.asarray(g.rate_d) * self._domega_f
        )
        torque = inertia_torque(alpha, omega, np.asarray(self.params.inertia))
        tmax = np.asarray(self.params.max_torque)
        return np.clip(torque, -tmax, tmax)
