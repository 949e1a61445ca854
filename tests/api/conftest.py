"""Fixtures for the REST service against :mod:`gcs.sim` vehicles over real MAVLink.

- ``live_gcs(n, absent=0, speedup=SPEEDUP, process=True, report_tank=False)``: a started
  simulated fleet of ``n`` vehicles (fast boot, no tank level sent unless ``report_tank``, as
  PX4; ``SPEEDUP`` × real time, free UDP ports below the ephemeral range) and a real uvicorn server
  running ``create_app(Settings(...))`` on 127.0.0.1 in a background thread, its store a SQLite file
  under ``tmp_path``; returned once ``/health`` reports every simulated vehicle connected.
  ``absent`` more vehicles are configured on free ports where nothing runs.
  :meth:`LiveGcs.stop_server` / :meth:`LiveGcs.start_server` restart the service on the same
  database (a service restart mid-mission). Server and fleet are stopped at teardown.
  By default the fleet runs in a child process (:class:`RemoteFleet`): the service then has
  this process's GIL to itself, as it has in the field, and its stream ticks on time;
  ``process=False`` runs a :class:`SimFleet` in this process.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn

from gcs.api.app import create_app
from gcs.config import Settings, VehicleSpec
from gcs.sim import BootTiming, FleetConfig, SimFleet
from gcs.sim.ports import find_free_base
from gcs.sim.process import RemoteFleet

SPEEDUP = 3.0
OPERATOR = {"X-API-Key": "op-key"}
FARM = {"X-API-Key": "farm-key"}
API = "/api/v1"


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def poll(fn: Callable[[], Any], timeout: float, what: str, every: float = 0.2) -> Any:
    """``fn()``'s first truthy value, polled every ``every`` s; TimeoutError naming ``what``."""
    deadline = time.monotonic() + timeout
    last: Any = None
    while True:
        last = fn()
        if last:
            return last
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what}: not within {timeout} s (last: {last!r})")
        time.sleep(every)


class LiveGcs:
    """A simulated fleet and the GCS service flying it, reachable over HTTP."""

    def __init__(
        self, fleet: SimFleet | RemoteFleet, tmp_path: Path, extra_urls: tuple[str, ...]
    ) -> None:
        self.fleet = fleet
        self.tmp_path = tmp_path
        specs = [VehicleSpec(url=ep.mavsdk_url) for ep in fleet.endpoints]
        specs += [VehicleSpec(url=u) for u in extra_urls]
        self.settings = Settings(
            _env_file=None,  # type: ignore[call-arg]
            database_url=f"sqlite:///{tmp_path / 'gcs.db'}",
            data_dir=tmp_path,
            vehicles=specs,
            time_scale=fleet.config.speedup,
            api_keys={"op-key": "operator", "farm-key": "farm-system"},
        )
        self.port = free_tcp_port()
        self._clock0 = (time.monotonic(), fleet.now)
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None
        self.app: Any = None
        self.client: httpx.Client | None = None

    @property
    def base_url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}{API}/ws/telemetry"

    @property
    def http(self) -> httpx.Client:
        assert self.client is not None, "the server is not running"
        return self.client

    def start_server(self, timeout: float = 20.0) -> None:
        """A fresh app and uvicorn server (same settings, same database) in a thread."""
        assert self.server is None, "already running"
        self.app = create_app(self.settings)
        config = uvicorn.Config(
            self.app,
            host="127.0.0.1",
            port=self.port,
            log_level="warning",
            lifespan="on",
            ws="websockets-sansio",
            timeout_graceful_shutdown=5,
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="uvicorn", daemon=True)
        self.thread.start()
        server, thread = self.server, self.thread
        poll(lambda: server.started or not thread.is_alive(), timeout, "uvicorn started", 0.05)
        if not server.started:
            self.server = self.thread = None
            raise RuntimeError("uvicorn did not start (see the log above)")
        self.client = httpx.Client(base_url=self.base_url, headers=OPERATOR, timeout=10.0)

    def stop_server(self, timeout: float = 20.0) -> None:
        """Uvicorn exits (the lifespan closes the service and its vehicle links)."""
        if self.client is not None:
            self.client.close()
            self.client = None
        if self.server is None or self.thread is None:
            return
        self.server.should_exit = True
        self.thread.join(timeout)
        alive = self.thread.is_alive()
        if alive:  # a stuck graceful shutdown: force it, then fail loudly
            self.server.force_exit = True
            self.thread.join(5)
        self.server = self.thread = None
        assert not alive, "uvicorn did not stop within the timeout"

    poll = staticmethod(poll)

    def sim_pace(self) -> dict[str, float]:
        """How well the simulator kept its speed-up (a CPU-starved host makes it fall behind
        the mission clock, which runs at ``time_scale`` × wall time): for failure messages."""
        wall0, sim0 = self._clock0
        achieved = (self.fleet.now - sim0) / max(time.monotonic() - wall0, 1e-9)
        return {"speedup": round(achieved, 2), "overruns": self.fleet.overruns}

    def health(self) -> dict[str, Any]:
        r = self.http.get("/health")
        r.raise_for_status()
        return r.json()

    def wait_connected(self, n: int | None = None, timeout: float = 30.0) -> dict[str, Any]:
        """``/health`` once ``n`` (default: every simulated) vehicles are connected."""
        want = self.fleet.config.count if n is None else n
        return poll(
            lambda: (h := self.health())["vehicles_connected"] >= want and h,
            timeout,
            f"{want} vehicles connected",
        )

    def get(self, path: str, **kw: Any) -> Any:
        r = self.http.get(API + path, **kw)
        assert r.status_code == 200, (path, r.status_code, r.text)
        return r.json()

    def post(self, path: str, body: Any = None, status: int = 201, **kw: Any) -> Any:
        r = self.http.post(API + path, json=body, **kw)
        assert r.status_code == status, (path, r.status_code, r.text)
        return r.json()


@pytest.fixture
def live_gcs(tmp_path: Path) -> Iterator[Callable[..., LiveGcs]]:
    made: list[tuple[SimFleet | RemoteFleet, LiveGcs]] = []

    def make(
        count: int,
        absent: int = 0,
        speedup: float = SPEEDUP,
        process: bool = True,
        report_tank: bool = False,
    ) -> LiveGcs:
        """``count`` simulated vehicles, then ``absent`` configured where nothing runs;
        ``speedup``: the simulator's pace (and the service's time scale); ``process``: the
        simulator in a child process; ``report_tank``: the vehicles send their tank level
        (by default, as PX4, they do not: the service estimates it from a fill)."""
        cfg = FleetConfig(
            count=count,
            base_port=find_free_base(count),
            local_base_port=None,
            boot=BootTiming.fast(),
            speedup=speedup,
            report_tank=report_tank,
        )
        fleet = RemoteFleet(cfg).start() if process else SimFleet(cfg).start()
        base = find_free_base(absent) if absent else 0
        extra = tuple(f"udpin://127.0.0.1:{base + k}" for k in range(absent))
        gcs = LiveGcs(fleet, tmp_path, extra)
        made.append((fleet, gcs))
        gcs.start_server()
        gcs.wait_connected()
        return gcs

    yield make
    errors: list[BaseException] = []
    for fleet, gcs in made:
        try:
            gcs.stop_server()
        except Exception as e:  # stop the fleet anyway, then report
            errors.append(e)
        fleet.stop()
        assert fleet.error is None, f"simulator loop failed: {fleet.error!r}"
    assert not errors, errors
