"""Fixtures for the dashboard's browser tests: five ``gcs.sim`` vehicles (in a child
process), the API serving ``web/`` on a free loopback port (uvicorn in a thread, restartable),
and Debian's headless Chromium driven by Playwright (sync API).

The tests skip, saying why, when ``/usr/bin/chromium`` or ``web/node_modules`` is missing
(``make chromium`` / ``make web`` install them; ``make test`` does both).
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = Path("/usr/bin/chromium")
LEAFLET = ROOT / "web" / "node_modules" / "leaflet" / "dist" / "leaflet-src.esm.js"
SCREENSHOTS = ROOT / "out" / "screenshots"
API_KEY = "op"
LAPTOP = {"width": 1366, "height": 768}
TABLET = {"width": 768, "height": 1024}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    why = None
    if not CHROMIUM.exists():
        why = f"Debian chromium not installed at {CHROMIUM} (`make chromium` installs it)"
    elif not LEAFLET.exists():
        why = "web/node_modules is not installed (`make web` runs npm ci in web/)"
    else:
        try:
            import playwright.sync_api  # noqa: F401
        except ImportError:
            why = "the playwright Python package is not installed (pip install playwright)"
    if why:
        for item in items:
            if Path(str(item.fspath)).is_relative_to(here):
                item.add_marker(pytest.mark.skip(reason=why))


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def fleet() -> Iterator[Any]:
    """Five simulated PX4 vehicles at 3× speed (fast boot, free UDP ports) in a child
    process: in this one they took the service's GIL and stalled its stream into PX4's
    offboard-loss failsafe (0.66 s without a setpoint, 2 s of simulated time)."""
    from gcs.sim import BootTiming, FleetConfig
    from gcs.sim.ports import find_free_base
    from gcs.sim.process import RemoteFleet

    base = find_free_base(5)
    cfg = FleetConfig(
        count=5, base_port=base, local_base_port=None, boot=BootTiming.fast(), speedup=3.0
    )
    f = RemoteFleet(cfg).start()
    yield f
    f.stop()
    assert f.error is None, f"simulator loop failed: {f.error!r}"


@dataclass
class LiveServer:
    """The API (and the dashboard at ``/``) under uvicorn in a thread of its own."""

    make_app: Callable[[], Any]
    port: int = field(default_factory=_free_tcp_port)
    app: Any = None
    loop: asyncio.AbstractEventLoop | None = None
    _server: Any = None
    _thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 20.0) -> None:
        import uvicorn

        self.app = self.make_app()
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning")
        self._server = uvicorn.Server(config)
        self.loop = asyncio.new_event_loop()

        def run() -> None:
            asyncio.set_event_loop(self.loop)
            self.loop.run_until_complete(self._server.serve())

        self._thread = threading.Thread(target=run, name="uvicorn", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the API server did not start")
            time.sleep(0.05)

    def stop(self, timeout: float = 15.0) -> None:
        if self._server is None:
            return
        self._server.should_exit = True
        assert self._thread is not None
        self._thread.join(timeout)
        assert not self._thread.is_alive(), "the API server did not stop"
        if self.loop is not None:
            self.loop.close()
        self._server = None

    def restart(self) -> None:
        """Stop the service (every socket drops) and start it again on the same port."""
        self.stop()
        self.start()

    def wait_vehicles(self, n: int, timeout: float = 30.0) -> None:
        """Until the service hears ``n`` vehicles."""
        import httpx

        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.HTTPError):
                r = httpx.get(f"{self.url}/health", timeout=2.0)
                if r.json().get("vehicles_connected", 0) >= n:
                    return
            time.sleep(0.2)
        raise TimeoutError(f"the service did not connect {n} vehicles within {timeout} s")


@pytest.fixture(scope="module")
def live_server(fleet: Any, tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    from gcs.api.app import create_app
    from gcs.config import Settings, VehicleSpec

    tmp = tmp_path_factory.mktemp("gcs-web")

    def make_app() -> Any:
        settings = Settings(
            database_url=f"sqlite:///{tmp / 'gcs.db'}",
            data_dir=tmp / "data",
            vehicles=[VehicleSpec(url=ep.mavsdk_url) for ep in fleet.endpoints],
            time_scale=3.0,
            api_keys={API_KEY: "operator"},
        )
        return create_app(settings)

    srv = LiveServer(make_app)
    srv.start()
    srv.wait_vehicles(5)
    yield srv
    srv.stop()


@pytest.fixture
def no_mission_left(live_server: LiveServer) -> Iterator[None]:
    """After the test, abort whatever still flies, so a failure does not leak into the next."""
    yield
    import httpx

    with httpx.Client(base_url=live_server.url + "/api/v1", headers={"X-API-Key": API_KEY}) as c:
        flying = [m["id"] for m in c.get("/missions").json() if m["flying"]]
        for mid in flying:
            c.post(f"/missions/{mid}/abort")
        deadline = time.monotonic() + 60
        while flying and time.monotonic() < deadline:
            flying = [m for m in flying if c.get(f"/missions/{m}").json()["flying"]]
            time.sleep(0.5)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), headless=True)
        yield b
        b.close()


class ConsoleLog:
    """Every console error and uncaught page error of a page."""

    def __init__(self, page: Any) -> None:
        self.errors: list[str] = []
        page.on("console", self._console)
        page.on("pageerror", lambda exc: self.errors.append(f"pageerror: {exc}"))

    def _console(self, msg: Any) -> None:
        if msg.type in ("error", "assert"):
            loc = msg.location or {}
            self.errors.append(f"console.{msg.type}: {msg.text} ({loc.get('url', '')})")

    def unexpected(self, allowed: tuple[str, ...] = ()) -> list[str]:
        return [e for e in self.errors if not any(a in e for a in allowed)]


@pytest.fixture
def open_page(browser: Any) -> Iterator[Callable[..., tuple[Any, ConsoleLog]]]:
    """``open_page(viewport)`` → (page, console log); contexts closed at teardown."""
    contexts: list[Any] = []

    def make(viewport: dict[str, int] = LAPTOP) -> tuple[Any, ConsoleLog]:
        ctx = browser.new_context(viewport=viewport, device_scale_factor=1)
        contexts.append(ctx)
        page = ctx.new_page()
        page.set_default_timeout(15_000)
        return page, ConsoleLog(page)

    yield make
    for ctx in contexts:
        with contextlib.suppress(Exception):
            ctx.close()


@pytest.fixture(scope="session")
def screenshot_dir() -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    return SCREENSHOTS
