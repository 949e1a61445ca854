"""Garbage, truncated, corrupted and foreign-system packets: the vehicle flies on and answers."""

from __future__ import annotations

import random
import socket
import struct

from pymavlink.dialects.v20 import common as mavlink

M = mavlink


def _valid_frames(src_sys: int) -> list[bytes]:
    """Well-formed MAVLink 2 packets from another GCS, addressed to other systems (sys 77)."""
    mav = M.MAVLink(None, srcSystem=src_sys, srcComponent=190)
    msgs = [
        mav.command_long_encode(77, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
        mav.command_long_encode(77, 0, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0),
        mav.set_mode_encode(77, 1, 6 << 16),
        mav.param_set_encode(77, 1, b"NAV_DLL_ACT", 3.0, M.MAV_PARAM_TYPE_REAL32),
        mav.mission_clear_all_encode(77, 1, 0),
        mav.mission_count_encode(77, 1, 3, 0),
        mav.set_position_target_local_ned_encode(
            0, 77, 1, 1, 0, 50, 50, -50, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        mav.set_attitude_target_encode(0, 77, 1, 0, [0.7, 0.7, 0, 0], 0, 0, 0, 0.0),
        mav.manual_control_encode(77, 1000, 1000, 1000, 1000, 0),
        mav.command_long_encode(1, 99, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0),
    ]
    return [m.pack(mav) for m in msgs]


def test_fuzzed_input_never_disturbs_a_flying_vehicle(flying):
    fleet, link = flying(5.0)
    ep = fleet.endpoints[0]
    rng = random.Random(20261213)
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        before = fleet.snapshot(0)[0]
        valid = _valid_frames(src_sys=250)
        own = M.MAVLink(None, srcSystem=245, srcComponent=190)
        good_cmd = own.command_long_encode(1, 1, M.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(
            own
        )
        for k in range(3000):
            kind = k % 6
            if kind == 0:  # random bytes
                data = rng.randbytes(rng.randint(1, 300))
            elif kind == 1:  # random bytes after a MAVLink 2 magic, random length field
                data = bytes([0xFD, rng.randint(0, 255)]) + rng.randbytes(rng.randint(0, 280))
            elif kind == 2:  # truncated valid packets (ours and others')
                frame = rng.choice([*valid, good_cmd])
                data = frame[: rng.randint(1, len(frame) - 1)]
            elif kind == 3:  # one bit flipped: CRC fails
                frame = bytearray(rng.choice([*valid, good_cmd]))
                i = rng.randrange(len(frame))
                frame[i] ^= 1 << rng.randrange(8)
                data = bytes(frame)
            elif kind == 4:  # valid, but for another system / component
                data = rng.choice(valid)
            else:  # bad incompat flags / MAVLink 1 garbage / signed flag without signature
                frame = bytearray(rng.choice(valid))
                frame[2] = rng.choice([0x02, 0x04, 0x80, 0x01])
                data = bytes(frame) if rng.random() < 0.7 else b"\xfe" + rng.randbytes(20)
            fuzz.sendto(data, ep.local)
        # and a few datagrams concatenating garbage with a valid foreign packet
        for _ in range(200):
            fuzz.sendto(rng.randbytes(7) + rng.choice(valid) + rng.randbytes(3), ep.local)

        link.wait("HEARTBEAT", since=link.mark(), timeout=3)
        after = fleet.snapshot(0)[0]
        assert after["mode"] == "Hold" and after["armed"] and not after["landed"]
        assert abs(after["alt_rel"] - before["alt_rel"]) < 1.0
        # Most of the 3000 datagrams: the kernel may drop some while the sim thread is starved
        # on a loaded machine (its receive buffer is capped by rmem_max).
        assert after["rx_errors"] > 100, "garbage was seen and counted"
        assert after["peer"] == before["peer"], "the link still points at the real GCS"
        assert after["mission_count"] == 0
        assert fleet.call(lambda f: f.vehicles[0].params["NAV_DLL_ACT"]) == 0
        assert fleet.error is None and fleet.running
        # still answering
        assert link.command(31999).result == M.MAV_RESULT_UNSUPPORTED
        assert link.param_get("MAV_SYS_ID").param_type == M.MAV_PARAM_TYPE_INT32
        ss = link.wait("SYS_STATUS", since=link.mark())
        assert ss.errors_comm > 0 and ss.drop_rate_comm > 0
        # a well-formed message for this vehicle from the fuzzing socket does count
        fuzz.sendto(good_cmd, ep.local)
        link.wait_until(lambda: fleet.snapshot(0)[0]["mode"] == "Land", 3, "land commanded")
    finally:
        fuzz.close()


def test_fuzzed_input_on_the_ground_before_any_gcs(sim_fleet):
    """Garbage before any GCS spoke: the vehicle does not adopt the fuzzer as its peer."""
    fleet = sim_fleet(1)
    ep = fleet.endpoints[0]
    rng = random.Random(7)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(500):
            s.sendto(
                rng.randbytes(rng.randint(1, 64)) + struct.pack("<H", rng.randint(0, 65535)),
                ep.local,
            )
        fleet.wait_ready(5)
        snap = fleet.snapshot(0)[0]
        assert snap["peer"] is None
        assert not snap["armed"] and snap["mode"] == "Hold"
    finally:
        s.close()
