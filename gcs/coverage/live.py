"""Live as-applied coverage: a passes-per-cell map built sample by sample from telemetry.

:class:`LiveCoverage` keeps the paper's metrics (DESIGN §4) up to date while the fleet flies:
missed and over-sprayed area of the sprayable region, max trajectory deviation and operation
time. Pure numpy (plus shapely for the region and the planned paths), no I/O, and **not
thread-safe**: the caller serialises calls (one owner task, or a lock around it).

This module holds the map's state, its sample rules and its passes; its parts, one concern
each (each module's docstring has its maths and its choices):

- :mod:`.live_stamp`: the exact capsule of a segment into the passes and dose maps;
- :mod:`.live_dose`: the dose per segment, the dose map in l/ha and its figures;
- :mod:`.live_deviation`: the planned paths and the distance of the flown samples to them;
- :mod:`.live_snapshot`: the whole map to bytes and back.

Grid. The same grid as :mod:`gcs.coverage.raster` (:class:`CoverageGrid`: the region's bounds
plus one cell, a cell is sprayable if its centre lies in the region), so the live map and the
planner's predicted coverage are measured the same way.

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

Operation time = last − first time of the samples flagged ``airborne`` (over all vehicles):
first take-off to last landing, as long as the caller flags the samples in between.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import shapely

from gcs.coverage.live_deviation import Deviation, DeviationMixin
from gcs.coverage.live_dose import DOSE_BAND, DoseFigures, DoseMixin
from gcs.coverage.live_snapshot import SNAPSHOT_VERSION, SnapshotMixin
from gcs.coverage.live_stamp import StampMixin
from gcs.coverage.raster import CoverageFigures, CoverageGrid, figures

if TYPE_CHECKING:
    from gcs.planning.plan import Plan

__all__ = [
    "DOSE_BAND",
    "SNAPSHOT_VERSION",
    "Deviation",
    "DoseFigures",
    "LiveCoverage",
    "LiveFigures",
]

_JUMP_SLACK_M = 0.5  # position noise allowed on top of max_speed·Δt before a jump is a gap
_PID_MAX = np.iinfo(np.uint16).max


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


class LiveCoverage(StampMixin, DoseMixin, DeviationMixin, SnapshotMixin):
    """Passes per cell of the sprayable region, stamped incrementally from telemetry.

    ``region``: the sprayable region in local ENU metres (``Field.sprayable()``: field minus
    holes and obstacle footprints). ``planned_paths[v]``: vehicle v's planned (n, 2|3) ENU
    polyline (or None), ``planned_spray[v]`` its (n,) pump flags (or None), for the deviation
    metric. See the module docstring for the rules and the modules of its parts (the mixins).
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
        if on_plan:
            self._queue(v, x, y, pump_on)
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
        self._queue_many(v, x, y, pump, plan_flag)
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

    # -- figures ------------------------------------------------------------------------------

    def coverage(self) -> CoverageFigures:
        """Sprayable, sprayed, missed and over-sprayed area now."""
        return figures(self._grid, self._passes)

    def figures(self) -> LiveFigures:
        """All metrics now (coverage, deviation, operation time)."""
        dev, dev_by_vehicle, spray_dev, spray_dev_by_vehicle = self._deviation_figures()
        first = min(self._first_air)
        last = max(self._last_air)
        return LiveFigures(
            coverage=self.coverage(),
            deviation=dev,
            deviation_by_vehicle=dev_by_vehicle,
            spray_deviation=spray_dev,
            spray_deviation_by_vehicle=spray_dev_by_vehicle,
            first_airborne_t=first if math.isfinite(first) else None,
            last_airborne_t=last if math.isfinite(last) else None,
            samples=self._samples,
            skipped=self._skipped,
            passes=sum(self._n_passes),
            dose=self.dose_figures(),
        )
