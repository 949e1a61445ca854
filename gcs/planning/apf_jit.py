"""The APF step of :mod:`gcs.planning.apf`, compiled (numba).

Why. The planner flies every APF window at once, a few hundred steps of arrays of a few
drones and obstacles: numpy's per-call overhead (≈ 100 calls a step) is most of a plan's
time. This is the same step written as loops over (window, drone, obstacle) and compiled:
the same equations in the same order, including where numpy's version decides over the
whole batch at once (a braking envelope applied again only if any pair in the batch needed
one; the α rounds stopping when no drone in the batch needs a correction), so both give the
same result to rounding (``tests/unit/planning/test_apf_jit.py`` holds them to 1e-9).
Polygons are their edges, signed by an even-odd ray cast over all the polygon's rings (what
``shapely.contains_xy`` gives off the boundary; on it the distance is 0 either way). The
constants and gains it shares with the numpy step live in :mod:`gcs.planning.apf_config`; the
loops around it (the planner's windows, the flight's metrics) in :mod:`gcs.planning.flight_jit`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from gcs.planning.apf_config import (
    BRAKE_ACROSS,
    D_MIN,
    D_STOP,
    HYSTERESIS,
    LOOK_AHEAD,
    MOVING,
    OBSTACLE_PASSES,
)


@njit(cache=True)
def _envelope(gap: float, a: float, dt: float) -> float:
    adt = a * dt
    return -adt + math.sqrt(adt * adt + 2.0 * a * max(gap, 0.0))


@njit(cache=True)
def _obstacle_apply(v, nrm, allowed, order, use):
    """The obstacle envelope on velocities v (B, N, 2): a new array, or v itself when no
    drone in the batch exceeds it (numpy's ``if not (toward > allowed).any(): return v``);
    the terms projected on nearest first (``order``), up to OBSTACLE_PASSES rounds."""
    nb, n, m = allowed.shape
    if not use or m == 0:
        return v, False
    anyx = False
    for b in range(nb):
        for i in range(n):
            for j in range(m):
                toward = -(v[b, i, 0] * nrm[b, i, j, 0] + v[b, i, 1] * nrm[b, i, j, 1])
                if toward > allowed[b, i, j]:
                    anyx = True
    if not anyx:
        return v, False
    out = v.copy()
    for b in range(nb):
        for i in range(n):
            vx = out[b, i, 0]
            vy = out[b, i, 1]
            for _ in range(OBSTACLE_PASSES):
                moved = False
                for r in range(m):
                    j = order[b, i, r]
                    nx = nrm[b, i, j, 0]
                    ny = nrm[b, i, j, 1]
                    x = -(vx * nx + vy * ny) - allowed[b, i, j]
                    if x > 0.0:
                        vx = vx + x * nx
                        vy = vy + x * ny
                        moved = True
                if not moved:
                    break
            out[b, i, 0] = vx
            out[b, i, 1] = vy
    return out, True


@njit(cache=True)
def _pair_apply(v, pi, pk, u, allowed):
    """The pair envelope (pairs pi < pk, unit vectors u from k to i (B, P, 2))."""
    nb = v.shape[0]
    npair = len(pi)
    if npair == 0:
        return v, False
    excess = np.zeros((nb, npair))
    anyx = False
    for b in range(nb):
        for q in range(npair):
            i, k = pi[q], pk[q]
            closing = -(
                (v[b, i, 0] - v[b, k, 0]) * u[b, q, 0] + (v[b, i, 1] - v[b, k, 1]) * u[b, q, 1]
            )
            x = closing - allowed[b, q]
            if x > 0.0:
                excess[b, q] = x
                anyx = True
    if not anyx:
        return v, False
    out = v.copy()
    n = v.shape[1]
    for b in range(nb):
        for i in range(n):  # the einsum of numpy's version: each drone's pairs in order
            sx = 0.0
            sy = 0.0
            for q in range(npair):
                if pi[q] == i:
                    sx += 0.5 * excess[b, q] * u[b, q, 0]
                    sy += 0.5 * excess[b, q] * u[b, q, 1]
                elif pk[q] == i:
                    sx += -0.5 * excess[b, q] * u[b, q, 0]
                    sy += -0.5 * excess[b, q] * u[b, q, 1]
            out[b, i, 0] += sx
            out[b, i, 1] += sy
    return out, True


@njit(cache=True)
def _constrain(vel, nrm, allowed_o, order_o, use_o, pi, pk, u, allowed_p, use_p):
    if use_o:
        vel, _ = _obstacle_apply(vel, nrm, allowed_o, order_o, True)
    if use_p:
        braked, changed = _pair_apply(vel, pi, pk, u, allowed_p)
        if changed and use_o:
            braked, _ = _obstacle_apply(braked, nrm, allowed_o, order_o, True)
        vel = braked
    return vel


@njit(cache=True)
def _distances(p, centers, radii, edges, owner, centroids, poly_clearance):
    """``Obstacles.distances``: surface distance, outward normal and centre per term (the
    circles, then every polygon edge, signed negative inside its polygon)."""
    nb, n = p.shape[0], p.shape[1]
    mc, me, kp = len(radii), len(owner), len(centroids)
    m = mc + me
    d = np.zeros((nb, n, m))
    nrm = np.zeros((nb, n, m, 2))
    cen = np.zeros((nb, n, m, 2))
    inside = np.zeros(kp, np.bool_)
    for b in range(nb):
        for i in range(n):
            px, py = p[b, i, 0], p[b, i, 1]
            for j in range(mc):
                rx = px - centers[j, 0]
                ry = py - centers[j, 1]
                dist = math.sqrt(rx * rx + ry * ry)
                d[b, i, j] = dist - radii[j]
                den = max(dist, 1e-9)
                nrm[b, i, j, 0] = rx / den
                nrm[b, i, j, 1] = ry / den
                cen[b, i, j, 0] = centers[j, 0]
                cen[b, i, j, 1] = centers[j, 1]
            if me == 0:
                continue
            for k in range(kp):  # even-odd over every ring of the polygon
                inside[k] = False
            for e in range(me):
                x1, y1 = edges[e, 0, 0], edges[e, 0, 1]
                x2, y2 = edges[e, 1, 0], edges[e, 1, 1]
                if (y1 > py) != (y2 > py) and px < (x2 - x1) * (py - y1) / (y2 - y1) + x1:
                    inside[owner[e]] = not inside[owner[e]]
            for e in range(me):
                ax, ay = edges[e, 0, 0], edges[e, 0, 1]
                abx, aby = edges[e, 1, 0] - ax, edges[e, 1, 1] - ay
                apx, apy = px - ax, py - ay
                t = (apx * abx + apy * aby) / max(abx * abx + aby * aby, 1e-12)
                t = min(max(t, 0.0), 1.0)
                rx, ry = apx - t * abx, apy - t * aby
                dist = math.sqrt(rx * rx + ry * ry)
                sign = -1.0 if inside[owner[e]] else 1.0
                j = mc + e
                d[b, i, j] = sign * dist - poly_clearance
                den = max(dist, 1e-9)
                nrm[b, i, j, 0] = sign * rx / den
                nrm[b, i, j, 1] = sign * ry / den
                cen[b, i, j, 0] = centroids[owner[e], 0]
                cen[b, i, j, 1] = centroids[owner[e], 1]
    return d, nrm, cen


@njit(cache=True)
def _segment_distance(cx, cy, ax, ay, bx, by):
    abx, aby = bx - ax, by - ay
    t = ((cx - ax) * abx + (cy - ay) * aby) / max(abx * abx + aby * aby, 1e-12)
    t = min(max(t, 0.0), 1.0)
    qx, qy = ax + t * abx - cx, ay + t * aby - cy
    return math.sqrt(qx * qx + qy * qy)


@njit(cache=True)
def _threatened(p, goal, gvel, centers, radii, b, i, j):
    """``Obstacles.threatened`` for circle ``j``: the way to the goal or the goal's travel
    over LOOK_AHEAD s passes inside the grown circle."""
    cx, cy = centers[j, 0], centers[j, 1]
    gx, gy = goal[b, i, 0], goal[b, i, 1]
    to_goal = _segment_distance(cx, cy, p[b, i, 0], p[b, i, 1], gx, gy)
    ahead = _segment_distance(
        cx, cy, gx, gy, gx + gvel[b, i, 0] * LOOK_AHEAD, gy + gvel[b, i, 1] * LOOK_AHEAD
    )
    return min(to_goal, ahead) < radii[j]


@njit(cache=True)
def _attraction(p, goal, a1, a2, r_p):
    """Error to the goal, its norm and the attraction ``a(l)·(g − p)`` of every drone."""
    nb, n = p.shape[0], p.shape[1]
    e = goal - p
    e_norm = np.zeros((nb, n))
    f_pt = np.zeros((nb, n, 2))
    for b in range(nb):
        for i in range(n):
            en = math.sqrt(e[b, i, 0] * e[b, i, 0] + e[b, i, 1] * e[b, i, 1])
            e_norm[b, i] = en
            g = a1 if en < r_p else a2
            f_pt[b, i, 0] = g * e[b, i, 0]
            f_pt[b, i, 1] = g * e[b, i, 1]
    return e_norm, f_pt


@njit(cache=True)
def _choose_sides(p, goal, gvel, d, cen, side, owner, nc, rho0, ambiguity):
    """``apf.choose_sides``: release past the hysteresis, then entries in row-major order."""
    nb, n, m = d.shape[0], d.shape[1], d.shape[2]
    for b in range(nb):
        for i in range(n):
            for j in range(m):
                if d[b, i, j] > HYSTERESIS * rho0:
                    side[b, i, j] = 0
    sin_amb = math.sin(ambiguity)
    for b in range(nb):
        for i in range(n):
            for j in range(m):
                if not (d[b, i, j] < rho0 and side[b, i, j] == 0):
                    continue
                own_i, amb_i = _own_side(p, goal, gvel, cen, b, i, j, sin_amb)
                kept = _engaged(side, b, i, j, nc, owner)
                if kept != 0:
                    side[b, i, j] = kept
                elif i == 0 or not amb_i:
                    side[b, i, j] = own_i
                else:
                    lead = _engaged(side, b, 0, j, nc, owner)
                    if lead != 0:
                        side[b, i, j] = lead
                    else:
                        own0, _ = _own_side(p, goal, gvel, cen, b, 0, j, sin_amb)
                        side[b, i, j] = own0


@njit(cache=True)
def _zone_forces(d, nrm, side, threat, f_pt, f_push, bgain, rho0, mu, loop_floor, loop_on):
    """Repulsion and loop force of the obstacles in whose zone a drone is, added to
    ``f_push`` in place."""
    nb, n, m = d.shape[0], d.shape[1], d.shape[2]
    for b in range(nb):
        for i in range(n):
            fx = 0.0
            fy = 0.0
            for j in range(m):
                if d[b, i, j] < rho0 and threat[b, i, j]:
                    dc = max(d[b, i, j], D_MIN)
                    mag = (2.0 * bgain / rho0) * (rho0 / dc - dc / rho0)
                    fx += mag * nrm[b, i, j, 0]
                    fy += mag * nrm[b, i, j, 1]
            f_push[b, i, 0] += fx
            f_push[b, i, 1] += fy
            if loop_on:
                ptx, pty = f_pt[b, i, 0], f_pt[b, i, 1]
                ptn = math.sqrt(ptx * ptx + pty * pty)
                lx = 0.0
                ly = 0.0
                for j in range(m):
                    mag = 0.0
                    if d[b, i, j] < rho0 and threat[b, i, j]:
                        dc = max(d[b, i, j], D_MIN)
                        mag = (2.0 * bgain / rho0) * (rho0 / dc - dc / rho0)
                    nx, ny = nrm[b, i, j, 0], nrm[b, i, j, 1]
                    fpx = ptx + mag * nx
                    fpy = pty + mag * ny
                    proj = abs(fpx * ptx + fpy * pty) / max(ptn, 1e-9)
                    loop_mag = mu * max(proj, loop_floor * ptn)
                    into = (nx * ptx + ny * pty) < 0
                    s = side[b, i, j]
                    if d[b, i, j] < rho0 and s != 0 and into and threat[b, i, j]:
                        lx += loop_mag * (-ny * s)
                        ly += loop_mag * (nx * s)
                f_push[b, i, 0] += lx
                f_push[b, i, 1] += ly


@njit(cache=True)
def _obstacle_push(p, goal, gvel, d, nrm, cen, side, centers, radii, owner, f_pt, cfg, use_loop):
    """The obstacles' push on every drone (repulsion and loop force; ``side`` updated)."""
    bgain, rho0, mu, loop_floor = cfg[3], cfg[4], cfg[5], cfg[6]
    ambiguity, repel_all = cfg[14], cfg[15] > 0.5
    nb, n, m = d.shape[0], d.shape[1], d.shape[2]
    nc = radii.shape[0]
    f_push = np.zeros((nb, n, 2))
    any_zone = False
    for b in range(nb):
        for i in range(n):
            for j in range(m):
                if d[b, i, j] < rho0:
                    any_zone = True
    if m == 0:
        return f_push
    if not any_zone:
        for b in range(nb):
            for i in range(n):
                for j in range(m):
                    if d[b, i, j] > HYSTERESIS * rho0:
                        side[b, i, j] = 0
        return f_push
    loop_on = use_loop and mu > 0
    if loop_on:
        _choose_sides(p, goal, gvel, d, cen, side, owner, nc, rho0, ambiguity)
    threat = np.ones((nb, n, m), np.bool_)
    if not repel_all:
        for b in range(nb):
            for i in range(n):
                for j in range(nc):
                    if d[b, i, j] < rho0:
                        threat[b, i, j] = _threatened(p, goal, gvel, centers, radii, b, i, j)
    _zone_forces(d, nrm, side, threat, f_pt, f_push, bgain, rho0, mu, loop_floor, loop_on)
    return f_push


@njit(cache=True)
def _separation_push(p, f_push, sep, sep_rho, b_sep):
    """The drones' repulsion from one another, added to ``f_push`` in place."""
    nb, n = p.shape[0], p.shape[1]
    if not (n > 1 and b_sep > 0):
        return
    near = False
    for b in range(nb):
        for i in range(n):
            for k in range(n):
                if i != k:
                    rx = p[b, i, 0] - p[b, k, 0]
                    ry = p[b, i, 1] - p[b, k, 1]
                    if math.sqrt(rx * rx + ry * ry) < sep + sep_rho:
                        near = True
    if not near:
        return
    for b in range(nb):
        for i in range(n):
            sx = 0.0
            sy = 0.0
            for k in range(n):
                if i == k:
                    continue
                rx = p[b, i, 0] - p[b, k, 0]
                ry = p[b, i, 1] - p[b, k, 1]
                dist = math.sqrt(rx * rx + ry * ry)
                dd = dist - sep
                if dd < sep_rho:
                    dc = max(dd, D_MIN)
                    mag = (2.0 * b_sep / sep_rho) * (sep_rho / dc - dc / sep_rho)
                    den = max(dist, 1e-9)
                    sx += mag * rx / den
                    sy += mag * ry / den
            f_push[b, i, 0] += sx
            f_push[b, i, 1] += sy


@njit(cache=True)
def _command(gvel, f_pt, f_push, e_norm, v_lim, cfg, dt):
    """The velocity command: feed-forward plus pull (limited to arrive) plus push, capped."""
    gain, v_max, a_max, brake_fraction = cfg[10], cfg[11], cfg[12], cfg[13]
    nb, n = gvel.shape[0], gvel.shape[1]
    v_cmd = np.zeros((nb, n, 2))
    for b in range(nb):
        for i in range(n):
            px, py = gain * f_pt[b, i, 0], gain * f_pt[b, i, 1]
            pull = math.sqrt(px * px + py * py)
            arrive = math.sqrt(2.0 * brake_fraction * a_max * e_norm[b, i]) + a_max * dt
            k = min(1.0, arrive / max(pull, 1e-12))
            cx = gvel[b, i, 0] + px * k + gain * f_push[b, i, 0]
            cy = gvel[b, i, 1] + py * k + gain * f_push[b, i, 1]
            sp = math.sqrt(cx * cx + cy * cy)
            k = min(1.0, min(v_max, v_lim[b, i]) / max(sp, 1e-12))
            v_cmd[b, i, 0] = cx * k
            v_cmd[b, i, 1] = cy * k
    return v_cmd


@njit(cache=True)
def _envelopes(p, d, sep, a_brake, dt):
    """The braking envelopes of this step: per obstacle term (and its nearest-first order)
    and per pair of drones (their indices and unit vectors)."""
    nb, n, m = d.shape[0], d.shape[1], d.shape[2]
    allowed_o = np.zeros((nb, n, m))
    for b in range(nb):
        for i in range(n):
            for j in range(m):
                allowed_o[b, i, j] = _envelope(d[b, i, j] - D_STOP, a_brake, dt)
    order_o = np.zeros((nb, n, m), np.int64)
    for b in range(nb):
        for i in range(n):
            order_o[b, i] = np.argsort(allowed_o[b, i], kind="mergesort")
    npair = n * (n - 1) // 2
    pi = np.zeros(npair, np.int64)
    pk = np.zeros(npair, np.int64)
    q = 0
    for i in range(n):
        for k in range(i + 1, n):
            pi[q] = i
            pk[q] = k
            q += 1
    u = np.zeros((nb, npair, 2))
    allowed_p = np.zeros((nb, npair))
    for b in range(nb):
        for q in range(npair):
            rx = p[b, pi[q], 0] - p[b, pk[q], 0]
            ry = p[b, pi[q], 1] - p[b, pk[q], 1]
            dist = math.sqrt(rx * rx + ry * ry)
            den = max(dist, 1e-9)
            u[b, q, 0] = rx / den
            u[b, q, 1] = ry / den
            allowed_p[b, q] = _envelope(dist - sep - D_STOP, a_brake, dt)
    return allowed_o, order_o, pi, pk, u, allowed_p


@njit(cache=True)
def _limited(v_old, v_cmd, gvel, nrm, allowed_o, order_o, pi, pk, u, allowed_p, lim):
    """The new velocity: the change toward the command within ``lim`` (braking across the
    lane first), scaled back (α, three rounds) where the envelopes would push it past."""
    nb, n, m = nrm.shape[0], nrm.shape[1], nrm.shape[2]
    use_o = m > 0
    use_p = n > 1
    dv = np.zeros((nb, n, 2))
    for b in range(nb):
        for i in range(n):
            dx = v_cmd[b, i, 0] - v_old[b, i, 0]
            dy = v_cmd[b, i, 1] - v_old[b, i, 1]
            dv[b, i, 0], dv[b, i, 1] = _budget(
                dx, dy, v_old[b, i, 0], v_old[b, i, 1], gvel[b, i, 0], gvel[b, i, 1], lim
            )
    alpha = np.ones((nb, n))
    trial = np.zeros((nb, n, 2))
    for _ in range(3):
        for b in range(nb):
            for i in range(n):
                trial[b, i, 0] = v_old[b, i, 0] + alpha[b, i] * dv[b, i, 0]
                trial[b, i, 1] = v_old[b, i, 1] + alpha[b, i] * dv[b, i, 1]
        fixed = _constrain(trial, nrm, allowed_o, order_o, use_o, pi, pk, u, allowed_p, use_p)
        need_any = False
        for b in range(nb):
            for i in range(n):
                cx = fixed[b, i, 0] - trial[b, i, 0]
                cy = fixed[b, i, 1] - trial[b, i, 1]
                if cx * cx + cy * cy > 1e-24:
                    need_any = True
        if not need_any:
            break
        for b in range(nb):
            for i in range(n):
                cx = fixed[b, i, 0] - trial[b, i, 0]
                cy = fixed[b, i, 1] - trial[b, i, 1]
                cc = cx * cx + cy * cy
                if cc > 1e-24:
                    ux, uy = dv[b, i, 0], dv[b, i, 1]
                    uu = ux * ux + uy * uy
                    uc = ux * cx + uy * cy
                    disc = max(uc * uc - uu * (cc - lim * lim), 0.0)
                    root = (-uc + math.sqrt(disc)) / max(uu, 1e-12)
                    root = min(max(root, 0.0), 1.0)
                    alpha[b, i] = min(alpha[b, i], root)
    for b in range(nb):
        for i in range(n):
            trial[b, i, 0] = v_old[b, i, 0] + alpha[b, i] * dv[b, i, 0]
            trial[b, i, 1] = v_old[b, i, 1] + alpha[b, i] * dv[b, i, 1]
    return _constrain(trial, nrm, allowed_o, order_o, use_o, pi, pk, u, allowed_p, use_p).copy()


@njit(cache=True)
def step_compiled(
    p, v, side, goal, gvel, centers, radii, edges, owner, centroids, poly_clearance, cfg,
    use_loop, dt, v_lim,
):  # fmt: skip
    """One APF step (see :func:`gcs.planning.apf.step`); ``cfg`` the float gains of
    :func:`gcs.planning.apf_config.pack`, ``v_lim`` (B, N) each drone's own limit of its
    commanded speed under ``v_max``. Returns (p, v, acceleration); ``side`` is updated in
    place."""
    a1, a2, r_p = cfg[0], cfg[1], cfg[2]
    sep, sep_rho, b_sep, v_max, a_max = cfg[7], cfg[8], cfg[9], cfg[11], cfg[12]
    brake_fraction = cfg[13]
    nb, n = p.shape[0], p.shape[1]
    d, nrm, cen = _distances(p, centers, radii, edges, owner, centroids, poly_clearance)
    e_norm, f_pt = _attraction(p, goal, a1, a2, r_p)
    f_push = _obstacle_push(p, goal, gvel, d, nrm, cen, side, centers, radii, owner, f_pt, cfg,
                            use_loop)  # fmt: skip
    _separation_push(p, f_push, sep, sep_rho, b_sep)
    v_cmd = _command(gvel, f_pt, f_push, e_norm, v_lim, cfg, dt)
    allowed_o, order_o, pi, pk, u, allowed_p = _envelopes(p, d, sep, brake_fraction * a_max, dt)
    use_o, use_p = d.shape[2] > 0, n > 1
    v_cmd = _constrain(v_cmd, nrm, allowed_o, order_o, use_o, pi, pk, u, allowed_p, use_p)
    v_old = v
    v_new = _limited(v_old, v_cmd, gvel, nrm, allowed_o, order_o, pi, pk, u, allowed_p,
                     a_max * dt)  # fmt: skip
    p_new = np.zeros((nb, n, 2))
    acc = np.zeros((nb, n, 2))
    for b in range(nb):
        for i in range(n):
            sp = math.sqrt(v_new[b, i, 0] ** 2 + v_new[b, i, 1] ** 2)
            k = min(1.0, v_max / max(sp, 1e-12))
            v_new[b, i, 0] *= k
            v_new[b, i, 1] *= k
            for c in range(2):
                p_new[b, i, c] = p[b, i, c] + 0.5 * (v_old[b, i, c] + v_new[b, i, c]) * dt
                acc[b, i, c] = (v_new[b, i, c] - v_old[b, i, c]) / dt
    return p_new, v_new, acc


@njit(cache=True)
def _budget(dx, dy, vx, vy, gx, gy, lim):
    """:func:`gcs.planning.apf._budget` for one drone: braking across the lane first."""
    gn = math.sqrt(gx * gx + gy * gy)
    ux, uy = (gx / gn, gy / gn) if gn > MOVING else (0.0, 0.0)
    la = dx * ux + dy * uy
    alx, aly = la * ux, la * uy
    acx, acy = dx - alx, dy - aly
    lv = vx * ux + vy * uy
    vax, vay = vx - lv * ux, vy - lv * uy
    braking = (acx * vax + acy * vay) < 0 and (vax * vax + vay * vay) > BRAKE_ACROSS**2
    if not braking:
        k = min(1.0, lim / max(math.sqrt(dx * dx + dy * dy), 1e-12))
        return dx * k, dy * k
    k = min(1.0, lim / max(math.sqrt(acx * acx + acy * acy), 1e-12))
    acx, acy = acx * k, acy * k
    rest = math.sqrt(max(lim * lim - (acx * acx + acy * acy), 0.0))
    k = min(1.0, rest / max(math.sqrt(alx * alx + aly * aly), 1e-12))
    return acx + alx * k, acy + aly * k


@njit(cache=True)
def _engaged(side, b, i, j, nc, owner):
    """Drone i's side for term j's obstacle through any of its terms (0: none): the walls
    of one building share a side (see :func:`gcs.planning.apf.choose_sides`)."""
    if j < nc:
        return side[b, i, j]
    k = owner[j - nc]
    for e in range(owner.shape[0]):
        if owner[e] == k and side[b, i, nc + e] != 0:
            return side[b, i, nc + e]
    return 0


@njit(cache=True)
def _own_side(p, goal, gvel, cen, b, i, j, sin_amb):
    """Drone i's own circulation side for obstacle term j and whether it is ambiguous."""
    rx = p[b, i, 0] - cen[b, i, j, 0]
    ry = p[b, i, 1] - cen[b, i, j, 1]
    tx = goal[b, i, 0] + LOOK_AHEAD * gvel[b, i, 0] - p[b, i, 0]
    ty = goal[b, i, 1] + LOOK_AHEAD * gvel[b, i, 1] - p[b, i, 1]
    cross = rx * ty - ry * tx
    norm = math.sqrt(rx * rx + ry * ry) * math.sqrt(tx * tx + ty * ty)
    ambiguous = abs(cross) <= sin_amb * max(norm, 1e-9)
    return (1 if cross >= 0 else -1), ambiguous


__all__ = ["step_compiled"]
