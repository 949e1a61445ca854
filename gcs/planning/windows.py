"""APF windows: where along the route the APF can act, and the formation flown through them.

The APF (:mod:`gcs.planning.apf`) runs only where it can act: a window opens when any slot comes
within an obstacle's zone (with margin) or inside its braking envelope, and closes when every
drone is back on its slot. Outside windows the APF's output *is* the slot (zero error, feed-
forward velocity, no force), so the windowing is exact, not an approximation, and planning stays
fast. Every window starts with the formation on its slots at profile speed, so the windows do not
depend on one another and are flown all at once, as independent formations of one batch (the
loop compiled: :func:`gcs.planning.flight_jit.fly_windows_loop`, held step for step to the numpy
loop here).

A drone whose lane an obstacle blocks (its slot inside the obstacle grown by the clearance)
aims at a run-out ``RUNOUT`` beyond where its lane leaves the obstacle, goes round at the bypass
speed (``ApfConfig.bypass_speed``) and does not hold the formation back; the reference waits for
every other drone lagging its slot (``max_lag``, ``free_lag``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.planning import apf
from gcs.planning.apf import D_STOP, ApfConfig, Obstacles, envelope, new_state, step
from gcs.planning.errors import PlanningError
from gcs.planning.route import PROFILE_SHARE, Route, at_grid, route_at

CONVERGED_POS = 0.01  # m: a drone is back on its slot below this error …
CONVERGED_VEL = 0.02  # m/s … and this velocity error
RUNOUT = 2.0  # m: a blocked drone aims this far past where its lane leaves the obstacle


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
    n = slot_off.shape[0]
    if not windows:
        return []
    a_t = PROFILE_SHARE * cfg.a_max
    ds = route.s[1] - route.s[0]
    s_end_route = float(route.s[-1])
    runout = math.ceil(RUNOUT / ds)
    s = np.array([w[0] for w in windows], float)
    s_stop = np.array([w[1] for w in windows], float)
    sdot = np.interp(s, route.s, v)
    xy, tan, _ = route_at(route, s)
    state = new_state(
        xy[:, None, :] + slot_off[None],
        (sdot[:, None] * tan)[:, None, :] * np.ones((1, n, 1)),
        obs.count,
    )
    if not (apf.USE_JIT and (jit := apf._flight_jit()) is not None):
        limits = (max_lag, free_lag, max_seconds)
        return _fly_windows_numpy(windows, route, v, slot_off, next_free, obs, cfg, dt, limits,
                                  s, s_stop, sdot, state)  # fmt: skip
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


def _fly_windows_numpy(
    windows: list[tuple[float, float]],
    route: Route,
    v: np.ndarray,
    slot_off: np.ndarray,
    next_free: np.ndarray,
    obs: Obstacles,
    cfg: ApfConfig,
    dt: float,
    limits: tuple[float, float, float],
    s: np.ndarray,
    s_stop: np.ndarray,
    sdot: np.ndarray,
    state: apf.ApfState,
) -> list[WindowFlight]:
    """``fly_windows``' loop in numpy (what the compiled loop is held to), from the windows'
    start: reference arc lengths ``s``, their speeds ``sdot`` and the drones' ``state``."""
    max_lag, free_lag, max_seconds = limits
    b_count, n = len(windows), slot_off.shape[0]
    a_t = PROFILE_SHARE * cfg.a_max
    ds = route.s[1] - route.s[0]
    last = len(route.s) - 1
    s_end_route = float(route.s[-1])
    runout = math.ceil(RUNOUT / ds)
    goal_idx = np.zeros((b_count, n), dtype=int)
    sub = dt
    rec_s, rec_p, rec_v, rec_a = [], [], [], []
    done_at = np.full(b_count, -1)
    xy, tan, _ = route_at(route, s)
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
        profile = np.maximum(at_grid(v, s, ds), at_grid(v, s + ds, ds))
        sdot = np.minimum(np.maximum(profile * g, sdot - a_t * sub), sdot + a_t * sub)
        sdot = np.minimum(sdot, profile)
        s = np.minimum(s + sdot * sub, s_end_route)
        xy, tan, _ = route_at(route, s)  # also the next step's start
        slot = xy[:, None, :] + slot_off[None]
        slot_vel = (sdot[:, None] * tan)[:, None, :]
        err_p, err_v = state.p - slot, state.v - slot_vel
        on_slot = ((err_p * err_p).sum(axis=-1) < CONVERGED_POS**2).all(axis=1)
        vel_ok = ((err_v * err_v).sum(axis=-1) < CONVERGED_VEL**2).all(axis=1)
        back = np.abs(sdot - at_grid(v, s, ds)) < 1e-3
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
    xy_stuck, _, _ = route_at(route, s[stuck : stuck + 1])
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
