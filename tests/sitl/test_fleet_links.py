"""Each VehicleLink backend against gcs.sim: connect, identify, arm, take off, offboard, land,
and the .tlog of it reads back with pymavlink holding both directions."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil

from gcs.geo import LocalFrame
from gcs.vehicle.autopilot import Mode
from gcs.vehicle.link import PositionSetpoint, VehicleLink
from gcs.vehicle.mavlink_link import GCS_SYS, MavlinkLink
from gcs.vehicle.tlog import TlogWriter


async def until(fn: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``fn`` on the event loop (the links update state from their own threads)."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while loop.time() < deadline:
        if fn():
            return
        await asyncio.sleep(0.05)
    raise TimeoutError(f"{what}: not within {timeout} s")


async def fly_to_point_and_land(
    link: VehicleLink, frame: LocalFrame, wind: tuple[float, float]
) -> None:
    ident = await link.identify()
    assert ident.autopilot == "px4" and ident.sys_id == link.state().sys_id
    await until(lambda: link.state().home is not None, 10, "home")
    await until(lambda: link.state().gps_fix >= 3, 10, "3D fix")
    # the autopilot's wind estimate (WIND_COV), in ENU, for the mission's wind limit
    await until(lambda: math.dist(link.state().wind_enu[:2], wind) < 0.5, 5, "wind estimate")
    assert await link.param_set("MPC_TKO_SPEED", 3.0) == pytest.approx(3.0)
    assert await link.param_get("MAV_SYS_ID") == ident.sys_id  # INT32 bytewise decoded
    for _ in range(40):  # pre-arm checks pass ~5.5 s after boot (fast boot here)
        if await link.arm():
            break
        await asyncio.sleep(0.25)
    assert link.state().armed or await link.arm()
    assert await link.takeoff(4.0)
    await until(lambda: link.state().alt_rel > 3.0, 20, "takeoff")
    await until(lambda: link.state().mode == Mode.HOLD, 10, "Hold after takeoff")

    e0, n0, _ = link.state().enu
    target = (e0 + 6.0, n0 + 4.0, 5.0)
    lon, lat = frame.to_lonlat(target[0], target[1])
    sp = PositionSetpoint(float(lat), float(lon), target[2], yaw_ned=math.pi / 2)

    async def stream() -> None:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        k = 0
        while True:
            link.send_setpoint(sp)
            k += 1
            await asyncio.sleep(max(0.0, t0 + k * 0.05 - loop.time()))

    task = asyncio.create_task(stream())
    try:
        await asyncio.sleep(0.3)  # PX4 needs a live stream before it accepts OFFBOARD
        assert await link.start_offboard()

        def err() -> float:
            return math.dist(link.state().enu, target)

        await until(lambda: err() < 0.5, 25, "offboard point within 0.5 m")
        assert await link.set_pump(1.0)
        await until(lambda: link.state().pump > 0.5, 5, "pump on in telemetry")
        assert await link.set_pump(0.0)
    finally:
        task.cancel()
    assert await link.land()
    await until(lambda: not link.state().armed, 40, "landed and disarmed")
    assert len(link.history()) > 10


def _check_tlog(path: Path, vehicle_sys: int) -> None:
    log = mavutil.mavlink_connection(str(path))
    seen: dict[tuple[int, str], int] = {}
    while (m := log.recv_match()) is not None:
        key = (m.get_srcSystem(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
    assert seen.get((GCS_SYS, "SET_POSITION_TARGET_GLOBAL_INT"), 0) > 20, "sent setpoints"
    assert seen.get((GCS_SYS, "COMMAND_LONG"), 0) >= 4, "sent commands"
    assert seen.get((vehicle_sys, "HEARTBEAT"), 0) >= 3, "received heartbeats"
    assert seen.get((vehicle_sys, "COMMAND_ACK"), 0) >= 4, "received acks"


def test_mavlink_link_flies_offboard_and_records_tlog(sim_fleet, tmp_path: Path) -> None:
    fleet = sim_fleet(1, speedup=2.0)
    fleet.set_wind(4.0, 270.0, 0.0)  # from the west: blowing east
    wind = tuple(fleet.call(lambda f: f.phys.wind_mean[0, :2].tolist()))
    ep = fleet.endpoints[0]
    lat, lon = fleet.config.home_of(0)
    frame = LocalFrame(lon, lat)
    tlog = TlogWriter(tmp_path / "flight.tlog")

    async def run() -> None:
        link = MavlinkLink(ep.pymavlink_url, frame=frame, tlog=tlog)
        try:
            await link.connect(timeout=15)
            await fly_to_point_and_land(link, frame, wind)
        finally:
            await link.close()
            tlog.close()

    asyncio.run(asyncio.wait_for(run(), 90))
    _check_tlog(tmp_path / "flight.tlog", ep.sys_id)


def test_mavsdk_link_flies_offboard_and_records_tlog(sim_fleet, tmp_path: Path) -> None:
    from gcs.vehicle.mavsdk_link import MavsdkHub, MavsdkLink

    fleet = sim_fleet(1, speedup=2.0)
    fleet.set_wind(4.0, 270.0, 0.0)  # from the west: blowing east
    wind = tuple(fleet.call(lambda f: f.phys.wind_mean[0, :2].tolist()))
    ep = fleet.endpoints[0]
    lat, lon = fleet.config.home_of(0)
    frame = LocalFrame(lon, lat)
    hub = MavsdkHub(TlogWriter(tmp_path / "mavsdk.tlog"))

    async def run() -> None:
        # a PX4 whose API link does not send WIND_COV (px4-wire.md): the link must ask
        fleet.call(lambda f: f.vehicles[0].intervals.__setitem__(231, None))
        link = MavsdkLink(hub, ep.mavsdk_url, frame=frame)
        try:
            await link.connect(timeout=15)
            # the streams MAVSDK has no setter for were asked for: pump/tank 10 Hz, wind 1 Hz
            rates = lambda: fleet.call(lambda f: dict(f.vehicles[0].intervals))  # noqa: E731
            # asked one after the other: wait for both (CI once read the second too early)
            await until(
                lambda: (
                    rates().get(251) == pytest.approx(0.1)
                    and rates().get(231) == pytest.approx(1.0)
                ),
                5,
                "10 Hz pump report and 1 Hz wind",
            )
            await fly_to_point_and_land(link, frame, wind)
        finally:
            await link.close()

    try:
        asyncio.run(asyncio.wait_for(run(), 90))
    finally:
        hub.close()
    assert hub.reencode_failures == 0, hub.reencode_errors
    log = mavutil.mavlink_connection(str(tmp_path / "mavsdk.tlog"))
    seen: dict[tuple[int, str], int] = {}
    while (m := log.recv_match()) is not None:
        key = (m.get_srcSystem(), m.get_type())
        seen[key] = seen.get(key, 0) + 1
    gcs_sent = {t: n for (s, t), n in seen.items() if s != ep.sys_id}
    assert gcs_sent.get("SET_POSITION_TARGET_GLOBAL_INT", 0) > 20, gcs_sent
    assert gcs_sent.get("HEARTBEAT", 0) >= 3, "MAVSDK's own broadcast bytes"
    assert seen.get((ep.sys_id, "COMMAND_ACK"), 0) >= 4, "replies to MAVSDK's commands"
    assert seen.get((ep.sys_id, "HEARTBEAT"), 0) >= 3
    assert seen.get((ep.sys_id, "GLOBAL_POSITION_INT"), 0) > 50
