"""Wind and sensitive edges (:class:`WindMixin` of :class:`gcs.mission.runtime.MissionRuntime`).

Wind. The wind at a vehicle is the larger of its autopilot's estimate (``WIND_COV``) and the
mission's ``wind_m_s``. Above ``wind_limit_m_s`` the preflight fails ("wind") and, while
spraying, the mission pauses (pumps off, clock frozen); it resumes once the strongest wind at
the vehicles has stayed 1 m/s below the limit for ``wind_resume_s`` of mission time. Only a
wind pause is resumed that way, never an operator's.

Sensitive edges. Where the plan sprays within the buffer of a sensitive edge
(``Plan.sensitive_edges``) that the wind now blows toward — the vehicle's own estimate, else
the mission's ``wind_from_deg``, else the plan's; a calm or unknown wind puts every edge
downwind — the pump is commanded off (:mod:`gcs.planning.drift`; the swath kept out of the
buffer as out of a hole), with an event on entry. The planner already left out the buffers of
the plan's own wind; this covers a wind that turned.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import shapely

from gcs.mission.state import Phase
from gcs.planning import drift


class WindMixin:
    """The wind at each vehicle, the wind pause, and the pump kept out of downwind buffers."""

    def _wind_of(self, i: int, s: Any = None) -> float:
        """Horizontal wind at vehicle i [m/s] (``s``: its state if already read): the larger
        of its autopilot's estimate and the mission's measured wind (0 when neither is known)."""
        w = (s if s is not None else self.links[i].state()).wind_enu
        est = math.hypot(w[0], w[1])
        given = self.cfg.wind_m_s or 0.0
        return max(est, given) if math.isfinite(est) else given

    def _check_wind(self, mono: float, states: Sequence[Any]) -> None:
        """Pause spraying while the wind (the strongest at any flying vehicle) is over the
        limit; resume once it has stayed 1 m/s below it for ``wind_resume_s``. An operator's
        own pause is never resumed by this."""
        c = self.cfg
        if c.wind_limit_m_s is None:
            return
        flying = [i for i in self.cohort_of if self.runs[i].phase == Phase.SPRAYING]
        if not flying and not self._wind_paused:
            return
        wind = max((self._wind_of(i, states[i]) for i in flying or self.cohort_of), default=0.0)
        if wind > c.wind_limit_m_s:
            self._wind_calm_since = math.inf
            if not self.paused:
                self._event(
                    None, f"wind {wind:.1f} m/s over the {c.wind_limit_m_s:g} m/s limit: paused"
                )
                self.pause()
                self._wind_paused = True
        elif self._wind_paused and self.paused:
            if wind > c.wind_limit_m_s - 1.0:
                self._wind_calm_since = math.inf
            elif not math.isfinite(self._wind_calm_since):
                self._wind_calm_since = mono
            elif (mono - self._wind_calm_since) * c.time_scale >= c.wind_resume_s:
                self._event(None, f"wind {wind:.1f} m/s, under the limit again: resumed")
                self._wind_paused = False
                self.resume()

    def _drift_wind(self, s: Any) -> float | None:
        """The wind direction the buffers follow: the vehicle's own estimate (None when it
        is calm), else the operator's, else the plan's (None: every edge keeps its buffer)."""
        if all(math.isfinite(w) for w in s.wind_enu[:2]):
            return drift.wind_from_deg_of(s.wind_enu)
        if self.cfg.wind_from_deg is not None:
            return self.cfg.wind_from_deg
        return self.plan.params.wind_from_deg

    def _in_drift_buffer(self, i: int, s: Any, ref_xy: np.ndarray) -> bool:
        """Vehicle i's swath would reach the buffer of a sensitive edge the wind blows
        toward now (:mod:`gcs.planning.drift`): its pump must be off. An event on entry."""
        edges = self.plan.sensitive_edges
        if not edges:
            return False
        wind = self._drift_wind(s)
        key = None if wind is None else round(wind / 5.0) % 72
        if key not in self._drift_zones:
            p = self.plan.params
            grow = p.spray_radius + p.spray_off_buffer
            zones = []
            for e in edges:
                z = drift.drift_zone(
                    [np.asarray(e.line)],
                    [np.asarray(e.normals)],
                    [e.buffer_m],
                    None if key is None else 5.0 * key,
                    grow,
                )
                if not z.is_empty:
                    shapely.prepare(z)
                    zones.append((e.name, z))
            self._drift_zones[key] = zones
        xy = s.enu[:2] if all(math.isfinite(v) for v in s.enu[:2]) else ref_xy[:2]
        pt = shapely.Point(float(xy[0]), float(xy[1]))
        name = next((n for n, z in self._drift_zones[key] if z.contains(pt)), None)
        inside = name is not None
        if inside and not self._in_drift[i]:
            wind_txt = "unknown or calm" if wind is None else f"from {wind:.0f}°"
            self._event(
                i,
                f"pump off: in the downwind buffer of sensitive edge {name or '(unnamed)'!r} "
                f"(wind {wind_txt})",
            )
        self._in_drift[i] = inside
        return inside
