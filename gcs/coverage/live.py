"""Live as-applied coverage: a passes-per-cell map built sample by sample from telemetry.

:class:`LiveCoverage` keeps the paper's metrics (DESIGN §4) up to date while the fleet flies:
missed and over-sprayed area of the sprayable region, max trajectory deviation and operation
time. Pure numpy (plus shapely for the region and the planned paths), no I/O, and **not
thread-safe**: the caller serialises calls (one owner task, or a lock around it).

Grid. The same grid as :mod:`gcs.coverage.raster` (:class:`CoverageGrid`: the region's bounds
plus one cell, a cell is sprayable if its centre lies in the region), so the live map and the
planner's predicted coverage are measured the same way.

Stamping. For two consecutive samples ``a``, ``b`` of one vehicle, both with the pump on, the
ground sprayed between them is the capsule ``{p : dist(p, [a, b]) ≤ r}``. A cell is stamped if
its centre ``p`` lies in it, with the exact point-to-segment distance::

    u = b − a,   s = clip(((p − a)·u) / |u|², 0, 1),   d² = |p − a − s·u|²,   stamped ⇔ d² ≤ r²

(``s = 0`` when ``a = b``: a disc). Only the segment's bounding window, grown by ``r``, is
touched: the cell-centre coordinates are precomputed per column and per row, so a stamp is a
dozen numpy operations on an ``(h, w)`` window (≈ 52 × 52 cells at 0.1 m, r = 2.5 m) and no
Python loop over cells. The window arithmetic runs in float32 on coordinates relative to ``a``
(error ~1e-6 m, far below a cell). This is exact where raster.py's EDT stamping is approximate
(the nearest *drawn* point), so the two can differ by a cell along the footprint's edge.

Passes. A *pass* is one uninterrupted pump-on run of one vehicle; a cell's count is the number
of DISTINCT passes that stamped it, summed over vehicles. The capsules of one pass overlap each
other (and a U-turn overlaps its own swath), so each vehicle keeps ``last_pass[cell]``, the id
of its latest pass to stamp the cell; pass ids of a vehicle only increase, so a stamp adds
``stamped & (last_pass ≠ current)`` to the count and then sets ``last_pass``. Then

- sprayed = sprayable cells with ≥ 1 pass, missed = sprayable cells with 0 passes,
- over-sprayed = sprayable cells with ≥ 2 passes (two vehicles, or one vehicle twice),
- percentages of the sprayable area (:class:`gcs.coverage.raster.CoverageFigures`).

``last_pass`` is uint16 per vehicle (13 bytes per cell for 5 vehicles: 90 m × 150 m at 0.1 m is
17 MB): when a vehicle's pass id would pass 65535 its array is zeroed and ids restart at 1,
which is exact because only equality with the *current* pass matters.

Sample rules (a sample is ``t, (x, y), pump_on`` plus the ``airborne`` and ``on_plan`` flags):

- A pump-on sample whose predecessor (the vehicle's previous accepted sample) had the pump on
  continues the pass; otherwise it starts a new pass. An isolated pump-on sample stamps a disc.
- Pump-off samples stamp nothing; the pump runs from the first to the last pump-on sample of a
  run, as in raster.py (nothing is extrapolated to the next, pump-off, sample).
- A telemetry gap (``t − t_prev > max_gap_s``) never stamps a segment across the gap: it ends
  the segment chain, not the pass (the pump was on on both sides; what it did in between is
  unknown, and counting the far side as a second pass would fake over-spraying). The sample
  after the gap stamps a disc and starts a new chain within the same pass.
- A jump faster than ``max_speed`` (``|b − a| > max_speed·Δt + 0.5 m``: a GNSS glitch, a
  position reset) is treated like a gap, so a glitch does not paint a stripe across the field.
- Samples with a non-finite time or position are **skipped** (not an error: a drone without a
  fix sends NaN) and so are samples older than the vehicle's previous accepted one
  (out-of-order telemetry); both are counted in ``skipped``. A skipped sample does not break
  the chain: the next good sample joins the last good one if the gap allows.
- An unknown vehicle index is a caller bug and raises ``ValueError``.

Dose. With each sample's pump flow ``q`` [l/min] (``flow_l_min``; None or NaN: no dose), a
chained segment [a, b] puts, on the cells of its capsule that its pass has not dosed yet (a
pass doses a cell once, as it counts it once: on a straight pass that is the strip the
segment adds, |b − a| × 2r and its cap ahead, and a bend neither leaves a wedge undosed nor
doses its inside twice; a boom's nozzles spray evenly across the swath)::

    with the ground speed v of both samples (``speed_m_s``):  q̄ / (60 · 2r · v̄)   l/m²
    without it:                                            V / (2r · |b − a|),  V = q̄·Δt/60

(q̄, v̄ the means of the two samples). The first is what the nozzles apply at that speed and
does not depend on when the samples were taken: telemetry sampled at a rate of its own gives
segments whose length and duration jitter independently, and ``V / (2r|b − a|)`` would
alternate between half and double the dose. Below 0.2 m/s (hovering) or for a segment that
does not move, the volume V piles up on the disc, ``V / πr²`` per sample. Nothing behind a
segment's start is dosed by it (the swath starts where the pump came on); the cap ahead of a
pass's last sample is, so a pass puts down half a disc more than it pumped (0.3 % of a 200 m
lane at r = 1.5 m). A steady pass at
flow q and speed v thus applies ``q·10⁴/(60·2r·v)`` l/ha; passes add up. With a
``target_rate_l_ha`` the figures add the shares of the sprayable area within ±10 % of it,
below (but sprayed) and above.

Deviation. For samples flagged ``on_plan`` (the caller says when a vehicle is flying its plan,
or only feeds those), the horizontal distance to that vehicle's planned polyline (x, y of an
(n, 2) or (n, 3) path): the minimum over its segments of the point-to-segment distance above.
With thousands of plan segments a brute-force (points × segments) matrix costs O(segments) per
sample, so the segments go into a shapely STRtree and ``query_nearest`` returns the exact
nearest-segment distance (GEOS), batched: samples are buffered and measured in bulk at 4096 or
when figures are read. If the plan's spray flags are given, pump-on samples are also measured
against the planned pump-on part only (``spray_deviation``): where the swath actually went.
Max and p95 (linear interpolation) per vehicle and overall; distances are kept (float32, 4
bytes a sample: 1.6 MB for 30 min of 5 vehicles at 50 Hz) so p95 stays exact.

Operation time = last − first time of the samples flagged ``airborne`` (over all vehicles):
first take-off to last landing, as long as the caller flags the samples in between.

Snapshots. :meth:`LiveCoverage.snapshot` is ``np.savez_compressed`` of the counts, the grid and
per-vehicle state; ``last_pass`` is reduced to one bit per cell ("stamped by the vehicle's
open pass", the only thing a later stamp compares against), so a restarted service continues
the map exactly: :meth:`LiveCoverage.restore` gives a map whose future behaves identically.
"""

from __future__ import annotations

import io
import math
import operator
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import shapely

from gcs.coverage.raster import CoverageFigures, CoverageGrid, figures, runs
from gcs.planning.dose import M2_PER_HA

if TYPE_CHECKING:
    from gcs.planning.plan import Plan

__all__ = ["Deviation", "LiveCoverage", "LiveFigures"]

SNAPSHOT_VERSION = 2  # 2: dose map and flows (version 1 restores with no dose)
_HOVER_SPEED = 0.2  # m/s: slower than this, a segment's dose goes on its disc
_JUMP_SLACK_M = 0.5  # position noise allowed on top of max_speed·Δt before a jump is a gap
_FLUSH_AT = 4096  # buffered deviation samples per vehicle before they are measured
_PID_MAX = np.iinfo(np.uint16).max


@dataclass(frozen=True)
class Deviation:
    """Distances of flown samples to the planned path [m]; None without samples."""

    samples: int
    max_m: float | None
    p95_m: float | None

    @classmethod
    def of(cls, d: np.ndarray) -> Deviation:
        if d.size == 0:
            return cls(0, None, None)
        return cls(int(d.size), float(d.max()), float(np.percentile(d, 95)))

    def to_dict(self) -> dict[str, Any]:
        return {"samples": self.samples, "max_m": self.max_m, "p95_m": self.p95_m}


@dataclass(frozen=True)
class DoseFigures:
    """Applied dose against the target, as shares of the sprayable area [%]."""

    target_l_ha: float
    mean_l_ha: float | None  # over the sprayed sprayable cells
    within_pct: float  # within ±10 % of the target
    under_pct: float  # sprayed, but below 90 % of it
    over_pct: float  # above 110 % of it

    def to_dict(self) -> dict[str, Any]:
        return {
            "target_l_ha": self.target_l_ha,
            "mean_l_ha": self.mean_l_ha,
            "within_10pct": self.within_pct,
            "under_pct": self.under_pct,
            "over_pct": self.over_pct,
        }


DOSE_BAND = 0.10  # ±10 % of the target counts as on target


@dataclass(frozen=True)
class LiveFigures:
    """The paper's metrics at one instant of the live map."""

    coverage: CoverageFigures
    deviation: Deviation  # all vehicles, against the whole planned path
    deviation_by_vehicle: tuple[Deviation, ...]
    spray_deviation: Deviation | None  # pump-on samples against the planned pump-on part
    spray_deviation_by_vehicle: tuple[Deviation | None, ...]
    first_airborne_t: float | None
    last_airborne_t: float | None
    samples: int  # accepted
    skipped: int  # non-finite or out of order
    passes: int  # pump-on runs started, all vehicles
    dose: DoseFigures | None = None  # with a target rate only

    @property
    def operation_time_s(self) -> float | None:
        """First airborne sample to last airborne sample [s] (first take-off to last landing)."""
        if self.first_airborne_t is None or self.last_airborne_t is None:
            return None
        return self.last_airborne_t - self.first_airborne_t

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready figures (areas m², shares %, distances m, times s)."""
        c = self.coverage
        return {
            "sprayable_m2": c.sprayable_m2,
            "sprayed_m2": c.sprayed_m2,
            "missed_m2": c.missed_m2,
            "missed_pct": c.missed_pct,
            "over_sprayed_m2": c.over_sprayed_m2,
            "over_sprayed_pct": c.over_sprayed_pct,
            "deviation": self.deviation.to_dict(),
            "deviation_by_vehicle": [d.to_dict() for d in self.deviation_by_vehicle],
            "spray_deviation": None
            if self.spray_deviation is None
            else self.spray_deviation.to_dict(),
            "spray_deviation_by_vehicle": [
                None if d is None else d.to_dict() for d in self.spray_deviation_by_vehicle
            ],
            "first_airborne_t": self.first_airborne_t,
            "last_airborne_t": self.last_airborne_t,
            "operation_time_s": self.operation_time_s,
            "samples": self.samples,
            "skipped": self.skipped,
            "passes": self.passes,
            "dose": None if self.dose is None else self.dose.to_dict(),
        }


def _segment_tree(path: np.ndarray, on: np.ndarray | None) -> shapely.STRtree | None:
    """STRtree of the polyline's segments (only the runs with ``on`` if given; all-NaN rows
    split it into polylines); None if empty."""
    xy = path[:, :2]
    finite = np.isfinite(xy).all(axis=1)  # an all-NaN row separates two polylines
    spans = runs(finite if on is None else finite & on)
    geoms = []
    for a, b in spans:
        if b - a == 1:
            geoms.append(shapely.points(xy[a]))
        else:
            geoms.extend(shapely.linestrings(np.stack([xy[a : b - 1], xy[a + 1 : b]], axis=1)))
    return shapely.STRtree(geoms) if geoms else None


def _distances(tree: shapely.STRtree, xy: np.ndarray) -> np.ndarray:
    """Exact distance of each point (m, 2) to the nearest geometry in ``tree``."""
    idx, dist = tree.query_nearest(shapely.points(xy), return_distance=True, all_matches=False)
    out = np.empty(len(xy))
    out[idx[0]] = dist
    return out


class LiveCoverage:
    """Passes per cell of the sprayable region, stamped incrementally from telemetry.

    ``region``: the sprayable region in local ENU metres (``Field.sprayable()``: field minus
    holes and obstacle footprints). ``planned_paths[v]``: vehicle v's planned (n, 2|3) ENU
    polyline (or None), ``planned_spray[v]`` its (n,) pump flags (or None), for the deviation
    metric. See the module docstring for the rules.
    """

    def __init__(
        self,
        region: shapely.Geometry,
        *,
        spray_radius: float,
        n_vehicles: int,
        resolution: float = 0.1,
        max_gap_s: float = 1.0,
        max_speed: float | None = 30.0,
        planned_paths: Sequence[npt.ArrayLike | None] | None = None,
        planned_spray: Sequence[npt.ArrayLike | None] | None = None,
        max_cells: int = 30_000_000,
        target_rate_l_ha: float | None = None,
    ) -> None:
        if not (resolution > 0 and math.isfinite(resolution)):
            raise ValueError(f"resolution must be positive, got {resolution}")
        minx, miny, maxx, maxy = region.bounds
        if region.is_empty or not all(map(math.isfinite, (minx, miny, maxx, maxy))):
            raise ValueError("the sprayable region is empty")
        cells = (math.ceil((maxx - minx) / resolution) + 2) * (
            math.ceil((maxy - miny) / resolution) + 2
        )
        if cells > max_cells:
            raise ValueError(
                f"a {resolution} m grid over {maxx - minx:.0f} m × {maxy - miny:.0f} m has "
                f"{cells} cells (more than max_cells={max_cells}); use a coarser resolution"
            )
        grid = CoverageGrid.from_region(region, resolution)
        self._init(grid, spray_radius, n_vehicles, max_gap_s, max_speed, target_rate_l_ha)
        self._set_plan(planned_paths, planned_spray)

    @classmethod
    def from_plan(
        cls,
        plan: Plan,
        region: shapely.Geometry,
        *,
        resolution: float = 0.1,
        max_gap_s: float = 1.0,
        max_speed: float | None = 30.0,
    ) -> LiveCoverage:
        """A map for flying ``plan`` over ``region`` (``field.sprayable()``); vehicle v is
        ``plan.drones[v]``, its planned path and spray flags feed the deviation metric."""
        trajs = plan.trajectories()
        return cls(
            region,
            spray_radius=plan.params.spray_radius,
            n_vehicles=len(trajs),
            resolution=resolution,
            max_gap_s=max_gap_s,
            max_speed=max_speed,
            planned_paths=[t.position for t in trajs],
            planned_spray=[t.spray for t in trajs],
            target_rate_l_ha=plan.params.application_rate_l_ha,
        )

    # -- construction -------------------------------------------------------------------------

    def _init(
        self,
        grid: CoverageGrid,
        spray_radius: float,
        n_vehicles: int,
        max_gap_s: float,
        max_speed: float | None,
        target_rate_l_ha: float | None = None,
    ) -> None:
        if target_rate_l_ha is not None and not (
            target_rate_l_ha > 0 and math.isfinite(target_rate_l_ha)
        ):
            raise ValueError(f"target_rate_l_ha must be positive, got {target_rate_l_ha}")
        if not (spray_radius > 0 and math.isfinite(spray_radius)):
            raise ValueError(f"spray_radius must be positive, got {spray_radius}")
        n_vehicles = operator.index(n_vehicles)
        if n_vehicles < 1:
            raise ValueError(f"n_vehicles must be at least 1, got {n_vehicles}")
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive, got {max_gap_s}")
        if max_speed is not None and not max_speed > 0:
            raise ValueError(f"max_speed must be positive or None, got {max_speed}")
        self._grid = grid
        self._radius = float(spray_radius)
        self._r2 = np.float32(self._radius**2)
        self._n = n_vehicles
        self._max_gap = float(max_gap_s)
        self._max_speed = None if max_speed is None else float(max_speed)
        res = grid.resolution
        ny, nx = grid.shape
        self._res, self._ny, self._nx = res, ny, nx
        self._ox, self._oy = grid.origin
        # Cell-centre coordinates, per column and per row.
        self._cx = self._ox + (np.arange(nx) + 0.5) * res
        self._cy = self._oy + (np.arange(ny) + 0.5) * res
        self._passes = np.zeros((ny, nx), dtype=np.uint16)
        self._dose = np.zeros((ny, nx), dtype=np.float32)  # l/m²
        self._target = None if target_rate_l_ha is None else float(target_rate_l_ha)
        self._last_q = [math.nan] * n_vehicles  # flow of the last accepted sample [l/min]
        self._last_v = [math.nan] * n_vehicles  # its ground speed [m/s]
        self._last = [np.zeros((ny, nx), dtype=np.uint16) for _ in range(n_vehicles)]
        # the pass that last put dose on each cell: a pass doses a cell once (the capsules of
        # one pass overlap, like its count), so bends neither gap nor double the dose
        self._dose_pid = [np.zeros((ny, nx), dtype=np.uint16) for _ in range(n_vehicles)]
        # Per-vehicle state: last accepted sample, current pass id (0 = none yet).
        self._has_last = [False] * n_vehicles
        self._last_t = [-math.inf] * n_vehicles
        self._last_x = [0.0] * n_vehicles
        self._last_y = [0.0] * n_vehicles
        self._last_on = [False] * n_vehicles
        self._pid = [0] * n_vehicles
        self._n_passes = [0] * n_vehicles
        self._first_air = [math.inf] * n_vehicles
        self._last_air = [-math.inf] * n_vehicles
        self._samples = 0
        self._skipped = 0

    def _set_plan(
        self,
        planned_paths: Sequence[npt.ArrayLike | None] | None,
        planned_spray: Sequence[npt.ArrayLike | None] | None,
    ) -> None:
        n = self._n
        paths: list[np.ndarray | None] = [None] * n
        flags: list[np.ndarray | None] = [None] * n
        for name, given in (("planned_paths", planned_paths), ("planned_spray", planned_spray)):
            if given is not None and len(given) != n:
                raise ValueError(f"{name} has {len(given)} entries for {n} vehicles")
        for v in range(n):
            p = None if planned_paths is None else planned_paths[v]
            if p is None:
                continue
            arr = np.asarray(p, dtype=float)
            if arr.ndim != 2 or arr.shape[1] not in (2, 3) or len(arr) == 0:
                raise ValueError(f"planned path of vehicle {v} must be (n, 2|3), got {arr.shape}")
            gap = np.isnan(arr[:, :2]).all(axis=1)  # separators (see add_planned_path)
            if not (np.isfinite(arr[:, :2]).all(axis=1) | gap).all() or gap.all():
                raise ValueError(f"planned path of vehicle {v} has non-finite coordinates")
            paths[v] = arr[:, :2].copy()
            f = None if planned_spray is None else planned_spray[v]
            if f is not None:
                fa = np.asarray(f, dtype=bool).ravel()
                if fa.shape != (len(arr),):
                    raise ValueError(
                        f"planned spray flags of vehicle {v} have {fa.size} entries for "
                        f"{len(arr)} path points"
                    )
                flags[v] = fa
        self._plan_xy = paths
        self._plan_on = flags
        self._tree = [None if p is None else _segment_tree(p, None) for p in paths]
        self._spray_tree = [
            None if p is None or f is None else _segment_tree(p, f)
            for p, f in zip(paths, flags, strict=True)
        ]
        self._has_spray_plan = any(f is not None for f in flags)
        # Deviation: measured distances (chunks) and samples waiting to be measured.
        self._dev: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._sdev: list[list[np.ndarray]] = [[] for _ in range(n)]
        self._pend: list[list[tuple[float, float, bool]]] = [[] for _ in range(n)]
        self._pend_arr: list[list[np.ndarray]] = [[] for _ in range(n)]  # (m, 3): x, y, on
        self._pend_n = [0] * n

    def add_planned_path(
        self, vehicle: int, path: npt.ArrayLike, spray: npt.ArrayLike | None = None
    ) -> None:
        """Add a polyline (n, 2|3) to vehicle's planned path (a gap re-fly flown after its
        share): from now on deviation is measured from the nearer of the two. Kept apart
        from the plan by an all-NaN row, so no segment joins them."""
        v = self._vehicle(vehicle)
        self._flush(v)
        arr = np.asarray(path, dtype=float)
        if arr.ndim != 2 or arr.shape[1] not in (2, 3) or len(arr) == 0:
            raise ValueError(f"planned path of vehicle {v} must be (n, 2|3), got {arr.shape}")
        if not np.isfinite(arr[:, :2]).all():
            raise ValueError(f"planned path of vehicle {v} has non-finite coordinates")
        flags = np.zeros(len(arr), bool) if spray is None else np.asarray(spray, bool).ravel()
        if flags.shape != (len(arr),):
            raise ValueError(f"{flags.size} spray flags for {len(arr)} path points")
        old_xy, old_on = self._plan_xy[v], self._plan_on[v]
        if old_xy is None:
            xy, on = arr[:, :2].copy(), flags
        else:
            xy = np.vstack([old_xy, np.full((1, 2), np.nan), arr[:, :2]])
            if old_on is None:
                old_on = np.zeros(len(old_xy), bool)
            on = np.concatenate([old_on, [False], flags])
        self._plan_xy[v], self._plan_on[v] = xy, on
        self._tree[v] = _segment_tree(xy, None)
        self._spray_tree[v] = _segment_tree(xy, on)
        self._has_spray_plan = True

    # -- properties ---------------------------------------------------------------------------

    @property
    def grid(self) -> CoverageGrid:
        """The grid (origin, resolution, sprayable mask)."""
        return self._grid

    @property
    def resolution(self) -> float:
        return self._res

    @property
    def spray_radius(self) -> float:
        return self._radius

    @property
    def n_vehicles(self) -> int:
        return self._n

    @property
    def passes(self) -> np.ndarray:
        """(ny, nx) uint16 distinct passes per cell, row 0 = south (read-only view)."""
        view = self._passes.view()
        view.flags.writeable = False
        return view

    # -- feeding ------------------------------------------------------------------------------

    def _vehicle(self, vehicle: Any) -> int:
        try:
            v = operator.index(vehicle)
        except TypeError:
            v = None
        if v is None or isinstance(vehicle, bool) or not 0 <= v < self._n:
            raise ValueError(f"unknown vehicle {vehicle!r}: this map has vehicles 0..{self._n - 1}")
        return v

    def add(
        self,
        vehicle: int,
        t: float,
        xy: npt.ArrayLike,
        pump_on: bool,
        *,
        airborne: bool = True,
        on_plan: bool = True,
        flow_l_min: float | None = None,
        speed_m_s: float | None = None,
    ) -> bool:
        """Feed one telemetry sample (ENU metres, seconds; the pump's flow for the dose
        map); False if it was skipped."""
        v = self._vehicle(vehicle)
        t = float(t)
        x, y = float(xy[0]), float(xy[1])  # type: ignore[index]
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y)) or (
            t < self._last_t[v]
        ):
            self._skipped += 1
            return False
        self._samples += 1
        if airborne:
            self._first_air[v] = min(self._first_air[v], t)
            self._last_air[v] = max(self._last_air[v], t)
        pump_on = bool(pump_on)
        if on_plan and self._tree[v] is not None:
            self._pend[v].append((x, y, pump_on))
            self._pend_n[v] += 1
            if self._pend_n[v] >= _FLUSH_AT:
                self._flush(v)
        q = math.nan if flow_l_min is None else float(flow_l_min)
        sp = math.nan if speed_m_s is None else float(speed_m_s)
        if pump_on:
            if self._has_last[v] and self._last_on[v]:
                px, py = self._last_x[v], self._last_y[v]
                dt = t - self._last_t[v]
                if self._joins(dt, x - px, y - py):
                    qm, vm = 0.5 * (self._last_q[v] + q), 0.5 * (self._last_v[v] + sp)
                    self._stamp(v, px, py, x, y, qm, vm, dt)
                else:
                    self._stamp(v, x, y, x, y)
            else:
                self._new_pass(v)
                self._stamp(v, x, y, x, y)
        self._has_last[v] = True
        self._last_t[v], self._last_x[v], self._last_y[v] = t, x, y
        self._last_on[v] = pump_on
        self._last_q[v], self._last_v[v] = q, sp
        return True

    def add_many(
        self,
        vehicle: int,
        t: npt.ArrayLike,
        xy: npt.ArrayLike,
        pump_on: npt.ArrayLike,
        *,
        airborne: npt.ArrayLike = True,
        on_plan: npt.ArrayLike = True,
        flow_l_min: npt.ArrayLike | None = None,
        speed_m_s: npt.ArrayLike | None = None,
    ) -> int:
        """Feed samples of one vehicle in time order: ``t`` (n,), ``xy`` (n, 2|3), ``pump_on``,
        ``airborne``, ``on_plan`` (n,) or scalars. Same result as ``add`` one by one; returns
        the number of accepted samples."""
        v = self._vehicle(vehicle)
        ts = np.asarray(t, dtype=float).ravel()
        n = ts.size
        pts = np.asarray(xy, dtype=float)
        if n == 0 and pts.size == 0:
            return 0
        if pts.ndim != 2 or pts.shape[0] != n or pts.shape[1] not in (2, 3):
            raise ValueError(f"xy must be ({n}, 2|3), got {pts.shape}")
        pump = np.broadcast_to(np.asarray(pump_on, dtype=bool), (n,))
        air = np.broadcast_to(np.asarray(airborne, dtype=bool), (n,))
        plan_flag = np.broadcast_to(np.asarray(on_plan, dtype=bool), (n,))
        flows = np.broadcast_to(
            np.asarray(math.nan if flow_l_min is None else flow_l_min, dtype=float), (n,)
        )
        speeds = np.broadcast_to(
            np.asarray(math.nan if speed_m_s is None else speed_m_s, dtype=float), (n,)
        )
        finite = np.isfinite(ts) & np.isfinite(pts[:, :2]).all(axis=1)
        # Accepted ⇔ finite and not older than the latest accepted sample before it; the
        # latest accepted time equals the running max over the finite ones (induction).
        tf = np.where(finite, ts, -np.inf)
        before = np.maximum.accumulate(np.concatenate([[self._last_t[v]], tf[:-1]]))
        ok = finite & (ts >= before)
        k = int(ok.sum())
        self._skipped += n - k
        if k == 0:
            return 0
        self._samples += k
        ts, x, y = ts[ok], pts[ok, 0], pts[ok, 1]
        pump, air, plan_flag = pump[ok], air[ok], plan_flag[ok]
        flows, speeds = flows[ok], speeds[ok]
        if air.any():
            ta = ts[air]
            self._first_air[v] = min(self._first_air[v], float(ta.min()))
            self._last_air[v] = max(self._last_air[v], float(ta.max()))
        if self._tree[v] is not None and plan_flag.any():
            self._pend_arr[v].append(np.column_stack([x, y, pump])[plan_flag])
            self._pend_n[v] += int(plan_flag.sum())
            if self._pend_n[v] >= _FLUSH_AT:
                self._flush(v)
        # Predecessor of each accepted sample (the stored state for the first one).
        has_prev = np.ones(k, dtype=bool)
        has_prev[0] = self._has_last[v]
        prev_on = np.concatenate([[self._last_on[v]], pump[:-1]]) & has_prev
        prev_t = np.concatenate([[self._last_t[v]], ts[:-1]])
        prev_x = np.concatenate([[self._last_x[v]], x[:-1]])
        prev_y = np.concatenate([[self._last_y[v]], y[:-1]])
        dt = ts - prev_t
        dx, dy = x - prev_x, y - prev_y
        joins = dt <= self._max_gap
        if self._max_speed is not None:
            reach = self._max_speed * dt + _JUMP_SLACK_M
            joins &= dx * dx + dy * dy <= reach * reach
        chain = pump & prev_on & joins
        new = pump & ~prev_on
        qm = 0.5 * (np.concatenate([[self._last_q[v]], flows[:-1]]) + flows)
        vm = 0.5 * (np.concatenate([[self._last_v[v]], speeds[:-1]]) + speeds)
        on_idx = np.nonzero(pump)[0]
        for c, s, ax, ay, bx, by, q, sp, d in zip(
            chain[on_idx].tolist(),
            new[on_idx].tolist(),
            prev_x[on_idx].tolist(),
            prev_y[on_idx].tolist(),
            x[on_idx].tolist(),
            y[on_idx].tolist(),
            qm[on_idx].tolist(),
            vm[on_idx].tolist(),
            dt[on_idx].tolist(),
            strict=True,
        ):
            if s:
                self._new_pass(v)
            if c:
                self._stamp(v, ax, ay, bx, by, q, sp, d)
            else:
                self._stamp(v, bx, by, bx, by)
        self._has_last[v] = True
        self._last_t[v], self._last_x[v], self._last_y[v] = (
            float(ts[-1]),
            float(x[-1]),
            float(y[-1]),
        )
        self._last_on[v] = bool(pump[-1])
        self._last_q[v], self._last_v[v] = float(flows[-1]), float(speeds[-1])
        return k

    def _joins(self, dt: float, dx: float, dy: float) -> bool:
        """Whether a segment of duration dt and displacement (dx, dy) may be stamped."""
        if not dt <= self._max_gap:
            return False
        if self._max_speed is None:
            return True
        reach = self._max_speed * dt + _JUMP_SLACK_M
        return dx * dx + dy * dy <= reach * reach

    def _new_pass(self, v: int) -> None:
        self._n_passes[v] += 1
        if self._pid[v] >= _PID_MAX:  # ids restart; exact, see the module docstring
            self._last[v].fill(0)
            self._dose_pid[v].fill(0)
            self._pid[v] = 0
        self._pid[v] += 1

    def _stamp(
        self,
        v: int,
        ax: float,
        ay: float,
        bx: float,
        by: float,
        flow: float = math.nan,
        speed: float = math.nan,
        dt: float = 0.0,
    ) -> None:
        """Stamp the capsule of radius r around [a, b] into vehicle v's current pass, and
        its dose (mean ``flow`` l/min, ``speed`` m/s over ``dt`` s; see the module docstring)
        on the strip it sweeps, or its disc, into the dose map."""
        res, r = self._res, self._radius
        # Cells whose centre (o + (i + ½)·res) lies within the bounding box grown by r.
        c0 = max(math.ceil((min(ax, bx) - r - self._ox) / res - 0.5), 0)
        c1 = min(math.floor((max(ax, bx) + r - self._ox) / res - 0.5) + 1, self._nx)
        r0 = max(math.ceil((min(ay, by) - r - self._oy) / res - 0.5), 0)
        r1 = min(math.floor((max(ay, by) + r - self._oy) / res - 0.5) + 1, self._ny)
        if c0 >= c1 or r0 >= r1:
            return
        px = (self._cx[c0:c1] - ax).astype(np.float32)
        py = (self._cy[r0:r1] - ay).astype(np.float32)[:, None]
        pid = self._pid[v]
        ux, uy = bx - ax, by - ay
        l2 = ux * ux + uy * uy
        volume = flow * dt / 60.0
        density = math.nan  # l/m² on the capsule's cells this pass has not dosed yet
        if volume > 0.0 and l2 > 0.0:  # (False for NaN too)
            if speed >= _HOVER_SPEED:
                density = flow / (60.0 * 2.0 * self._radius * speed)
            elif math.isnan(speed):
                density = volume / (2.0 * self._radius * math.sqrt(l2))
        ahead = None
        if l2 > 0.0:
            s = px * (ux / l2) + py * (uy / l2)
            if density > 0.0:
                ahead = s >= 0.0  # not behind a: a pass's swath starts where its pump did
            np.clip(s, 0.0, 1.0, out=s)
            ex = px - s * ux
            ey = py - s * uy
            ex *= ex
            ey *= ey
            ex += ey
            hit = ex <= self._r2
        else:
            hit = px * px + py * py <= self._r2
        if density > 0.0:
            dp = self._dose_pid[v][r0:r1, c0:c1]
            fresh = hit & ahead & (dp != pid)
            self._dose[r0:r1, c0:c1][fresh] += density
            dp[fresh] = pid
        elif volume > 0.0:  # standing or hovering: the volume piles up on its disc
            disc = hit if l2 == 0.0 else (px * px + py * py <= self._r2)
            self._dose[r0:r1, c0:c1][disc] += volume / (math.pi * self._radius**2)
        last = self._last[v][r0:r1, c0:c1]
        hit &= last != pid
        self._passes[r0:r1, c0:c1] += hit
        last[hit] = pid

    # -- deviation ----------------------------------------------------------------------------

    def _flush(self, v: int) -> None:
        if self._pend_n[v] == 0:
            return
        chunks = list(self._pend_arr[v])
        if self._pend[v]:
            chunks.append(np.asarray(self._pend[v], dtype=float))
        self._pend[v] = []
        self._pend_arr[v] = []
        self._pend_n[v] = 0
        pts = np.concatenate(chunks)
        tree = self._tree[v]
        assert tree is not None
        self._dev[v].append(_distances(tree, pts[:, :2]).astype(np.float32))
        stree = self._spray_tree[v]
        on = pts[:, 2] > 0.5
        if stree is not None and on.any():
            self._sdev[v].append(_distances(stree, pts[on, :2]).astype(np.float32))

    def _deviations(self, which: list[list[np.ndarray]], v: int) -> np.ndarray:
        return np.concatenate(which[v]) if which[v] else np.empty(0, dtype=np.float32)

    # -- figures ------------------------------------------------------------------------------

    def coverage(self) -> CoverageFigures:
        """Sprayable, sprayed, missed and over-sprayed area now."""
        return figures(self._grid, self._passes)

    def figures(self) -> LiveFigures:
        """All metrics now (coverage, deviation, operation time)."""
        for v in range(self._n):
            self._flush(v)
        dev = [self._deviations(self._dev, v) for v in range(self._n)]
        sdev = [self._deviations(self._sdev, v) for v in range(self._n)]
        first = min(self._first_air)
        last = max(self._last_air)
        return LiveFigures(
            coverage=self.coverage(),
            deviation=Deviation.of(np.concatenate(dev)),
            deviation_by_vehicle=tuple(Deviation.of(d) for d in dev),
            spray_deviation=Deviation.of(np.concatenate(sdev)) if self._has_spray_plan else None,
            spray_deviation_by_vehicle=tuple(
                Deviation.of(d) if self._spray_tree[v] is not None else None
                for v, d in enumerate(sdev)
            ),
            first_airborne_t=first if math.isfinite(first) else None,
            last_airborne_t=last if math.isfinite(last) else None,
            samples=self._samples,
            skipped=self._skipped,
            passes=sum(self._n_passes),
            dose=self.dose_figures(),
        )

    @property
    def dose_l_ha(self) -> np.ndarray:
        """(ny, nx) applied dose [l/ha] (a view of the map: do not modify)."""
        return self._dose * np.float32(M2_PER_HA)

    def dose_figures(self) -> DoseFigures | None:
        """Dose against the target rate (None without one)."""
        if self._target is None:
            return None
        m = self._grid.sprayable
        total = int(m.sum())
        if total == 0:
            return DoseFigures(self._target, None, 0.0, 0.0, 0.0)
        d = self._dose[m].astype(float) * M2_PER_HA
        sprayed = self._passes[m] > 0
        lo, hi = (1.0 - DOSE_BAND) * self._target, (1.0 + DOSE_BAND) * self._target
        within = int(((d >= lo) & (d <= hi)).sum())
        under = int((sprayed & (d < lo)).sum())
        over = int((d > hi).sum())
        return DoseFigures(
            target_l_ha=self._target,
            mean_l_ha=float(d[sprayed].mean()) if sprayed.any() else None,
            within_pct=100.0 * within / total,
            under_pct=100.0 * under / total,
            over_pct=100.0 * over / total,
        )

    # -- snapshots ----------------------------------------------------------------------------

    def snapshot(self) -> bytes:
        """The whole map and per-vehicle state, compressed (``np.savez_compressed``)."""
        for v in range(self._n):
            self._flush(v)
        n = self._n
        open_bits = np.stack(
            [
                np.packbits(self._last[v] == self._pid[v])
                if self._last_on[v] and self._pid[v] > 0
                else np.zeros((self._ny * self._nx + 7) // 8, dtype=np.uint8)
                for v in range(n)
            ]
        )

        def cat(arrs: list[np.ndarray | None], dtype: Any, width: int) -> np.ndarray:
            parts = [a for a in arrs if a is not None]
            if not parts:
                return np.zeros((0, width) if width else 0, dtype=dtype)
            return np.concatenate(parts).astype(dtype)

        def lens(arrs: list[np.ndarray | None]) -> np.ndarray:
            return np.array([-1 if a is None else len(a) for a in arrs], dtype=np.int64)

        dev = [self._deviations(self._dev, v) for v in range(n)]
        sdev = [self._deviations(self._sdev, v) for v in range(n)]
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            version=np.int64(SNAPSHOT_VERSION),
            config=np.array(
                [
                    self._grid.origin[0],
                    self._grid.origin[1],
                    self._res,
                    self._radius,
                    self._max_gap,
                    math.nan if self._max_speed is None else self._max_speed,
                ]
            ),
            shape=np.array([n, self._ny, self._nx], dtype=np.int64),
            sprayable=np.packbits(self._grid.sprayable),
            passes=self._passes,
            dose=self._dose,
            last_q=np.array(self._last_q),
            last_v=np.array(self._last_v),
            target=np.array(math.nan if self._target is None else self._target),
            open_bits=open_bits,
            dose_bits=np.stack(
                [
                    np.packbits(self._dose_pid[v] == self._pid[v])
                    if self._last_on[v] and self._pid[v] > 0
                    else np.zeros((self._ny * self._nx + 7) // 8, dtype=np.uint8)
                    for v in range(n)
                ]
            ),
            has_last=np.array(self._has_last),
            last_t=np.array(self._last_t),
            last_xy=np.array([self._last_x, self._last_y]).T,
            last_on=np.array(self._last_on),
            pid=np.array(self._pid, dtype=np.int64),
            n_passes=np.array(self._n_passes, dtype=np.int64),
            air=np.array([self._first_air, self._last_air]).T,
            counters=np.array([self._samples, self._skipped], dtype=np.int64),
            plan_len=lens(self._plan_xy),
            plan_xy=cat(self._plan_xy, float, 2),
            spray_len=lens(self._plan_on),
            spray_on=cat(self._plan_on, bool, 0),
            dev_len=lens(dev),
            dev=cat(dev, np.float32, 0),
            sdev_len=lens(sdev),
            sdev=cat(sdev, np.float32, 0),
        )
        return buf.getvalue()

    @classmethod
    def restore(cls, data: bytes) -> LiveCoverage:
        """The map a :meth:`snapshot` was taken of, ready to continue."""
        try:
            z = np.load(io.BytesIO(data), allow_pickle=False)
            version = int(z["version"]) if isinstance(z, np.lib.npyio.NpzFile) else None
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as e:
            raise ValueError(f"not a coverage snapshot: {e}") from e
        if version is None:
            raise ValueError("not a coverage snapshot: not an .npz archive")
        with z:
            if version not in (1, SNAPSHOT_VERSION):
                raise ValueError(f"unsupported coverage snapshot version {version}")
            ox, oy, res, radius, max_gap, max_speed = z["config"].tolist()
            n, ny, nx = z["shape"].tolist()
            sprayable = np.unpackbits(z["sprayable"], count=ny * nx).astype(bool)
            grid = CoverageGrid(
                origin=(ox, oy), resolution=res, sprayable=sprayable.reshape(ny, nx)
            )

            def split(flat: np.ndarray, lengths: np.ndarray) -> list[np.ndarray | None]:
                out: list[np.ndarray | None] = []
                i = 0
                for m in lengths.tolist():
                    if m < 0:
                        out.append(None)
                    else:
                        out.append(flat[i : i + m].copy())
                        i += m
                return out

            cov = cls.__new__(cls)
            target = float(z["target"]) if version >= 2 else math.nan
            cov._init(
                grid,
                radius,
                n,
                max_gap,
                None if math.isnan(max_speed) else max_speed,
                None if math.isnan(target) else target,
            )
            if version >= 2:
                cov._dose[...] = z["dose"]
                for v in range(n):
                    bits = np.unpackbits(z["dose_bits"][v], count=ny * nx).astype(bool)
                    cov._dose_pid[v][bits.reshape(ny, nx)] = z["pid"].tolist()[v]
                cov._last_q = z["last_q"].tolist()
                cov._last_v = z["last_v"].tolist()
            cov._set_plan(split(z["plan_xy"], z["plan_len"]), split(z["spray_on"], z["spray_len"]))
            cov._passes[...] = z["passes"]
            pid = z["pid"].tolist()
            bits = z["open_bits"]
            for v in range(n):
                stamped = np.unpackbits(bits[v], count=ny * nx).astype(bool).reshape(ny, nx)
                cov._last[v][stamped] = pid[v]
            cov._has_last = [bool(b) for b in z["has_last"]]
            cov._last_t = z["last_t"].tolist()
            cov._last_x = z["last_xy"][:, 0].tolist()
            cov._last_y = z["last_xy"][:, 1].tolist()
            cov._last_on = [bool(b) for b in z["last_on"]]
            cov._pid = pid
            cov._n_passes = z["n_passes"].tolist()
            cov._first_air = z["air"][:, 0].tolist()
            cov._last_air = z["air"][:, 1].tolist()
            cov._samples, cov._skipped = z["counters"].tolist()
            for v, d in enumerate(split(z["dev"], z["dev_len"])):
                cov._dev[v] = [d] if d is not None and d.size else []
            for v, d in enumerate(split(z["sdev"], z["sdev_len"])):
                cov._sdev[v] = [d] if d is not None and d.size else []
        return cov
