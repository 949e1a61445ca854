"""gcs.sim's physics and failsafes in simulated time (``SimFleet.advance``, no sockets).

Commands still go in as MAVLink bytes (``handle_datagram``) and replies are captured, so the
protocol path is the same as on UDP; only the clock is the test's.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.sim import BootTiming, FaultSpec, FleetConfig, NoiseConfig, SimFleet, WindConfig

M = mavlink
NAN = float("nan")
ADDR = ("127.0.0.1", 1)


class Bench:
    """One unstarted fleet, a MAVLink encoder for the GCS side and a capture of the replies."""

    def __init__(self, **overrides: object) -> None:
        cfg = replace(
            FleetConfig(count=1, local_base_port=None, boot=BootTiming.fast()), **overrides
        )
        self.fleet = SimFleet(cfg)
        self.ap = self.fleet.vehicles[0]
        self.out: list[bytes] = []
        for ap in self.fleet.vehicles:
            ap._send = lambda buf, addr: self.out.append(buf)  # capture instead of UDP
        self.gcs = M.MAVLink(None, srcSystem=245, srcComponent=190)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.fleet.advance(0.5)

    def quiet(self) -> None:
        """Stop the periodic streams (faster; replies and STATUSTEXT still come)."""
        for ap in self.fleet.vehicles:
            ap.intervals = {k: None for k in ap.intervals}

    def feed(self, msg: object, vehicle: int = 0) -> None:
        ap = self.fleet.vehicles[vehicle]
        ap.handle_datagram(msg.pack(self.gcs), ADDR, self.fleet.now)

    def cmd(self, command: int, *p: float, vehicle: int = 0) -> int:
        pp = [float(x) for x in p] + [0.0] * (7 - len(p))
        start = len(self.out)
        self.feed(self.gcs.command_long_encode(vehicle + 1, 1, command, 0, *pp), vehicle)
        acks = [m for m in self.replies(start) if m.get_type() == "COMMAND_ACK"]
        assert acks, f"no ack for {command}"
        return acks[-1].result

    def param(self, name: str, value: float, int32: bool = False) -> None:
        import struct

        raw = struct.unpack("<f", struct.pack("<i", int(value)))[0] if int32 else float(value)
        ptype = M.MAV_PARAM_TYPE_INT32 if int32 else M.MAV_PARAM_TYPE_REAL32
        self.feed(self.gcs.param_set_encode(1, 1, name.encode(), raw, ptype))

    def replies(self, start: int = 0) -> list[object]:
        msgs = []
        for buf in self.out[start:]:
            msgs.extend(self.parser.parse_buffer(buf) or [])
        return msgs

    def texts(self, start: int = 0) -> list[str]:
        return [m.text for m in self.replies(start) if m.get_type() == "STATUSTEXT"]

    def run(self, seconds: float) -> None:
        self.fleet.advance(seconds)

    def snap(self) -> dict:
        return self.fleet.snapshot(0)[0]

    def run_until(self, fn, timeout: float, step: float = 0.1) -> float:
        t = 0.0
        while t < timeout:
            if fn():
                return t
            self.run(step)
            t += step
        raise AssertionError(f"condition not met within {timeout} s of simulated time")

    def hover(self, alt: float = 5.0, takeoff_speed: float = 3.0) -> None:
        self.param("MPC_TKO_SPEED", takeoff_speed)
        assert self.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert self.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, NAN, NAN, NAN, 488.0 + alt) == 0
        self.run_until(lambda: self.snap()["mode"] == "Hold" and not self.snap()["landed"], 20)
        self.run(3.0)


def test_takeoff_settles_below_target_like_px4():
    b = Bench()
    b.quiet()
    b.hover(10.0, takeoff_speed=1.5)  # PX4's default climb rate
    b.run(5.0)
    s = b.snap()
    assert s["mode"] == "Hold"
    assert 9.2 <= s["alt_rel"] <= 9.8, "px4-wire.md: a 10 m takeoff settles at 9.3-9.7 m"
    assert abs(s["enu_true"][2] - s["enu_est"][2]) < 0.8, "estimate error is the baro bias"


def _scripted_flight(seed: int) -> np.ndarray:
    b = Bench(seed=seed, wind=WindConfig(4.0, 30.0))
    b.quiet()
    b.hover(6.0)
    for _ in range(40):  # 2 s of offboard position setpoints at 20 Hz
        b.feed(
            b.gcs.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0b110111111000, 8, 3, -6, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        if _ == 1:
            assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        b.run(0.05)
    b.run(3.0)
    return b.fleet.phys.state.x.copy()


def test_seeded_runs_are_reproducible():
    a, b, c = _scripted_flight(3), _scripted_flight(3), _scripted_flight(4)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_mass_falls_as_the_tank_drains_and_altitude_is_held():
    b = Bench(noise=NoiseConfig.none())
    b.quiet()
    b.hover(5.0)
    b.param("SPR_FLOW_MAX", 60.0)  # 1 L/s
    m0, t0 = b.snap()["mass_kg"], float(b.fleet.phys.thrust_norm[0])
    start = len(b.out)
    assert b.cmd(M.MAV_CMD_DO_SET_ACTUATOR, 0.5, NAN, NAN, NAN, NAN, NAN, 0) == 0
    b.run(4.0)
    assert b.snap()["tank_l"] == pytest.approx(10.0 - 2.0, abs=0.1), "0.5 × 1 L/s for 4 s"
    alts = []
    for _ in range(70):
        b.run(0.25)
        alts.append(b.snap()["enu_true"][2])
    s = b.snap()
    assert s["tank_l"] == 0.0 and s["mass_kg"] == pytest.approx(m0 - 10.0)
    assert max(abs(a - 5.0) for a in alts) < 0.5, "hover holds through the mass change"
    thrust_drop = (t0 - float(b.fleet.phys.thrust_norm[0])) * b.fleet.config.vehicle.max_thrust
    assert thrust_drop == pytest.approx(10.0 * 9.80665, rel=0.1)
    assert "Spray tank empty" in b.texts(start)


def test_hover_in_wind_leans_into_it_and_holds_position():
    b = Bench(noise=NoiseConfig.none(), wind=WindConfig(6.0, 0.0, turbulence=0.0))
    b.quiet()
    b.hover(5.0)
    b.run(8.0)
    p0 = np.array(b.snap()["enu_true"])
    b.run(3.0)
    p1 = np.array(b.snap()["enu_true"])
    assert np.linalg.norm(p1 - p0) < 0.3, "station keeping against a steady wind"
    thrust_axis = b.fleet.phys.rot[0][:, 2]
    assert thrust_axis[1] > 0.02, "a north wind is resisted by tilting the thrust north"


def test_motor_failure_brings_the_vehicle_down():
    b = Bench()
    b.quiet()
    b.hover(8.0)
    start = len(b.out)
    b.fleet.inject(FaultSpec("motor_failure", vehicle=0, value=2))
    b.run_until(lambda: not b.snap()["armed"], 15)
    s = b.snap()
    assert s["enu_true"][2] == pytest.approx(0.0, abs=0.05)
    assert s["crashed"] or s["landed"]
    assert any("Crash" in t or "Disarmed" in t for t in b.texts(start))
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED


def test_gps_loss_in_flight_descends_and_lands():
    b = Bench()
    b.hover(6.0)
    start = len(b.out)
    b.fleet.inject(FaultSpec("gps_loss", vehicle=0))
    b.run_until(lambda: b.snap()["mode"] == "Descend", 3)
    b.run_until(lambda: not b.snap()["armed"], 25)
    texts = b.texts(start)
    assert "GPS fix lost" in texts and any("no global position" in t for t in texts)
    late = [m.get_type() for m in b.replies(len(b.out) - 200)]
    assert "GLOBAL_POSITION_INT" not in late and "GPS_RAW_INT" in late
    gps = [m for m in b.replies(len(b.out) - 200) if m.get_type() == "GPS_RAW_INT"]
    assert gps[-1].fix_type == M.GPS_FIX_TYPE_NO_FIX
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("no GPS fix" in t for t in b.texts(start))


@pytest.mark.parametrize(("level", "expect_mode"), [(0.12, "Hold"), (0.06, "Return")])
def test_low_battery_fault_and_the_battery_failsafe(level, expect_mode):
    b = Bench()
    b.quiet()
    b.hover(4.0)
    b.param("COM_LOW_BAT_ACT", 3, int32=True)  # Return at critical
    b.param("COM_FAIL_ACT_T", 1.0)
    start = len(b.out)
    b.fleet.inject(FaultSpec("low_battery", vehicle=0, value=level))
    b.run(3.0)
    assert b.snap()["battery"] == pytest.approx(level, abs=0.01)
    assert b.snap()["mode"] == expect_mode
    texts = b.texts(start)
    assert any("battery level" in t for t in texts)


def test_link_drop_silences_both_directions_for_its_duration():
    b = Bench()
    b.run(0.5)
    b.fleet.inject("link_drop:vehicle=0,duration=2")
    n0 = len(b.out)
    b.run(1.9)
    assert len(b.out) == n0, "nothing sent while the link is down"
    b.feed(b.gcs.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
    assert len(b.out) == n0, "nothing received either"
    b.run(0.3)
    assert len(b.out) > n0 + 50, "telemetry resumes"


def test_empty_tank_fault_and_refill():
    b = Bench()
    b.quiet()
    start = len(b.out)
    b.fleet.inject("empty_tank:vehicle=0")
    b.run(0.1)
    assert b.snap()["tank_l"] == 0.0 and "Spray tank empty" in b.texts(start)
    b.fleet.refill(0)
    assert b.snap()["tank_l"] == pytest.approx(10.0)


def test_light_physics_mode_flies_offboard():
    b = Bench(physics="light", physics_rate_hz=50.0, telemetry="light", noise=NoiseConfig.none())
    b.hover(5.0)
    assert 4.0 < b.snap()["alt_rel"] < 5.5
    for k in range(200):
        b.feed(
            b.gcs.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0b110111111000, 10, -5, -5, 0, 0, 0, 0, 0, 0, 0, 0
            )
        )
        if k == 1:
            assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6) == 0
        b.run(0.05)
    e, n, u = b.snap()["enu_est"]
    assert math.dist((n, e, -u), (10, -5, -5)) < 0.3


def test_packet_loss_drops_the_given_share_both_ways():
    b = Bench()
    b.fleet.inject("packet_loss:vehicle=0,value=40")
    ap = b.ap
    sent0, dropped0 = ap.tx_packets, ap.tx_dropped
    b.run(3.0)
    sent, dropped = ap.tx_packets - sent0, ap.tx_dropped - dropped0
    assert dropped / (sent + dropped) == pytest.approx(0.4, abs=0.05)
    answered = 0
    for _ in range(200):
        start = len(b.out)
        b.feed(b.gcs.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0))
        answered += any(m.get_type() == "COMMAND_ACK" for m in b.replies(start))
    assert 0.25 < answered / 200 < 0.5, "in × out: (1 − 0.4)² of the commands get an ack"


def test_armed_without_takeoff_disarms_after_com_disarm_prflt():
    b = Bench()
    b.quiet()
    start = len(b.out)
    assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
    b.run(9.5)
    assert b.snap()["armed"], "not before COM_DISARM_PRFLT (10 s)"
    b.run(1.0)
    assert not b.snap()["armed"]
    assert "Disarmed by auto preflight disarming" in b.texts(start)


def test_offboard_position_stream_arms_climbs_and_holds():
    """px4-wire.md: at 20 Hz position setpoints it armed, climbed and held."""
    b = Bench()
    b.quiet()
    for k in range(200):
        b.feed(b.gcs.set_position_target_local_ned_encode(0, 1, 1, 1, 0b110111111000, 0, 0, -4,
                                                          0, 0, 0, 0, 0, 0, 0, 0))  # fmt: skip
        if k == 2:
            assert b.cmd(M.MAV_CMD_DO_SET_MODE, 1, 6) == 0
            assert b.cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        b.run(0.05)
    s = b.snap()
    assert s["mode"] == "Offboard" and s["armed"] and not s["landed"]
    assert s["enu_est"][2] == pytest.approx(4.0, abs=0.3)


def test_reported_altitude_wanders_at_rest_like_px4():
    b = Bench()
    b.quiet()
    alts = []
    for _ in range(150):
        b.run(0.2)
        alts.append(b.snap()["alt_rel"])
    assert max(alts) - min(alts) > 0.1, "the baro/EKF estimate is not frozen"
    assert max(abs(a) for a in alts) < 1.0, "px4-wire.md: about ±0.5 m at rest"
    assert b.snap()["enu_true"][2] == 0.0, "the vehicle itself stays on the ground"
