"""Re-fly: the main passes' gaps flown again after them, by the nearest drones, kept apart.

``PlanParams.refly_gaps``. The main passes' coverage is predicted at ``REFLY_RESOLUTION``; what
it leaves unsprayed becomes lane-line legs (on the main passes' own drone lines) and contour
legs round obstacles (:mod:`gcs.planning.refly` cuts and flies them). The legs go to the
nearest drones, or all to one drone if that breaks clearance or separation, or are dropped
(the main passes unchanged) if that does too. Lane-line legs spray where ``REFLY_GAIN`` of the
disc is unsprayed; contour legs then spray what is still missed (``refly.greedy_pump``). A drone
whose pump would never come on stays at its end where that keeps clearance and separation.

Placement (:func:`place`): the drones' starts after the main passes are staggered, the longest
extension first, each by the fewest steps that keep every pair ``separation + 0.1`` m apart
(hovering at its end until then), at most ``REFLY_MAX_DELAY_S``.

Straight legs are flown from a run-in that brings the drone to the pump's run speed at the
leg's start (and as long a run-out), where that point keeps as far from every obstacle as the
legs' own ends must (:func:`refly_keep_off`) so the transits reach it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely

from gcs.coverage.raster import CoverageGrid, passes_per_cell, runs, stamp_pass
from gcs.planning import refly
from gcs.planning.astar import NoPathError
from gcs.planning.dose import PUMP_SPEED_FLOOR, pump_run_speed, pump_speed_floor
from gcs.planning.field import Field
from gcs.planning.lanes import Band
from gcs.planning.plan import PlanParams, effective_apf
from gcs.planning.plan_metrics import closest_pair, obstacle_clearance
from gcs.planning.pump import Tracks, disc_share, drop_short_runs
from gcs.planning.route import PROFILE_SHARE, fly_path

REFLY_RESOLUTION = 0.25  # m: the grid the re-fly legs are planned on
REFLY_TRANSIT_MARGIN = 0.3  # m: re-fly transits keep this much more than the APF's clearance
# The pump is on along a re-fly leg where this share of the disc is unsprayed. A leg's swath
# over a gap narrower than itself sprays the rest twice; missed and over-sprayed area weigh
# the same. Measured over 0.5-0.9 on the four example fields (paper, e2e, many-obstacles, L):
# 0.7 lowered missed + over-sprayed on each (paper 2.31 -> 2.15 %, e2e 2.55 -> 2.30 %).
REFLY_GAIN = 0.7
REFLY_CONTOUR_OFFSET = 0.05  # m: contour legs run this far outside the straight legs' keep-off
REFLY_MAX_DELAY_S = 120.0  # s: a re-fly drone waits at most this long for another to pass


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
    the run-in that brings the drone to the pump's run speed (``dose.pump_run_speed``) at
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
    run_in = pump_run_speed(params) ** 2 / (2.0 * PROFILE_SHARE * params.max_accel)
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


def with_refly(
    field: Field,
    params: PlanParams,
    band: Band,
    tracks: Tracks,
    sprayable: shapely.Geometry,
) -> Tracks:
    """The re-fly stage: the tracks with gap re-fly legs appended (module docstring), each
    drone's ``k_end`` at its last leg; the tracks unchanged where no placement is safe."""
    clearance = effective_apf(params).clearance
    pos, flags = tracks.pos, tracks.flags
    lanes = band.lanes
    grid = CoverageGrid.from_region(field.sprayable(params.wind_from_deg), REFLY_RESOLUTION)
    count = passes_per_cell(grid, list(pos.transpose(1, 0, 2)), list(flags.T), params.spray_radius)
    starts = np.array([ln.start for ln in lanes.lanes])  # (L, 2) band centre line points
    lines = lane_lines(lanes.heading, starts, band.lateral)
    legs, todo = refly_legs(field, params, clearance, grid, count, lanes.heading, lines, sprayable)
    if not legs:
        return tracks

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
        placed = place(ext, pos[-1], need, round(REFLY_MAX_DELAY_S / params.dt))
        if placed is None:
            continue
        pumps = refly_flags(
            grid, count, todo, ext, params.spray_radius, min_speed=pump_speed_floor(params)
        )
        flown = _appended(field, params, tracks, ext, pumps, placed)
        if flown is not None:
            return flown
    return tracks


def _appended(
    field: Field,
    params: PlanParams,
    tracks: Tracks,
    ext: list[refly.Extension],
    pumps: list[np.ndarray],
    placed: tuple[np.ndarray, int],
) -> Tracks | None:
    """The tracks with the placed extensions and their pumps appended, if that keeps the
    clearance and separation (first with the drones whose pumps never come on left at their
    ends, then with every drone flying); None if neither does."""
    clearance = effective_apf(params).clearance
    t, pos, vel, acc, flags = tracks.t, tracks.pos, tracks.vel, tracks.acc, tracks.flags
    starts, extra = placed
    k0 = len(t)
    t2 = np.concatenate([t, t[-1] + params.dt * np.arange(1, extra + 1)])
    p2 = np.concatenate([pos, np.repeat(pos[-1:], extra, axis=0)])
    v2 = np.concatenate([vel, np.zeros((extra, *vel.shape[1:]))])
    a2 = np.concatenate([acc, np.zeros((extra, *acc.shape[1:]))])
    f2 = np.concatenate([flags, np.zeros((extra, flags.shape[1]), bool)])
    min_run = math.ceil(params.min_spray_on / params.dt)
    # a drone whose pump never comes on (an earlier leg sprays what its legs were cut
    # for, or their discs would spray more ground twice than they fill) stays at its
    # end, where that keeps the clearance and separation; else it flies them as placed
    idle = [i for i, e in enumerate(ext) if len(e.pos) and not _sprays(pumps[i], min_run)]
    for skip in [idle, []] if idle else [[]]:
        q2, u2, b2, g2, e_k = p2.copy(), v2.copy(), a2.copy(), f2.copy(), tracks.k_end.copy()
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
            keep = max(int(e_k.max()) + 1, k0)  # not the hover of a drone left at its end
            g2 = drop_short_runs(g2[:keep], min_run)
            return Tracks(t=t2[:keep], pos=q2[:keep], vel=u2[:keep], acc=b2[:keep], flags=g2,
                          k_end=e_k)  # fmt: skip
    return None


def _sprays(flags: np.ndarray, min_run: int) -> bool:
    """Whether pump ``flags`` (K,) hold a run of ``min_run`` samples or more."""
    return bool(drop_short_runs(flags[:, None], min_run).any())


def place(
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
    """``place`` for one order of the drones with legs: the starts and the last step, or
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
