"""Autopilot behaviour (modes, parameter encoding), telemetry tracker, tlog round trip."""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mav

from gcs.geo import LocalFrame
from gcs.vehicle.autopilot import PX4, ArduPilot, FailsafeChoice, Mode, behaviour_for
from gcs.vehicle.telemetry import TelemetryTracker
from gcs.vehicle.tlog import TlogWriter


def test_px4_modes_round_trip_and_match_the_wire() -> None:
    px4 = PX4()
    assert px4.decode_mode(0x03040000, 29) == Mode.HOLD  # px4-wire.md: idle = AUTO/LOITER
    assert px4.decode_mode(6 << 16, 29) == Mode.OFFBOARD
    for m in (Mode.HOLD, Mode.OFFBOARD, Mode.RTL, Mode.LAND, Mode.TAKEOFF, Mode.MISSION):
        c = px4.mode_command(m)
        custom = int(c.p2) << 16 | int(c.p3) << 24
        assert c.p1 == 1 and px4.decode_mode(custom, 29) == m
    assert px4.decode_mode(4 << 16 | 9 << 24, 29) == Mode.UNKNOWN


def test_px4_int_params_are_bytewise_ardupilot_plain() -> None:
    px4, ap = PX4(), ArduPilot()
    raw = px4.encode_param(1, mav.MAV_PARAM_TYPE_INT32)
    assert raw == struct.unpack("<f", struct.pack("<i", 1))[0]  # 1.4e-45, as PX4 sends it
    assert px4.decode_param(raw, mav.MAV_PARAM_TYPE_INT32) == 1
    assert px4.encode_param(2.5, mav.MAV_PARAM_TYPE_REAL32) == 2.5
    assert ap.encode_param(3, mav.MAV_PARAM_TYPE_INT32) == 3.0


def test_brand_specific_commands_behind_one_interface() -> None:
    assert isinstance(behaviour_for(mav.MAV_AUTOPILOT_PX4), PX4)
    assert isinstance(behaviour_for(mav.MAV_AUTOPILOT_ARDUPILOTMEGA), ArduPilot)
    assert PX4().takeoff_param7(5.0, 488.0) == 493.0  # AMSL
    assert ArduPilot().takeoff_param7(5.0, 488.0) == 5.0  # relative
    assert PX4().pump_command(1.0)[0] == mav.MAV_CMD_DO_SET_ACTUATOR
    # ArduPilot's sprayer: DO_SPRAYER on/off, the flow scaled by its own SPRAY_PUMP_RATE
    assert ArduPilot().pump_command(0.6) == (216, [1.0] + [0.0] * 6)  # DO_SPRAYER
    assert ArduPilot().pump_command(0.0)[1][0] == 0.0
    assert ArduPilot().sprayer_params(13.6, 9.1, 1.0) == {
        "SPRAY_ENABLE": 1.0, "SPRAY_PUMP_RATE": 13.6, "SPRAY_PUMP_MIN": 9.1,
        "SPRAY_SPEED_MIN": 100.0,
    }  # fmt: skip
    assert PX4().sprayer_params(13.6, 9.1, 1.0) == {}  # no sprayer library: the GCS scales
    assert ArduPilot().mode_command(Mode.RTL).p2 == 6
    fs = FailsafeChoice(gcs_loss_action="land", rtl_alt=7.0)
    assert PX4().failsafe_params(fs)["NAV_DLL_ACT"] == 3
    assert ArduPilot().failsafe_params(fs)["RTL_ALT"] == 700.0


def test_tracker_enu_about_the_mission_origin_and_bounded_history() -> None:
    frame = LocalFrame(8.5456, 47.3977)
    tr = TelemetryTracker(frame=frame, history_len=5, history_dt=0.0)
    lon, lat = frame.to_lonlat(12.0, -3.0)
    for k in range(10):
        tr.update(now=float(k), lat=float(lat), lon=float(lon), alt_rel=4.0)
    s = tr.snapshot()
    assert s.enu == pytest.approx((12.0, -3.0, 4.0), abs=1e-6)
    hist = tr.history_states()
    assert len(hist) == 5 and hist[-1].enu == pytest.approx(s.enu)
    assert s.silent_for(12.0) == pytest.approx(3.0)


def test_track_keeps_every_position_report_with_what_came_with_it() -> None:
    """The as-applied map's input: each position report at its arrival time, with the
    velocity, reported pump and airborne state of that moment; taking it empties the ring,
    which is bounded; other messages add nothing."""
    frame = LocalFrame(8.5456, 47.3977)
    tr = TelemetryTracker(frame=frame, history_dt=1.0, track_len=50)
    tr.update(now=0.0, armed=True)
    for k in range(40):  # a 50 Hz position stream, far faster than the history's 1 Hz
        lon, lat = frame.to_lonlat(0.08 * k, 1.0)
        pump = 0.6 if k >= 20 else 0.0
        tr.update(now=0.02 * k, pump=pump)  # a pump report between positions
        tr.update(now=0.02 * k + 0.01, lat=float(lat), lon=float(lon), alt_rel=3.0,
                  velocity_enu=(4.0, 3.0, 0.0))  # fmt: skip
    b = tr.take_track()
    assert b.size == 40 and len(tr.history) < 5
    np.testing.assert_allclose(b.t, 0.02 * np.arange(40) + 0.01)
    np.testing.assert_allclose(b.xy[:, 0], 0.08 * np.arange(40), atol=1e-6)
    np.testing.assert_allclose(b.xy[:, 1], 1.0, atol=1e-6)
    assert (b.speed == 5.0).all() and (b.alt_rel == 3.0).all() and b.airborne.all()
    assert (b.pump[:20] == 0.0).all() and (b.pump[20:] == 0.6).all()
    assert tr.take_track().size == 0  # taken
    for k in range(80):
        tr.update(now=1.0 + k, lat=47.3977, lon=8.5456)
    b = tr.take_track()
    assert b.size == 50 and b.t[0] == 31.0  # bounded: the newest kept
    bare = TelemetryTracker()
    bare.update(now=0.0, lat=47.3977, lon=8.5456)
    b = bare.take_track()
    assert b.size == 1 and np.isnan(b.xy).all()  # no frame: no ENU, and no error


def test_link_quality_from_heartbeats() -> None:
    tr = TelemetryTracker()
    for k in range(5):
        tr.heartbeat(now=float(k))
    assert tr.snapshot().link_quality == 1.0 and tr.snapshot().heartbeats == 5
    tr.heartbeat(now=20.0)
    assert tr.snapshot().link_quality == pytest.approx(0.2)


def test_tlog_reads_back_with_pymavlink(tmp_path: Path) -> None:
    enc = mav.MAVLink(None, srcSystem=7, srcComponent=1)
    w = TlogWriter(tmp_path / "x.tlog")
    msgs = [enc.heartbeat_encode(2, 12, 29, 0, 3), enc.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0)]
    for m in msgs:
        w.write(bytes(m.pack(enc)), t=1000.0)
    w.close()
    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    got = [log.recv_match(), log.recv_match()]
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE"]
    assert got[1].roll == pytest.approx(0.1) and math.isclose(got[0]._timestamp, 1000.0)


def test_px4_global_setpoints_carry_their_altitude_above_sea_level() -> None:
    """PX4 v1.16 converts a relative-altitude setpoint with the home–origin offset's sign
    wrong (it held 7.4 m for 10 m in SITL): to PX4 the link sends MAV_FRAME_GLOBAL_INT at
    home's AMSL altitude plus the height; without a home, or to ArduPilot, relative."""
    from types import SimpleNamespace

    from gcs.vehicle.link import PositionSetpoint
    from gcs.vehicle.mavlink_link import MavlinkLink

    sent: list[tuple] = []
    link = MavlinkLink("udpout:127.0.0.1:9")
    link._conn = SimpleNamespace(mav=SimpleNamespace(
        set_position_target_global_int_send=lambda *a: sent.append(a)))  # fmt: skip
    sp = PositionSetpoint(47.39, 8.54, 3.0)
    link.send_setpoint(sp)  # no home yet: relative
    link.tracker.update(home=(47.39, 8.54, 488.25))
    link.send_setpoint(sp)
    link.behaviour = ArduPilot()
    link.send_setpoint(sp)
    frames = [(a[3], a[7]) for a in sent]
    assert frames == [
        (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3.0),
        (mav.MAV_FRAME_GLOBAL_INT, 491.25),
        (mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 3.0),
    ]
