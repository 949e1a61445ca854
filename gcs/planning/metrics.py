"""Shape metrics of planar paths, used by the benchmark for every planner.

A path is a polyline of K vertices ``(K, 2)`` in metres. Each function is vectorised numpy,
so the APF and A* paths are scored by the same code.

* :func:`path_length`: the sum of segment lengths [m].
* :func:`total_heading_change`: the sum of ``|Δheading|`` over consecutive segments [rad].
  Each turn is the signed angle between one segment and the next, in ``[-π, π]``, so a
  reversal counts π, and left and right turns both add. Zero-length segments (repeated
  vertices) are dropped first, so they neither add turns nor hide one.
* :func:`max_curvature`: the largest Menger curvature ``κ = 4·area / (|ab|·|bc|·|ca|)``
  (the reciprocal circumradius) over triples of consecutive distinct vertices [1/m]. Any
  three points on a circle of radius r give exactly 1/r, whatever their spacing. A jagged
  grid path scores high here and a smooth path scores low. Every collinear triple scores 0,
  because the circle through collinear points has infinite radius. That includes a reversal
  ``a → b → c`` with c back between a and b, and an exact back-track ``a → b → a``, which is
  the limit of those as c → a along the line. Menger curvature does not detect reversals;
  :func:`total_heading_change` does, counting π for each one.

"Zero length" means shorter than :data:`ZERO_LENGTH` (1 nm), which is far below any planning
resolution but above floating-point noise on field-sized coordinates.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["ZERO_LENGTH", "max_curvature", "path_length", "total_heading_change"]

ZERO_LENGTH = 1e-9  # m: segments shorter than this are treated as repeated vertices


def path_length(path: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Polyline length [m] of a (K, D) path; 0 for K < 2."""
    p = _as_path(path, any_dim=True)
    if p.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def total_heading_change(path: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Sum of |turn angle| [rad] between consecutive non-zero segments of a (K, 2) path."""
    seg = _segments(_as_path(path))
    if seg.shape[0] < 2:
        return 0.0
    u, v = seg[:-1], seg[1:]
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = np.sum(u * v, axis=1)
    return float(np.sum(np.abs(np.arctan2(cross, dot))))


def max_curvature(path: np.ndarray | Sequence[Sequence[float]]) -> float:
    """Largest Menger curvature [1/m] over consecutive vertex triples of a (K, 2) path."""
    p = _distinct(_as_path(path))
    if p.shape[0] < 3:
        return 0.0
    a, b, c = p[:-2], p[1:-1], p[2:]
    ab, bc, ca = b - a, c - b, a - c
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]  # twice the signed triangle area
    lab = np.linalg.norm(ab, axis=1)
    lbc = np.linalg.norm(bc, axis=1)
    lca = np.linalg.norm(ca, axis=1)
    denom = lab * lbc * lca  # 0 only for an exact back-track, where cross is 0 too
    kappa = np.divide(2.0 * np.abs(cross), denom, out=np.zeros_like(denom), where=denom > 0)
    return float(np.max(kappa))


def _as_path(path: object, *, any_dim: bool = False) -> np.ndarray:
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or (not any_dim and p.shape[1] != 2):
        want = "(K, D)" if any_dim else "(K, 2)"
        raise ValueError(f"path must have shape {want}, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("path must be finite")
    return p


def _distinct(p: np.ndarray) -> np.ndarray:
    """The vertices left after dropping each one that repeats its predecessor."""
    if p.shape[0] < 2:
        return p
    keep = np.ones(p.shape[0], dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) >= ZERO_LENGTH
    return p[keep]


def _segments(p: np.ndarray) -> np.ndarray:
    """Non-zero segment vectors (S, 2) of the path."""
    if p.shape[0] < 2:
        return np.zeros((0, 2))
    seg = np.diff(p, axis=0)
    return seg[np.linalg.norm(seg, axis=1) >= ZERO_LENGTH]
