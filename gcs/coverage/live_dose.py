"""The dose layer of the live map (:class:`DoseMixin` of :class:`gcs.coverage.live.LiveCoverage`).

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

:func:`segment_dose` gives a segment's volume and density; :mod:`.live_stamp` puts them on
the cells. The map is float32 l/m² (4 bytes a cell); :attr:`DoseMixin.dose_l_ha` scales it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.planning.dose import M2_PER_HA

HOVER_SPEED = 0.2  # m/s: slower than this, a segment's dose goes on its disc
DOSE_BAND = 0.10  # ±10 % of the target counts as on target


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


def segment_dose(
    flow: float, speed: float, dt: float, length2: float, radius: float
) -> tuple[float, float]:
    """``(V, density)`` of a segment of squared length ``length2`` flown in ``dt`` s at mean
    ``flow`` l/min and ``speed`` m/s: the volume V = q̄·Δt/60 [l] and the density [l/m²] on
    the strip it sweeps, NaN where V goes on the disc instead (hovering, standing, no flow)."""
    volume = flow * dt / 60.0
    density = math.nan  # l/m² on the capsule's cells this pass has not dosed yet
    if volume > 0.0 and length2 > 0.0:  # (False for NaN too)
        if speed >= HOVER_SPEED:
            density = flow / (60.0 * 2.0 * radius * speed)
        elif math.isnan(speed):
            density = volume / (2.0 * radius * math.sqrt(length2))
    return volume, density


class DoseMixin:
    """The applied dose map and its figures against the target rate."""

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
