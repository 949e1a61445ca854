"""The simulator's local control interface: JSON lines over TCP on 127.0.0.1.

For tests and tools that run the simulator in another process (``gcs sim --control-port``).
Served from the fleet's own loop thread (non-blocking sockets in its selector), so a request
is handled between two physics steps and sees a consistent state. One JSON object per line,
one reply line each: ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.

Requests::

    {"op": "status"}                                   → {"ok", "t", "vehicles": [snapshot…]}
    {"op": "fault", "spec": "gps_loss:vehicle=0,duration=5"}   (or the FaultSpec fields)
    {"op": "clear", "vehicle": 0 | null, "kind": "gps_loss" | null}
    {"op": "refill", "vehicle": 0 | null, "tank_l": 10.0 | null, "battery": 1.0 | null}
    {"op": "wind", "speed": 3.0, "from_deg": 45.0}
    {"op": "ping"}

Only loopback connections are accepted (the server binds 127.0.0.1).
"""

from __future__ import annotations

import contextlib
import json
import selectors
import socket
from typing import TYPE_CHECKING, Any

from gcs.sim.faults import FaultSpec

if TYPE_CHECKING:
    from gcs.sim.fleet import SimFleet

MAX_LINE = 64 * 1024


class ControlServer:
    def __init__(self, fleet: SimFleet, port: int) -> None:
        self.fleet = fleet
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(8)
        self.sock.setblocking(False)
        self.address: tuple[str, int] = self.sock.getsockname()[:2]
        self.clients: dict[socket.socket, bytearray] = {}
        self.sel: selectors.BaseSelector | None = None

    def register(self, sel: selectors.BaseSelector) -> None:
        self.sel = sel
        sel.register(self.sock, selectors.EVENT_READ, "control")

    def close(self) -> None:
        for c in list(self.clients):
            self._drop(c)
        with contextlib.suppress(OSError):
            self.sock.close()

    def _drop(self, c: socket.socket) -> None:
        self.clients.pop(c, None)
        if self.sel is not None:
            with contextlib.suppress(KeyError, ValueError, OSError):
                self.sel.unregister(c)
        with contextlib.suppress(OSError):
            c.close()

    def on_event(self, key: selectors.SelectorKey) -> None:
        if key.data == "control":
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            conn.setblocking(False)
            self.clients[conn] = bytearray()
            if self.sel is not None:
                self.sel.register(conn, selectors.EVENT_READ, ("client", conn))
            return
        conn = key.data[1]
        try:
            data = conn.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(conn)
            return
        if not data:
            self._drop(conn)
            return
        buf = self.clients.get(conn)
        if buf is None:
            return
        buf.extend(data)
        if len(buf) > MAX_LINE and b"\n" not in buf:
            self._drop(conn)
            return
        while b"\n" in buf:
            line, _, rest = bytes(buf).partition(b"\n")
            buf[:] = rest
            reply = self.handle(line)
            try:
                conn.setblocking(True)
                conn.sendall((json.dumps(reply) + "\n").encode())
                conn.setblocking(False)
            except OSError:
                self._drop(conn)
                return

    def handle(self, line: bytes) -> dict[str, Any]:
        try:
            req = json.loads(line)
            if not isinstance(req, dict):
                raise ValueError("a request is a JSON object")
            op = req.get("op")
            f = self.fleet
            if op == "ping":
                return {"ok": True, "t": f.now}
            if op == "status":
                return {"ok": True, "t": f.now, "vehicles": f.snapshot()}
            if op == "fault":
                if "spec" in req:
                    spec = FaultSpec.parse(str(req["spec"]))
                else:
                    spec = FaultSpec(
                        req["kind"],
                        vehicle=req.get("vehicle"),
                        at=float(req.get("at", 0.0)),
                        duration=req.get("duration"),
                        value=req.get("value"),
                    )
                f.inject(spec)
                return {"ok": True, "t": f.now, "fault": spec.to_text()}
            if op == "clear":
                f.clear_faults(req.get("vehicle"), req.get("kind"))
                return {"ok": True}
            if op == "refill":
                f.refill(req.get("vehicle"), req.get("tank_l"), req.get("battery"))
                return {"ok": True}
            if op == "wind":
                f.set_wind(float(req["speed"]), float(req["from_deg"]), req.get("turbulence"))
                return {"ok": True}
            return {"ok": False, "error": f"unknown op {op!r}"}
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            return {"ok": False, "error": str(exc)}


class ControlClient:
    """Blocking client for :class:`ControlServer` (one request at a time)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 14500, timeout: float = 5.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        self._buf = b""

    def call(self, op: str, **kw: Any) -> dict[str, Any]:
        self.sock.sendall((json.dumps({"op": op, **kw}) + "\n").encode())
        while b"\n" not in self._buf:
            chunk = self.sock.recv(65536)
            if not chunk:
                raise ConnectionError("simulator closed the control connection")
            self._buf += chunk
        line, _, self._buf = self._buf.partition(b"\n")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise RuntimeError(reply.get("error", "control request failed"))
        return reply

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> ControlClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
