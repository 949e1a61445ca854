"""The plan's checks and metrics: clearance, separation, limits, sorties, time, predicted coverage.

Checks (:func:`check_safety`): a plan is refused (``PlanningError``, naming the drone, the time
and the place) where a drone passes closer than the APF's clearance to an obstacle footprint or
than its separation to another drone (both to 5 cm), or needs more than ``1.01·v_max`` or
``ACCEL_SLACK·a_max``. Sorties (:func:`fleet_sorties`, ``gcs.planning.sorties`` per drone):
where a tank or battery is given, each drone's breaks to refill and the time they add.

Metrics (the paper's table as predicted): path length per drone, the largest curvature
``|v×a|/|v|³`` and the mean total heading change over moving samples (> 0.5 m/s), the least
clearance and separation, the spray phase's time, and the predicted operation time: climb at
``TAKEOFF_SPEED``, transit from home (the origin) to the formation's start and back from its end
at the spray speed, the spray phase, descent at ``LAND_SPEED`` (PX4's defaults), and the
sorties' added time. The predicted missed and over-sprayed shares (:func:`predict_coverage`)
are what flying the plan exactly would leave on a grid of ``COVERAGE_RESOLUTION``; kept out of
``plan_field`` because it costs more than planning the paper's field does.

The checks over every sample of every drone run compiled (:mod:`gcs.planning.flight_jit`).
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np
import shapely

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.planning import apf, sorties
from gcs.planning.errors import PlanningError
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.flight import ACCEL_SLACK
from gcs.planning.lanes import Band
from gcs.planning.plan import Plan, PlanMetrics, PlanParams, effective_apf
from gcs.planning.pump import COVERAGE_RESOLUTION, Tracks
from gcs.planning.route import Route

TAKEOFF_SPEED = 1.5  # m/s, PX4's MPC_TKO_SPEED default, for the predicted operation time
LAND_SPEED = 0.7  # m/s, PX4's MPC_LAND_SPEED default


class Safety(NamedTuple):
    """What the checks measured: least obstacle clearance and drone separation [m]."""

    clearance: float
    separation: float


class FleetSorties(NamedTuple):
    """Each drone's sortie breaks [s] and the time the longest set adds [s]."""

    breaks: list[list[float]]
    added_s: float


def obstacle_clearance(field: Field, pos: np.ndarray) -> np.ndarray:
    """Distance [m] from each point (…, 2) to the nearest obstacle footprint (inf if none)."""
    flat = np.ascontiguousarray(pos.reshape(-1, 2), dtype=float)
    best = np.full(len(flat), np.inf)
    circles = [o for o in field.obstacles if isinstance(o, CircleObstacle)]
    if circles:
        centers = np.array([o.center for o in circles], float).reshape(-1, 2)
        radii = np.array([o.radius for o in circles], float)
        if apf.USE_JIT and (jit := apf._flight_jit()) is not None:
            best = jit.circle_clearance(flat, centers, radii)
        else:
            best = (np.linalg.norm(flat[:, None] - centers[None], axis=-1) - radii).min(axis=1)
    for o in field.obstacles:
        if not isinstance(o, CircleObstacle):
            best = np.minimum(best, shapely.distance(o.polygon, shapely.points(flat)))
    return best.reshape(pos.shape[:-1])


def closest_pair(pos: np.ndarray) -> tuple[float, int, int, int]:
    """Smallest distance between two drones at one sample, and (sample, drone a, drone b)."""
    n = pos.shape[1]
    if n < 2:
        return math.inf, 0, 0, 0
    if apf.USE_JIT and (jit := apf._flight_jit()) is not None:
        d, k, a, b = jit.closest_pair_loop(np.ascontiguousarray(pos[..., :2], dtype=float))
        return float(d), int(k), int(a), int(b)
    iu = np.triu_indices(n, 1)
    d = np.linalg.norm(pos[:, iu[0], :] - pos[:, iu[1], :], axis=-1)  # (K, pairs)
    k, pair = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[k, pair]), int(k), int(iu[0][pair]), int(iu[1][pair])


def curvature_metrics(vel: np.ndarray, acc: np.ndarray, moving: float) -> tuple[float, float]:
    """Max curvature |v×a|/|v|³ [1/m] and mean per drone total heading change [rad]."""
    if apf.USE_JIT and (jit := apf._flight_jit()) is not None:
        f = np.ascontiguousarray
        kappa, total = jit.curvature_loop(f(vel, dtype=float), f(acc, dtype=float), moving)
        return float(kappa), float(total)
    speed = np.linalg.norm(vel, axis=-1)
    cross = np.abs(vel[..., 0] * acc[..., 1] - vel[..., 1] * acc[..., 0])
    mv = speed > moving
    kappa = np.where(mv, cross / np.maximum(speed, 1e-9) ** 3, 0.0)
    heading = np.arctan2(vel[..., 1], vel[..., 0])
    total = 0.0
    for i in range(vel.shape[1]):
        h = heading[mv[:, i], i]
        if len(h) > 1:
            total += float(np.abs(np.diff(np.unwrap(h))).sum())
    return float(kappa.max(initial=0.0)), total / vel.shape[1]


def check_safety(field: Field, params: PlanParams, tracks: Tracks) -> Safety:
    """The clearance, separation and limits of the tracks, or a PlanningError naming where."""
    apf_params = effective_apf(params)
    t, pos, vel, acc = tracks.t, tracks.pos, tracks.vel, tracks.acc
    point_clearance = obstacle_clearance(field, pos)  # (K, N)
    clearance = float(point_clearance.min())
    separation, k_sep, a_sep, b_sep = closest_pair(pos)
    if clearance < apf_params.clearance - 0.05:
        k, i = np.unravel_index(int(np.argmin(point_clearance)), point_clearance.shape)
        raise PlanningError(
            f"drone {i} passes {clearance:.2f} m from an obstacle at t={t[k]:.1f} s "
            f"(clearance {apf_params.clearance} m required)"
        )
    if params.drones > 1 and separation < apf_params.separation - 0.05:
        x, y = pos[k_sep, a_sep]
        raise PlanningError(
            f"drones {a_sep} and {b_sep} come {separation:.2f} m apart at t={t[k_sep]:.1f} s "
            f"near ({x:.1f}, {y:.1f}) (separation {apf_params.separation} m required)"
        )
    speed_max = float(np.linalg.norm(vel, axis=-1).max())
    accel = np.linalg.norm(acc, axis=-1)
    if speed_max > params.v_max * 1.01 or accel.max() > params.max_accel * ACCEL_SLACK:
        k, i = np.unravel_index(int(np.argmax(accel)), accel.shape)
        raise PlanningError(
            f"drone {i} would need {accel[k, i]:.2f} m/s² (a_max {params.max_accel}) or "
            f"{speed_max:.2f} m/s (v_max {params.v_max:.2f}) near "
            f"({pos[k, i, 0]:.1f}, {pos[k, i, 1]:.1f}) at t={t[k]:.1f} s"
        )
    return Safety(clearance=clearance, separation=separation)


def fleet_sorties(params: PlanParams, tracks: Tracks) -> FleetSorties:
    """Each drone's sorties within its tank and battery (none without either limit)."""
    breaks: list[list[float]] = [[] for _ in range(params.drones)]
    added_s = 0.0
    if params.tank_capacity_l is None and params.battery_capacity_wh is None:
        return FleetSorties(breaks, added_s)
    t, pos, vel, flags = tracks.t, tracks.pos, tracks.vel, tracks.flags
    for i in range(params.drones):
        k = slice(0, int(tracks.k_end[i]) + 1)
        try:
            plan_i = sorties.plan_sorties(
                t[k], pos[k, i], np.linalg.norm(vel[k, i], axis=-1), flags[k, i], params
            )
        except ValueError as e:
            raise PlanningError(f"drone {i}: {e}") from None
        breaks[i] = plan_i.breaks
        added_s = max(added_s, plan_i.added_s)
    return FleetSorties(breaks, added_s)


def operation_time(params: PlanParams, tracks: Tracks, added_s: float = 0.0) -> float:
    """Predicted first take-off to last landing [s] (module docstring)."""
    start_xy, end_xy = tracks.pos[0].mean(axis=0), tracks.pos[-1].mean(axis=0)
    h = params.spray_height
    return (
        h / TAKEOFF_SPEED
        + float(np.hypot(*start_xy)) / params.speed
        + float(tracks.t[-1])
        + float(np.hypot(*end_xy)) / params.speed
        + h / LAND_SPEED
        + added_s
    )


def plan_metrics(
    field: Field,
    params: PlanParams,
    band: Band,
    route: Route,
    tracks: Tracks,
    safety: Safety,
    fleet: FleetSorties,
    t0: float,
) -> PlanMetrics:
    """The metrics stage: the plan's figures; ``t0`` the ``perf_counter`` planning began at."""
    kappa, heading_change = curvature_metrics(tracks.vel, tracks.acc, moving=0.5)
    path_len = np.linalg.norm(np.diff(tracks.pos, axis=0), axis=-1).sum(axis=0)
    clearance, separation = safety
    return PlanMetrics(
        path_length_m=[round(float(x), 2) for x in path_len],
        max_curvature_per_m=round(kappa, 4),
        total_heading_change_rad=round(heading_change, 3),
        min_obstacle_clearance_m=round(clearance, 3) if math.isfinite(clearance) else None,
        min_separation_m=round(separation, 3) if math.isfinite(separation) else None,
        spray_phase_time_s=round(float(tracks.t[-1]), 2),
        predicted_operation_time_s=round(operation_time(params, tracks, fleet.added_s), 1),
        refill_stops=sum(len(b) for b in fleet.breaks),
        sprayable_area_m2=round(float(field.sprayable(params.wind_from_deg).area), 1),
        headland_area_m2=round(band.lanes.headland_area, 1),
        lane_count=len(band.lanes.lanes),
        cell_count=band.lanes.cell_count,
        turn_count=route.turns,
        planning_time_s=round(time.perf_counter() - t0, 4),
    )


def predict_coverage(field: Field, plan: Plan, resolution: float = COVERAGE_RESOLUTION) -> Plan:
    """The plan with its predicted missed and over-sprayed shares filled in.

    What flying the plan exactly would leave, on a grid of ``resolution`` metres; kept out of
    :func:`plan_field` because it costs more than planning the paper's field does.
    """
    grid = CoverageGrid.from_region(field.sprayable(plan.params.wind_from_deg), resolution)
    trajs = plan.trajectories()
    count = passes_per_cell(
        grid, [t.position for t in trajs], [t.spray for t in trajs], plan.params.spray_radius
    )
    fig = figures(grid, count)
    metrics = plan.metrics.model_copy(
        update={
            "predicted_missed_pct": round(fig.missed_pct, 3),
            "predicted_over_sprayed_pct": round(fig.over_sprayed_pct, 3),
        }
    )
    return plan.model_copy(update={"metrics": metrics})
