"""A ``.tlog`` recorder: every MAVLink message, both directions, as pymavlink writes them.

Format (QGroundControl/MAVProxy telemetry log, what ``mavutil.mavlink_connection("x.tlog")``
reads): for each message an 8-byte big-endian microsecond UNIX timestamp followed by the raw
packet bytes. Writes are serialised by a lock (the reader thread writes received messages, the
caller's thread sent ones) and buffered; :meth:`close` flushes.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path


class TlogWriter:
    """Append-only ``.tlog`` file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab", buffering=1 << 16)  # noqa: SIM115 (closed in close())
        self._lock = threading.Lock()
        self.count = 0

    def write(self, packet: bytes, t: float | None = None) -> None:
        stamp = int((time.time() if t is None else t) * 1e6)
        with self._lock:
            if self._f.closed:
                return
            self._f.write(struct.pack(">Q", stamp) + packet)
            self.count += 1

    def flush(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.flush()

    def close(self) -> None:
        with self._lock:
            if not self._f.closed:
                self._f.close()
