"""The dashboard's live side: ``/api/v1/config`` and the telemetry WebSocket.

``/config`` tells the dashboard the map tile URL (None: a metric grid) and the rates;
``/ws/telemetry`` streams the mission service's feed (per-vehicle frames at ≤ 10 Hz and
mission events) after a ``hello`` with every vehicle's state. The socket's API key comes as
its first message, never in the URL (URLs end up in logs); a missing or refused key closes
it with code 4401.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from fastapi import APIRouter, HTTPException, Request, WebSocket

from gcs.api.auth import check, require
from gcs.api.deps import API, service, settings
from gcs.api.schemas import jsonable

router = APIRouter(prefix=API)


@router.get("/config", dependencies=[require("read")], tags=["system"])
def client_config(request: Request) -> dict[str, Any]:
    """What the dashboard needs to know: the map tile URL (None: a metric grid), rates."""
    cfg = settings(request)
    return {"tile_url": cfg.tile_url, "ws_rate_hz": cfg.ws_rate_hz,
            "time_scale": cfg.time_scale}  # fmt: skip


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket) -> None:
    """Per-vehicle frames at ≤ 10 Hz and mission events. Send ``{"api_key": "..."}`` as
    the first message (keys never go in URLs, which end up in logs)."""
    cfg = settings(ws)
    await ws.accept()
    try:
        if cfg.auth_required:
            first = await asyncio.wait_for(ws.receive_json(), 5.0)
            key = first.get("api_key") if isinstance(first, dict) else None
            check(cfg, key, "read")
    except (TimeoutError, HTTPException, ValueError, KeyError) as e:
        reason = e.detail if isinstance(e, HTTPException) else "send {api_key} first"
        await ws.close(code=4401, reason=str(reason)[:120])
        return
    except Exception:
        return
    svc = service(ws)
    q = svc.feed.subscribe()
    try:
        await ws.send_json({"type": "hello", "vehicles": svc.pool.states()})
        while True:
            msg = await q.get()
            await ws.send_json(jsonable(msg))
    except Exception:
        pass
    finally:
        svc.feed.unsubscribe(q)
        with contextlib.suppress(Exception):
            await ws.close()
