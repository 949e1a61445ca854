"""Seeded, reproducible disturbances: wind, gusts, turbulence, torque, a mass step, J error.

Everything here is a function of time and the seed only — never of the vehicles' states — so
two controllers flown with the same :class:`DisturbanceConfig` and step meet *identical* air.

Wind at drone i, time t (ENU, m/s)::

    w_i(t) = w̄ + Σ_k g_k(t) n̂_k + u_i(t)

- ``w̄``: steady wind.
- Discrete **1 − cos gusts** (MIL-F-8785C shape), shared by the fleet:
  ``g_k(t) = ½ A_k (1 − cos(2π (t − t_k)/D_k))`` for ``t_k ≤ t ≤ t_k + D_k``; onsets ``t_k`` a
  Poisson process of rate λ, ``A_k ~ U(0.5, 1)·A``, ``D_k ~ U(D_min, D_max)``, direction
  ``n̂_k`` horizontal and uniform (or along ``gust_direction``).
- **Dryden-like turbulence** ``u_i``, independent per drone and per axis: a first-order
  Gauss–Markov process with the Dryden intensity σ and time constant ``τ = L/V`` (scale length
  over the nominal airspeed), discretised exactly:
  ``u ← a u + σ √(1 − a²) n``, ``a = e^{−dt/τ}``, ``n ~ N(0, 1)``. (The true Dryden filter
  for u is first order; for v, w it is second order — first order is a documented
  simplification.) Low-altitude defaults for h = 3 m: ``L_u = L_v ≈ 24 m``, ``L_w = 3 m``.
- Body **torque** disturbance ``Γ_dist`` (rotor-wash asymmetry, slosh): Gauss–Markov,
  σ_Γ per axis, τ_Γ. Enters as ``d_ω = J⁻¹ Γ_dist``.
- A **mass step** ``Δm`` at ``t_step``: the controller's tank model does not see it.
- An **inertia error**: the plant's J is the controller's J × (1 + error) (applied by the
  runner via :meth:`VehicleParams.with_inertia_error`).

The process advances by calling :meth:`Disturbances.sample` at successive times; the gust
schedule is drawn lazily, so memory stays bounded over any mission length.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.control.model import AIR_DENSITY, Environment, VehicleParams


@dataclass(frozen=True)
class DisturbanceConfig:
    """All disturbances of a run; the defaults are calm air and a perfect model."""

    wind_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, ENU
    gust_amplitude: float = 0.0  # m/s, peak of the largest 1−cos gust
    gust_rate_per_min: float = 3.0
    gust_duration: tuple[float, float] = (1.0, 4.0)  # s
    gust_direction: float | None = None  # rad ENU; None: uniform per gust
    turbulence_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s per ENU axis
    turbulence_length: tuple[float, float, float] = (24.0, 24.0, 3.0)  # m
    turbulence_airspeed: float = 5.0  # m/s, nominal V in τ = L/V
    torque_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N·m
    torque_tau: float = 0.3  # s
    mass_step_time: float | None = None  # s
    mass_step_kg: float = 0.0  # kg, added at mass_step_time (negative: a load dropped)
    inertia_error: tuple[float, float, float] = (0.0, 0.0, 0.0)  # fraction per axis
    seed: int = 0

    @staticmethod
    def field_conditions(seed: int = 0, scale: float = 1.0) -> DisturbanceConfig:
        """The bench's "realistic gusts": 3.4 m/s wind, 3 m/s 1−cos gusts, light turbulence.

        ≈ a 15-knot day at 3 m above the crop (MIL-F-8785C low-altitude "light"), a torque
        disturbance of ±2 N·m (1σ) and J off by +15 % / −10 % / +20 %.
        """
        return DisturbanceConfig(
            wind_mean=(3.0 * scale, 1.5 * scale, 0.0),
            gust_amplitude=3.0 * scale,
            turbulence_sigma=(1.0 * scale, 1.0 * scale, 0.5 * scale),
            torque_sigma=(2.0 * scale, 2.0 * scale, 0.5 * scale),
            inertia_error=(0.15, -0.10, 0.20),
            seed=seed,
        )


class Disturbances:
    """The disturbance process for N drones; :meth:`sample` must be called with t ascending."""

    def __init__(self, config: DisturbanceConfig, n: int) -> None:
        self.config = config
        self.n = n
        gust_ss, turb_ss, torque_ss = np.random.SeedSequence(config.seed).spawn(3)
        self._gust_rng = np.random.default_rng(gust_ss)
        self._turb_rng = np.random.default_rng(turb_ss)
        self._torque_rng = np.random.default_rng(torque_ss)
        self._t: float | None = None
        self._turb = np.zeros((n, 3))
        self._torque = np.zeros((n, 3))
        sig = np.asarray(config.turbulence_sigma, dtype=float)
        tsig = np.asarray(config.torque_sigma, dtype=float)
        self._has_turbulence = bool(np.any(sig > 0))
        self._has_torque = bool(np.any(tsig > 0))
        if self._has_turbulence:
            self._turb = self._turb_rng.standard_normal((n, 3)) * sig  # stationary start
        if self._has_torque:
            self._torque = self._torque_rng.standard_normal((n, 3)) * tsig
        self._coef_dt: float | None = None
        self._coef: tuple[np.ndarray, ...] = ()
        self._gusts: list[tuple[float, float, float, np.ndarray]] = []  # (t0, D, A, n̂)
        self._next_gust = self._draw_interval() if config.gust_amplitude > 0 else np.inf
        self._wind_mean = np.asarray(config.wind_mean, dtype=float)

    def _draw_interval(self) -> float:
        rate = self.config.gust_rate_per_min / 60.0
        return float(self._gust_rng.exponential(1.0 / rate)) if rate > 0 else np.inf

    def _schedule_until(self, t: float) -> None:
        cfg = self.config
        while self._next_gust <= t:
            d = float(self._gust_rng.uniform(*cfg.gust_duration))
            a = float(self._gust_rng.uniform(0.5, 1.0)) * cfg.gust_amplitude
            ang = (
                float(self._gust_rng.uniform(-np.pi, np.pi))
                if cfg.gust_direction is None
                else cfg.gust_direction
            )
            self._gusts.append((self._next_gust, d, a, np.array([np.cos(ang), np.sin(ang), 0.0])))
            self._next_gust += self._draw_interval()
        self._gusts = [g for g in self._gusts if g[0] + g[1] >= t]

    def gust(self, t: float) -> np.ndarray:
        """(3,) sum of the active 1−cos gusts at t (shared by all drones)."""
        if self._next_gust <= t or (self._gusts and self._gusts[0][0] + self._gusts[0][1] < t):
            self._schedule_until(t)
        w = np.zeros(3)
        for t0, d, a, nhat in self._gusts:
            if t0 <= t <= t0 + d:
                w += 0.5 * a * (1.0 - np.cos(2.0 * np.pi * (t - t0) / d)) * nhat
        return w

    def _markov_coefficients(self, dt: float) -> tuple[np.ndarray, ...]:
        """(a, σ√(1−a²)) of both Gauss–Markov processes for a step dt (cached per dt)."""
        if self._coef_dt != dt:
            cfg = self.config
            tau = np.asarray(cfg.turbulence_length, dtype=float) / max(cfg.turbulence_airspeed, 0.1)
            a = np.exp(-dt / tau)
            at = np.exp(-dt / cfg.torque_tau)
            self._coef = (
                a,
                np.asarray(cfg.turbulence_sigma, dtype=float) * np.sqrt(1.0 - a * a),
                at,
                np.asarray(cfg.torque_sigma, dtype=float) * np.sqrt(1.0 - at * at),
            )
            self._coef_dt = dt
        return self._coef

    def _advance_markov(self, dt: float) -> None:
        a, b, at, bt = self._markov_coefficients(dt)
        if self._has_turbulence:
            self._turb = a * self._turb + b * self._turb_rng.standard_normal((self.n, 3))
        if self._has_torque:
            self._torque = at * self._torque + bt * self._torque_rng.standard_normal((self.n, 3))

    def sample(self, t: float) -> Environment:
        """The environment at time t (advances the random processes from the last call)."""
        if self._t is not None:
            if t < self._t:
                raise ValueError("Disturbances.sample needs ascending times")
            if t > self._t:
                self._advance_markov(t - self._t)
        self._t = t
        wind = self._wind_mean + self.gust(t) + self._turb
        cfg = self.config
        dm = cfg.mass_step_kg if cfg.mass_step_time is not None and t >= cfg.mass_step_time else 0.0
        return Environment(wind=wind, torque=self._torque.copy(), mass_offset=np.full(self.n, dm))


def disturbance_bounds(
    config: DisturbanceConfig, params: VehicleParams, speed: float
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (D_v [m/s²], D_ω [rad/s²]) per axis that the SMC's robust terms should cover.

    D_v: the whole drag (neither controller feeds it forward) at the worst air-relative speed
    (spray speed + |mean| + gust + 3σ turbulence) on the lightest vehicle, plus, on z, a mass
    step's share of gravity. D_ω: 3σ of the torque disturbance over J, plus the J error times
    a nominal 10 rad/s² of commanded angular acceleration.
    """
    w_max = (
        np.abs(np.asarray(config.wind_mean))
        + config.gust_amplitude * np.array([1.0, 1.0, 0.0])
        + 3.0 * np.asarray(config.turbulence_sigma)
    )
    v_air = np.array([speed, speed, 0.0]) + w_max
    m_min = params.dry_mass + min(config.mass_step_kg, 0.0)
    d_v = 0.5 * AIR_DENSITY * np.asarray(params.drag_area) * v_air**2 / m_min
    m_nom = params.full_mass
    d_v[2] += abs(config.mass_step_kg) / max(m_nom + min(config.mass_step_kg, 0.0), 1.0) * 9.81
    j = np.asarray(params.inertia)
    d_w = 3.0 * np.asarray(config.torque_sigma) / j + np.abs(config.inertia_error) * 10.0
    return d_v, d_w
