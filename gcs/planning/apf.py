r"""Improved artificial potential field (APF) with a loop force, vectorised over drones.

Every drone ``i`` at ``p_i`` is pulled toward its goal ``g_i`` (its formation slot, which moves
along the route with velocity ``ġ_i``) and pushed away from obstacles and other drones. As
implemented (all vectors in the horizontal ENU plane; the formation flies at spray height):

Attraction (paper, with the a1/a2 switch at the formation radius ``R_p``)::

    F_pt = a(l)·(g − p),   l = |g − p|,   a = a1 if l < R_p else a2

Repulsion, obstacle ``j`` with centre ``o_j``: measured from the *surface* of the obstacle
grown by the clearance, ``d = |p − o_j| − (R0_j + c)`` (for polygons, the distance to the
polygon minus ``c``). From the paper's potential
``U = b[(d/ρ0)² − 2 ln(d/ρ0) − 1]`` for ``0 < d ≤ ρ0`` (+∞ at the surface, 0 with zero slope at
``d = ρ0``)::

    F_po = −∇U = (2b/ρ0)·(ρ0/d − d/ρ0)·n̂,     n̂ = (p − nearest surface point)/|…|

The paper's printed ``b(1/ρ0 − 1/l)`` has the wrong sign and units; we derive from U (DESIGN
§4). ``d`` is clamped below at ``d_min`` so the force stays finite in floating point.

Repulsion (and loop force) from a circle act only on a drone the circle stands in the way
of: where the straight way from the drone to its goal, or the goal's own travel over the
next ``LOOK_AHEAD`` s, passes inside the grown circle (``Obstacles.threatened``). This is
ours, not the paper's: the paper's drones fly their own paths, but a formation sprays
neighbouring lanes, and the neighbour whose line clears a tree's grown surface by 0.5 m was
pushed 0.6 m off it by the paper's repulsion, over-spraying one side and leaving a gap on
the other (the clearance already is the safety margin, and the braking envelope below still
limits every drone's speed toward every obstacle). A polygon's walls repel every drone in
reach. ``repel_all`` restores the paper's reading.

Loop force (paper's three-vector product read as a tangential force, DESIGN §4), active only
inside the obstacle's zone ``d < ρ0``::

    F_p = F_pt + F_po_j
    F_pot = μ · max(|F_p·F_pt| / |F_pt|, κ·|F_pt|) · σ_ij · (ẑ × n̂)

``σ_ij ∈ {−1, +1}`` is the circulation side, chosen once when drone ``i`` enters obstacle
``j``'s zone from ``sign(ẑ·[(p − o) × (g − p)])`` (go round on the side the goal is on) and
kept until it leaves the zone by a hysteresis margin: recomputing it every step flips it on the
obstacle–goal line, exactly the trap it exists to escape. A polygon is one force term per wall
but one obstacle for the side: a wall coming into reach while another of the same building
is engaged takes its side (walls choosing apart gave opposite tangents at a corner and the
drone hovered there). The goal used for the side is where
the moving goal will be ``LOOK_AHEAD`` s later (a drone sitting on its slot has ``g − p = 0``).
Where a follower's sign is ambiguous (goal within ±``ambiguity`` rad of straight behind the
obstacle) it takes the leader's side for that obstacle, or the side the leader's geometry gives
if the leader has not met it yet, so drones whose lanes all run into one obstacle go round it
the same way. A follower whose own side is clear keeps it: forcing it across the leader's lane
would cross its neighbours' paths. An exactly head-on leader goes counter-clockwise. The floor
``κ·|F_pt|`` is ours: at the exact equilibrium
``F_p = 0`` and the paper's magnitude vanishes, so a drone placed there would stay.

Separation between drones uses the same potential with ``d = |p_i − p_k| − s_min`` and reach
``ρ_s``, gain ``b_s``, and the same braking envelope on each pair's closing speed (shared
equally), so two drones crowding round one obstacle cannot close below ``s_min``.

Kinematics (paper: ``v = F/m_p·δ``): the velocity command is the goal's own velocity (feed-
forward, so a follower does not lag its moving slot by ``|ġ|/a``) plus ``F·δ/m_p``, capped at
``v_max`` (or at the drone's own ``speed_limit``: the planner's blocked drone); the pull is
also limited to ``√(2·a_brake·|g − p|)`` so a drone settles on a goal
rather than orbiting it. Three safety layers of ours keep the output flyable: the speed toward
any obstacle is limited to the discrete braking envelope of ``d − d_stop``
(``u = −a·dt + √((a·dt)² + 2a·gap)``, so a drone at the envelope is still inside it after the
step; the terms are met one after another, nearest first, until all are), the closing speed
of every pair of drones likewise, and the velocity changes by at most ``a_max·dt`` per step
with the envelopes served first from that budget; within it, a change that brakes the
drone's speed across its goal's direction of travel is served before the change along it
(a drone rejoining its line while its slot speeds up otherwise overshot it).
The paper's heading ``ψ = atan2(F_y, F_x)`` is not used for the yaw setpoint: the planner
yaws the formation along its route (a sprayer's nozzles do not care, and a yaw that followed
each detour would spin the drone whenever it slows through zero);
``θ_p = atan2(F_z, √(F_x²+F_y²)) = 0`` in the horizontal plane.

Speed. :func:`step` runs compiled (:mod:`gcs.planning.apf_jit`, numba: the same step as
loops, held to this numpy version by tests); ``USE_JIT = False`` runs this one.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import shapely

from gcs.planning.apf_config import (
    BRAKE_ACROSS,
    D_MIN,
    D_STOP,
    HYSTERESIS,
    LOOK_AHEAD,
    MOVING,
    OBSTACLE_PASSES,
    ApfConfig,
    pack,
)


@dataclass(frozen=True)
class Obstacles:
    """Obstacles grown by the clearance, as force terms (ENU metres).

    A circle is one term. A polygon is one term per edge, so the braking envelope and the
    repulsion see every wall of a concave building, not only the nearest; each edge's distance
    is signed by the polygon (negative inside), so a point inside a building is "inside the
    obstacle" for every one of its walls.
    """

    centers: np.ndarray  # (M, 2)
    radii: np.ndarray  # (M,) R0 + clearance
    polygons: tuple[shapely.Polygon, ...] = ()
    poly_clearance: float = 0.0

    def __post_init__(self) -> None:
        edges, owner = [], []
        for k, poly in enumerate(self.polygons):
            shapely.prepare(poly)
            for ring in [poly.exterior, *poly.interiors]:
                c = np.asarray(ring.coords)[:, :2]
                edges.append(np.stack([c[:-1], c[1:]], axis=1))
                owner += [k] * (len(c) - 1)
        object.__setattr__(self, "_edges", np.concatenate(edges) if edges else np.zeros((0, 2, 2)))
        object.__setattr__(self, "_owner", np.asarray(owner, dtype=int))
        nc = len(self.radii)
        object.__setattr__(
            self, "_term_obstacle", np.concatenate([np.arange(nc), nc + self._owner]).astype(int)
        )
        object.__setattr__(
            self,
            "_centroids",
            np.array([p.centroid.coords[0] for p in self.polygons]).reshape(-1, 2),
        )

    def bounding_circles(self) -> tuple[np.ndarray, np.ndarray]:
        """Per obstacle (circles first, then polygons): a circle containing it, grown."""
        centres = [self.centers.reshape(-1, 2)]
        radii = [self.radii]
        for poly, c in zip(self.polygons, self._centroids, strict=True):
            ring = np.asarray(poly.exterior.coords)[:, :2]
            centres.append(c[None])
            radii.append(np.array([np.hypot(*(ring - c).T).max() + self.poly_clearance]))
        return np.concatenate(centres), np.concatenate(radii)

    def subset(self, k: int) -> Obstacles:
        """Obstacle ``k`` alone (numbered as in :meth:`bounding_circles`)."""
        m = len(self.radii)
        if k < m:
            return Obstacles(centers=self.centers[k : k + 1], radii=self.radii[k : k + 1])
        return Obstacles(
            centers=np.zeros((0, 2)),
            radii=np.zeros(0),
            polygons=(self.polygons[k - m],),
            poly_clearance=self.poly_clearance,
        )

    @property
    def term_obstacle(self) -> np.ndarray:
        """Per force term (M,): the obstacle it belongs to (a polygon's edges share one)."""
        return self._term_obstacle

    def threatened(self, p: np.ndarray, goal: np.ndarray, goal_velocity: np.ndarray) -> np.ndarray:
        """(…, M): whether each term stands in a drone's way: for a circle, whether the
        straight way from ``p`` to the goal, or the goal's own travel over ``LOOK_AHEAD`` s,
        passes inside the grown circle; a polygon's walls always do (their repulsion is not
        gated)."""
        out = np.ones((*p.shape[:-1], self.count), bool)
        k = len(self.radii)
        if k:
            c = self.centers
            a, g = p[..., None, :], goal[..., None, :]
            ahead = g + goal_velocity[..., None, :] * LOOK_AHEAD
            near = np.minimum(_segment_distance(c, a, g), _segment_distance(c, g, ahead))
            out[..., :k] = near < self.radii
        return out

    @property
    def count(self) -> int:
        """Number of force terms: circles plus polygon edges."""
        return len(self.radii) + len(self._owner)

    def distances(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Surface distance d (…, M), outward normal n̂ (…, M, 2), and centres (…, M, 2).

        "Centre" is the circle's centre or the polygon's centroid: what the circulation side
        is judged against (a wall's nearest point would make that choice arbitrary). The
        normal points away from the surface, out of the obstacle.
        """
        lead = p.shape[:-1]
        p = p.reshape(-1, 2)
        n = p.shape[0]
        ds, ns, cs = [], [], []
        if len(self.radii):
            rel = p[:, None, :] - self.centers[None, :, :]
            dist = np.sqrt((rel * rel).sum(axis=-1))
            ds.append(dist - self.radii[None, :])
            ns.append(rel / np.maximum(dist, 1e-9)[..., None])
            cs.append(np.broadcast_to(self.centers[None], (n, len(self.radii), 2)))
        if len(self._owner):
            a, b = self._edges[:, 0, :], self._edges[:, 1, :]
            ab = b - a
            ap = p[:, None, :] - a[None, :, :]
            t = np.clip((ap * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
            rel = ap - t[..., None] * ab[None]  # nearest edge point → p
            dist = np.sqrt((rel * rel).sum(axis=-1))
            inside = np.stack(
                [shapely.contains_xy(poly, p[:, 0], p[:, 1]) for poly in self.polygons], axis=1
            )[:, self._owner]  # (n, E)
            sign = np.where(inside, -1.0, 1.0)
            ds.append(sign * dist - self.poly_clearance)
            ns.append(sign[..., None] * rel / np.maximum(dist, 1e-9)[..., None])
            cs.append(np.broadcast_to(self._centroids[self._owner][None], (n, len(self._owner), 2)))
        m = self.count
        if not ds:
            return np.zeros((*lead, 0)), np.zeros((*lead, 0, 2)), np.zeros((*lead, 0, 2))
        return (
            np.concatenate(ds, 1).reshape(*lead, m),
            np.concatenate(ns, 1).reshape(*lead, m, 2),
            np.concatenate(cs, 1).reshape(*lead, m, 2),
        )


def _segment_distance(c: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to the segments ``a``–``b`` (broadcast over the last axis
    but one)."""
    ab = b - a
    t = np.clip(((c - a) * ab).sum(axis=-1) / np.maximum((ab * ab).sum(axis=-1), 1e-12), 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.sqrt(((c - q) ** 2).sum(axis=-1))


def perp(v: np.ndarray) -> np.ndarray:
    """ẑ × v for (…, 2) vectors: rotate counter-clockwise by 90°."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def repulsion_magnitude(d: np.ndarray, rho: float, b: float) -> np.ndarray:
    """|−∇U| = (2b/ρ)(ρ/d − d/ρ) inside the zone, 0 outside."""
    dc = np.maximum(d, D_MIN)
    mag = (2.0 * b / rho) * (rho / dc - dc / rho)
    return np.where(d < rho, mag, 0.0)


@dataclass
class ApfState:
    """Kinematic state and loop-force sides of B independent formations of N drones.

    Mutable, owned by one run. Formations in one batch do not see each other: the planner
    flies all its APF windows at once this way.
    """

    p: np.ndarray  # (B, N, 2)
    v: np.ndarray  # (B, N, 2)
    side: np.ndarray  # (B, N, M) int8: 0 = not engaged, ±1 = circulation side


def new_state(p: np.ndarray, v: np.ndarray, obstacle_count: int) -> ApfState:
    """A state (positions and velocities (N, 2) or (B, N, 2)) with no loop encounters yet."""
    p3 = np.array(p, float).reshape(-1, *np.shape(p)[-2:])
    v3 = np.array(v, float).reshape(p3.shape)
    return ApfState(p=p3, v=v3, side=np.zeros((*p3.shape[:2], obstacle_count), np.int8))


def choose_sides(
    state: ApfState,
    d: np.ndarray,
    centre: np.ndarray,
    goal: np.ndarray,
    goal_velocity: np.ndarray,
    cfg: ApfConfig,
    term_obstacle: np.ndarray | None = None,
) -> None:
    """Assign circulation sides on zone entry; release them past the hysteresis margin.

    ``term_obstacle`` (M,) names the obstacle of each term: a drone entering the zone of
    one wall of a building it already circles (another wall engaged) keeps that side, and a
    follower's "leader's side" is the leader's for the building, whichever wall.
    """
    state.side[d > HYSTERESIS * cfg.rho0] = 0
    entering = (d < cfg.rho0) & (state.side == 0)
    if not entering.any():
        return
    rel = state.p[:, :, None, :] - centre  # obstacle → drone (B, N, M, 2)
    # Where the goal will be shortly: a drone sitting on its moving slot still has a heading.
    ahead = goal + LOOK_AHEAD * goal_velocity
    to_goal = ahead[:, :, None, :] - state.p[:, :, None, :]
    cross = rel[..., 0] * to_goal[..., 1] - rel[..., 1] * to_goal[..., 0]
    norm = np.linalg.norm(rel, axis=-1) * np.linalg.norm(to_goal, axis=-1)
    ambiguous = np.abs(cross) <= np.sin(cfg.ambiguity) * np.maximum(norm, 1e-9)
    own = np.where(cross >= 0, 1, -1).astype(np.int8)
    group = np.arange(d.shape[-1]) if term_obstacle is None else term_obstacle

    def engaged(b: int, i: int, j: int) -> int:
        """Drone i's side for term j's obstacle through any of its terms (0: none)."""
        sides = state.side[b, i, group == group[j]]
        hit = sides[sides != 0]
        return int(hit[0]) if len(hit) else 0

    for b, i, j in zip(*np.nonzero(entering), strict=True):  # row-major: each leader first
        if (kept := engaged(b, i, j)) != 0:
            state.side[b, i, j] = kept  # another wall of the same building: same way round
        elif i == 0 or not ambiguous[b, i, j]:
            state.side[b, i, j] = own[b, i, j]  # exactly head-on: +1 (counter-clockwise)
        elif (lead := engaged(b, 0, j)) != 0:
            state.side[b, i, j] = lead
        else:
            state.side[b, i, j] = own[b, 0, j]  # the side the leader's geometry gives


def _obstacle_push(
    state: ApfState,
    goal: np.ndarray,
    goal_velocity: np.ndarray,
    obstacles: Obstacles,
    cfg: ApfConfig,
    f_pt: np.ndarray,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """The obstacles' push on every drone (repulsion and loop force; circulation sides
    chosen or released on ``state``), and the surface distances and normals (None without
    obstacles)."""
    p = state.p
    f_push = np.zeros_like(p)  # everything but the attraction
    d = nrm = None
    if obstacles.count:
        d, nrm, centre = obstacles.distances(p)  # (B, N, M), (B, N, M, 2)
        in_zone = d < cfg.rho0
        if in_zone.any():
            mag = repulsion_magnitude(d, cfg.rho0, cfg.b)
            threat = None
            if not cfg.repel_all:
                threat = obstacles.threatened(p, goal, goal_velocity)
                mag = np.where(threat, mag, 0.0)
            f_po = mag[..., None] * nrm
            f_push = f_push + f_po.sum(axis=2)
            if cfg.use_loop and cfg.mu > 0:
                choose_sides(state, d, centre, goal, goal_velocity, cfg, obstacles.term_obstacle)
                f_pt_norm = np.sqrt((f_pt * f_pt).sum(axis=-1))[..., None]  # (B, N, 1)
                f_p = f_pt[:, :, None, :] + f_po
                proj = np.abs((f_p * f_pt[:, :, None, :]).sum(axis=-1)) / np.maximum(
                    f_pt_norm, 1e-9
                )
                loop_mag = cfg.mu * np.maximum(proj, cfg.loop_floor * f_pt_norm)
                # Only while the attraction points into the obstacle: once past it the drone
                # is released to its goal instead of being carried round a second time.
                into = (nrm * f_pt[:, :, None, :]).sum(axis=-1) < 0
                active = in_zone & (state.side != 0) & into
                if threat is not None:
                    active &= threat
                tangent = perp(nrm) * state.side[..., None]
                f_push = f_push + (np.where(active, loop_mag, 0.0)[..., None] * tangent).sum(2)
        else:
            state.side[d > HYSTERESIS * cfg.rho0] = 0
    return f_push, d, nrm


def step(
    state: ApfState,
    goal: np.ndarray,
    goal_velocity: np.ndarray,
    obstacles: Obstacles,
    cfg: ApfConfig,
    dt: float,
    speed_limit: np.ndarray | None = None,
) -> np.ndarray:
    """Advance every drone by ``dt``; returns the acceleration applied (B, N, 2).

    ``goal`` and ``goal_velocity`` are (B, N, 2), or (N, 2) for a batch of one;
    ``speed_limit`` (B, N) or (N,), where given, limits each drone's commanded speed under
    ``v_max`` (it gets there within ``a_max``, as to any command). Terms that
    cannot act (no drone in any zone, no pair within reach) are skipped: this runs for every
    sample of every APF window.
    """
    p = state.p
    goal = goal.reshape(p.shape)
    goal_velocity = goal_velocity.reshape(p.shape)
    v_lim = np.full(p.shape[:-1], cfg.v_max)
    if speed_limit is not None:
        v_lim = np.minimum(v_lim, np.reshape(speed_limit, p.shape[:-1]))
    if USE_JIT and (jit := _jit()) is not None:
        f = np.ascontiguousarray
        state.p, state.v, acc = jit.step_compiled(
            f(p, float), f(state.v, float), state.side, f(goal, float),
            f(goal_velocity, float), f(obstacles.centers.reshape(-1, 2), float),
            f(obstacles.radii, float), f(obstacles._edges, float), f(obstacles._owner, np.int64),
            f(obstacles._centroids, float), float(obstacles.poly_clearance), _packed(cfg),
            cfg.use_loop, float(dt), f(v_lim, float),
        )  # fmt: skip
        return acc
    e = goal - p
    e_norm = np.sqrt((e * e).sum(axis=-1))[..., None]
    f_pt = np.where(e_norm < cfg.formation_radius, cfg.a1, cfg.a2) * e
    f_push, d, nrm = _obstacle_push(state, goal, goal_velocity, obstacles, cfg, f_pt)
    n = p.shape[1]
    if n > 1 and cfg.b_sep > 0:
        rel = p[:, :, None, :] - p[:, None, :, :]  # (B, N, N, 2)
        dist = np.sqrt((rel * rel).sum(axis=-1))
        dist[:, np.arange(n), np.arange(n)] = np.inf
        if dist.min() < cfg.separation + cfg.separation_rho:
            mag = repulsion_magnitude(dist - cfg.separation, cfg.separation_rho, cfg.b_sep)
            f_push = f_push + (mag[..., None] * rel / np.maximum(dist, 1e-9)[..., None]).sum(2)

    # Arrival: the pull toward the goal never asks for more speed than a_brake can take off
    # within the remaining distance, so a drone settles on a goal instead of orbiting it.
    # Only the attraction is shaped; repulsion and loop force act in full.
    v_pull = cfg.gain * f_pt
    pull = np.sqrt((v_pull * v_pull).sum(axis=-1))[..., None]
    arrive = np.sqrt(2.0 * cfg.brake_fraction * cfg.a_max * e_norm) + cfg.a_max * dt
    v_pull = v_pull * np.minimum(1.0, arrive / np.maximum(pull, 1e-12))
    v_cmd = goal_velocity + v_pull + cfg.gain * f_push
    speed = np.sqrt((v_cmd * v_cmd).sum(axis=-1))[..., None]
    v_cmd = v_cmd * np.minimum(1.0, v_lim[..., None] / np.maximum(speed, 1e-12))

    pair_brake = _pair_brake(p, cfg, dt) if n > 1 else None
    obstacle_brake = _obstacle_brake(d, nrm, cfg, dt) if d is not None and d.size else None

    def constrain(vel: np.ndarray) -> np.ndarray:
        """The braking envelopes: toward obstacles, then between drones, then obstacles."""
        if obstacle_brake is not None:
            vel = obstacle_brake(vel)
        if pair_brake is not None:
            braked = pair_brake(vel)
            if braked is not vel and obstacle_brake is not None:
                braked = obstacle_brake(braked)
            vel = braked
        return vel

    # The speed toward each obstacle and each other drone never exceeds what a_brake can
    # stop before the grown surface / the separation minimum.
    v_cmd = constrain(v_cmd)
    v_old = state.v
    dv = v_cmd - v_old
    lim = cfg.a_max * dt
    dv = _budget(dv, v_old, goal_velocity, lim)
    # The envelopes come first within the a_max budget: their correction is kept whole and
    # the rest of the change shrunk to fit (|α·dv + c| = a_max·dt). Only if braking alone
    # needs more than a_max does it exceed it.
    alpha = np.ones((*dv.shape[:-1], 1))
    for _ in range(3):  # the correction depends on α: a few fixed-point rounds
        trial = v_old + alpha * dv
        corr = constrain(trial) - trial
        need = (corr * corr).sum(axis=-1) > 1e-24
        if not need.any():
            break
        uu = (dv * dv).sum(axis=-1)
        uc = (dv * corr).sum(axis=-1)
        cc = (corr * corr).sum(axis=-1)
        disc = np.maximum(uc**2 - uu * (cc - lim**2), 0.0)
        root = np.clip((-uc + np.sqrt(disc)) / np.maximum(uu, 1e-12), 0.0, 1.0)
        alpha = np.minimum(alpha, np.where(need, root, 1.0)[..., None])
    v_new = constrain(v_old + alpha * dv)
    # The envelopes may add speed (a push outward); scaling back to v_max keeps them met.
    speed = np.sqrt((v_new * v_new).sum(axis=-1))[..., None]
    v_new = v_new * np.minimum(1.0, cfg.v_max / np.maximum(speed, 1e-12))
    state.p = p + 0.5 * (v_old + v_new) * dt
    state.v = v_new
    return (v_new - v_old) / dt


def _budget(dv: np.ndarray, v_old: np.ndarray, goal_velocity: np.ndarray, lim: float) -> np.ndarray:
    """The change of velocity within ``lim`` = a_max·dt; braking across the lane first.

    A drone rejoining its line after a detour also speeds up to catch its slot. Shrinking
    both changes alike starved the braking across the lane, and the drone overshot its line
    by up to a metre, pushing its neighbour off theirs. So while the change brakes the
    drone's speed across its goal's direction of travel (faster than ``BRAKE_ACROSS``), that
    part is served first and the change along the lane gets what is left; otherwise (and
    for a hovering goal) the whole change is shrunk alike. Where a braking envelope then
    binds, :func:`step` shrinks this change as a whole to make room for it.
    """
    gv_norm = np.sqrt((goal_velocity * goal_velocity).sum(axis=-1))[..., None]
    u = np.where(gv_norm > MOVING, goal_velocity / np.maximum(gv_norm, 1e-12), 0.0)
    along = (dv * u).sum(axis=-1, keepdims=True) * u
    across = dv - along
    v_across = v_old - (v_old * u).sum(axis=-1, keepdims=True) * u
    braking = ((across * v_across).sum(axis=-1) < 0) & (
        (v_across * v_across).sum(axis=-1) > BRAKE_ACROSS**2
    )
    a_n = np.sqrt((across * across).sum(axis=-1))[..., None]
    across = across * np.minimum(1.0, lim / np.maximum(a_n, 1e-12))
    rest = np.sqrt(np.maximum(lim * lim - (across * across).sum(axis=-1), 0.0))[..., None]
    l_n = np.sqrt((along * along).sum(axis=-1))[..., None]
    first = across + along * np.minimum(1.0, rest / np.maximum(l_n, 1e-12))
    d_n = np.sqrt((dv * dv).sum(axis=-1))[..., None]
    alike = dv * np.minimum(1.0, lim / np.maximum(d_n, 1e-12))
    return np.where(braking[..., None], first, alike)


USE_JIT = True  # the compiled step (gcs.planning.apf_jit) where it applies; tests turn it off


@functools.cache
def _jit():
    """The compiled step's module, or None where numba is not installed."""
    try:
        from gcs.planning import apf_jit
    except ImportError:  # pragma: no cover - numba is a dependency; the numpy path remains
        return None
    return apf_jit


@functools.cache
def _flight_jit():
    """The compiled window loop and flight metrics (:mod:`gcs.planning.flight_jit`), or None
    where numba is not installed; ``USE_JIT`` switches them with the step."""
    try:
        from gcs.planning import flight_jit
    except ImportError:  # pragma: no cover - numba is a dependency; the numpy path remains
        return None
    return flight_jit


@functools.lru_cache(maxsize=64)
def _packed(cfg: ApfConfig) -> np.ndarray:
    return pack(cfg)


def envelope(gap: np.ndarray, a: float, dt: float) -> np.ndarray:
    """Largest closing speed that braking at ``a`` can still stop within ``gap`` metres.

    The discrete-time form of √(2·a·gap): the speed ``u`` must satisfy
    ``u² ≤ 2a(gap − u·dt)`` after the step it is held for, so ``u = −a·dt + √((a·dt)² + 2a·gap)``.
    """
    adt = a * dt
    return -adt + np.sqrt(adt * adt + 2.0 * a * np.maximum(gap, 0.0))


def _obstacle_brake(d: np.ndarray, nrm: np.ndarray, cfg: ApfConfig, dt: float):
    """The obstacle envelope for surface distances ``d`` (B, N, M) and normals: a function
    removing any speed toward an obstacle beyond the braking envelope of ``d − d_stop``.

    The terms are projected on one after another, nearest first, round after round until a
    round changes nothing (at most ``OBSTACLE_PASSES``): the nearest wall takes off what it
    must and the walls behind it are then met already. Adding every term's correction at
    once instead counted a building's walls and corners again and again; 3 m from a barn it
    cancelled a drone's whole command, and the drone stood there for good, outside the loop
    force's reach. The envelope is computed once per step; the returned function is applied
    to each candidate velocity.
    """
    allowed = envelope(d - D_STOP, cfg.brake_fraction * cfg.a_max, dt)
    order = np.argsort(allowed, axis=-1, kind="stable")
    n_sorted = np.take_along_axis(nrm, order[..., None], axis=2)  # (B, N, M, 2) nearest first
    a_sorted = np.take_along_axis(allowed, order, axis=2)

    def apply(v: np.ndarray) -> np.ndarray:
        toward = -(v[..., None, :] * nrm).sum(axis=-1)
        if not (toward > allowed).any():
            return v
        out = v
        for _ in range(OBSTACLE_PASSES):
            moved = False
            for r in range(a_sorted.shape[-1]):
                n_r = n_sorted[:, :, r]
                excess = np.maximum(-(out * n_r).sum(axis=-1) - a_sorted[:, :, r], 0.0)
                if excess.any():
                    out = out + excess[..., None] * n_r
                    moved = True
            if not moved:
                break
        return out

    return apply


@functools.cache
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pair indices (i < k) and the (N, P) matrix spreading a pair's push onto both drones."""
    i, k = np.triu_indices(n, 1)
    spread = np.zeros((n, len(i)))
    spread[i, np.arange(len(i))] = 0.5
    spread[k, np.arange(len(i))] = -0.5
    return i, k, spread


def _pair_brake(p: np.ndarray, cfg: ApfConfig, dt: float):
    """The pair envelope for positions ``p`` (B, N, 2): a function of velocities.

    Each pair's closing speed stays within the envelope of ``d − s_min − d_stop``, shared
    equally: the drone-to-drone twin of the obstacle envelope. The geometry is computed once
    per step; the returned function is applied to each candidate velocity.
    """
    i, k, spread = _pairs(p.shape[1])
    rel = p[:, i] - p[:, k]  # (B, P, 2)
    dist = np.sqrt((rel * rel).sum(axis=-1))
    u = rel / np.maximum(dist, 1e-9)[..., None]  # from k to i
    allowed = envelope(dist - cfg.separation - D_STOP, cfg.brake_fraction * cfg.a_max, dt)

    def apply(v: np.ndarray) -> np.ndarray:
        closing = -((v[:, i] - v[:, k]) * u).sum(axis=-1)
        excess = np.maximum(closing - allowed, 0.0)
        if not excess.any():
            return v
        return v + np.einsum("np,bpk->bnk", spread, excess[..., None] * u)

    return apply
