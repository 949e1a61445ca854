"""The REST service end to end (issue #6): httpx against a live uvicorn flying gcs.sim vehicles.

Every test starts its own simulated fleet (``SPEEDUP`` × real time) and server (fixture
``live_gcs`` in ``conftest.py``) and talks to it only over HTTP and the WebSocket, as the
farm-management system and the operator's dashboard do. ``fleet.snapshot()`` (the
simulator's ground truth) is used only for what the service cannot vouch for itself: where the
vehicles are while it is down, and that nothing is still armed when it says a mission ended.

Coverage is asserted against the plan's own prediction (``report.predicted``): the planner's
known gap in the tree's lee is in it; flying adds tracking error and pump timing. Measured on
the 2-core machine: missed 4.1–5.6 % against 3.9 % predicted, over-sprayed 0.9–1.2 % against
0.7 %. On a CPU-starved host the simulator falls behind its speed-up while the mission clock
does not; failure messages then show ``sim_pace()`` well under ``SPEEDUP``.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import pytest
from pymavlink import mavutil
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from gcs.vehicle.mavlink_link import GCS_SYS

if TYPE_CHECKING:  # the fixture's type (test modules do not import conftest at run time)
    from conftest import LiveGcs

FARM = {"X-API-Key": "farm-key"}

TREE = {"kind": "tree", "center": [22.0, 14.0], "radius": 1.5}
ENDED = ("completed", "incomplete", "aborted", "failed")
FILL_L = 10.0


def make_mission(gcs: LiveGcs, drones: int) -> dict[str, Any]:
    """Field (40 m × 30 m, origin at vehicle 0's home, one tree), plan and mission over REST."""
    lat, lon = gcs.fleet.config.home_of(0)
    field = gcs.post(
        "/fields",
        {
            "name": "small",
            "local": {
                "origin": {"lon": lon, "lat": lat},
                "exterior": [[0, 0], [40, 0], [40, 30], [0, 30]],
            },
            "obstacles": [TREE],
        },
        headers=FARM,
    )
    assert field["area_m2"] == pytest.approx(1200.0, rel=1e-3)
    plan = gcs.post(
        "/plans",
        {"field_id": field["id"], "params": {"drones": drones, "spray_radius": 2.5, "speed": 4}},
        headers=FARM,
    )
    assert len(plan["drones"]) == drones
    vehicles = [v["id"] for v in gcs.get("/vehicles")][:drones]
    # gcs.sim, like PX4, reports no tank level: the service estimates it from this fill (the
    # simulated tanks start full) and the pump it commands
    body = {"plan_id": plan["id"], "vehicle_ids": vehicles, "tank_fill_l": FILL_L}
    mission = gcs.post("/missions", body, headers=FARM)
    assert mission["state"] == "created" and mission["vehicle_ids"] == vehicles
    assert mission["config"]["tank_fill_l"] == FILL_L and mission["sorties"] is None
    return mission


def mission(gcs: LiveGcs, mid: str) -> dict[str, Any]:
    return gcs.get(f"/missions/{mid}")


def wait_state(gcs: LiveGcs, mid: str, states: tuple[str, ...], timeout: float) -> dict[str, Any]:
    try:
        return gcs.poll(
            lambda: (m := mission(gcs, mid))["state"] in states and m,
            timeout,
            f"mission {mid} in {states}",
            every=0.5,
        )
    except TimeoutError as e:
        m = mission(gcs, mid)
        last = [ev["text"] for ev in all_events(gcs, mid)][-12:]
        sims = [(s["mode"], s["armed"], round(s["alt_rel"], 1)) for s in gcs.fleet.snapshot()]
        raise AssertionError(f"{e}: {m['state']}, {m['vehicles']}, {last}, sim {sims}") from e


def wait_phases(gcs: LiveGcs, mid: str, phases: tuple[str, ...], timeout: float) -> dict[str, Any]:
    def check() -> dict[str, Any] | None:
        m = mission(gcs, mid)
        return m if all(v["phase"] in phases for v in m["vehicles"]) else None

    return gcs.poll(check, timeout, f"every vehicle of {mid} in {phases}", every=0.25)


def all_events(gcs: LiveGcs, mid: str, limit: int = 7) -> list[dict[str, Any]]:
    """Every event of the mission, walked page by page with the ``after``/``next`` cursor."""
    out: list[dict[str, Any]] = []
    after = 0
    for _ in range(1000):
        page = gcs.get(f"/missions/{mid}/events", params={"after": after, "limit": limit})
        assert len(page["items"]) <= limit
        out += page["items"]
        if page["next"] is None:
            return out
        assert page["next"] == page["items"][-1]["id"]
        after = page["next"]
    raise AssertionError("the event cursor never ended")


# -- 1. the whole flow ---------------------------------------------------------------------------


def test_whole_flow_over_rest(live_gcs) -> None:
    gcs = live_gcs(3)
    m = make_mission(gcs, 3)
    mid = m["id"]
    started = gcs.post(f"/missions/{mid}/start", status=202)
    assert started["state"] in ("preflight", "running") and started["flying"]
    again = gcs.http.post(f"/api/v1/missions/{mid}/start")
    assert again.status_code == 409, again.text
    assert mid in again.json()["detail"]

    done = wait_state(gcs, mid, ENDED, 120)
    assert done["state"] == "completed", all_events(gcs, mid)
    assert [v["phase"] for v in done["vehicles"]] == ["landed"] * 3
    assert not done["flying"] and done["ended_utc"] and done["started_utc"]

    cov = gcs.get(f"/missions/{mid}/coverage")
    for k in ("missed_pct", "over_sprayed_pct", "sprayed_m2", "sprayable_m2"):
        assert isinstance(cov[k], float) and math.isfinite(cov[k]), (k, cov)
    # Flown as planned: the as-applied figures stay within a few points of the plan's own
    # prediction (the planner's known gaps in an obstacle's lee are in the prediction; the
    # rest is tracking error and pump timing), and well over 80 % of the ground is sprayed.
    rep = gcs.get(f"/missions/{mid}/report")
    pred = rep["predicted"]
    notes = [e["text"] for e in all_events(gcs, mid) if e["kind"] != "transition"]
    why = (cov, pred, gcs.sim_pace(), notes)
    assert cov["sprayed_m2"] > 0.8 * cov["sprayable_m2"], why
    assert cov["missed_pct"] <= pred["missed_pct"] + 3.0, why
    assert cov["over_sprayed_pct"] <= pred["over_sprayed_pct"] + 3.0, why

    geo = gcs.get(f"/missions/{mid}/coverage.geojson")
    assert geo["type"] == "FeatureCollection"
    kinds = {f["properties"]["kind"]: f for f in geo["features"]}
    assert {"sprayed", "over_sprayed", "missed"} <= set(kinds)
    for f in geo["features"]:
        assert f["type"] == "Feature" and f["geometry"]["type"] in ("Polygon", "MultiPolygon")
    sprayed = kinds["sprayed"]["geometry"]["coordinates"]
    assert sprayed, "the sprayed layer is empty"
    lat0, lon0 = gcs.fleet.config.home_of(0)
    ring = sprayed[0][0] if kinds["sprayed"]["geometry"]["type"] == "MultiPolygon" else sprayed[0]
    assert all(abs(lon - lon0) < 0.01 and abs(lat - lat0) < 0.01 for lon, lat in ring)

    png = gcs.http.get(f"/api/v1/missions/{mid}/coverage.png")
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    assert png.content[:8] == b"\x89PNG\r\n\x1a\n"
    west, south, east, north = (float(b) for b in png.headers["X-Bounds"].split(","))
    assert west < lon0 < east and south < lat0 < north

    assert rep["final"] and rep["state"] == "completed"
    assert rep["missed_pct"] == pytest.approx(cov["missed_pct"])
    assert rep["over_sprayed_pct"] == pytest.approx(cov["over_sprayed_pct"])
    assert 0.0 < rep["deviation"]["max_m"] < 1.5, rep["deviation"]
    assert rep["operation_time_s"] > 0
    assert set(rep["paper"]) >= {"missed_pct", "over_sprayed_pct", "max_deviation_m"}
    assert rep["phases"] == ["landed"] * 3

    # No tank telemetry, as on PX4: the level is the service's estimate from the fill and the
    # pump it commanded (the plan's liquid, flown), and the simulator's own tanks lost about
    # as much (less where an overloaded host kept the simulator under its speed-up)
    assert [s["sorties"] for s in done["sorties"]] == [1, 1, 1], done["sorties"]
    assert done["left"] is None and rep["left"] is None
    fleet = gcs.fleet.snapshot()
    for v, snap, planned in zip(vehicles(gcs), fleet, done["sorties"], strict=True):
        assert v["tank_source"] == "estimated", v
        used, sim_used = FILL_L - v["tank_l"], FILL_L - snap["tank_l"]
        why = (v, snap, planned, gcs.sim_pace())
        assert used == pytest.approx(planned["liquid_l"], rel=0.1), why
        assert sim_used > 0.3 and sim_used == pytest.approx(used, rel=0.4), why

    events = all_events(gcs, mid)
    ids = [e["id"] for e in events]
    assert len(ids) == len(set(ids)) and ids == sorted(ids)
    one_page = gcs.get(f"/missions/{mid}/events", params={"limit": 1000})
    assert [e["id"] for e in one_page["items"]] == ids and one_page["next"] is None
    texts = [e["text"] for e in events]
    assert "mission running" in texts and "mission completed" in texts, texts

    tlog = done["tlog_path"]
    assert tlog, done
    log = mavutil.mavlink_connection(tlog)
    src: Counter[int] = Counter()
    while (msg := log.recv_match()) is not None:
        src[msg.get_srcSystem()] += 1
    log.close()
    sys_ids = [ep.sys_id for ep in gcs.fleet.endpoints]
    assert src[GCS_SYS] > 100 and all(src[s] > 100 for s in sys_ids), src


# -- 2. the telemetry WebSocket ------------------------------------------------------------------


def frames(ws: ClientConnection, seconds: float) -> list[dict[str, Any]]:
    """Every message received within ``seconds``."""
    out = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            out.append(json.loads(ws.recv(timeout=left)))
        except TimeoutError:
            break
    return out


def next_event(
    ws: ClientConnection, mid: str, match: Callable[[dict[str, Any]], bool], timeout: float = 60
) -> dict[str, Any]:
    """The next ``event`` message of mission ``mid`` that ``match``es (telemetry skipped)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = json.loads(ws.recv(timeout=left))
        except TimeoutError:
            break
        if msg["type"] == "event" and msg["mission"] == mid and match(msg):
            return msg
    raise AssertionError(f"no matching event of mission {mid} within {timeout} s")


def test_telemetry_websocket(live_gcs) -> None:
    gcs = live_gcs(2)
    ids = {v["id"] for v in gcs.get("/vehicles")}

    # no key sent: closed with 4401 once the service stops waiting for one (5 s)
    t0 = time.monotonic()
    with connect(gcs.ws_url, open_timeout=5) as silent, pytest.raises(ConnectionClosed) as closed:
        silent.recv(timeout=8)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4401
    assert time.monotonic() - t0 < 6.5

    with connect(gcs.ws_url, open_timeout=5) as wrong:
        wrong.send(json.dumps({"api_key": "nope"}))
        with pytest.raises(ConnectionClosed) as closed:
            wrong.recv(timeout=3)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 4401

    # two clients at once, each with its own frames at ≤ 10 Hz

    with connect(gcs.ws_url, open_timeout=5) as a, connect(gcs.ws_url, open_timeout=5) as b:
        for ws in (a, b):
            ws.send(json.dumps({"api_key": "farm-key"}))
            first = json.loads(ws.recv(timeout=5))
            assert first["type"] == "hello" and {v["id"] for v in first["vehicles"]} == ids
        tel = [f for f in frames(a, 2.0) if f["type"] == "telemetry"]
        assert 2 <= len(tel) <= 25, len(tel)
        for f in tel:
            assert {v["id"] for v in f["vehicles"]} == ids
            assert all(v["connected"] and v["lat"] is not None for v in f["vehicles"])
        # b was not read meanwhile: its own queue kept its frames, ≤ 10 Hz as well
        tel_b = [f for f in frames(b, 0.3) if f["type"] == "telemetry"]
        assert 2 <= len(tel_b) <= 28, len(tel_b)

        # a mission's events reach every client, its final transition included
        mid = make_mission(gcs, 2)["id"]
        gcs.post(f"/missions/{mid}/start", status=202)
        first_event = next_event(a, mid, lambda e: True)
        assert first_event["kind"] == "transition", first_event
        gcs.post(f"/missions/{mid}/abort", status=202)
        assert next_event(b, mid, lambda e: e["text"] == "mission aborted")
        assert next_event(a, mid, lambda e: e["text"] == "mission aborted")
    assert mission(gcs, mid)["state"] == "aborted"
    gcs.poll(lambda: "gcs_ws_clients 0" in gcs.http.get("/metrics").text, 5, "clients gone")


# -- 3. operator commands ------------------------------------------------------------------------


def vehicles(gcs: LiveGcs) -> list[dict[str, Any]]:
    return gcs.get("/vehicles")


def test_pause_resume_rtl_abort(live_gcs) -> None:
    gcs = live_gcs(2)
    mid = make_mission(gcs, 2)["id"]
    gcs.post(f"/missions/{mid}/start", status=202)
    wait_phases(gcs, mid, ("spraying",), 60)

    m = gcs.post(f"/missions/{mid}/pause", status=202)
    assert m["state"] == "paused"
    gcs.poll(lambda: all(v["mode"] == "HOLD" for v in vehicles(gcs)), 10, "every vehicle in HOLD")
    assert mission(gcs, mid)["state"] == "paused"
    again = gcs.http.post(f"/api/v1/missions/{mid}/pause")
    assert again.status_code == 409, again.text

    m = gcs.post(f"/missions/{mid}/resume", status=202)
    assert m["state"] == "running"
    gcs.poll(lambda: all(v["mode"] == "OFFBOARD" for v in vehicles(gcs)), 10, "offboard again")

    m = gcs.post(f"/missions/{mid}/vehicles/1/rtl", status=202)
    assert m["vehicles"][1]["phase"] in ("returning", "landed"), m["vehicles"]
    assert m["vehicles"][0]["phase"] == "spraying"
    (bp,) = [b for b in m["breakpoints"] if b["vehicle"] == 1]
    assert bp["reason"] == "operator RTL" and bp["remaining"] and bp["mission_time"] > 0
    gcs.poll(lambda: vehicles(gcs)[1]["mode"] in ("RTL", "LAND"), 10, "vehicle 1 returning")

    m = gcs.post(f"/missions/{mid}/abort", status=202)
    done = wait_state(gcs, mid, ENDED, 60)
    assert done["state"] == "aborted"
    gcs.poll(lambda: not any(v["armed"] for v in vehicles(gcs)), 60, "every vehicle disarmed")
    texts = [e["text"] for e in all_events(gcs, mid)]
    for what in ("pause", "resume", "rtl", "abort"):
        assert f"operator: {what}" in texts, texts


# -- 4. service restart mid-mission --------------------------------------------------------------


def test_restart_mid_mission_then_resume(live_gcs) -> None:
    gcs = live_gcs(2)
    mid = make_mission(gcs, 2)["id"]
    gcs.post(f"/missions/{mid}/start", status=202)
    wait_phases(gcs, mid, ("spraying",), 60)
    gcs.poll(
        lambda: all(b["mission_time"] > 5 for b in mission(gcs, mid)["breakpoints"]),
        30,
        "progress recorded",
    )
    gcs.stop_server()
    # no setpoints any more: each vehicle's offboard-loss failsafe brings it home
    gcs.poll(
        lambda: not any(s["armed"] for s in gcs.fleet.snapshot()), 90, "vehicles home, disarmed"
    )
    for s in gcs.fleet.snapshot():
        assert math.dist(s["enu_true"][:2], s["home_enu"][:2]) < 2.0, s

    gcs.start_server()
    gcs.wait_connected()
    m = mission(gcs, mid)
    assert m["state"] == "interrupted" and not m["flying"]
    said = [e for e in all_events(gcs, mid) if "service restarted" in e["text"]]
    assert len(said) == 1 and said[0]["kind"] == "transition", said
    bps = {b["vehicle"]: b for b in m["breakpoints"]}
    assert set(bps) == {0, 1}
    assert all(b["remaining"] and b["mission_time"] > 5 for b in bps.values()), bps

    m = gcs.post(f"/missions/{mid}/resume", status=202)
    assert m["flying"] and m["state"] in ("preflight", "running")
    done = wait_state(gcs, mid, ENDED, 120)
    assert done["state"] == "completed", all_events(gcs, mid)[-10:]
    assert [v["phase"] for v in done["vehicles"]] == ["landed", "landed"]
    # the rest was flown from each vehicle's recorded progress, not from the start
    texts = [e["text"] for e in all_events(gcs, mid)]
    (restarted,) = [t for t in texts[texts.index(said[0]["text"]) :] if "plan started" in t]
    taus = json.loads(restarted.rsplit("τ = ", 1)[1])
    assert taus == pytest.approx([bps[0]["mission_time"], bps[1]["mission_time"]], abs=0.01)
    # the report covers both flights: the as-applied map was carried over the restart
    rep = gcs.get(f"/missions/{mid}/report")
    assert rep["final"] and rep["state"] == "completed" and rep["operation_time_s"] > 0
    assert rep["sprayed_m2"] > 0.8 * rep["sprayable_m2"], (rep, gcs.sim_pace())
    # the new process knew no tank: each estimate was given back from the recorded progress
    restored = [t for t in texts if "tank estimate restored" in t]
    assert len(restored) == 2, texts
    assert all(b["tank_source"] == "estimated" and b["tank_l"] < FILL_L for b in bps.values())


# -- 5. a vehicle that is not there --------------------------------------------------------------


def test_start_with_unconnected_vehicle_is_409(live_gcs) -> None:
    gcs = live_gcs(2, absent=1)
    h = gcs.health()
    assert h["vehicles_configured"] == 3 and h["vehicles_connected"] == 2
    m = make_mission(gcs, 3)
    r = gcs.http.post(f"/api/v1/missions/{m['id']}/start")
    assert r.status_code == 409, r.text
    assert "drone3" in r.json()["detail"] and "not connected" in r.json()["detail"]
    assert mission(gcs, m["id"])["state"] == "created"
    assert not any(s["armed"] for s in gcs.fleet.snapshot())


# -- 6. abort before anyone is airborne ----------------------------------------------------------


def test_abort_during_takeoff_ends_aborted_on_the_ground(live_gcs) -> None:
    gcs = live_gcs(2)
    mid = make_mission(gcs, 2)["id"]
    gcs.post(f"/missions/{mid}/start", status=202)

    def taking_off() -> bool:
        return any(v["phase"] == "takeoff" for v in mission(gcs, mid)["vehicles"])

    gcs.poll(taking_off, 20, "a vehicle taking off", every=0.05)
    gcs.post(f"/missions/{mid}/abort", status=202)
    done = wait_state(gcs, mid, ENDED, 60)
    assert done["state"] == "aborted", all_events(gcs, mid)
    assert [v["phase"] for v in done["vehicles"]] == ["aborted", "aborted"]
    # ended means down: nothing is armed once the mission reports its end
    assert not any(s["armed"] for s in gcs.fleet.snapshot()), gcs.fleet.snapshot()
