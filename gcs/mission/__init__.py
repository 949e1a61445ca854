"""Mission runtime: a plan flown by a fleet of :class:`gcs.vehicle.link.VehicleLink`.

- :mod:`.state`: per-vehicle and mission phases, timestamped transitions, breakpoints.
- :mod:`.preflight`: the checks, each failure naming the vehicle and the check.
- :mod:`.runtime`: :class:`MissionRuntime` (take-off, transit, offboard streaming from one
  monotonic clock, pump at segment boundaries, pause/resume/abort/RTL-one, lost vehicles),
  made of one module a concern: :mod:`.stream`, :mod:`.phases`, :mod:`.pump`, :mod:`.wind`,
  :mod:`.commands`, :mod:`.failsafe`, :mod:`.tank`; its choices in :mod:`.config`.
- :mod:`.service`: the mission service the API calls (with :mod:`.service_observe`,
  :mod:`.service_refly`, :mod:`.service_tanks`, :mod:`.pool`, :mod:`.active`).
- :mod:`.fallback`: a drone's share as a standard MAVLink mission (NAV_WAYPOINT +
  DO_SET_ACTUATOR) for AUTO flight without the stream.
"""

from gcs.mission.preflight import PreflightError, PreflightFailure
from gcs.mission.runtime import MissionConfig, MissionRuntime
from gcs.mission.state import Breakpoint, Phase, Transition, VehicleRun

__all__ = [
    "Breakpoint",
    "MissionConfig",
    "MissionRuntime",
    "Phase",
    "PreflightError",
    "PreflightFailure",
    "Transition",
    "VehicleRun",
]
