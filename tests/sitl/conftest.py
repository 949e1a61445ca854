"""Fixtures for flying :mod:`gcs.sim` vehicles over real MAVLink on the loopback interface.

- ``free_udp_base(n)``: a base port with n consecutive free UDP ports on 127.0.0.1, so that
  tests never collide with a simulator or GCS someone else runs on 14540+.
- ``sim_fleet(**overrides)``: a started :class:`SimFleet` (ephemeral local ports, free target
  ports, fast boot unless asked otherwise); stopped at teardown.
- ``gcs_link(port)``: a pymavlink GCS on ``udpin:127.0.0.1:port`` with a background reader
  (latest message per type, a bounded history, waits with timeouts) and a 1 Hz GCS heartbeat
  that a test can pause; closed at teardown.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # the GCS side speaks MAVLink 2, as MAVSDK and QGC do

import contextlib
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import replace
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs.sim import BootTiming, FleetConfig, SimFleet
from gcs.sim.ports import find_free_base

GCS_SYS, GCS_COMP = 245, 190


@pytest.fixture
def free_udp_base() -> Callable[[int], int]:
    return find_free_base


class GcsLink:
    """A pymavlink ground station for one vehicle, with a background reader thread."""

    def __init__(self, port: int, heartbeat: bool = True) -> None:
        self.port = port
        self.conn = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            source_system=GCS_SYS,
            source_component=GCS_COMP,
            dialect="common",
        )
        self.mav: mavlink.MAVLink = self.conn.mav
        self.lock = threading.Condition()
        self.latest: dict[str, Any] = {}
        self.history: deque[tuple[int, float, Any]] = deque(maxlen=20000)
        self.counts: dict[str, int] = {}
        self.n = 0
        self._stop = threading.Event()
        self._hb = threading.Event()
        self.last_beat = time.monotonic()  # when the last GCS heartbeat went out
        if heartbeat:
            self._hb.set()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._beater = threading.Thread(target=self._beat, daemon=True)
        self._reader.start()
        self._beater.start()
        self.target = 1

    # -- threads ----------------------------------------------------------------------------

    def _read(self) -> None:
        while not self._stop.is_set():
            try:
                m = self.conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if m is None:
                continue
            t = m.get_type()
            with self.lock:
                self.n += 1
                self.latest[t] = m
                self.counts[t] = self.counts.get(t, 0) + 1
                self.history.append((self.n, time.monotonic(), m))
                self.lock.notify_all()

    def _beat(self) -> None:
        while not self._stop.wait(0.5):
            if self._hb.is_set():
                with contextlib.suppress(OSError):
                    self.mav.heartbeat_send(
                        mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                    )
                    self.last_beat = time.monotonic()

    def pause_heartbeat(self) -> None:
        self._hb.clear()

    def resume_heartbeat(self) -> None:
        self._hb.set()

    def close(self) -> None:
        self._stop.set()
        self._reader.join(2)
        self._beater.join(2)
        self.conn.close()

    # -- waiting ----------------------------------------------------------------------------

    def mark(self) -> int:
        with self.lock:
            return self.n

    def wait(
        self,
        mtype: str,
        cond: Callable[[Any], bool] | None = None,
        timeout: float = 10.0,
        since: int | None = None,
    ) -> Any:
        """The first message of ``mtype`` (after mark ``since``) satisfying ``cond``."""
        deadline = time.monotonic() + timeout
        start = self.mark() if since is None else since
        seen = start
        with self.lock:
            while True:
                for n, _, m in self.history:
                    if n <= seen:
                        continue
                    if m.get_type() == mtype and (cond is None or cond(m)):
                        return m
                if self.history:
                    seen = self.history[-1][0]
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"no {mtype} matching within {timeout} s")
                self.lock.wait(min(left, 0.2))

    def wait_until(self, fn: Callable[[], bool], timeout: float = 10.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if fn():
                return
            time.sleep(0.02)
        raise TimeoutError(f"condition not met within {timeout} s: {what}")

    def collect(self, mtype: str, since: int) -> list[Any]:
        with self.lock:
            return [m for n, _, m in self.history if n > since and m.get_type() == mtype]

    def texts(self, since: int = 0) -> list[str]:
        return [m.text for m in self.collect("STATUSTEXT", since)]

    # -- convenience ------------------------------------------------------------------------

    def heartbeat(self, timeout: float = 10.0) -> Any:
        return self.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1, timeout=timeout)

    def command(
        self, cmd: int, *params: float, timeout: float = 3.0, target: int | None = None
    ) -> Any:
        """COMMAND_LONG with retries (as a GCS does); returns the COMMAND_ACK."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        tgt = self.target if target is None else target
        for confirmation in range(3):
            mark = self.mark()
            self.mav.command_long_send(tgt, 1, cmd, confirmation, *p)
            try:
                return self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, since=mark)
            except TimeoutError:
                continue
        raise TimeoutError(f"no COMMAND_ACK for {cmd}")

    def command_int(self, cmd: int, frame: int, p: list[float], x: int, y: int, z: float) -> Any:
        mark = self.mark()
        pp = [float(v) for v in p] + [0.0] * (4 - len(p))
        self.mav.command_int_send(self.target, 1, frame, cmd, 0, 0, *pp, x, y, z)
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, 3.0, since=mark)

    def set_mode(self, main: int, sub: int = 0) -> Any:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def mode(self) -> tuple[int, int]:
        hb = self.latest.get("HEARTBEAT")
        if hb is None:
            return (0, 0)
        return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF

    def wait_mode(self, main: int, sub: int = 0, timeout: float = 10.0) -> Any:
        want = (main << 16) | (sub << 24)
        return self.wait("HEARTBEAT", lambda m: m.custom_mode == want, timeout=timeout)

    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def rel_alt(self) -> float:
        m = self.latest.get("GLOBAL_POSITION_INT")
        return math.nan if m is None else m.relative_alt / 1000.0

    def local(self) -> tuple[float, float, float]:
        m = self.latest.get("LOCAL_POSITION_NED")
        return (math.nan,) * 3 if m is None else (m.x, m.y, m.z)

    def param_set(self, name: str, value: float, ptype: int = mavlink.MAV_PARAM_TYPE_REAL32) -> Any:
        import struct

        raw = (
            struct.unpack("<f", struct.pack("<i", int(value)))[0]
            if ptype == mavlink.MAV_PARAM_TYPE_INT32
            else float(value)
        )
        for _ in range(3):
            mark = self.mark()
            self.mav.param_set_send(self.target, 1, name.encode(), raw, ptype)
            try:
                return self.wait("PARAM_VALUE", lambda m: m.param_id == name, 2.0, since=mark)
            except TimeoutError:
                continue
        raise TimeoutError(f"PARAM_SET {name} not answered")

    def param_get(self, name: str) -> Any:
        mark = self.mark()
        self.mav.param_request_read_send(self.target, 1, name.encode(), -1)
        return self.wait("PARAM_VALUE", lambda m: m.param_id == name, 3.0, since=mark)

    def upload(self, items: list[tuple], mission_type: int = 0, timeout: float = 10.0) -> Any:
        """Mission upload: items are (frame, command, p1..p4, x, y, z) tuples; returns the ACK."""
        mark = self.mark()
        self.mav.mission_count_send(self.target, 1, len(items), mission_type)
        deadline = time.monotonic() + timeout
        sent = mark
        while time.monotonic() < deadline:
            m = None
            with contextlib.suppress(TimeoutError):
                m = self.wait(
                    "MISSION_REQUEST_INT", lambda m: m.mission_type == mission_type, 1.0, since=sent
                )
            ack = [a for a in self.collect("MISSION_ACK", mark) if a.mission_type == mission_type]
            if ack:
                return ack[0]
            if m is None:
                continue
            sent = self.mark()
            f, c, p1, p2, p3, p4, x, y, z = items[m.seq]
            self.mav.mission_item_int_send(
                self.target,
                1,
                m.seq,
                f,
                c,
                int(m.seq == 0),
                1,
                p1,
                p2,
                p3,
                p4,
                x,
                y,
                z,
                mission_type,
            )
        raise TimeoutError("mission upload did not finish")

    def arm(self) -> Any:
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def takeoff(self, rel_alt: float, home_amsl: float = 488.0) -> Any:
        nan = float("nan")
        return self.command(
            mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, home_amsl + rel_alt
        )


@pytest.fixture
def gcs_link() -> Iterator[Callable[..., GcsLink]]:
    links: list[GcsLink] = []

    def make(port: int, heartbeat: bool = True) -> GcsLink:
        link = GcsLink(port, heartbeat)
        links.append(link)
        return link

    yield make
    for link in links:
        link.close()


@pytest.fixture
def sim_fleet() -> Iterator[Callable[..., SimFleet]]:
    fleets: list[SimFleet] = []

    def make(count: int = 1, **overrides: Any) -> SimFleet:
        cfg = FleetConfig(
            count=count,
            base_port=find_free_base(count),
            local_base_port=None,
            boot=BootTiming.fast(),
        )
        fleet = SimFleet(replace(cfg, **overrides))
        fleets.append(fleet)
        return fleet.start()

    yield make
    for f in fleets:
        f.stop()
        assert f.error is None, f"simulator loop failed: {f.error!r}"


@pytest.fixture
def flying(
    sim_fleet: Callable[..., SimFleet], gcs_link: Callable[..., GcsLink]
) -> Callable[..., tuple[SimFleet, GcsLink]]:
    """One vehicle armed and hovering at ``alt`` m above home, with its GCS link."""

    def make(alt: float = 5.0, **overrides: Any) -> tuple[SimFleet, GcsLink]:
        fleet = sim_fleet(1, **overrides)
        link = gcs_link(fleet.endpoints[0].target[1])
        link.heartbeat()
        link.param_set("MPC_TKO_SPEED", 3.0)
        fleet.wait_ready()
        assert link.arm().result == mavlink.MAV_RESULT_ACCEPTED
        assert link.takeoff(alt).result == mavlink.MAV_RESULT_ACCEPTED
        link.wait_until(lambda: link.rel_alt() > alt - 1.0, 15, "takeoff altitude")
        link.wait_mode(4, 3, timeout=10)  # back in Hold when the takeoff is done
        return fleet, link

    return make


@pytest.fixture
def mavsdk_gcs() -> Iterator[Any]:
    """A MAVSDK ground station (the native v4 binding), destroyed after the test."""
    from mavsdk import ComponentType, Configuration, Mavsdk

    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    yield m
    m.destroy()
