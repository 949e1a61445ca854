"""Free loopback UDP port ranges for simulated fleets started by tests and benchmarks."""

from __future__ import annotations

import socket


def ports_free(base: int, n: int, host: str = "127.0.0.1") -> bool:
    """Whether UDP ports ``base … base+n−1`` can all be bound on ``host`` right now."""
    socks = []
    try:
        for p in range(base, base + n):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((host, p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()
