"""API keys and roles.

A key arrives as ``X-API-Key: <key>`` or ``Authorization: Bearer <key>``; its role comes from
``Settings.api_keys``. Two roles: ``farm-system`` may create and read fields, plans and
missions, give a vehicle's tank fill and ``finish`` a mission (stop waiting for refills: it
commands no vehicle); ``operator`` may also delete and fly (start, pause, resume, abort,
RTL). No key → 401, a role that may not → 403. Keys are compared in constant time and never
logged (the access log shows paths, and keys never travel in a URL: the WebSocket sends its
key as its first message). With no key configured every request is refused, unless
``GCS_AUTH_REQUIRED=false`` (a bench or a demo on loopback).
"""

from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import Annotated, Literal

from fastapi import Depends, HTTPException, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from gcs.config import Role, Settings

Need = Literal["read", "create", "operate", "finish"]
ALLOWED: dict[Role, frozenset[Need]] = {
    "farm-system": frozenset({"read", "create", "finish"}),
    "operator": frozenset({"read", "create", "operate", "finish"}),
}


def role_of_key(settings: Settings, key: str | None) -> Role | None:
    """The role of ``key`` (constant-time comparison against every configured key)."""
    if not key:
        return None
    found: Role | None = None
    for k, role in settings.api_keys.items():
        if hmac.compare_digest(k.get_secret_value().encode(), key.encode()):
            found = role
    return found


def key_of(request: Request) -> str | None:
    key = request.headers.get("x-api-key")
    if key:
        return key.strip()
    auth = request.headers.get("authorization", "")
    scheme, _, token = auth.partition(" ")
    if scheme.lower() == "bearer" and token.strip():
        return token.strip()
    return None


def check(settings: Settings, key: str | None, need: Need) -> Role | None:
    """The caller's role, or HTTPException 401/403."""
    if not settings.auth_required:
        return "operator"
    if not settings.api_keys:
        raise HTTPException(401, "no API keys are configured on the service (GCS_API_KEYS)")
    if key is None:
        raise HTTPException(
            401,
            "an API key is required (X-API-Key or Authorization: Bearer)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    role = role_of_key(settings, key)
    if role is None:
        raise HTTPException(401, "unknown API key", headers={"WWW-Authenticate": "Bearer"})
    if need not in ALLOWED[role]:
        raise HTTPException(403, f"role {role!r} may not {need} (needs 'operator')")
    return role


# Declared so the OpenAPI document names both ways in (clients and fuzzers read it); the key
# itself is read by key_of, and refused by check with this module's own 401/403.
API_KEY_HEADER = APIKeyHeader(name="X-API-Key", auto_error=False, scheme_name="ApiKey")
BEARER = HTTPBearer(auto_error=False, scheme_name="Bearer")


def require(need: Need) -> Callable[..., Role | None]:
    """A FastAPI dependency: the request's key must allow ``need``."""

    def dep(
        request: Request,
        _key: Annotated[str | None, Security(API_KEY_HEADER)] = None,
        _bearer: Annotated[HTTPAuthorizationCredentials | None, Security(BEARER)] = None,
    ) -> Role | None:
        return check(request.app.state.settings, key_of(request), need)

    return Depends(dep)
