"""Attitude conventions of the control layer, and the one conversion to MAVLink's frames.

Inside ``gcs.control`` (DESIGN §3):

- world frame **ENU** (x east, y north, z up), body frame **FLU** (x forward, y left, z up);
- attitude ``Θ = (φ, θ, ψ)``: **ZYX Euler** angles in radians, roll φ about body x, pitch θ
  about body y, yaw ψ about world z (ψ = 0 facing east, counter-clockwise positive);
- ``R = Rz(ψ)·Ry(θ)·Rx(φ)`` maps body vectors to world vectors. Its third column is the
  thrust direction the paper writes inside ``h``::

      R e₃ = [cψ sθ cφ + sψ sφ,  sψ sθ cφ − cψ sφ,  cθ cφ]ᵀ

  so with body z up a positive θ tilts the thrust toward +x_body (nose down, accelerating
  forward) and a positive φ tilts it toward −y_body (right wing down).
- Euler kinematics ``Θ̇ = W(Θ) ω`` with ω the body rates (p, q, r)::

      W = [[1, sφ tθ, cφ tθ],
           [0, cφ,    −sφ   ],
           [0, sφ/cθ, cφ/cθ ]]

  The paper prints the last row as ``(0, sφ cθ, cφ cθ)``; that is a typo (it is not the
  inverse of the standard ``W⁻¹`` and breaks ``ψ̇ = r`` at φ = 0, θ ≠ 0), we use ``1/cθ``.
  W is singular at θ = ±90°; :func:`euler_rate_matrix` clamps ``|cos θ|`` from below
  (``COS_THETA_MIN``) so it stays finite, and :func:`euler_rate_matrix_inv` (which has no
  singularity of its own, ``det W⁻¹ = cos θ``) is what the controllers apply.

At the MAVLink edge (``SET_ATTITUDE_TARGET``) the attitude is the rotation from body **FRD**
to world **NED**, as a quaternion (w, x, y, z)::

    R_ned_frd = P · R_enu_flu · F,   P = [[0,1,0],[1,0,0],[0,0,−1]],  F = diag(1, −1, −1)

which in Euler terms is ``φ_ned = φ``, ``θ_ned = −θ``, ``ψ_ned = π/2 − ψ``.
"""

from __future__ import annotations

import numpy as np

COS_THETA_MIN = 1e-3
"""Floor on |cos θ| inside W: keeps Θ̇ = Wω finite within 0.06° of the gimbal lock."""

ENU_TO_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
FLU_TO_FRD = np.diag([1.0, -1.0, -1.0])


def wrap_pi(angle: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to [−π, π)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def rotation_matrix(att: np.ndarray) -> np.ndarray:
    """(..., 3) ZYX Euler (φ, θ, ψ) → (..., 3, 3) rotation body FLU → world ENU."""
    att = np.asarray(att, dtype=float)
    cf, sf = np.cos(att[..., 0]), np.sin(att[..., 0])
    ct, st = np.cos(att[..., 1]), np.sin(att[..., 1])
    cp, sp = np.cos(att[..., 2]), np.sin(att[..., 2])
    r = np.empty((*att.shape[:-1], 3, 3))
    r[..., 0, 0] = cp * ct
    r[..., 0, 1] = cp * st * sf - sp * cf
    r[..., 0, 2] = cp * st * cf + sp * sf
    r[..., 1, 0] = sp * ct
    r[..., 1, 1] = sp * st * sf + cp * cf
    r[..., 1, 2] = sp * st * cf - cp * sf
    r[..., 2, 0] = -st
    r[..., 2, 1] = ct * sf
    r[..., 2, 2] = ct * cf
    return r


def euler_from_rotation(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation → (..., 3) ZYX Euler (φ, θ, ψ); θ in [−π/2, π/2]."""
    r = np.asarray(r, dtype=float)
    phi = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    theta = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def body_z(att: np.ndarray) -> np.ndarray:
    """(..., 3) thrust direction R e₃ in the world frame (the non-zero column of the paper's h)."""
    att = np.asarray(att, dtype=float)
    cf, sf = np.cos(att[..., 0]), np.sin(att[..., 0])
    ct, st = np.cos(att[..., 1]), np.sin(att[..., 1])
    cp, sp = np.cos(att[..., 2]), np.sin(att[..., 2])
    return np.stack([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf], axis=-1)


def _guarded_cos(theta: np.ndarray) -> np.ndarray:
    c = np.cos(theta)
    return np.where(c >= 0.0, np.maximum(c, COS_THETA_MIN), np.minimum(c, -COS_THETA_MIN))


def euler_rate_matrix(att: np.ndarray) -> np.ndarray:
    """(..., 3, 3) W(Θ) with Θ̇ = W ω, |cos θ| floored at ``COS_THETA_MIN``."""
    att = np.asarray(att, dtype=float)
    cf, sf = np.cos(att[..., 0]), np.sin(att[..., 0])
    ct = _guarded_cos(att[..., 1])
    tt = np.sin(att[..., 1]) / ct
    w = np.zeros((*att.shape[:-1], 3, 3))
    w[..., 0, 0] = 1.0
    w[..., 0, 1] = sf * tt
    w[..., 0, 2] = cf * tt
    w[..., 1, 1] = cf
    w[..., 1, 2] = -sf
    w[..., 2, 1] = sf / ct
    w[..., 2, 2] = cf / ct
    return w


def euler_rate_matrix_inv(att: np.ndarray) -> np.ndarray:
    """(..., 3, 3) W⁻¹(Θ) with ω = W⁻¹ Θ̇ (defined everywhere, rank 2 at θ = ±90°)."""
    att = np.asarray(att, dtype=float)
    cf, sf = np.cos(att[..., 0]), np.sin(att[..., 0])
    ct, st = np.cos(att[..., 1]), np.sin(att[..., 1])
    w = np.zeros((*att.shape[:-1], 3, 3))
    w[..., 0, 0] = 1.0
    w[..., 0, 2] = -st
    w[..., 1, 1] = cf
    w[..., 1, 2] = sf * ct
    w[..., 2, 1] = -sf
    w[..., 2, 2] = cf * ct
    return w


def quat_from_rotation(r: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation → (..., 4) unit quaternion (w, x, y, z) with w ≥ 0."""
    r = np.asarray(r, dtype=float)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    # Shepperd's method: choose the largest of the four squared components, no division by ~0.
    t = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22],
        axis=-1,
    )
    k = np.argmax(t, axis=-1)
    s = np.sqrt(np.take_along_axis(t, k[..., None], axis=-1)[..., 0]) * 2.0
    d21, d02, d10 = (
        r[..., 2, 1] - r[..., 1, 2],
        r[..., 0, 2] - r[..., 2, 0],
        r[..., 1, 0] - r[..., 0, 1],
    )
    s21, s02, s10 = (
        r[..., 2, 1] + r[..., 1, 2],
        r[..., 0, 2] + r[..., 2, 0],
        r[..., 1, 0] + r[..., 0, 1],
    )
    cands = np.stack(
        [
            np.stack([0.25 * s, d21 / s, d02 / s, d10 / s], axis=-1),
            np.stack([d21 / s, 0.25 * s, s10 / s, s02 / s], axis=-1),
            np.stack([d02 / s, s10 / s, 0.25 * s, s21 / s], axis=-1),
            np.stack([d10 / s, s02 / s, s21 / s, 0.25 * s], axis=-1),
        ],
        axis=-2,
    )
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    q *= np.where(q[..., :1] < 0.0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_from_quat(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternion (w, x, y, z) → (..., 3, 3) rotation matrix."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty((*q.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def enu_flu_to_ned_frd(r_enu_flu: np.ndarray) -> np.ndarray:
    """Rotation body FLU → ENU  ⇒  rotation body FRD → NED (``P · R · F``)."""
    return ENU_TO_NED @ np.asarray(r_enu_flu, dtype=float) @ FLU_TO_FRD


def quat_ned_frd_from_euler_enu(att: np.ndarray) -> np.ndarray:
    """(..., 3) ENU/FLU ZYX Euler → (..., 4) MAVLink quaternion (w, x, y, z), FRD → NED."""
    return quat_from_rotation(enu_flu_to_ned_frd(rotation_matrix(att)))


def euler_ned_from_euler_enu(att: np.ndarray) -> np.ndarray:
    """(..., 3) ENU/FLU Euler → NED/FRD Euler: (φ, −θ, π/2 − ψ) (ψ wrapped)."""
    att = np.asarray(att, dtype=float)
    return np.stack([att[..., 0], -att[..., 1], wrap_pi(np.pi / 2 - att[..., 2])], axis=-1)


def euler_enu_from_quat_ned_frd(q: np.ndarray) -> np.ndarray:
    """(..., 4) MAVLink quaternion (w, x, y, z), FRD → NED  ⇒  (..., 3) ENU/FLU ZYX Euler.

    The inverse of :func:`quat_ned_frd_from_euler_enu` (P and F are their own inverses), for
    a simulated vehicle that receives ``SET_ATTITUDE_TARGET``.
    """
    return euler_from_rotation(ENU_TO_NED @ rotation_from_quat(q) @ FLU_TO_FRD)
