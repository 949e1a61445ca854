"""The operator dashboard in a real browser (headless Chromium) against the live service and
five simulated vehicles: key, field upload, plan, start, live markers and coverage, pause and
resume, RTL of one drone and abort behind confirmation dialogs, the event log, telemetry
reconnects (client drop and a service restart), laptop and tablet layouts, no console errors.

Screenshots go to ``out/screenshots/``.
"""

from __future__ import annotations

import json
import math
import re
import time
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from gcs.geo import LocalFrame

API_KEY = "op"
LAPTOP = {"width": 1366, "height": 768}
TABLET = {"width": 768, "height": 1024}
WS_DOWN = "WebSocket connection to"  # Chromium's note when a reconnect attempt is refused


def expect(obj: Any) -> Any:
    from playwright.sync_api import expect as pw_expect

    return pw_expect(obj)


def field_file(fleet: Any, path: Path, name: str = "test strip", stream: bool = False) -> Path:
    """A 40 m × 30 m rectangle just north-east of vehicle 0's home, as a GeoJSON Feature;
    ``stream``: with a sensitive edge along its north side."""
    lat, lon = fleet.config.home_of(0)
    frame = LocalFrame(lon, lat)
    corners = [(5, 5), (45, 5), (45, 35), (5, 35), (5, 5)]
    ring = [[float(v) for v in frame.to_lonlat(x, y)] for x, y in corners]
    props: dict[str, Any] = {"name": name}
    if stream:
        line = [[float(v) for v in frame.to_lonlat(x, 35.0)] for x in (5.0, 45.0)]
        props["sensitive_edges"] = [{"name": "stream", "line": line, "buffer_m": 3.0}]
    doc = {
        "type": "Feature",
        "properties": props,
        "geometry": {"type": "Polygon", "coordinates": [ring]},
    }
    path.write_text(json.dumps(doc))
    return path


def enter_key(page: Any) -> None:
    page.fill("#api-key", API_KEY)
    page.click("#key-form button[type=submit]")
    expect(page.locator("#ws-status")).to_have_attribute("data-state", "connected")
    expect(page.locator(".vcard")).to_have_count(5)
    expect(page.locator(".veh-marker")).to_have_count(5)


def marker_positions(page: Any) -> dict[str, tuple[float, float]]:
    return page.eval_on_selector_all(
        ".veh-marker",
        "els => Object.fromEntries(els.map(e => [e.dataset.vehicle,"
        " [Number(e.dataset.lat), Number(e.dataset.lon)]]))",
    )


def metres(a: tuple[float, float], b: tuple[float, float]) -> float:
    k = 6378137.0 * math.pi / 180
    return math.hypot((a[0] - b[0]) * k, (a[1] - b[1]) * k * math.cos(math.radians(a[0])))


def number(page: Any, selector: str) -> float:
    v = page.get_attribute(selector, "data-value")
    return float(v) if v not in (None, "") else math.nan


def wait_for(fn: Any, timeout: float, what: str, every: float = 0.25) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(every)
    raise AssertionError(f"not within {timeout} s: {what}")


def upload_and_plan(
    page: Any, geojson: Path, drones: int = 5, radius: float = 2.5, speed: float = 2.0
) -> None:
    """Upload a field file and plan it (2 m/s: at 3× a lane takes ≈ 7 s, time for the checks)."""
    page.set_input_files("#field-file", str(geojson))
    expect(page.locator("#field-info")).to_contain_text("1200 m²")
    page.fill("#plan-drones", str(drones))
    page.fill("#plan-radius", str(radius))
    page.fill("#plan-speed", str(speed))
    page.click("#btn-plan")
    expect(page.locator("#plan-info")).to_contain_text(f"{drones} drones")
    expect(page.locator("path.plan-path")).to_have_count(drones)
    expect(page.locator("path.plan-spray")).to_have_count(drones)


def check_layout(page: Any, width: int) -> None:
    """Nothing wider than the viewport; the map, cards and controls are on screen or below."""
    overflow = page.evaluate("document.documentElement.scrollWidth")
    assert overflow <= width, f"page is {overflow} px wide in a {width} px viewport"
    box = page.locator("#map").bounding_box()
    assert box is not None and box["height"] >= 300 and box["width"] >= 0.5 * width
    for sel in ("#btn-start", "#btn-abort", "#coverage", "#vehicle-cards", "#event-log"):
        expect(page.locator(sel)).to_be_visible()


def test_operator_flies_and_aborts_a_mission(
    live_server: Any,
    fleet: Any,
    open_page: Any,
    screenshot_dir: Path,
    tmp_path: Path,
    no_mission_left: None,
) -> None:
    page, console = open_page(LAPTOP)
    api_calls: list[tuple[str, str | None]] = []
    page.on(
        "request",
        lambda r: "/api/v1/" in r.url and api_calls.append((r.url, r.headers.get("x-api-key"))),
    )
    page.goto(live_server.url + "/")
    expect(page.locator("#ws-status")).to_have_attribute("data-state", "unauthorised")
    enter_key(page)
    assert page.evaluate("sessionStorage.getItem('gcs.apiKey')") == API_KEY
    assert API_KEY not in page.url

    upload_and_plan(page, field_file(fleet, tmp_path / "strip.geojson"))
    expect(page.locator("#field-info")).to_contain_text("test strip")
    expect(page.locator("#cov-missed-plan")).to_have_text("0.00 %")
    page.screenshot(path=str(screenshot_dir / "laptop-planned.png"))

    before = marker_positions(page)
    assert len(before) == 5
    expect(page.locator("#btn-start")).to_be_enabled()
    page.click("#btn-start")
    expect(page.locator("#mission-state")).to_have_text("running", timeout=20_000)
    # gcs.sim, as PX4, reports no tank: the card shows the service's estimate as estimated,
    # from the plan's 10 L tank taken as full
    tank = page.locator(".vcard .vc-tank .vc-v")
    expect(tank).to_have_count(5)
    expect(tank.first).to_have_attribute("data-source", "estimated")
    expect(tank.first).to_contain_text(re.compile(r"^≈\d+\.\d ?L est\.$"))

    # the five markers move (their positions change)
    moved = wait_for(
        lambda: all(metres(before[v], p) > 2.0 for v, p in marker_positions(page).items()) or None,
        40,
        "all five markers moved more than 2 m",
    )
    assert moved

    # pause and resume
    page.click("#btn-pause")
    expect(page.locator("#mission-state")).to_have_text("paused")
    expect(page.locator("#btn-resume")).to_be_enabled()
    page.click("#btn-resume")
    expect(page.locator("#mission-state")).to_have_text("running")

    # the as-applied coverage figures move: missed % falls, sprayed % rises
    first = wait_for(
        lambda: v if (v := number(page, "#cov-missed-live")) < 95 else None,
        40,
        "missed % below 95",
    )
    sprayed_first = number(page, "#cov-sprayed")
    wait_for(lambda: number(page, "#cov-missed-live") < first - 5, 30, "missed % decreasing")
    assert number(page, "#cov-sprayed") > sprayed_first
    expect(page.locator(".leaflet-coverage-pane img.coverage-img")).to_have_count(1)
    page.screenshot(path=str(screenshot_dir / "laptop-spraying.png"))

    # RTL one drone, behind a confirmation
    last = page.locator(".vcard").nth(4)
    vid = last.get_attribute("data-vehicle")
    last.locator("button.vc-rtl").click()
    expect(page.locator("#confirm-dialog")).to_be_visible()
    expect(page.locator("#confirm-title")).to_contain_text(vid)
    page.click("#confirm-ok")
    expect(last).to_have_attribute("data-phase", "returning")
    # still enabled: a vehicle its autopilot took over is "returning" but may only hold
    expect(last.locator("button.vc-rtl")).to_be_enabled()
    # home at its breakpoint: "Resume" (after a refill) appears on its card, confirmed
    expect(last.locator("button.vc-resume")).to_be_hidden()
    expect(last).to_have_attribute("data-phase", "landed", timeout=60_000)
    expect(last.locator("button.vc-resume")).to_be_visible(timeout=10_000)
    last.locator("button.vc-resume").click()
    expect(page.locator("#confirm-title")).to_contain_text(f"Resume {vid}")
    page.click("#confirm-ok")
    expect(last).not_to_have_attribute("data-phase", "landed", timeout=15_000)
    expect(last.locator("button.vc-resume")).to_be_hidden()

    # abort: cancelled first (nothing happens), then confirmed
    page.click("#btn-abort")
    expect(page.locator("#confirm-dialog")).to_be_visible()
    page.click("#confirm-cancel")
    expect(page.locator("#confirm-dialog")).to_be_hidden()
    expect(page.locator("#mission-state")).to_have_text("running")
    page.click("#btn-abort")
    page.click("#confirm-ok")
    expect(page.locator('.vcard[data-phase="spraying"]')).to_have_count(0)
    expect(page.locator(".vcard").first).to_have_attribute(
        "data-phase", re.compile(r"^(returning|landed|aborted)$")
    )

    # a second operator on a tablet sees the same flight (the drones on their way home)
    tablet, tablet_console = open_page(TABLET)
    tablet.goto(live_server.url + "/")
    enter_key(tablet)
    expect(tablet.locator("#mission-state")).to_have_text(re.compile(r"^(running|aborted)$"))
    expect(tablet.locator("path.plan-path")).to_have_count(5)
    check_layout(tablet, TABLET["width"])
    tablet.evaluate("window.scrollTo(0, 0)")
    tablet.screenshot(path=str(screenshot_dir / "tablet-returning.png"))
    tablet.screenshot(path=str(screenshot_dir / "tablet-returning-full.png"), full_page=True)
    assert tablet_console.unexpected() == []
    tablet.context.close()

    expect(page.locator("#mission-state")).to_have_text("aborted", timeout=60_000)

    # they came home: disarmed on the simulator, and the cards say so
    wait_for(
        lambda: all(not s["armed"] and s["landed"] for s in fleet.snapshot()),
        30,
        "every simulated vehicle landed and disarmed",
    )
    for k in range(5):
        card = page.locator(".vcard").nth(k)
        expect(card).to_have_attribute("data-armed", "false")
        expect(card.locator(".vc-armed")).to_have_text("disarmed")
        expect(card).to_have_attribute("data-phase", re.compile(r"^(landed|aborted)$"))
    for s in fleet.snapshot():
        home = (s["home_enu"][0], s["home_enu"][1])
        assert math.hypot(s["enu_true"][0] - home[0], s["enu_true"][1] - home[1]) < 3.0

    # the event log has the operator's commands and the service's transitions
    log = page.locator("#event-log")
    expect(log).to_contain_text("operator: abort")
    expect(log).to_contain_text("operator: rtl")
    expect(log).to_contain_text("mission aborted")
    expect(page.locator("#cov-missed-paper")).to_have_text("0.34 %")
    page.screenshot(path=str(screenshot_dir / "laptop-aborted.png"))
    assert console.unexpected() == []
    # the key went as a header on every REST call, never in a URL
    assert len(api_calls) > 20
    for url, key in api_calls:
        assert key == API_KEY, url
        assert API_KEY not in urlsplit(url).query, url


def test_telemetry_reconnects_after_a_drop(
    live_server: Any, open_page: Any, screenshot_dir: Path
) -> None:
    page, console = open_page(LAPTOP)
    page.add_init_script(
        "(() => { const Native = window.WebSocket; window.__sockets = [];"
        " window.WebSocket = class extends Native {"
        " constructor(...a) { super(...a); window.__sockets.push(this); } }; })();"
    )
    page.goto(live_server.url + "/")
    enter_key(page)
    status = page.locator("#ws-status")
    count = page.evaluate("window.__sockets.length")

    # the client's socket drops (as on a network change)
    page.evaluate("window.__sockets.at(-1).close()")
    expect(status).not_to_have_attribute("data-state", "connected", timeout=3_000)
    expect(status).to_have_attribute("data-state", "connected", timeout=15_000)
    assert page.evaluate("window.__sockets.length") == count + 1
    expect(page.locator(".vc-link.ok")).to_have_count(5)

    # the service goes away and comes back on the same port
    live_server.restart()
    live_server.wait_vehicles(5)
    expect(status).to_have_attribute("data-state", "connected", timeout=20_000)
    assert page.evaluate("window.__sockets.length") >= count + 2
    expect(page.locator(".vc-link.ok")).to_have_count(5, timeout=10_000)
    expect(page.locator("#event-log")).to_contain_text("telemetry reconnected")
    page.screenshot(path=str(screenshot_dir / "laptop-reconnected.png"))
    # refused reconnect attempts while the service was down are the only console errors
    assert console.unexpected(allowed=(WS_DOWN,)) == []


def test_tablet_layout_draw_and_errors(
    live_server: Any, fleet: Any, open_page: Any, screenshot_dir: Path, tmp_path: Path
) -> None:
    page, console = open_page(TABLET)
    page.goto(live_server.url + "/")
    enter_key(page)
    check_layout(page, TABLET["width"])

    # a field drawn by clicking on the map
    upload_and_plan(
        page, field_file(fleet, tmp_path / "tablet.geojson", "tablet strip", stream=True)
    )
    expect(page.locator("path.sensitive-edge")).to_have_count(1)  # drawn with its buffer
    expect(page.locator("#field-info")).to_contain_text("sprayable 1080 m²")
    page.screenshot(path=str(screenshot_dir / "tablet-sensitive-edge.png"))
    page.click("#draw-field")
    expect(page.locator("#draw-bar")).to_be_visible()
    box = page.locator("#map").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    for dx, dy in ((-120, -80), (120, -80), (120, 80), (-120, 80)):
        page.mouse.click(cx + dx, cy + dy)
    expect(page.locator("#draw-hint")).to_contain_text("4 so far")
    page.fill("#field-name", "drawn")
    page.click("#draw-finish")
    expect(page.locator("#draw-bar")).to_be_hidden()
    expect(page.locator("#field-info")).to_contain_text("drawn")
    expect(page.locator("path.plan-path")).to_have_count(0)

    # a refused upload says why, and the page keeps working
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [1, 1]]]}))
    page.set_input_files("#field-file", str(bad))
    expect(page.locator("#toast")).to_be_visible()
    expect(page.locator("#toast")).to_contain_text("field upload")
    upload_and_plan(page, field_file(fleet, tmp_path / "again.geojson", "tablet strip"))
    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(screenshot_dir / "tablet-planned.png"))
    check_layout(page, TABLET["width"])
    # the refused upload is a 422 the page reports itself; Chromium logs the failed request
    assert console.unexpected(allowed=("status of 422",)) == []
