"""The service's own state: ``/health`` and ``/metrics`` (outside ``/api/v1``, no key), and
the dashboard's static files at ``/``.

``/health`` is ``degraded`` when the database does not answer; ``/metrics`` is Prometheus
text: vehicles configured and connected, MAVLink messages received (and their rate over the
last scrape interval), missions flying, WebSocket clients, and each flying mission's setpoint
tick lateness. The dashboard (``web/``) is mounted last, at ``/``, so every route above wins
over a file of the same name; without it ``/`` says where the API and its docs are.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.responses import PlainTextResponse
from fastapi.staticfiles import StaticFiles

from gcs.api.deps import API, service, store

WEB_DIR = Path(__file__).resolve().parents[2] / "web"

router = APIRouter()


@router.get("/health", tags=["system"])
def health(request: Request) -> dict[str, Any]:
    svc = service(request)
    try:
        store(request).count_fields()
        db = "ok"
    except Exception as e:
        db = f"error: {type(e).__name__}"
    return {
        "status": "ok" if db == "ok" else "degraded",
        "db": db,
        "vehicles_configured": len(svc.pool.specs),
        "vehicles_connected": sum(svc.pool.connected.values()),
        "missions_flying": len(svc.active),
        "uptime_s": round(time.monotonic() - svc.started, 1),
    }


@router.get("/metrics", tags=["system"], response_class=PlainTextResponse)
def metrics(request: Request) -> PlainTextResponse:
    """Prometheus text format."""
    svc = service(request)
    t0, n0, rate = svc._msg_rate
    now, n = time.monotonic(), svc.pool.messages_received()
    if now - t0 >= 1.0:
        rate = (n - n0) / (now - t0)
        svc._msg_rate = (now, n, rate)
    lines = [
        "# HELP gcs_vehicles_connected Vehicles heard within 5 s.",
        "# TYPE gcs_vehicles_connected gauge",
        f"gcs_vehicles_connected {sum(svc.pool.connected.values())}",
        "# HELP gcs_vehicles_configured Vehicles in the settings.",
        "# TYPE gcs_vehicles_configured gauge",
        f"gcs_vehicles_configured {len(svc.pool.specs)}",
        "# HELP gcs_mavlink_messages_total MAVLink messages received (pymavlink links).",
        "# TYPE gcs_mavlink_messages_total counter",
        f"gcs_mavlink_messages_total {n}",
        "# HELP gcs_mavlink_messages_per_second Receive rate over the last scrape interval.",
        "# TYPE gcs_mavlink_messages_per_second gauge",
        f"gcs_mavlink_messages_per_second {rate:.1f}",
        "# HELP gcs_missions_flying Missions flown by this process.",
        "# TYPE gcs_missions_flying gauge",
        f"gcs_missions_flying {len(svc.active)}",
        "# HELP gcs_ws_clients WebSocket telemetry clients.",
        "# TYPE gcs_ws_clients gauge",
        f"gcs_ws_clients {len(svc.feed.clients)}",
        "# HELP gcs_stream_lateness_ms Setpoint tick lateness per flying mission.",
        "# TYPE gcs_stream_lateness_ms gauge",
    ]
    for mid, am in svc.active.items():
        st = am.runtime.stats.summary()
        for q in ("p50", "p99", "max"):
            lines.append(
                f'gcs_stream_lateness_ms{{mission="{mid}",q="{q}"}} {st[f"late_{q}_ms"]:.3f}'
            )
    return PlainTextResponse("\n".join(lines) + "\n", media_type="text/plain; version=0.0.4")


def mount_dashboard(app: FastAPI) -> None:
    """The dashboard at ``/`` (call it after every router is included: a mount at ``/``
    answers every path no route before it took)."""
    if (WEB_DIR / "index.html").exists():
        app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    else:

        @app.get("/", include_in_schema=False)
        def root() -> dict[str, str]:
            return {"service": "agrifleet GCS", "api": API, "docs": "/docs"}
