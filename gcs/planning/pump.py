"""The pump: when each drone sprays along the flight.

Spray on for drone i at a sample iff: its reference has reached a lane and not the next one,
it is inside that lane's ``x'`` span, within the track tolerance of its own line (``TRACK_SHARE``
of the spray radius), moving along the lane direction, and inside the sprayable region (field
minus holes minus obstacle footprints, each grown by the spray-off buffer), to within
``ON_EDGE`` = 5 cm: a line along the field's edge is in the field, and its drone settling onto
it from a few cm outside sprays (the swath of such a line hangs half outside the field anyway;
5 cm is below a field boundary's own accuracy). In the flush band's overlap the pump stays off
where the other band's lines over the swath are in the sprayable region, and sprays where one
is not. Pump-on runs shorter than ``min_spray_on`` are dropped (a pump cannot usefully pulse
that fast), and the pump is off below the speed floor (0.2 m/s; ``pump_min_speed`` under dose
control, as the runtime keeps it: :func:`gcs.planning.dose.pump_speed_floor`).

Gap fill (``fill_gaps``): with the planned passes stamped on a grid, a pump-off sample off its
lane is switched on where ``FILL_GAIN`` of its disc is unsprayed and at most ``FILL_OVERLAP``
already sprayed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from gcs.coverage.raster import CoverageGrid, passes_per_cell
from gcs.planning.dose import PUMP_SPEED_FLOOR, pump_speed_floor
from gcs.planning.field import Field
from gcs.planning.flight import Flight
from gcs.planning.lanes import Band, LanePlan
from gcs.planning.plan import PlanParams

ON_EDGE = 0.05  # m: a drone centre this close to the sprayable region counts as in it
COVERAGE_RESOLUTION = 0.25  # m: the planner's own coverage estimate (the service uses 0.1)
# The pump keeps off while a drone is more than this share of the spray radius off its line.
# With gap re-fly it was 0.3 while a blocked drone went round at full speed, 3 m out: a clean
# gap the full swath wide, re-flown on the line, beat a sliver. Going round close at the
# bypass speed, the drone leaves its line for a few metres only. Measured 0.3 -> 0.5 on the
# four example fields (missed + over-sprayed): e2e 0.77 -> 0.71 % (missed 0.61 -> 0.34 %),
# L 1.10 -> 1.08 %, many-obstacles 2.30 -> 2.28 %, paper 1.53 -> 1.60 % but its plan 36 s
# shorter (fewer re-fly legs); so one rule serves with and without re-fly.
TRACK_SHARE = 0.5
FILL_GAIN = 0.5  # share of a spray disc unsprayed before an off-lane pump is switched on …
FILL_OVERLAP = 0.3  # … and the most of it already sprayed


@dataclass(frozen=True)
class Tracks:
    """Every drone's samples and pump: the pump stage's output, re-fly's input and output."""

    t: np.ndarray  # (K,)
    pos: np.ndarray  # (K, N, 2)
    vel: np.ndarray  # (K, N, 2)
    acc: np.ndarray  # (K, N, 2)
    flags: np.ndarray  # (K, N) pump on
    k_end: np.ndarray  # (N,) each drone's last sample (its own share; later ones hover)


def pump_tracks(
    field: Field, params: PlanParams, band: Band, flight: Flight, sprayable: shapely.Geometry
) -> Tracks:
    """The pump stage: the lane rule, short runs dropped, and (``fill_gaps``) gap fill."""
    tol = params.spray_track_tolerance or params.spray_radius * TRACK_SHARE
    floor = pump_speed_floor(params)
    pos, vel = flight.pos, flight.vel
    flags = spray_flags(
        pos, vel, flight.lane, band.lanes, band.lateral, sprayable, tol, params.spray_radius, floor
    )
    min_run = math.ceil(params.min_spray_on / params.dt)
    flags = drop_short_runs(flags, min_run)
    if params.fill_gaps:
        grid = CoverageGrid.from_region(field.sprayable(params.wind_from_deg), COVERAGE_RESOLUTION)
        flags = fill_gaps(grid, pos, vel, flags, sprayable, params, min_run)
    k_end = np.full(params.drones, len(flight.t) - 1)
    return Tracks(t=flight.t, pos=pos, vel=vel, acc=flight.acc, flags=flags, k_end=k_end)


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
