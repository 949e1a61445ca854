"""A small field's plan (with a tree) flown end to end through the mission runtime on gcs.sim
vehicles: all land with the pump toggled where planned, no flown sample inside the tree's
clearance, separation held, the flown path near the planned one (once per backend and once on
a mixed fleet from settings, tlog read back); SMC mode; the fallback mission flown in AUTO; a
refused preflight naming vehicle and check; an empty tank's breakpoint resumed after refill; a
dropped link marked lost within 3 s while the others finish; pause/resume and abort. The
simulator runs at SPEEDUP × real time and the runtime's mission clock with it
(``time_scale``). Like PX4 the simulated vehicles report no tank level: the runtime estimates it
from the mission's fill (``FILL_L``, the simulated tank full) and the pump it commands; the
tests of a tank that runs dry turn the simulator's report on (``report_tank``), since only a
reported level can show a tank emptied behind the service's back."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from pymavlink import mavutil
from shapely.geometry import LineString, box

from gcs.config import VehicleSpec
from gcs.coverage.raster import CoverageGrid, figures, passes_per_cell
from gcs.coverage.raster import runs as _runs
from gcs.geo import LocalFrame
from gcs.mission import MissionConfig, MissionRuntime, Phase, PreflightError
from gcs.mission.runtime import wait_for
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.planner import plan_field
from gcs.sim import SimFleet
from gcs.sim.recorder import TrackRecorder
from gcs.vehicle.fleet import Fleet
from gcs.vehicle.link import VehicleLink
from gcs.vehicle.mavlink_link import GCS_SYS, MavlinkLink
from gcs.vehicle.mavsdk_link import MavsdkHub, MavsdkLink
from gcs.vehicle.tlog import TlogWriter

SPEEDUP = 3.0
FILL_L = 10.0  # the simulated tank (VehicleParams.tank_capacity_l), full at the start


TREE = CircleObstacle(center=(22.0, 14.0), radius=1.5)


def small_plan(fleet: SimFleet, drones: int) -> Plan:
    """A 40 m × 30 m field with a tree, next to the fleet's homes (origin = vehicle 0's home)."""
    lat, lon = fleet.config.home_of(0)
    f = Field(boundary=box(0, 0, 40, 30), origin=(lon, lat), name="small", obstacles=(TREE,))
    return plan_field(f, PlanParams(drones=drones, spray_radius=2.5, speed=4.0))


def recorder(fleet: SimFleet, plan: Plan) -> TrackRecorder:
    """The simulator's own tracks in the plan's ENU frame while the test flies."""
    return TrackRecorder(fleet, LocalFrame(plan.origin.lon, plan.origin.lat))


def check_flown(rec: TrackRecorder, plan: Plan, vehicles: list[int], max_dev: float = 1.5) -> None:
    """No sample within the tree's clearance while at spray height, pairwise separation of
    the vehicles at spray height held, and the pump-on samples near the planned path."""
    clear = TREE.radius + 0.5  # the planner keeps ≥ its clearance; allow tracking error
    h = plan.params.spray_height
    tracks: dict[int, np.ndarray] = {}
    for i in vehicles:
        tr = tracks[i] = rec.track(i)
        at_height = tr[(tr[:, 3] > 0.5 * h) & (tr[:, 3] < h + 1.0)]
        d_tree = np.hypot(at_height[:, 1] - TREE.center[0], at_height[:, 2] - TREE.center[1])
        assert d_tree.min() > clear, (i, d_tree.min())
        spraying = tr[tr[:, 4] > 0.5]
        assert len(spraying) > 20, f"vehicle {i} barely sprayed"
        path = LineString(plan.drones[i].trajectory().position[:, :2])
        dev = shapely.distance(path, shapely.points(spraying[:, 1:3]))
        assert float(np.max(dev)) < max_dev, (i, float(np.max(dev)))
    for a in vehicles:
        for b in vehicles:
            if a < b:
                # sample times differ slightly: b's whole track at a's times (interpolating
                # only b's samples in the band would invent a straight flight across the
                # stretch b spent above it), compared where both are in the band
                ta, tb = tracks[a], tracks[b]
                xb, yb, zb = (np.interp(ta[:, 0], tb[:, 0], tb[:, k]) for k in (1, 2, 3))
                both = (ta[:, 0] >= tb[0, 0]) & (ta[:, 0] <= tb[-1, 0])
                for z in (ta[:, 3], zb):
                    both &= (z > 0.5 * h) & (z < h + 1.0)
                gap = np.hypot(ta[both, 1] - xb[both], ta[both, 2] - yb[both])
                if len(gap):
                    assert gap.min() > 1.0, (a, b, float(gap.min()))


def own_missed_pct(rec: TrackRecorder, plan: Plan, i: int, inset: float = 0.5) -> float:
    """Missed share [%] of the ground vehicle i's plan sprays, less ``inset`` m at its
    edges (the slivers tracking error leaves between neighbours), from its flown track with
    the simulator's own pump state."""
    r = plan.params.spray_radius
    tr = plan.drones[i].trajectory()
    runs = [LineString(tr.position[a:b, :2]).buffer(r) for a, b in _runs(tr.spray) if b - a > 1]
    region = shapely.union_all(runs).difference(TREE.footprint).buffer(-inset)
    grid = CoverageGrid.from_region(region, 0.1)
    flown = rec.track(i)
    count = passes_per_cell(grid, [flown[:, 1:3]], [flown[:, 4] > 0.5], r)
    return figures(grid, count).missed_pct


def config(**kw: Any) -> MissionConfig:
    kw.setdefault("tank_fill_l", FILL_L)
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


async def with_settings_fleet(
    fleet: SimFleet,
    backends: list[str],
    body: Callable[[list[VehicleLink]], Awaitable[None]],
    tlog: TlogWriter | None = None,
) -> None:
    """Links from settings-style vehicle specs, each vehicle on its own backend."""
    specs = [
        VehicleSpec(url=ep.mavsdk_url, backend=b)
        for ep, b in zip(fleet.endpoints, backends, strict=True)
    ]
    links = Fleet(specs, tlog=tlog)
    try:
        await links.connect()
        await body(links.links)
    finally:
        await links.close()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk", "mixed"])
def test_mission_end_to_end_pump_and_tlog(sim_fleet, tmp_path: Path, backend: str) -> None:
    fleet = sim_fleet(3, speedup=SPEEDUP)
    plan = small_plan(fleet, 3)
    path = tmp_path / "mission.tlog"
    result: dict[str, Any] = {}

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config())
        result.update(await asyncio.wait_for(rt.run(), 80))

    with recorder(fleet, plan) as rec:
        if backend == "mixed":  # vehicle 1 on MAVSDK, the others on pymavlink
            mixed = ["pymavlink", "mavsdk", "pymavlink"]
            asyncio.run(with_settings_fleet(fleet, mixed, body, TlogWriter(path)))
        else:
            asyncio.run(with_links(fleet, body, TlogWriter(path), backend))
    assert result["phases"] == ["landed"] * 3, result["phases"]
    check_flown(rec, plan, [0, 1, 2])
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
    fleet = sim_fleet(3, speedup=SPEEDUP, report_tank=True)  # the dry tank must be seen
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
        # the others finish; the dry vehicle lands and the mission waits for its refill
        await wait_for(lambda: rt.runs[0].phase == rt.runs[2].phase == Phase.LANDED, 80, "down")
        await wait_for(lambda: not links[2].state().armed, 20, "vehicle 2 disarmed")
        await asyncio.sleep(1.0)
        out["waited"] = not task.done()
        rt.finish()  # the operator gives the refill up
        out["summary"] = await asyncio.wait_for(task, 60)
        # its offboard-loss failsafe brought it home (it is not commanded by the runtime)
        await wait_for(lambda: not fleet.snapshot(1)[0]["armed"], 60, "vehicle 1 landed")

    asyncio.run(with_links(fleet, body))
    s = out["summary"]
    assert out["lost_after"] <= 3.6
    assert out["waited"], "a dry tank's vehicle home: the mission waits for its refill"
    assert [b["vehicle"] for b in s["left"]] == [1, 2]  # the lost share and the dry one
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


def test_smc_mode_flies_the_plan(sim_fleet) -> None:
    speedup = 1.5
    fleet = sim_fleet(2, speedup=speedup)
    plan = small_plan(fleet, 2)
    result: dict[str, Any] = {}
    cfg = MissionConfig(
        time_scale=speedup, takeoff_stagger_s=0.5, transit_speed=4.0, control="smc", rate_hz=50,
        tank_fill_l=FILL_L,  # the SMC's mass follows the estimated tank
    )  # fmt: skip

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, cfg)
        result.update(await asyncio.wait_for(rt.run(), 120))

    with recorder(fleet, plan) as rec:
        asyncio.run(with_links(fleet, body))
    assert result["phases"] == ["landed"] * 2, result["phases"]
    check_flown(rec, plan, [0, 1], max_dev=1.0)


def test_fallback_mission_flown_in_auto(sim_fleet) -> None:
    fleet = sim_fleet(1, speedup=SPEEDUP)
    plan = small_plan(fleet, 1)
    phase: list[Phase] = []

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config())
        phase.append(await asyncio.wait_for(rt.fly_fallback(0), 150))

    with recorder(fleet, plan) as rec:
        asyncio.run(with_links(fleet, body))
    assert phase == [Phase.LANDED]
    tr = rec.track(0)
    assert tr[-1, 4] == 0.0 and math.hypot(tr[-1, 1], tr[-1, 2]) < 1.5  # pump off, home
    check_flown(rec, plan, [0], max_dev=2.0)  # waypoint tracking, corners cut


def test_preflight_refusal_names_vehicle_and_check(sim_fleet) -> None:
    fleet = sim_fleet(2, speedup=SPEEDUP)
    plan = small_plan(fleet, 2)
    fleet.inject("low_battery:vehicle=1,value=0.15")
    errors: list[PreflightError] = []

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config(preflight_timeout_s=2.0))
        with pytest.raises(PreflightError) as e:
            await rt.run()
        errors.append(e.value)
        assert [r.phase for r in rt.runs] == [Phase.PREFLIGHT, Phase.FAILED]

    asyncio.run(with_links(fleet, body))
    (f,) = errors[0].failures
    assert (f.vehicle, f.check) == (1, "battery") and "vehicle 1" in str(errors[0])
    assert not any(snap["armed"] for snap in fleet.snapshot())


def test_empty_tank_breakpoint_resumed_after_refill(sim_fleet) -> None:
    fleet = sim_fleet(2, speedup=SPEEDUP, report_tank=True)  # emptied behind the service's back
    plan = small_plan(fleet, 2)
    out: dict[str, Any] = {}

    async def body(links: list[VehicleLink]) -> None:
        rt = MissionRuntime(plan, links, config(hold_for_refill=True))
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 6.0, 50, "spraying")
        fleet.refill(1, tank_l=0.0)
        await wait_for(lambda: rt.runs[1].phase == Phase.LANDED, 60, "vehicle 1 home")
        await wait_for(lambda: not links[1].state().armed, 20, "vehicle 1 disarmed")
        out["bp"] = rt.open_breakpoint[1]
        fleet.refill(1)  # refilled on the ground
        await wait_for(lambda: links[1].state().tank_l > 5.0, 5, "tank level reported")
        n_pump = len(rt.runs[1].pump_events)
        await rt.resume_from_breakpoint(1)
        out["summary"] = await asyncio.wait_for(task, 120)
        out["resumed_pump"] = rt.runs[1].pump_events[n_pump:]

    with recorder(fleet, plan) as rec:
        asyncio.run(with_links(fleet, body))
    s, bp = out["summary"], out["bp"]
    assert s["phases"] == ["landed", "landed"] and s["open_breakpoints"] == {}
    assert bp.reason.startswith("tank empty")
    ons = [tau for tau, on, ok in out["resumed_pump"] if on and ok]
    assert ons and min(ons) >= bp.mission_time - 0.5
    # the resumed flight sprayed where the plan still had spraying left after the breakpoint
    segs_after = [seg for seg in plan.drones[1].spray_segments if seg[1] > bp.mission_time]
    assert len(ons) == len(segs_after)
    check_flown(rec, plan, [0, 1])
    # The resume closed the gap: vehicle 1's own ground is no more missed than vehicle 0's,
    # which flew its share in one go, but for the breakpoint's seam (a fraction of a metre
    # of lane where the pump went off and on again).
    missed = [own_missed_pct(rec, plan, i) for i in (0, 1)]
    assert missed[1] <= missed[0] + 0.5, missed


def test_every_failsafe_leaves_the_pump_off(sim_fleet) -> None:
    """Mid-lane, vehicle 1 breaches its geofence (its autopilot holds, pump still running, as
    PX4's would) and vehicle 2's link drops (its offboard-loss failsafe returns it, pump
    running, until the link is back). The runtime switches both pumps off and sees it
    confirmed while they are still in the air; the operator brings vehicle 1 home."""
    fleet = sim_fleet(3, speedup=SPEEDUP)
    plan = small_plan(fleet, 3)
    out: dict[str, Any] = {}

    def pump(i: int) -> float:
        return float(fleet.snapshot(i)[0]["pump"])

    def airborne(i: int) -> bool:
        snap = fleet.snapshot(i)[0]
        return bool(snap["armed"]) and links_alt(i) > 1.0

    def links_alt(i: int) -> float:
        return float(out["links"][i].state().alt_rel)

    async def body(links: list[VehicleLink]) -> None:
        out["links"] = links
        rt = MissionRuntime(plan, links, config())
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: pump(1) > 0 and pump(2) > 0, 60, "vehicles 1 and 2 spraying")
        fleet.inject(f"link_drop:vehicle=2,duration={6 * SPEEDUP}")  # 6 s wall
        await wait_for(lambda: rt.runs[2].lost, 5, "vehicle 2 lost")
        out["2 pump while lost"] = pump(2)
        fleet.call(lambda f: f.vehicles[1].params.set("GF_MAX_HOR_DIST", 1.0))
        await wait_for(lambda: rt.runs[1].phase == Phase.RETURNING, 5, "vehicle 1 taken over")
        await wait_for(lambda: pump(1) == 0.0, 5, "vehicle 1 pump off")
        out["1 airborne at pump off"] = airborne(1)
        await wait_for(lambda: pump(2) == 0.0, 10, "vehicle 2 pump off once heard again")
        out["2 airborne at pump off"] = airborne(2)
        fleet.call(lambda f: f.vehicles[1].params.set("GF_MAX_HOR_DIST", 0.0))
        breached = lambda: fleet.call(lambda f: f.vehicles[1].fence_breached)  # noqa: E731
        await wait_for(lambda: not breached(), 5, "vehicle 1 back inside its fence")
        rt.rtl_vehicle(1)  # the operator brings the holding vehicle home
        await wait_for(lambda: not fleet.snapshot(2)[0]["armed"], 60, "vehicle 2 landed")
        out["summary"] = await asyncio.wait_for(task, 120)
        out["events"] = list(rt.events)

    asyncio.run(with_links(fleet, body))
    s = out["summary"]
    assert out["1 airborne at pump off"] and out["2 airborne at pump off"]
    assert out["2 pump while lost"] > 0  # PX4 keeps a pump running through its failsafe
    # vehicle 2 stayed lost (no operator resume): it landed on its own failsafe
    assert s["phases"] == ["landed", "landed", "failed"], s["phases"]
    texts = {(v, t) for _, v, t in out["events"]}
    assert any(v == 1 and "autopilot switched to HOLD" in t for v, t in texts)
    assert any(v == 2 and "spraying outside a spray segment" in t for v, t in texts)
    assert any(v == 2 and t == "pump off confirmed" for v, t in texts)
    assert [b["reason"] for b in s["breakpoints"] if b["vehicle"] == 1] == ["autopilot HOLD"]
    assert all(snap["pump"] == 0.0 and not snap["armed"] for snap in fleet.snapshot())
    # vehicle 0 flew its whole plan with the pump switched as planned
    assert len(s["pump_events"][0]) == 2 * len(plan.drones[0].spray_segments)
