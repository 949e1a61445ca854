"""The APF's gains, limits and constants: one place for the numpy step (:mod:`gcs.planning.apf`,
whose docstring says where each enters) and its compiled kernel (:mod:`gcs.planning.apf_jit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

D_MIN = 0.02  # m: floor of the surface distance inside the force law
D_STOP = 0.05  # m: the braking envelope stops this far outside the grown surface
HYSTERESIS = 1.25  # the loop side is released beyond HYSTERESIS × ρ0
LOOK_AHEAD = 2.0  # s: the side is chosen toward where the moving goal will be
MOVING = 0.1  # m/s: a goal slower than this is hovering: no lane direction to brake across
BRAKE_ACROSS = 0.3  # m/s: braking across the lane above this speed comes first in a_max
# Rounds of projecting a velocity on the obstacle terms' envelopes, until one moves nothing:
# a circle beside a wall gives two nearly parallel limits, met one after the other slowly
# (in the compared runs 3 rounds left up to 1.4 m/s over an envelope, 10 left 0.15 m/s,
# 30 left 0.0003 m/s).
OBSTACLE_PASSES = 30


@dataclass(frozen=True)
class ApfConfig:
    """Gains and limits (see module docstring for where each enters).

    The defaults are the planner's (``gcs.planning.plan.ApfParams``), so that what the tests
    fly is what plans fly; but ``bypass_speed``, which the planner derives from its
    parameters (``flight.bypass_speed``), is off by default.
    """

    a1: float = 2.0
    a2: float = 1.2
    formation_radius: float = 15.0
    b: float = 1.0
    rho0: float = 2.0
    mu: float = 1.5
    loop_floor: float = 0.2
    separation: float = 1.5
    separation_rho: float = 1.5
    b_sep: float = 3.0
    gain: float = 1.0  # δ / m_p [s/kg · kg] so that a1 is in 1/s
    v_max: float = 6.0
    a_max: float = 2.0
    brake_fraction: float = 0.8
    ambiguity: float = 0.02  # rad
    use_loop: bool = True
    repel_all: bool = False  # the paper's reading: every drone in a zone is repelled
    bypass_speed: float = float("inf")  # m/s: a blocked drone's limit (windows.fly_windows)


def pack(cfg: ApfConfig) -> np.ndarray:
    """An :class:`ApfConfig`'s float gains in the order the compiled step reads them."""
    return np.array(
        [
            cfg.a1, cfg.a2, cfg.formation_radius, cfg.b, cfg.rho0, cfg.mu, cfg.loop_floor,
            cfg.separation, cfg.separation_rho, cfg.b_sep, cfg.gain, cfg.v_max, cfg.a_max,
            cfg.brake_fraction, cfg.ambiguity, float(cfg.repel_all),
        ],
        float,
    )  # fmt: skip
