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

from shapely.geometry import box

from gcs.geo import LocalFrame
from gcs.mission import MissionConfig, MissionRuntime
from gcs.mission.runtime import wait_for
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

    def send_local_setpoint(self, *a: object, **k: object) -> None: ...

    def send_attitude(self, q_ned_frd: Sequence[float], thrust: float) -> None: ...

    async def set_pump(self, fraction: float) -> bool:
        self.calls.append(f"pump {fraction:g}")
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
    assert st["skipped"] == 0 and st["ticks"] > 50
    assert math.isfinite(st["late_p99_ms"])
