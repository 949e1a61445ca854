"""Field + fleet → plan: the planning stages, called in order (pure; no I/O).

1. Lanes for the formation's band (:func:`gcs.planning.lanes.plan_band`).
2. The band's route and its speed profile (:mod:`gcs.planning.route`).
3. The formation's flight: slots along the route, the APF where an obstacle can act
   (:mod:`gcs.planning.windows`, :mod:`gcs.planning.apf`), bypass and slow-down
   (:mod:`gcs.planning.flight`).
4. The pump: spray flags, short runs dropped, gap fill (:mod:`gcs.planning.pump`).
5. Re-fly legs over what the main passes leave, placed after them
   (:mod:`gcs.planning.refly_flight`, :mod:`gcs.planning.refly`).
6. Checks, sorties and metrics (:mod:`gcs.planning.plan_metrics`), and the plan document
   (:mod:`gcs.planning.document`).

``python -m gcs.planning.planner`` compiles the numba kernels into their cache (:func:`warm_up`).
"""

from __future__ import annotations

import time

import shapely

from gcs.planning.document import plan_document, plan_drones
from gcs.planning.dose import check_dose
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.flight import apf_config, build_obstacles, fly_slowing_where_needed
from gcs.planning.lanes import plan_band
from gcs.planning.plan import Plan, PlanParams, effective_apf
from gcs.planning.plan_metrics import check_safety, fleet_sorties, plan_metrics
from gcs.planning.pump import pump_tracks, sprayable_region
from gcs.planning.refly_flight import with_refly
from gcs.planning.route import band_route


def plan_field(field: Field, params: PlanParams | None = None) -> Plan:
    """Plan ``field`` for the fleet in ``params``; raises PlanningError if unsafe."""
    t0 = time.perf_counter()
    params = params or PlanParams()
    check_dose(params)
    band = plan_band(field, params)
    obs = build_obstacles(field, effective_apf(params).clearance)
    cfg = apf_config(params, band.spacing)
    route = band_route(band, params, obs, cfg)
    flight = fly_slowing_where_needed(route, band.slot_off, obs, cfg, params)
    buffer, radius, wind = params.spray_off_buffer, params.spray_radius, params.wind_from_deg
    sprayable = sprayable_region(field, buffer, radius, wind)
    tracks = pump_tracks(field, params, band, flight, sprayable)
    if params.refly_gaps:
        tracks = with_refly(field, params, band, tracks, sprayable)
    safety = check_safety(field, params, tracks)
    fleet = fleet_sorties(params, tracks)
    drones = plan_drones(field, params, band, route, flight, tracks, fleet)
    metrics = plan_metrics(field, params, band, route, tracks, safety, fleet, t0)
    return plan_document(field, params, band, drones, metrics)


def warm_up() -> float:
    """Compile the planner's numba code (``gcs.planning.apf_jit``, ``gcs.planning.flight_jit``),
    or load it from numba's on-disk cache: a tiny plan round a tree. A first compile takes
    ~15 s of CPU; ``make test`` and the Docker build run this once so no request (or test)
    waits for it. Returns the seconds it took."""
    t0 = time.perf_counter()
    tree = CircleObstacle((10.0, 5.0), 1.0, 5.0, "tree")
    plan_field(Field(boundary=shapely.box(0, 0, 20, 10), obstacles=(tree,)), PlanParams(drones=2))
    return time.perf_counter() - t0


if __name__ == "__main__":  # python -m gcs.planning.planner: compile (see warm_up)
    print(f"planner compiled in {warm_up():.1f} s")
