"""Preflight checks: each failure names the vehicle and the check.

Checks, per vehicle, on the link's latest state: ``heartbeat`` (heard within
``max_silence_s``), ``gps`` (fix type ≥ 3, i.e. 3D), ``home`` (home position known), ``battery``
(≥ ``min_battery_pct``; NaN — not reported — fails), ``tank`` (≥ ``min_tank_l``, the level
reported or else estimated from a given fill, :mod:`gcs.vehicle.tank`; unknown fails only when
``require_tank``, naming what to do: give a fill), ``mode`` (decoded to a known mode, i.e. the
autopilot's brand is understood), ``disarmed`` (not already armed by someone else),
``armable`` (where the autopilot says whether its own pre-arm checks pass: SYS_STATUS's
PREARM_CHECK bit, MAVSDK's ``is_armable``; PX4 refused re-arming after a landing for over
30 s, and a resume accepted then failed its take-off instead of saying so).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.vehicle.telemetry import VehicleState

TANK_UNKNOWN = (
    "tank level unknown: the vehicle reports none and no fill was given (give the mission's "
    "tank_fill_l, POST /api/v1/vehicles/{id}/tank, or the plan's tank_capacity_l)"
)
TANK_REFILL = "refill it and give the fill (POST /api/v1/vehicles/{id}/tank)"


@dataclass(frozen=True)
class PreflightFailure:
    vehicle: int
    sys_id: int
    check: str
    detail: str

    def __str__(self) -> str:
        return f"vehicle {self.vehicle} (sys {self.sys_id}): {self.check}: {self.detail}"


class PreflightError(RuntimeError):
    def __init__(self, failures: Sequence[PreflightFailure]) -> None:
        self.failures = list(failures)
        super().__init__("preflight failed: " + "; ".join(str(f) for f in self.failures))


def check_vehicle(
    index: int,
    s: VehicleState,
    now: float,
    min_battery_pct: float = 30.0,
    min_tank_l: float = 0.5,
    require_tank: bool = True,
    max_silence_s: float = 3.0,
) -> list[PreflightFailure]:
    """Every failed check of one vehicle (empty: ready)."""
    out: list[PreflightFailure] = []

    def fail(check: str, detail: str) -> None:
        out.append(PreflightFailure(index, s.sys_id, check, detail))

    if s.silent_for(now) > max_silence_s:
        fail("heartbeat", f"silent for {s.silent_for(now):.1f} s")
    if s.gps_fix < 3:
        fail("gps", f"fix type {s.gps_fix} < 3 (3D)")
    if s.home is None:
        fail("home", "no home position")
    if not (s.battery_pct >= min_battery_pct):
        fail("battery", f"{s.battery_pct:.0f} % < {min_battery_pct:.0f} %")
    if math.isnan(s.tank_l):
        if require_tank:
            fail("tank", TANK_UNKNOWN)
    elif s.tank_l < min_tank_l:
        if s.tank_source == "estimated":
            fail("tank", f"≈{s.tank_l:.2f} L (estimated) < {min_tank_l:.2f} L: {TANK_REFILL}")
        else:
            fail("tank", f"{s.tank_l:.2f} L < {min_tank_l:.2f} L")
    if s.mode == "UNKNOWN":
        fail("mode", "autopilot mode not understood")
    if s.armed:
        fail("disarmed", "already armed")
    elif s.armable is False:  # PX4 refused re-arming for 30 s after a landing, for one
        fail("armable", "the autopilot's own pre-arm checks fail (its console or log says why)")
    return out
