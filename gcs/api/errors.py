"""How the API answers a request it refuses: the ``Problem`` responses every route declares,
the exception handlers that shape their bodies, and the request body cap.

A 4xx body is ``{"detail": "...", "location": "..."}``; ``location`` is the JSON path into the
request body for field errors (``geometry.coordinates[0][3]``), FastAPI's own validation
errors keep their list of ``loc``/``msg``. Bodies over ``max_body_bytes`` → 413
(:class:`BodyLimit`, before any handler parses them).

:func:`gcs.api.app.create_app` installs the middleware and the handlers; the routers raise
``HTTPException`` (a dict detail is the body as it is), :class:`ServiceError` or
:class:`StoreError`.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi import HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from gcs.api.schemas import Problem, jsonable
from gcs.mission.service import ServiceError
from gcs.planning.field import FieldError
from gcs.store import InUseError, InvalidValueError, StoreError

ERRORS: dict[int | str, dict[str, Any]] = {
    400: {"model": Problem},
    401: {"model": Problem},
    403: {"model": Problem},
    404: {"model": Problem},
    409: {"model": Problem},
    413: {"model": Problem},
    422: {"model": Problem},
}
ERRORS_AS_JSON: dict[int | str, dict[str, Any]] = {
    code: {"content": {"application/json": {"schema": {"$ref": "#/components/schemas/Problem"}}}}
    for code in ERRORS
}
"""ERRORS for a route whose success is not JSON (FastAPI would declare them in its type)."""


class BodyLimit:
    """ASGI middleware: refuse a request body over ``limit`` bytes with 413 (declared length
    or counted as a chunked body is read), before any handler parses it."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        too_big = JSONResponse(
            {"detail": f"request body over {self.limit} bytes", "location": "body"}, 413
        )
        if length is not None and (not length.isdigit() or int(length) > self.limit):
            await too_big(scope, receive, send)
            return
        # The whole body is read here first (at most ``limit`` bytes): a chunked body over the
        # limit gets its 413 before any handler runs (raised inside a handler's body read,
        # FastAPI would turn it into a 400 "error parsing the body").
        chunks: list[bytes] = []
        seen = 0
        while True:
            msg = await receive()
            if msg["type"] != "http.request":  # the client went away
                return
            chunk = msg.get("body", b"")
            seen += len(chunk)
            if seen > self.limit:
                await too_big(scope, receive, send)
                return
            chunks.append(chunk)
            if not msg.get("more_body", False):
                break
        pending: list[Message] = [{"type": "http.request", "body": b"".join(chunks)}]

        async def replay() -> Message:
            return pending.pop() if pending else await receive()

        await self.app(scope, replay, send)


def field_error(e: FieldError) -> HTTPException:
    """The field parser's error as a 422 naming its location in the body."""
    return HTTPException(422, {"detail": f"{e.location}: {e.message}" if e.location else
                               e.message, "location": e.location or "body"})  # fmt: skip


async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
    """Every HTTPException (also FastAPI's own 400 and 405) as a ``Problem``."""
    body = exc.detail if isinstance(exc.detail, dict) else {"detail": exc.detail}
    if exc.status_code == 400:  # FastAPI's own: a body it cannot decode (not UTF-8)
        body.setdefault("location", "body")
    return JSONResponse(body, exc.status_code, headers=exc.headers)


async def validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
    """FastAPI's validation errors, their list kept, with the first one's ``location``."""
    errs = jsonable([
        {"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type")}
        for e in exc.errors()
    ])  # fmt: skip
    # ``location`` is a path into the body like the field parser's (``params.speed``, not
    # ``body.params.speed``); malformed JSON is about the body as a whole.
    first = errs[0] if errs else {"loc": [], "type": None}
    parts = [str(p) for p in first["loc"]]
    if parts[:1] == ["body"]:
        parts = [] if first["type"] == "json_invalid" else parts[1:]
    loc = ".".join(parts) or "body"
    return JSONResponse({"detail": errs, "location": loc}, 422)


async def service_error(_: Request, exc: ServiceError) -> JSONResponse:
    """The mission service's refusal, with the status it chose."""
    return JSONResponse({"detail": exc.message}, exc.status)


async def store_error(_: Request, exc: StoreError) -> JSONResponse:
    """The store's refusal: 409 for a record still in use, else 422."""
    body: dict[str, Any] = {"detail": str(exc)}
    # The store names the value it refused first: "name: longer than 200 characters".
    if isinstance(exc, InvalidValueError) and (m := re.match(r"([\w.\[\]]+): ", str(exc))):
        body["location"] = m.group(1)
    return JSONResponse(body, 409 if isinstance(exc, InUseError) else 422)
