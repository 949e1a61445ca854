"""Security and bad input at the REST edge (issue #6), in-process without vehicles.

- Auth matrix over every HTTP route under ``/api/v1`` taken from the app's own route table: no
  key or an unknown key → 401, both header forms accepted, ``farm-system`` refused (403) only
  where the route needs ``operate``. A route added without auth fails here.
- Keys never reach a log record, a response or the database.
- Every refused input gets a 4xx whose body names the offending place, nothing is half-written
  (fields, plans, missions and obstacles are counted before and after) and ``/health`` still
  answers. A few happy paths pin down that the same inputs, made valid, are accepted.
"""

from __future__ import annotations

import json
import logging
import re
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient

from gcs.api.app import create_app
from gcs.config import Settings
from gcs.geo import LocalFrame

API = "/api/v1"
OP_KEY = "op-7Qv2-secret-operator-key"
FARM_KEY = "farm-91Zx-secret-farm-system-key"
WRONG_KEY = "nobody-44Kd-not-a-configured-key"
OP = {"X-API-Key": OP_KEY}
FARM = {"X-API-Key": FARM_KEY}
JSON_CT = {"Content-Type": "application/json"}
KML_CT = {"Content-Type": "application/vnd.google-earth.kml+xml"}
MAX_BODY = 64_000

LON0, LAT0 = 114.65, 33.62
FRAME = LocalFrame(LON0, LAT0)

# Routes that fly or destroy: operator only. Every other /api/v1 route is open to farm-system
# (reads, and the create endpoints). Keep in step with the routers (gcs.api.routes_*).
OPERATE: frozenset[tuple[str, str]] = frozenset(
    {
        ("DELETE", f"{API}/fields/{{field_id}}"),
        ("POST", f"{API}/missions/{{mission_id}}/start"),
        ("POST", f"{API}/missions/{{mission_id}}/pause"),
        ("POST", f"{API}/missions/{{mission_id}}/resume"),
        ("POST", f"{API}/missions/{{mission_id}}/abort"),
        ("POST", f"{API}/missions/{{mission_id}}/vehicles/{{index}}/rtl"),
        ("POST", f"{API}/missions/{{mission_id}}/vehicles/{{index}}/resume"),
    }
)
CREATE: frozenset[tuple[str, str]] = frozenset(
    {
        ("POST", f"{API}/fields"),
        ("POST", f"{API}/fields/kml"),
        ("POST", f"{API}/fields/{{field_id}}/obstacles"),
        ("POST", f"{API}/plans"),
        ("POST", f"{API}/missions"),
        # the farm system may end a mission waiting for refills and give a vehicle's fill
        ("POST", f"{API}/missions/{{mission_id}}/finish"),
        ("POST", f"{API}/vehicles/{{vehicle_id}}/tank"),
    }
)


# -- helpers -----------------------------------------------------------------------------------


def settings_for(tmp: Path, **over: Any) -> Settings:
    """Settings for an in-process app; everything the environment could set is given."""
    base: dict[str, Any] = {
        "database_url": f"sqlite:///{tmp}/t.db",
        "data_dir": tmp,
        "vehicles": [],
        "vehicle_urls": "",
        "api_keys": {OP_KEY: "operator", FARM_KEY: "farm-system"},
        "auth_required": True,
        "max_body_bytes": MAX_BODY,
    }
    return Settings(**{**base, **over})


def http_routes(app: FastAPI) -> list[tuple[str, str]]:
    """(method, path) of every HTTP route under /api/v1, from the app's route table."""
    try:  # FastAPI ≥ 0.16x keeps included routers unflattened in app.routes
        from fastapi.routing import iter_route_contexts

        pairs = [(rc.original_route, rc.path) for rc in iter_route_contexts(app.routes)]
    except ImportError:
        pairs = [(r, getattr(r, "path", "")) for r in app.routes]
    out = {
        (m, path)
        for route, path in pairs
        if isinstance(route, APIRoute) and path.startswith(f"{API}/")
        for m in route.methods
    }
    return sorted(out)


ROUTES = http_routes(create_app(settings_for(Path("/nonexistent"))))


def url_of(path: str) -> str:
    """A concrete URL for a route: every path parameter "0" (no such id; drone/index 0)."""
    return re.sub(r"\{[^}]+\}", "0", path)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ll(x: float, y: float) -> list[float]:
    """[lon, lat] of the point x m east, y m north of (LON0, LAT0)."""
    lon, lat = FRAME.to_lonlat(x, y)
    return [float(lon), float(lat)]


def ring(*xy: tuple[float, float]) -> list[list[float]]:
    """A closed lon/lat ring from local metres."""
    pts = [ll(x, y) for x, y in xy]
    return [*pts, pts[0]]


RECT = ((0, 0), (60, 0), (60, 40), (0, 40))
LOCAL_FIELD = {
    "name": "paddock",
    "local": {"origin": {"lon": LON0, "lat": LAT0}, "exterior": [list(p) for p in RECT]},
}
POLYGON = {"type": "Polygon", "coordinates": [ring(*RECT)]}


def detail_text(body: dict[str, Any]) -> str:
    d = body["detail"]
    return d if isinstance(d, str) else json.dumps(d)


def refused(r: Any, status: int | tuple[int, ...], *names: str, location: str | None = None):
    """Assert a 4xx Problem body; ``names`` must appear in its detail, ``location`` exactly."""
    statuses = (status,) if isinstance(status, int) else status
    assert r.status_code in statuses, (r.status_code, r.text)
    body = r.json()
    assert isinstance(body, dict) and "detail" in body, body
    text = detail_text(body)
    for name in names:
        assert name in text, (name, body)
    if location is not None:
        assert body.get("location") == location, body
    return body


def counts(c: TestClient) -> tuple[int, int, int, tuple[int, ...]]:
    """Fields, plans, missions and each field's obstacles, as the API lists them."""
    fields = c.get(f"{API}/fields", headers=OP, params={"limit": 1000}).json()
    plans = c.get(f"{API}/plans", headers=OP).json()
    missions = c.get(f"{API}/missions", headers=OP).json()
    obstacles = tuple(len(f["obstacles"]) for f in fields["items"])
    return fields["total"], len(plans), len(missions), obstacles


@contextmanager
def nothing_written(c: TestClient) -> Iterator[None]:
    """The block's requests leave the store as it was, and the service keeps serving."""
    before = counts(c)
    yield
    assert counts(c) == before
    h = c.get("/health")
    assert h.status_code == 200 and h.json()["status"] == "ok", h.text


def new_field(c: TestClient, spec: dict[str, Any] | None = None) -> dict[str, Any]:
    r = c.post(f"{API}/fields", json=spec or LOCAL_FIELD, headers=OP)
    assert r.status_code == 201, r.text
    return r.json()


def new_plan(c: TestClient, field_id: str, **params: Any) -> dict[str, Any]:
    r = c.post(f"{API}/plans", json={"field_id": field_id, "params": params}, headers=OP)
    assert r.status_code == 201, r.text
    return r.json()


@pytest.fixture
def api(tmp_path: Path) -> Iterator[TestClient]:
    """The app with no vehicles, its lifespan running (the store open)."""
    with TestClient(create_app(settings_for(tmp_path))) as c:
        yield c


@pytest.fixture
def fleet_api(tmp_path: Path) -> Iterator[TestClient]:
    """The app with two vehicles configured (drone1, drone2) on ports where nothing runs."""
    urls = [f"udpin://127.0.0.1:{free_udp_port()}" for _ in range(2)]
    with TestClient(create_app(settings_for(tmp_path, vehicles=urls))) as c:
        yield c


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    """One app for the refusals: each test checks its own requests left nothing behind."""
    with TestClient(create_app(settings_for(tmp_path_factory.mktemp("shared")))) as c:
        yield c


@pytest.fixture(scope="module")
def shared_fid(shared: TestClient) -> str:
    """A local-metres field in ``shared``."""
    return new_field(shared)["id"]


@pytest.fixture(scope="module")
def shared_geo_fid(shared: TestClient) -> str:
    """A lon/lat field in ``shared``, without obstacles."""
    return new_field(shared, {"type": "Polygon", "coordinates": [ring(*RECT)]})["id"]


@pytest.fixture(scope="module")
def matrix_client(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with TestClient(create_app(settings_for(tmp_path_factory.mktemp("auth")))) as c:
        yield c


# -- 1. auth matrix ----------------------------------------------------------------------------


def test_route_table_matches_the_role_mapping() -> None:
    """The mapping names real routes, and the table holds the routes this file is about."""
    table = set(ROUTES)
    assert table >= OPERATE, OPERATE - table
    assert table >= CREATE, CREATE - table
    assert len(table) >= 25
    writes = {(m, p) for m, p in table if m != "GET"}
    obstacle_delete = ("DELETE", f"{API}/fields/{{field_id}}/obstacles/{{obstacle_id}}")
    unknown_writes = writes - OPERATE - CREATE - {obstacle_delete}
    assert not unknown_writes, f"decide read/create/operate for {unknown_writes}"


@pytest.mark.parametrize(("method", "path"), ROUTES, ids=[f"{m} {p}" for m, p in ROUTES])
def test_no_key_or_unknown_key_is_401(matrix_client: TestClient, method: str, path: str) -> None:
    r = matrix_client.request(method, url_of(path))
    body = refused(r, 401, "X-API-Key")
    assert r.headers.get("www-authenticate") == "Bearer", r.headers
    assert "location" not in body or body["location"] is None
    for headers in ({"X-API-Key": WRONG_KEY}, {"Authorization": f"Bearer {WRONG_KEY}"}):
        r = matrix_client.request(method, url_of(path), headers=headers)
        refused(r, 401, "unknown API key")
        assert WRONG_KEY not in r.text
    # A scheme other than Bearer is no key at all.
    r = matrix_client.request(method, url_of(path), headers={"Authorization": f"Basic {OP_KEY}"})
    refused(r, 401, "X-API-Key")


@pytest.mark.parametrize(("method", "path"), ROUTES, ids=[f"{m} {p}" for m, p in ROUTES])
def test_roles(matrix_client: TestClient, method: str, path: str) -> None:
    """Both header forms; farm-system is refused exactly the operate routes; operator none."""
    operate = (method, path) in OPERATE
    for key, role in ((FARM_KEY, "farm-system"), (OP_KEY, "operator")):
        for headers in ({"X-API-Key": key}, {"Authorization": f"Bearer {key}"}):
            r = matrix_client.request(method, url_of(path), headers=headers)
            assert r.status_code < 500, r.text
            if operate and role == "farm-system":
                refused(r, 403, "farm-system", "operator")
                assert key not in r.text
            else:
                assert r.status_code not in (401, 403), (role, headers, r.text)


@pytest.mark.parametrize("path", ["/health", "/metrics"])
def test_health_and_metrics_need_no_key(matrix_client: TestClient, path: str) -> None:
    r = matrix_client.get(path)
    assert r.status_code == 200, r.text


def test_auth_not_required_needs_no_key(tmp_path: Path) -> None:
    with TestClient(create_app(settings_for(tmp_path, auth_required=False, api_keys={}))) as c:
        for method, path in ROUTES:
            r = c.request(method, url_of(path))
            assert r.status_code not in (401, 403), (method, path, r.text)
            assert r.status_code < 500, (method, path, r.text)
        assert c.post(f"{API}/fields", json=LOCAL_FIELD).status_code == 201


def test_auth_settings_from_the_environment(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """GCS_API_KEYS and GCS_AUTH_REQUIRED as an operator sets them."""
    env_key = "env-farm-6Tq1-key"
    monkeypatch.setenv("GCS_API_KEYS", json.dumps({env_key: "farm-system"}))
    monkeypatch.setenv("GCS_AUTH_REQUIRED", "true")
    common = {"database_url": f"sqlite:///{tmp_path}/t.db", "data_dir": tmp_path,
              "vehicles": [], "vehicle_urls": ""}  # fmt: skip
    with TestClient(create_app(Settings(**common))) as c:
        assert c.get(f"{API}/fields", headers={"X-API-Key": env_key}).status_code == 200
        refused(c.delete(f"{API}/fields/x", headers={"X-API-Key": env_key}), 403)
        refused(c.get(f"{API}/fields"), 401)
    monkeypatch.setenv("GCS_AUTH_REQUIRED", "false")
    with TestClient(create_app(Settings(**common))) as c:
        assert c.get(f"{API}/fields").status_code == 200
        refused(c.delete(f"{API}/fields/x"), 404, "'x'")


def test_no_key_configured_refuses_everything(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.WARNING)
    with TestClient(create_app(settings_for(tmp_path, api_keys={}))) as c:
        for method, path in ROUTES:
            for headers in ({}, OP):
                r = c.request(method, url_of(path), headers=headers)
                refused(r, 401, "GCS_API_KEYS")
        assert c.get("/health").status_code == 200
    assert any("GCS_API_KEYS" in rec.getMessage() for rec in caplog.records)


def test_websocket_wants_a_key_first(api: TestClient) -> None:
    with api.websocket_connect(f"{API}/ws/telemetry") as ws:
        ws.send_json({"api_key": WRONG_KEY})
        msg = ws.receive()
    assert msg["type"] == "websocket.close" and msg["code"] == 4401, msg
    assert WRONG_KEY not in str(msg)
    with api.websocket_connect(f"{API}/ws/telemetry") as ws:
        ws.send_json({"api_key": FARM_KEY})
        assert ws.receive_json()["type"] == "hello"


# -- 2. keys stay out of logs, bodies and the database -----------------------------------------


def test_keys_never_logged_echoed_or_stored(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.DEBUG)  # the root logger: every logger that propagates
    for name in ("gcs", "httpx", "sqlalchemy", "sqlalchemy.engine", "fastapi", "uvicorn"):
        caplog.set_level(logging.DEBUG, logger=name)
    responses = []
    with TestClient(create_app(settings_for(tmp_path))) as c:
        bearer_farm = {"Authorization": f"Bearer {FARM_KEY}"}
        fid = new_field(c)["id"]
        responses += [
            c.get(f"{API}/fields", headers=OP),
            c.get(f"{API}/fields/{fid}", headers=bearer_farm),
            c.post(f"{API}/plans", json={"field_id": fid, "params": {"drones": 1}}, headers=OP),
            c.delete(f"{API}/fields/{fid}", headers=FARM),  # 403
            c.get(f"{API}/fields", headers={"X-API-Key": WRONG_KEY}),  # 401
            c.get(f"{API}/fields", headers={"Authorization": f"Bearer {WRONG_KEY}"}),
            c.post(f"{API}/fields", content=b"{bad json", headers={**OP, **JSON_CT}),
            c.post(f"{API}/plans", json={"field_id": "nope"}, headers=bearer_farm),  # 404
            c.get("/health", headers=OP),
            c.get("/metrics", headers=OP),
        ]
        with c.websocket_connect(f"{API}/ws/telemetry") as ws:
            ws.send_json({"api_key": OP_KEY})
            assert ws.receive_json()["type"] == "hello"
    assert [r.status_code for r in responses[:6]] == [200, 200, 201, 403, 401, 401]
    assert len(caplog.records) >= len(responses)  # the log is seen at all (httpx, sqlalchemy)
    for rec in caplog.records:
        text = " ".join([rec.getMessage(), repr(rec.args), rec.exc_text or "", rec.name])
        for secret in (OP_KEY, FARM_KEY, WRONG_KEY):
            assert secret not in text, (secret, rec.name, rec.getMessage()[:300])
    assert OP_KEY not in caplog.text and FARM_KEY not in caplog.text
    for r in responses:
        for secret in (OP_KEY, FARM_KEY, WRONG_KEY):
            assert secret not in r.text, (secret, r.request.url, r.text[:300])
            assert all(secret not in v for v in r.headers.values())
    db = (tmp_path / "t.db").read_bytes()
    assert OP_KEY.encode() not in db and FARM_KEY.encode() not in db


# -- 3. bad input: a 4xx naming the place, nothing half-written, still serving -----------------


@pytest.mark.parametrize(
    "path", [f"{API}/fields", f"{API}/plans", f"{API}/missions", f"{API}/fields/{{fid}}/obstacles"]
)
@pytest.mark.parametrize(
    "raw", [b'{"local": ', b"{'single': 'quotes'}", b"\xff\xfe{}", b"\xab\xaa"]
)
def test_malformed_json(shared: TestClient, shared_fid: str, path: str, raw: bytes) -> None:
    with nothing_written(shared):
        r = shared.post(path.format(fid=shared_fid), content=raw, headers={**OP, **JSON_CT})
        body = refused(r, (400, 422))
        assert body.get("location") == "body", body
        assert re.search("json|body", detail_text(body), re.IGNORECASE), body


@pytest.mark.parametrize(
    ("doc", "location", "names"),
    [
        pytest.param(
            {"type": "Polygon", "coordinates": [ring((0, 0), (50, 50), (50, 0), (0, 50))]},
            "coordinates[0]",
            ["self-intersects", "edges cross", "lon 114.65"],
            id="bowtie",
        ),
        pytest.param(
            {
                "geometry": {
                    "type": "Polygon",
                    "coordinates": [ring((0, 0), (50, 50), (50, 0), (0, 50))],
                }
            },
            "geometry.coordinates[0]",
            ["self-intersects"],
            id="bowtie-in-spec",
        ),
        pytest.param(
            {"type": "Polygon", "coordinates": [ring((0, 0), (50, 0))]},
            "coordinates[0]",
            ["2 distinct vertices", "at least 3"],
            id="two-vertices",
        ),
        pytest.param(
            {"type": "Polygon", "coordinates": [[ll(0, 0), [LON0, 95.0], ll(50, 50), ll(0, 0)]]},
            "coordinates[0][1]",
            ["latitude 95.0", "[-90, 90]"],
            id="lat-out-of-range",
        ),
        pytest.param(
            {"type": "Polygon", "coordinates": [[ll(0, 0), [200.0, LAT0], ll(50, 50), ll(0, 0)]]},
            "coordinates[0][1]",
            ["longitude 200.0"],
            id="lon-out-of-range",
        ),
        pytest.param(
            {"type": "Polygon", "coordinates": [ring(*RECT), ring((70, 5), (80, 5), (80, 10))]},
            "coordinates[1]",
            ["hole 1", "outside"],
            id="hole-outside",
        ),
        pytest.param(
            {"type": "Point", "coordinates": ll(0, 0)},
            "type",
            ["Polygon", "'Point'"],
            id="not-polygonal",
        ),
        pytest.param(
            {**LOCAL_FIELD, "obstacles": [{"kind": "tree", "center": [30, 20], "radius": 100}]},
            "obstacles[0]",
            ["obstacles cover", "% of the field"],
            id="obstacles-cover-all",
        ),
        pytest.param(
            {**LOCAL_FIELD, "obstacles": [{"kind": "tree", "center": [30, 20], "radius": -2}]},
            "obstacles[0].radius",
            ["greater than 0"],
            id="obstacle-negative-radius",
        ),
        pytest.param(
            {**LOCAL_FIELD, "obstacles": [{"kind": "ufo", "center": [30, 20], "radius": 2}]},
            "obstacles[0].kind",
            ["tree"],
            id="obstacle-unknown-kind",
        ),
        pytest.param(
            {"local": {**LOCAL_FIELD["local"], "exterior": [[0, 0], [1, 0]]}},
            "local.exterior",
            ["distinct vertices"],
            id="local-two-vertices",
        ),
        pytest.param(
            {**LOCAL_FIELD, "sensitive_edges": [{"name": "stream", "line": [[0, 40], [0, 40]]}]},
            "sensitive_edges[0].line",
            ["two distinct points"],
            id="sensitive-edge-one-point",
        ),
        pytest.param(
            {**LOCAL_FIELD, "sensitive_edges": [{"line": [[0, 40], [50, 40]], "buffer_m": -1}]},
            "sensitive_edges[0].buffer_m",
            ["greater than 0"],
            id="sensitive-edge-negative-buffer",
        ),
        pytest.param({"name": "x"}, "geometry", ["exactly one"], id="no-geometry"),
        pytest.param({**LOCAL_FIELD, "name": "n" * 300}, "name", ["200"], id="long-name"),
        pytest.param({**LOCAL_FIELD, "name": 7}, "name", ["string"], id="name-not-text"),
        pytest.param({**LOCAL_FIELD, "colour": "red"}, "colour", ["Extra"], id="unknown-key"),
    ],
)
def test_bad_field(
    shared: TestClient, doc: dict[str, Any], location: str, names: list[str]
) -> None:
    with nothing_written(shared):
        r = shared.post(f"{API}/fields", json=doc, headers=OP)
        body = refused(r, 422, *names, location=location)
        assert detail_text(body).startswith(f"{location}: "), body


def test_a_sensitive_edge_is_kept_and_its_buffer_planned_for_the_wind(shared: TestClient) -> None:
    north = RECT[2][1]
    edge = {"name": "stream", "line": [[0, north], [RECT[1][0], north]], "buffer_m": 5.0}
    r = shared.post(f"{API}/fields", json={**LOCAL_FIELD, "sensitive_edges": [edge]}, headers=OP)
    assert r.status_code == 201, r.text
    fld = r.json()
    assert fld["geojson"]["properties"]["sensitive_edges"][0]["name"] == "stream"
    assert fld["sprayable_area_m2"] < fld["area_m2"]  # the buffer, the wind unknown
    out = {}
    for wind in (0.0, 180.0):  # from the north: the stream upwind; from the south: downwind
        body = {"field_id": fld["id"], "params": {"drones": 2, "wind_from_deg": wind}}
        p = shared.post(f"{API}/plans", json=body, headers=OP)
        assert p.status_code == 201, p.text
        full = shared.get(f"{API}/plans/{p.json()['id']}/full", headers=OP)
        assert full.status_code == 200, full.text
        out[wind] = full.json()
    for doc in out.values():
        assert doc["sensitive_edges"][0]["normals"] == [[0.0, 1.0]], doc["sensitive_edges"]
    assert out[0.0]["metrics"]["sprayable_area_m2"] > out[180.0]["metrics"]["sprayable_area_m2"]


@pytest.mark.parametrize("token", [b"NaN", b"Infinity", b"-Infinity"])
def test_non_finite_coordinates(shared: TestClient, token: bytes) -> None:
    ring_ = [ll(0, 0), ["TOKEN", LAT0], ll(50, 0), ll(50, 40), ll(0, 0)]
    raw = json.dumps({"type": "Polygon", "coordinates": [ring_]}).encode()
    raw = raw.replace(b'"TOKEN"', token)  # JSON has no such token; Python's parser takes it
    with nothing_written(shared):
        r = shared.post(f"{API}/fields", content=raw, headers={**OP, **JSON_CT})
        refused(r, 422, "finite", location="coordinates[0][1]")


def test_huge_field_names_its_area_and_the_cap(shared: TestClient) -> None:
    side = 3000.0  # 900 ha > the 500 ha default cap
    doc = {"type": "Polygon", "coordinates": [ring((0, 0), (side, 0), (side, side), (0, side))]}
    with nothing_written(shared):
        body = refused(shared.post(f"{API}/fields", json=doc, headers=OP), 422, "exceeds the cap")
    text = detail_text(body)
    area = re.search(r"field area ([\d.]+) ha", text)
    assert area and abs(float(area.group(1)) - 900.0) < 1.0, text
    assert "200.00 ha" in text and "2,000,000 m²" in text, text


def test_unknown_ids_are_404_naming_the_id(api: TestClient) -> None:
    fid = new_field(api)["id"]
    with nothing_written(api):
        for url in (
            f"{API}/fields/ghost-field",
            f"{API}/plans/ghost-plan",
            f"{API}/plans/ghost-plan/full",
            f"{API}/plans/ghost-plan/drones/0/qgc.plan",
            f"{API}/missions/ghost-mission",
            f"{API}/missions/ghost-mission/events",
            f"{API}/missions/ghost-mission/report",
            f"{API}/missions/ghost-mission/coverage",
        ):
            ghost = url.split("/")[4]
            refused(api.get(url, headers=OP), 404, repr(ghost))
        refused(api.delete(f"{API}/fields/ghost-field", headers=OP), 404, "'ghost-field'")
        r = api.post(f"{API}/fields/ghost-field/obstacles", json={"center": ll(1, 1), "radius": 1},
                     headers=OP)  # fmt: skip
        refused(r, 404, "'ghost-field'")
        r = api.delete(f"{API}/fields/{fid}/obstacles/ghost-ob", headers=OP)
        refused(r, 404, "'ghost-ob'", repr(fid))
        r = api.post(f"{API}/plans", json={"field_id": "ghost-field"}, headers=OP)
        refused(r, 404, "'ghost-field'", location="field_id")
        r = api.post(f"{API}/missions", json={"plan_id": "ghost-plan", "vehicle_ids": ["d"]},
                     headers=OP)  # fmt: skip
        refused(r, 404, "'ghost-plan'", location="plan_id")
        verbs = ("start", "pause", "resume", "abort", "finish", "vehicles/0/rtl",
                 "vehicles/0/resume")  # fmt: skip
        for verb in verbs:
            r = api.post(f"{API}/missions/ghost-mission/{verb}", headers=OP)
            refused(r, 404, "'ghost-mission'")
        r = api.post(f"{API}/vehicles/ghost-drone/tank", json={"fill_l": 5}, headers=OP)
        refused(r, 404, "'ghost-drone'", location="vehicle_id")


@pytest.mark.parametrize(
    ("params", "location"),
    [
        ({"drones": 0}, "params.drones"),
        ({"speed": -1}, "params.speed"),
        ({"drones": 0, "speed": -1}, "params.drones"),
        ({"speed": 0.01}, "params.speed"),  # would run for minutes: refused before planning
        ({"max_accel": 1e-6}, "params.max_accel"),
        ({"dt": 1e-6}, "params.dt"),
        ({"spray_radius": 0}, "params.spray_radius"),
        ({"apf_preset": "fancy"}, "params.apf_preset"),
        ({"warp": 9}, "params.warp"),
        ({"apf": {"a1": -1}}, "params.apf.a1"),
        ({"swath_overlap_m": -0.1}, "params.swath_overlap_m"),
    ],
)
def test_plan_params_out_of_range(
    shared: TestClient, shared_fid: str, params: dict[str, Any], location: str
) -> None:
    with nothing_written(shared):
        r = shared.post(f"{API}/plans", json={"field_id": shared_fid, "params": params}, headers=OP)
        body = refused(r, 422, location=location)
    locs = [e["loc"] for e in body["detail"]]
    assert ["body", *location.split(".")] in locs, locs
    if params == {"drones": 0, "speed": -1}:
        assert ["body", "params", "speed"] in locs  # every error is listed


@pytest.mark.parametrize(
    "raw", [b'{"apf": {"a1": Infinity}}', b'{"speed": NaN}', b'{"apf": {"mu": NaN}}']
)
def test_plan_params_non_finite(shared: TestClient, shared_fid: str, raw: bytes) -> None:
    body = b'{"field_id": "%s", "params": %s}' % (shared_fid.encode(), raw)
    with nothing_written(shared):
        r = shared.post(f"{API}/plans", content=body, headers={**OP, **JSON_CT})
        b = refused(r, 422)
        assert b["location"].startswith("params."), b


def test_plan_too_big_to_compute_is_refused_before_planning(api: TestClient) -> None:
    side = 1000.0  # 100 ha: a valid field, but at 0.5 m/s and dt 0.02 s ~ 3e7 samples
    doc = {"local": {"origin": {"lon": LON0, "lat": LAT0},
                     "exterior": [[0, 0], [side, 0], [side, side], [0, side]]}}  # fmt: skip
    fid = new_field(api, doc)["id"]
    with nothing_written(api):
        params = {"speed": 0.5, "dt": 0.02}
        r = api.post(f"{API}/plans", json={"field_id": fid, "params": params}, headers=OP)
        refused(r, 422, "trajectory samples", "dt", location="params")


def test_planning_failure_is_422_naming_params(shared: TestClient, shared_fid: str) -> None:
    with nothing_written(shared):
        params = {"headland": 500}  # wider than the 60 m × 40 m field
        r = shared.post(f"{API}/plans", json={"field_id": shared_fid, "params": params}, headers=OP)
        refused(r, 422, "headland", location="params")
        params = {"swath_overlap_m": 2.0}  # of a 3 m swath
        r = shared.post(f"{API}/plans", json={"field_id": shared_fid, "params": params}, headers=OP)
        refused(r, 422, "overlap of 2 m is half or more of the 3 m swath", location="params")


def test_mission_vehicle_ids(fleet_api: TestClient) -> None:
    c = fleet_api
    pid = new_plan(c, new_field(c)["id"], drones=2)["id"]
    with nothing_written(c):
        cases = [
            (["drone1"], "vehicle_ids", ["2 drones", "1 vehicle ids"]),
            (["drone1", "drone2", "drone1"], "vehicle_ids", ["2 drones", "3 vehicle ids"]),
            (["drone2", "drone2"], "vehicle_ids.1", ["'drone2'", "twice"]),
            (["drone1", "ghost"], "vehicle_ids.1", ["'ghost'", "not configured", "drone1"]),
            (["ghost", "drone1"], "vehicle_ids.0", ["'ghost'"]),
        ]
        for ids, location, names in cases:
            r = c.post(f"{API}/missions", json={"plan_id": pid, "vehicle_ids": ids}, headers=OP)
            refused(r, 422, *names, location=location)
        r = c.post(f"{API}/missions", json={"plan_id": pid, "vehicle_ids": []}, headers=OP)
        refused(r, 422, location="vehicle_ids")
        r = c.post(f"{API}/missions", json={"plan_id": pid, "vehicle_ids": ["drone1", "drone2"],
                                            "control": "warp"}, headers=OP)  # fmt: skip
        refused(r, 422, location="control")


def test_mission_tank_fill_is_checked_against_the_plan(fleet_api: TestClient) -> None:
    """``tank_fill_l``: one value, a list in vehicle order, or an object by vehicle id; each
    ≥ 0 and at most the plan's tank; the element at fault named; an object stored as a list."""
    c = fleet_api
    pid = new_plan(c, new_field(c)["id"], drones=2, tank_capacity_l=8.0)["id"]
    ids = ["drone1", "drone2"]

    def post(fill: Any) -> Any:
        body = {"plan_id": pid, "vehicle_ids": ids, "tank_fill_l": fill}
        return c.post(f"{API}/missions", json=body, headers=OP)

    with nothing_written(c):
        cases = [
            (-1, "tank_fill_l", ["-1", "≥ 0 L"]),
            (9, "tank_fill_l", ["9 L", "tank_capacity_l 8 L"]),
            ([5, -0.5], "tank_fill_l.1", ["-0.5"]),
            ([5], "tank_fill_l", ["1 fills for 2 vehicle ids"]),
            ({"drone1": 5, "ghost": 2}, "tank_fill_l.ghost", ["'ghost'", "vehicle_ids"]),
            ({"drone2": 8.5}, "tank_fill_l.drone2", ["8.5 L", "8 L"]),
            ("lots", "tank_fill_l", ["a number of litres"]),
            ([5, "x"], "tank_fill_l", ["a number of litres"]),
            (True, "tank_fill_l", ["a number of litres"]),
        ]
        for fill, location, names in cases:
            refused(post(fill), 422, *names, location=location)
        raw = b'{"plan_id": "%s", "vehicle_ids": ["drone1", "drone2"], "tank_fill_l": NaN}'
        r = c.post(f"{API}/missions", content=raw % pid.encode(), headers={**OP, **JSON_CT})
        refused(r, 422, "nan", location="tank_fill_l")
    m = post({"drone2": 7.5}).json()
    assert m["config"]["tank_fill_l"] == [None, 7.5] and m["sorties"] is None and m["left"] is None
    assert post(8).json()["config"]["tank_fill_l"] == 8.0
    assert post([None, 0.5]).json()["config"]["tank_fill_l"] == [None, 0.5]


def test_vehicle_tank_fill_refusals(fleet_api: TestClient) -> None:
    """``POST /vehicles/{id}/tank``: the body checked (fill_l ≥ 0, finite, nothing else), an
    unknown vehicle 404, one not connected 409 (its estimate lives on its link)."""
    c = fleet_api
    with nothing_written(c):
        for body, location in (
            ({"fill_l": -1}, "fill_l"),
            ({"fill_l": "x"}, "fill_l"),
            ({}, "fill_l"),
            ({"fill_l": 101}, "fill_l"),
            ({"fill_l": 1, "litres": 2}, "litres"),
        ):
            refused(c.post(f"{API}/vehicles/drone1/tank", json=body, headers=OP), 422,
                    location=location)  # fmt: skip
        r = c.post(f"{API}/vehicles/drone1/tank", content=b'{"fill_l": Infinity}',
                   headers={**OP, **JSON_CT})  # fmt: skip
        refused(r, 422, location="fill_l")
        r = c.post(f"{API}/vehicles/drone1/tank", json={"fill_l": 5}, headers=FARM)
        refused(r, 409, "drone1", "not connected")
    v = c.get(f"{API}/vehicles", headers=OP).json()[0]
    assert v["tank_l"] is None and v["tank_source"] == "unknown"


def test_start_with_vehicle_not_connected_is_409(fleet_api: TestClient) -> None:
    c = fleet_api
    pid = new_plan(c, new_field(c)["id"], drones=1)["id"]
    r = c.post(f"{API}/missions", json={"plan_id": pid, "vehicle_ids": ["drone2"]}, headers=OP)
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    with nothing_written(c):
        for _ in range(2):  # starting twice: refused twice, the mission untouched
            r = c.post(f"{API}/missions/{mid}/start", headers=OP)
            refused(r, 409, "drone2", "not connected")
        m = c.get(f"{API}/missions/{mid}", headers=OP).json()
        assert (m["state"], m["flying"], m["started_utc"]) == ("created", False, None)
        for verb in ("pause", "resume", "abort", "finish", "vehicles/0/rtl", "vehicles/0/resume"):
            refused(c.post(f"{API}/missions/{mid}/{verb}", headers=OP), 409, "not flying")
    assert c.get(f"{API}/missions/{mid}/events", headers=OP).json()["items"] == []


def test_start_twice_is_409(api: TestClient) -> None:
    """A mission that has started once (here: its record says so) never starts again."""
    pid = new_plan(api, new_field(api)["id"], drones=1)["id"]
    mid = api.app.state.store.create_mission(pid, ["drone1"]).id
    api.app.state.store.set_mission_state(mid, "completed")
    with nothing_written(api):
        refused(api.post(f"{API}/missions/{mid}/start", headers=OP), 409, mid, "completed")
    assert api.get(f"{API}/missions/{mid}", headers=OP).json()["state"] == "completed"


def test_finish_of_an_interrupted_mission_ends_it_incomplete_with_the_share_left(
    api: TestClient,
) -> None:
    """A mission a restart interrupted, ended rather than resumed: ``incomplete`` where its
    recorded progress has a share left (the report says what), ``completed`` where none."""
    st = api.app.state.store
    pid = new_plan(api, new_field(api)["id"], drones=2)["id"]
    progress = [
        {"vehicle": 0, "mission_time": 30.0, "remaining": False, "reason": "progress"},
        {"vehicle": 1, "mission_time": 12.5, "remaining": True, "reason": "sortie done: 1 of 2"},
    ]
    mid = st.create_mission(pid, ["drone1", "drone2"]).id
    st.set_breakpoints(mid, progress)
    st.set_mission_state(mid, "interrupted")
    m = api.post(f"{API}/missions/{mid}/finish", headers=FARM)
    assert m.status_code == 202, m.text
    m = m.json()
    assert m["state"] == "incomplete" and m["ended_utc"] and not m["flying"]
    (left,) = m["left"]["open_breakpoints"]
    assert (left["vehicle_id"], left["mission_time"], left["given_up"]) == ("drone2", 12.5, True)
    rep = api.get(f"{API}/missions/{mid}/report", headers=OP).json()
    assert rep["state"] == "incomplete" and rep["left"] == m["left"]
    with nothing_written(api):  # ended: nothing more to finish
        refused(api.post(f"{API}/missions/{mid}/finish", headers=OP), 409, "not flying")
    done = st.create_mission(pid, ["drone1", "drone2"]).id
    st.set_breakpoints(done, [{**b, "remaining": False} for b in progress])
    st.set_mission_state(done, "interrupted")
    m = api.post(f"{API}/missions/{done}/finish", headers=OP).json()
    assert m["state"] == "completed" and m["left"] is None


def test_start_with_vehicle_not_configured_is_409(api: TestClient) -> None:
    """A mission made when 'ghost' was configured, started by a service that has no vehicles."""
    pid = new_plan(api, new_field(api)["id"], drones=1)["id"]
    mid = api.app.state.store.create_mission(pid, ["ghost"]).id
    with nothing_written(api):
        refused(api.post(f"{API}/missions/{mid}/start", headers=OP), 409, "'ghost'", "GCS_VEHICLES")
    assert api.get(f"{API}/missions/{mid}", headers=OP).json()["state"] == "created"


def _chunks(n: int, size: int = 4096) -> Iterator[bytes]:
    for _ in range(n):
        yield b" " * size


BODY_ROUTES = ["fields", "fields/kml", "plans", "missions", "fields/{fid}/obstacles"]


@pytest.mark.parametrize("path", [f"{API}/{p}" for p in BODY_ROUTES])
def test_body_over_the_limit_is_413(shared: TestClient, shared_fid: str, path: str) -> None:
    url = path.format(fid=shared_fid)
    big = json.dumps({**LOCAL_FIELD, "description": "x" * MAX_BODY}).encode()
    with nothing_written(shared):
        r = shared.post(url, content=big, headers={**OP, **JSON_CT})  # Content-Length
        refused(r, 413, str(MAX_BODY), location="body")
        r = shared.post(url, content=_chunks(MAX_BODY // 4096 + 2), headers={**OP, **JSON_CT})
        assert "content-length" not in r.request.headers  # chunked
        refused(r, 413, str(MAX_BODY), location="body")
    # Just under the limit is read and judged on its merits.
    ok = json.dumps({**LOCAL_FIELD, "description": "x" * (MAX_BODY - 1000)}).encode()
    if path == f"{API}/fields":
        assert shared.post(url, content=ok, headers={**OP, **JSON_CT}).status_code == 201
        assert shared.post(url, content=iter([ok]), headers={**OP, **JSON_CT}).status_code == 201


def kml(coords: str) -> str:
    """A KML document whose one Placemark is a Polygon with this outer ring."""
    return (
        '<?xml version="1.0" encoding="UTF-8"?>'
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Document><name>Farm</name>'
        "<Placemark><name>North paddock</name><Polygon><outerBoundaryIs><LinearRing>"
        f"<coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon>"
        "</Placemark></Document></kml>"
    )


def kml_coords(*xy: tuple[float, float]) -> str:
    return " ".join(f"{lon:.8f},{lat:.8f},0" for lon, lat in ring(*xy))


XXE = (
    '<?xml version="1.0"?><!DOCTYPE kml [<!ENTITY xxe SYSTEM "file:///etc/passwd">]>'
    '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><name>&xxe;</name><Polygon>'
    "<outerBoundaryIs><LinearRing><coordinates>0,0 1,0 1,1 0,0</coordinates></LinearRing>"
    "</outerBoundaryIs></Polygon></Placemark></kml>"
)
LAUGHS = (
    '<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol">'
    '<!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">]><kml>&lol2;</kml>'
)


@pytest.mark.parametrize(
    ("doc", "location", "names"),
    [
        pytest.param("this is not xml at all", "kml", ["not well-formed XML"], id="not-xml"),
        pytest.param(b"\x00\x01\x02 binary", "kml", ["not well-formed"], id="binary"),
        pytest.param("", "kml", ["not well-formed"], id="empty"),
        pytest.param(
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Point><coordinates>'
            "114.65,33.62</coordinates></Point></Placemark></kml>",
            "kml",
            ["no Polygon", "Point"],
            id="no-polygon",
        ),
        pytest.param(XXE, "kml", ["entity declarations are not allowed", "xxe"], id="xxe"),
        pytest.param(LAUGHS, "kml", ["entity declarations are not allowed"], id="laughs"),
        pytest.param(
            kml("114.65,33.62 114.651,33.62"),
            "kml: Placemark 1: outerBoundaryIs",
            ["at least 3 distinct points"],
            id="two-points",
        ),
        pytest.param(
            kml(kml_coords((0, 0), (50, 50), (50, 0), (0, 50))),
            "kml: Placemark 1: outerBoundaryIs",
            ["self-intersects"],
            id="bowtie",
        ),
        pytest.param(
            kml("114.65,95 114.651,33.62 114.651,33.621"),
            "kml: Placemark 1: outerBoundaryIs",
            ["latitude 95.0"],
            id="lat-out-of-range",
        ),
        pytest.param(b"PK\x03\x04 not really a zip", "kmz", ["KMZ"], id="bad-kmz"),
    ],
)
def test_bad_kml(shared: TestClient, doc: str | bytes, location: str, names: list[str]) -> None:
    with nothing_written(shared):
        r = shared.post(f"{API}/fields/kml", content=doc, headers={**OP, **KML_CT})
        body = refused(r, 422, *names, location=location)
    assert "root:" not in r.text  # no file content came back
    assert detail_text(body).startswith(location), body


def test_kml_name_too_long(shared: TestClient) -> None:
    with nothing_written(shared):
        r = shared.post(f"{API}/fields/kml", params={"name": "n" * 300},
                        content=kml(kml_coords(*RECT)), headers={**OP, **KML_CT})  # fmt: skip
        refused(r, 422, "200 characters", location="name")


@pytest.mark.parametrize(
    ("obstacle", "location", "names"),
    [
        ({"kind": "tree", "center": "{c}", "radius": -1}, "radius", ["greater than 0"]),
        ({"kind": "tree", "center": "{c}", "radius": 0}, "radius", ["greater than 0"]),
        ({"kind": "tree", "center": "{c}", "radius": "big"}, "radius", ["number"]),
        ({"kind": "tree", "center": "{c}"}, "radius", ["required"]),
        ({"kind": "tree", "center": "{c}", "radius": 2, "height": -5}, "height", ["greater"]),
        ({"kind": "tree", "center": [LON0, 91.0], "radius": 2}, "center", ["latitude 91.0"]),
        ({"kind": "tree", "center": [30, 20], "radius": 2}, "center", ["outside the field"]),
        ({"kind": "tree", "center": "{c}", "radius": 500}, "body", ["obstacles cover"]),
        ({"kind": "building", "polygon": [[LON0, LAT0]]}, "polygon", ["distinct vertices"]),
        ({"kind": "tree", "radius": 2}, "body", ["'center' and 'radius'"]),
        ({"kind": "tree", "center": "{c}", "radius": 2, "colour": 1}, "colour", ["Extra"]),
    ],
)
def test_bad_obstacle(
    shared: TestClient,
    shared_geo_fid: str,
    obstacle: dict[str, Any],
    location: str,
    names: list[str],
) -> None:
    fid = shared_geo_fid
    obstacle = {k: (ll(30, 20) if v == "{c}" else v) for k, v in obstacle.items()}
    with nothing_written(shared):
        r = shared.post(f"{API}/fields/{fid}/obstacles", json=obstacle, headers=OP)
        refused(r, 422, *names, location=location)
    assert shared.get(f"{API}/fields/{fid}", headers=OP).json()["obstacles"] == []


@pytest.mark.parametrize(
    "query", ["limit=0", "limit=1001", "offset=-1", "offset=99999999999999999999", "limit=x"]
)
def test_bad_paging(shared: TestClient, query: str) -> None:
    name = query.split("=")[0]
    refused(shared.get(f"{API}/fields?{query}", headers=OP), 422, name, location=f"query.{name}")


# -- 4. the same inputs, made valid, are accepted ----------------------------------------------


def test_feature_with_hole_and_multipolygon(api: TestClient) -> None:
    hole = ring((20, 10), (40, 10), (40, 30), (20, 30))
    feature = {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": [ring(*RECT), hole[::-1]]},
        "properties": {"name": "with pond",
                       "obstacles": [{"kind": "pylon", "center": ll(5, 5), "radius": 1}]},
    }  # fmt: skip
    f = new_field(api, feature)
    assert f["name"] == "with pond"
    assert len(f["geojson"]["geometry"]["coordinates"]) == 2  # exterior and the hole
    assert f["area_m2"] == pytest.approx(2400 - 400, rel=1e-3)
    assert f["sprayable_area_m2"] < f["area_m2"]
    assert [o["kind"] for o in f["obstacles"]] == ["pylon"]

    far = ring((100, 0), (160, 0), (160, 40), (100, 40))
    multi = {"type": "MultiPolygon", "coordinates": [[ring(*RECT)], [far]]}
    m = new_field(api, multi)
    assert m["geojson"]["geometry"]["type"] == "MultiPolygon"
    assert m["area_m2"] == pytest.approx(4800, rel=1e-3)
    listed = api.get(f"{API}/fields", headers=FARM).json()
    assert listed["total"] == 2
    assert {x["id"] for x in listed["items"]} == {f["id"], m["id"]}


def test_local_metres_field(api: TestClient) -> None:
    f = new_field(api)
    assert f["origin"] == {"lon": LON0, "lat": LAT0}
    assert f["area_m2"] == pytest.approx(2400)
    assert api.get(f"{API}/fields/{f['id']}", headers=FARM).json()["id"] == f["id"]


def test_kml_import(api: TestClient) -> None:
    doc = kml(kml_coords(*RECT))
    r = api.post(f"{API}/fields/kml", content=doc, headers={**FARM, **KML_CT})
    assert r.status_code == 201, r.text
    f = r.json()
    assert f["name"] == "North paddock"
    assert f["area_m2"] == pytest.approx(2400, rel=1e-3)
    r = api.post(f"{API}/fields/kml", params={"name": "renamed"}, content=doc.encode(),
                 headers={**FARM, **KML_CT})  # fmt: skip
    assert r.status_code == 201 and r.json()["name"] == "renamed", r.text


def test_obstacle_round_trip(api: TestClient) -> None:
    fid = new_field(api, {"type": "Polygon", "coordinates": [ring(*RECT)]})["id"]
    r = api.post(f"{API}/fields/{fid}/obstacles",
                 json={"kind": "tree", "center": ll(30, 20), "radius": 3, "height": 8},
                 headers=FARM)  # fmt: skip
    assert r.status_code == 201, r.text
    ob = r.json()
    assert ob["kind"] == "tree" and ob["spec"]["radius"] == 3
    f = api.get(f"{API}/fields/{fid}", headers=OP).json()
    assert [o["id"] for o in f["obstacles"]] == [ob["id"]]
    assert f["sprayable_area_m2"] < f["area_m2"]
    assert api.delete(f"{API}/fields/{fid}/obstacles/{ob['id']}", headers=FARM).status_code == 204
    f = api.get(f"{API}/fields/{fid}", headers=OP).json()
    assert f["obstacles"] == [] and f["sprayable_area_m2"] == pytest.approx(f["area_m2"])
    r = api.delete(f"{API}/fields/{fid}/obstacles/{ob['id']}", headers=FARM)
    refused(r, 404, ob["id"])


def test_exports(api: TestClient) -> None:
    plan = new_plan(api, new_field(api)["id"], drones=2)
    pid = plan["id"]
    assert [d["index"] for d in plan["drones"]] == [0, 1]
    r = api.get(f"{API}/plans/{pid}/drones/0/qgc.plan", headers=FARM)
    assert r.status_code == 200, r.text
    doc = json.loads(r.text)
    assert doc["fileType"] == "Plan" and doc["mission"]["items"]
    r = api.get(f"{API}/plans/{pid}/drones/1/mission.waypoints", headers=FARM)
    assert r.status_code == 200 and r.text.startswith("QGC WPL 110"), r.text[:100]
    assert len(r.text.splitlines()) > 3
    refused(api.get(f"{API}/plans/{pid}/drones/2/qgc.plan", headers=FARM), 404, "drone 2")
    refused(api.get(f"{API}/plans/{pid}/drones/-1/mission.waypoints", headers=FARM), 404)
    full = api.get(f"{API}/plans/{pid}/full", headers=FARM).json()
    assert len(full["drones"]) == 2


def test_delete_field(fleet_api: TestClient) -> None:
    c = fleet_api
    fid = new_field(c)["id"]
    new_plan(c, fid, drones=1)
    assert c.delete(f"{API}/fields/{fid}", headers=OP).status_code == 204
    refused(c.get(f"{API}/fields/{fid}", headers=OP), 404, fid)
    assert c.get(f"{API}/plans", headers=OP, params={"field_id": fid}).json() == []

    flown = new_field(c)["id"]
    pid = new_plan(c, flown, drones=1)["id"]
    r = c.post(f"{API}/missions", json={"plan_id": pid, "vehicle_ids": ["drone1"]}, headers=OP)
    assert r.status_code == 201, r.text
    with nothing_written(c):
        refused(c.delete(f"{API}/fields/{flown}", headers=OP), 409, flown, r.json()["id"])
    assert c.get(f"{API}/plans/{pid}", headers=OP).status_code == 200


def test_a_rate_the_pump_cannot_hold_is_422_naming_flow_and_speeds(
    shared: TestClient, shared_fid: str
) -> None:
    with nothing_written(shared):
        params = {"application_rate_l_ha": 60.0}  # 5.4 l/min at 5 m/s; the pump gives 3.3
        r = shared.post(f"{API}/plans", json={"field_id": shared_fid, "params": params}, headers=OP)
        refused(r, 422, "60 l/ha", "5.40 l/min", "0.3–3.3 l/min", "3.1 m/s", location="params")
