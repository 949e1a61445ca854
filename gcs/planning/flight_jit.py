"""The planner's compiled loops around the APF step: the window loop and the flight's metrics.

:func:`fly_windows_loop` is :func:`gcs.planning.windows.fly_windows`' numpy loop step for step,
around the compiled step (:func:`gcs.planning.apf_jit.step_compiled`); the plans are sample for
sample the same (``tests/unit/planning/test_apf_jit.py``). The plan's checks and metrics over
every sample of every drone (clearance to circular obstacles, the closest pair of drones,
curvature and heading change: :func:`circle_clearance`, :func:`closest_pair_loop`,
:func:`curvature_loop`) are :mod:`gcs.planning.plan_metrics`' numpy functions as loops, one pass
over the samples instead of a dozen (K, N) temporaries; the same results
(``test_compiled_flight_metrics_are_the_numpy_ones``), ties resolved as numpy's argmin.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gcs.planning.apf_jit import step_compiled

__all__ = ["circle_clearance", "closest_pair_loop", "curvature_loop", "fly_windows_loop"]


@njit(cache=True)
def _route_at(route_xy, route_tan, ds, s):
    """``route.route_at`` for one arc length: position and unit tangent."""
    last = route_xy.shape[0] - 1
    f = min(max(s / ds, 0.0), float(last))
    i = min(int(f), last - 1)
    w = f - i
    x = route_xy[i, 0] * (1 - w) + route_xy[i + 1, 0] * w
    y = route_xy[i, 1] * (1 - w) + route_xy[i + 1, 1] * w
    tx = route_tan[i, 0] * (1 - w) + route_tan[i + 1, 0] * w
    ty = route_tan[i, 1] * (1 - w) + route_tan[i + 1, 1] * w
    nt = max(math.sqrt(tx * tx + ty * ty), 1e-12)
    return x, y, tx / nt, ty / nt


@njit(cache=True)
def _at_grid(values, s, ds):
    """``route.at_grid`` for one arc length."""
    last = len(values) - 1
    f = min(max(s / ds, 0.0), float(last))
    i = min(int(f), last - 1)
    w = f - i
    return values[i] * (1.0 - w) + values[i + 1] * w


@njit(cache=True)
def _set_goals(s, xy, tan, sdot, route_xy, ds, slot_off, next_free, runout, v_blocked, goal_idx,
               goal, gvel, blocked, v_lim):  # fmt: skip
    """Each drone's goal at the step's start: its slot, or (blocked) the run-out past where
    its lane leaves the obstacle, never moving backwards; all arrays updated in place."""
    nb, n = len(s), slot_off.shape[0]
    last = route_xy.shape[0] - 1
    for b in range(nb):
        k = min(int(s[b] / ds), last)
        for i in range(n):
            nxt = next_free[k, i]
            want = min(nxt + runout, last) if nxt > k else k
            if want > goal_idx[b, i]:
                goal_idx[b, i] = want
            blocked[b, i] = goal_idx[b, i] > k
            v_lim[b, i] = v_blocked if blocked[b, i] else np.inf
            for c in range(2):
                if blocked[b, i]:
                    goal[b, i, c] = route_xy[goal_idx[b, i], c] + slot_off[i, c]
                    gvel[b, i, c] = 0.0
                else:
                    goal[b, i, c] = xy[b, c] + slot_off[i, c]
                    gvel[b, i, c] = sdot[b] * tan[b, c]


@njit(cache=True)
def _advance(s, sdot, xy, tan, p, v, goal, blocked, route_xy, route_tan, ds, s_end_route,
             v_profile, slot_off, s_stop, done_at, a_t, max_lag, free_lag, conv_pos, conv_vel,
             dt):  # fmt: skip
    """The reference after a step (``s``, ``sdot``, ``xy``, ``tan`` updated in place), slowed
    for the worst lag of an unblocked drone; returns which windows finished on this step."""
    nb, n = len(s), slot_off.shape[0]
    finished = np.zeros(nb, np.bool_)
    for b in range(nb):
        lag = -np.inf
        for i in range(n):
            if not blocked[b, i]:
                behind = (goal[b, i, 0] - p[b, i, 0]) * tan[b, 0] + (
                    goal[b, i, 1] - p[b, i, 1]
                ) * tan[b, 1]
                behind += sdot[b] * dt
                lag = max(lag, behind)
        g = min(max((max_lag - lag) / (max_lag - free_lag), 0.0), 1.0)
        profile = max(_at_grid(v_profile, s[b], ds), _at_grid(v_profile, s[b] + ds, ds))
        sd = min(max(profile * g, sdot[b] - a_t * dt), sdot[b] + a_t * dt)
        sdot[b] = min(sd, profile)
        s[b] = min(s[b] + sdot[b] * dt, s_end_route)
        xy[b, 0], xy[b, 1], tan[b, 0], tan[b, 1] = _route_at(route_xy, route_tan, ds, s[b])
        on_slot = True
        vel_ok = True
        for i in range(n):
            ex = p[b, i, 0] - (xy[b, 0] + slot_off[i, 0])
            ey = p[b, i, 1] - (xy[b, 1] + slot_off[i, 1])
            if not ex * ex + ey * ey < conv_pos * conv_pos:
                on_slot = False
            wx = v[b, i, 0] - sdot[b] * tan[b, 0]
            wy = v[b, i, 1] - sdot[b] * tan[b, 1]
            if not wx * wx + wy * wy < conv_vel * conv_vel:
                vel_ok = False
        back = abs(sdot[b] - _at_grid(v_profile, s[b], ds)) < 1e-3
        finished[b] = done_at[b] < 0 and s[b] >= s_stop[b] - 1e-9 and on_slot and vel_ok and back
    return finished


@njit(cache=True)
def _record(steps, finished, s, sdot, xy, tan, p, v, acc, slot_off, rec_s, rec_p, rec_v, rec_a):
    """Store step ``steps``: a finished window's drones exactly on their slots."""
    nb, n = len(s), slot_off.shape[0]
    for b in range(nb):
        rec_s[steps, b] = s[b]
        for i in range(n):
            for c in range(2):
                if finished[b]:
                    rec_p[steps, b, i, c] = xy[b, c] + slot_off[i, c]
                    rec_v[steps, b, i, c] = sdot[b] * tan[b, c]
                else:
                    rec_p[steps, b, i, c] = p[b, i, c]
                    rec_v[steps, b, i, c] = v[b, i, c]
                rec_a[steps, b, i, c] = acc[b, i, c]


@njit(cache=True)
def fly_windows_loop(
    s0, s_stop, sdot0, route_xy, route_tan, ds, s_end_route, v_profile, slot_off, next_free,
    runout, a_t, max_lag, free_lag, conv_pos, conv_vel, max_steps, centers, radii, edges,
    owner, centroids, poly_clearance, cfg, use_loop, dt, v_blocked,
):  # fmt: skip
    """``windows.fly_windows``' loop, compiled: every window at once until each is back on
    its slots; a drone whose slot is blocked commands no more than ``v_blocked``. Returns the
    records (K, B[, N, 2]) of s, positions, velocities and accelerations, each window's last
    step (−1: stuck), and the final s and positions."""
    nb, n = len(s0), slot_off.shape[0]
    m = len(radii) + len(owner)
    s = s0.copy()
    sdot = sdot0.copy()
    xy = np.zeros((nb, 2))
    tan = np.zeros((nb, 2))
    for b in range(nb):
        xy[b, 0], xy[b, 1], tan[b, 0], tan[b, 1] = _route_at(route_xy, route_tan, ds, s[b])
    p = np.zeros((nb, n, 2))
    v = np.zeros((nb, n, 2))
    for b in range(nb):
        for i in range(n):
            for c in range(2):
                p[b, i, c] = xy[b, c] + slot_off[i, c]
                v[b, i, c] = sdot[b] * tan[b, c]
    side = np.zeros((nb, n, m), np.int8)
    goal_idx = np.zeros((nb, n), np.int64)
    done_at = np.full(nb, -1, np.int64)
    cap = 256
    rec_s = np.zeros((cap, nb))
    rec_p = np.zeros((cap, nb, n, 2))
    rec_v = np.zeros((cap, nb, n, 2))
    rec_a = np.zeros((cap, nb, n, 2))
    goal = np.zeros((nb, n, 2))
    gvel = np.zeros((nb, n, 2))
    blocked = np.zeros((nb, n), np.bool_)
    v_lim = np.full((nb, n), np.inf)
    steps = 0
    for k_out in range(max_steps):
        _set_goals(s, xy, tan, sdot, route_xy, ds, slot_off, next_free, runout, v_blocked,
                   goal_idx, goal, gvel, blocked, v_lim)  # fmt: skip
        p, v, acc = step_compiled(
            p, v, side, goal, gvel, centers, radii, edges, owner, centroids,
            poly_clearance, cfg, use_loop, dt, v_lim,
        )  # fmt: skip
        finished = _advance(s, sdot, xy, tan, p, v, goal, blocked, route_xy, route_tan, ds,
                            s_end_route, v_profile, slot_off, s_stop, done_at, a_t, max_lag,
                            free_lag, conv_pos, conv_vel, dt)  # fmt: skip
        if steps == cap:  # grow the records
            cap *= 2
            rs, rp, rv, ra = rec_s, rec_p, rec_v, rec_a
            rec_s = np.zeros((cap, nb))
            rec_p = np.zeros((cap, nb, n, 2))
            rec_v = np.zeros((cap, nb, n, 2))
            rec_a = np.zeros((cap, nb, n, 2))
            rec_s[:steps], rec_p[:steps], rec_v[:steps], rec_a[:steps] = rs, rp, rv, ra
        _record(steps, finished, s, sdot, xy, tan, p, v, acc, slot_off, rec_s, rec_p, rec_v, rec_a)
        for b in range(nb):
            if finished[b]:
                done_at[b] = k_out
        steps += 1
        all_done = True
        for b in range(nb):
            if done_at[b] < 0:
                all_done = False
        if all_done:
            break
    return rec_s[:steps], rec_p[:steps], rec_v[:steps], rec_a[:steps], done_at, s, p


@njit(cache=True)
def circle_clearance(flat, centers, radii):
    """``plan_metrics.obstacle_clearance`` over circles: distance of each (M, 2) point to the
    nearest circle's edge (inf with no circles)."""
    out = np.full(flat.shape[0], np.inf)
    for k in range(flat.shape[0]):
        best = np.inf
        for j in range(centers.shape[0]):
            d = math.hypot(flat[k, 0] - centers[j, 0], flat[k, 1] - centers[j, 1]) - radii[j]
            best = min(best, d)
        out[k] = best
    return out


@njit(cache=True)
def closest_pair_loop(pos):
    """``plan_metrics.closest_pair``: (distance, sample, a, b) of the closest two drones; the first
    such pair in (sample, a, b) order, as numpy's argmin over the upper-triangle pairs."""
    best, kb, ab, bb = np.inf, 0, 0, 0
    n = pos.shape[1]
    for k in range(pos.shape[0]):
        for a in range(n):
            for b in range(a + 1, n):
                d = math.hypot(pos[k, a, 0] - pos[k, b, 0], pos[k, a, 1] - pos[k, b, 1])
                if d < best:
                    best, kb, ab, bb = d, k, a, b
    return best, kb, ab, bb


@njit(cache=True)
def curvature_loop(vel, acc, moving):
    """``plan_metrics.curvature_metrics``: max |v×a|/|v|³ over moving samples, and the mean per
    drone sum of |Δheading| (wrapped to ±π, as ``np.unwrap``) between its moving samples."""
    kappa, total = 0.0, 0.0
    for i in range(vel.shape[1]):
        prev, have = 0.0, False
        for k in range(vel.shape[0]):
            vx, vy = vel[k, i, 0], vel[k, i, 1]
            speed = math.hypot(vx, vy)
            if speed <= moving:
                continue
            cross = abs(vx * acc[k, i, 1] - vy * acc[k, i, 0])
            kappa = max(kappa, cross / speed**3)
            h = math.atan2(vy, vx)
            if have:
                d = h - prev
                dd = (d + math.pi) % (2.0 * math.pi) - math.pi
                if dd == -math.pi and d > 0:
                    dd = math.pi
                total += abs(dd)
            prev, have = h, True
    return kappa, total / vel.shape[1]
