"""gcs.sim's pure pieces: framing, parameter encoding, modes, faults, mission validation."""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs.control.model import VehicleParams
from gcs.sim import FaultKind, FaultSpec, wire
from gcs.sim.mission import FENCE, MISSION, MissionItem, validate
from gcs.sim.params import INT32, REAL32, ParamStore, decode_value, encode_value, param_table
from gcs.sim.px4 import NavState, base_mode_of, custom_mode_of, decode_custom_mode, state_of_mode

M = mavlink


def _random_args(cls: type, rng: random.Random) -> list[object]:
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args: list[object] = []
    for name in cls.fieldnames:
        t, n = types[name], lengths[name]

        def one(t: str = t) -> object:
            if t in ("float", "double"):
                return rng.uniform(-1e3, 1e3)
            bits = int("".join(c for c in t if c.isdigit()))
            if t.startswith("u"):
                return rng.randrange(0, 2**bits)
            return rng.randrange(-(2 ** (bits - 1)), 2 ** (bits - 1))

        if t == "char":
            args.append(bytes(rng.choice(b"ABCXYZ_") for _ in range(rng.randint(1, max(n, 1)))))
        elif n:
            args.append([one() for _ in range(n)])
        else:
            args.append(one())
    return args


def test_fast_framing_is_byte_identical_to_pymavlink():
    rng = random.Random(5)
    mav = M.MAVLink(None, srcSystem=7, srcComponent=1)
    checked = 0
    for name in dir(M):
        cls = getattr(M, name)
        if not (
            isinstance(cls, type) and name.startswith("MAVLink_") and name.endswith("_message")
        ):
            continue
        if cls is M.MAVLink_message or not hasattr(cls, "unpacker"):
            continue
        for _ in range(3):
            msg = cls(*_random_args(cls, rng))
            mav.seq = rng.randrange(256)
            assert wire.pack(msg, mav.seq, 7, 1) == msg.pack(mav), name
            checked += 1
    assert checked > 500
    # and what it packs parses back
    mav.seq = 3
    frame = wire.pack(mav.statustext_encode(2, b"Arming denied: no GPS fix"), 3, 7, 1)
    got = M.MAVLink(None).parse_buffer(frame)
    assert got is not None and got[0].text == "Arming denied: no GPS fix"


def test_int_params_are_bytewise_in_the_float_field():
    assert struct.unpack("<I", struct.pack("<f", encode_value(1, INT32)))[0] == 1
    assert encode_value(1, INT32) == pytest.approx(1.4e-45, rel=0.01)
    assert encode_value(2.5, REAL32) == 2.5
    for v in (0, 1, 2, 255, 14540, -1, 2**31 - 1):
        assert decode_value(encode_value(v, INT32), INT32, INT32) == v
    assert decode_value(3.0, REAL32, INT32) is None, "PX4: param types mismatch, not written"
    assert decode_value(encode_value(3, INT32), INT32, REAL32) is None
    assert decode_value(float("nan"), REAL32, REAL32) is None
    store = ParamStore(param_table(VehicleParams(), sys_id=4))
    names = [d.name for d in store]
    assert names == sorted(names), "PX4 sends them sorted by name"
    assert all(len(n) <= 16 for n in names)
    pid, val, ptype, count, _index = store.wire("MAV_SYS_ID")
    assert (pid, ptype, count) == (b"MAV_SYS_ID", INT32, len(store))
    assert struct.unpack("<i", struct.pack("<f", val))[0] == 4
    assert store["SPR_TANK_CAP"] == VehicleParams().tank_capacity_l
    assert store["COM_OF_LOSS_T"] == 1.0 and store["GF_ACTION"] == 2 and store["NAV_DLL_ACT"] == 0


def test_px4_custom_modes():
    assert custom_mode_of(NavState.AUTO_LOITER) == 0x03040000
    assert custom_mode_of(NavState.OFFBOARD) == 6 << 16
    assert decode_custom_mode(custom_mode_of(NavState.AUTO_MISSION)) == (4, 4)
    assert state_of_mode(4, 0) == NavState.AUTO_MISSION, "AUTO without sub-mode is Mission"
    assert state_of_mode(4, 1) is None, "AUTO.READY is not a mode one switches to"
    assert state_of_mode(3, 0) == NavState.POSCTL
    assert base_mode_of(NavState.AUTO_LOITER, armed=False) == 29
    assert base_mode_of(NavState.AUTO_LOITER, armed=True) == 29 + 128


def test_fault_specs_parse_and_validate():
    f = FaultSpec.parse("packet_loss:vehicle=1,at=2.5,duration=10,value=30")
    assert (f.kind, f.vehicle, f.at, f.duration, f.value) == (FaultKind.PACKET_LOSS, 1, 2.5, 10, 30)
    assert FaultSpec.parse(f.to_text()) == f
    assert FaultSpec.parse("empty_tank").vehicle is None
    assert FaultSpec.parse("low_battery").effective_value == 0.12
    with pytest.raises(ValueError, match="unknown fault kind"):
        FaultSpec.parse("comet_strike")
    with pytest.raises(ValueError, match="percentage"):
        FaultSpec.parse("packet_loss:value=150")
    with pytest.raises(ValueError, match="motor"):
        FaultSpec.parse("motor_failure:value=5")
    with pytest.raises(ValueError, match="unknown fault option"):
        FaultSpec.parse("gps_loss:soon=1")


def _item(
    cmd: int, frame: int = 6, p1: float = 0.0, x: int = 473977420, y: int = 85455940, z: float = 5.0
) -> MissionItem:
    return MissionItem(0, frame, cmd, 0, 1, p1, 0.0, 0.0, math.nan, x, y, z)


def test_mission_validation():
    wp = _item(M.MAV_CMD_NAV_WAYPOINT)
    assert validate([wp, _item(M.MAV_CMD_DO_SET_ACTUATOR, frame=2)], MISSION) == 0
    assert validate([_item(31000)], MISSION) == M.MAV_MISSION_UNSUPPORTED
    assert validate([_item(M.MAV_CMD_NAV_WAYPOINT, frame=1)], MISSION) == (
        M.MAV_MISSION_UNSUPPORTED_FRAME
    )
    assert validate([_item(M.MAV_CMD_NAV_WAYPOINT, x=int(95e7))], MISSION) == (
        M.MAV_MISSION_INVALID_PARAM5_X
    )
    vtx = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    assert validate([_item(vtx, frame=0, p1=3)] * 3, FENCE) == 0
    assert validate([_item(vtx, frame=0, p1=3)] * 2, FENCE) == M.MAV_MISSION_INVALID
    assert validate([_item(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, frame=0, p1=0)], FENCE) == (
        M.MAV_MISSION_INVALID
    )
    assert validate([wp], FENCE) == M.MAV_MISSION_UNSUPPORTED
