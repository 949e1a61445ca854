"""A fleet of simulated PX4 vehicles in one process: sockets, clock, the real-time loop.

Architecture (why one thread, not asyncio). All N vehicles share one :class:`FleetPhysics`,
stepped together at a fixed step (250 Hz by default) so that numpy vectorises over the fleet;
the per-vehicle logic (commander, navigator at 50 Hz, telemetry scheduler) runs in the same
loop. The loop is a plain thread around ``selectors``: it sleeps until the next physics step
is due *or* a datagram arrives (so commands are answered within a millisecond, not at the
next tick), catches up by stepping several times when late (at most 0.25 s, then it drops
time and counts the overrun), and never shares an event loop with its host. That makes it
equally usable from pytest, from an asyncio service (MAVSDK's, FastAPI's), and from the CLI;
its blocking work is short numpy calls and ``sendto``. State touched from other threads
(fault injection, snapshots) goes through one lock.

Clock. Simulated time advances at ``speedup`` × wall time (default 1, real time); every
timeout the vehicles apply (COM_OF_LOSS_T, COM_DL_LOSS_T, boot, …) is in simulated time, as in
PX4 SITL with a speed factor, so a GCS talking to a sped-up fleet must scale its own timings.
:meth:`SimFleet.advance` steps without sockets or wall clock for deterministic tests.

Ports (PX4 SITL's convention): instance i has system id i+1 and sends to
``gcs_host:(base_port + i)`` (14540+i); it listens on ``bind_host:(local_base_port + i)``
(PX4 uses 14580+i; ``local_base_port=None`` takes free ephemeral ports, for tests).

Homes: instance k (k-th in this fleet) starts ``spacing`` m from the previous one along the
bearing ``line_bearing_deg`` (default east) from ``(home_lat, home_lon)``, on flat ground at
``home_alt`` AMSL, facing ``heading_deg`` (NED, 0 = north). Each vehicle's local frame is its
own start point.

Capacity (measured on the project's 2-core machine, CPU of the simulator process alone, PX4's
stream rates ≈ 380 messages/s per vehicle): 5 vehicles flying, full physics at 250 Hz ≈ 25 %
of one core; 20 vehicles ≈ 40 %; 100 vehicles need the light physics (``physics="light"``,
``physics_rate_hz=50``: streams above 50 Hz are then capped at 50 Hz) at ≈ 55 % of a core, or
``gcs sim --processes 2`` on a busy host; with ``telemetry="light"`` (≈ 30 messages/s per
vehicle) 100 vehicles take ≈ 15 %. Telemetry encoding dominates, hence :mod:`gcs.sim.wire`.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gcs.control.model import VehicleParams
from gcs.geo import LocalFrame
from gcs.sim.autopilot import Autopilot, BootTiming
from gcs.sim.faults import FaultKind, FaultSpec
from gcs.sim.physics import FleetPhysics, NoiseConfig, WindConfig
from gcs.sim.profiles import profile

log = logging.getLogger(__name__)

NAV_RATE_HZ = 50.0
MAX_CATCHUP_S = 0.25


@dataclass(frozen=True)
class FleetConfig:
    """Everything a fleet depends on (deterministic given these values and the inputs)."""

    count: int = 5
    base_port: int = 14540
    local_base_port: int | None = 14580
    gcs_host: str = "127.0.0.1"
    bind_host: str = "127.0.0.1"
    first_instance: int = 0
    home_lat: float = 47.397742
    home_lon: float = 8.545594
    home_alt: float = 488.0
    spacing: float = 5.0
    line_bearing_deg: float = 90.0
    heading_deg: float = 0.0
    wind: WindConfig = field(default_factory=WindConfig)
    noise: NoiseConfig | None = None  # None: the profile's
    boot: BootTiming = field(default_factory=BootTiming)
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    seed: int = 0
    speedup: float = 1.0
    physics: str = "full"
    physics_rate_hz: float = 250.0
    telemetry: str = "px4"
    sticky_peer: bool = True
    faults: tuple[FaultSpec, ...] = ()
    control_port: int | None = None
    report_tank: bool = False  # NAMED_VALUE_FLOAT "TANK_L" (PX4 reports no tank level)
    profile: str = "default"  # gcs.sim.profiles: "default" or "px4" (errs as PX4 SITL does)

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ValueError("count must be ≥ 1")
        if not 0 < self.speedup <= 100:
            raise ValueError("speedup must be in (0, 100]")
        if self.physics_rate_hz < NAV_RATE_HZ:
            raise ValueError(f"physics_rate_hz must be ≥ {NAV_RATE_HZ:g}")
        if self.telemetry not in ("px4", "light"):
            raise ValueError("telemetry must be 'px4' or 'light'")
        profile(self.profile)
        last = self.base_port + self.first_instance + self.count - 1
        if self.base_port < 1 or last > 65535:
            raise ValueError("base_port + instance exceeds the UDP port range")
        if self.local_base_port is not None and (
            self.local_base_port < 1
            or self.local_base_port + self.first_instance + self.count - 1 > 65535
        ):
            raise ValueError("local_base_port + instance exceeds the UDP port range")

    def home_of(self, k: int) -> tuple[float, float]:
        """(lat, lon) of the k-th vehicle of this fleet."""
        frame = LocalFrame(self.home_lon, self.home_lat)
        b = np.radians(self.line_bearing_deg)
        d = self.spacing * (self.first_instance + k)
        lon, lat = frame.to_lonlat(d * np.sin(b), d * np.cos(b))
        return float(lat), float(lon)


@dataclass(frozen=True)
class Endpoint:
    """Where a vehicle is: its instance, system id, local address and the address it sends to."""

    instance: int
    sys_id: int
    local: tuple[str, int]
    target: tuple[str, int]

    @property
    def mavsdk_url(self) -> str:
        """The URL a GCS listening for this vehicle gives MAVSDK (``udpin``)."""
        return f"udpin://{self.target[0]}:{self.target[1]}"

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:{self.target[0]}:{self.target[1]}"


class SimFleet:
    """N simulated PX4 vehicles; ``start()`` binds their sockets and runs the real-time loop.

    Usage::

        with SimFleet(FleetConfig(count=5)) as fleet:
            for ep in fleet.endpoints:
                print(ep.sys_id, ep.mavsdk_url)
            fleet.inject(FaultSpec("gps_loss", vehicle=0, duration=5))
    """

    def __init__(self, config: FleetConfig | None = None) -> None:
        self.config = cfg = config or FleetConfig()
        n = cfg.count
        self.dt = 1.0 / cfg.physics_rate_hz
        self.nav_every = max(1, round(cfg.physics_rate_hz / NAV_RATE_HZ))
        yaw_enu = np.pi / 2 - np.radians(cfg.heading_deg)
        prof = profile(cfg.profile)
        vehicle = prof.vehicle(cfg.vehicle)
        self.phys = FleetPhysics(
            n,
            vehicle,
            yaw=yaw_enu,
            dt=self.dt,
            mode=cfg.physics,
            wind=cfg.wind,
            noise=prof.noise if cfg.noise is None else cfg.noise,
            seed=cfg.seed,
            linear_drag=prof.linear_drag,
        )
        self.phys.gains.vel_int_max_xy[:] = prof.vel_int_max_xy
        self.lock = threading.RLock()
        self._socks: list[socket.socket | None] = [None] * n
        self._steps = 0
        self.overruns = 0
        self.steps_behind_max = 0
        wall_epoch = time.time()
        self.vehicles: list[Autopilot] = []
        for k in range(n):
            inst = cfg.first_instance + k
            lat, lon = cfg.home_of(k)
            self.vehicles.append(
                Autopilot(
                    i=k,
                    instance=inst,
                    sys_id=inst + 1,
                    phys=self.phys,
                    home_lat=lat,
                    home_lon=lon,
                    origin_alt=cfg.home_alt,
                    vehicle=vehicle,
                    boot=cfg.boot,
                    now=0.0,
                    send=self._sender(k),
                    default_target=(cfg.gcs_host, cfg.base_port + inst),
                    seed=cfg.seed,
                    sticky_peer=cfg.sticky_peer,
                    telemetry_profile=cfg.telemetry,
                    wall_epoch=wall_epoch,
                    report_tank=cfg.report_tank,
                )
            )
        for spec in cfg.faults:
            self._inject_now(spec)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = threading.Event()
        self._selector: selectors.BaseSelector | None = None
        self._control: Any = None
        self.error: BaseException | None = None

    # -- public API ------------------------------------------------------------------------------

    @property
    def now(self) -> float:
        """Simulated seconds since the fleet was created."""
        return self.phys.t

    @property
    def endpoints(self) -> list[Endpoint]:
        out = []
        for k, ap in enumerate(self.vehicles):
            s = self._socks[k]
            local = s.getsockname()[:2] if s is not None else ("", 0)
            out.append(
                Endpoint(ap.instance, ap.sys_id, (local[0], int(local[1])), ap.default_target)
            )
        return out

    @property
    def control_address(self) -> tuple[str, int] | None:
        return None if self._control is None else self._control.address

    def start(self) -> SimFleet:
        """Bind the sockets and start the loop thread; returns self."""
        if self._thread is not None:
            return self
        cfg = self.config
        sel = selectors.DefaultSelector()
        try:
            for k, ap in enumerate(self.vehicles):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                port = 0 if cfg.local_base_port is None else cfg.local_base_port + ap.instance
                try:
                    s.bind((cfg.bind_host, port))
                except OSError as exc:
                    s.close()
                    raise OSError(
                        f"vehicle {ap.instance}: cannot bind UDP {cfg.bind_host}:{port}: {exc}"
                    ) from exc
                s.setblocking(False)
                self._socks[k] = s
                sel.register(s, selectors.EVENT_READ, k)
            if cfg.control_port is not None:
                from gcs.sim.control import ControlServer

                self._control = ControlServer(self, cfg.control_port)
                self._control.register(sel)
        except BaseException:
            sel.close()
            self._close_sockets()
            raise
        self._selector = sel
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="gcs-sim", daemon=True)
        self._thread.start()
        self._started.wait(5.0)
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop, close every socket; idempotent."""
        self._stop.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout)
        self._thread = None
        if self._control is not None:
            self._control.close()
            self._control = None
        if self._selector is not None:
            self._selector.close()
            self._selector = None
        self._close_sockets()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> SimFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def inject(self, spec: FaultSpec | str) -> None:
        """Inject a fault (``at`` is relative to now); thread-safe."""
        if isinstance(spec, str):
            spec = FaultSpec.parse(spec)
        with self.lock:
            self._inject_now(spec)

    def clear_faults(self, vehicle: int | None = None, kind: FaultKind | str | None = None) -> None:
        k = None if kind is None else FaultKind(kind)
        with self.lock:
            for ap in self._select(vehicle):
                ap.clear_faults(k)

    def refill(
        self, vehicle: int | None = None, tank_l: float | None = None, battery: float | None = None
    ) -> None:
        """Refill the tank (to ``tank_l`` or full) and optionally set the battery fraction."""
        with self.lock:
            for ap in self._select(vehicle):
                ap.refill(tank_l, battery)

    def set_wind(self, speed: float, from_deg: float, turbulence: float | None = None) -> None:
        with self.lock:
            w = WindConfig(speed, from_deg, turbulence)
            self.phys.wind_cfg = w
            self.phys.wind_mean[:] = w.mean_enu()

    def snapshot(self, vehicle: int | None = None) -> list[dict[str, Any]]:
        """JSON-friendly state of one vehicle (by index) or all; thread-safe."""
        with self.lock:
            return [ap.snapshot(self.now) for ap in self._select(vehicle)]

    def call(self, fn: Callable[[SimFleet], Any]) -> Any:
        """Run ``fn(fleet)`` under the fleet lock (for tests that poke at internals)."""
        with self.lock:
            return fn(self)

    def wait_ready(self, timeout: float = 20.0) -> None:
        """Block until every vehicle would accept arming in Hold (pre-arm checks pass)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.error is not None:
                raise RuntimeError("the simulator loop failed") from self.error
            with self.lock:
                if all(ap.prearm_failure(self.now) is None for ap in self.vehicles):
                    return
            time.sleep(0.02)
        raise TimeoutError("vehicles not ready to arm")

    def advance(self, seconds: float) -> None:
        """Step the fleet ``seconds`` of simulated time without the loop (deterministic)."""
        if self.running:
            raise RuntimeError("advance() is for a fleet that is not started")
        steps = round(seconds / self.dt)
        for _ in range(steps):
            self._step()

    # -- internals ------------------------------------------------------------------------------

    def _select(self, vehicle: int | None) -> Iterable[Autopilot]:
        if vehicle is None:
            return list(self.vehicles)
        if not 0 <= vehicle < len(self.vehicles):
            raise IndexError(f"no vehicle {vehicle} (fleet of {len(self.vehicles)})")
        return [self.vehicles[vehicle]]

    def _inject_now(self, spec: FaultSpec) -> None:
        for ap in self._select(spec.vehicle):
            ap.inject(spec, self.now)

    def _sender(self, k: int) -> Callable[[bytes, tuple[str, int]], None]:
        def send(buf: bytes, addr: tuple[str, int]) -> None:
            s = self._socks[k]
            if s is None:
                return
            # nobody listening / buffer full: UDP semantics, the datagram is lost
            with contextlib.suppress(OSError):
                s.sendto(buf, addr)

        return send

    def _close_sockets(self) -> None:
        for k, s in enumerate(self._socks):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()
                self._socks[k] = None

    def _step(self) -> None:
        now = self.phys.t
        if self._steps % self.nav_every == 0:
            nav_dt = self.dt * self.nav_every
            self.phys.update_noise(nav_dt)
            for ap in self.vehicles:
                ap.tick(now, nav_dt)
        armed = np.fromiter(
            (ap.armed for ap in self.vehicles), dtype=bool, count=len(self.vehicles)
        )
        self.phys.step(armed)
        self._steps += 1
        now = self.phys.t
        for ap in self.vehicles:
            ap.tick_telemetry(now)

    def _drain(self, k: int) -> None:
        s = self._socks[k]
        if s is None:
            return
        ap = self.vehicles[k]
        for _ in range(256):
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # ICMP port unreachable from an earlier send, etc.
                continue
            with self.lock:
                ap.handle_datagram(data, addr, self.phys.t)

    def _run(self) -> None:
        sel = self._selector
        assert sel is not None
        speed = self.config.speedup
        wall0 = time.monotonic()
        sim0 = self.phys.t
        self._started.set()
        try:
            while not self._stop.is_set():
                target = sim0 + (time.monotonic() - wall0) * speed
                behind = 0
                while self.phys.t + self.dt <= target + 1e-9:
                    with self.lock:
                        self._step()
                    behind += 1
                    if behind * self.dt > MAX_CATCHUP_S:
                        self.overruns += 1
                        sim0 = self.phys.t
                        wall0 = time.monotonic()
                        break
                self.steps_behind_max = max(self.steps_behind_max, behind)
                wait = (self.phys.t + self.dt - (sim0 + (time.monotonic() - wall0) * speed)) / speed
                for key, _ in sel.select(max(0.0, wait)):
                    if key.data == "control":
                        self._control.on_event(key)
                    elif isinstance(key.data, int):
                        self._drain(key.data)
                    else:
                        self._control.on_event(key)
        except BaseException as exc:  # keep the error for the host; never die silently
            self.error = exc
            log.exception("simulator loop failed")
        finally:
            self._started.set()


def fleet_from_args(
    count: int,
    home: tuple[float, float],
    **overrides: Any,
) -> FleetConfig:
    """Convenience: a FleetConfig for ``count`` vehicles at ``home`` = (lat, lon)."""
    return replace(FleetConfig(), count=count, home_lat=home[0], home_lon=home[1], **overrides)
