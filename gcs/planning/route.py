"""The band's route and its speed profile: lanes → one path → the fastest flyable speed along it.

Route. The band centre's path: the lanes joined by semicircles of radius ``B/2`` between lanes
of one cell, straight transits between cells, ``run_in`` metres before the first lane and after
the last (so the formation is at spray speed at the first and last sprayed metre), resampled
every ``ROUTE_DS`` metres of arc length. Its ends are trimmed where a formation slot would rest
inside an obstacle's repulsive zone (a goal the drone could only hover near, never reach).

Speed profile. ``v ≤ speed`` and ``v ≤ √(a_n/κ)``, accelerations ``a_t``,
``a_n ≤ PROFILE_SHARE·a_max`` (0.65) so ``|a| ≤ a_max`` with margin for the sampling of κ; the
forward/backward passes ``v²ᵢ₊₁ ≤ v²ᵢ + 2a_t·ds`` are solved in closed form on the uniform grid
as running minima (``v²ᵢ = 2a_t·ds·i + minⱼ≤ᵢ(limⱼ − 2a_t·ds·j)``), so no Python loop over
route points. Between samples the profile has constant acceleration ``(v²ᵢ₊₁ − v²ᵢ)/(2·ds)``,
so position and speed in time (``profile_at``) are exact and consistent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gcs.planning.apf import ApfConfig, Obstacles, perp
from gcs.planning.lanes import Band, LanePlan
from gcs.planning.plan import PlanParams

ROUTE_DS = 0.25  # m between route samples
PROFILE_SHARE = 0.65  # a_t, a_n ≤ 0.65·a_max: |a| ≤ 0.92·a_max, slack for κ's sampling


@dataclass(frozen=True)
class Route:
    """The band centre's path, sampled every ROUTE_DS metres."""

    xy: np.ndarray  # (S, 2)
    s: np.ndarray  # (S,)
    tangent: np.ndarray  # (S, 2)
    curvature: np.ndarray  # (S,) 1/m, signed: positive turning left (counter-clockwise)
    lane: np.ndarray  # (S,) lane index, −1 on connectors
    turns: int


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
    xy, tan, _ = route_at(route, s)
    k = np.minimum((s / ds).astype(int), len(route.s) - 1)
    acc = a_t[:, None] * tan + (sp**2 * route.curvature[k])[:, None] * perp(tan)
    return xy, sp[:, None] * tan, acc


def at_grid(values: np.ndarray, s: np.ndarray, ds: float) -> np.ndarray:
    """``np.interp(s, route.s, values)`` on the route's uniform grid, without the search."""
    f = np.clip(s / ds, 0.0, len(values) - 1.0)
    i = np.minimum(f.astype(int), len(values) - 2)
    w = f - i
    return values[i] * (1.0 - w) + values[i + 1] * w


def route_at(route: Route, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def run_in_length(params: PlanParams) -> float:
    """Metres of route before the first lane and after the last: the distance to reach the
    spray speed, but no more than the headland (a headland means: stay inside the field)."""
    length = params.speed**2 / (2 * PROFILE_SHARE * params.max_accel)
    return min(length, params.headland) if params.headland > 0 else length


def band_route(band: Band, params: PlanParams, obs: Obstacles, cfg: ApfConfig) -> Route:
    """The route stage: the band's lanes joined, run in and out, ends trimmed clear of zones."""
    return trim_route(build_route(band.lanes, run_in_length(params)), band.slot_off, obs, cfg)
