"""Desired acceleration → collective thrust and attitude setpoint (shared by SMC and PID).

The paper's thrust law is ``T = h⁻¹[…]`` but ``h`` has a single non-zero column, so ``h⁻¹``
does not exist (DESIGN §4). As implemented, with ``u`` the desired acceleration from the
motion loop and ``m̂`` the controller's mass::

    f = m̂ (u + G)                                   required force, world ENU
    f_z ← clip(f_z, T_min, T_max)                    vertical first (altitude priority)
    |f_xy| ≤ min(f_z tan θ_max, √(T_max² − f_z²))    tilt and thrust limits, direction kept
    T = ‖f‖,  b₃ = f / T
    φ_d = asin(b₃x sψ_d − b₃y cψ_d)
    θ_d = atan2(b₃x cψ_d + b₃y sψ_d, b₃z)

The last two are the paper's φ_d, θ_d with ``T`` read as the whole force vector (the paper's
``T_z + mg`` is our ``f_z``): they invert ``R e₃`` of :mod:`gcs.control.frames` exactly for a
given yaw. This is PX4's ``_accelerationControl`` + ``bodyzToAttitude`` without its hover-thrust
scaling, with the mass the tank model reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.control.model import GRAVITY, VehicleParams

MIN_THRUST_FRACTION = 0.05
"""Lowest collective thrust commanded, × T_max: keeps b₃ defined and the rotors spinning."""


@dataclass(frozen=True)
class ThrustAttitude:
    """Collective thrust [N], attitude setpoint (φ_d, θ_d, ψ_d) [rad] and the limited force."""

    thrust: np.ndarray  # (N,)
    att: np.ndarray  # (N, 3)
    force: np.ndarray  # (N, 3) after the limits, = thrust · b₃
    saturated: np.ndarray  # (N,) bool: a tilt or thrust limit was active


def acceleration_to_thrust_attitude(
    u: np.ndarray, yaw: np.ndarray, mass: np.ndarray, params: VehicleParams
) -> ThrustAttitude:
    """Desired acceleration u (N, 3) with yaw ψ_d (N,) and mass m̂ (N,) → thrust and Θ_d."""
    f = np.asarray(mass, dtype=float)[:, None] * np.asarray(u, dtype=float)
    f[:, 2] += np.asarray(mass, dtype=float) * GRAVITY
    t_max = params.max_thrust
    fz = np.clip(f[:, 2], MIN_THRUST_FRACTION * t_max, t_max)
    h_cap = np.minimum(fz * np.tan(params.max_tilt), np.sqrt(np.maximum(t_max**2 - fz**2, 0.0)))
    fh = f[:, :2]
    h = np.hypot(fh[:, 0], fh[:, 1])
    scale = np.where(h > h_cap, h_cap / np.maximum(h, 1e-12), 1.0)
    saturated = (scale < 1.0) | (fz != f[:, 2])
    force = np.column_stack([fh * scale[:, None], fz])
    thrust = np.sqrt(np.einsum("ij,ij->i", force, force))
    b3 = force / thrust[:, None]
    cp, sp = np.cos(yaw), np.sin(yaw)
    phi = np.arcsin(np.clip(b3[:, 0] * sp - b3[:, 1] * cp, -1.0, 1.0))
    theta = np.arctan2(b3[:, 0] * cp + b3[:, 1] * sp, b3[:, 2])
    att = np.column_stack([phi, theta, np.asarray(yaw, dtype=float)])
    return ThrustAttitude(thrust, att, force, saturated)
