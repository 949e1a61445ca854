"""gcs.sim's health reports agree with its arming, as MAVSDK reads them (issue 20, item 7).

MAVSDK (v4) derives ``Telemetry.health()``: global position OK from SYS_STATUS's GPS bit
(present and healthy), home OK from any HOME_POSITION, armable from the PREARM_CHECK bit. Its
usual sequence — wait for global position and home OK, arm, take off — must fly gcs.sim from a
PX4-timed boot (heartbeat ~2 s, home and position ~3.5 s, armable ~5.5 s), and a vehicle that
refuses to arm must say it is not OK. Also PX4 v1.16's NAV_TAKEOFF altitude rules.
"""

from __future__ import annotations

import math
import time

import pytest
from mavsdk import Mavsdk
from mavsdk.plugins.action.action import Action, ActionError, ActionResult
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import FlightMode, Telemetry
from pymavlink.dialects.v20 import common as mavlink

from gcs.sim import BootTiming, FaultSpec, FleetConfig, SimFleet
from gcs.sim import telemetry as sim_telemetry
from tests.sitl.test_sim_mavsdk import _until

M = mavlink
PX4_BOOT = BootTiming()  # heartbeat 2 s, position and home 3.5 s, pre-arm pass 5.5 s
HOLD = (4, 3)


def _systems(m: Mavsdk, fleet: SimFleet) -> dict[int, object]:
    for ep in fleet.endpoints:
        m.add_any_connection(ep.mavsdk_url)
    n = len(fleet.endpoints)
    _until(lambda: m.system_count() >= n, 15, f"discover {n} systems")
    return {s.get_system_id(): s for s in m.get_systems()}


def _texts(fleet: SimFleet, k: int) -> list[str]:
    return fleet.call(lambda f: [text for _, _, text in f.vehicles[k].log])


def _global_and_home_ok(tel: Telemetry) -> bool:
    h = tel.health()
    return h.is_global_position_ok and h.is_home_position_ok


def test_mavsdk_usual_sequence_flies_from_a_px4_timed_boot(sim_fleet, mavsdk_gcs):
    """Wait for global position and home OK, arm, take off, reach the altitude, land."""
    fleet = sim_fleet(2, boot=PX4_BOOT)
    systems = _systems(mavsdk_gcs, fleet)
    tel = {sid: Telemetry(s) for sid, s in systems.items()}
    act = {sid: Action(s) for sid, s in systems.items()}

    # vehicle 2 asks for its take-off altitude the MAVSDK way: set_takeoff_altitude writes
    # PX4's MIS_TAKEOFF_ALT, and takeoff() then sends NAV_TAKEOFF with param7 NaN
    act[2].set_takeoff_altitude(4.0)
    assert Param(systems[2]).get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(4.0)
    want = {1: 2.5, 2: 4.0}  # vehicle 1: PX4's default MIS_TAKEOFF_ALT

    armed_at: dict[int, float] = {}
    deadline = time.monotonic() + 15
    while len(armed_at) < 2:
        assert time.monotonic() < deadline, "health never said global position and home OK"
        for sid in sorted(set(systems) - set(armed_at)):
            if _global_and_home_ok(tel[sid]):
                armable = tel[sid].health().is_armable
                act[sid].arm()  # raised ActionError (COMMAND_DENIED) on the old simulator
                armed_at[sid] = fleet.snapshot(sid - 1)[0]["uptime"]
                assert armable, f"vehicle {sid} armed while shown not armable"
        time.sleep(0.02)
    for sid, uptime in armed_at.items():
        assert uptime >= PX4_BOOT.prearm - 0.05, f"vehicle {sid} armed before PX4 would"
        assert uptime < PX4_BOOT.prearm + 2.0, f"vehicle {sid} was shown OK late"

    for sid in systems:
        _until(tel[sid].armed, 3, f"vehicle {sid} armed")
        act[sid].takeoff()
    for sid in systems:
        t, w = tel[sid], want[sid]
        _until(lambda t=t, w=w: t.position().relative_altitude_m > w - 1.0, 15, "climbed")
        _until(lambda t=t: t.flight_mode() == FlightMode.HOLD, 10, "Hold after the take-off")
        _until(lambda t=t: abs(t.velocity_ned().down_m_s) < 0.1, 5, "settled")
        alt = t.position().relative_altitude_m
        assert alt == pytest.approx(want[sid], abs=0.9), f"vehicle {sid} at {alt:.2f} m"
        assert t.in_air()
        assert f"Using default takeoff altitude: {want[sid]:.1f} m" in _texts(fleet, sid - 1)

    for sid in systems:
        act[sid].land()
    for sid in systems:
        _until(lambda sid=sid: not tel[sid].armed(), 30, f"vehicle {sid} landed and disarmed")
        assert not tel[sid].in_air()
        assert fleet.snapshot(sid - 1)[0]["landed"]


def test_mavsdk_before_health_ok_arm_is_denied_and_health_says_not_ok(sim_fleet, mavsdk_gcs):
    """Both ways: refused while shown not OK (home is already there), accepted once shown OK."""
    # half speed: the 2 s between home (3.5 s) and ready (5.5 s) last 4 s on the wall clock,
    # so a loaded machine still asks inside that window
    fleet = sim_fleet(1, boot=PX4_BOOT, speedup=0.5)
    (system,) = _systems(mavsdk_gcs, fleet).values()
    tel, act = Telemetry(system), Action(system)

    _until(lambda: tel.health().is_home_position_ok, 15, "home position")
    snap = fleet.snapshot(0)[0]
    assert PX4_BOOT.position <= snap["uptime"] < PX4_BOOT.prearm - 0.5, "not in the window"
    assert snap["home_set"] and snap["prearm"] == "estimator not ready"
    h = tel.health()
    assert not h.is_global_position_ok, "shown global position OK while arming is refused"
    assert not h.is_armable
    with pytest.raises(ActionError) as err:
        act.arm()
    assert err.value.result == ActionResult.COMMAND_DENIED
    assert "Arming denied: estimator not ready" in _texts(fleet, 0)
    h = tel.health()
    assert not h.is_global_position_ok and not h.is_armable, "refused, but now shown OK"
    assert not tel.armed()

    _until(lambda: _global_and_home_ok(tel), 15, "global position and home OK")
    assert tel.health().is_armable
    act.arm()
    _until(tel.armed, 3, "armed")
    act.disarm()
    _until(lambda: not tel.armed(), 3, "disarmed")


def _mavsdk_view(ap, now: float) -> tuple[bool, bool, bool]:
    """(global position OK, home OK, armable) as MAVSDK derives them from what ``ap`` sends."""
    ss = sim_telemetry.sys_status(ap, now)
    gps = M.MAV_SYS_STATUS_SENSOR_GPS
    global_ok = bool(
        ss.onboard_control_sensors_present & gps and ss.onboard_control_sensors_health & gps
    )
    home_ok = sim_telemetry.home_position(ap, now) is not None
    armable = bool(ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK)
    return global_ok, home_ok, armable


def test_health_and_arming_agree_at_every_step_of_boot_and_gps_loss():
    """Deterministic (no sockets): at every step from power-on, through a GPS loss and back,
    "global position and home OK" ⇔ armable ⇔ the pre-arm checks pass, and the order of boot
    is PX4's: home and position first, then health and arming together."""
    loss = FaultSpec("gps_loss", vehicle=0, at=8.01, duration=3.0)  # between two ticks
    fleet = SimFleet(FleetConfig(count=1, local_base_port=None, boot=PX4_BOOT, faults=(loss,)))
    ap = fleet.vehicles[0]
    seen: dict[str, float] = {}
    while fleet.now < 14.0:
        fleet.advance(0.004)  # every physics step
        now = fleet.now
        global_ok, home_ok, armable = _mavsdk_view(ap, now)
        ready = ap.prearm_failure(now) is None
        assert (global_ok and home_ok) == ready == armable, (
            f"t={now:.2f}: global {global_ok}, home {home_ok}, armable {armable}, "
            f"pre-arm {ap.prearm_failure(now)!r}"
        )
        if home_ok:
            seen.setdefault("home", now)
        if sim_telemetry.global_position_int(ap, now) is not None:
            seen.setdefault("position", now)
        if ready:
            seen.setdefault("ready", now)
        elif "ready" in seen:
            seen.setdefault("refused again", now)
            assert "GPS" in ap.prearm_failure(now)
    assert seen["home"] == pytest.approx(PX4_BOOT.position, abs=0.05)
    assert seen["position"] == pytest.approx(PX4_BOOT.position, abs=0.05)
    assert seen["ready"] == pytest.approx(PX4_BOOT.prearm, abs=0.05)
    assert seen["refused again"] == pytest.approx(8.01, abs=0.01), "GPS loss refuses arming"
    assert ap.prearm_failure(fleet.now) is None, "ready again after the GPS came back"


def test_nav_takeoff_altitude_is_px4s(sim_fleet, gcs_link):
    """PX4 v1.16: param7 AMSL as given (no minimum), NaN → MIS_TAKEOFF_ALT above, one below
    the vehicle → stays at the current altitude ("Already higher than takeoff altitude")."""
    fleet = sim_fleet(1, speedup=2.0)
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    link.param_set("MPC_TKO_SPEED", 3.0)
    fleet.wait_ready()
    home = link.wait("HOME_POSITION", timeout=5).altitude / 1000.0
    nan = math.nan

    def holding_at(low: float) -> bool:
        snap = fleet.snapshot(0)[0]
        return snap["mode"] == "Hold" and snap["alt_rel"] > low and abs(snap["vel_enu"][2]) < 0.1

    # 1.5 m above home, below MIS_TAKEOFF_ALT (2.5 m): flown as asked
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    assert link.takeoff(1.5, home_amsl=home).result == M.MAV_RESULT_ACCEPTED
    link.wait_until(lambda: holding_at(0.5), 10, "took off and holds")
    assert link.rel_alt() == pytest.approx(1.5, abs=0.6)
    assert not any("minimum" in t for t in _texts(fleet, 0))

    # NaN while flying: MIS_TAKEOFF_ALT above the current altitude, not above home
    start = link.rel_alt()
    mark = link.mark()
    ack = link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    link.wait("STATUSTEXT", lambda m: m.text == "Using default takeoff altitude: 2.5 m", since=mark)
    link.wait_until(lambda: holding_at(start + 1.5), 10, "climbed MIS_TAKEOFF_ALT more")
    assert link.rel_alt() == pytest.approx(start + 2.5, abs=0.9)

    # below the vehicle: it does not descend
    high = link.rel_alt()
    mark = link.mark()
    ack = link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home + 1.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    link.wait("STATUSTEXT", lambda m: "Already higher than takeoff altitude" in m.text, since=mark)
    time.sleep(1.0)  # holding, not descending: a window, not a wait for a condition
    assert fleet.snapshot(0)[0]["mode"] == "Hold"
    assert link.rel_alt() == pytest.approx(high, abs=0.5)
