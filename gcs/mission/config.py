"""The mission's choices: :class:`MissionConfig` (times in wall seconds unless said otherwise)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from gcs.control.model import VehicleParams
from gcs.vehicle.autopilot import FailsafeChoice

ControlMode = Literal["trajectory", "smc"]


@dataclass(frozen=True)
class MissionConfig:
    """The mission's choices (times in wall seconds unless said otherwise)."""

    rate_hz: float = 20.0
    time_scale: float = 1.0
    control: ControlMode = "trajectory"
    smc_gains: str = "tuned"  # SMCGains preset (Settings.smc_gains)
    # the airframe's linear drag fed forward with the plan's velocity (gcs.control.drag):
    # identified in flight from each vehicle's attitude and velocity, from this prior [1/s]
    drag_feedforward: bool = True
    drag_prior_per_s: float = 0.0
    vehicle: VehicleParams = field(default_factory=VehicleParams)  # the SMC's nominal model
    preflight_timeout_s: float = 20.0
    min_battery_pct: float = 30.0
    min_tank_l: float = 0.5
    require_tank: bool = True
    # litres in each tank at the mission's start (one for all, or one per drone; None: what
    # the vehicle reports or its estimate holds, else the plan's tank_capacity_l)
    tank_fill_l: float | Sequence[float | None] | None = None
    geofence_margin_m: float = 20.0
    upload_geofence: bool = True
    takeoff_stagger_s: float = 1.0
    takeoff_timeout_s: float = 30.0
    transit_alt_extra: float = 2.0
    # altitude layers: PX4 SITL holds its reported height up to ~1.2 m off the height sent
    # (1.7–3.5 m for 3 m) and its true height as far again off that; at 1.5 m two vehicles
    # in neighbouring layers crossed 0.5 m apart in height while transiting
    transit_alt_step: float = 2.5
    transit_speed: float = 3.0  # m/s, mission time
    arrive_tol_m: float = 1.0  # horizontally
    start_height_tol_m: float = 1.5  # the reported height's tolerance at the start
    # the plan starts once every vehicle of the cohort sits on its start: this close and this
    # slow horizontally (a vehicle still settling from the descent flies its first metres off
    # its line, a sliver unsprayed beside it), or after start_settle_s of mission time anyway
    start_tol_m: float = 0.05
    start_speed_m_s: float = 0.2
    start_settle_s: float = 8.0
    offboard_warmup_s: float = 0.3
    end_hold_s: float = 1.0  # mission time at the last sample before returning
    lost_after_s: float = 3.0
    breakpoint_battery_pct: float = 20.0
    breakpoint_tank_l: float = 0.02
    hold_for_refill: bool = False
    resume_margin_m: float = 0.5
    wind_limit_m_s: float | None = 6.0  # hold at start, pause spraying above it (None: off)
    wind_m_s: float | None = None  # wind measured on the field, if the operator gives one
    wind_from_deg: float | None = None  # its direction (from, ° clockwise from north)
    wind_resume_s: float = 10.0  # mission s below the limit (less 1 m/s) before spraying resumes
    pump_grace_s: float = 2.0  # wall s after a pump command before its report must agree
    pump_retry_s: float = 1.0  # wall s between repeated pump-off commands to a stray pump
    home_retry_s: float = 5.0  # wall s between returns re-sent to a vehicle left holding
    # the guard: a vehicle flying nearer an obstacle's footprint (below its top + 1 m) or a
    # neighbour than this (centre to footprint, centre to centre: gcs.mission.failsafe says
    # why) stops the mission (all Hold) with an event, before it touches
    guard_obstacle_m: float = 0.3
    guard_separation_m: float = 1.0
    drone_half_span_m: float = 0.75  # rotor tip from the centre (Settings.drone_half_span_m)
    failsafe: FailsafeChoice = field(default_factory=FailsafeChoice)
    # gap re-fly after the main passes (the service's, gcs.planning.gaps); None: none
    refly_target_missed_pct: float | None = None
    refly_max_rounds: int = 2
    refly_min_area_m2: float = 1.0  # smaller missed regions are left
