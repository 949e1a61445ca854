"""A small field's plan flown end to end through the mission runtime on gcs.sim vehicles:
all land with the pump toggled where planned (once per backend, tlog read back); a dropped
link is marked lost within 3 s while the others finish (and an emptied tank is a breakpoint
that sends its vehicle home); pause/resume and abort. The simulator runs at SPEEDUP × real
time and the runtime's mission clock with it (``time_scale``)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from shapely.geometry import box

from gcs.mission import MissionConfig, MissionRuntime
from gcs.mission.runtime import wait_for
from gcs.planning.field import Field
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.planner import plan_field
from gcs.sim import SimFleet
from gcs.vehicle.link import VehicleLink
from gcs.vehicle.mavlink_link import GCS_SYS, MavlinkLink
from gcs.vehicle.mavsdk_link import MavsdkHub, MavsdkLink
from gcs.vehicle.tlog import TlogWriter

SPEEDUP = 3.0


def small_plan(fleet: SimFleet, drones: int) -> Plan:
    """A 40 m × 30 m field next to the fleet's homes (origin = vehicle 0's home)."""
    lat, lon = fleet.config.home_of(0)
    f = Field(boundary=box(0, 0, 40, 30), origin=(lon, lat), name="small")
    return plan_field(f, PlanParams(drones=drones, spray_radius=2.5, speed=4.0))


def config(**kw: Any) -> MissionConfig:
    return MissionConfig(time_scale=SPEEDUP, takeoff_stagger_s=0.5, transit_speed=4.0, **kw)


async def with_links(
    fleet: SimFleet,
    body: Callable[[list[VehicleLink]], Awaitable[None]],
    tlog: TlogWriter | None = None,
    backend: str = "pymavlink",
) -> None:
    """Connect one link per simulated vehicle with ``backend``, run ``body``, close all."""
    links: list[VehicleLink] = []
    hub = MavsdkHub(tlog) if backend == "mavsdk" else None
    try:
        for ep in fleet.endpoints:
            link: VehicleLink = (
                MavsdkLink(hub, ep.mavsdk_url)
                if hub is not None
                else MavlinkLink(ep.pymavlink_url, tlog=tlog)
            )
            links.append(link)
            await link.connect(timeout=15)
            await link.identify()
        await body(links)
    finally:
        for link in links:
            await link.close()
        if hub is not None:
            hub.close()
        elif tlog is not None:
            tlog.close()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_mission_end_to_end_pump_and_tlog(sim_fleet, tmp_path: Path, backend: str) -> None:
    fleet = sim_fleet(3, speedup=SPEEDUP)
    plan = small_plan(fleet, 3)
    path = tmp_path / "mission.tlog"
    result: dict[str, Any] = {}

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config())
        result.update(await asyncio.wait_for(rt.run(), 80))

    asyncio.run(with_links(fleet, body, TlogWriter(path), backend))
    assert result["phases"] == ["landed"] * 3, result["phases"]
    for i, drone in enumerate(plan.drones):
        ev = result["pump_events"][i]
        ons = [t for t, on, ok in ev if on and ok]
        offs = [t for t, on, ok in ev if not on and ok]
        assert len(ons) == len(drone.spray_segments) == len(offs), (ev, drone.spray_segments)
        for (t_on, t_off), a, b in zip(drone.spray_segments, ons, offs, strict=True):
            tick = 2.0 / 20.0 * SPEEDUP  # within a tick or two of mission time
            assert abs(a - t_on) <= tick + 0.1 and abs(b - t_off) <= tick + 0.1
    for snap in fleet.snapshot():
        assert not snap["armed"]
    st = result["stream"]  # timing figures belong to bench/dispatch.py; here: no rate collapse
    assert st["skipped"] <= 0.05 * st["ticks"], st
    # the tlog holds both directions
    log = mavutil.mavlink_connection(str(path))
    src: dict[int, int] = {}
    while (m := log.recv_match()) is not None:
        src[m.get_srcSystem()] = src.get(m.get_srcSystem(), 0) + 1
    assert src.get(GCS_SYS, 0) > 100 and all(src.get(s, 0) > 100 for s in (1, 2, 3))


def test_link_drop_marks_lost_within_3s_others_finish(sim_fleet) -> None:
    fleet = sim_fleet(3, speedup=SPEEDUP)
    plan = small_plan(fleet, 3)
    out: dict[str, Any] = {}

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config())
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan", 50, "spraying")
        loop = asyncio.get_running_loop()
        t_drop = loop.time()
        fleet.inject("link_drop:vehicle=1,duration=24")
        fleet.refill(2, tank_l=0.0)  # and vehicle 2's tank runs dry: breakpoint, home
        await wait_for(lambda: rt.runs[1].lost, 5, "vehicle 1 lost")
        out["lost_after"] = loop.time() - t_drop
        out["summary"] = await asyncio.wait_for(task, 80)
        # its offboard-loss failsafe brought it home (it is not commanded by the runtime)
        await wait_for(lambda: not fleet.snapshot(1)[0]["armed"], 60, "vehicle 1 landed")

    asyncio.run(with_links(fleet, body))
    s = out["summary"]
    assert out["lost_after"] <= 3.6
    assert s["phases"][0] == s["phases"][2] == "landed"
    assert s["phases"][1] == "failed" and s["lost"][1]
    assert any(b["vehicle"] == 1 and b["reason"] == "lost" for b in s["breakpoints"])
    (bp,) = [b for b in s["breakpoints"] if b["vehicle"] == 2]
    assert bp["reason"].startswith("tank empty") and bp["mission_time"] > 0
    returned = [t for t in s["transitions"] if t["vehicle"] == 2 and t["dst"] == "returning"]
    assert returned and returned[0]["reason"].startswith("tank empty")
    # vehicle 0 flew its whole plan: the pump was switched on and off as planned
    assert len(s["pump_events"][0]) == 2 * len(plan.drones[0].spray_segments)


def test_pause_resume_then_abort(sim_fleet) -> None:
    fleet = sim_fleet(2, speedup=SPEEDUP)
    plan = small_plan(fleet, 2)
    out: dict[str, Any] = {}

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config())
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 4.0, 50, "spraying")
        rt.pause()
        tau = rt.tau
        await wait_for(lambda: all(link.state().mode == "HOLD" for link in links), 5, "all in Hold")
        assert not any(r.pump_on for r in rt.runs)

        def speed(link: VehicleLink) -> float:
            return math.hypot(*link.state().velocity_enu[:2])

        await wait_for(lambda: all(speed(link) < 0.3 for link in links), 10, "all stopped")
        pos = [link.state().enu for link in links]
        ticks = rt.stats.ticks  # paused: 20 stream ticks (~1 s) must not advance mission time
        await wait_for(lambda: rt.stats.ticks > ticks + 20, 5, "stream ticks while paused")
        assert rt.tau == tau
        assert all(math.dist(p, link.state().enu) < 1.0 for p, link in zip(pos, links, strict=True))
        rt.resume()
        await wait_for(
            lambda: all(link.state().mode == "OFFBOARD" for link in links), 5, "offboard again"
        )
        await wait_for(lambda: rt.tau > tau + 3.0, 10, "mission time advancing")
        rt.abort()
        out["summary"] = await asyncio.wait_for(task, 60)

    asyncio.run(with_links(fleet, body))
    s = out["summary"]
    assert s["phases"] == ["aborted", "aborted"]
    assert all(not snap["armed"] for snap in fleet.snapshot())
