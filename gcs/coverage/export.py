"""The live coverage map for a map client: GeoJSON polygons and a north-up PNG overlay.

GeoJSON (:func:`coverage_geojson`). Three MultiPolygon features in WGS84 lon/lat, ``kind`` =

- ``sprayed``: ground with ≥ 1 pass (it *includes* the over-sprayed ground, as ``sprayed_m2``
  of the figures does: draw ``over_sprayed`` on top of it),
- ``over_sprayed``: ≥ 2 passes,
- ``missed``: sprayable ground with 0 passes,

each with ``area_m2``, the area of the drawn polygon in the local ENU plane, and
``raster_area_m2``, the same layer's area on the full raster (what the figures report: show
that number, draw the polygon).

Vectorising. The raster is coarsened to the display resolution (default 0.5 m, ``k × k``
cells per block, ``k = round(display / resolution)``). A block belongs to a layer if **more
than half of the block's cells** (not of its sprayable cells) are in that layer
(``threshold=0.5``). This is a majority vote on area, so along a straight layer edge the
blocks gained and lost balance and the drawn area is unbiased; counting a block if most of its
*sprayable* cells qualify would instead add a half-block strip along the field edge and every
hole. The price: features thinner than half a block disappear from the drawing (never from the
figures, which come from the full raster) — typically the 10–20 cm over-spray strips where
neighbouring lanes overlap slightly. ``threshold=0`` ("any cell") shows them, widened to a
block, at the cost of overstating their area; the PNG keeps the full resolution. Either way
the drawn area differs from the raster's by at most about half a block per metre of layer
boundary (plus the simplification).

Polygons. Blocks are turned into rectangles by merging each row's runs of blocks, and runs
with the same columns in consecutive rows into one rectangle; ``shapely.union_all`` dissolves
them and ``simplify(display / 2)`` (topology-preserving, so valid) removes the staircase. The
output is bounded: if the three layers hold more than ``max_coords`` vertices, the tolerance
doubles until they fit. Coordinates go to lon/lat with :meth:`gcs.geo.LocalFrame.to_lonlat`
(vertex-wise) and are rounded to ``decimals`` (8: ~1 mm).

PNG (:func:`coverage_png`, :func:`coverage_png_bounds`). One pixel per cell (or per block of
``k × k`` cells if a side would exceed ``max_size``), north up (row 0 of the image is the
grid's northern row). Transparent outside the sprayable area; missed red; sprayed once green;
over-sprayed orange, darker with the pass count (2, 3, 4, ≥ 5). A block is drawn if at least
half its cells are sprayable, in the class (missed / once / over) most of its sprayable cells
have, at the highest pass count in it. The image covers the grid's ENU rectangle;
:func:`coverage_png_bounds` gives that rectangle's lon/lat bounding box and its four corners
(top-left, top-right, bottom-right, bottom-left, as MapLibre's image source wants). The ENU
rectangle's edges are not exactly parallels and meridians: a parallel curves away from an ENU
line by about x²·tan(lat)/2R (0.8 mm at 100 m from the origin, 8 cm at 1 km, at 45°), so a
bbox overlay (Leaflet) is good for a field and the four corners are exact.
"""

from __future__ import annotations

import io
from typing import Any

import numpy as np
import shapely
from PIL import Image
from shapely.geometry import MultiPolygon, mapping

from gcs.coverage.live import LiveCoverage
from gcs.geo import LocalFrame

__all__ = [
    "DOSE_CLASSES",
    "coverage_geojson",
    "coverage_png",
    "coverage_png_bounds",
    "dose_png",
    "layer_cells",
    "layer_masks",
]

KINDS = ("sprayed", "over_sprayed", "missed")

# RGBA: missed, once, then over-sprayed by pass count 2, 3, 4, ≥ 5.
_MISSED = (220, 30, 30, 200)
_ONCE = (40, 170, 60, 160)
_OVER = ((255, 165, 0, 200), (235, 120, 0, 210), (205, 80, 0, 220), (165, 45, 0, 230))


def _factor(cov: LiveCoverage, resolution: float) -> int:
    if not resolution > 0:
        raise ValueError(f"display resolution must be positive, got {resolution}")
    return max(1, round(resolution / cov.resolution))


def _blocks(a: np.ndarray, k: int, reduce: str = "sum") -> np.ndarray:
    """(ny, nx) → (⌈ny/k⌉, ⌈nx/k⌉) sums (or maxima) over k × k blocks, zero-padded."""
    if k == 1:
        return a.astype(np.int64) if reduce == "sum" else a
    ny, nx = a.shape
    by, bx = -(-ny // k), -(-nx // k)
    p = np.zeros((by * k, bx * k), dtype=a.dtype)
    p[:ny, :nx] = a
    p = p.reshape(by, k, bx, k)
    return p.sum(axis=(1, 3), dtype=np.int64) if reduce == "sum" else p.max(axis=(1, 3))


def layer_cells(cov: LiveCoverage) -> dict[str, np.ndarray]:
    """Cell masks of the three layers at the map's resolution. Row 0 is the southern row."""
    spr = cov.grid.sprayable
    count = cov.passes
    return {
        "sprayed": spr & (count >= 1),
        "over_sprayed": spr & (count >= 2),
        "missed": spr & (count == 0),
    }


def layer_masks(
    cov: LiveCoverage, resolution: float = 0.5, threshold: float = 0.5
) -> tuple[dict[str, np.ndarray], int]:
    """Block masks of the three layers at the display resolution (a block is in a layer if
    more than ``threshold`` of its cells are) and the block size k in cells."""
    if not 0.0 <= threshold < 1.0:
        raise ValueError(f"threshold must be in [0, 1), got {threshold}")
    k = _factor(cov, resolution)
    need = threshold * k * k
    return {kind: _blocks(m, k) > need for kind, m in layer_cells(cov).items()}, k


def _rectangles(mask: np.ndarray) -> np.ndarray:
    """(m, 4) [row0, row1, col0, col1) rectangles covering a boolean mask exactly: row runs,
    merged with the identical runs of the next rows."""
    edges = np.diff(np.pad(mask, ((0, 0), (1, 1))).astype(np.int8), axis=1)
    rows, c0 = np.nonzero(edges == 1)
    _, c1 = np.nonzero(edges == -1)  # row-major order: pairs with the starts
    if rows.size == 0:
        return np.zeros((0, 4), dtype=np.int64)
    order = np.lexsort((rows, c1, c0))
    rows, c0, c1 = rows[order], c0[order], c1[order]
    fresh = np.ones(rows.size, dtype=bool)
    fresh[1:] = (c0[1:] != c0[:-1]) | (c1[1:] != c1[:-1]) | (rows[1:] != rows[:-1] + 1)
    start = np.nonzero(fresh)[0]
    stop = np.append(start[1:], rows.size) - 1
    return np.column_stack([rows[start], rows[stop] + 1, c0[start], c1[start]])


def _polygonal(geom: shapely.Geometry) -> MultiPolygon:
    parts = shapely.get_parts(geom)
    polys = [p for p in parts if isinstance(p, shapely.Polygon) and not p.is_empty]
    return MultiPolygon(polys)


def coverage_geojson(
    cov: LiveCoverage,
    frame: LocalFrame,
    *,
    resolution: float = 0.5,
    threshold: float = 0.5,
    max_coords: int = 50_000,
    decimals: int = 8,
) -> dict[str, Any]:
    """The map as a GeoJSON FeatureCollection (lon/lat) of ``sprayed``, ``over_sprayed`` and
    ``missed`` MultiPolygons with ``kind``, ``area_m2`` (drawn) and ``raster_area_m2`` (the
    figure); see the module docstring."""
    if max_coords < 1:
        raise ValueError(f"max_coords must be at least 1, got {max_coords}")
    masks, k = layer_masks(cov, resolution, threshold)
    raster = {kind: float(m.sum()) * cov.grid.cell_area for kind, m in layer_cells(cov).items()}
    size = k * cov.resolution
    ox, oy = cov.grid.origin
    unions: dict[str, shapely.Geometry] = {}
    for kind in KINDS:
        r = _rectangles(masks[kind])
        boxes = shapely.box(
            ox + r[:, 2] * size, oy + r[:, 0] * size, ox + r[:, 3] * size, oy + r[:, 1] * size
        )
        unions[kind] = shapely.union_all(boxes)
    tol = size / 2
    while True:
        shapes = {kind: _polygonal(shapely.simplify(g, tol)) for kind, g in unions.items()}
        n = sum(shapely.get_num_coordinates(g) for g in shapes.values())
        if n <= max_coords or tol > 1e4:
            break
        tol *= 2

    def rounded(c: np.ndarray) -> np.ndarray:
        lon, lat = frame.to_lonlat(c[:, 0], c[:, 1])
        return np.round(np.column_stack([lon, lat]), decimals)

    features = []
    for kind in KINDS:
        g = shapes[kind]
        features.append(
            {
                "type": "Feature",
                "id": kind,
                "properties": {
                    "kind": kind,
                    "area_m2": round(float(g.area), 3),
                    "raster_area_m2": round(raster[kind], 3),
                    "resolution_m": size,
                    "simplify_m": tol,
                },
                "geometry": mapping(shapely.transform(g, rounded)),
            }
        )
    return {"type": "FeatureCollection", "features": features}


def _png_factor(cov: LiveCoverage, max_size: int) -> int:
    if max_size < 1:
        raise ValueError(f"max_size must be at least 1, got {max_size}")
    ny, nx = cov.grid.shape
    return max(1, -(-max(ny, nx) // max_size))


def coverage_png(cov: LiveCoverage, *, max_size: int = 4096) -> bytes:
    """The map as a north-up RGBA PNG (one pixel per cell, coarser only beyond ``max_size``)."""
    k = _png_factor(cov, max_size)
    spr = cov.grid.sprayable
    count = cov.passes
    if k == 1:
        drawn = spr
        level = np.where(spr, np.minimum(count, 5), 0).astype(np.int64)
    else:
        n_spr = _blocks(spr, k)
        n_missed = _blocks(spr & (count == 0), k)
        n_once = _blocks(spr & (count == 1), k)
        n_over = n_spr - n_missed - n_once
        top = _blocks(np.where(spr, np.minimum(count, 5), 0).astype(np.uint8), k, "max")
        drawn = 2 * n_spr >= k * k
        level = np.where(
            (n_missed >= n_once) & (n_missed >= n_over),
            0,
            np.where(n_once >= n_over, 1, np.maximum(top, 2)),
        )
    lut = np.array([_MISSED, _ONCE, *_OVER], dtype=np.uint8)
    rgba = lut[level]
    rgba[~drawn] = 0
    img = Image.fromarray(np.ascontiguousarray(rgba[::-1]))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


# dose classes against the target (share of the target rate)
_DOSE_LUT = np.array(
    [
        (220, 30, 30, 200),
        (250, 200, 40, 200),
        (200, 230, 90, 170),
        (40, 170, 60, 160),
        (60, 140, 230, 190),
        (90, 40, 200, 220),
    ],
    dtype=np.uint8,
)
DOSE_CLASSES = ("none", "<50%", "50-90%", "90-110%", "110-150%", ">150%")


def dose_png(cov: LiveCoverage, target_l_ha: float | None = None, *, max_size: int = 4096) -> bytes:
    """The applied dose as a north-up RGBA PNG in the classes of ``DOSE_CLASSES`` against
    ``target_l_ha`` (default: the map's target, else the median dose of the sprayed cells);
    blocks of k × k cells (beyond ``max_size``) show their mean. Same pixels as
    :func:`coverage_png` (``coverage_png_bounds`` places both)."""
    k = _png_factor(cov, max_size)
    spr = cov.grid.sprayable
    d = np.where(spr, cov.dose_l_ha, 0.0)
    if target_l_ha is None:
        f = cov.dose_figures()
        target_l_ha = f.target_l_ha if f is not None else None
    if target_l_ha is None:
        on = d[spr & (d > 0)]
        target_l_ha = float(np.median(on)) if on.size else 1.0
    drawn = spr
    if k > 1:
        n_spr = _blocks(spr, k)
        drawn = 2 * n_spr >= k * k
        ny, nx = d.shape
        pad = np.zeros((-(-ny // k) * k, -(-nx // k) * k))
        pad[:ny, :nx] = d
        d = pad.reshape(pad.shape[0] // k, k, pad.shape[1] // k, k).sum(axis=(1, 3))
        d = d / np.maximum(n_spr, 1)
    ratio = d / target_l_ha
    level = np.digitize(ratio, [1e-9, 0.5, 0.9, 1.1 + 1e-9, 1.5])
    rgba = _DOSE_LUT[level]
    rgba[~drawn] = 0
    img = Image.fromarray(np.ascontiguousarray(rgba[::-1]))
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    return buf.getvalue()


def coverage_png_bounds(
    cov: LiveCoverage, frame: LocalFrame, *, max_size: int = 4096
) -> dict[str, Any]:
    """Where :func:`coverage_png` (same ``max_size``) lies: ``bounds`` [west, south, east,
    north] lon/lat, ``corners`` [[lon, lat]] top-left, top-right, bottom-right, bottom-left,
    ``bounds_enu`` [minx, miny, maxx, maxy] m, ``width``/``height`` px, ``pixel_m``."""
    k = _png_factor(cov, max_size)
    ny, nx = cov.grid.shape
    h, w = -(-ny // k), -(-nx // k)
    px = k * cov.resolution
    x0, y0 = cov.grid.origin
    x1, y1 = x0 + w * px, y0 + h * px
    lon, lat = frame.to_lonlat(np.array([x0, x1, x1, x0]), np.array([y1, y1, y0, y0]))
    return {
        "bounds": [float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())],
        "corners": [[float(a), float(b)] for a, b in zip(lon, lat, strict=True)],
        "bounds_enu": [x0, y0, x1, y1],
        "width": w,
        "height": h,
        "pixel_m": px,
    }
