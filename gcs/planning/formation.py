"""Leader–follower formation of N spraying drones.

The paper's formation model is ``x_f = x_l − 2x_c`` (likewise y, z), with ``x_c`` the
spray radius at the spray height: neighbouring drones sit one swath ``w = 2 r`` apart, so a
formation of N sprays a band of ``N·w`` with no overlap and no gap (DESIGN §4).

As implemented: line abreast, slot ``k = 0 … N−1`` (left to right across the band) at lateral
offset ``o_k = ((N − 1)/2 − k)·w`` (positive = left of the lane direction ``+x'``), forward
offset 0. The leader is the drone nearest the band centre; drone index 0 is always the leader,
followers follow by increasing distance from it (ties: left first).

Choices where the paper is silent:

- Offsets live in the *lane frame* (``x'`` along the lanes, ``y'`` across), not the leader's
  instantaneous heading frame. A follower's slot is the route reference plus its offset, so a
  follower stays on its own lane while the leader swerves round a tree, and a U-turn between
  lanes is a translation of the whole formation: every drone flies a congruent arc at the same
  speed and the separation stays one swath throughout (a rigid rotation would ask the outer
  drone for 1.8× the leader's speed and mirror the band at every turn).
- No stagger along track: on straight lanes it only shifts each drone's pump switching.
"""

from __future__ import annotations

import numpy as np


def swath_width(spray_radius: float) -> float:
    """Width sprayed by one drone: twice the spray radius at spray height."""
    if not np.isfinite(spray_radius) or spray_radius <= 0:
        raise ValueError(f"spray_radius must be a positive number of metres, got {spray_radius}")
    return 2.0 * float(spray_radius)


def lateral_offsets(n: int, swath: float) -> np.ndarray:
    """(N,) lateral offsets [m, left positive] indexed by drone; drone 0 is the leader."""
    if n < 1:
        raise ValueError(f"a formation needs at least 1 drone, got {n}")
    slots = ((n - 1) / 2.0 - np.arange(n)) * swath  # left to right
    # Leader = slot nearest the centre; then by |offset|, left (positive) first on ties.
    order = sorted(range(n), key=lambda k: (abs(slots[k]), -slots[k]))
    return slots[order]


def formation_offsets(n: int, swath: float) -> np.ndarray:
    """(N, 2) offsets (forward, left) [m] in the lane frame; row 0 is the leader."""
    lat = lateral_offsets(n, swath)
    return np.column_stack([np.zeros(n), lat])


def band_width(n: int, swath: float) -> float:
    """Width one pass of the formation sprays: N swaths."""
    return n * swath
