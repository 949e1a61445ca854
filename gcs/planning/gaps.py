"""Gap re-fly at run time: what the flown passes left unsprayed, flown again.

Why. A plan's own re-fly legs (``PlanParams.refly_gaps``) close the gaps the planner can
foresee; the field as flown has others: a lane a vehicle left early (an empty tank without a
refill, a link lost, an operator's RTL), tracking error in wind, a detour wider than planned.
Only the as-applied map knows them. So after the main passes the service asks this module for
a second, small plan over what the map shows missed.

Input. The map's passes per cell (``gcs.coverage.live.LiveCoverage.passes`` on its grid),
resampled onto a ``REFLY_RESOLUTION`` grid of the sprayable region (each coarse cell takes
the fine cell at its centre: the legs are cut to metres, and the disc shares below would cost
seconds on a 0.1 m grid); the base plan (its lanes and each drone's lateral slot give the lane
lines the legs run on); and for each vehicle where it is (plan ENU), whether it can fly
(connected, landed, not failed) and the spray it has left (tank level from telemetry minus
``tank_reserve_l``; unknown = enough).

Legs. Exactly the planner's re-fly (``refly_flight.refly_legs``): missed regions of at least
``min_area_m2`` (and ``refly.gap_legs``' mean-width rule) cut into the main passes' lane
strips, plus contour legs round obstacles where the disc adds mostly unsprayed ground; pumps
on where ``RUNTIME_GAIN`` (a quarter) of the disc's sprayable part is unsprayed
(``refly_flight.refly_flags``), well below the plan's ``REFLY_GAIN``: a plan weighs missed and
over-sprayed ground the same, but a re-fly runs because the operator set a missed target, and
a gap at a lane's end or beside a detour is mostly ringed by sprayed ground. The service
halves it each round (``gain``): what one round judged not worth a disc, the next sprays; and
a round whose gain yields no leg tries the lower ones (``round_gains``).

Who flies them. Regions, largest first, each to the nearest drone (counting the legs it has
already been given, ``refly.assign``'s cost) among those that can fly and have spray left for
it: ``Σ leg length × litres per metre`` (``R·w/10⁴`` at a target rate ``R`` l/ha over swath
``w``; the full pump flow over the spray speed without one). A region no drone has spray for
is left and named. Each drone flies its legs in greedy nearest-endpoint order from the
endpoint nearest to where it stands; straight or A* transits between them keep the
clearance plus ``REFLY_TRANSIT_MARGIN`` (the legs end outside the APF's zone, where the main
passes' APF would leave them as they are). The drones' starts are staggered
(``refly_flight.place``) so every pair keeps the separation, and the result is checked for
clearance and separation like any plan; if that fails, one drone flies every leg; if that
fails too, there is no re-fly. A vehicle whose pump would never come on (an earlier leg sprays
what its legs were cut for) does not fly.

Output. A :class:`Plan` with a drone per vehicle (those that do not fly hold a two-sample
trajectory where they stand and are not flown: the runtime's ``start_at`` names the flyers),
its times from 0, its metrics predicting the map after the legs. Pure: no I/O.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.geo import LocalFrame
from gcs.planning import refly
from gcs.planning.astar import NoPathError
from gcs.planning.document import drone_plans
from gcs.planning.dose import pump_speed_floor
from gcs.planning.field import Field
from gcs.planning.plan import Plan, PlanMetrics, effective_apf
from gcs.planning.plan_metrics import (
    LAND_SPEED,
    TAKEOFF_SPEED,
    closest_pair,
    curvature_metrics,
    obstacle_clearance,
)
from gcs.planning.pump import drop_short_runs, sprayable_region
from gcs.planning.refly_flight import (
    REFLY_MAX_DELAY_S,
    REFLY_RESOLUTION,
    fly_refly,
    lane_lines,
    place,
    refly_flags,
    refly_legs,
    refly_run_in,
    refly_transits,
)

RUNTIME_GAIN = 0.25  # pump on along a re-fly leg where this share of the disc is unsprayed
MIN_RUNTIME_GAIN = RUNTIME_GAIN / 16  # below it a disc sprays 60 times what it fills


def round_gains(k: int) -> list[float]:
    """The pump gains re-fly round ``k`` (from 1) tries, in order, until one yields a leg:
    ``RUNTIME_GAIN / 2^(k−1)`` (each round sprays what the last judged not worth a disc), then
    halved down to ``MIN_RUNTIME_GAIN``. A wedge of 1 m² at a lane's end fills a tenth of a
    disc: the operator's missed target outweighs spraying the rest of that disc twice."""
    first = RUNTIME_GAIN / 2 ** (k - 1)
    gains = [first]
    while gains[-1] / 2 >= MIN_RUNTIME_GAIN - 1e-12:
        gains.append(gains[-1] / 2)
    return gains


@dataclass(frozen=True)
class FleetState:
    """What the service knows of each vehicle when it plans a re-fly (index = plan drone)."""

    position: np.ndarray  # (N, 2) plan ENU metres
    can_fly: Sequence[bool]  # connected, landed, not failed or lost
    spray_left_l: np.ndarray  # (N,) litres above the tank reserve; NaN = unknown (enough)


@dataclass(frozen=True)
class GapRefly:
    """A re-fly plan and what it is for."""

    plan: Plan
    flyers: list[int]
    legs: int
    gap_m2: float  # missed area of the regions the legs were cut for
    missed_before_pct: float  # the map's missed share when planned
    left: list[str] = field(default_factory=list)  # regions no drone could take, and why


def litres_per_metre(plan: Plan) -> float:
    """Spray used per metre of leg at spray speed [l/m]."""
    p = plan.params
    if p.application_rate_l_ha is not None:
        return p.application_rate_l_ha * p.swath / 10_000.0
    return p.pump_flow_max_l_min / 60.0 / p.speed


def lane_heading(plan: Plan) -> float:
    """The direction of the plan's lanes [rad, ENU] (0 without lanes)."""
    if not plan.lanes:
        return 0.0
    a, b = np.array(plan.lanes[0].start), np.array(plan.lanes[0].end)
    return math.atan2(b[1] - a[1], b[0] - a[0])


def closable_missed_m2(
    base: Plan, grid: CoverageGrid, passes: np.ndarray, min_area_m2: float = 1.0
) -> float:
    """Missed area [m²] in regions re-fly legs would be cut for (``refly.missed_regions``:
    ``min_area_m2`` or more, not a sliver along a lane edge): what a re-fly can close; the
    rest of the missed area is slivers of tracking error between neighbouring swaths."""
    return refly.missed_area(grid, passes, lane_heading(base), min_area_m2)


def resample_passes(fine: CoverageGrid, passes: np.ndarray, coarse: CoverageGrid) -> np.ndarray:
    """Passes per cell of ``coarse``: the ``fine`` cell at each coarse cell's centre (0 off
    the fine grid)."""
    ny, nx = coarse.shape
    rows, cols = np.mgrid[0:ny, 0:nx]
    centres = np.stack(
        [
            coarse.origin[0] + (cols + 0.5) * coarse.resolution,
            coarse.origin[1] + (rows + 0.5) * coarse.resolution,
        ],
        axis=-1,
    )
    rc = fine.cell_of(centres)
    fy, fx = fine.shape
    inside = (rc[..., 0] >= 0) & (rc[..., 0] < fy) & (rc[..., 1] >= 0) & (rc[..., 1] < fx)
    r, c = np.clip(rc[..., 0], 0, fy - 1), np.clip(rc[..., 1], 0, fx - 1)
    return np.where(inside, passes[r, c], 0).astype(np.int32)


def assign_with_spray(
    legs: Sequence[refly.Leg],
    where: np.ndarray,
    can_fly: Sequence[bool],
    spray_left_l: np.ndarray,
    l_per_m: float,
) -> tuple[list[list[refly.Leg]], list[str]]:
    """Regions to drones (one longer than the fleet's fair share of leg in pieces of that
    share): largest first, each to the drone with the lowest ``load + distance
    + work`` (metres) among those that can fly and still have spray for it after what they
    were already given. Returns each drone's legs and a line per region left unassigned."""
    n = len(where)
    out: list[list[refly.Leg]] = [[] for _ in range(n)]
    left_out: list[str] = []
    regions: dict[int, list[refly.Leg]] = {}
    for lg in legs:
        regions.setdefault(lg.region, []).append(lg)
    able_n = max(1, int(np.sum(np.asarray(can_fly, bool))))
    fair = sum(lg.length for lg in legs) / able_n
    groups = [piece for g in regions.values() for piece in _split(g, fair)]
    load = np.zeros(n)
    here = np.asarray(where, float).copy()
    spray = np.where(np.isnan(spray_left_l), np.inf, spray_left_l).astype(float)
    ok = np.asarray(can_fly, bool)
    for group in sorted(groups, key=lambda g: -sum(lg.length for lg in g)):
        work = sum(lg.length for lg in group)
        need = work * l_per_m
        centre = np.mean([0.5 * (lg.start + lg.end) for lg in group], axis=0)
        able = ok & (spray >= need)
        if not able.any():
            best = float(spray[ok].max()) if ok.any() else 0.0
            left_out.append(
                f"{work:.0f} m of legs near ({centre[0]:.0f}, {centre[1]:.0f}) need "
                f"{need:.2f} l; "
                + (
                    f"the most any vehicle has left is {best:.2f} l"
                    if ok.any()
                    else "no vehicle can fly"
                )
            )
            continue
        cost = np.where(able, load + np.linalg.norm(here - centre, axis=1) + work, np.inf)
        i = int(np.argmin(cost))
        out[i] += group
        load[i], here[i] = cost[i], centre
        spray[i] -= need
    return out, left_out


def _split(group: list[refly.Leg], most: float) -> list[list[refly.Leg]]:
    """A region's legs in pieces of about ``most`` metres of leg, cut across the legs (along
    the principal axis of their midpoints), so a large gap is shared by several drones."""
    if sum(lg.length for lg in group) <= most * 1.2 or len(group) < 2:
        return [group]
    mids = np.array([0.5 * (lg.start + lg.end) for lg in group])
    centred = mids - mids.mean(axis=0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    pieces: list[list[refly.Leg]] = [[]]
    done = 0.0
    for j in np.argsort(centred @ axis):
        if done >= most and pieces[-1]:
            pieces.append([])
            done = 0.0
        pieces[-1].append(group[j])
        done += group[j].length
    return pieces


def plan_gap_refly_round(
    fld: Field,
    base: Plan,
    grid: CoverageGrid,
    passes: np.ndarray,
    fleet: FleetState,
    k: int,
    min_area_m2: float = 1.0,
) -> tuple[GapRefly | None, float]:
    """Re-fly round ``k``: the plan of the first of ``round_gains(k)`` that yields one (None
    if none does), and that gain."""
    gain = RUNTIME_GAIN
    for gain in round_gains(k):
        g = plan_gap_refly(fld, base, grid, passes, fleet, min_area_m2, gain)
        if g is not None:
            return g, gain
    return None, gain


def plan_gap_refly(
    fld: Field,
    base: Plan,
    grid: CoverageGrid,
    passes: np.ndarray,
    fleet: FleetState,
    min_area_m2: float = 1.0,
    gain: float = RUNTIME_GAIN,
) -> GapRefly | None:
    """A re-fly plan over what ``passes`` (on ``grid``) leaves missed, or None when no region
    of ``min_area_m2`` or more yields a leg any vehicle can fly (see the module docstring)."""
    t0 = time.perf_counter()
    params = base.params
    n = len(base.drones)
    if len(fleet.position) != n or len(fleet.can_fly) != n or len(fleet.spray_left_l) != n:
        raise ValueError(f"fleet state for {len(fleet.position)} vehicles, plan has {n} drones")
    clearance = effective_apf(params).clearance
    coarse = CoverageGrid.from_region(fld.sprayable(params.wind_from_deg), REFLY_RESOLUTION)
    count = resample_passes(grid, passes, coarse)
    before = figures(coarse, count)
    heading = lane_heading(base)
    starts = np.array([ln.start for ln in base.lanes], float).reshape(-1, 2)
    lateral = np.array([d.offset[1] for d in base.drones], float)
    lines = lane_lines(heading, starts, lateral) if len(starts) else None
    sprayable = sprayable_region(
        fld, params.spray_off_buffer, params.spray_radius, params.wind_from_deg
    )
    legs, todo = refly_legs(
        fld, params, clearance, coarse, count, heading, lines, sprayable, min_area_m2, gain
    )
    if not legs:
        return None
    where = np.asarray(fleet.position, float)
    shares, left = assign_with_spray(
        legs, where, fleet.can_fly, np.asarray(fleet.spray_left_l, float), litres_per_metre(base)
    )
    if not any(shares):
        return None
    transits = refly_transits(fld, clearance)
    run_in = refly_run_in(params, fld, clearance)
    attempts = [shares]
    flying = [i for i in range(n) if shares[i]]
    if len(flying) > 1:
        best = max(flying, key=lambda i: sum(lg.length for lg in shares[i]))
        every = [lg for sh in shares for lg in sh]
        left_l = float(fleet.spray_left_l[best])
        if math.isnan(left_l) or left_l >= sum(lg.length for lg in every) * litres_per_metre(base):
            attempts.append([every if i == best else [] for i in range(n)])
    sep_need = effective_apf(params).separation
    for share in attempts:
        flyers = [i for i in range(n) if share[i]]
        try:
            firsts = [_first_leg(share[i], where[i]) for i in flyers]
            # each flyer starts where its first leg is flown from (its run-in, if any)
            begin = np.array([refly.leg_ends(f, *run_in)[0] for f in firsts])
            ext = [
                fly_refly(b, share[i], transits, params, fld, clearance)
                for b, i in zip(begin, flyers, strict=True)
            ]
        except NoPathError:
            continue
        placed = place(ext, begin, sep_need + 0.1, round(REFLY_MAX_DELAY_S / params.dt))
        if placed is None:
            continue
        delay, extra = placed
        k = extra + 1
        t = params.dt * np.arange(k)
        pos = np.repeat(where[None], k, axis=0)  # (K, N, 2): non-flyers stand where they are
        vel = np.zeros_like(pos)
        acc = np.zeros_like(pos)
        flags = np.zeros((k, n), bool)
        k_end = np.ones(n, int)
        pumps = refly_flags(
            coarse, count, todo, ext, params.spray_radius, gain, pump_speed_floor(params)
        )
        for j, i in enumerate(flyers):
            e, d, m = ext[j], int(delay[j]), len(ext[j].pos)
            pos[:, i] = begin[j]
            pos[1 + d : 1 + d + m, i], vel[1 + d : 1 + d + m, i] = e.pos, e.vel
            acc[1 + d : 1 + d + m, i] = e.acc
            pos[1 + d + m :, i] = e.pos[-1]
            flags[1 + d : 1 + d + m, i] = pumps[j]
            k_end[i] = d + m
        flags = drop_short_runs(flags, math.ceil(params.min_spray_on / params.dt))
        if not flags.any():
            return None  # no leg where its disc would land on enough unsprayed ground
        if idle := [i for i in flyers if not flags[:, i].any()]:
            # a vehicle whose pump never comes on (an earlier leg sprays what its legs were
            # cut for, or their discs would spray more ground twice than they fill) is not
            # flown: it stands where it is, as the others that do not fly
            for i in idle:
                pos[:, i], vel[:, i], acc[:, i], k_end[i] = where[i], 0.0, 0.0, 1
            flyers = [i for i in flyers if i not in idle]
            keep = int(k_end.max()) + 1
            t, pos, vel, acc, flags = t[:keep], pos[:keep], vel[:keep], acc[:keep], flags[:keep]
        fly_pos = pos[:, flyers]
        clear = float(obstacle_clearance(fld, fly_pos).min()) if fld.obstacles else math.inf
        sep = closest_pair(fly_pos)[0]
        if clear < clearance - 0.05 or sep < sep_need - 0.05:
            continue
        plan = _plan_document(
            fld, base, t, pos, vel, acc, flags, k_end, heading, flyers, coarse, count, where
        )
        plan.metrics.planning_time_s = round(time.perf_counter() - t0, 4)
        return GapRefly(
            plan=plan,
            flyers=flyers,
            legs=sum(len(share[i]) for i in flyers),
            gap_m2=refly.missed_area(coarse, count, heading, min_area_m2),
            missed_before_pct=before.missed_pct,
            left=left,
        )
    return None


def _first_leg(legs: Sequence[refly.Leg], here: np.ndarray) -> refly.Leg:
    """The leg with the endpoint nearest ``here``, turned to start there."""
    d = [min(np.linalg.norm(lg.start - here), np.linalg.norm(lg.end - here)) for lg in legs]
    lg = legs[int(np.argmin(d))]
    return lg.reversed() if np.linalg.norm(lg.end - here) < np.linalg.norm(lg.start - here) else lg


def _plan_document(
    fld: Field,
    base: Plan,
    t: np.ndarray,
    pos: np.ndarray,
    vel: np.ndarray,
    acc: np.ndarray,
    flags: np.ndarray,
    k_end: np.ndarray,
    heading: float,
    flyers: list[int],
    grid: CoverageGrid,
    count: np.ndarray,
    home: np.ndarray,
) -> Plan:
    params = base.params
    frame = LocalFrame(base.origin.lon, base.origin.lat)
    offsets = np.array([d.offset for d in base.drones], float)
    yaw = np.full(len(t), heading)  # held: a sprayer's nozzles need no heading
    drones = drone_plans(frame, t, pos, vel, acc, yaw, flags, k_end, offsets, params.spray_height)
    tracks = [pos[: k_end[i] + 1, i] for i in flyers]
    after = count + passes_per_cell(
        grid, tracks, [flags[: k_end[i] + 1, i] for i in flyers], params.spray_radius
    )
    cov = figures(grid, after)
    fly_pos = pos[:, flyers]
    kappa, heading_change = curvature_metrics(vel[:, flyers], acc[:, flyers], moving=0.5)
    clear = float(obstacle_clearance(fld, fly_pos).min()) if fld.obstacles else math.inf
    sep = closest_pair(fly_pos)[0]
    path_len = np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum(axis=0)
    span = float(t[int(k_end[flyers].max())])
    # take-off, out from where it stands to the first leg and back at spray speed, landing
    h = params.spray_height
    out_back = (
        h / TAKEOFF_SPEED
        + h / LAND_SPEED
        + max(
            float(np.hypot(*(pos[0, i] - home[i])) + np.hypot(*(pos[k_end[i], i] - home[i])))
            / params.speed
            for i in flyers
        )
    )
    metrics = PlanMetrics(
        path_length_m=[round(float(x), 2) for x in path_len],
        max_curvature_per_m=round(kappa, 4),
        total_heading_change_rad=round(heading_change, 3),
        min_obstacle_clearance_m=round(clear, 3) if math.isfinite(clear) else None,
        min_separation_m=round(sep, 3) if math.isfinite(sep) else None,
        spray_phase_time_s=round(span, 2),
        predicted_operation_time_s=round(span + out_back, 1),
        predicted_missed_pct=round(cov.missed_pct, 3),
        predicted_over_sprayed_pct=round(cov.over_sprayed_pct, 3),
        sprayable_area_m2=round(float(fld.sprayable(params.wind_from_deg).area), 1),
        headland_area_m2=base.metrics.headland_area_m2,
        lane_count=0,
        cell_count=0,
        turn_count=0,
        planning_time_s=0.0,
    )
    return base.model_copy(
        update={
            "field_name": f"{base.field_name} (gap re-fly)",
            "drones": drones,
            "metrics": metrics,
        }
    )


__all__ = [
    "FleetState",
    "GapRefly",
    "assign_with_spray",
    "closable_missed_m2",
    "lane_heading",
    "litres_per_metre",
    "plan_gap_refly",
]
