"""MissionRuntime against fakes that behave the way real PX4 did where the runtime broke (#20).

- a take-off that stops at PX4's 2.5 m default: the vehicle fails, and is sent home with its
  pump off rather than left hovering; where RTL is refused it lands; one left holding is sent
  home again; an abort reaches it too;
- a vehicle holding its reported height 1.2 m off the one sent: the formation still assembles;
- take-off order: the highest altitude layer first;
- the proximity guard: a vehicle drifting toward a tree stops the mission (all Hold) before
  it reaches the footprint.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable

import numpy as np
import pytest
import shapely
from shapely.geometry import box

from gcs.geo import LocalFrame
from gcs.mission import MissionConfig, MissionRuntime
from gcs.mission.runtime import wait_for
from gcs.mission.state import Phase
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.plan import PlanParams
from gcs.planning.planner import plan_field
from gcs.vehicle.autopilot import Mode
from gcs.vehicle.link import LinkError, PositionSetpoint
from tests.unit.mission.test_runtime_fake import ORIGIN, FakeLink

FAST = {"time_scale": 10.0, "takeoff_stagger_s": 0.0, "transit_speed": 20.0, "rate_hz": 50}


def two_drone_plan(obstacles: tuple = ()):
    f = Field(boundary=box(0, 0, 40, 30), origin=ORIGIN, obstacles=obstacles)
    return plan_field(f, PlanParams(drones=2, spray_radius=2.5))


class AirLink(FakeLink):
    """A fake that reports being in the air while armed above the ground, and whose take-off
    stops at ``takeoff_to`` (PX4's 2.5 m default when its MIS_TAKEOFF_ALT was read late);
    ``refuse_rtl``: RTL is refused (the vehicle lands on LAND only); ``rtl_holds``: an
    accepted RTL leaves it holding in Hold (a lost command)."""

    def __init__(self, sys_id: int, east: float, takeoff_to: float | None = None) -> None:
        super().__init__(sys_id, east)
        self.takeoff_to = takeoff_to
        self.refuse_rtl = False
        self.rtl_holds = 0  # this many RTLs leave it in Hold

    async def takeoff(self, rel_alt: float) -> bool:
        self.calls.append("takeoff")
        alt = rel_alt if self.takeoff_to is None else self.takeoff_to
        self._up(alt_rel=alt, in_air=True, mode="TAKEOFF")
        return True

    async def set_mode(self, mode: Mode, timeout: float = 5.0) -> bool:
        if mode == Mode.RTL and self.refuse_rtl:
            self.calls.append("RTL refused")
            self.last_error = "denied"
            return False
        if mode == Mode.RTL and self.rtl_holds > 0:
            self.rtl_holds -= 1
            self.calls.append("RTL")
            self._up(mode="HOLD")
            return True
        ok = await super().set_mode(mode, timeout)
        if mode in (Mode.RTL, Mode.LAND):
            self._up(in_air=False)
        return ok


def test_a_takeoff_short_of_its_layer_fails_and_the_vehicle_is_sent_home() -> None:
    links = [AirLink(1, 0.0, takeoff_to=2.5), AirLink(2, 5.0)]
    links[0].rtl_holds = 1  # the first return is lost: it is sent home again
    cfg = MissionConfig(**FAST, takeoff_timeout_s=0.5, home_retry_s=0.3)
    rt = MissionRuntime(two_drone_plan(), links, cfg)
    out = asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert out["phases"] == ["failed", "landed"]
    calls = links[0].calls
    assert "pump 0" in calls and calls.count("RTL") == 2, calls
    assert not links[0].state().armed and not links[0].state().in_air
    texts = [e[2] for e in rt.events if e[1] == 0]
    assert any("did not reach" in t and "sent home" in t for t in texts), texts
    assert any("holding in HOLD: sent home again" in t for t in texts), texts
    # its share is left unflown: a breakpoint the mission reports (it ends incomplete)
    (left,) = rt.left()
    assert left["vehicle"] == 0 and left["reason"].startswith("failed: take-off did not reach")


def test_when_every_take_off_fails_in_the_air_each_is_kept_commanded_until_down() -> None:
    links = [AirLink(1, 0.0, takeoff_to=2.5), AirLink(2, 5.0, takeoff_to=2.5)]
    links[1].rtl_holds = 1  # its first return is lost: with nobody streamed, sent home again
    cfg = MissionConfig(**FAST, takeoff_timeout_s=0.5, home_retry_s=0.3)
    rt = MissionRuntime(two_drone_plan(), links, cfg)
    with pytest.raises(RuntimeError, match="no vehicle got airborne"):
        asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert [r.phase for r in rt.runs] == [Phase.FAILED, Phase.FAILED]
    assert links[1].calls.count("RTL") == 2, links[1].calls
    assert not any(link.state().armed or link.state().in_air for link in links)


def test_a_refused_rtl_lands_and_an_abort_reaches_a_failed_vehicle() -> None:
    links = [AirLink(1, 0.0, takeoff_to=2.5), AirLink(2, 5.0)]
    links[0].refuse_rtl = True
    cfg = MissionConfig(**FAST, takeoff_timeout_s=0.5, home_retry_s=60.0)
    rt = MissionRuntime(two_drone_plan(), links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.runs[0].phase == Phase.FAILED, 10, "vehicle 0 failed")
        await wait_for(lambda: "LAND" in links[0].calls, 5, "vehicle 0 landed")
        n = len(links[0].calls)
        links[0]._up(armed=True, in_air=True, mode="HOLD")  # say it took off again
        rt.abort()
        await wait_for(lambda: len(links[0].calls) > n + 1, 5, "the abort reached it")
        return await asyncio.wait_for(task, 30)

    out = asyncio.run(go())
    assert out["phases"] == ["failed", "aborted"]
    assert links[0].calls[-3:] == ["pump 0", "RTL refused", "LAND"], links[0].calls


class LowLink(FakeLink):
    """Holds its reported height ``low`` metres under every setpoint (PX4 held 1.7–1.8 m
    reported for 3 m sent)."""

    def __init__(self, sys_id: int, east: float, low: float) -> None:
        super().__init__(sys_id, east)
        self.low = low

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        super().send_setpoint(sp)
        self._up(alt_rel=sp.alt_rel - self.low)


def test_a_formation_assembles_when_heights_are_a_metre_off() -> None:
    links = [LowLink(1, 0.0, 1.2), FakeLink(2, 5.0)]
    rt = MissionRuntime(two_drone_plan(), links, MissionConfig(**FAST))
    out = asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert out["phases"] == ["landed", "landed"]
    assert any("assembled" in e[2] for e in rt.events)


def test_the_highest_layer_takes_off_first() -> None:
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    rt = MissionRuntime(two_drone_plan(), links, MissionConfig(**FAST))
    asyncio.run(asyncio.wait_for(rt.run(), 60))
    takeoffs = sorted((t.mono, t.vehicle) for t in rt.transitions if t.dst == Phase.TAKEOFF)
    assert [v for _, v in takeoffs] == [1, 0]
    assert rt.transit_alt[1] > rt.transit_alt[0]


class StrayLink(FakeLink):
    """Once ``stray_to`` is set, ignores its setpoints and flies straight at that point
    (ENU) at ``speed`` m/s of wall time: a vehicle whose tracking went astray."""

    def __init__(self, sys_id: int, east: float, speed: float = 2.0) -> None:
        super().__init__(sys_id, east)
        self.speed = speed
        self.stray_to: np.ndarray | None = None
        self._t = 0.0

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        if self.stray_to is None:
            super().send_setpoint(sp)
            return
        now = time.monotonic()
        dt = min(now - self._t, 0.1) if self._t else 0.0
        self._t = now
        s = self.tracker.snapshot()
        p = np.array(s.enu[:2])
        u = (self.stray_to - p) / max(float(np.linalg.norm(self.stray_to - p)), 1e-6)
        p = p + u * self.speed * dt
        lon, lat = LocalFrame(*ORIGIN).to_lonlat(float(p[0]), float(p[1]))
        v = u * self.speed
        self._up(lat=float(lat), lon=float(lon), velocity_enu=(float(v[0]), float(v[1]), 0.0))


def flown_until_the_guard_holds(rt: MissionRuntime, stray: Callable[[], float]) -> float:
    """Fly ``rt``; from τ = 1 s into the plan call ``stray()`` every 10 ms (it steers a stray
    vehicle and says how near it is) until the guard pauses the mission, then abort. Returns
    the least distance ``stray()`` said."""
    nearest = np.inf

    async def go() -> None:
        nonlocal nearest
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 1.0, 10, "spraying")
        while not rt.paused and not task.done():
            nearest = min(nearest, stray())
            await asyncio.sleep(0.01)
        assert rt.paused, "the guard never tripped"
        rt.abort()
        await asyncio.wait_for(task, 30)

    asyncio.run(go())
    return nearest


def test_the_guard_holds_everyone_before_a_vehicle_reaches_a_tree() -> None:
    tree = CircleObstacle(center=(20.0, 15.0), radius=1.0, height=8.0)
    plan = two_drone_plan((tree,))
    links = [StrayLink(1, 0.0, speed=3.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(**{**FAST, "time_scale": 2.0})
    rt = MissionRuntime(plan, links, cfg, obstacles=[tree])

    def stray() -> float:
        links[0].stray_to = np.array(tree.center)
        s = links[0].tracker.snapshot()
        return float(shapely.distance(tree.footprint, shapely.Point(*s.enu[:2])))

    nearest = flown_until_the_guard_holds(rt, stray)
    guard = [e for e in rt.events if e[2].startswith("guard:")]
    assert guard and guard[0][1] == 0 and "tree 0's footprint" in guard[0][2], rt.events
    # it tripped with room to brake from 3 m/s at 2.5 m/s² (1.8 m), not at the footprint
    assert 1.8 < nearest < 2.6, nearest
    assert "HOLD" in links[1].calls  # everyone holds, not only the stray one


def test_the_guard_holds_everyone_before_two_vehicles_come_near() -> None:
    links = [StrayLink(1, 0.0, speed=6.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(**{**FAST, "time_scale": 2.0})
    rt = MissionRuntime(two_drone_plan(), links, cfg)

    def stray() -> float:
        a, b = (np.array(link.tracker.snapshot().enu[:2]) for link in links)
        links[0].stray_to = b  # it chases its neighbour
        return float(np.linalg.norm(a - b))

    nearest = flown_until_the_guard_holds(rt, stray)
    guard = [e for e in rt.events if e[2].startswith("guard:")]
    assert guard and "from vehicle" in guard[0][2], rt.events
    # held while they were still more than guard_separation_m apart, the stray closing fast
    assert nearest > cfg.guard_separation_m, nearest
    assert "HOLD" in links[1].calls


def test_transit_layers_are_lifted_over_a_tower_on_the_way_to_the_start() -> None:
    plan = two_drone_plan()
    links = [FakeLink(1, -40.0), FakeLink(2, -35.0)]  # homes 40 m west of the field
    start = plan.drones[0].trajectory().position[0, :2]
    mid = (np.array([-40.0, 0.0]) + start) / 2
    tower = CircleObstacle(center=(float(mid[0]), float(mid[1])), radius=2.0, height=20.0)
    rt = MissionRuntime(plan, links, MissionConfig(**FAST), obstacles=[tower])
    before = list(rt.transit_alt)
    asyncio.run(rt.preflight())
    lift = rt.transit_alt[0] - before[0]
    assert rt.transit_alt[0] >= 20.0 + 3.0 - 1e-9  # RTL_OBSTACLE_MARGIN_M above its top
    assert np.allclose(np.diff(rt.transit_alt), np.diff(before)) and lift > 0  # order kept
    texts = [e[2] for e in rt.events]
    assert any("passes tree 0 (20 m tall)" in t and "lifted" in t for t in texts), texts
    assert rt._rtl_lift == 0.0  # its return, from the lifted layer, is above the top already
    # a tower off every line lifts nothing
    aside = CircleObstacle(center=(-20.0, 25.0), radius=2.0, height=20.0)
    rt = MissionRuntime(plan, [FakeLink(1, -40.0), FakeLink(2, -35.0)], MissionConfig(**FAST),
                        obstacles=[aside])  # fmt: skip
    asyncio.run(rt.preflight())
    assert rt.transit_alt == before


class SlowTakeoffLink(AirLink):
    """A take-off command that takes its time to be answered (MAVSDK reads and may wait on
    MIS_TAKEOFF_ALT first); ``fail``: then refused, or the link stops answering."""

    def __init__(self, sys_id: int, east: float, fail: str = "") -> None:
        super().__init__(sys_id, east)
        self.fail = fail

    async def takeoff(self, rel_alt: float) -> bool:
        await asyncio.sleep(0.3)
        if self.fail == "refused":
            return False
        if self.fail == "silent":
            raise LinkError("no COMMAND_ACK")
        return await super().takeoff(rel_alt)


def test_an_abort_while_a_takeoff_is_answered_and_a_silent_link_fail_one_vehicle() -> None:
    # an abort while vehicle 0's take-off is in flight: its refusal comes after the abort
    links = [SlowTakeoffLink(1, 0.0, "refused"), SlowTakeoffLink(2, 5.0)]
    rt = MissionRuntime(two_drone_plan(), links, MissionConfig(**FAST))

    async def go() -> None:
        await rt.preflight()
        task = asyncio.create_task(rt.fly())
        await asyncio.sleep(0.1)
        rt.abort()
        try:
            await asyncio.wait_for(task, 30)
        except RuntimeError as e:  # nothing else: not a refused aborted → failed transition
            assert str(e) == "no vehicle got airborne", repr(e)

    asyncio.run(go())
    assert [str(r.phase) for r in rt.runs] == ["aborted", "aborted"]
    # a link that stops answering fails its vehicle (sent home), not the other's launch
    links = [SlowTakeoffLink(1, 0.0, "silent"), SlowTakeoffLink(2, 5.0)]
    rt = MissionRuntime(two_drone_plan(), links, MissionConfig(**FAST))
    out = asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert out["phases"] == ["failed", "landed"]
    assert any("take-off: no COMMAND_ACK" in e[2] for e in rt.events), rt.events


class RearmLink(AirLink):
    """PX4 after a landing: its pre-arm checks say "not armable" until ``unarmable_until``,
    ``refuse_arms`` more arming commands are denied ("Resolve system health failures
    first", as after SITL committed an in-flight IMU calibration), and none is accepted in
    OFFBOARD (where PX4 v1.16 left a vehicle its return had landed)."""

    def __init__(self, sys_id: int, east: float) -> None:
        super().__init__(sys_id, east)
        self.unarmable_until = 0.0
        self.refuse_arms = 0

    def state(self):  # type: ignore[override]
        self._up(armable=time.monotonic() >= self.unarmable_until)
        return super().state()

    async def arm(self) -> bool:
        if self.state().mode == "OFFBOARD":  # no stream: PX4 will not arm in OFFBOARD
            self.calls.append("arm denied in OFFBOARD")
            self.last_error = "COMMAND_DENIED"
            return False
        if self.refuse_arms > 0:
            self.refuse_arms -= 1
            self.calls.append("arm denied")
            self.last_error = "COMMAND_DENIED"
            return False
        return await super().arm()


def test_a_resume_waits_for_pre_arm_checks_and_a_refused_arming_keeps_its_breakpoint() -> None:
    links = [RearmLink(1, 0.0), RearmLink(2, 5.0)]
    cfg = MissionConfig(**FAST, hold_for_refill=True, takeoff_timeout_s=1.0)
    rt = MissionRuntime(two_drone_plan(), links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 5.0, 10, "spraying")
        rt.rtl_vehicle(1, "operator RTL")
        await wait_for(lambda: rt.runs[1].phase == Phase.LANDED, 10, "landed")
        bp = rt.open_breakpoint[1]
        # not armable for 2 s after its landing: the resume's preflight waits, then arming
        # is denied past the take-off's time: on the ground again, the breakpoint open
        links[1].unarmable_until = time.monotonic() + 2.0
        links[1].refuse_arms = 1000
        t0 = time.monotonic()
        await rt.resume_from_breakpoint(1)
        assert time.monotonic() - t0 >= 1.9  # it waited for the pre-arm checks
        await wait_for(lambda: rt.runs[1].phase == Phase.LANDED, 10, "landed again")
        assert rt.open_breakpoint[1] == bp and "arm denied" in links[1].calls
        why = [t.reason for t in rt.transitions if t.vehicle == 1][-1]
        assert why.startswith("arming refused: COMMAND_DENIED") and "stays open" in why, why
        # the autopilot arms again: the second resume flies the rest of the share, though
        # PX4 left the vehicle disarmed in OFFBOARD (its preflight puts it in Hold first)
        links[1].refuse_arms = 0
        links[1].tracker.update(mode="OFFBOARD")
        await rt.resume_from_breakpoint(1)
        await wait_for(lambda: rt.runs[1].phase == Phase.SPRAYING, 10, "spraying again")
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"] and out["open_breakpoints"] == {}
    assert "arm denied in OFFBOARD" not in links[1].calls
