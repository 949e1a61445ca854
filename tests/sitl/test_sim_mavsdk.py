"""gcs.sim flown by MAVSDK ≥ 4 (the native binding): one Mavsdk, one connection per vehicle."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import pytest
from mavsdk import Mavsdk
from mavsdk.plugins.action.action import Action, ActionError, ActionResult
from mavsdk.plugins.mission_raw.mission_raw import MissionItem, MissionRaw
from mavsdk.plugins.offboard.offboard import Offboard, OffboardError, PositionNedYaw
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry

from gcs.geo import LocalFrame
from gcs.sim import FaultSpec


def _until(fn: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if fn():
            return
        time.sleep(0.05)
    raise TimeoutError(f"{what}: not within {timeout} s")


def _systems(m: Mavsdk, urls: list[str], n: int) -> dict[int, object]:
    for url in urls:
        m.add_any_connection(url)
    _until(lambda: m.system_count() >= n, 15, f"discover {n} systems")
    return {s.get_system_id(): s for s in m.get_systems()}


def test_mavsdk_five_vehicles_fly_offboard_rtl_and_params(sim_fleet, mavsdk_gcs):
    fleet = sim_fleet(5, faults=(FaultSpec("gps_loss", vehicle=4),))
    systems = _systems(mavsdk_gcs, [ep.mavsdk_url for ep in fleet.endpoints], 5)
    assert sorted(systems) == [1, 2, 3, 4, 5], "instance i has system id i+1"

    # telemetry: every vehicle at its own home, 5 m apart along the east
    tels = {sid: Telemetry(s) for sid, s in systems.items()}
    for sid in (1, 2, 3, 4):
        _until(lambda sid=sid: tels[sid].health().is_armable, 10, f"vehicle {sid} armable")
    homes = {sid: tels[sid].home() for sid in (1, 2, 3, 4)}
    frame = LocalFrame(homes[1].longitude_deg, homes[1].latitude_deg)
    for sid in (2, 3, 4):
        e, n = frame.to_enu(homes[sid].longitude_deg, homes[sid].latitude_deg)
        assert e == pytest.approx(5.0 * (sid - 1), abs=1.0) and abs(n) < 1.0

    # no GPS fix: arming refused, and the vehicle says why
    act5 = Action(systems[5])
    with pytest.raises(ActionError) as err:
        act5.arm()
    assert err.value.result == ActionResult.COMMAND_DENIED
    _until(lambda: "GPS" in tels[5].status_text().text, 3, "refusal reason")
    assert not tels[5].health().is_global_position_ok

    # parameters, INT32 bytewise
    par = Param(systems[2])
    assert par.get_param_int("MAV_SYS_ID") == 2
    par.set_param_float("MIS_TAKEOFF_ALT", 5.0)
    assert par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(5.0)
    par.set_param_int("NAV_DLL_ACT", 0)
    par.set_param_float("MPC_TKO_SPEED", 3.0)
    for name, value in (("RTL_RETURN_ALT", 8.0), ("RTL_DESCEND_ALT", 4.0), ("MPC_LAND_SPEED", 1.2)):
        par.set_param_float(name, value)

    # vehicle 2: arm, take off, offboard to a point, return and land
    tel, act, off = tels[2], Action(systems[2]), Offboard(systems[2])
    act.arm()
    _until(tel.armed, 3, "armed")
    act.takeoff()
    _until(lambda: tel.position().relative_altitude_m > 4.0, 15, "takeoff")
    _until(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "Hold after takeoff")
    assert tel.in_air()
    with pytest.raises(OffboardError):
        off.start()  # MAVSDK refuses without a setpoint
    target = (6.0, -4.0, -7.0)
    off.set_position_ned(PositionNedYaw(*target, 90.0))
    off.start()
    _until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, 3, "offboard")

    def err_m() -> float:
        p = tel.position_velocity_ned().position
        return math.dist((p.north_m, p.east_m, p.down_m), target)

    _until(lambda: err_m() < 0.3, 20, "offboard position within 0.3 m")
    _until(lambda: abs(tel.heading().heading_deg - 90.0) < 5.0, 5, "yaw to east")
    off.stop()
    act.return_to_launch()
    _until(lambda: tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, 3, "Return")
    _until(lambda: not tel.armed(), 60, "landed and disarmed")
    pv = tel.position_velocity_ned().position
    home = tel.home()
    assert math.hypot(pv.north_m - home.local_north_m, pv.east_m - home.local_east_m) < 1.5
    assert not tel.in_air()


def test_mavsdk_mission_raw_four_waypoints(sim_fleet, mavsdk_gcs):
    fleet = sim_fleet(2, speedup=2.0)
    systems = _systems(mavsdk_gcs, [ep.mavsdk_url for ep in fleet.endpoints], 2)
    s = systems[2]
    tel, act, mr = Telemetry(s), Action(s), MissionRaw(s)
    _until(lambda: tel.health().is_armable, 10, "armable")
    home = tel.home()
    frame = LocalFrame(home.longitude_deg, home.latitude_deg)
    items = [MissionItem(0, 2, 178, 1, 1, 1.0, 5.0, -1.0, 0.0, 0, 0, 0.0, 0)]  # 5 m/s
    for k, (e, n) in enumerate([(0, 12), (12, 12), (12, 0), (0, 0)]):
        lon, lat = frame.to_lonlat(e, n)
        items.append(
            MissionItem(
                k + 1, 6, 16, 0, 1, 0.0, 0.0, 0.0, math.nan, int(lat * 1e7), int(lon * 1e7), 6.0, 0
            )
        )
    mr.upload_mission(items)
    back = mr.download_mission()
    assert [(i.command, i.x, i.y) for i in back] == [(i.command, i.x, i.y) for i in items]
    act.arm()
    mr.start_mission()
    _until(lambda: tel.flight_mode() == FlightMode.MISSION, 3, "Mission mode")
    _until(mr.is_mission_finished, 60, "mission finished")
    assert mr.mission_progress().total == len(items)
    _until(lambda: tel.flight_mode() == FlightMode.HOLD, 5, "Hold at the end")
    p = tel.position()
    e, n = frame.to_enu(p.longitude_deg, p.latitude_deg)
    assert math.hypot(e, n) < 2.5 and p.relative_altitude_m == pytest.approx(6.0, abs=0.8)
    assert fleet.snapshot(0)[0]["armed"] is False, "the other vehicle was not touched"
