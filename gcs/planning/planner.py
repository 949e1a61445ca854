"""Field + fleet → plan: lanes, route, speed profile, formation slots, APF, spray, metrics.

Pipeline (pure; no I/O):

1. Lanes for the formation's band (``gcs.planning.lanes``): lines one swath apart, or with
   ``swath_overlap_m`` > 0 spaced evenly across the field so that neighbours overlap by at
   least that and the outer swaths hang half of it past the edges (``lanes.fitted_spacing``).
   A line the flush band shares with the previous one is stale up to half the overlap into
   the fresh strip (it still overlaps only by design).
2. Route of the band centre: lanes joined by semicircles of radius ``B/2`` between lanes of one
   cell, straight transits between cells, resampled every ``ds`` metres of arc length.
3. Speed profile along the route: ``v ≤ speed`` and ``v ≤ √(a_n/κ)``, accelerations
   ``a_t``, ``a_n ≤ 0.65·a_max`` so ``|a| ≤ a_max`` with margin for the sampling of κ; the
   forward/backward passes ``v²ᵢ₊₁ ≤ v²ᵢ + 2a_t·ds`` are solved in closed form on the uniform
   grid as running minima (``v²ᵢ = 2a_t·ds·i + minⱼ≤ᵢ(limⱼ − 2a_t·ds·j)``), so no Python loop
   over route points.
4. Formation slots: route reference + lane-frame offsets (``gcs.planning.formation``).
5. APF (``gcs.planning.apf``; step and window loop compiled, ``gcs.planning.apf_jit``) only
   where it can act (a drone whose lane an obstacle blocks, and the formation with it, goes
   round it at the bypass speed ``√(a_n·bypass_radius)``, so it turns close round the grown
   obstacle rather than on the 12 m circle of 4 m/s): a window opens when any slot comes within
   an obstacle's zone (or inside the braking envelope) and closes when every drone is back on
   its slot. Outside windows the APF's output *is* the slot (zero error, feed-forward velocity,
   no force), so the windowing is exact, not an approximation, and planning stays fast.
   Where the flight would need more than ``ACCEL_SLACK·a_max`` (a drone stopping short at an
   obstacle with another following it), the reference speed is capped around that stretch
   and the route flown again (``SLOW_*``); only what still needs too much is refused.
6. Spray on for drone i at a sample iff: its reference has reached a lane and not the next one,
   it is inside that lane's ``x'`` span, within the track tolerance of its own line (r/2), moving
   along the lane direction, and inside the sprayable region (field minus holes minus obstacle
   footprints, each grown by the spray-off buffer), to within ``ON_EDGE`` = 5 cm: a line along
   the field's edge is in the field, and its drone settling onto it from a few cm outside
   sprays (the swath of such a line hangs half outside the field anyway; 5 cm is below a
   field boundary's own accuracy). In the flush band's overlap the pump stays off where the
   other band's lines over the swath are in the sprayable region, and sprays where one is
   not. Pump-on runs shorter than ``min_spray_on`` are dropped (a pump cannot usefully pulse
   that fast), and the pump is off below 0.2 m/s (below ``pump_min_speed`` under dose control,
   as the runtime keeps it: ``pump_speed_floor``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell, runs, stamp_pass
from gcs.geo import LocalFrame
from gcs.planning import apf, dose, refly, sorties
from gcs.planning.apf import D_STOP, ApfConfig, Obstacles, envelope, new_state, perp, step
from gcs.planning.astar import NoPathError
from gcs.planning.field import CircleObstacle, Field, PolygonObstacle
from gcs.planning.formation import band_width, formation_offsets, swath_width
from gcs.planning.lanes import LanePlan, field_height, fitted_spacing, plan_lanes
from gcs.planning.plan import (
    ApfParams,
    DronePlan,
    Lane,
    Origin,
    Plan,
    PlanMetrics,
    PlanParams,
    Samples,
    SensitiveEdge,
)

ROUTE_DS = 0.25  # m between route samples
ON_EDGE = 0.05  # m: a drone centre this close to the sprayable region counts as in it
APF_STEP = 0.1  # s: the APF's integration step (windows are resampled onto the plan's dt)
CONVERGED_POS = 0.01  # m: a drone is back on its slot below this error …
CONVERGED_VEL = 0.02  # m/s … and this velocity error
PUMP_SPEED_FLOOR = 0.2  # m/s: no pump below it (a drone starting or stopping)
REFLY_RUN_IN_SPEED = 1.2  # × the pump's speed floor at a straight re-fly leg's ends
RUNOUT = 2.0  # m: a blocked drone aims this far past where its lane leaves the obstacle
# m of route each side of a blocked slot flown at the bypass speed: 2 m (RUNOUT) against 4 m
# lowered missed + over-sprayed on the four example fields (e2e 0.72 -> 0.71 %, paper 1.64 ->
# 1.60 %, L 1.12 -> 1.08 %, many-obstacles 2.34 -> 2.28 %) and the paper plan's time (379 ->
# 344 s); 0 m over-sprayed more on the e2e field (0.57 %)
BYPASS_MARGIN = 2.0
COVERAGE_RESOLUTION = 0.25  # m: the planner's own coverage estimate (the service uses 0.1)
REFLY_RESOLUTION = 0.25  # m: the grid the re-fly legs are planned on
REFLY_TRANSIT_MARGIN = 0.3  # m: re-fly transits keep this much more than the APF's clearance
# The pump is on along a re-fly leg where this share of the disc is unsprayed. A leg's swath
# over a gap narrower than itself sprays the rest twice; missed and over-sprayed area weigh
# the same. Measured over 0.5-0.9 on the four example fields (paper, e2e, many-obstacles, L):
# 0.7 lowered missed + over-sprayed on each (paper 2.31 -> 2.15 %, e2e 2.55 -> 2.30 %).
REFLY_GAIN = 0.7
# The pump keeps off while a drone is more than this share of the spray radius off its line.
# With gap re-fly it was 0.3 while a blocked drone went round at full speed, 3 m out: a clean
# gap the full swath wide, re-flown on the line, beat a sliver. Going round close at the
# bypass speed, the drone leaves its line for a few metres only. Measured 0.3 -> 0.5 on the
# four example fields (missed + over-sprayed): e2e 0.77 -> 0.71 % (missed 0.61 -> 0.34 %),
# L 1.10 -> 1.08 %, many-obstacles 2.30 -> 2.28 %, paper 1.53 -> 1.60 % but its plan 36 s
# shorter (fewer re-fly legs); so one rule serves with and without re-fly.
TRACK_SHARE = 0.5
REFLY_CONTOUR_OFFSET = 0.05  # m: contour legs run this far outside the straight legs' keep-off
REFLY_MAX_DELAY_S = 120.0  # s: a re-fly drone waits at most this long for another to pass
FILL_GAIN = 0.5  # share of a spray disc unsprayed before an off-lane pump is switched on …
FILL_OVERLAP = 0.3  # … and the most of it already sprayed
ACCEL_SLACK = 1.1  # braking alone may ask a little more than a_max; beyond this a plan fails
# Where the formation's flight would need more than that, the route is flown again with the
# reference speed capped around the spot (from SLOW_BEFORE m before it to SLOW_AFTER m past
# it) at SLOW_FACTOR of the fastest it is flown there, lowered so each round, at most
# SLOW_RETRIES times.
SLOW_FACTOR = 0.6
SLOW_BEFORE, SLOW_AFTER = 30.0, 10.0  # m of route
SLOW_RETRIES = 3
YAW_RATE = math.radians(45.0)  # rad/s, PX4's MPC_YAWRAUTO_MAX default
TAKEOFF_SPEED = 1.5  # m/s, PX4's MPC_TKO_SPEED default, for the predicted operation time
LAND_SPEED = 0.7  # m/s, PX4's MPC_LAND_SPEED default

# The paper's simulation values (its Table 1: ρ0 = 0.5 m, R_p = 15 m); everything else keeps
# our defaults. The paper's drones are points: its preset gets a clearance of 0.3 m only (not
# in the paper), so that the comparison stays about ρ0 and not about the drone's size.
PAPER_APF = {"rho0": 0.5, "formation_radius": 15.0, "clearance": 0.3}
# The bypass speed (``ApfParams.bypass_radius``) stays on under the preset, as the braking
# envelope does: both are ours, about flying the paths, not the paper's field.


class PlanningError(RuntimeError):
    """The planner could not produce a safe plan; the message says what failed where."""


@dataclass(frozen=True)
class Route:
    """The band centre's path, sampled every ROUTE_DS metres."""

    xy: np.ndarray  # (S, 2)
    s: np.ndarray  # (S,)
    tangent: np.ndarray  # (S, 2)
    curvature: np.ndarray  # (S,) 1/m, signed: positive turning left (counter-clockwise)
    lane: np.ndarray  # (S,) lane index, −1 on connectors
    turns: int


def effective_apf(params: PlanParams) -> ApfParams:
    """The APF gains in force: the preset's values over the given ones."""
    if params.apf_preset == "paper":
        return params.apf.model_copy(update=PAPER_APF)
    return params.apf


def _line(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(1, math.ceil(float(np.hypot(*(b - a))) / ROUTE_DS))
    return a + np.linspace(0.0, 1.0, n + 1)[:, None] * (b - a)


def _semicircle(end: np.ndarray, start: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Arc from ``end`` to ``start`` bulging along ``direction`` (unit)."""
    centre = 0.5 * (end + start)
    r = 0.5 * float(np.hypot(*(start - end)))
    a = (end - centre) / max(r, 1e-9)
    n = max(4, math.ceil(math.pi * r / ROUTE_DS))
    phi = np.linspace(0.0, math.pi, n + 1)[:, None]
    return centre + r * (np.cos(phi) * a + np.sin(phi) * direction)


def build_route(lanes: LanePlan, run_in: float = 0.0) -> Route:
    """Join the lanes into one path and resample it uniformly in arc length.

    ``run_in`` metres are added before the first lane and after the last, along them, so the
    formation is at spray speed when it reaches the first sprayed metre and still at speed at
    the last.
    """
    pieces: list[np.ndarray] = []
    tags: list[np.ndarray] = []
    turns = 0
    seq = lanes.lanes
    if run_in > 0 and seq:
        a, b = np.array(seq[0].start), np.array(seq[0].end)
        u = (b - a) / max(float(np.hypot(*(b - a))), 1e-9)
        lead = _line(a - run_in * u, a)[:-1]
        pieces.append(lead)
        tags.append(np.full(len(lead), -1))
    for j, lane in enumerate(seq):
        a, b = np.array(lane.start), np.array(lane.end)
        pts = _line(a, b)
        pieces.append(pts)
        tags.append(np.full(len(pts), j))
        if j + 1 < len(seq):
            nxt = seq[j + 1]
            s2 = np.array(nxt.start)
            u = (b - a) / max(float(np.hypot(*(b - a))), 1e-9)
            along = float(np.dot(s2 - b, u))
            if nxt.cell == lane.cell and abs(nxt.band - lane.band) == 1 and abs(along) < 1e-6:
                conn = _semicircle(b, s2, u)
            else:
                conn = _line(b, s2)
            turns += 1
            pieces.append(conn[1:-1])
            tags.append(np.full(len(conn) - 2, -1))
    if run_in > 0 and seq:
        a, b = np.array(seq[-1].start), np.array(seq[-1].end)
        u = (b - a) / max(float(np.hypot(*(b - a))), 1e-9)
        tail = _line(b, b + run_in * u)[1:]
        pieces.append(tail)
        tags.append(np.full(len(tail), -1))
    return resample_route(np.concatenate(pieces), np.concatenate(tags), turns)


def resample_route(raw: np.ndarray, tag: np.ndarray, turns: int = 0) -> Route:
    """A polyline (P, 2) with lane tags (P,) as a Route resampled every ROUTE_DS metres."""
    seg = np.hypot(*np.diff(raw, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    raw, tag = raw[keep], tag[keep]
    s_raw = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(raw, axis=0).T))])
    total = float(s_raw[-1])
    n = max(2, math.ceil(total / ROUTE_DS) + 1)
    s = np.linspace(0.0, total, n)
    xy = np.column_stack([np.interp(s, s_raw, raw[:, 0]), np.interp(s, s_raw, raw[:, 1])])
    # A resampled point belongs to a lane if both raw neighbours do.
    idx = np.clip(np.searchsorted(s_raw, s, side="right") - 1, 0, len(s_raw) - 2)
    lane = np.where(tag[idx] == tag[idx + 1], tag[idx], -1)
    lane[-1] = tag[-1]
    lane[0] = tag[0]
    d = np.gradient(xy, axis=0)
    tangent = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    ds = s[1] - s[0] if n > 1 else 1.0
    curvature = np.gradient(heading) / ds
    return Route(xy=xy, s=s, tangent=tangent, curvature=curvature, lane=lane, turns=turns)


PROFILE_SHARE = 0.65  # a_t, a_n ≤ 0.65·a_max: |a| ≤ 0.92·a_max, slack for κ's sampling


def speed_profile(
    route: Route, v_max: float, a_max: float, cap: np.ndarray | None = None
) -> np.ndarray:
    """Fastest speed along the route within v_max, a_t and a_n (both ≤ PROFILE_SHARE·a_max),
    and within ``cap`` (per route sample) where given.

    Both limits are applied sample by sample, so where a lane meets a turn the two add up over
    one sample; the share keeps the sum under a_max.
    """
    a_part = PROFILE_SHARE * a_max
    # Curvature grown by two samples each way: a turn's speed is reached before it begins,
    # so braking into it and turning do not fall in the same step.
    k = np.abs(route.curvature)
    k = np.max(np.stack([np.roll(k, r) for r in (-2, -1, 0, 1, 2)]), axis=0)
    lim = np.minimum(v_max, np.sqrt(a_part / np.maximum(k, 1e-9))) ** 2
    if cap is not None:
        lim = np.minimum(lim, cap**2)
    lim[0] = lim[-1] = 0.0
    ds = route.s[1] - route.s[0]
    i = np.arange(len(lim))
    ramp = 2.0 * a_part * ds * i
    fwd = ramp + np.minimum.accumulate(lim - ramp)
    bwd = (ramp + np.minimum.accumulate(lim[::-1] - ramp))[::-1]
    return np.sqrt(np.maximum(np.minimum(fwd, bwd), 0.0))


def fly_path(
    pts: np.ndarray, speed: float, a_max: float, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rest-to-rest along a polyline (P, 2) under the plan's speed profile: positions,
    velocities and accelerations every ``dt`` after the start (the start itself excluded, as
    it is the previous piece's last sample)."""
    route = resample_route(np.asarray(pts, float), np.full(len(pts), -1))
    v = speed_profile(route, speed, a_max)
    ds = route.s[1] - route.s[0]
    tau = np.concatenate([[0.0], np.cumsum(2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9))])
    times = dt * np.arange(1, max(1, math.ceil(tau[-1] / dt - 1e-9)) + 1)
    s, sp, a_t = profile_at(times, route, v, tau)
    a_t = np.where(times >= tau[-1], 0.0, a_t)  # at rest at the end
    xy, tan, _ = _route_at(route, s)
    k = np.minimum((s / ds).astype(int), len(route.s) - 1)
    acc = a_t[:, None] * tan + (sp**2 * route.curvature[k])[:, None] * perp(tan)
    return xy, sp[:, None] * tan, acc


def build_obstacles(field: Field, clearance: float) -> Obstacles:
    """The field's obstacles grown by the clearance, as APF force terms."""
    centres, radii = field.circles()
    return Obstacles(
        centers=centres,
        radii=radii + clearance,
        polygons=tuple(o.polygon for o in field.obstacles if isinstance(o, PolygonObstacle)),
        poly_clearance=clearance,
    )


def apf_config(params: PlanParams, spacing: float | None = None) -> ApfConfig:
    """The APF configuration for a plan's parameters (preset applied); ``spacing``: of the
    neighbours' slots (default one swath)."""
    apf = effective_apf(params)
    spacing = params.swath if spacing is None else spacing
    if spacing <= apf.separation * 1.05:
        raise PlanningError(
            f"spray radius {params.spray_radius} m puts neighbouring drones {spacing:.2f} m "
            f"apart, not more than the separation minimum {apf.separation} m"
        )
    return ApfConfig(
        a1=apf.a1,
        a2=apf.a2,
        formation_radius=apf.formation_radius,
        b=apf.b,
        rho0=apf.rho0,
        mu=apf.mu,
        loop_floor=apf.loop_floor,
        separation=apf.separation,
        # The repulsion between drones must not reach a neighbour sitting on its slot, or no
        # drone ever settles there.
        separation_rho=min(apf.separation_rho, 0.9 * (spacing - apf.separation)),
        b_sep=apf.b_sep,
        gain=1.0 / apf.formation_mass,
        v_max=params.v_max,
        a_max=params.max_accel,
        bypass_speed=bypass_speed(params),
    )


def bypass_speed(params: PlanParams) -> float:
    """How fast a drone whose lane an obstacle blocks may go round it [m/s]: the speed at
    which it turns on ``bypass_radius`` within the profile's a_n (inf: no limit), but never
    below ``REFLY_RUN_IN_SPEED`` × the pump's speed floor: the whole formation flies the
    stretch at it, and its neighbours keep spraying there."""
    radius = effective_apf(params).bypass_radius
    if radius <= 0:
        return math.inf
    turn = math.sqrt(PROFILE_SHARE * params.max_accel * radius)
    return min(params.speed, max(turn, REFLY_RUN_IN_SPEED * pump_speed_floor(params)))


@dataclass(frozen=True)
class Flight:
    """The formation in time at the output step: reference, slots and APF-flown drones."""

    t: np.ndarray  # (K,)
    s: np.ndarray  # (K,) route arc length of the reference
    ref_xy: np.ndarray  # (K, 2)
    lane: np.ndarray  # (K,) last lane the reference reached, −1 before the first
    slots: np.ndarray  # (K, N, 2)
    pos: np.ndarray  # (K, N, 2)
    vel: np.ndarray  # (K, N, 2)
    acc: np.ndarray  # (K, N, 2)


def _at_grid(values: np.ndarray, s: np.ndarray, ds: float) -> np.ndarray:
    """``np.interp(s, route.s, values)`` on the route's uniform grid, without the search."""
    f = np.clip(s / ds, 0.0, len(values) - 1.0)
    i = np.minimum(f.astype(int), len(values) - 2)
    w = f - i
    return values[i] * (1.0 - w) + values[i + 1] * w


def _route_at(route: Route, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, unit tangent and lane tag of the route at arc lengths ``s``."""
    ds = route.s[1] - route.s[0]
    f = np.clip(np.asarray(s, float) / ds, 0.0, len(route.s) - 1.0)
    i = np.minimum(f.astype(int), len(route.s) - 2)
    w = (f - i)[..., None]
    xy = route.xy[i] * (1 - w) + route.xy[i + 1] * w
    # The sample tangents interpolated like the positions: smooth, and over each segment on
    # average along its chord, so velocities stay consistent with the positions.
    tangent = route.tangent[i] * (1 - w) + route.tangent[i + 1] * w
    tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-12)
    return xy, tangent, route.lane[i]


@dataclass(frozen=True)
class SlotReach:
    """Where along the route each slot meets obstacles (precomputed once per plan)."""

    windows: list[tuple[float, float]]  # arc-length intervals where the APF can act
    next_free: np.ndarray  # (S, N) route index of the slot's next point outside every obstacle


def slot_reach(
    route: Route, v: np.ndarray, slot_off: np.ndarray, obs: Obstacles, cfg: ApfConfig, dt: float
) -> SlotReach:
    """APF windows and, per drone, the next route point whose slot is clear of obstacles.

    A window covers the route where some slot is within reach of an obstacle: its repulsive
    zone (with margin) or its braking envelope. Outside every window the APF leaves every drone
    exactly on its slot. A slot is *blocked* where it lies inside an obstacle grown by the
    clearance; a drone's goal is then the first clear point of its own lane ahead, so it
    works round the obstacle toward where its lane re-emerges instead of at a point it can
    never reach.
    """
    s_count, n = len(route.s), slot_off.shape[0]
    idx = np.arange(s_count)
    if obs.count == 0:
        return SlotReach(windows=[], next_free=np.repeat(idx[:, None], n, axis=1))
    # Obstacle by obstacle, only the route samples that could come within reach of it: the
    # cost grows with the route near obstacles, not with route length × obstacle count.
    a_b = cfg.brake_fraction * cfg.a_max
    reach = float(np.abs(slot_off).max()) + 1.3 * cfg.rho0 + cfg.v_max**2 / (2 * a_b) + 1.0
    hit = np.zeros(s_count, bool)
    for k, (c, r) in enumerate(zip(*obs.bounding_circles(), strict=True)):
        cand = np.nonzero(np.hypot(*(route.xy - c).T) < r + reach)[0]
        if not len(cand):
            continue
        pts = route.xy[cand][:, None, :] + slot_off[None]  # (C, N, 2)
        d, nrm, _ = obs.subset(k).distances(pts)  # (C, N, m)
        vel = (v[cand, None] * route.tangent[cand])[:, None, None, :]
        toward = -(nrm * vel).sum(axis=-1)
        allowed = envelope(d - D_STOP, a_b, dt)
        near = (d < cfg.rho0 * 1.3) | (toward > 0.9 * allowed)
        hit[cand] |= near.any(axis=(1, 2))
    blocked = blocked_slots(route, slot_off, obs)
    free_idx = np.where(blocked, s_count - 1, idx[:, None])
    next_free = np.minimum.accumulate(free_idx[::-1], axis=0)[::-1]

    edges = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
    on, off = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    margin = 1.0
    windows: list[tuple[float, float]] = []
    for a, b in zip(on, off, strict=True):
        sa = max(route.s[a] - margin, 0.0)
        sb = min(route.s[min(b, s_count - 1)] + margin, route.s[-1])
        if windows and sa <= windows[-1][1]:
            windows[-1] = (windows[-1][0], sb)
        else:
            windows.append((sa, sb))
    return SlotReach(windows=windows, next_free=next_free)


def blocked_slots(route: Route, slot_off: np.ndarray, obs: Obstacles) -> np.ndarray:
    """(S, N): whether each drone's slot at each route sample lies inside an obstacle grown
    by the clearance (only the samples within reach of an obstacle are measured)."""
    blocked = np.zeros((len(route.s), slot_off.shape[0]), bool)
    reach = float(np.abs(slot_off).max()) + 1.0
    for k, (c, r) in enumerate(zip(*obs.bounding_circles(), strict=True)):
        cand = np.nonzero(np.hypot(*(route.xy - c).T) < r + reach)[0]
        if len(cand):
            d, _, _ = obs.subset(k).distances(route.xy[cand][:, None, :] + slot_off[None])
            blocked[cand] |= (d < 0.0).any(axis=2)
    return blocked


@dataclass(frozen=True)
class WindowFlight:
    """One APF window flown from an on-slot start at ``s_start``: samples every dt."""

    s_start: float
    s: np.ndarray  # (K,) reference arc length after each sample step
    pos: np.ndarray  # (K, N, 2)
    vel: np.ndarray  # (K, N, 2)
    acc: np.ndarray  # (K, N, 2)

    @property
    def s_end(self) -> float:
        return float(self.s[-1])


def trim_route(route: Route, slot_off: np.ndarray, obs: Obstacles, cfg: ApfConfig) -> Route:
    """The route without its ends where a slot lies in an obstacle's repulsive zone.

    The formation starts and ends at rest on its slots; a slot at rest inside a zone is a
    goal the drone can only hover near, never reach. So the route begins at its first point
    with every slot clear of every zone, and ends at its last.
    """
    if obs.count == 0:
        return route
    clear = np.ones(len(route.s), bool)
    reach = float(np.abs(slot_off).max()) + 1.3 * cfg.rho0 + 1.0
    for k, (c, r) in enumerate(zip(*obs.bounding_circles(), strict=True)):
        cand = np.nonzero(np.hypot(*(route.xy - c).T) < r + reach)[0]
        if len(cand):
            d, _, _ = obs.subset(k).distances(route.xy[cand][:, None, :] + slot_off[None])
            clear[cand] &= (d >= 1.3 * cfg.rho0).all(axis=(1, 2))
    if not clear.any() or (clear[0] and clear[-1]):
        return route
    i0, i1 = int(np.argmax(clear)), len(clear) - 1 - int(np.argmax(clear[::-1]))
    sl = slice(i0, i1 + 1)
    return Route(
        xy=route.xy[sl],
        s=route.s[sl] - route.s[i0],
        tangent=route.tangent[sl],
        curvature=route.curvature[sl],
        lane=route.lane[sl],
        turns=route.turns,
    )


def fly_windows(
    windows: list[tuple[float, float]],
    route: Route,
    v: np.ndarray,
    slot_off: np.ndarray,
    next_free: np.ndarray,
    obs: Obstacles,
    cfg: ApfConfig,
    dt: float,
    max_lag: float = 3.0,
    free_lag: float = 0.5,
    max_seconds: float = 600.0,
) -> list[WindowFlight]:
    """Fly every APF window at once, as independent formations of one batch.

    Each window starts with the formation on its slots at profile speed (as every window
    ends that way, the windows do not depend on one another) and ends once every drone is
    back on its slot and the reference back on the profile, past the window's end.

    Inside a window the reference speed is scaled by
    ``g = clip((max_lag − lag)/(max_lag − free_lag), 0, 1)``, ``lag`` the worst along-track
    lag of a drone behind its (unblocked) slot, and changes by at most ``a_max/√2`` per
    second: the formation waits for a drone working round an obstacle instead of leaving it
    to chase its slot across the field.

    A drone whose slot is blocked (inside an obstacle grown by the clearance) aims instead at
    a run-out beyond where its lane leaves the obstacle, so it rejoins the lane at a shallow
    angle; that goal never moves backwards, so it waits there for its slot rather than turning
    back to meet it; and it does not hold the formation back. It commands no more than the
    bypass speed (``bypass_speed``; the reference is slowed to it there, ``bypass_cap``): at
    the spray speed it could turn no tighter than v²/a_n (12 m at 4 m/s), went round 3 m out
    from the grown obstacle and met its line again 10 m past it, leaving a gap a swath wide.
    """
    b_count, n = len(windows), slot_off.shape[0]
    if b_count == 0:
        return []
    a_t = PROFILE_SHARE * cfg.a_max
    ds = route.s[1] - route.s[0]
    last = len(route.s) - 1
    s_end_route = float(route.s[-1])
    runout = math.ceil(RUNOUT / ds)
    s = np.array([w[0] for w in windows], float)
    s_stop = np.array([w[1] for w in windows], float)
    sdot = np.interp(s, route.s, v)
    xy, tan, _ = _route_at(route, s)
    state = new_state(
        xy[:, None, :] + slot_off[None],
        (sdot[:, None] * tan)[:, None, :] * np.ones((1, n, 1)),
        obs.count,
    )
    if apf.USE_JIT and (jit := apf._jit()) is not None:
        f = np.ascontiguousarray
        S, P, V, A, done_at, s_fin, p_fin = jit.fly_windows_loop(
            f(s, float), f(s_stop, float), f(sdot, float), f(route.xy, float),
            f(route.tangent, float), float(ds), s_end_route, f(v, float), f(slot_off, float),
            f(next_free, np.int64), int(runout), float(a_t), float(max_lag), float(free_lag),
            CONVERGED_POS, CONVERGED_VEL, int(max_seconds / dt),
            f(obs.centers.reshape(-1, 2), float), f(obs.radii, float), f(obs._edges, float),
            f(obs._owner, np.int64), f(obs._centroids, float), float(obs.poly_clearance),
            apf._packed(cfg), cfg.use_loop, float(dt), float(cfg.bypass_speed),
        )  # fmt: skip
        if (done_at < 0).any():
            _stuck(int(np.argmax(done_at < 0)), s_fin, p_fin, route, slot_off, obs)
        return _window_flights(windows, done_at, S, P, V, A)
    goal_idx = np.zeros((b_count, n), dtype=int)
    sub = dt
    rec_s, rec_p, rec_v, rec_a = [], [], [], []
    done_at = np.full(b_count, -1)
    xy, tan, _ = _route_at(route, s)
    for k_out in range(int(max_seconds / dt)):
        # Explicit Euler on (s, drones): goals at the start of the step, then both
        # advance, so a drone on its slot stays exactly on it.
        k = np.minimum((s / ds).astype(int), last)
        nxt = next_free[k]  # (B, N)
        want = np.where(nxt > k[:, None], np.minimum(nxt + runout, last), k[:, None])
        np.maximum(goal_idx, want, out=goal_idx)
        blocked = goal_idx > k[:, None]
        slot = xy[:, None, :] + slot_off[None]
        goal = np.where(blocked[..., None], route.xy[goal_idx] + slot_off[None], slot)
        slot_vel = (sdot[:, None] * tan)[:, None, :]
        gvel = np.where(blocked[..., None], 0.0, slot_vel)
        acc = step(state, goal, gvel, obs, cfg, sub, np.where(blocked, cfg.bypass_speed, np.inf))
        behind = np.einsum("bnk,bk->bn", goal - state.p, tan) + (sdot * sub)[:, None]
        lag = np.where(blocked, -np.inf, behind).max(axis=1)
        g = np.clip((max_lag - lag) / (max_lag - free_lag), 0.0, 1.0)
        # The profile one route sample ahead: at a standing start (v = 0 at s = 0) the
        # reference could otherwise never move.
        profile = np.maximum(_at_grid(v, s, ds), _at_grid(v, s + ds, ds))
        sdot = np.minimum(np.maximum(profile * g, sdot - a_t * sub), sdot + a_t * sub)
        sdot = np.minimum(sdot, profile)
        s = np.minimum(s + sdot * sub, s_end_route)
        xy, tan, _ = _route_at(route, s)  # also the next step's start
        slot = xy[:, None, :] + slot_off[None]
        slot_vel = (sdot[:, None] * tan)[:, None, :]
        err_p, err_v = state.p - slot, state.v - slot_vel
        on_slot = ((err_p * err_p).sum(axis=-1) < CONVERGED_POS**2).all(axis=1)
        vel_ok = ((err_v * err_v).sum(axis=-1) < CONVERGED_VEL**2).all(axis=1)
        back = np.abs(sdot - _at_grid(v, s, ds)) < 1e-3
        finished = (done_at < 0) & (s >= s_stop - 1e-9) & on_slot & vel_ok & back
        p_rec, v_rec = state.p.copy(), state.v.copy()
        p_rec[finished], v_rec[finished] = (
            slot[finished],
            np.broadcast_to(slot_vel, slot.shape)[finished],
        )
        rec_s.append(s.copy())
        rec_p.append(p_rec)
        rec_v.append(v_rec)
        rec_a.append(acc)
        done_at[finished] = k_out
        if (done_at >= 0).all():
            break
    else:
        _stuck(int(np.argmax(done_at < 0)), s, state.p, route, slot_off, obs)
    S, P, V, A = (np.stack(r) for r in (rec_s, rec_p, rec_v, rec_a))
    return _window_flights(windows, done_at, S, P, V, A)


def _window_flights(
    windows: list[tuple[float, float]],
    done_at: np.ndarray,
    S: np.ndarray,
    P: np.ndarray,
    V: np.ndarray,
    A: np.ndarray,
) -> list[WindowFlight]:
    """Each window's records up to the step it finished on."""
    return [
        WindowFlight(
            s_start=windows[b][0],
            s=S[: done_at[b] + 1, b],
            pos=P[: done_at[b] + 1, b],
            vel=V[: done_at[b] + 1, b],
            acc=A[: done_at[b] + 1, b],
        )
        for b in range(len(windows))
    ]


def _stuck(
    stuck: int, s: np.ndarray, p: np.ndarray, route: Route, slot_off: np.ndarray, obs: Obstacles
) -> None:
    """Raise the PlanningError naming the drone of window ``stuck`` that did not get round."""
    xy_stuck, _, _ = _route_at(route, s[stuck : stuck + 1])
    slot = xy_stuck[0] + slot_off
    drone = int(np.argmax(np.linalg.norm(p[stuck] - slot, axis=1)))
    d, _, centre = obs.distances(p[stuck, drone][None])
    j = int(np.argmin(d[0]))
    raise PlanningError(
        f"the formation is stuck near s = {s[stuck]:.1f} m of the route (at "
        f"{xy_stuck[0, 0]:.1f}, {xy_stuck[0, 1]:.1f}): drone {drone} at "
        f"({p[stuck, drone, 0]:.1f}, {p[stuck, drone, 1]:.1f}) cannot get round "
        f"the obstacle at ({centre[0, j, 0]:.1f}, {centre[0, j, 1]:.1f})"
    )


def fly_formation(
    route: Route,
    v: np.ndarray,
    slot_off: np.ndarray,
    obs: Obstacles,
    cfg: ApfConfig,
    dt: float,
) -> Flight:
    """Fly the formation along the route: analytic where nothing acts, APF where it does.

    Windows are flown all at once (``fly_windows``), then laid into one timeline: the profile
    ``t = τ(s) + offset`` between them, each window's samples from the analytic sample just
    before its start (resampled onto that sample grid), the offset growing by each window's
    delay. Windows that overrun the next one's start are merged and flown again.
    """
    n = slot_off.shape[0]
    ds = route.s[1] - route.s[0]
    dtau = 2.0 * ds / np.maximum(v[:-1] + v[1:], 1e-9)
    tau = np.concatenate([[0.0], np.cumsum(dtau)])  # profile time at each route sample
    s_end = float(route.s[-1])
    h = APF_STEP  # the APF integrates at its own step; its samples are resampled onto dt
    reach = slot_reach(route, v, slot_off, obs, cfg, h)

    windows = list(reach.windows)
    while True:
        flown = fly_windows(windows, route, v, slot_off, reach.next_free, obs, cfg, h)
        merged, overlap = [], False
        for w, f in zip(windows, flown, strict=True):
            if merged and w[0] < merged[-1][2]:
                merged[-1] = (merged[-1][0], max(merged[-1][1], w[1]), max(merged[-1][2], f.s_end))
                overlap = True
            else:
                merged.append((w[0], w[1], f.s_end))
        if not overlap:
            break
        windows = [(a, b) for a, b, _ in merged]

    ts, ss, poss, vels, accs = [], [], [], [], []
    t_next, offset = 0.0, 0.0

    def analytic(from_t: float, until_s: float) -> float:
        """Profile samples from time ``from_t`` while s ≤ until_s; returns the next time."""
        t_stop = float(np.interp(until_s, route.s, tau)) + offset
        times = np.arange(from_t, t_stop + 1e-9, dt)
        if len(times):
            s, sp, a_t = profile_at(times - offset, route, v, tau)
            xy, tan, _ = _route_at(route, s)
            k = np.minimum((s / ds).astype(int), len(route.s) - 1)
            # Exact acceleration of the profile: a_t along the path, v²κ across it.
            acc = a_t[:, None] * tan + (sp**2 * route.curvature[k])[:, None] * perp(tan)
            ts.append(times)
            ss.append(s)
            poss.append(xy[:, None, :] + slot_off[None])
            vels.append(np.repeat((sp[:, None] * tan)[:, None, :], n, axis=1))
            accs.append(np.repeat(acc[:, None, :], n, axis=1))
            return float(times[-1]) + dt
        return from_t

    for f in flown:
        t_next = analytic(t_next, f.s_start)
        # The window's own clock: its start state sits between two output samples, at
        # t0 = τ(s_start) + offset; its samples follow every dt from there.
        t0 = float(np.interp(f.s_start, route.s, tau)) + offset
        w_t = t0 + h * np.arange(1, len(f.s) + 1)
        times = np.arange(t_next, w_t[-1] + 1e-9, dt)
        grid_s = np.concatenate([[f.s_start], f.s])
        grid_t = np.concatenate([[t0], w_t])
        xy0, tan0, _ = _route_at(route, np.array([f.s_start]))
        v0 = float(np.interp(f.s_start, route.s, v))
        p_all = np.concatenate([xy0[:, None, :] + slot_off[None], f.pos])
        v_all = np.concatenate([np.repeat((v0 * tan0)[:, None, :], n, axis=1), f.vel])
        # Central differences of the flown velocities: the step's own (v_new − v_old)/h
        # belongs half a step earlier than the state it ends in.
        a_all = np.gradient(v_all, h, axis=0)
        ts.append(times)
        ss.append(np.interp(times, grid_t, grid_s))
        poss.append(_interp_uniform(times, t0, h, p_all))
        vels.append(_interp_uniform(times, t0, h, v_all))
        accs.append(_interp_uniform(times, t0, h, a_all))
        t_next = float(times[-1]) + dt if len(times) else t_next
        offset = float(w_t[-1]) - float(np.interp(f.s_end, route.s, tau))
    if not ss or ss[-1][-1] < s_end - 1e-9:
        analytic(t_next, s_end)
    t = np.concatenate(ts)
    s = np.concatenate(ss)
    pos = np.concatenate(poss)
    vel = np.concatenate(vels)
    acc = np.concatenate(accs)
    ref_xy, _, lane_at = _route_at(route, s)
    idx = np.where(lane_at >= 0, np.arange(len(t)), -1)
    last = np.maximum.accumulate(idx)
    lane = np.where(last >= 0, lane_at[np.maximum(last, 0)], -1)
    slots = ref_xy[:, None, :] + slot_off[None]
    return Flight(t=t, s=s, ref_xy=ref_xy, lane=lane, slots=slots, pos=pos, vel=vel, acc=acc)


def fly_slowing_where_needed(
    route: Route, slot_off: np.ndarray, obs: Obstacles, cfg: ApfConfig, params: PlanParams
) -> Flight:
    """``fly_formation`` at the route's speed profile, slowed where the flight needs more
    than a_max.

    A drone working round an obstacle can stop short while the one behind it follows its
    slot; keeping the separation then asks more braking than a_max (seen on 1 of 2,400
    random fields: drones in file on a turn, a tree on the turn). A slower approach asks
    less. So the reference speed is capped around each such spot (``SLOW_*``) and the
    whole route flown again, the cap lowered each round; what still needs too much is left
    to the plan's own check, which refuses it.
    """
    cap = bypass_cap(route, slot_off, obs, cfg)
    v = speed_profile(route, params.speed, params.max_accel, cap)
    for attempt in range(SLOW_RETRIES + 1):
        flight = fly_formation(route, v, slot_off, obs, cfg, params.dt)
        over = (np.linalg.norm(flight.acc, axis=-1) > params.max_accel * ACCEL_SLACK).any(axis=1)
        if not over.any() or attempt == SLOW_RETRIES:
            return flight
        near = np.zeros(len(route.s), bool)
        for s_bad in np.unique(np.round(flight.s[over])):
            near |= (route.s > s_bad - SLOW_BEFORE) & (route.s < s_bad + SLOW_AFTER)
        # SLOW_FACTOR of the fastest the stretch is flown now, so every round slows it
        cap[near] = np.minimum(cap[near], SLOW_FACTOR * v[near].max())
        v = speed_profile(route, params.speed, params.max_accel, cap)
    return flight  # pragma: no cover - the loop returns


def bypass_cap(route: Route, slot_off: np.ndarray, obs: Obstacles, cfg: ApfConfig) -> np.ndarray:
    """Per route sample, the reference speed cap [m/s] where a slot is blocked (and
    ``BYPASS_MARGIN`` m either side): the bypass speed there, inf elsewhere. The blocked drone
    goes round at that speed (``fly_windows``) and the formation with it, so it neither
    chases its slot afterwards nor holds the others in the obstacle's zone."""
    cap = np.full(len(route.s), np.inf)
    if obs.count == 0 or not math.isfinite(cfg.bypass_speed):
        return cap
    blocked = blocked_slots(route, slot_off, obs).any(axis=1)
    if blocked.any():
        ds = route.s[1] - route.s[0]
        w = math.ceil(BYPASS_MARGIN / ds)
        near = ndimage.binary_dilation(blocked, np.ones(2 * w + 1, bool))
        cap[near] = cfg.bypass_speed
    return cap


def profile_at(
    times: np.ndarray, route: Route, v: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, speed and tangential acceleration of the speed profile at ``times``.

    Between route samples the profile has constant acceleration ``(v²ᵢ₊₁ − v²ᵢ)/(2·ds)``
    (that is what ``τ`` was built from), so position and speed are exact and consistent.
    """
    i = np.clip(np.searchsorted(tau, times, side="right") - 1, 0, len(tau) - 2)
    ds = route.s[1] - route.s[0]
    a = (v[i + 1] ** 2 - v[i] ** 2) / (2.0 * ds)
    tt = np.clip(times - tau[i], 0.0, tau[i + 1] - tau[i])
    s = route.s[i] + v[i] * tt + 0.5 * a * tt**2
    return s, v[i] + a * tt, a


def _interp_uniform(times: np.ndarray, t0: float, h: float, values: np.ndarray) -> np.ndarray:
    """Linear interpolation at ``times`` of (G, …) ``values`` sampled at t0 + h·k, clamped
    at both ends (``np.interp`` row by row, without its search)."""
    f = np.clip((times - t0) / h, 0.0, len(values) - 1.0)
    i = np.minimum(f.astype(int), len(values) - 2)
    w = (f - i).reshape(-1, *([1] * (values.ndim - 1)))
    return values[i] * (1.0 - w) + values[i + 1] * w


def spray_flags(
    pos: np.ndarray,
    vel: np.ndarray,
    ref_lane: np.ndarray,
    lanes: LanePlan,
    lateral: np.ndarray,
    sprayable: shapely.Geometry,
    tolerance: float,
    radius: float,
    min_speed: float = PUMP_SPEED_FLOOR,
) -> np.ndarray:
    """(K, N) pump state by the rule in the module docstring; off below ``min_speed``.

    A drone whose swath lies (all but 10 % of a radius) inside a strip another band sprays
    keeps its pump off there: where, at the drone's place along the lane, that band's lines
    over its swath are in the sprayable region. Where one of them is not (the other band's
    line leaves the field at a notch, or crosses an obstacle's or a hole's buffer) the drone
    sprays: the strip between the edge and the other band's last line inside went dry.
    """
    k, n, _ = pos.shape
    if not lanes.lanes:
        return np.zeros((k, n), bool)
    lane_xy = lanes.to_lane_frame(pos)  # (K, N, 2)
    starts = lanes.to_lane_frame(np.array([ln.start for ln in lanes.lanes]))
    ends = lanes.to_lane_frame(np.array([ln.end for ln in lanes.lanes]))
    spans = np.array([ln.spray_span for ln in lanes.lanes])
    fresh = np.array([ln.fresh for ln in lanes.lanes])
    j = np.maximum(ref_lane, 0)
    on_lane = ref_lane >= 0
    centre_y = starts[j, 1]  # (K,)
    direction = np.sign(ends[j, 0] - starts[j, 0])  # (K,) ±1 in x'
    x, y = lane_xy[..., 0], lane_xy[..., 1]
    vx_lane = lanes.to_lane_frame(vel)[..., 0]
    speed = np.linalg.norm(vel, axis=-1)
    line = centre_y[:, None] + lateral[None, :]  # (K, N) y' of each drone's own lane line
    ok = (
        on_lane[:, None]
        & (x >= spans[j, 0][:, None] - 1e-6)
        & (x <= spans[j, 1][:, None] + 1e-6)
        & (np.abs(y - line) <= tolerance)
        & (vx_lane * direction[:, None] >= 0.9 * speed)
        & (speed > min_speed)
    )
    # the swaths' designed overlap (PlanParams.swath_overlap_m): a line the previous band
    # sprayed reaches that far (half of it) into the next band's strip, and is still stale
    overlap = max(0.0, 2 * radius - float(np.diff(np.sort(lateral)).min())) if n > 1 else 0.0
    fresh_ok = (
        np.minimum(line + radius, fresh[j, 1][:, None])
        - np.maximum(line - radius, fresh[j, 0][:, None])
        > 0.1 * radius + overlap / 2
    )
    stale = ok & ~fresh_ok
    if stale.any():
        fresh_ok[stale] = _other_band_misses(
            np.nonzero(stale), x, line, fresh[j, 0], lanes, lateral, sprayable, radius, overlap
        )
    ok &= fresh_ok
    if ok.any():  # the region test only where the lane rule lets the pump on
        cand = np.nonzero(ok)
        pts = pos[cand]
        inside = shapely.contains_xy(sprayable, pts[:, 0], pts[:, 1])
        # A drone line along the field's edge is in the field: within ON_EDGE of the region
        # counts (the drone settling onto that line from a few cm outside; float noise of a
        # rotated field), as the line a hair inside does; testing the interior alone
        # switched such a line off and left the strip between it and its neighbour dry.
        if not inside.all():
            out = np.nonzero(~inside)[0]
            inside[out] = shapely.distance(sprayable, shapely.points(pts[out])) <= ON_EDGE
        ok[cand] = inside
    return ok


def _other_band_misses(
    idx: tuple[np.ndarray, np.ndarray],
    x: np.ndarray,
    line: np.ndarray,
    fresh_lo: np.ndarray,
    lanes: LanePlan,
    lateral: np.ndarray,
    sprayable: shapely.Geometry,
    radius: float,
    designed_overlap: float = 0.0,
) -> np.ndarray:
    """For samples ``idx`` (sample, drone) whose swath lies in the strip another band sprays
    (the band below ``fresh_lo``, the flush last band's overlap): whether, at the sample's
    x', any of that band's lines whose swath overlaps this one is out of the sprayable
    region, so that the strip is not sprayed unless this drone sprays it."""
    ks, ds = idx
    other_centre = fresh_lo[ks] - lanes.band_width / 2  # (S,)
    mine = line[ks, ds]  # (S,)
    others = other_centre[:, None] + lateral[None, :]  # (S, N)
    overlap = 2 * radius - np.abs(others - mine[:, None]) > 0.1 * radius + designed_overlap
    pts = lanes.from_lane_frame(np.stack([np.broadcast_to(x[ks, ds][:, None], others.shape),
                                          others], axis=-1))  # fmt: skip
    flat = pts.reshape(-1, 2)
    inside = shapely.contains_xy(sprayable, flat[:, 0], flat[:, 1])
    if not inside.all():
        out = np.nonzero(~inside)[0]
        inside[out] = shapely.distance(sprayable, shapely.points(flat[out])) <= ON_EDGE
    return (overlap & ~inside.reshape(others.shape)).any(axis=1)


def fill_gaps(
    grid: CoverageGrid,
    pos: np.ndarray,
    vel: np.ndarray,
    flags: np.ndarray,
    sprayable: shapely.Geometry,
    params: PlanParams,
    min_run: int,
) -> np.ndarray:
    """Switch the pump on where a drone off its lane would spray ground nobody else sprays.

    Round obstacles, drones leave their lanes and the lane rule keeps their pumps off; the
    ring round the obstacle and the lane stretches behind it would stay unsprayed. With the
    planned passes stamped on the grid, a pump-off sample (inside the sprayable region,
    moving at half the spray speed or more) is switched on when at least ``FILL_GAIN`` of its
    spray disc is unsprayed and at most ``FILL_OVERLAP`` already sprayed.
    """
    count = passes_per_cell(grid, list(pos.transpose(1, 0, 2)), list(flags.T), params.spray_radius)
    todo = disc_share(grid, grid.sprayable & (count == 0), params.spray_radius)
    done = disc_share(grid, count >= 1, params.spray_radius)
    speed = np.linalg.norm(vel, axis=-1)
    cand = ~flags & (speed >= 0.5 * params.speed)
    if not cand.any():
        return flags
    rc = grid.cell_of(pos[cand])
    ny, nx = grid.shape
    ok = (rc[:, 0] >= 0) & (rc[:, 0] < ny) & (rc[:, 1] >= 0) & (rc[:, 1] < nx)
    r, c = np.clip(rc[:, 0], 0, ny - 1), np.clip(rc[:, 1], 0, nx - 1)
    gain = ok & (todo[r, c] >= FILL_GAIN) & (done[r, c] <= FILL_OVERLAP)
    pts = pos[cand]
    gain &= shapely.contains_xy(sprayable, pts[:, 0], pts[:, 1])
    out = flags.copy()
    out[cand] = gain
    return drop_short_runs(out, min_run)


def disc_share(grid: CoverageGrid, mask: np.ndarray, radius: float) -> np.ndarray:
    """(ny, nx) share of the spray disc of ``radius`` centred on each cell that ``mask`` holds."""
    res = grid.resolution
    rr = int(np.ceil(radius / res))
    yy, xx = np.mgrid[-rr : rr + 1, -rr : rr + 1] * res
    disc = (xx * xx + yy * yy <= radius**2).astype(float)
    disc /= disc.sum()
    return ndimage.convolve(mask.astype(float), disc, mode="constant")


def drop_short_runs(flags: np.ndarray, min_samples: int) -> np.ndarray:
    """Remove on-runs shorter than ``min_samples`` from each column of ``flags``."""
    out = flags.copy()
    if min_samples <= 1:
        return out
    for col in range(flags.shape[1]):
        f = flags[:, col].astype(np.int8)
        edges = np.diff(np.concatenate([[0], f, [0]]))
        on, off = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
        for a, b in zip(on, off, strict=True):
            if b - a < min_samples:
                out[a:b, col] = False
    return out


def segments(t: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """(t_on, t_off) intervals of one drone's pump: first to last pump-on sample of each run."""
    f = flags.astype(np.int8)
    edges = np.diff(np.concatenate([[0], f, [0]]))
    on, off = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(on, off, strict=True) if b - a > 1]


def sprayable_region(
    field: Field, buffer: float, spray_radius: float = 0.0, wind_from_deg: float | None = None
) -> shapely.Geometry:
    """Where a drone's centre may be with the pump on.

    The field minus obstacle footprints grown by ``buffer``, and minus holes and the
    sensitive edges' downwind buffers (``Field.drift_zone``) grown by ``buffer`` plus the
    spray radius: those are no-spray zones (a pond, a garden, a stream's bank), so no part of
    the swath may land in them, while spray reaching a tree trunk does no harm.
    """
    holes = list(field.holes)
    cut = [o.footprint.buffer(buffer) for o in field.obstacles]
    cut += [h.buffer(buffer + spray_radius) for h in holes]
    if field.sensitive:
        cut.append(field.drift_zone(wind_from_deg, grow=buffer + spray_radius))
    region = field.boundary.difference(shapely.union_all(cut)) if cut else field.boundary
    shapely.prepare(region)
    return region


def obstacle_clearance(field: Field, pos: np.ndarray) -> np.ndarray:
    """Distance [m] from each point (…, 2) to the nearest obstacle footprint (inf if none)."""
    flat = np.ascontiguousarray(pos.reshape(-1, 2), dtype=float)
    best = np.full(len(flat), np.inf)
    circles = [o for o in field.obstacles if isinstance(o, CircleObstacle)]
    if circles:
        centers = np.array([o.center for o in circles], float).reshape(-1, 2)
        radii = np.array([o.radius for o in circles], float)
        if apf.USE_JIT and (jit := apf._jit()) is not None:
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
    if apf.USE_JIT and (jit := apf._jit()) is not None:
        d, k, a, b = jit.closest_pair_loop(np.ascontiguousarray(pos[..., :2], dtype=float))
        return float(d), int(k), int(a), int(b)
    iu = np.triu_indices(n, 1)
    d = np.linalg.norm(pos[:, iu[0], :] - pos[:, iu[1], :], axis=-1)  # (K, pairs)
    k, pair = np.unravel_index(int(np.argmin(d)), d.shape)
    return float(d[k, pair]), int(k), int(iu[0][pair]), int(iu[1][pair])


def curvature_metrics(vel: np.ndarray, acc: np.ndarray, moving: float) -> tuple[float, float]:
    """Max curvature |v×a|/|v|³ [1/m] and mean per drone total heading change [rad]."""
    if apf.USE_JIT and (jit := apf._jit()) is not None:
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


def check_dose(params: PlanParams) -> None:
    """A target rate the pump can hold at the spray speed, or a PlanningError saying why not."""
    rate = params.application_rate_l_ha
    if rate is None:
        return
    lo_q, hi_q = params.pump_flow_min_l_min, params.pump_flow_max_l_min
    if lo_q >= hi_q:
        raise PlanningError(
            f"pump flow range {lo_q:g}–{hi_q:g} l/min is empty: the minimum must be below the "
            "maximum"
        )
    need = float(dose.flow_for(rate, params.swath, params.speed))
    lo_v, hi_v = dose.speed_range(rate, params.swath, lo_q, hi_q)
    if not lo_q <= need <= hi_q:
        raise PlanningError(
            f"{rate:g} l/ha over a {params.swath:g} m swath at {params.speed:g} m/s needs "
            f"{need:.2f} l/min; the pump gives {lo_q:g}–{hi_q:g} l/min, so fly between "
            f"{lo_v:.1f} and {hi_v:.1f} m/s or change the rate"
        )


def drone_plans(
    frame: LocalFrame,
    t: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    yaw: np.ndarray,
    flags: np.ndarray,
    k_end: np.ndarray,
    offsets: np.ndarray,
    height: float,
    breaks: list[list[float]] | None = None,
) -> list[DronePlan]:
    """The plan document's drones from the flight's (K, N, …) arrays: drone i's samples end
    at ``k_end[i]`` (its own share), flown at ``height``, with lon/lat through ``frame``."""
    n = pos.shape[1]
    # the columns every drone shares, made once and sliced per drone
    t_all, yaw_all = _r(t, 3), _r(yaw, 4)
    z_all, zeros = [round(float(height), 3)] * len(t), [0.0] * len(t)
    # one projection for every sample of every drone (a lattice: LocalFrame.track_to_lonlat)
    lon_all, lat_all = (
        np.reshape(a, pos.shape[:2]) for a in frame.track_to_lonlat(pos[..., 0], pos[..., 1])
    )
    drones = []
    for i in range(n):
        m = int(k_end[i]) + 1
        k = slice(0, m)  # a drone's samples end when its own share does
        drones.append(
            DronePlan(
                index=i,
                role="leader" if i == 0 else "follower",
                offset=(float(offsets[i, 0]), float(offsets[i, 1])),
                samples=Samples.model_construct(  # built here from floats: no re-validation
                    t=t_all[:m],
                    x=_r(pos[k, i, 0], 4),
                    y=_r(pos[k, i, 1], 4),
                    z=z_all[:m],
                    vx=_r(vel[k, i, 0], 4),
                    vy=_r(vel[k, i, 1], 4),
                    vz=zeros[:m],
                    ax=_r(acc[k, i, 0], 4),
                    ay=_r(acc[k, i, 1], 4),
                    az=zeros[:m],
                    yaw=yaw_all[:m],
                    spray=flags[k, i].tolist(),
                    lon=_r(lon_all[k, i], 8),
                    lat=_r(lat_all[k, i], 8),
                ),
                spray_segments=segments(t[k], flags[k, i]),
                sortie_breaks=[] if breaks is None else [round(b, 3) for b in breaks[i]],
            )
        )
    return drones


def plan_field(field: Field, params: PlanParams | None = None) -> Plan:
    """Plan ``field`` for the fleet in ``params``; raises PlanningError if unsafe."""
    t0 = time.perf_counter()
    params = params or PlanParams()
    check_dose(params)
    apf = effective_apf(params)
    swath = swath_width(params.spray_radius)
    heading = None if params.lane_heading_deg is None else math.radians(params.lane_heading_deg)
    spacing, inset = swath, 0.0
    if params.swath_overlap_m > 0:
        if params.swath_overlap_m >= 0.5 * swath:
            raise PlanningError(
                f"a swath overlap of {params.swath_overlap_m:g} m is half or more of the "
                f"{swath:g} m swath: every strip would be sprayed twice"
            )
        height = field_height(field.boundary, heading, params.headland)
        spacing, inset = fitted_spacing(height, swath, params.swath_overlap_m)
    offsets = formation_offsets(params.drones, spacing)
    lanes = plan_lanes(
        field.boundary,
        band_width(params.drones, spacing),
        heading,
        params.headland,
        line_offsets=offsets[:, 1],
        inset=inset,
    )
    if not lanes.lanes:
        raise PlanningError("the field yields no lanes for this formation")
    c, s = math.cos(lanes.heading), math.sin(lanes.heading)
    fwd, left = np.array([c, s]), np.array([-s, c])
    slot_off = offsets[:, 0:1] * fwd + offsets[:, 1:2] * left  # (N, 2) ENU
    obs = build_obstacles(field, apf.clearance)
    cfg = apf_config(params, spacing)
    run_in = params.speed**2 / (2 * PROFILE_SHARE * params.max_accel)
    if params.headland > 0:
        run_in = min(run_in, params.headland)  # a headland means: stay inside the field
    route = trim_route(build_route(lanes, run_in), slot_off, obs, cfg)
    flight = fly_slowing_where_needed(route, slot_off, obs, cfg, params)
    t, pos, vel, acc = flight.t, flight.pos, flight.vel, flight.acc

    tol = params.spray_track_tolerance or params.spray_radius * TRACK_SHARE
    sprayable = sprayable_region(
        field, params.spray_off_buffer, params.spray_radius, params.wind_from_deg
    )
    flags = spray_flags(
        pos,
        vel,
        flight.lane,
        lanes,
        offsets[:, 1],
        sprayable,
        tol,
        params.spray_radius,
        pump_speed_floor(params),
    )
    min_run = math.ceil(params.min_spray_on / params.dt)
    flags = drop_short_runs(flags, min_run)
    if params.fill_gaps:
        grid = CoverageGrid.from_region(field.sprayable(params.wind_from_deg), COVERAGE_RESOLUTION)
        flags = fill_gaps(grid, pos, vel, flags, sprayable, params, min_run)
    k_end = np.full(params.drones, len(t) - 1)
    if params.refly_gaps:
        t, pos, vel, acc, flags, k_end = with_refly(
            field,
            params,
            apf.clearance,
            lanes,
            offsets[:, 1],
            t,
            pos,
            vel,
            acc,
            flags,
            sprayable,
        )

    point_clearance = obstacle_clearance(field, pos)  # (K, N)
    clearance = float(point_clearance.min())
    separation, k_sep, a_sep, b_sep = closest_pair(pos)
    if clearance < apf.clearance - 0.05:
        k, i = np.unravel_index(int(np.argmin(point_clearance)), point_clearance.shape)
        raise PlanningError(
            f"drone {i} passes {clearance:.2f} m from an obstacle at t={t[k]:.1f} s "
            f"(clearance {apf.clearance} m required)"
        )
    if params.drones > 1 and separation < apf.separation - 0.05:
        x, y = pos[k_sep, a_sep]
        raise PlanningError(
            f"drones {a_sep} and {b_sep} come {separation:.2f} m apart at t={t[k_sep]:.1f} s "
            f"near ({x:.1f}, {y:.1f}) (separation {apf.separation} m required)"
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
    breaks: list[list[float]] = [[] for _ in range(params.drones)]
    added_s = 0.0
    if params.tank_capacity_l is not None or params.battery_capacity_wh is not None:
        for i in range(params.drones):
            k = slice(0, int(k_end[i]) + 1)
            try:
                plan_i = sorties.plan_sorties(
                    t[k], pos[k, i], np.linalg.norm(vel[k, i], axis=-1), flags[k, i], params
                )
            except ValueError as e:
                raise PlanningError(f"drone {i}: {e}") from None
            breaks[i] = plan_i.breaks
            added_s = max(added_s, plan_i.added_s)
    kappa, heading_change = curvature_metrics(vel, acc, moving=0.5)
    path_len = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)
    start_xy, end_xy = pos[0].mean(axis=0), pos[-1].mean(axis=0)
    h = params.spray_height
    operation_time = (
        h / TAKEOFF_SPEED
        + float(np.hypot(*start_xy)) / params.speed
        + float(t[-1])
        + float(np.hypot(*end_xy)) / params.speed
        + h / LAND_SPEED
        + added_s
    )

    yaw = formation_yaw(route, flight.s, params.dt, YAW_RATE)
    yaw = np.concatenate([yaw, np.full(len(t) - len(yaw), yaw[-1])])  # held on re-fly legs
    frame = LocalFrame(*field.origin)
    drones = drone_plans(frame, t, pos, vel, acc, yaw, flags, k_end, offsets, h, breaks)
    metrics = PlanMetrics(
        path_length_m=[round(float(x), 2) for x in path_len],
        max_curvature_per_m=round(kappa, 4),
        total_heading_change_rad=round(heading_change, 3),
        min_obstacle_clearance_m=round(clearance, 3) if math.isfinite(clearance) else None,
        min_separation_m=round(separation, 3) if math.isfinite(separation) else None,
        spray_phase_time_s=round(float(t[-1]), 2),
        predicted_operation_time_s=round(operation_time, 1),
        refill_stops=sum(len(b) for b in breaks),
        sprayable_area_m2=round(float(field.sprayable(params.wind_from_deg).area), 1),
        headland_area_m2=round(lanes.headland_area, 1),
        lane_count=len(lanes.lanes),
        cell_count=lanes.cell_count,
        turn_count=route.turns,
        planning_time_s=round(time.perf_counter() - t0, 4),
    )
    return Plan(
        field_name=field.name,
        origin=Origin(lon=field.origin[0], lat=field.origin[1]),
        boundary=shapely.geometry.mapping(frame.geometry_to_lonlat(field.boundary)),
        params=params,
        lanes=[
            Lane(index=ln.index, cell=ln.cell, start=ln.start, end=ln.end) for ln in lanes.lanes
        ],
        drones=drones,
        metrics=metrics,
        sensitive_edges=[
            SensitiveEdge(
                name=e.name,
                buffer_m=e.buffer_m,
                line=[(round(x, 4), round(y, 4)) for x, y in e.line],
                normals=[(round(float(a), 6) + 0.0, round(float(b), 6) + 0.0) for a, b in nrm],
            )
            for e, nrm in zip(field.sensitive, field.sensitive_normals(), strict=True)
        ],
    )


def share_at(grid: CoverageGrid, share: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """``share`` (ny, nx) at the cells of points ``xy`` (K, 2); 0 outside the grid."""
    rc = grid.cell_of(xy)
    ny, nx = grid.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < ny) & (rc[:, 1] >= 0) & (rc[:, 1] < nx)
    r, c = np.clip(rc[:, 0], 0, ny - 1), np.clip(rc[:, 1], 0, nx - 1)
    return np.where(inside, share[r, c], 0.0)


def lane_lines(heading: float, lane_starts: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """Cross-track offsets (m, along the lanes' left normal) of every drone's line of every
    lane: the strips re-fly legs are cut into."""
    c, s = math.cos(heading), math.sin(heading)
    left = np.array([-s, c])
    pts = lane_starts[:, None, :] + lateral[None, :, None] * left
    return np.unique(np.round(-pts[..., 0] * s + pts[..., 1] * c, 3))


def refly_keep_off(clearance: float) -> float:
    """How far re-fly legs end from an obstacle footprint: where transits may still reach."""
    return clearance + REFLY_TRANSIT_MARGIN + 0.05


def refly_legs(
    field: Field,
    params: PlanParams,
    clearance: float,
    grid: CoverageGrid,
    count: np.ndarray,
    heading: float,
    lines: np.ndarray,
    sprayable: shapely.Geometry,
    min_area: float = 2.0,
    gain: float = REFLY_GAIN,
) -> tuple[list[refly.Leg], np.ndarray]:
    """Re-fly legs over the cells ``count`` (passes per cell on ``grid``) leaves unsprayed:
    lane-line legs on ``lines`` and obstacle contour legs; and the share of a spray disc
    left unsprayed at each cell (``todo``), which decides where their pumps are on."""
    keep_off = refly_keep_off(clearance)
    footprints = field.obstacle_footprints()
    allowed = sprayable.buffer(-1e-3)
    if not footprints.is_empty:
        allowed = allowed.difference(footprints.buffer(keep_off))
    legs = refly.gap_legs(
        grid, count, heading, params.spray_radius, allowed, lines=lines, min_area=min_area
    )
    # the share of the sprayable part of a spray disc left unsprayed, at any point: next to
    # an obstacle or the field's edge much of the disc falls on ground nobody sprays,
    # neither missed nor over-sprayed
    sprayable_share = np.maximum(disc_share(grid, grid.sprayable, params.spray_radius), 1e-9)
    todo = disc_share(grid, grid.sprayable & (count == 0), params.spray_radius) / sprayable_share
    legs += refly.contour_legs(
        [o.footprint for o in field.obstacles],
        keep_off + REFLY_CONTOUR_OFFSET,
        allowed,
        lambda xy: share_at(grid, todo, xy) >= gain,
        first_region=max((lg.region for lg in legs), default=0) + 1,
    )
    return legs, todo


def refly_transits(field: Field, clearance: float) -> refly.Transits:
    """Straight or A* transits between re-fly legs, ``REFLY_TRANSIT_MARGIN`` beyond the
    clearance, over the field's bounds plus 30 m."""
    centres, radii = field.circles()
    minx, miny, maxx, maxy = field.bounds
    margin = 30.0
    return refly.Transits(
        field.obstacle_footprints(),
        clearance + REFLY_TRANSIT_MARGIN,
        (minx - margin, miny - margin, maxx + margin, maxy + margin),
        (centres, radii),
        [o.polygon for o in field.polygon_obstacles()],
    )


def fly_refly(
    start: np.ndarray,
    legs: list[refly.Leg],
    transits: refly.Transits,
    params: PlanParams,
    field: Field | None = None,
    clearance: float = 0.0,
) -> refly.Extension:
    """One drone over its re-fly legs from ``start`` (``refly.fly_legs`` at the plan's
    speeds; contour legs under the planner's curvature-limited profile). Straight legs get
    the run-in that brings the drone to ``REFLY_RUN_IN_SPEED`` × the pump's speed floor at
    the leg's start (and as long a run-out), where that point stays as far from every
    obstacle as the legs' own ends must (``refly_keep_off``) so the transits reach it."""
    run_in, may_fly = refly_run_in(params, field, clearance)
    return refly.fly_legs(
        start,
        legs,
        transits,
        params.speed,
        PROFILE_SHARE * params.max_accel,
        params.dt,
        params.v_max,
        lambda pts, v: fly_path(pts, v, params.max_accel, params.dt),
        run_in=run_in,
        may_fly=may_fly,
    )


def refly_run_in(
    params: PlanParams, field: Field | None, clearance: float
) -> tuple[float, Callable[[np.ndarray], bool] | None]:
    """The run-in [m] of straight re-fly legs and the test of where it may go (None: anywhere)."""
    run_in = (REFLY_RUN_IN_SPEED * pump_speed_floor(params)) ** 2 / (
        2.0 * PROFILE_SHARE * params.max_accel
    )
    if params.headland > 0:
        run_in = min(run_in, params.headland)  # a headland means: stay inside the field
    if field is None or not field.obstacles:
        return run_in, None
    keep_off = refly_keep_off(clearance) - 0.05

    def may_fly(xy: np.ndarray) -> bool:
        return bool(obstacle_clearance(field, np.asarray(xy, float)[None])[0] >= keep_off)

    return run_in, may_fly


def refly_flags(
    grid: CoverageGrid,
    count: np.ndarray,
    todo: np.ndarray,
    ext: list[refly.Extension],
    radius: float,
    gain: float = REFLY_GAIN,
    min_speed: float = PUMP_SPEED_FLOOR,
) -> list[np.ndarray]:
    """Pump flags along each drone's re-fly extension: straight legs where ``gain`` of
    the disc is unsprayed (``todo``), then contour legs where they still spray more missed
    ground than sprayed ground (``refly.greedy_pump``, judged after every straight leg);
    nowhere below ``min_speed`` (a leg starting or ending at rest)."""
    fast = [np.linalg.norm(e.vel, axis=-1) > min_speed for e in ext]
    flags = [
        e.spray & ~e.contour & (share_at(grid, todo, e.pos) >= gain) & f
        for e, f in zip(ext, fast, strict=True)
    ]
    if any(e.contour.any() for e in ext):
        stamps = count.astype(np.int32)
        for e, f in zip(ext, flags, strict=True):
            for a, b in runs(f):
                stamp_pass(grid, e.pos[a:b], radius, stamps)
        covered = stamps >= 1
        for e, f, ok in zip(ext, flags, fast, strict=True):
            if (e.spray & e.contour & ok).any():
                f |= refly.greedy_pump(grid, covered, e.pos, e.spray & e.contour & ok, radius)
    return flags


def pump_speed_floor(params: PlanParams) -> float:
    """The lowest planned speed with the pump on [m/s]. Under dose control the runtime
    switches the pump off below ``pump_min_speed`` (the nozzles cannot hold the rate there), so
    the plan does too: its predicted coverage is what will be flown."""
    if params.application_rate_l_ha is not None:
        return max(PUMP_SPEED_FLOOR, params.pump_min_speed)
    return PUMP_SPEED_FLOOR


def with_refly(
    field: Field,
    params: PlanParams,
    clearance: float,
    lanes: LanePlan,
    lateral: np.ndarray,
    t: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    flags: np.ndarray,
    sprayable: shapely.Geometry,
) -> tuple[np.ndarray, ...]:
    """The flight with gap re-fly legs appended (``gcs.planning.refly``), and each drone's
    last sample index. The main passes' coverage is predicted at ``REFLY_RESOLUTION``; the
    lane-line legs and the obstacles' contour legs go to the nearest drones, or all to one
    drone if that breaks clearance or separation, or are dropped (the main passes unchanged)
    if that does too. Lane-line legs spray where ``REFLY_GAIN`` of the disc is unsprayed;
    contour legs then spray what is still missed (``refly.greedy_pump``). A drone whose
    pump would never come on stays at its end where that keeps clearance and separation."""
    k_end = np.full(params.drones, len(t) - 1)
    grid = CoverageGrid.from_region(field.sprayable(params.wind_from_deg), REFLY_RESOLUTION)
    count = passes_per_cell(grid, list(pos.transpose(1, 0, 2)), list(flags.T), params.spray_radius)
    starts = np.array([ln.start for ln in lanes.lanes])  # (L, 2) band centre line points
    lines = lane_lines(lanes.heading, starts, lateral)
    legs, todo = refly_legs(field, params, clearance, grid, count, lanes.heading, lines, sprayable)
    if not legs:
        return t, pos, vel, acc, flags, k_end

    transits = refly_transits(field, clearance)
    ends = pos[-1]
    shares = refly.assign(legs, ends)
    attempts = [shares]
    if sum(1 for sh in shares if sh) > 1:
        best = int(np.argmax([len(sh) for sh in shares]))
        attempts.append([legs if i == best else [] for i in range(params.drones)])
    for share in attempts:
        try:
            ext = [
                fly_refly(ends[i], share[i], transits, params, field, clearance)
                for i in range(params.drones)
            ]
        except NoPathError:
            continue
        if max(len(e.pos) for e in ext) == 0:
            break
        need = effective_apf(params).separation + 0.1
        placed = _place(ext, pos[-1], need, round(REFLY_MAX_DELAY_S / params.dt))
        if placed is None:
            continue
        starts, extra = placed
        k0 = len(t)
        t2 = np.concatenate([t, t[-1] + params.dt * np.arange(1, extra + 1)])
        p2 = np.concatenate([pos, np.repeat(pos[-1:], extra, axis=0)])
        v2 = np.concatenate([vel, np.zeros((extra, *vel.shape[1:]))])
        a2 = np.concatenate([acc, np.zeros((extra, *acc.shape[1:]))])
        f2 = np.concatenate([flags, np.zeros((extra, flags.shape[1]), bool)])
        ends_k = k_end.copy()
        pumps = refly_flags(
            grid, count, todo, ext, params.spray_radius, min_speed=pump_speed_floor(params)
        )
        min_run = math.ceil(params.min_spray_on / params.dt)
        # a drone whose pump never comes on (an earlier leg sprays what its legs were cut
        # for, or their discs would spray more ground twice than they fill) stays at its
        # end, where that keeps the clearance and separation; else it flies them as placed
        idle = [i for i, e in enumerate(ext) if len(e.pos) and not _sprays(pumps[i], min_run)]
        flown = None
        for skip in [idle, []] if idle else [[]]:
            q2, u2, b2, g2, e_k = p2.copy(), v2.copy(), a2.copy(), f2.copy(), ends_k.copy()
            for i, e in enumerate(ext):
                m, d = len(e.pos), k0 + starts[i]
                if m and i not in skip:
                    q2[d : d + m, i], u2[d : d + m, i], b2[d : d + m, i] = e.pos, e.vel, e.acc
                    q2[d + m :, i] = e.pos[-1]
                    g2[d : d + m, i] = pumps[i]
                    e_k[i] = d + m - 1
            clear = float(obstacle_clearance(field, q2[k0:]).min()) if field.obstacles else math.inf
            sep = closest_pair(q2)[0] if params.drones > 1 else math.inf
            if clear >= clearance - 0.05 and sep >= effective_apf(params).separation - 0.05:
                flown = q2, u2, b2, g2, e_k
                break
        if flown is None:
            continue
        p2, v2, a2, f2, ends_k = flown
        keep = max(int(ends_k.max()) + 1, k0)  # not the hover of a drone left at its end
        f2 = drop_short_runs(f2[:keep], min_run)
        return t2[:keep], p2[:keep], v2[:keep], a2[:keep], f2, ends_k
    return t, pos, vel, acc, flags, k_end


def _sprays(flags: np.ndarray, min_run: int) -> bool:
    """Whether pump ``flags`` (K,) hold a run of ``min_run`` samples or more."""
    return bool(drop_short_runs(flags[:, None], min_run).any())


def _place(
    ext: list[refly.Extension], ends: np.ndarray, need: float, max_delay: int
) -> tuple[np.ndarray, int] | None:
    """Start steps for each drone's extension (after the main passes) that keep every pair
    ``need`` m apart: the longest first, each delayed (hovering at its end) by the fewest
    steps that clear the ones already placed; drones without one hover at their ends.

    A drone that finds no delay within ``max_delay`` is often in the way of one placed
    before it while it hovers, waiting (no delay helps then): it is moved to the front of
    the order and all are placed again, for at most as many rounds as drones with legs and
    never twice in one order. None if that fails too."""
    order = sorted((i for i in range(len(ext)) if len(ext[i].pos)), key=lambda i: -len(ext[i].pos))
    tried = {tuple(order)}
    for _ in range(max(len(order), 1)):
        placed = _place_in_order(ext, ends, need, max_delay, order)
        if not isinstance(placed, int):
            return placed
        order = [placed, *(i for i in order if i != placed)]
        if tuple(order) in tried:
            break
        tried.add(tuple(order))
    return None


def _place_in_order(
    ext: list[refly.Extension], ends: np.ndarray, need: float, max_delay: int, order: list[int]
) -> tuple[np.ndarray, int] | int:
    """``_place`` for one order of the drones with legs: the starts and the last step, or
    the drone that found no delay."""
    n = len(ext)
    horizon = max(len(e.pos) for e in ext) * n + max_delay + 1
    track = np.repeat(ends[None], horizon, axis=0)  # (H, N, 2): hover until placed
    starts = np.zeros(n, int)
    # Each pair is checked once, when the later of the two is placed, on both whole tracks
    # (a drone's hover before its delayed start included); drones without legs just hover.
    placed = [i for i in range(n) if not len(ext[i].pos)]
    last = 0
    for i in order:
        e = ext[i]
        m = len(e.pos)
        for d in range(0, max_delay + 1, 10):
            cand = np.repeat(ends[i][None], horizon, axis=0)
            cand[d : d + m] = e.pos
            cand[d + m :] = e.pos[-1]
            gap = np.linalg.norm(track[:, placed] - cand[:, None], axis=-1) if placed else None
            if gap is None or gap.min() >= need:
                track[:, i] = cand
                starts[i] = d
                placed.append(i)
                last = max(last, d + m)
                break
        else:
            return i
    return starts, max(last, 1)


def formation_yaw(route: Route, s: np.ndarray, dt: float, rate: float) -> np.ndarray:
    """ENU yaw of the whole formation: the route's direction, turned at most ``rate`` rad/s.

    Every drone keeps the formation's heading, also while it works round an obstacle: a
    sprayer's nozzles do not care, and a yaw that followed each detour's velocity would spin
    the drone whenever it slows through zero. At a sharp transit corner, where the route's
    direction jumps, the yaw turns at the rate limit (PX4's MPC_YAWRAUTO_MAX is 45°/s).
    """
    _, tan, _ = _route_at(route, s)
    target = np.unwrap(np.arctan2(tan[:, 1], tan[:, 0]))
    step = rate * dt
    out = np.empty_like(target)
    out[0] = target[0]
    jumps = np.abs(np.diff(target)) > step
    if not jumps.any():
        out[:] = target
    else:
        for k in range(1, len(target)):  # only where the route turns faster than the limit
            out[k] = out[k - 1] + np.clip(target[k] - out[k - 1], -step, step)
    return (out + np.pi) % (2 * np.pi) - np.pi


def _r(a: np.ndarray, nd: int) -> list[float]:
    return np.round(np.asarray(a, dtype=float), nd).tolist()


def warm_up() -> float:
    """Compile the planner's numba code (``gcs.planning.apf_jit``), or load it from numba's
    on-disk cache: a tiny plan round a tree. A first compile takes ~15 s of CPU; ``make test``
    and the Docker build run this once so no request (or test) waits for it. Returns the
    seconds it took."""
    t0 = time.perf_counter()
    tree = CircleObstacle((10.0, 5.0), 1.0, 5.0, "tree")
    plan_field(Field(boundary=shapely.box(0, 0, 20, 10), obstacles=(tree,)), PlanParams(drones=2))
    return time.perf_counter() - t0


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


if __name__ == "__main__":  # python -m gcs.planning.planner: compile (see warm_up)
    print(f"planner compiled in {warm_up():.1f} s")
