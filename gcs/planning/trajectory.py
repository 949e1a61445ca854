"""Time-stamped reference trajectories, one per drone, in local ENU metres.

A trajectory is what the planner hands to the control layer: samples at a fixed step of
time ``t`` [s], position ``p`` [m], velocity ``v`` [m/s], acceleration ``a`` [m/s²], yaw ``ψ``
[rad] and spray on/off.

Frames: ENU about the field origin (x east, y north, z up, metres relative to home).
Yaw is ENU yaw, ``ψ = atan2(v_y, v_x)``: 0 = east, counter-clockwise positive. The
MAVLink edge converts to NED yaw (``π/2 − ψ``), never this module.

Between samples, :meth:`Trajectory.sample` interpolates linearly (yaw on the unwrapped
angle). The pump runs between two samples only when both are on: it starts at the first
pump-on sample and stops at the last, so it never runs past a planned switch-off into a
no-spray zone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrajectorySample:
    """One drone's reference at one instant."""

    t: float
    position: np.ndarray  # (3,) m, ENU
    velocity: np.ndarray  # (3,) m/s
    acceleration: np.ndarray  # (3,) m/s²
    yaw: float  # rad, ENU
    spray: bool


@dataclass(frozen=True)
class Trajectory:
    """One drone's reference as arrays of K samples (t strictly increasing)."""

    t: np.ndarray  # (K,)
    position: np.ndarray  # (K, 3)
    velocity: np.ndarray  # (K, 3)
    acceleration: np.ndarray  # (K, 3)
    yaw: np.ndarray  # (K,)
    spray: np.ndarray  # (K,) bool

    def __post_init__(self) -> None:
        k = self.t.shape[0]
        if k < 2:
            raise ValueError("a trajectory needs at least 2 samples")
        for name in ("position", "velocity", "acceleration"):
            if getattr(self, name).shape != (k, 3):
                raise ValueError(f"{name} must have shape ({k}, 3)")
        if self.yaw.shape != (k,) or self.spray.shape != (k,):
            raise ValueError(f"yaw and spray must have shape ({k},)")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("t must be strictly increasing")

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1] - self.t[0])

    def sample(self, t: float) -> TrajectorySample:
        """Reference at time ``t`` (clamped to the trajectory's span)."""
        tc = float(np.clip(t, self.t[0], self.t[-1]))
        i = int(np.clip(np.searchsorted(self.t, tc, side="right") - 1, 0, len(self.t) - 2))
        w = (tc - self.t[i]) / (self.t[i + 1] - self.t[i])
        yaw0 = self.yaw[i]
        dyaw = (self.yaw[i + 1] - yaw0 + np.pi) % (2 * np.pi) - np.pi

        def lerp(arr: np.ndarray) -> np.ndarray:
            return arr[i] + w * (arr[i + 1] - arr[i])

        return TrajectorySample(
            t=tc,
            position=lerp(self.position),
            velocity=lerp(self.velocity),
            acceleration=lerp(self.acceleration),
            yaw=float((yaw0 + w * dyaw + np.pi) % (2 * np.pi) - np.pi),
            spray=bool(
                self.spray[i]
                if w <= 0.0
                else self.spray[i + 1]
                if w >= 1.0
                else self.spray[i] and self.spray[i + 1]
            ),
        )

    def sample_many(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities, accelerations at many times at once (vectorised)."""
        tc = np.clip(np.asarray(times, dtype=float), self.t[0], self.t[-1])
        cols = [
            np.stack([np.interp(tc, self.t, arr[:, j]) for j in range(3)], axis=1)
            for arr in (self.position, self.velocity, self.acceleration)
        ]
        return cols[0], cols[1], cols[2]
