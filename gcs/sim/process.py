"""Run a simulated fleet in a child process (its own GIL), e.g. for end-to-end tests and demos.

::

    with SimProcess(["--vehicles", "5", "--base-port", "24540", "--control-port", "0"]) as sim:
        urls = [ep["mavsdk_url"] for ep in sim.endpoints]
        sim.control().call("fault", spec="link_drop:vehicle=1,duration=5")

The child is ``python -m gcs.sim --json …``; its first stdout line describes the endpoints.
``stop()`` sends SIGINT (a clean stop), then SIGKILL after ``timeout``.

:class:`RemoteFleet` wraps one with the surface of an in-process :class:`SimFleet` that tests
and benches use. A fleet in this process competes with the service for its GIL: every
socket call of the service's stream then waits for the simulator's thread, and a 0.6 s
stall (a PX4 offboard loss at 3× speed) was seen in CI; in the field they are apart.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from types import SimpleNamespace
from typing import Any

from gcs.sim.control import ControlClient
from gcs.sim.fleet import FleetConfig


class SimProcess:
    def __init__(self, args: list[str], start_timeout: float = 20.0) -> None:
        self.args = list(args)
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen[str] | None = None
        self.info: dict[str, Any] = {}

    def start(self) -> SimProcess:
        argv = [sys.executable, "-m", "gcs.sim", "--json", *self.args]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, text=True)
        line: list[str] = []
        reader = threading.Thread(
            target=lambda: line.append(
                self.proc.stdout.readline() if self.proc and self.proc.stdout else ""
            ),
            daemon=True,
        )
        reader.start()
        reader.join(self.start_timeout)
        if not line or not line[0]:
            self.stop()
            raise RuntimeError(f"simulator did not start: {' '.join(argv)}")
        self.info = json.loads(line[0])
        return self

    @property
    def endpoints(self) -> list[dict[str, Any]]:
        return list(self.info.get("endpoints", []))

    def control(self, timeout: float = 5.0) -> ControlClient:
        addr = self.info.get("control")
        if not addr:
            raise RuntimeError(
                "start the simulator with --control-port to use the control interface"
            )
        if isinstance(addr[0], list):  # sharded: first shard
            addr = addr[0]
        return ControlClient(addr[0], int(addr[1]), timeout)

    def stop(self, timeout: float = 10.0) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if p.stdout is not None:
            p.stdout.close()
        self.proc = None
        return p.returncode

    def __enter__(self) -> SimProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class RemoteFleet:
    """A :class:`SimFleet` run by ``python -m gcs.sim`` in a child process, with the surface
    the tests use of an in-process one: ``config``, ``endpoints``, ``snapshot()`` and ``now``
    (over the simulator's control interface), ``stop()``, ``error``, ``overruns``."""

    def __init__(self, cfg: FleetConfig) -> None:
        self.config = cfg
        self.error: BaseException | None = None
        self.overruns = 0  # not reported across the process (sim_pace's speed-up still is)
        self._now = 0.0
        self._lock = threading.Lock()
        args = ["--vehicles", str(cfg.count), "--base-port", str(cfg.base_port),
                "--local-base-port", "0", "--speedup", repr(cfg.speedup), "--boot", "fast",
                "--control-port", "0", "--home", f"{cfg.home_lat!r},{cfg.home_lon!r}",
                "--spacing", repr(cfg.spacing)]  # fmt: skip
        args += ["--report-tank"] if cfg.report_tank else []
        args += ["--profile", cfg.profile, "--seed", str(cfg.seed)]
        self.sim = SimProcess(args)
        self._control: Any = None
        self.endpoints: list[SimpleNamespace] = []

    def start(self) -> RemoteFleet:
        self.sim.start()
        try:
            self.endpoints = [SimpleNamespace(**ep) for ep in self.sim.endpoints]
            self._control = self.sim.control()
            for i, snap in enumerate(self.snapshot()):  # the child's homes are the config's
                lat, lon = self.config.home_of(i)
                assert abs(snap["lat"] - lat) < 1e-6 and abs(snap["lon"] - lon) < 1e-6, (i, snap)
        except BaseException:
            self.stop()
            raise
        return self

    @property
    def now(self) -> float:
        return self._now

    def snapshot(self) -> list[dict[str, Any]]:
        with self._lock:  # one request at a time on the control connection
            reply = self._control.call("status")
        self._now = float(reply["t"])
        return list(reply["vehicles"])

    def refill(
        self, vehicle: int | None = None, tank_l: float | None = None, battery: float | None = None
    ) -> None:
        with self._lock:
            self._control.call("refill", vehicle=vehicle, tank_l=tank_l, battery=battery)

    def stop(self) -> None:
        if self._control is not None:
            self._control.close()
            self._control = None
        if self.sim.stop() not in (0, None):
            self.error = RuntimeError("the simulator process did not stop cleanly")
