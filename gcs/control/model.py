"""The paper's multirotor model with spray-mass depletion, vectorised over N drones.

As implemented (frames and Euler convention in :mod:`gcs.control.frames`: ENU world, body FLU,
ZYX Euler, radians, gravity ``G = (0, 0, g)``)::

    ṗ = v
    v̇ = −G + R(Θ) e₃ T_a / m(t) + d_v,     d_v = F_drag / m(t)
    Θ̇ = W(Θ) ω
    ω̇ = J⁻¹(−ω × Jω) + J⁻¹ Γ_a + d_ω,     d_ω = J⁻¹ Γ_dist
    Ṫ_a = (T_c − T_a)/τ_m,   Γ̇_a = (Γ_c − Γ_a)/τ_m      (τ_m = 0: T_a = T_c, Γ_a = Γ_c)

``R(Θ) e₃ / m`` is the non-zero column of the paper's ``h``. ``T_c ∈ [0, T_max]`` and
``Γ_c ∈ [−Γ_max, Γ_max]`` are the commands after the actuator limits (the clip happens here, so
no controller can exceed them). The first-order actuator lag ``τ_m`` is *not* in the paper: a
30-inch rotor does not change thrust instantly, and a controller tuned on an instantaneous
actuator is flattered; it is unmodelled by both controllers. Tilt is limited by the controllers
(the airframe itself can tilt any way), ``VehicleParams.max_tilt`` is that limit.

Mass and consumables (not integrated by RK4: they change slowly and piecewise-linearly)::

    m(t) = m_dry + ρ_liquid · V_tank(t) + Δm(t)       (Δm: a sudden-mass-step disturbance)
    V̇_tank = −Q_pump  while the pump is on and the tank is not empty (then 0)
    Ė_batt = −P,  P = T_a^{3/2} / (FM·√(2 ρ_air A_disk)) + P_avionics + P_pump·[pump on]

An empty battery cuts the motors (T_a, Γ_a → 0): a state the simulator can show, not a model
of voltage sag. The drag force is quadratic in the air-relative velocity, per world axis::

    F_drag = −½ ρ_air (C_dA) ⊙ |v − w| ⊙ (v − w)

with ``w`` the wind. Integration is classic RK4 with a fixed step over the 16 continuous
states; wind, disturbance torque and the commands are held over a step (zero-order hold).

The step API is what the simulated vehicles (``gcs.sim``) and the closed-loop runner use::

    state = VehicleState.hover(params, positions, yaws)       # or VehicleState.create(...)
    state = step(state, thrust_cmd, torque_cmd, dt, params, env, pump_on)

``env`` (:class:`Environment`: wind, disturbance torque, mass step) comes from
:class:`gcs.control.disturbances.Disturbances`, or ``Environment.calm(n)``; a J error is a
plant built with :meth:`VehicleParams.with_inertia_error`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from gcs.control.frames import COS_THETA_MIN, wrap_pi

GRAVITY = 9.80665
"""Standard gravity [m/s²]; G = (0, 0, GRAVITY) in ENU so that v̇ = −G + …"""

AIR_DENSITY = 1.225

# Column layout of the packed continuous state x (N, 16).
P, V, ATT, OMEGA, THRUST, TORQUE = (
    slice(0, 3),
    slice(3, 6),
    slice(6, 9),
    slice(9, 12),
    slice(12, 13),
    slice(13, 16),
)
N_STATES = 16
_GYRO_A = [1, 0, 0]  # ω components multiplied in Euler's equations: (q r, p r, p q)
_GYRO_B = [2, 2, 1]


@dataclass(frozen=True)
class VehicleParams:
    """A HaoYing X9-class agricultural quad (≈ 20 kg dry, 10 L tank), SI units.

    Inertia: four ≈1.5 kg motor/prop/arm groups at 0.7 m in an X plus a ≈14 kg core. Thrust:
    ≈2.2 × the full take-off weight. Torques: differential thrust at 0.5 m lever (roll, pitch)
    and rotor drag (yaw). Battery: 14S 22 Ah ≈ 1.1 kWh.
    """

    dry_mass: float = 20.0  # kg, frame + battery + empty tank
    tank_capacity_l: float = 10.0  # L
    liquid_density: float = 1.0  # kg/L
    pump_flow_lpm: float = 3.3  # L/min while spraying
    inertia: tuple[float, float, float] = (2.0, 2.0, 3.5)  # kg·m², body principal axes
    max_thrust: float = 650.0  # N, collective
    max_torque: tuple[float, float, float] = (80.0, 80.0, 20.0)  # N·m
    max_tilt: float = float(np.radians(35.0))  # rad, enforced by the controllers
    motor_tau: float = 0.03  # s, first-order thrust/torque lag (0 = ideal actuator)
    drag_area: tuple[float, float, float] = (0.45, 0.45, 1.2)  # C_d·A per world axis [m²]
    battery_wh: float = 1100.0  # Wh
    disk_area: float = 1.8  # m², four 30-inch rotors
    figure_of_merit: float = 0.6
    avionics_w: float = 60.0
    pump_w: float = 80.0

    @property
    def full_mass(self) -> float:
        """Take-off mass with a full tank [kg]."""
        return self.dry_mass + self.tank_capacity_l * self.liquid_density

    @property
    def pump_flow_lps(self) -> float:
        return self.pump_flow_lpm / 60.0

    @cached_property
    def _drag_coef(self) -> np.ndarray:
        """−½ ρ C_dA per axis, so that F_drag = coef ⊙ |v_rel| ⊙ v_rel."""
        return -0.5 * AIR_DENSITY * np.asarray(self.drag_area, dtype=float)

    @cached_property
    def _inv_inertia(self) -> np.ndarray:
        return 1.0 / np.asarray(self.inertia, dtype=float)

    @cached_property
    def _gyro_coef(self) -> np.ndarray:
        jx, jy, jz = self.inertia
        return np.array([jy - jz, jz - jx, jx - jy], dtype=float)

    @cached_property
    def _torque_limit(self) -> np.ndarray:
        return np.asarray(self.max_torque, dtype=float)

    def mass(self, tank_l: np.ndarray) -> np.ndarray:
        """Mass [kg] for a tank level [L] (what the controller feeds forward)."""
        return self.dry_mass + self.liquid_density * np.asarray(tank_l, dtype=float)

    def with_inertia_error(self, error: tuple[float, float, float]) -> VehicleParams:
        """The true plant when the controller's J is off by ``error`` (fractions per axis)."""
        j = tuple(float(j) * (1.0 + float(e)) for j, e in zip(self.inertia, error, strict=True))
        return replace(self, inertia=j)


@dataclass(frozen=True)
class Environment:
    """What acts on the drones during one step (zero-order hold), one row per drone."""

    wind: np.ndarray  # (N, 3) m/s, ENU
    torque: np.ndarray  # (N, 3) N·m, body: Γ_dist (d_ω = J⁻¹ Γ_dist)
    mass_offset: np.ndarray  # (N,) kg, Δm(t), unknown to the controller

    @staticmethod
    def calm(n: int) -> Environment:
        return Environment(np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))


@dataclass
class VehicleState:
    """State of N drones. ``x`` packs the continuous states; the rest are consumables."""

    x: np.ndarray  # (N, 16): p, v, Θ, ω, T_a, Γ_a
    tank_l: np.ndarray  # (N,) litres left
    battery_wh: np.ndarray  # (N,) energy left
    t: float = 0.0
    thrust_cmd: np.ndarray = field(default_factory=lambda: np.zeros(0))  # last clipped command

    @property
    def n(self) -> int:
        return self.x.shape[0]

    @property
    def p(self) -> np.ndarray:
        return self.x[:, P]

    @property
    def v(self) -> np.ndarray:
        return self.x[:, V]

    @property
    def att(self) -> np.ndarray:
        return self.x[:, ATT]

    @property
    def omega(self) -> np.ndarray:
        return self.x[:, OMEGA]

    @property
    def thrust(self) -> np.ndarray:
        """Actual collective thrust T_a [N] (after the actuator lag)."""
        return self.x[:, 12]

    @property
    def torque(self) -> np.ndarray:
        return self.x[:, TORQUE]

    def copy(self) -> VehicleState:
        return VehicleState(
            self.x.copy(), self.tank_l.copy(), self.battery_wh.copy(), self.t, self.thrust_cmd
        )

    @staticmethod
    def create(
        params: VehicleParams,
        p: np.ndarray,
        v: np.ndarray | None = None,
        att: np.ndarray | None = None,
        omega: np.ndarray | None = None,
        tank_l: np.ndarray | float | None = None,
        battery_wh: np.ndarray | float | None = None,
        thrust: np.ndarray | None = None,
        t: float = 0.0,
    ) -> VehicleState:
        """N drones at ``p`` (N, 3); default: at rest, level, full tank, hover thrust."""
        p = np.atleast_2d(np.asarray(p, dtype=float))
        n = p.shape[0]
        x = np.zeros((n, N_STATES))
        x[:, P] = p
        if v is not None:
            x[:, V] = v
        if att is not None:
            x[:, ATT] = att
        if omega is not None:
            x[:, OMEGA] = omega
        tank = (
            np.full(n, params.tank_capacity_l)
            if tank_l is None
            else np.broadcast_to(np.asarray(tank_l, dtype=float), (n,)).copy()
        )
        batt = (
            np.full(n, params.battery_wh)
            if battery_wh is None
            else np.broadcast_to(np.asarray(battery_wh, dtype=float), (n,)).copy()
        )
        hover = params.mass(tank) * GRAVITY / (np.cos(x[:, 6]) * np.cos(x[:, 7]))
        x[:, 12] = hover if thrust is None else thrust
        return VehicleState(x, tank, batt, t, x[:, 12].copy())

    @staticmethod
    def hover(params: VehicleParams, p: np.ndarray, yaw: np.ndarray | float = 0.0) -> VehicleState:
        """N drones hovering level at ``p`` with heading ``yaw`` [rad, ENU]."""
        p = np.atleast_2d(np.asarray(p, dtype=float))
        att = np.zeros((p.shape[0], 3))
        att[:, 2] = yaw
        return VehicleState.create(params, p, att=att)


def mass(state: VehicleState, params: VehicleParams, env: Environment | None = None) -> np.ndarray:
    """True mass m(t) [kg] per drone, including the unknown step Δm."""
    m = params.mass(state.tank_l)
    return m if env is None else m + env.mass_offset


def clip_commands(
    thrust: np.ndarray, torque: np.ndarray, params: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """Actuator limits: T ∈ [0, T_max], |Γ_i| ≤ Γ_max,i."""
    tmax = params._torque_limit
    return np.clip(thrust, 0.0, params.max_thrust), np.clip(torque, -tmax, tmax)


def derivative(
    x: np.ndarray,
    thrust_cmd: np.ndarray,
    torque_cmd: np.ndarray,
    m: np.ndarray,
    params: VehicleParams,
    env: Environment,
) -> np.ndarray:
    """ẋ for the packed state (N, 16), commands already clipped, mass m (N,) held.

    Written for few large numpy operations (the per-call overhead dominates at N ≈ 5).
    """
    dx = np.empty_like(x)
    sf, st, sp = np.sin(x[:, 6:9]).T
    cf, ct, cp = np.cos(x[:, 6:9]).T
    inv_m = 1.0 / m
    a_t = x[:, 12] * inv_m
    vrel = x[:, V] - env.wind
    stcf = st * cf
    b3 = np.stack([cp * stcf + sp * sf, sp * stcf - cp * sf, ct * cf], axis=1)
    dx[:, V] = b3 * a_t[:, None] + params._drag_coef * np.abs(vrel) * vrel * inv_m[:, None]
    dx[:, 5] -= GRAVITY
    dx[:, P] = x[:, V]
    qr, rr = x[:, 10], x[:, 11]
    ctg = np.copysign(np.maximum(np.abs(ct), COS_THETA_MIN), ct)
    a = (qr * sf + rr * cf) / ctg
    dx[:, 6] = x[:, 9] + a * st
    dx[:, 7] = qr * cf - rr * sf
    dx[:, 8] = a
    # Euler's equations: J ω̇ = (J_y − J_z) q r, (J_z − J_x) p r, (J_x − J_y) p q + Γ.
    om = x[:, OMEGA]
    dx[:, OMEGA] = (
        params._gyro_coef * om[:, _GYRO_A] * om[:, _GYRO_B] + x[:, TORQUE] + env.torque
    ) * params._inv_inertia
    if params.motor_tau > 0.0:
        inv_tau = 1.0 / params.motor_tau
        dx[:, 12] = (thrust_cmd - x[:, 12]) * inv_tau
        dx[:, TORQUE] = (torque_cmd - x[:, TORQUE]) * inv_tau
    else:
        dx[:, 12:] = 0.0
    return dx


def gyroscopic(omega: np.ndarray, params: VehicleParams) -> np.ndarray:
    """ω × Jω (N, 3) for the diagonal J of ``params``."""
    return -params._gyro_coef * omega[:, _GYRO_A] * omega[:, _GYRO_B]


def rotor_power(thrust: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Electrical power [W] to hold thrust T (momentum theory with a figure of merit)."""
    ideal = np.maximum(thrust, 0.0) ** 1.5 / np.sqrt(2.0 * AIR_DENSITY * params.disk_area)
    return ideal / params.figure_of_merit + params.avionics_w


def step(
    state: VehicleState,
    thrust_cmd: np.ndarray,
    torque_cmd: np.ndarray,
    dt: float,
    params: VehicleParams,
    env: Environment,
    pump_on: np.ndarray | bool = False,
) -> VehicleState:
    """Advance N drones by ``dt`` (RK4); returns a new state, the input is not modified.

    ``thrust_cmd`` (N,) [N] and ``torque_cmd`` (N, 3) [N·m, body] are clipped to the actuator
    limits; drones with an empty battery get zero. ``pump_on`` (N,) drains the tank.
    """
    thrust_c, torque_c = clip_commands(thrust_cmd, torque_cmd, params)
    alive = state.battery_wh > 0.0
    if not np.all(alive):
        thrust_c = np.where(alive, thrust_c, 0.0)
        torque_c = np.where(alive[:, None], torque_c, 0.0)
    m = params.mass(state.tank_l) + env.mass_offset
    x = state.x
    if params.motor_tau <= 0.0:
        x = x.copy()
        x[:, 12] = thrust_c
        x[:, TORQUE] = torque_c
    k1 = derivative(x, thrust_c, torque_c, m, params, env)
    k2 = derivative(x + (0.5 * dt) * k1, thrust_c, torque_c, m, params, env)
    k3 = derivative(x + (0.5 * dt) * k2, thrust_c, torque_c, m, params, env)
    k4 = derivative(x + dt * k3, thrust_c, torque_c, m, params, env)
    x_new = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if np.abs(x_new[:, 6]).max() > np.pi or np.abs(x_new[:, 8]).max() > np.pi:
        x_new[:, 6] = wrap_pi(x_new[:, 6])
        x_new[:, 8] = wrap_pi(x_new[:, 8])
    if not np.all(alive):
        x_new[~alive, 12:] = 0.0

    pump = np.broadcast_to(np.asarray(pump_on, dtype=bool), (state.n,)) & (state.tank_l > 0.0)
    tank = np.maximum(state.tank_l - np.where(pump, params.pump_flow_lps * dt, 0.0), 0.0)
    power = rotor_power(x[:, 12], params) + np.where(pump, params.pump_w, 0.0)
    batt = np.maximum(state.battery_wh - power * dt / 3600.0, 0.0)
    return VehicleState(x_new, tank, batt, state.t + dt, thrust_c)
