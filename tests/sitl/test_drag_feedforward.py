"""The drag feed-forward on an airframe with PX4 SITL's linear drag (gcs.sim's ``px4`` profile,
SIH's 1 s⁻¹, its estimator error left out so that the tracking figures tell the drag's share):
the runtime identifies k from one direction with the wind estimate and again, with the wind
apart, once the velocity has turned, and feeding it forward brings the true track closer to
the plan than PX4's integrator alone does."""

from __future__ import annotations

import asyncio
from typing import Any

import numpy as np
import shapely
from shapely.geometry import box

from gcs.mission import MissionConfig, MissionRuntime
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.planner import plan_field
from gcs.sim.physics import NoiseConfig
from gcs.vehicle.link import VehicleLink
from tests.sitl.test_fleet_mission import FILL_L, recorder, with_links

SPEEDUP = 2.0


def field_plan(fleet: Any) -> Plan:
    """40 m × 30 m with a tree, 15 m east of the homes (inside the geofence's 20 m): a
    transit long enough to tell k."""
    lat, lon = fleet.config.home_of(0)
    tree = CircleObstacle(center=(37.0, 14.0), radius=1.5)
    f = Field(boundary=box(15, 0, 55, 30), origin=(lon, lat), name="east", obstacles=(tree,))
    return plan_field(f, PlanParams(drones=2, spray_radius=2.5, speed=4.0))


def fly(sim_fleet: Any, feedforward: bool) -> tuple[dict[str, Any], list[str], dict[str, float]]:
    """The field flown by two px4-profile vehicles; (summary, events, cross-track p50, p95
    and max of the true pump-on samples [m])."""
    fleet = sim_fleet(2, speedup=SPEEDUP, profile="px4", noise=NoiseConfig())
    plan = field_plan(fleet)
    cfg = MissionConfig(
        time_scale=SPEEDUP, takeoff_stagger_s=0.5, transit_speed=4.0, tank_fill_l=FILL_L,
        drag_feedforward=feedforward,
    )  # fmt: skip
    result: dict[str, Any] = {}
    events: list[str] = []

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, cfg)
        try:
            result.update(await asyncio.wait_for(rt.run(), 150))
        finally:
            events.extend(text for _, _, text in rt.events)

    with recorder(fleet, plan) as rec:
        asyncio.run(with_links(fleet, body))
    dev = []
    for i in range(2):
        tr = rec.track(i)
        on = tr[tr[:, 4] > 0.5]
        path = shapely.LineString(plan.drones[i].trajectory().position[:, :2])
        dev.append(shapely.distance(path, shapely.points(on[:, 1:3])))
    d = np.concatenate(dev)
    figures = {"p50": np.percentile(d, 50), "p95": np.percentile(d, 95), "max": d.max()}
    print(feedforward, {k: round(float(v), 3) for k, v in figures.items()})
    fleet.stop()
    return result, events, figures


def test_drag_identified_and_fed_forward_tracks_closer(sim_fleet) -> None:
    with_ff, events, dev_ff = fly(sim_fleet, feedforward=True)
    assert with_ff["phases"] == ["landed"] * 2, (with_ff["phases"], events)
    assert all(0.85 < k < 1.15 for k in with_ff["drag_per_s"]), with_ff["drag_per_s"]
    told = [e for e in events if e.startswith("drag identified")]
    # first from one direction with the wind estimate (the first lane: this transit is too
    # short for it), then with the wind apart once the velocity has turned
    assert [e.split(":")[0] for e in told] == ["drag identified in flight (wind given)"] * 2 + [
        "drag identified in flight (wind apart)"
    ] * 2, told
    assert all("(fed forward)" in e for e in told), told
    without, events_off, dev_off = fly(sim_fleet, feedforward=False)
    assert without["phases"] == ["landed"] * 2, (without["phases"], events_off)
    assert any("not fed forward" in e for e in events_off), events_off
    assert dev_ff["p95"] < 0.7 * dev_off["p95"], (dev_ff, dev_off)
    assert dev_ff["max"] < dev_off["max"], (dev_ff, dev_off)
