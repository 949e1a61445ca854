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
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

M2_PER_HA = 10_000.0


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
