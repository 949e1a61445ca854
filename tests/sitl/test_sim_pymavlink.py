"""gcs.sim driven over UDP by a pymavlink GCS, checked against PX4 v1.16's observed behaviour."""

from __future__ import annotations

import math
import struct
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.geo import LocalFrame
from gcs.sim import BootTiming

M = mavlink
NAN = float("nan")
HOLD = (4, 3)
RTL = (4, 5)
LAND = (4, 6)


def _rate(link, mtype: str, seconds: float) -> float:
    mark = link.mark()
    time.sleep(seconds)  # a measurement window, not a wait for a condition
    return len(link.collect(mtype, mark)) / seconds


def test_boot_identity_arming_and_streams(sim_fleet, gcs_link):
    """PX4's identity, boot sequence, refused-then-accepted arming, capabilities, stream rates."""
    t0 = time.monotonic()
    fleet = sim_fleet(1, boot=BootTiming())  # PX4's boot timing
    link = gcs_link(fleet.endpoints[0].target[1])
    hb = link.heartbeat(timeout=10)
    assert time.monotonic() - t0 > 1.0, "PX4 is silent for ~2 s after boot"
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 12, 29, 0x03040000)
    assert (hb.system_status, hb.mavlink_version) == (M.MAV_STATE_STANDBY, 3)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.get_msgbuf()[0] == 0xFD, "MAVLink 2 framing"

    mark = link.mark()
    ack = link.arm()
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert (ack.target_system, ack.target_component) == (245, 190)
    link.wait("STATUSTEXT", lambda m: m.text.startswith("Arming denied"), since=mark)

    ss = link.wait(
        "SYS_STATUS",
        lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
        timeout=15,
    )
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert time.monotonic() - t0 > 4.0, "pre-arm checks pass ~5.5 s after boot"
    home = link.wait("HOME_POSITION", timeout=5)
    assert abs(home.latitude * 1e-7 - 47.397742) < 1e-5
    assert link.arm().result == M.MAV_RESULT_ACCEPTED
    link.wait("HEARTBEAT", lambda m: m.base_mode == 29 + 128)
    assert link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == M.MAV_RESULT_ACCEPTED

    mark = link.mark()
    ack = link.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    av = link.wait("AUTOPILOT_VERSION", since=mark)
    for cap in (
        M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
        M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
        M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
        M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        M.MAV_PROTOCOL_CAPABILITY_MAVLINK2,
        M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
        M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
    ):
        assert av.capabilities & cap
    assert av.flight_sw_version == 0x011000FF

    # measured PX4 rates (px4-wire.md), then changed with SET_MESSAGE_INTERVAL
    window = 2.0
    mark = link.mark()
    time.sleep(window)  # measurement window
    for mtype, hz in (
        ("ATTITUDE", 93),
        ("GLOBAL_POSITION_INT", 46),
        ("LOCAL_POSITION_NED", 28),
        ("SYS_STATUS", 5),
        ("GPS_RAW_INT", 7),
        ("VFR_HUD", 9),
    ):
        got = len(link.collect(mtype, mark)) / window
        assert 0.7 * hz <= got <= 1.3 * hz, (mtype, got)
    for mtype in ("BATTERY_STATUS", "EXTENDED_SYS_STATE", "ALTITUDE", "ATTITUDE_QUATERNION"):
        assert link.latest.get(mtype) is not None, mtype
    ack = link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert 7 <= _rate(link, "ATTITUDE", 1.5) <= 13
    link.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    mark = link.mark()
    time.sleep(0.5)  # let messages in flight arrive
    mark = link.mark()
    time.sleep(0.5)
    assert not link.collect("ATTITUDE", mark)
    mark = link.mark()
    ack = link.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    link.wait("HOME_POSITION", since=mark, timeout=1)


def test_parameters_list_read_set_bytewise(sim_fleet, gcs_link):
    fleet = sim_fleet(2)
    link = gcs_link(fleet.endpoints[1].target[1])
    link.target = 2
    link.heartbeat()
    mark = link.mark()
    link.mav.param_request_list_send(2, 1)
    first = link.wait("PARAM_VALUE", since=mark)
    count = first.param_count
    link.wait_until(
        lambda: len({m.param_index for m in link.collect("PARAM_VALUE", mark)}) == count,
        5,
        "all parameters",
    )
    values = {m.param_id: m for m in link.collect("PARAM_VALUE", mark)}
    assert sorted(m.param_index for m in values.values()) == list(range(count))
    for name in (
        "MAV_SYS_ID",
        "COM_OF_LOSS_T",
        "COM_OBL_RC_ACT",
        "NAV_DLL_ACT",
        "MPC_XY_VEL_MAX",
        "MPC_TKO_SPEED",
        "GF_ACTION",
        "RTL_RETURN_ALT",
        "SPR_TANK_CAP",
        "SPR_FLOW_MAX",
        "SPR_RADIUS",
    ):
        assert name in values, name
    sysid = values["MAV_SYS_ID"]
    assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 2
    assert sysid.param_value < 1e-40, "an INT32 read naively as a float is denormal"
    assert values["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    assert values["MPC_XY_VEL_MAX"].param_value == pytest.approx(12.0)
    assert values["RTL_RETURN_ALT"].param_value == pytest.approx(30.0)

    echo = link.param_set("COM_OF_LOSS_T", 2.5)
    assert echo.param_value == pytest.approx(2.5)
    echo = link.param_set("NAV_DLL_ACT", 2, M.MAV_PARAM_TYPE_INT32)
    assert echo.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 2
    read = link.param_get("NAV_DLL_ACT")
    assert struct.unpack("<i", struct.pack("<f", read.param_value))[0] == 2
    assert fleet.call(lambda f: f.vehicles[1].params["NAV_DLL_ACT"]) == 2
    assert fleet.call(lambda f: f.vehicles[0].params["NAV_DLL_ACT"]) == 0, "per vehicle"
    mark = link.mark()
    link.mav.param_set_send(2, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    link.wait("STATUSTEXT", lambda m: "unknown param" in m.text, since=mark)
    by_index = link.mark()
    link.mav.param_request_read_send(2, 1, b"", values["GF_ACTION"].param_index)
    assert link.wait("PARAM_VALUE", since=by_index).param_id == "GF_ACTION"


def test_unknown_and_foreign_commands(sim_fleet, gcs_link):
    fleet = sim_fleet(1)
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    fleet.wait_ready()
    for cmd in (31010, 216, 42700):  # a user command, DO_SPRAYER (ArduPilot only), made up
        ack = link.command(cmd, 1, 2, 3)
        assert ack.result == M.MAV_RESULT_UNSUPPORTED
        assert (ack.target_system, ack.target_component) == (245, 190)
    ack = link.command_int(31010, M.MAV_FRAME_GLOBAL_INT, [0, 0, 0, 0], 0, 0, 0)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    # addressed to another system or component: silently ignored, nothing changes
    mark = link.mark()
    link.mav.command_long_send(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    link.mav.command_long_send(1, 100, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    link.mav.param_set_send(9, 1, b"NAV_DLL_ACT", 5.0, M.MAV_PARAM_TYPE_REAL32)
    link.wait("HEARTBEAT", since=mark, timeout=3)
    link.wait("HEARTBEAT", since=link.mark(), timeout=3)
    assert not link.collect("COMMAND_ACK", mark)
    assert not link.armed()
    assert fleet.call(lambda f: f.vehicles[0].params["NAV_DLL_ACT"]) == 0
    # DO_REPOSITION without the change-mode flag is unsupported, as in PX4
    assert link.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, NAN, NAN, NAN, NAN).result == 3


def test_takeoff_land_and_auto_disarm(sim_fleet, gcs_link):
    fleet = sim_fleet(1, speedup=2.0)  # simulated time runs twice as fast
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    link.param_set("MPC_LAND_SPEED", 1.5)
    link.param_set("MPC_TKO_SPEED", 3.0)
    fleet.wait_ready()
    assert link.arm().result == 0
    assert link.takeoff(6.0).result == 0
    link.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_TAKEOFF)
    link.wait_until(lambda: link.rel_alt() > 5.0, 15, "climb")
    link.wait_mode(*HOLD, timeout=5)
    link.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR)
    alts = [m.relative_alt / 1000 for m in link.collect("GLOBAL_POSITION_INT", link.mark() - 2000)]
    assert max(alts) < 7.0, "no overshoot beyond the braking distance"
    link.wait_until(lambda: 5.2 < link.rel_alt() < 6.8, 5, "settle near 6 m")
    mark = link.mark()
    assert link.command(M.MAV_CMD_NAV_LAND).result == 0
    link.wait_mode(4, 6)
    link.wait("STATUSTEXT", lambda m: m.text == "Landing detected", since=mark, timeout=20)
    link.wait("HEARTBEAT", lambda m: not m.base_mode & 128, since=mark, timeout=6)
    texts = link.texts(mark)
    assert "Disarmed by landing" in texts
    assert link.latest["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_set_attitude_target_climbs(sim_fleet, gcs_link):
    fleet = sim_fleet(1)
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    fleet.wait_ready()
    stop = threading.Event()
    thrust = [0.75]

    def stream() -> None:
        while not stop.wait(0.05):
            link.mav.set_attitude_target_send(
                0, 1, 1, 0b0000_0111, [1, 0, 0, 0], 0, 0, 0, thrust[0]
            )

    th = threading.Thread(target=stream, daemon=True)
    th.start()
    try:
        link.wait_until(lambda: fleet.snapshot(0)[0]["offboard_signal"], 3, "offboard signal")
        assert link.set_mode(6).result == 0
        assert link.arm().result == 0
        link.wait_until(lambda: link.rel_alt() > 3.0, 6, "climb on thrust")
        att = link.latest["ATTITUDE"]
        assert abs(att.roll) < 0.05 and abs(att.pitch) < 0.05, "level as commanded"
        tgt = link.wait("ATTITUDE_TARGET")
        assert tgt.thrust == pytest.approx(0.75, abs=0.01)
    finally:
        stop.set()
        th.join(2)


def _stream_position(link, ned, stop, mask=0b0000_1111_1111_1000):
    def run() -> None:
        while not stop.wait(0.05):
            link.mav.set_position_target_local_ned_send(
                0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, *ned[0], 0, 0, 0, 0, 0, 0, 0, 0
            )

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


@pytest.mark.parametrize(
    ("obl_rc_act", "then"),
    # 0 (PX4's default, position mode) cannot run without manual control: PX4 v1.16 SITL
    # landed where it was; 3 returns (what the service sets)
    [(0, LAND), (3, RTL)],
)
def test_offboard_needs_a_live_stream_then_loss_fails_safe(flying, obl_rc_act, then):
    fleet, link = flying(5.0)
    link.param_set("COM_FAIL_ACT_T", 1.0)
    link.param_set("COM_OF_LOSS_T", 1.0)  # PX4's default
    link.param_set("COM_OBL_RC_ACT", obl_rc_act, M.MAV_PARAM_TYPE_INT32)
    # no setpoint yet: refused
    assert link.set_mode(6).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    # a single, stale setpoint: refused
    link.mav.set_position_target_local_ned_send(
        0, 1, 1, 1, 0b0000_1111_1111_1000, 0, 0, -5, 0, 0, 0, 0, 0, 0, 0, 0
    )
    link.wait_until(lambda: fleet.snapshot(0)[0]["offboard_signal"], 2, "signal")
    link.wait_until(lambda: not fleet.snapshot(0)[0]["offboard_signal"], 2, "signal gone")
    assert link.set_mode(6).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    # a live stream: accepted and flown (position-only type mask)
    stop = threading.Event()
    target = [(4.0, -3.0, -6.0)]
    th = _stream_position(link, target, stop)
    try:
        link.wait_until(lambda: fleet.snapshot(0)[0]["offboard_signal"], 2, "signal")
        assert link.set_mode(6).result == 0
        link.wait_mode(6)
        link.wait_until(lambda: math.dist(link.local(), target[0]) < 0.3, 15, "reach setpoint")
    finally:
        stop.set()
        th.join(2)
    lost = time.monotonic()
    mark = link.mark()
    link.wait_mode(*HOLD, timeout=3)
    link.wait("STATUSTEXT", lambda m: "no offboard signal" in m.text, since=mark)
    link.wait_mode(*then, timeout=4)
    # COM_OF_LOSS_T (1 s) until the loss is declared, then COM_FAIL_ACT_T (1 s) of Hold.
    assert time.monotonic() - lost >= 1.8, "Hold for COM_FAIL_ACT_T first"
    assert link.latest["HEARTBEAT"].system_status in (M.MAV_STATE_ACTIVE, M.MAV_STATE_CRITICAL)


def test_offboard_velocity_mask_and_global_setpoint(flying):
    fleet, link = flying(5.0, speedup=2.0)
    stop = threading.Event()

    def run() -> None:  # velocity only: north 2 m/s, position ignored
        while not stop.wait(0.05):
            link.mav.set_position_target_local_ned_send(
                0, 1, 1, 1, 0b0000_1111_1100_0111, 0, 0, 0, 2.0, 0, 0, 0, 0, 0, 0, 0
            )

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        link.wait_until(lambda: fleet.snapshot(0)[0]["offboard_signal"], 2, "signal")
        assert link.set_mode(6).result == 0
        link.wait_until(
            lambda: abs(link.latest["LOCAL_POSITION_NED"].vx - 2.0) < 0.2, 8, "velocity 2 m/s"
        )
        assert abs(link.latest["LOCAL_POSITION_NED"].vy) < 0.3
    finally:
        stop.set()
        th.join(2)
    # SET_POSITION_TARGET_GLOBAL_INT: 10 m east of home, 7 m above it
    home = link.wait("HOME_POSITION", timeout=3)
    frame = LocalFrame(home.longitude * 1e-7, home.latitude * 1e-7)
    lon, lat = frame.to_lonlat(10.0, 0.0)
    stop2 = threading.Event()

    def run2() -> None:
        while not stop2.wait(0.05):
            link.mav.set_position_target_global_int_send(
                0,
                1,
                1,
                M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                0b0000_1111_1111_1000,
                int(lat * 1e7),
                int(lon * 1e7),
                7.0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
                0,
            )

    th2 = threading.Thread(target=run2, daemon=True)
    th2.start()
    try:
        link.wait_until(
            lambda: math.dist(link.local(), (home.x, home.y + 10.0, home.z - 7.0)) < 0.5,
            20,
            "global setpoint",
        )
    finally:
        stop2.set()
        th2.join(2)


def test_gcs_link_loss_triggers_configured_action(flying):
    _fleet, link = flying(4.0)
    link.param_set("NAV_DLL_ACT", 2, M.MAV_PARAM_TYPE_INT32)  # Return
    link.param_set("COM_DL_LOSS_T", 2, M.MAV_PARAM_TYPE_INT32)
    link.param_set("COM_FAIL_ACT_T", 1.0)
    mark = link.mark()
    link.pause_heartbeat()
    link.wait("STATUSTEXT", lambda m: "ground station lost" in m.text, since=mark, timeout=6)
    # Measured from the last heartbeat actually sent (they go out every 0.5 s).
    assert time.monotonic() - link.last_beat >= 1.9, "not before COM_DL_LOSS_T"
    link.wait_mode(*HOLD, timeout=2)
    link.wait_mode(*RTL, timeout=4)
    link.resume_heartbeat()
    link.wait("STATUSTEXT", lambda m: m.text == "Data link regained", since=mark, timeout=4)
    # the failsafe does not undo itself: still returning until the operator takes over
    assert link.mode() == RTL
    assert link.set_mode(*HOLD).result == 0
    link.wait_mode(*HOLD)


def test_gcs_link_loss_disabled_by_default(flying):
    _fleet, link = flying(3.0)
    link.param_set("COM_DL_LOSS_T", 1, M.MAV_PARAM_TYPE_INT32)
    mark = link.mark()
    link.pause_heartbeat()
    link.wait("STATUSTEXT", lambda m: "ground station lost" in m.text, since=mark, timeout=4)
    link.wait("HEARTBEAT", since=link.mark(), timeout=3)
    link.wait("HEARTBEAT", since=link.mark(), timeout=3)
    assert link.mode() == HOLD, "NAV_DLL_ACT 0: no action"


def _fence_square(home, half: float) -> list[tuple]:
    frame = LocalFrame(home.longitude * 1e-7, home.latitude * 1e-7)
    corners = [(-half, -half), (half, -half), (half, half), (-half, half)]
    items = []
    for e, n in corners:
        lon, lat = frame.to_lonlat(e, n)
        items.append(
            (
                M.MAV_FRAME_GLOBAL,
                M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                4,
                0,
                0,
                0,
                int(lat * 1e7),
                int(lon * 1e7),
                0.0,
            )
        )
    return items


def test_geofence_breach_holds(flying):
    fleet, link = flying(4.0, speedup=2.0)
    home = link.wait("HOME_POSITION", timeout=3)
    ack = link.upload(_fence_square(home, 10.0), mission_type=M.MAV_MISSION_TYPE_FENCE)
    assert ack.type == M.MAV_MISSION_ACCEPTED
    bad = link.upload(
        [(0, M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 2, 0, 0, 0, 0, 0, 0)] * 2,
        mission_type=M.MAV_MISSION_TYPE_FENCE,
    )
    assert bad.type != M.MAV_MISSION_ACCEPTED, "a 2-vertex polygon is rejected"
    assert fleet.snapshot(0)[0]["fence_breached"] is False
    frame = LocalFrame(home.longitude * 1e-7, home.latitude * 1e-7)
    lon, lat = frame.to_lonlat(0.0, 40.0)
    mark = link.mark()
    ack = link.command_int(
        M.MAV_CMD_DO_REPOSITION,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        [4.0, 1, 0, NAN],
        int(lat * 1e7),
        int(lon * 1e7),
        4.0,
    )
    assert ack.result == 0
    link.wait("STATUSTEXT", lambda m: m.text == "Geofence breached", since=mark, timeout=15)
    link.wait_mode(*HOLD)
    link.wait_until(lambda: abs(link.latest["LOCAL_POSITION_NED"].vx) < 0.2, 6, "stopped")
    north = link.local()[0] - home.x
    assert 9.0 < north < 14.0, f"held just outside the fence, not at the target ({north:.1f} m)"
    ss = link.wait("SYS_STATUS")
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_GEOFENCE
    assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_GEOFENCE


def test_mission_flies_waypoints_with_pump_and_speed(sim_fleet, gcs_link):
    fleet = sim_fleet(1, speedup=3.0, report_tank=True)  # the tank level is asserted on
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    fleet.wait_ready(30)
    home = link.wait("HOME_POSITION", timeout=3)
    frame = LocalFrame(home.longitude * 1e-7, home.latitude * 1e-7)

    def wp(e: float, n: float, alt: float = 5.0) -> tuple:
        lon, lat = frame.to_lonlat(e, n)
        return (6, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, int(lat * 1e7), int(lon * 1e7), alt)

    def do(cmd: int, p1: float, p2: float = NAN) -> tuple:
        return (2, cmd, p1, p2, NAN, NAN, 0, 0, NAN)

    items = [
        do(M.MAV_CMD_DO_CHANGE_SPEED, 1, 6.0),
        wp(0, 15),
        do(M.MAV_CMD_DO_SET_ACTUATOR, 1.0),  # pump on
        wp(15, 15),
        wp(15, 0),
        do(M.MAV_CMD_DO_SET_ACTUATOR, 0.0),  # pump off
        wp(0, 0),
    ]
    assert link.upload(items).type == M.MAV_MISSION_ACCEPTED
    mark = link.mark()
    link.mav.mission_request_list_send(1, 1, 0)
    assert link.wait("MISSION_COUNT", since=mark).count == len(items)
    link.mav.mission_request_int_send(1, 1, 3, 0)
    got = link.wait("MISSION_ITEM_INT", lambda m: m.seq == 3, since=mark)
    assert (got.command, got.x, got.y) == (M.MAV_CMD_NAV_WAYPOINT, items[3][6], items[3][7])
    link.mav.mission_ack_send(1, 1, 0, 0)

    mark = link.mark()
    assert link.set_mode(4, 4).result == 0
    assert link.arm().result == 0
    reached = []
    link.wait_until(
        lambda: [m.seq for m in link.collect("MISSION_ITEM_REACHED", mark)] == [1, 3, 4, 6],
        40,
        "all waypoints reached in order",
    )
    reached = [m.seq for m in link.collect("MISSION_ITEM_REACHED", mark)]
    assert reached == [1, 3, 4, 6]
    link.wait_mode(*HOLD, timeout=5)  # PX4 holds at the end of a mission
    cur = link.wait("MISSION_CURRENT", since=mark)
    assert cur.total == len(items)
    tank = [m.value for m in link.collect("NAMED_VALUE_FLOAT", mark) if m.name == "TANK_L"]
    pump = [m.value for m in link.collect("NAMED_VALUE_FLOAT", mark) if m.name == "PUMP"]
    assert max(pump) == pytest.approx(1.0) and pump[-1] == 0.0
    flow = 3.3 / 60.0
    used = tank[0] - tank[-1]
    assert 0.3 < used < 40 * flow, f"sprayed {used:.2f} L on the 2 pump-on legs"
    servo = [m.servo5_raw for m in link.collect("SERVO_OUTPUT_RAW", mark)]
    assert max(servo) == 2000, "pump PWM on its output while spraying"
    speeds = [m.groundspeed for m in link.collect("VFR_HUD", mark)]
    assert 5.0 < max(speeds) < 6.6, "DO_CHANGE_SPEED 6 m/s honoured"


def test_spray_tank_empties_and_mass_falls(flying):
    fleet, link = flying(4.0, speedup=2.0, report_tank=True)
    link.param_set("SPR_FLOW_MAX", 150.0)  # 2.5 L/s: the 10 L tank lasts 4 s
    m0 = fleet.snapshot(0)[0]["mass_kg"]
    mark = link.mark()
    assert link.command(M.MAV_CMD_DO_SET_SERVO, 5, 1500).result == 0  # half flow
    link.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "PUMP" and m.value == 0.5, since=mark)
    assert link.command(M.MAV_CMD_DO_SET_ACTUATOR, 1.0, NAN, NAN, NAN, NAN, NAN, 0).result == 0
    link.wait("STATUSTEXT", lambda m: m.text == "Spray tank empty", since=mark, timeout=10)
    link.wait("NAMED_VALUE_FLOAT", lambda m: m.name == "TANK_L" and m.value == 0.0, since=mark)
    levels = [m.value for m in link.collect("NAMED_VALUE_FLOAT", mark) if m.name == "TANK_L"]
    assert levels == sorted(levels, reverse=True) and levels[0] > 5.0
    snap = fleet.snapshot(0)[0]
    assert snap["mass_kg"] == pytest.approx(m0 - 10.0, abs=0.01)
    link.wait_until(lambda: abs(link.rel_alt() - 4.0) < 0.6, 5, "holds altitude as mass drops")


def test_mission_protocol_clear_set_current_and_atomic_upload(sim_fleet, gcs_link):
    fleet = sim_fleet(1)
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    home = link.wait("HOME_POSITION", timeout=3)
    x, y = home.latitude, home.longitude
    wps = [(6, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, NAN, x + 1000 * k, y, 5.0) for k in range(3)]
    assert link.upload(wps).type == M.MAV_MISSION_ACCEPTED
    link.wait("MISSION_CURRENT", lambda m: m.total == 3)

    mark = link.mark()
    link.mav.mission_set_current_send(1, 1, 2)
    link.wait("MISSION_CURRENT", lambda m: m.seq == 2, since=mark)
    assert link.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 1).result == M.MAV_RESULT_ACCEPTED
    link.wait("MISSION_CURRENT", lambda m: m.seq == 1)
    assert link.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, 7).result == M.MAV_RESULT_DENIED

    # a rejected upload leaves the stored mission as it was
    bad = [*wps[:2], (6, 31337, 0, 0, 0, 0, x, y, 5.0)]
    assert link.upload(bad).type == M.MAV_MISSION_UNSUPPORTED
    # an abandoned upload (count sent, no items) is dropped after its retries
    mark = link.mark()
    link.mav.mission_count_send(1, 1, 2, 0)
    link.wait_until(
        lambda: len(link.collect("MISSION_REQUEST_INT", mark)) >= 5, 5, "requests are repeated"
    )
    link.wait_until(lambda: fleet.snapshot(0)[0]["mission_count"] == 3, 1, "old mission kept")
    link.wait_until(lambda: fleet.call(lambda f: f.vehicles[0].upload is None), 5, "dropped")

    mark = link.mark()
    link.mav.mission_request_list_send(1, 1, 0)
    assert link.wait("MISSION_COUNT", since=mark).count == 3
    mark = link.mark()
    link.mav.mission_clear_all_send(1, 1, 0)
    assert link.wait("MISSION_ACK", since=mark).type == M.MAV_MISSION_ACCEPTED
    link.wait("MISSION_CURRENT", lambda m: m.total == 0 and m.mission_state == 1)
    # Mission mode needs a mission
    assert link.set_mode(4, 4).result == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_link_sticks_to_the_first_gcs_that_spoke(sim_fleet, gcs_link, free_udp_base):
    fleet = sim_fleet(1)
    first = gcs_link(fleet.endpoints[0].target[1])
    first.heartbeat()
    first.param_get("MAV_SYS_ID")  # first to speak: the vehicle adopts this address
    other = gcs_link(free_udp_base(1), heartbeat=False)
    mark = other.mark()
    # a valid request from a second GCS socket (pymavlink's udpin cannot send before it heard
    # from a peer, so the packet goes out through its socket directly)
    raw = other.mav.param_request_read_encode(1, 1, b"GF_ACTION", -1).pack(other.mav)
    first_mark = first.mark()
    other.conn.port.sendto(raw, fleet.endpoints[0].local)
    reply = first.wait(
        "PARAM_VALUE", lambda m: m.param_id == "GF_ACTION", since=first_mark, timeout=3
    )
    assert reply is not None, "the answer goes to the first peer, as PX4's does"
    first.wait("ATTITUDE", since=first.mark(), timeout=2)
    assert not other.collect("PARAM_VALUE", mark) and not other.collect("HEARTBEAT", mark)
    assert fleet.snapshot(0)[0]["peer"][1] == fleet.endpoints[0].target[1]


def test_px4_refuses_a_mistyped_param_and_stays_down_on_a_relative_takeoff(sim_fleet, gcs_link):
    """Two ways GCS code breaks on a real PX4: wrong PARAM_SET type, relative takeoff alt."""
    fleet = sim_fleet(1, speedup=2.0)
    link = gcs_link(fleet.endpoints[0].target[1])
    link.heartbeat()
    # An INT32 parameter sent as REAL32: PX4 writes nothing and sends no PARAM_VALUE.
    mark = link.mark()
    link.mav.param_set_send(1, 1, b"NAV_DLL_ACT", 2.0, M.MAV_PARAM_TYPE_REAL32)
    link.wait("STATUSTEXT", lambda m: "param types mismatch" in m.text, since=mark, timeout=3)
    assert not link.collect("PARAM_VALUE", mark)
    assert fleet.call(lambda f: f.vehicles[0].params["NAV_DLL_ACT"]) == 0
    # NAV_TAKEOFF with param7 10 m, meant relative but AMSL (home is 488 m): PX4 v1.16 accepts
    # it, keeps the vehicle at its current altitude (it has no minimum take-off altitude), so
    # it sits armed on the ground in Hold until the pre-flight auto-disarm.
    fleet.wait_ready()
    assert link.arm().result == 0
    mark = link.mark()
    nan = float("nan")
    ack = link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, 10.0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    link.wait("STATUSTEXT", lambda m: "Already higher than takeoff altitude" in m.text, since=mark)
    link.wait_until(lambda: fleet.snapshot(0)[0]["mode"] == "Hold", 3, "back in Hold")
    snap = fleet.snapshot(0)[0]
    assert snap["armed"] and snap["landed"] and link.rel_alt() < 0.7
    link.wait_until(lambda: not fleet.snapshot(0)[0]["armed"], 15, "auto-disarm (COM_DISARM_PRFLT)")
    assert fleet.snapshot(0)[0]["uptime"] > 10.0, "armed on the ground for COM_DISARM_PRFLT"


def test_no_tank_level_unless_asked_for_as_on_px4(sim_fleet, gcs_link):
    """PX4 sends no tank level: gcs.sim neither, unless ``report_tank`` (``--report-tank``);
    the pump's NAMED_VALUE_FLOAT goes out either way."""
    for report, want in ((False, set()), (True, {"TANK_L"})):
        fleet = sim_fleet(1, report_tank=report)
        link = gcs_link(fleet.endpoints[0].target[1])
        link.heartbeat()
        mark = link.mark()

        def pumps(mark: int = mark, link=link) -> int:
            return sum(m.name == "PUMP" for m in link.collect("NAMED_VALUE_FLOAT", mark))

        link.wait_until(lambda pumps=pumps: pumps() >= 3, 10, "three PUMP values (1 Hz)")
        names = {m.name for m in link.collect("NAMED_VALUE_FLOAT", mark)}
        assert names == {"PUMP"} | want, (report, names)
