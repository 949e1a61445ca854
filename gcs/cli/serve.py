"""``gcs serve``: run the mission service (REST, WebSocket, dashboard).

Settings come from the GCS_* environment variables (:mod:`gcs.config`), overridden by the flags.
"""

from __future__ import annotations

import argparse
import sys


def cmd_serve(args: argparse.Namespace) -> int:
    """Run the mission service (settings from GCS_* env vars, overridden by the flags)."""
    import uvicorn

    from gcs.api.app import create_app
    from gcs.config import Settings, VehicleSpec

    overrides: dict[str, object] = {}
    if args.host:
        overrides["host"] = args.host
    if args.port:
        overrides["port"] = args.port
    if args.database_url:
        overrides["database_url"] = args.database_url
    try:
        settings = Settings(**overrides)
        if args.vehicle:
            settings.vehicles = [*settings.vehicles, *(VehicleSpec(url=u) for u in args.vehicle)]
    except ValueError as exc:
        print(f"gcs serve: {exc}", file=sys.stderr)
        return 2
    uvicorn.run(create_app(settings), host=settings.host, port=settings.port, log_level="info")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``serve`` to the ``gcs`` command line (``func=`` set)."""
    s = sub.add_parser("serve", help="run the mission service (REST, WebSocket, dashboard)")
    s.add_argument("--host", help="bind address (GCS_HOST, default 127.0.0.1)")
    s.add_argument("--port", type=int, help="port (GCS_PORT, default 8000)")
    s.add_argument("--database-url", help="SQLAlchemy URL (GCS_DATABASE_URL)")
    s.add_argument(
        "--vehicle",
        action="append",
        help="vehicle URL, e.g. udpin://0.0.0.0:14540 (repeat; adds to GCS_VEHICLES)",
    )
    s.set_defaults(func=cmd_serve)
