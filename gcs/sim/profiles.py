"""Fidelity profiles of the simulated fleet: ``default`` (kind, fast tests) and ``px4``.

``FleetConfig(profile="px4")`` / ``gcs sim --profile px4`` makes gcs.sim err the way PX4 v1.16
SITL (SIH quadrotor, airframe 10040) does when the service flies it, so that a figure measured
on the simulator (cross-track, height spread, missed and over-sprayed area) says what PX4
would give (issue 20: every figure within a factor 1.5). The default stays the kind one the
fast tests are written against.

What was measured (issue 20, bench/px4_vs_sim.py's raw tracks of the paper field, flown through
the service in trajectory control at 5 m/s and 3 m: PX4's true state ``HIL_STATE_QUATERNION``
against the plan at the same mission time, the plan's straight lanes being the samples with
no planned acceleration within ±3 s, its turns the rest; the last column is this profile
flown offline, see below)::

                                     PX4 SITL        default          px4 profile
    straight lanes, cross-track σ    0.53 m          0.11 m           0.58 m
      within a lane / of lane means  0.46 / 0.28 m   0.05 / 0.09 m    0.40 / 0.46 m
      1/e correlation time           2.9 s           2.5 s            2.9 s
      correlation between vehicles   0.58            −0.1             0.6
    along-track, straight / turns    +0.30 / −0.37 m +0.02 / −0.03 m  +0.32 / −0.45 m
      regression on the plan's a_lon −0.39 s²        −0.07 s²         −0.43 s²
    height σ (pump on)               0.49 m          0.19 m           0.49 m
      per-vehicle means, σ           0.18 m          0.05 m           0.09 m (5 draws)
      within a vehicle, σ            0.46 m          0.18 m           0.48 m
      1/e correlation time           4.6 s           4.3 s            2.3 s
      correlation between vehicles   0.44            0.02             0.54
    closest two vehicles             1.54 m          2.06 m           1.13 m

Two causes, each a parameter here:

- **Linear drag** ``linear_drag = SIH_KDV / SIH_MASS = 1.0 / 1.0 = 1 s⁻¹``. SIH's quad is
  1 kg with ``D = −1 N/(m/s)·v``: at 5 m/s, 5 m/s² of drag the plan's feed-forward does not
  contain, held by the velocity integrator alone (K_i = 0.4 s⁻¹). When the plan slows into a
  turn or reverses, the integrator lags the changed drag: the vehicle falls 2 m behind in
  every U-turn and runs ≈ 0.3 m ahead on the lanes. That is the along-track lag correlated with
  the plan's acceleration (−0.39 s² on PX4; with this drag −0.37 s², without it −0.08 s²). It
  needs PX4's tilt limit (``MPC_TILTMAX_AIR`` 45°, the airframe's 35° otherwise cuts the
  turns' 2 m/s² + 5 m/s² of drag) and an unbounded-in-practice horizontal integrator (g).
- **Estimator error** (EKF2 fusing SIH's noisy GNSS and baro): a Gauss–Markov position bias,
  σ_h = 0.55 m, τ = 3 s horizontally (the straight-lane wander, 0.53 m σ and 2.9 s, seen
  through the position loop), σ_v = 0.6 m, τ_v = 6 s vertically (the heights' 0.46 m within a
  vehicle: the vertical loop passes ≈ 0.8 of it), plus a constant height offset per vehicle of
  σ 0.18 m (the spread of the vehicles' mean heights, 0.18 m; px4-wire.md: a 10 m take-off
  settles at 9.3–9.7 m). The controllers track the estimate, so the truth is off by −b. A
  share ρ = 0.6 of the bias is common to the fleet: on PX4 the five vehicles' straight-lane
  errors correlate by 0.58 on average (0.32–0.98 a pair; heights 0.44), as every SITL
  instance draws its GNSS and baro noise from the same unseeded ``rand()`` sequence (and as
  nearby receivers share most of their GNSS error). With independent biases of the same σ the
  service's proximity guard (1 m) held the mission 8.8 s into the plan, two vehicles 0.99 m
  apart; with the common share it flies on there (the closest two still come 1.13 m apart
  over the flight, PX4's 1.54 m).

Flown offline through :class:`gcs.sim.physics.FleetPhysics` (full physics, seed 0) with the
plan's 20 Hz setpoints, the profile gives cross-track p50/p95/max 0.39/1.08/1.62 m, height σ
0.49 m, |Δh| p95 0.95 m, missed/over-sprayed 9.6/7.4 % against PX4's 0.41/1.21/1.79, 0.49,
0.99, 9.8/7.8 % (seed 1: 0.39/1.10/1.77, 8.9/7.2 %). What it does not reproduce: PX4's
estimate stays as far from the plan as its truth (the service's deviation p95 1.30 m, max
1.92 m), this estimate a little farther (1.47 / 2.67 m), so the service's proximity guard
sees more near the towers. Service-level figures: bench/RESULTS.md, ``px4_vs_sim.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from gcs.control.model import GRAVITY, VehicleParams
from gcs.sim.cascade import VEL_INT_MAX_XY
from gcs.sim.physics import NoiseConfig


@dataclass(frozen=True)
class Profile:
    """How a simulated vehicle errs: its estimator, extra drag and PX4 limits it flies with."""

    name: str
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    linear_drag: float = 0.0  # 1/s, per unit mass (SIH_KDV / SIH_MASS)
    max_tilt_deg: float | None = None  # MPC_TILTMAX_AIR; None: the airframe's
    vel_int_max_xy: float = VEL_INT_MAX_XY  # m/s²

    def vehicle(self, params: VehicleParams) -> VehicleParams:
        """The airframe with this profile's tilt limit."""
        if self.max_tilt_deg is None:
            return params
        return replace(params, max_tilt=math.radians(self.max_tilt_deg))


PX4_NOISE = NoiseConfig(
    pos_bias_h=0.55,
    pos_bias_v=0.6,
    bias_tau=3.0,
    bias_tau_v=6.0,
    height_offset=0.18,
    bias_common=0.6,
)
"""PX4 SITL's estimator error, as measured (module docstring)."""

PROFILES: dict[str, Profile] = {
    "default": Profile("default"),
    "px4": Profile(
        "px4", noise=PX4_NOISE, linear_drag=1.0, max_tilt_deg=45.0, vel_int_max_xy=GRAVITY
    ),
}


def profile(name: str) -> Profile:
    """The profile called ``name`` (ValueError naming the known ones otherwise)."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown sim profile {name!r}; known: {', '.join(PROFILES)}") from None
