"""Sorties within tank and battery: where each drone must break off to refill, and what it costs.

A drone's share is one trajectory; with a tank of ``C`` litres (reserve ``c``) and a battery
of ``B`` Wh (reserve share ``b``), it is flown in sorties that each end at a *planned
breakpoint* τ_k, a mission time on the trajectory (mid-lane if need be), from which the next
sortie resumes exactly: the runtime sends the vehicle home at τ_k and, after the refill, an
operator's resume flies it on from τ_k (:mod:`gcs.mission.runtime`).

Liquid. The pump's flow along the trajectory, ``q(t)`` l/min (:mod:`gcs.planning.dose` for a
target rate at the planned speed, else full flow), integrated from the sortie's start:
``V(τ) = ∫ q dt / 60``. A sortie ends before ``V > C − c``. The first sortie may start with
less than a full tank (``aboard_l``: what a vehicle has aboard when the mission starts, reported
or estimated, :mod:`gcs.vehicle.tank`) and every later one from what a refill puts in
(``refill_l``, default ``C``): the runtime splits a share that way when the tank aboard cannot
spray it (:meth:`gcs.mission.runtime.MissionRuntime.tank_sorties`).

Energy. Momentum-theory rotor power at the current mass plus avionics and pump
(:func:`gcs.control.model.rotor_power`, the model the simulator flies; mass = dry mass + the
liquid left, ``VehicleParams``): ``P(t) = P_rotor((m_dry + ρ(C − V(t)))·g) + P_pump·[q > 0]``,
also for take-off and the transit from home to the sortie's start and for the way back home
at ``speed`` (straight, hovering power). A sortie ends before
``E_out + ∫ P dt + E_home(τ) > B·(1 − b)``.

Each break adds the way home, landing, ``refill_s`` on the ground, take-off and the way back
to the breakpoint to that drone's operation time; the plan's predicted operation time is the
slowest drone's. Pure functions, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.control.model import VehicleParams, rotor_power
from gcs.planning import dose
from gcs.planning.plan import PlanParams

G = 9.81


@dataclass(frozen=True)
class Sorties:
    """One drone's planned breaks (mission times) and the time they add [s]."""

    breaks: list[float]
    liquid_l: list[float]  # per sortie
    energy_wh: list[float]  # per sortie, including the ways out and home
    added_s: float


def flow_along(speed: np.ndarray, spray: np.ndarray, params: PlanParams) -> np.ndarray:
    """Planned pump flow [l/min] per sample: the target rate at the planned speed, or full."""
    if params.application_rate_l_ha is None:
        return np.where(spray, params.pump_flow_max_l_min, 0.0)
    frac = dose.pump_fraction(
        speed,
        params.application_rate_l_ha,
        params.swath,
        params.pump_flow_min_l_min,
        params.pump_flow_max_l_min,
        params.pump_min_speed,
    )
    return np.where(spray, frac * params.pump_flow_max_l_min, 0.0)


def litres_along(
    t: np.ndarray, speed: np.ndarray, spray: np.ndarray, params: PlanParams
) -> np.ndarray:
    """Planned liquid [l] per sample step (the first 0): ``cumsum`` gives ``V(t)``."""
    dt = np.diff(t, prepend=t[0])
    return flow_along(speed, spray, params) * dt / 60.0


def plan_sorties(
    t: np.ndarray,
    xy: np.ndarray,
    speed: np.ndarray,
    spray: np.ndarray,
    params: PlanParams,
    vehicle: VehicleParams | None = None,
    home: tuple[float, float] = (0.0, 0.0),
    aboard_l: float | None = None,
    refill_l: float | None = None,
) -> Sorties:
    """Breaks of one drone's trajectory (samples ``t``, ``xy`` (K, 2), ``speed``, ``spray``)
    for the tank and battery in ``params`` (:class:`gcs.planning.plan.PlanParams`); the first
    sortie starts with ``aboard_l`` in the tank, every later one with ``refill_l`` (both
    default the plan's ``tank_capacity_l``; one given without the other stands for both)."""
    vp = vehicle or VehicleParams()
    refill = refill_l if refill_l is not None else params.tank_capacity_l
    refill = refill if refill is not None else aboard_l
    first = aboard_l if aboard_l is not None else refill
    batt = params.battery_capacity_wh
    if refill is None and batt is None:
        return Sorties([], [], [], 0.0)
    tank = refill if refill is not None else vp.tank_capacity_l
    first_tank = first if first is not None else tank
    reserve = params.tank_reserve_l
    usable_l = (refill - reserve) if refill is not None else np.inf
    first_l = (first - reserve) if first is not None else np.inf
    usable_wh = batt * (1.0 - params.battery_reserve_pct / 100.0) if batt is not None else np.inf
    if usable_l <= 0 or usable_wh <= 0:
        raise ValueError("the reserves leave nothing to fly with")
    dt = np.diff(t, prepend=t[0])
    litres = litres_along(t, speed, spray, params)  # per sample step
    h = params.spray_height
    v_home = params.speed

    def power(liquid_left: float, pumping: bool) -> float:
        m = vp.dry_mass + vp.liquid_density * max(liquid_left, 0.0)
        return float(rotor_power(np.array([m * G]), vp)[0]) + (vp.pump_w if pumping else 0.0)

    def leg_wh(p: np.ndarray, liquid_left: float) -> float:
        """Hovering power over the way between home and ``p`` plus the climb or descent."""
        secs = float(np.hypot(*(p - home))) / v_home + h / 1.5
        return power(liquid_left, False) * secs / 3600.0

    breaks: list[float] = []
    per_l: list[float] = []
    per_wh: list[float] = []
    k0 = 0
    k = 0
    n = len(t)
    while k0 < n - 1:
        full, cap_l = (first_tank, first_l) if not per_l else (tank, usable_l)
        used_l = 0.0
        used_wh = leg_wh(xy[k0], full)
        k = k0
        while k + 1 < n:
            step_l = float(litres[k + 1])
            p = power(full - used_l, step_l > 0)
            step_wh = p * float(dt[k + 1]) / 3600.0
            back = leg_wh(xy[k + 1], full - used_l - step_l)
            if used_l + step_l > cap_l or used_wh + step_wh + back > usable_wh:
                break
            used_l += step_l
            used_wh += step_wh
            k += 1
        if k == k0:
            raise ValueError(
                f"a sortie cannot get past t = {t[k0]:.1f} s: the tank or battery is too small "
                "for the way out and back"
            )
        per_l.append(used_l)
        per_wh.append(used_wh + leg_wh(xy[k], full - used_l))
        if k >= n - 1:
            break
        breaks.append(float(t[k]))
        k0 = k
    added = 0.0
    for b in breaks:
        i = int(np.searchsorted(t, b))
        way = float(np.hypot(*(xy[i] - home))) / v_home
        added += 2 * way + h / 0.7 + h / 1.5 + params.refill_s
    return Sorties(breaks, per_l, per_wh, added)
