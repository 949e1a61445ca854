"""The spray tank of a vehicle that reports none (PX4): estimated from the pump it was commanded.

PX4 has no sprayer module and sends no tank level of any kind, so the ground station knows the
liquid aboard only from what it told the pump to do. Given a fill ``F`` (litres, from the
operator or the farm system: "I filled it to this"), the level is

    V(t) = max(0, F − ∫ u(s) · Q_max / 60 · k · a(s) ds)      (s: wall seconds since the fill)

with ``u`` the last commanded pump fraction (0…1, held until the next command), ``Q_max`` the
pump's flow at full command [l/min] (the plan's ``pump_flow_max_l_min``), ``k`` the time scale
(mission seconds per wall second: a simulator's speed-up, 1 on real vehicles) and ``a`` 1
while the vehicle is armed, else 0: a disarmed PX4 outputs its disarmed values, so its pump
stands whatever was last commanded. ``u`` and ``a`` are piecewise constant, so the integral is
a sum of rectangles, exact between events; it is advanced at every event and evaluated
without side effects in between (:meth:`TankEstimate.level`).

Choices. A command counts from the moment it is sent, acknowledged or not: the vehicle acts on
it when it arrives, and a command whose acknowledgement was lost most likely ran. One the
autopilot explicitly refused is taken back (:meth:`TankEstimate.refused`) unless a newer one
was sent meanwhile. An unknown flow (``Q_max`` NaN) while pumping makes the level unknown
rather than a guess; a new fill makes it known again. Nothing here reads a clock or does I/O:
every method takes ``now`` (``time.monotonic()`` seconds), so a test can drive it exactly.
The estimate lives as long as the vehicle's link (the service keeps links across missions),
so the liquid left after one mission is what the next one starts from, until a new fill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

TankSource = Literal["reported", "estimated", "unknown"]

NAN = math.nan


@dataclass
class TankEstimate:
    """Litres left from a fill and the commanded pump (see the module docstring)."""

    flow_max_l_min: float = NAN  # Q_max: the pump's flow at full command [l/min]
    time_scale: float = 1.0  # k: mission seconds per wall second
    fill_l: float = NAN  # F: the last fill given (NaN: none, the level is unknown)
    used_l: float = 0.0  # pumped since that fill
    fraction: float = 0.0  # u: the last commanded pump fraction
    armed: bool = False  # a: outputs live
    t: float = NAN  # wall time the integral was last advanced to
    seq: int = 0  # number of the last pump command (for :meth:`refused`)
    _before: float = 0.0  # the fraction before the last command

    @property
    def known(self) -> bool:
        """Whether there is a level at all (a fill was given and the flow was known)."""
        return math.isfinite(self.fill_l) and math.isfinite(self.used_l)

    def _rate(self) -> float:
        """Litres per wall second now."""
        if not self.armed or self.fraction <= 0.0:
            return 0.0
        return self.fraction * self.flow_max_l_min / 60.0 * self.time_scale

    def _pending(self, now: float) -> float:
        if not math.isfinite(self.t) or now <= self.t:
            return 0.0
        rate = self._rate()
        return 0.0 if rate == 0.0 else rate * (now - self.t)  # NaN flow while pumping → NaN

    def _advance(self, now: float) -> None:
        self.used_l += self._pending(now)
        if not math.isfinite(self.t) or now > self.t:
            self.t = now

    def level(self, now: float) -> float:
        """Litres left at ``now`` (NaN: unknown); no side effect."""
        if not math.isfinite(self.fill_l):
            return NAN
        left = self.fill_l - self.used_l - self._pending(now)
        return max(0.0, left) if math.isfinite(left) else NAN

    def fill(self, litres: float, now: float) -> None:
        """The tank now holds ``litres`` (a refill, or the level at a mission's start)."""
        if not (math.isfinite(litres) and litres >= 0.0):
            raise ValueError(f"fill_l: {litres!r} is not a volume ≥ 0 L")
        self._advance(now)
        self.fill_l, self.used_l = float(litres), 0.0

    def configure(self, flow_max_l_min: float, time_scale: float, now: float) -> None:
        """The pump's full flow [l/min] and the time scale, from here on."""
        if not (math.isfinite(flow_max_l_min) and flow_max_l_min > 0.0):
            raise ValueError(f"flow_max_l_min: {flow_max_l_min!r} is not a flow > 0")
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise ValueError(f"time_scale: {time_scale!r} is not > 0")
        self._advance(now)
        self.flow_max_l_min, self.time_scale = float(flow_max_l_min), float(time_scale)

    def command(self, fraction: float, now: float) -> int:
        """A pump command sent at ``now`` (clipped to 0…1); returns its number."""
        self._advance(now)
        f = float(fraction) if math.isfinite(fraction) else 0.0
        self._before, self.fraction = self.fraction, min(max(f, 0.0), 1.0)
        self.seq += 1
        return self.seq

    def refused(self, seq: int, now: float) -> None:
        """Command ``seq`` was refused by the autopilot: the pump kept what it had, unless a
        newer command was sent meanwhile (that one stands)."""
        if seq != self.seq:
            return
        self._advance(now)
        self.fraction = self._before

    def set_armed(self, armed: bool, now: float) -> None:
        """The vehicle's armed state changed (outputs live or not)."""
        if bool(armed) == self.armed:
            return
        self._advance(now)
        self.armed = bool(armed)


__all__ = ["TankEstimate", "TankSource"]
