"""One simulated PX4's MAVLink link: whom it talks to, what it accepts, how it sends.

Link. The vehicle sends to its default target (127.0.0.1:14540+i) until a valid MAVLink
packet arrives; from then on it sends to the first address:port that spoke to it, until
reboot (PX4's rule; ``sticky_peer=False`` follows the latest sender instead). Only a packet
that parses as MAVLink counts — garbage does not steal the link (a deliberate difference).
Each datagram is parsed on its own (nothing carries over between datagrams), bad packets are
counted in SYS_STATUS.errors_comm and dropped, messages addressed to another system or
component are ignored, a handler error is logged and dropped: no input changes the state
except a well-formed message meant for this vehicle.

Outgoing messages are built with pymavlink's encoders (``Autopilot.mav``) and framed by
:mod:`gcs.sim.wire`; injected link faults (:mod:`gcs.sim.faults`) drop datagrams both ways.
"""

from __future__ import annotations

import logging
from typing import Any

from gcs.sim import wire
from gcs.sim.px4 import COMPONENT_ID, MAV

log = logging.getLogger(__name__)


class LinkWriter:
    """File-like sink for pymavlink's ``MAVLink.send``."""

    def __init__(self, ap: Link) -> None:
        self.ap = ap

    def write(self, buf: bytes | bytearray) -> None:
        self.ap.transmit(bytes(buf))


class Link:
    """The link of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    def transmit(self, buf: bytes) -> None:
        """Called by pymavlink for each packed message."""
        now = self.phys.t
        if self.faults.link_down(now):
            self.tx_dropped += 1
            return
        loss = self.faults.loss_fraction(now)
        if loss > 0.0 and self.rng.random() < loss:
            self.tx_dropped += 1
            return
        self.tx_packets += 1
        self._send(buf, self.peer or self.default_target)

    def send(self, msg: Any) -> None:
        mav = self.mav
        try:
            buf = wire.pack(msg, mav.seq, self.sys_id, COMPONENT_ID)
        except Exception:  # an encoding error must never stop the vehicle
            log.exception("sim vehicle %d: could not send %s", self.sys_id, msg)
            return
        mav.seq = (mav.seq + 1) & 0xFF
        self.transmit(buf)

    def statustext(self, severity: int, text: str) -> None:
        self.log.append((self.phys.t, severity, text))
        if self.booted(self.phys.t):
            self.send(self.mav.statustext_encode(severity, text[:50].encode("ascii", "replace")))

    def ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def handle_datagram(self, data: bytes, addr: tuple[str, int], now: float) -> None:
        """One UDP datagram from ``addr``. Never raises."""
        if not self.booted(now) or self.faults.link_down(now):
            return
        loss = self.faults.loss_fraction(now)
        if loss > 0.0 and self.rng.random() < loss:
            return
        p = self.parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = MAV.HEADER_LEN_V1 + 2
        p.have_prefix_error = False
        try:
            msgs = p.parse_buffer(data) or []
        except Exception:
            self.rx_errors += 1
            return
        for m in msgs:
            try:
                if m.get_type() == "BAD_DATA":
                    self.rx_errors += 1
                    continue
                if m.get_srcSystem() == self.sys_id and m.get_srcComponent() == COMPONENT_ID:
                    continue  # our own echo
                if self.peer is None or not self.sticky_peer:
                    self.peer = (addr[0], int(addr[1]))
                self.rx_packets += 1
                self._dispatch(m, now)
            except Exception:
                self.rx_errors += 1
                log.exception("sim vehicle %d: error handling %s", self.sys_id, m)

    def _for_me(self, m: Any, field: str = "target_system", comp: str | None = None) -> bool:
        ts = getattr(m, field, 0)
        if ts not in (0, self.sys_id):
            return False
        if comp is not None:
            tc = getattr(m, comp, 0)
            if tc not in (0, COMPONENT_ID):
                return False
        return True
