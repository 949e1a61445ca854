"""MissionRuntime against in-memory fake links: the lost-vehicle rule and the one clock.

The fakes answer every command at once and fly perfectly (the state jumps to each setpoint),
so these tests check the runtime's decisions, not flight: a silent vehicle is marked lost
after 3 s and gets no further command or setpoint until an operator's resume.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Sequence

import numpy as np
import pytest
from shapely.geometry import box

from gcs.geo import LocalFrame
from gcs.mission import MissionConfig, MissionRuntime
from gcs.mission.deconflict import closest_approach
from gcs.mission.preflight import PreflightError
from gcs.mission.runtime import wait_for
from gcs.mission.state import Phase
from gcs.planning import dose
from gcs.planning.field import Field
from gcs.planning.plan import PlanParams
from gcs.planning.planner import plan_field
from gcs.vehicle.autopilot import PX4, Mode
from gcs.vehicle.link import Identity, MissionItem, PositionSetpoint, VehicleLink
from gcs.vehicle.telemetry import TelemetryTracker, VehicleState

ORIGIN = (8.5456, 47.3977)


class FakeLink(VehicleLink):
    def __init__(self, sys_id: int, east: float) -> None:
        self.url = f"fake://{sys_id}"
        self.behaviour = PX4()
        self.tracker = TelemetryTracker()
        self.calls: list[str] = []
        self.setpoints = 0
        self.silent = False
        self.pump_stuck = False  # the pump ignores commands (a lost command, a stuck valve)
        self.pump_levels: list[tuple[tuple[float, float, float], float]] = []
        self.attitudes: list[tuple[tuple[float, ...], float]] = []
        lon, lat = LocalFrame(*ORIGIN).to_lonlat(east, 0.0)
        self.tracker.update(
            sys_id=sys_id,
            lat=float(lat),
            lon=float(lon),
            alt_rel=0.0,
            gps_fix=3,
            home=(float(lat), float(lon), 488.0),
            battery_pct=95.0,
            tank_l=10.0,
            pump=0.0,
            mode="HOLD",
        )

    def _up(self, **kw: object) -> None:
        if not self.silent:
            self.tracker.update(**kw)

    async def connect(self, timeout: float = 10.0) -> None: ...

    async def identify(self, timeout: float = 5.0) -> Identity:
        return Identity(self.state().sys_id, 1, "px4", 2)

    def state(self) -> VehicleState:
        if not self.silent:
            self.tracker.heartbeat()  # heard
        return self.tracker.snapshot()

    def history(self) -> Sequence[VehicleState]:
        return self.tracker.history_states()

    async def arm(self) -> bool:
        self.calls.append("arm")
        self._up(armed=True)
        return True

    async def disarm(self) -> bool:
        self.calls.append("disarm")
        self._up(armed=False)
        return True

    async def takeoff(self, rel_alt: float) -> bool:
        self.calls.append("takeoff")
        self._up(alt_rel=rel_alt)
        return True

    async def set_mode(self, mode: Mode, timeout: float = 5.0) -> bool:
        self.calls.append(str(mode))
        if mode in (Mode.RTL, Mode.LAND):
            self._up(mode=str(mode), armed=False, alt_rel=0.0)
        else:
            self._up(mode=str(mode))
        return True

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        self.setpoints += 1
        self._up(lat=sp.lat, lon=sp.lon, alt_rel=sp.alt_rel)
        if (v := sp.velocity_ned) is not None:  # flies it perfectly: the velocity too
            self._up(velocity_enu=(v[1], v[0], -v[2]))

    def send_local_setpoint(self, *a: object, **k: object) -> None: ...

    def send_attitude(self, q_ned_frd: Sequence[float], thrust: float) -> None:
        self.attitudes.append((tuple(q_ned_frd), thrust))

    async def _send_pump(self, fraction: float) -> bool:
        self.calls.append(f"pump {fraction:g}")
        self.pump_levels.append((self.tracker.snapshot().velocity_enu, fraction))
        if not self.pump_stuck:
            self._up(pump=fraction)
        return True

    async def upload_mission(self, items: Sequence[MissionItem], mission_type: int = 0) -> bool:
        self.calls.append(f"upload {mission_type}")
        return True

    async def param_get(self, name: str, timeout: float = 3.0) -> float:
        return 0.0

    async def param_set(self, name: str, value: float, timeout: float = 3.0) -> float:
        return value

    async def close(self) -> None: ...


def test_lost_vehicle_is_not_recommanded_until_resumed() -> None:
    plan = plan_field(
        Field(boundary=box(0, 0, 40, 30), origin=ORIGIN), PlanParams(drones=2, spray_radius=2.5)
    )
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 2.0, 10, "spraying")
        links[1].silent = True
        t0 = time.monotonic()
        await wait_for(lambda: rt.runs[1].lost, 5, "lost")
        lost_after = time.monotonic() - t0
        assert 2.9 <= lost_after <= 3.6, lost_after  # 3 s of silence, + a tick and a poll
        calls, sps = len(links[1].calls), links[1].setpoints
        links[1].silent = False  # heard again: still lost, still not commanded
        ticks = rt.stats.ticks
        await wait_for(lambda: rt.stats.ticks > ticks + 25, 5, "ticks")
        assert rt.runs[1].lost
        assert (len(links[1].calls), links[1].setpoints) == (calls, sps)
        rt.resume_vehicle(1)
        await wait_for(lambda: links[1].setpoints > sps, 2, "streamed again after resume")
        return await asyncio.wait_for(task, 30)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    assert not any(out["lost"])
    st = out["stream"]
    assert st["ticks"] > 50 and st["skipped"] <= 0.05 * st["ticks"]  # load may skip a few
    assert math.isfinite(st["late_p99_ms"])


def _two_drone_plan():
    return plan_field(
        Field(boundary=box(0, 0, 40, 30), origin=ORIGIN), PlanParams(drones=2, spray_radius=2.5)
    )


class OffsetLink(FakeLink):
    """Flies every setpoint ``offset`` metres east of where it was sent (a vehicle still
    settling onto its start after the descent)."""

    def __init__(self, sys_id: int, east: float, offset: float) -> None:
        super().__init__(sys_id, east)
        self.offset = offset

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        super().send_setpoint(sp)
        frame = LocalFrame(*ORIGIN)
        x, y = frame.to_enu(sp.lon, sp.lat)
        lon, lat = frame.to_lonlat(float(x) + self.offset, float(y))
        self._up(lat=float(lat), lon=float(lon))


@pytest.mark.parametrize("settles", [True, False])
def test_the_plan_starts_once_every_vehicle_sits_on_its_start(settles: bool) -> None:
    """A vehicle 0.3 m off its start after the descent would fly its first metres off its
    line: the plan waits until it is within start_tol_m, or start_settle_s have passed."""
    links = [OffsetLink(1, 0.0, 0.3), FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(_two_drone_plan(), links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "descend", 10, "descending")
        t0 = time.monotonic()
        await asyncio.sleep(0.3)  # 3 s of mission time: a perfect vehicle is there at once
        assert rt.stage == "descend"
        if settles:
            links[0].offset = 0.02
        await wait_for(lambda: rt.stage == "plan", 3, "plan started")
        waited = (time.monotonic() - t0) * cfg.time_scale  # mission s
        if settles:
            assert waited < 0.5 * cfg.start_settle_s
        else:  # never within 5 cm: the plan starts on the 1 m tolerance after the settle time
            assert waited >= cfg.start_settle_s - 0.5
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]


def test_empty_tank_breakpoint_then_resume_from_it_after_refill() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(
        time_scale=10.0,
        takeoff_stagger_s=0.0,
        transit_speed=20.0,
        rate_hz=50,
        hold_for_refill=True,
        preflight_timeout_s=1.0,
    )
    rt = MissionRuntime(plan, links, cfg)
    end_1 = float(plan.drones[1].samples.t[-1])

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 5.0, 10, "spraying")
        links[1].tracker.update(tank_l=0.0)  # runs dry mid-lane
        await wait_for(lambda: rt.runs[1].phase == Phase.LANDED, 5, "home on empty tank")
        bp = rt.open_breakpoint[1]
        assert bp.reason.startswith("tank empty") and 5.0 < bp.mission_time < end_1
        # Still landed with an open breakpoint: a refused preflight keeps it open.
        with pytest.raises(PreflightError, match="tank"):
            await rt.resume_from_breakpoint(1)
        assert rt.runs[1].phase == Phase.LANDED and 1 in rt.open_breakpoint
        links[1].tracker.update(tank_l=10.0)  # refilled
        pumps_before = len(rt.runs[1].pump_events)
        await rt.resume_from_breakpoint(1)
        await wait_for(lambda: rt.runs[1].phase == Phase.SPRAYING, 10, "spraying again")
        assert rt.tau_of(1) == pytest.approx(bp.mission_time, abs=0.5)
        out = await asyncio.wait_for(task, 60)
        resumed = rt.runs[1].pump_events[pumps_before:]
        assert resumed and all(tau >= bp.mission_time - 1e-6 for tau, _, _ in resumed)
        return out

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    assert out["open_breakpoints"] == {}
    spraying = [t for t in rt.transitions if t.vehicle == 1 and t.dst == Phase.SPRAYING]
    assert len(spraying) == 2  # the formation start and the resume


def test_resume_refused_without_breakpoint_and_finish_ends_mission() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(
        time_scale=10.0,
        takeoff_stagger_s=0.0,
        transit_speed=20.0,
        rate_hz=50,
        hold_for_refill=True,
    )
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 3.0, 10, "spraying")
        with pytest.raises(RuntimeError, match="no open breakpoint"):
            await rt.resume_from_breakpoint(0)
        rt.rtl_vehicle(1)
        await wait_for(lambda: rt.runs[0].phase == Phase.LANDED, 30, "vehicle 0 done")
        await asyncio.sleep(0.3)
        assert not task.done()  # held open: vehicle 1 awaits its refill
        rt.finish()
        return await asyncio.wait_for(task, 5)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"] and out["open_breakpoints"] == {}


def test_start_at_flies_only_the_rest_of_one_share() -> None:
    plan = _two_drone_plan()
    tau_b = 12.0
    links = [None, FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(plan, links, cfg, start_at={1: tau_b})
    out = asyncio.run(rt.run())
    assert out["phases"] == ["planned", "landed"]
    first = rt.runs[1].pump_events[0][0]
    assert first >= tau_b - 1e-6
    with pytest.raises(ValueError, match="no link"):
        MissionRuntime(plan, [None, None], cfg, start_at={0: 1.0})


def test_closest_approach_of_time_shifted_trajectories() -> None:
    plan = _two_drone_plan()
    trs = plan.trajectories()
    same = closest_approach(trs, 1, {0: 0.0, 1: 0.0}, clock=0.0)
    assert same is not None and same.distance >= plan.params.apf.separation - 1e-6
    # Drone 1 alone on drone 0's path, 0.5 s behind it: they nearly touch.
    behind = closest_approach([trs[0], trs[0]], 1, {0: 0.0, 1: -0.5}, clock=5.0)
    assert behind is not None and behind.other == 0 and behind.distance < 3.0
    assert closest_approach(trs, 1, {1: 0.0}, clock=0.0) is None  # nobody else flying


def test_smc_mode_streams_attitude_and_thrust_while_spraying() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    for link in links:
        link.tracker.update(velocity_enu=(0.0, 0.0, 0.0))
    cfg = MissionConfig(
        time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50, control="smc"
    )
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> None:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: len(links[0].attitudes) > 20, 15, "attitude targets")
        rt.abort()
        await asyncio.wait_for(task, 10)

    asyncio.run(go())
    q = np.array([a[0] for a in links[0].attitudes])
    thrust = np.array([a[1] for a in links[0].attitudes])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    hover = cfg.vehicle.full_mass * 9.81 / cfg.vehicle.max_thrust
    assert thrust.min() > 0.0 and thrust.max() <= 1.0
    assert abs(float(np.median(thrust)) - hover) < 0.5 * hover


def _events(rt: MissionRuntime, vehicle: int, text: str) -> list[str]:
    return [e for _, v, e in rt.events if v == vehicle and text in e]


def test_autopilot_failsafe_ends_spraying_pump_off_no_fight() -> None:
    """A geofence, offboard-loss or battery failsafe (or a pilot) takes vehicle 1 out of
    offboard mid-lane: the runtime switches its pump off, records the breakpoint, stops
    streaming it and never asks for offboard again; the other vehicle finishes."""
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=3.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: links[1].state().pump > 0, 20, "vehicle 1 spraying")
        links[1].tracker.update(mode="RTL")  # the autopilot's own failsafe, still armed
        await wait_for(lambda: rt.runs[1].phase == Phase.RETURNING, 2, "taken over")
        await wait_for(lambda: links[1].state().pump == 0.0, 2, "pump off")
        calls, sps = list(links[1].calls), links[1].setpoints
        ticks = rt.stats.ticks
        await wait_for(lambda: rt.stats.ticks > ticks + 50, 5, "ticks")
        assert links[1].setpoints == sps  # not streamed any more
        assert "OFFBOARD" not in links[1].calls[len(calls) :]  # its failsafe is not fought
        links[1]._up(armed=False, alt_rel=0.0)  # it has landed itself
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    assert _events(rt, 1, "autopilot switched to RTL")
    (bp,) = [b for b in rt.breakpoints if b.vehicle == 1]
    assert bp.reason == "autopilot RTL" and bp.mission_time > 0
    assert 1 in out["open_breakpoints"]  # the rest of its share can be resumed
    assert rt.runs[1].pump_events[-1][1] is False


def test_a_stray_pump_is_switched_off_until_confirmed_and_an_idle_one_retried() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(
        time_scale=2.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50, pump_grace_s=0.3,
        pump_retry_s=0.3,
    )  # fmt: skip
    rt = MissionRuntime(plan, links, cfg)

    def offs() -> int:
        return links[1].calls.count("pump 0")

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        # a pump that does not start: an event, and the command is repeated
        links[0].pump_stuck = True
        await wait_for(lambda: rt.runs[0].pump_on, 20, "vehicle 0 commanded on")
        await wait_for(lambda: _events(rt, 0, "pump not running"), 2, "idle pump noticed")
        ons = links[0].calls.count("pump 1")
        await wait_for(lambda: links[0].calls.count("pump 1") >= ons + 2, 3, "on repeated")
        links[0].pump_stuck = False
        # vehicle 1's pump sticks on as it is sent home: off is repeated until it is off
        await wait_for(lambda: links[1].state().pump > 0, 20, "vehicle 1 spraying")
        links[1].pump_stuck = True
        rt.rtl_vehicle(1)
        await wait_for(lambda: _events(rt, 1, "spraying outside a spray segment"), 2, "noticed")
        n = offs()
        await wait_for(lambda: offs() >= n + 2, 3, "pump off repeated")
        links[1].pump_stuck = False
        await wait_for(lambda: _events(rt, 1, "pump off confirmed"), 2, "confirmed")
        n = offs()
        ticks = rt.stats.ticks
        await wait_for(lambda: rt.stats.ticks > ticks + 50, 5, "ticks")
        assert offs() == n  # confirmed: no more commands
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    assert len(_events(rt, 1, "spraying outside a spray segment")) == 1  # once per episode
    assert links[0].state().pump == 0.0 and links[1].state().pump == 0.0


def test_with_a_target_rate_the_pump_follows_the_ground_speed() -> None:
    rate = 15.0  # 2.25 l/min at 5 m/s over the 5 m swath
    field = Field(boundary=box(0, 0, 40, 30), origin=ORIGIN)
    plan = plan_field(field, PlanParams(drones=2, spray_radius=2.5, application_rate_l_ha=rate))
    p = plan.params
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=3.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(plan, links, cfg)
    out = asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert out["phases"] == ["landed", "landed"]
    for i, link in enumerate(links):
        on = [(vel, f) for vel, f in link.pump_levels if f > 0]
        assert rt.runs[i].pump_updates > 0 and on
        for vel, f in on:
            # the flow for the speed the vehicle reported when the command went out
            # (within the update step, and clamped to the pump's range)
            want = dose.flow_for(rate, p.swath, math.hypot(vel[0], vel[1])) / p.pump_flow_max_l_min
            lo = p.pump_flow_min_l_min / p.pump_flow_max_l_min
            assert f == pytest.approx(min(max(want, lo), 1.0), abs=0.035)
        # off where the plan is off: the switches are the planned segments
        assert len(rt.runs[i].pump_events) == 2 * len(plan.drones[i].spray_segments)


def test_a_planned_sortie_break_sends_the_vehicle_home_and_the_resume_flies_on_from_it() -> None:
    field = Field(boundary=box(0, 0, 40, 30), origin=ORIGIN)
    params = PlanParams(drones=2, spray_radius=2.5, tank_capacity_l=0.8, tank_reserve_l=0.1)
    plan = plan_field(field, params)
    breaks = [d.sortie_breaks for d in plan.drones]
    assert all(len(b) == 2 for b in breaks)  # three sorties each
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(
        time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50,
        preflight_timeout_s=1.0,
    )  # fmt: skip
    rt = MissionRuntime(plan, links, cfg)  # no hold_for_refill: a planned break holds anyway
    resumed: list[tuple[int, float, list]] = []

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        while not task.done():
            await asyncio.sleep(0.05)
            for i in (0, 1):
                bp = rt.open_breakpoint.get(i)
                if bp is not None and rt.runs[i].phase == Phase.LANDED:
                    await asyncio.sleep(0.4)  # some 20 ticks on the ground
                    assert not task.done()  # the mission waits for the refill
                    n = len(rt.runs[i].pump_events)
                    await rt.resume_from_breakpoint(i)
                    resumed.append((i, bp.mission_time, rt.runs[i].pump_events, n))
        return await task

    out = asyncio.run(asyncio.wait_for(go(), 90))
    assert out["phases"] == ["landed", "landed"] and out["open_breakpoints"] == {}
    for i in (0, 1):
        mine = [b for b in rt.breakpoints if b.vehicle == i]
        assert [b.reason.split(",")[0] for b in mine] == [
            "sortie done: 1 of 3",
            "sortie done: 2 of 3",
        ]
        for b, planned in zip(mine, breaks[i], strict=True):
            assert planned <= b.mission_time < planned + 1.0  # within a tick of mission time
    assert len(resumed) == 4
    for _i, tau_b, events, n in resumed:  # each sortie sprays from its breakpoint on
        assert events[n:] and min(tau for tau, _, _ in events[n:]) >= tau_b - 1e-6


def test_wind_over_the_limit_holds_the_start_and_pauses_spraying_until_it_drops() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    fast = {"time_scale": 10.0, "takeoff_stagger_s": 0.0, "transit_speed": 20.0, "rate_hz": 50}
    # at the start: a vehicle's estimate, or the wind measured on the field
    links[1].tracker.update(wind_enu=(6.5, 2.0, 0.0))
    rt = MissionRuntime(plan, links, MissionConfig(**fast, preflight_timeout_s=0.3))
    with pytest.raises(PreflightError, match=r"vehicle 1 .*wind: 6\.8 m/s over the 6 m/s limit"):
        asyncio.run(rt.preflight())
    links[1].tracker.update(wind_enu=(1.0, 0.0, 0.0))
    windy = MissionConfig(**fast, preflight_timeout_s=0.3, wind_m_s=7.0)
    with pytest.raises(PreflightError, match=r"wind: 7\.0 m/s"):
        asyncio.run(MissionRuntime(plan, links, windy).preflight())

    # while spraying: paused (pump off) while it blows, resumed once it has dropped
    cfg = MissionConfig(**fast, wind_resume_s=2.0)
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 3.0, 10, "spraying")
        links[0].tracker.update(wind_enu=(0.0, -7.5, 0.0))
        await wait_for(lambda: rt.paused, 1, "paused by the wind")
        assert not any(r.pump_on for r in rt.runs)
        tau = rt.tau
        links[0].tracker.update(wind_enu=(0.0, -5.5, 0.0))  # under the limit, not by 1 m/s
        await asyncio.sleep(0.5)  # 5 s of mission time
        assert rt.paused and rt.tau == tau
        links[0].tracker.update(wind_enu=(0.0, -3.0, 0.0))
        await wait_for(lambda: not rt.paused, 1, "resumed when calm")
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    texts = [t for _, v, t in rt.events if v is None]
    assert any("wind 7.5 m/s over the 6 m/s limit: paused" in t for t in texts)
    assert any("under the limit again: resumed" in t for t in texts)


def test_an_operators_pause_is_not_resumed_by_calm_wind() -> None:
    plan = _two_drone_plan()
    links = [FakeLink(1, 0.0), FakeLink(2, 5.0)]
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50,
                        wind_resume_s=0.5)  # fmt: skip
    rt = MissionRuntime(plan, links, cfg)

    async def go() -> None:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 3.0, 10, "spraying")
        rt.pause()
        await asyncio.sleep(0.5)  # calm for 5 s of mission time
        assert rt.paused
        rt.abort()
        await asyncio.wait_for(task, 30)

    asyncio.run(go())


class RecordingLink(FakeLink):
    """A fake that logs (north, pump reported) at every setpoint."""

    def __init__(self, sys_id: int, east: float) -> None:
        super().__init__(sys_id, east)
        self.track: list[tuple[float, float]] = []

    def send_setpoint(self, sp: PositionSetpoint) -> None:
        super().send_setpoint(sp)
        s = self.tracker.snapshot()
        self.track.append((s.enu[1], s.pump))


def test_the_pump_is_off_in_the_buffer_of_an_edge_the_wind_turned_toward() -> None:
    from gcs.planning.field_spec import field_from_spec

    fld = field_from_spec(
        {
            "name": "stream",
            "local": {
                "origin": {"lon": ORIGIN[0], "lat": ORIGIN[1]},
                "exterior": [[0, 0], [40, 0], [40, 30], [0, 30]],
            },
            "sensitive_edges": [{"name": "stream", "line": [[0, 30], [40, 30]], "buffer_m": 4}],
        }
    )
    # planned for a wind from the north: the stream upwind, its lane sprayed up to it
    plan = plan_field(fld, PlanParams(drones=2, spray_radius=2.5, wind_from_deg=0.0))
    reach = 30.0 - 4.0 - 2.5 - plan.params.spray_off_buffer  # a swath's centre in the buffer
    assert max(t.position[t.spray, 1].max() for t in plan.trajectories()) > reach + 1.0
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    flown = {}
    for wind in ((0.0, -3.0, 0.0), (0.0, 3.0, 0.0)):  # from the north, as planned; then south
        links = [RecordingLink(1, 0.0), RecordingLink(2, 5.0)]
        for link in links:
            link.tracker.update(wind_enu=wind)
        rt = MissionRuntime(plan, links, cfg)
        out = asyncio.run(asyncio.wait_for(rt.run(), 60))
        assert out["phases"] == ["landed", "landed"]
        on = np.array([y for link in links for y, pump in link.track if pump > 0])
        flown[wind[1]] = (on, [t for _, _, t in rt.events if "downwind buffer" in t])
    on, events = flown[-3.0]
    assert on.max() > reach + 1.0 and not events  # as planned
    on, events = flown[3.0]
    assert on.max() <= reach + 0.3, on.max()  # off within a tick of the buffer
    assert events and "'stream' (wind from 180°)" in events[0], events


class BrakingLink(RecordingLink):
    """Hold stops the vehicle 6 m on along its track, as PX4's Hold brakes from 5 m/s; logs
    the (east, north) of every pump-on command."""

    def __init__(self, sys_id: int, east: float) -> None:
        super().__init__(sys_id, east)
        self.pump_on_at: list[tuple[float, float]] = []

    async def hold(self) -> bool:
        s = self.tracker.snapshot()
        vx, vy = s.velocity_enu[:2]
        speed = math.hypot(vx, vy)
        if speed > 0.1:
            lon, lat = LocalFrame(*ORIGIN).to_lonlat(
                s.enu[0] + 6.0 * vx / speed, s.enu[1] + 6.0 * vy / speed
            )
            self._up(lat=float(lat), lon=float(lon), velocity_enu=(0.0, 0.0, 0.0))
        return await super().hold()

    async def set_pump(self, fraction: float) -> bool:
        if fraction > 0:
            self.pump_on_at.append(tuple(self.tracker.snapshot().enu[:2]))
        return await super().set_pump(fraction)


def test_a_resumed_pause_flies_back_to_where_the_pumps_went_off_before_the_clock_runs() -> None:
    """Hold brakes each vehicle 6 m past where the pause switched its pump off. On resume
    the clock stays frozen while the vehicles fly back to their positions at the frozen τ
    and settle there, so the pumps come on again where they went off: resumed where Hold
    left them, the 6 m braked over stayed dry."""
    plan = _two_drone_plan()
    links = [BrakingLink(1, 0.0), BrakingLink(2, 5.0)]
    cfg = MissionConfig(time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50)
    rt = MissionRuntime(plan, links, cfg)
    seen: dict[str, object] = {}

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(
            lambda: rt.stage == "plan" and rt.tau > 5.0 and all(r.pump_on for r in rt.runs),
            10,
            "spraying",
        )
        rt.pause()
        seen["tau"] = tau = rt.tau
        # where the plan stopped: the pumps went off there
        seen["at"] = rt.sampler.sample(np.full(2, tau)).position[:, :2]
        await wait_for(lambda: all(link.state().mode == "HOLD" for link in links), 1, "Hold")
        seen["held"] = [link.state().enu[:2] for link in links]
        for link in links:
            link.pump_on_at.clear()
        rt.resume()
        seen["regrouping"] = set(rt.regrouping)
        await wait_for(lambda: not rt.regrouping, 2, "back at the pause point")
        await wait_for(lambda: rt.tau > tau + 1.0, 2, "mission time advancing")
        return await asyncio.wait_for(task, 60)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"]
    assert seen["regrouping"] == {0, 1}
    for at, held, link in zip(seen["at"], seen["held"], links, strict=True):
        assert math.dist(at, held) == pytest.approx(6.0, abs=1.1)  # Hold braked on
        assert link.pump_on_at, "the pump came on again"
        # within one tick's travel (0.2 s of mission time at 10×: 1 m), not 6 m on
        assert math.dist(link.pump_on_at[0], at) < 1.5, (link.pump_on_at[0], at)
    back = [t for _, v, t in rt.events if v is None and "back where the plan paused" in t]
    assert back == [f"vehicles [0, 1] back where the plan paused; τ = {seen['tau']:.2f} s on"]
