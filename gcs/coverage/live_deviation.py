"""Deviation from the planned paths (:class:`DeviationMixin` of
:class:`gcs.coverage.live.LiveCoverage`).

Deviation. For samples flagged ``on_plan`` (the caller says when a vehicle is flying its plan,
or only feeds those), the horizontal distance to that vehicle's planned polyline (x, y of an
(n, 2) or (n, 3) path): the minimum over its segments of the point-to-segment distance
(:mod:`.live_stamp`). With thousands of plan segments a brute-force (points × segments) matrix
costs O(segments) per sample, so the segments go into a shapely STRtree and ``query_nearest``
returns the exact nearest-segment distance (GEOS), batched: samples are buffered and measured
in bulk at 4096 or when figures are read. If the plan's spray flags are given, pump-on samples
are also measured against the planned pump-on part only (``spray_deviation``): where the
swath actually went. Max and p95 (linear interpolation) per vehicle and overall; distances are
kept (float32, 4 bytes a sample: 1.6 MB for 30 min of 5 vehicles at 50 Hz) so p95 stays exact.

Plan. A vehicle's planned path may hold several polylines (a gap re-fly added after its share,
:meth:`DeviationMixin.add_planned_path`): an all-NaN row separates them, so no segment joins
two; a single finite point between separators is a point geometry.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import shapely

from gcs.coverage.raster import runs

FLUSH_AT = 4096  # buffered deviation samples per vehicle before they are measured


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


class DeviationMixin:
    """The planned paths, the samples waiting to be measured and their distances."""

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

    def _queue(self, v: int, x: float, y: float, pump_on: bool) -> None:
        """Buffer one on-plan sample of vehicle v for measuring (if it has a plan)."""
        if self._tree[v] is None:
            return
        self._pend[v].append((x, y, pump_on))
        self._pend_n[v] += 1
        if self._pend_n[v] >= FLUSH_AT:
            self._flush(v)

    def _queue_many(
        self, v: int, x: np.ndarray, y: np.ndarray, pump: np.ndarray, on_plan: np.ndarray
    ) -> None:
        """Buffer vehicle v's samples flagged ``on_plan`` for measuring (if it has a plan)."""
        if self._tree[v] is None or not on_plan.any():
            return
        self._pend_arr[v].append(np.column_stack([x, y, pump])[on_plan])
        self._pend_n[v] += int(on_plan.sum())
        if self._pend_n[v] >= FLUSH_AT:
            self._flush(v)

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

    def _deviation_figures(
        self,
    ) -> tuple[Deviation, tuple[Deviation, ...], Deviation | None, tuple[Deviation | None, ...]]:
        """All samples measured: deviation overall and per vehicle, then the same against
        the planned pump-on part (None without spray flags)."""
        for v in range(self._n):
            self._flush(v)
        dev = [self._deviations(self._dev, v) for v in range(self._n)]
        sdev = [self._deviations(self._sdev, v) for v in range(self._n)]
        return (
            Deviation.of(np.concatenate(dev)),
            tuple(Deviation.of(d) for d in dev),
            Deviation.of(np.concatenate(sdev)) if self._has_spray_plan else None,
            tuple(
                Deviation.of(d) if self._spray_tree[v] is not None else None
                for v, d in enumerate(sdev)
            ),
        )
