"""Application rate: the pump flow that puts a target dose on the ground at a ground speed.

A sprayer of swath ``w`` [m] moving at ground speed ``v`` [m/s] covers ``w·v`` m²/s; to apply
``R`` litres per hectare its pump must deliver ::

    Q = R · w · v · 60 / 10 000   [l/min]

(ArduPilot's sprayer ties its pump to ground speed the same way). The pump has a flow range
``[Q_min, Q_max]``: below ``Q_min`` the nozzles no longer atomise, above ``Q_max`` it cannot
deliver. The command sent to the vehicle is the fraction ``Q / Q_max`` of full flow (what
``DO_SET_ACTUATOR`` carries to PX4, ``DO_SPRAYER``'s pump on ArduPilot), clamped to the range;
below ``v_min`` the pump is off (hovering in place would soak one spot). Pure functions; the
runtime calls them every tick with the vehicle's ground speed from telemetry.

For a plan: :func:`check_dose` refuses a rate the pump cannot hold at the spray speed, and
:func:`pump_speed_floor` is the lowest speed the plan sprays at (0.2 m/s, a drone starting or
stopping; ``pump_min_speed`` under dose control, as the runtime keeps it). The planner's
stages that must keep a pump running (a blocked drone's bypass, a re-fly leg's ends) fly at
no less than ``RUN_SPEED_MARGIN`` times it (:func:`pump_run_speed`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gcs.planning.errors import PlanningError
from gcs.planning.plan import PlanParams

M2_PER_HA = 10_000.0
PUMP_SPEED_FLOOR = 0.2  # m/s: no pump below it (a drone starting or stopping)
RUN_SPEED_MARGIN = 1.2  # × the pump's speed floor: where a pump must keep running


def flow_for(rate_l_ha: float, swath_m: float, speed_m_s: npt.ArrayLike) -> np.ndarray:
    """Pump flow [l/min] that applies ``rate_l_ha`` over ``swath_m`` at ``speed_m_s``."""
    return rate_l_ha * swath_m * np.asarray(speed_m_s, float) * 60.0 / M2_PER_HA


def rate_of(flow_l_min: npt.ArrayLike, swath_m: float, speed_m_s: npt.ArrayLike) -> np.ndarray:
    """Application rate [l/ha] of ``flow_l_min`` over ``swath_m`` at ``speed_m_s`` (> 0)."""
    return np.asarray(flow_l_min, float) * M2_PER_HA / (60.0 * swath_m * np.asarray(speed_m_s))


def pump_fraction(
    speed_m_s: npt.ArrayLike,
    rate_l_ha: float,
    swath_m: float,
    flow_min_l_min: float,
    flow_max_l_min: float,
    min_speed_m_s: float,
) -> np.ndarray:
    """The pump command (fraction of full flow, 0 = off) for the target rate at each speed;
    NaN speed (unknown) gives 0."""
    v = np.asarray(speed_m_s, float)
    q = np.clip(flow_for(rate_l_ha, swath_m, np.nan_to_num(v)), flow_min_l_min, flow_max_l_min)
    return np.where(v >= min_speed_m_s, q / flow_max_l_min, 0.0)


def speed_range(
    rate_l_ha: float, swath_m: float, flow_min_l_min: float, flow_max_l_min: float
) -> tuple[float, float]:
    """Ground speeds [m/s] at which the pump can hold the rate: (lowest, highest)."""
    per_speed = float(flow_for(rate_l_ha, swath_m, 1.0))
    return flow_min_l_min / per_speed, flow_max_l_min / per_speed


def pump_speed_floor(params: PlanParams) -> float:
    """The lowest planned speed with the pump on [m/s]. Under dose control the runtime
    switches the pump off below ``pump_min_speed`` (the nozzles cannot hold the rate there), so
    the plan does too: its predicted coverage is what will be flown."""
    if params.application_rate_l_ha is not None:
        return max(PUMP_SPEED_FLOOR, params.pump_min_speed)
    return PUMP_SPEED_FLOOR


def pump_run_speed(params: PlanParams) -> float:
    """The slowest a drone is planned where its pump must keep running [m/s]: a straight
    re-fly leg's ends, and the bypass round a blocked lane (its neighbours keep spraying)."""
    return RUN_SPEED_MARGIN * pump_speed_floor(params)


def check_dose(params: PlanParams) -> None:
    """A target rate the pump can hold at the spray speed, or a PlanningError saying why not."""
    rate = params.application_rate_l_ha
    if rate is None:
        return
    lo_q, hi_q = params.pump_flow_min_l_min, params.pump_flow_max_l_min
    if lo_q >= hi_q:
        raise PlanningError(
            f"pump flow range {lo_q:g}–{hi_q:g} l/min is empty: the minimum must be below the "
            "maximum"
        )
    need = float(flow_for(rate, params.swath, params.speed))
    lo_v, hi_v = speed_range(rate, params.swath, lo_q, hi_q)
    if not lo_q <= need <= hi_q:
        raise PlanningError(
            f"{rate:g} l/ha over a {params.swath:g} m swath at {params.speed:g} m/s needs "
            f"{need:.2f} l/min; the pump gives {lo_q:g}–{hi_q:g} l/min, so fly between "
            f"{lo_v:.1f} and {hi_v:.1f} m/s or change the rate"
        )
