"""The airframe's linear drag, identified in flight from its own telemetry, fed forward.

Why. An autopilot's position controller (PX4's ``PositionControl``) meets the plan's
acceleration feed-forward with thrust, but the drag of the speed it flies is left to its
velocity integrator. On a lane the integrator holds it; at every U-turn the drag reverses and
the integrator lags: PX4 SITL's SIH quad (``SIH_KDV / SIH_MASS`` = 1 s⁻¹, 5 m/s² at 5 m/s)
fell 2 m behind its plan in the turns (bench/px4_vs_sim.py). Feeding the drag forward with
the plan's velocity leaves the integrator only the wind's share, which is constant.

Model. Horizontally, a multirotor's thrust tilt balances its acceleration and its drag,
linear in the air-relative velocity (per unit mass, k [1/s])::

    f = g · b₃,xy / b₃,z − v̇_xy = k (v_xy − w_xy) = k v_xy + c,      c = −k w_xy

with b₃ the thrust axis (``frames.body_z`` of the reported attitude), v the reported ground
velocity, v̇ its finite difference over ``sample_period_s``. Samples are taken only in steady
flight (|v_xy| ≥ ``min_speed``, |v̇| ≤ ``max_accel``, tilt under 60°), where the attitude
tells the force and the rotor dynamics do not.

Fit, two ways, both least squares with exponential forgetting (time constant ``memory_s``:
the drag per unit mass rises as the tank empties) and a ridge of ``prior_weight`` toward the
prior ``k0``:

- *the wind apart* (k, c_x, c_y): needs the velocity to have spread about its mean,
  ``S = Σ|v|² − |Σv|²/n ≥ min_spread`` (the Schur complement of the normal equations on c):
  from one direction alone k and c cannot be told apart. Used once S is reached (the first
  U-turn); it holds in any steady wind.
- *the wind given* (k alone, on v − w with w the autopilot's wind estimate): identifiable from
  one direction, so from the transit to the start, before the plan begins — the feed-forward is
  then right from the plan's first lane, where PX4's integrator starts near zero. A switch
  mid-lane would add the drag on top of what the integrator already holds (PX4 SITL's profile
  flew 8.7 m/s on a 5 m/s lane so). Used while S is short and Σ|v − w|² ≥ ``min_air``.

Before either, k0. k is clipped to [0, ``k_max``]. While it is being fed forward the value fed
follows the fit at most ``max_rate`` s⁻¹ per second, so that the autopilot's integrator, which
held the drag so far, can hand it over (PX4's 0.4 s⁻¹ integral gain: 0.03 s⁻¹/s at 5 m/s
is 0.4 m/s of transient error); when it was not (a transit), it takes the fit at once.

Feed-forward: ``a_ff = a_plan + k v_plan`` horizontally; vertical drag is left to the
integrator (the plan's climb rates are small).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gcs.control.frames import body_z
from gcs.control.model import GRAVITY

MIN_BODY_Z = 0.5  # tilt under 60°


@dataclass
class DragEstimator:
    """One vehicle's linear drag k [1/s], from (time, velocity, attitude, wind) telemetry."""

    k0: float = 0.0
    prior_weight: float = 10.0
    min_spread: float = 400.0  # (m/s)²: 16 samples each way at 5 m/s, 45 at 3 m/s
    memory_s: float = 300.0
    sample_period_s: float = 0.2
    min_speed: float = 1.0
    max_accel: float = 1.0
    k_max: float = 2.0
    max_rate: float = 0.03  # s⁻¹ per s: 0 → 1 s⁻¹ in 33 s
    min_air: float = 100.0  # (m/s)² for the wind-given fit: 6 samples at 4 m/s
    samples: int = 0
    fed: float = field(init=False)
    _ata: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    _atb: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _n: float = 0.0
    _air: np.ndarray = field(default_factory=lambda: np.zeros(2))  # Σ|v−w|², Σ(v−w)·f
    _last: tuple[float, np.ndarray] | None = None
    _fed_at: float = -math.inf

    def __post_init__(self) -> None:
        self.fed = self.k0

    def add(
        self,
        t: float,
        velocity_enu: np.ndarray,
        attitude: np.ndarray,
        wind_enu: np.ndarray | None = None,
    ) -> bool:
        """Take one telemetry sample (t [s], ENU velocity, ENU/FLU Euler, the autopilot's wind
        estimate if any); True if it was used. Samples closer than ``sample_period_s`` to the
        last one taken are skipped."""
        v = np.asarray(velocity_enu, dtype=float)[:2]
        att = np.asarray(attitude, dtype=float)
        if not (np.isfinite(v).all() and np.isfinite(att).all() and math.isfinite(t)):
            return False
        if self._last is None or t < self._last[0]:
            self._last = (t, v)
            return False
        dt = t - self._last[0]
        if dt < self.sample_period_s:
            return False
        accel = (v - self._last[1]) / dt
        self._last = (t, v)
        b3 = body_z(att)
        if (
            dt > 5.0 * self.sample_period_s
            or b3[2] < MIN_BODY_Z
            or float(np.hypot(*v)) < self.min_speed
            or float(np.hypot(*accel)) > self.max_accel
        ):
            return False
        force = GRAVITY * b3[:2] / b3[2] - accel  # k v + c
        decay = math.exp(-dt / self.memory_s)
        rows = np.array([[v[0], 1.0, 0.0], [v[1], 0.0, 1.0]])
        self._ata = decay * self._ata + rows.T @ rows
        self._atb = decay * self._atb + rows.T @ force
        self._n = decay * self._n + 1.0
        w = None if wind_enu is None else np.asarray(wind_enu, dtype=float)[:2]
        air = v - w if w is not None and np.isfinite(w).all() else None
        self._air *= decay
        if air is not None:
            self._air += (air @ air, air @ force)
        self.samples += 1
        return True

    @property
    def spread(self) -> float:
        """S = Σ|v|² − |Σv|²/n [(m/s)²]: what the samples tell of k apart from the wind."""
        if self._n <= 0.0:
            return 0.0
        sv = self._ata[0, 1:]
        return float(self._ata[0, 0] - (sv @ sv) / self._n)

    @property
    def identified(self) -> str | None:
        """How k is known: "wind apart", "wind given", or None (the prior)."""
        if self.spread >= self.min_spread:
            return "wind apart"
        if self._air[0] >= self.min_air:
            return "wind given"
        return None

    @property
    def k(self) -> float:
        """The drag per unit mass [1/s] the samples tell (module docstring), else k0."""
        how = self.identified
        lam = self.prior_weight
        if how == "wind apart":
            ata = self._ata + np.diag([lam, 1e-6, 1e-6])
            atb = self._atb + np.array([lam * self.k0, 0.0, 0.0])
            k = float(np.linalg.solve(ata, atb)[0])
        elif how == "wind given":
            k = float((self._air[1] + lam * self.k0) / (self._air[0] + lam))
        else:
            k = self.k0
        return float(np.clip(k, 0.0, self.k_max))

    def feedforward(self, velocity_plan: np.ndarray, t: float) -> np.ndarray:
        """The horizontal drag feed-forward k v_plan [m/s²] (3-vector, z = 0) at time t [s]
        (the clock of :meth:`add`), with ``fed``: the fit, rate-limited while in use."""
        dt = t - self._fed_at
        self._fed_at = t
        if not 0.0 <= dt <= 1.0:  # not fed forward over the last second: take the fit
            self.fed = self.k
        else:
            step = self.max_rate * dt
            self.fed += float(np.clip(self.k - self.fed, -step, step))
        v = np.asarray(velocity_plan, dtype=float)
        return np.array([self.fed * v[0], self.fed * v[1], 0.0])
