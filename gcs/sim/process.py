"""Run a simulated fleet in a child process (its own GIL), e.g. for end-to-end tests and demos.

::

    with SimProcess(["--vehicles", "5", "--base-port", "24540", "--control-port", "0"]) as sim:
        urls = [ep["mavsdk_url"] for ep in sim.endpoints]
        sim.control().call("fault", spec="link_drop:vehicle=1,duration=5")

The child is ``python -m gcs.sim --json …``; its first stdout line describes the endpoints.
``stop()`` sends SIGINT (a clean stop), then SIGKILL after ``timeout``.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from typing import Any

from gcs.sim.control import ControlClient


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
