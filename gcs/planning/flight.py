"""The formation's flight along the route: analytic where nothing acts, APF where it does.

Slots: route reference + lane-frame offsets (:mod:`gcs.planning.formation`). The APF windows
(:mod:`gcs.planning.windows`) are flown all at once and laid into one timeline: the speed
profile ``t = τ(s) + offset`` between them, each window's samples resampled from the APF's
own step (``APF_STEP``) onto the plan's ``dt``, the offset growing by each window's delay.
Windows that overrun the next one's start are merged and flown again.

Bypass. A drone whose lane an obstacle blocks, and the formation with it, goes round it at the
bypass speed ``√(a_n·bypass_radius)`` (never below the pump's run speed,
:func:`gcs.planning.dose.pump_run_speed`: its neighbours keep spraying), so it turns close
round the grown obstacle rather than on the 12 m circle of 4 m/s: the reference speed is capped
there and ``BYPASS_MARGIN`` either side (:func:`bypass_cap`).

Slow-down. Where the flight would need more than ``ACCEL_SLACK·a_max`` (a drone stopping short
at an obstacle with another following it), the reference speed is capped around that stretch
and the route flown again (``SLOW_*``); only what still needs too much is refused, by the
plan's checks (:mod:`gcs.planning.plan_metrics`).

Yaw. The whole formation keeps the route's direction, turned at most ``YAW_RATE``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gcs.planning.apf import ApfConfig, Obstacles, perp
from gcs.planning.dose import pump_run_speed
from gcs.planning.errors import PlanningError
from gcs.planning.field import Field, PolygonObstacle
from gcs.planning.plan import PlanParams, effective_apf
from gcs.planning.route import PROFILE_SHARE, Route, profile_at, route_at, speed_profile
from gcs.planning.windows import blocked_slots, fly_windows, slot_reach

APF_STEP = 0.1  # s: the APF's integration step (windows are resampled onto the plan's dt)
# m of route each side of a blocked slot flown at the bypass speed: 2 m (RUNOUT) against 4 m
# lowered missed + over-sprayed on the four example fields (e2e 0.72 -> 0.71 %, paper 1.64 ->
# 1.60 %, L 1.12 -> 1.08 %, many-obstacles 2.34 -> 2.28 %) and the paper plan's time (379 ->
# 344 s); 0 m over-sprayed more on the e2e field (0.57 %)
BYPASS_MARGIN = 2.0
ACCEL_SLACK = 1.1  # braking alone may ask a little more than a_max; beyond this a plan fails
# Where the formation's flight would need more than that, the route is flown again with the
# reference speed capped around the spot (from SLOW_BEFORE m before it to SLOW_AFTER m past
# it) at SLOW_FACTOR of the fastest it is flown there, lowered so each round, at most
# SLOW_RETRIES times.
SLOW_FACTOR = 0.6
SLOW_BEFORE, SLOW_AFTER = 30.0, 10.0  # m of route
SLOW_RETRIES = 3
YAW_RATE = math.radians(45.0)  # rad/s, PX4's MPC_YAWRAUTO_MAX default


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
    below the pump's run speed (``dose.pump_run_speed``): the whole formation flies the
    stretch at it, and its neighbours keep spraying there."""
    radius = effective_apf(params).bypass_radius
    if radius <= 0:
        return math.inf
    turn = math.sqrt(PROFILE_SHARE * params.max_accel * radius)
    return min(params.speed, max(turn, pump_run_speed(params)))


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
            xy, tan, _ = route_at(route, s)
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
        xy0, tan0, _ = route_at(route, np.array([f.s_start]))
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
    ref_xy, _, lane_at = route_at(route, s)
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


def _interp_uniform(times: np.ndarray, t0: float, h: float, values: np.ndarray) -> np.ndarray:
    """Linear interpolation at ``times`` of (G, …) ``values`` sampled at t0 + h·k, clamped
    at both ends (``np.interp`` row by row, without its search)."""
    f = np.clip((times - t0) / h, 0.0, len(values) - 1.0)
    i = np.minimum(f.astype(int), len(values) - 2)
    w = (f - i).reshape(-1, *([1] * (values.ndim - 1)))
    return values[i] * (1.0 - w) + values[i + 1] * w


def formation_yaw(route: Route, s: np.ndarray, dt: float, rate: float) -> np.ndarray:
    """ENU yaw of the whole formation: the route's direction, turned at most ``rate`` rad/s.

    Every drone keeps the formation's heading, also while it works round an obstacle: a
    sprayer's nozzles do not care, and a yaw that followed each detour's velocity would spin
    the drone whenever it slows through zero. At a sharp transit corner, where the route's
    direction jumps, the yaw turns at the rate limit (PX4's MPC_YAWRAUTO_MAX is 45°/s).
    """
    _, tan, _ = route_at(route, s)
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
