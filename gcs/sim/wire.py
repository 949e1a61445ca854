"""MAVLink 2 framing for the simulator's hot path: the same bytes as pymavlink, ~4× cheaper.

pymavlink's ``MAVLink.send`` builds header objects and byte arrays per message; at PX4's
stream rates (≈ 330 messages/s per vehicle) that dominates the simulator's CPU. This packs a
pymavlink message object into an unsigned MAVLink 2 frame directly from its class metadata
(field order, struct, CRC extra), trimming trailing zero bytes of the payload as MAVLink 2
requires. ``tests/sitl/test_sim_wire.py`` checks it byte-for-byte against pymavlink.
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.generator.mavcrc import x25crc

try:
    from fastcrc import crc16 as _crc16

    def _crc(buf: bytes, extra: int) -> int:
        return _crc16.mcrf4xx(bytes((extra,)), _crc16.mcrf4xx(buf, 0xFFFF))

except ImportError:  # pragma: no cover - fastcrc is a pymavlink extra

    def _crc(buf: bytes, extra: int) -> int:
        c = x25crc(buf)
        c.accumulate(bytes((extra,)))
        return c.crc


_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_INFO: dict[type, tuple[tuple[str, ...], tuple[bool, ...], struct.Struct, int, int]] = {}


def _info(cls: type) -> tuple[tuple[str, ...], tuple[bool, ...], struct.Struct, int, int]:
    info = _INFO.get(cls)
    if info is None:
        names = tuple(cls.ordered_fieldnames)
        types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
        lengths = cls.array_lengths
        expand = tuple(
            bool(n) and types[name] != "char" for name, n in zip(names, lengths, strict=True)
        )
        # char arrays are kept as str on the object and as bytes in ``_<name>_raw``
        names = tuple(f"_{n}_raw" if types[n] == "char" else n for n in names)
        info = (names, expand, cls.unpacker, int(cls.crc_extra), int(cls.id))
        _INFO[cls] = info
    return info


def pack(msg: Any, seq: int, sys_id: int, comp_id: int) -> bytes:
    """An unsigned MAVLink 2 frame for ``msg`` (a pymavlink message object)."""
    names, expand, st, crc_extra, mid = _info(type(msg))
    vals: list[Any] = []
    for name, ex in zip(names, expand, strict=True):
        v = getattr(msg, name)
        if ex:
            vals.extend(v)
        else:
            vals.append(v)
    payload = st.pack(*vals).rstrip(b"\x00") or b"\x00"
    frame = _HEADER.pack(253, len(payload), 0, 0, seq, sys_id, comp_id, mid & 0xFFFF, mid >> 16)
    frame += payload
    return frame + _CRC.pack(_crc(frame[1:], crc_extra))
