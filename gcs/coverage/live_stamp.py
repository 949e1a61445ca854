"""Stamping a segment into the live map (:class:`StampMixin` of
:class:`gcs.coverage.live.LiveCoverage`).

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

Counting. A stamp adds ``stamped & (last_pass ≠ current)`` to the passes per cell and then sets
``last_pass`` to the current pass (see :mod:`gcs.coverage.live`: a pass counts a cell once).

Dose (:mod:`.live_dose` for the densities). A segment with a strip density puts it on the
stamped cells not behind ``a`` (``s ≥ 0`` before the clip: a pass's swath starts where its
pump did) that its pass has not dosed yet (``dose_pass ≠ current``, then set); a segment with
volume but no strip density (hovering, standing) puts ``V / πr²`` on the disc around ``a``
(the whole stamp when ``a = b``).
"""

from __future__ import annotations

import math

import numpy as np

from gcs.coverage.live_dose import segment_dose


class StampMixin:
    """The capsule of one segment into the passes and dose maps."""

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
        volume, density = segment_dose(flow, speed, dt, l2, self._radius)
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
