"""As-applied coverage on a raster: passes per cell, missed and over-sprayed area.

The grid covers the sprayable region (field minus holes and obstacle footprints) at a fixed
resolution; a cell is sprayable if its centre lies in the region.

A *pass* is one uninterrupted pump-on run of one drone. A pass stamps every cell whose centre
lies within the spray radius of its path (the union of the capsules between consecutive
samples); a cell one pass stamps twice is sprayed once. Passes per cell are summed over all
passes of all drones, so:

- missed = sprayable cells with 0 passes,
- over-sprayed = sprayable cells with ≥ 2 passes (the paper's reading, DESIGN §4),
- percentages of the sprayable area.

Stamping uses the Euclidean distance transform (scipy.ndimage) of each pass's path, drawn
densely (every ¼ cell) into the pass's bounding window: it finds, for every cell, the nearest
drawn path point, and the cell is stamped if its centre is within the radius of that point.
Cost linear in the window's size, no per-segment Python loop; the footprint's edge is exact
but where the nearest drawn cell does not hold the nearest point (≤ a few cm at 0.1 m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage


@dataclass(frozen=True)
class CoverageGrid:
    """A raster over ``bounds`` at ``resolution`` metres; ``sprayable`` marks cells to spray."""

    origin: tuple[float, float]  # x, y of the lower-left corner of cell (0, 0)
    resolution: float
    sprayable: np.ndarray  # (ny, nx) bool

    @classmethod
    def from_region(cls, region: shapely.Geometry, resolution: float = 0.1) -> CoverageGrid:
        """Grid over the region's bounds (plus one cell) with the sprayable mask."""
        if resolution <= 0:
            raise ValueError(f"resolution must be positive, got {resolution}")
        minx, miny, maxx, maxy = region.bounds
        nx = int(np.ceil((maxx - minx) / resolution)) + 2
        ny = int(np.ceil((maxy - miny) / resolution)) + 2
        x0, y0 = minx - resolution, miny - resolution
        xs = x0 + (np.arange(nx) + 0.5) * resolution
        ys = y0 + (np.arange(ny) + 0.5) * resolution
        gx, gy = np.meshgrid(xs, ys)
        mask = shapely.contains_xy(region, gx, gy)
        return cls(origin=(x0, y0), resolution=resolution, sprayable=mask)

    @property
    def shape(self) -> tuple[int, int]:
        return self.sprayable.shape

    @property
    def cell_area(self) -> float:
        return self.resolution**2

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """(…, 2) integer (row, col) of the cells containing points ``xy``."""
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(int)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(int)
        return np.stack([row, col], axis=-1)


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges of the True runs in a 1-D boolean array."""
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0], strict=True))


def stamp_pass(grid: CoverageGrid, path: np.ndarray, radius: float, out: np.ndarray) -> None:
    """Add one pass (polyline (K, 2), K ≥ 1) of spray radius ``radius`` to ``out`` in place."""
    res = grid.resolution
    seg = np.diff(path, axis=0)
    lengths = np.hypot(seg[:, 0], seg[:, 1])
    if len(seg):
        # Densify to a quarter cell so the drawn centre line has no gaps.
        n = np.maximum(1, np.ceil(lengths / (res / 4)).astype(int))
        t = np.concatenate([np.arange(k) / k for k in n])
        idx = np.repeat(np.arange(len(seg)), n)
        pts = np.vstack([path[idx] + t[:, None] * seg[idx], path[-1:]])
    else:
        pts = path
    ny, nx = grid.shape
    pad = int(np.ceil(radius / res)) + 1
    rc = grid.cell_of(pts)
    r0, c0 = max(rc[:, 0].min() - pad, 0), max(rc[:, 1].min() - pad, 0)
    r1, c1 = min(rc[:, 0].max() + pad + 1, ny), min(rc[:, 1].max() + pad + 1, nx)
    if r0 >= r1 or c0 >= c1:
        return
    window = np.ones((r1 - r0, c1 - c0), dtype=bool)
    inside = (rc[:, 0] >= r0) & (rc[:, 0] < r1) & (rc[:, 1] >= c0) & (rc[:, 1] < c1)
    rows, cols = rc[inside, 0] - r0, rc[inside, 1] - c0
    window[rows, cols] = False
    # The path point drawn into each cell, so distances are measured to the path itself and
    # not to the centre of the cell it passes through.
    drawn = np.zeros((*window.shape, 2))
    drawn[rows, cols] = pts[inside]
    _, (ir, ic) = ndimage.distance_transform_edt(window, return_indices=True)
    near = drawn[ir, ic]
    cy = grid.origin[1] + (np.arange(r0, r1) + 0.5) * res
    cx = grid.origin[0] + (np.arange(c0, c1) + 0.5) * res
    dx = cx[None, :] - near[..., 0]
    dy = cy[:, None] - near[..., 1]
    out[r0:r1, c0:c1] += dx * dx + dy * dy <= radius * radius


def passes_per_cell(
    grid: CoverageGrid, tracks: list[np.ndarray], spray: list[np.ndarray], radius: float
) -> np.ndarray:
    """(ny, nx) number of passes stamping each cell, over all drones' pump-on runs."""
    count = np.zeros(grid.shape, dtype=np.int16)
    for xy, on in zip(tracks, spray, strict=True):
        for a, b in runs(np.asarray(on, bool)):
            # The pump runs from the first to the last pump-on sample of a run (between two
            # samples only when both are on).
            stamp_pass(grid, np.asarray(xy)[a:b, :2], radius, count)
    return count


@dataclass(frozen=True)
class CoverageFigures:
    """The paper's coverage figures for one flight (areas in m², shares in %)."""

    sprayable_m2: float
    sprayed_m2: float
    missed_m2: float
    over_sprayed_m2: float

    @property
    def missed_pct(self) -> float:
        return 100.0 * self.missed_m2 / self.sprayable_m2 if self.sprayable_m2 else 0.0

    @property
    def over_sprayed_pct(self) -> float:
        return 100.0 * self.over_sprayed_m2 / self.sprayable_m2 if self.sprayable_m2 else 0.0


def figures(grid: CoverageGrid, count: np.ndarray) -> CoverageFigures:
    """Missed and over-sprayed area of a passes-per-cell raster."""
    m = grid.sprayable
    a = grid.cell_area
    return CoverageFigures(
        sprayable_m2=float(m.sum() * a),
        sprayed_m2=float((m & (count >= 1)).sum() * a),
        missed_m2=float((m & (count == 0)).sum() * a),
        over_sprayed_m2=float((m & (count >= 2)).sum() * a),
    )
