"""Real PX4 SITL autopilots for tests and benches: find, start, stop by PID, kill one, truth.

PX4 is not part of the project: a user brings a folder laid out like ``../shared/px4-sitl``
(``start.sh N LAT LON``, ``stop.sh``, ``bin/px4``). :func:`find_px4_sitl` looks at
``$GCS_PX4_SITL``, then at ``shared/px4-sitl`` beside the repository, and says why where
there is none (tests skip with that reason).

:class:`Px4Sitl` starts N instances in a run folder of its own (``PX4_RUN_DIR``; PX4's own
instance numbers and ports are machine-wide, so one set runs at a time) and stops exactly
the PIDs ``start.sh`` recorded, also when the caller fails (a context manager). Instance i
has system id i+1, sits ``spacing_m``·i east of the home, sends its API link to UDP
127.0.0.1:14540+i and its GCS link to 127.0.0.1:14550.

Ground truth. :class:`GroundTruth` adds PX4's simulated true state (``HIL_STATE_QUATERNION``,
what SIH flies, not what the estimator believes) to every instance's GCS link
(``px4-mavlink stream -u 18570+i``) and listens on 14550, where no ground station of ours
listens, so it records the same truth whichever backend the service uses. Only heartbeats
and that message are decoded: the GCS link carries some 1 500 messages a second from five
instances, and a byte-wise Python parse of them all would take a core. Heights are above
each vehicle's first reported ground altitude (its home).
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from gcs.geo import LocalFrame

GCS_LINK_PORT = 14550
TRUTH_MSG = mavlink2.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HEARTBEAT_MSG = mavlink2.MAVLINK_MSG_ID_HEARTBEAT
MAV_MODE_FLAG_SAFETY_ARMED = 128


def find_px4_sitl(repo: Path | None = None) -> tuple[Path | None, str]:
    """The PX4 SITL folder and, where there is none, why (``$GCS_PX4_SITL`` first, then
    ``shared/px4-sitl`` beside the repository)."""
    repo = repo or Path(__file__).resolve().parents[2]
    env = os.environ.get("GCS_PX4_SITL")
    candidates = [Path(env)] if env else [repo.parent / "shared" / "px4-sitl"]
    for c in candidates:
        if (c / "start.sh").is_file() and (c / "stop.sh").is_file() and (c / "bin/px4").is_file():
            return c, ""
    where = f"GCS_PX4_SITL={env}" if env else str(candidates[0])
    why = (
        f"no PX4 SITL at {where} (a folder with start.sh, stop.sh and bin/px4, like "
        "shared/px4-sitl); set GCS_PX4_SITL to run the PX4 suite"
    )
    return None, why


@dataclass
class TruthSample:
    t: float  # time.monotonic() at arrival
    lat: float
    lon: float
    alt_amsl: float
    vel_ned: tuple[float, float, float]


class GroundTruth:
    """PX4's true states, per system id, recorded on a thread from the GCS link."""

    def __init__(self, port: int = GCS_LINK_PORT) -> None:
        self.port = port
        self.samples: dict[int, list[tuple[float, float, float, float, float, float, float]]] = {}
        self.armed: dict[int, bool] = {}
        self.heard: dict[int, float] = {}
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", port))
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="px4-truth", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                buf = self._sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            now = time.monotonic()
            for msg in self._wanted(buf):
                self._take(msg, now)

    def _wanted(self, buf: bytes) -> list[object]:
        """Decode only heartbeats and true states out of one datagram (which PX4 packs with
        several messages); skip the rest by their header's length."""
        out, k, n = [], 0, len(buf)
        while k < n:
            stx = buf[k]
            if stx == 0xFD and k + 10 <= n:
                plen, incompat = buf[k + 1], buf[k + 2]
                msgid = buf[k + 7] | buf[k + 8] << 8 | buf[k + 9] << 16
                size = 12 + plen + (13 if incompat & 1 else 0)
            elif stx == 0xFE and k + 6 <= n:
                plen, msgid = buf[k + 1], buf[k + 5]
                size = 8 + plen
            else:
                k += 1
                continue
            if msgid in (TRUTH_MSG, HEARTBEAT_MSG) and k + size <= n:
                with contextlib.suppress(Exception):
                    out.append(self._mav.decode(bytearray(buf[k : k + size])))
            k += size
        return out

    def _take(self, msg: object, now: float) -> None:
        sid = msg.get_srcSystem()  # type: ignore[attr-defined]
        with self._lock:
            self.heard[sid] = now
            if msg.get_msgId() == HEARTBEAT_MSG:  # type: ignore[attr-defined]
                if msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID:  # type: ignore[attr-defined]
                    self.armed[sid] = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]
                return
            m = msg
            row = (now, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3,  # type: ignore[attr-defined]
                   m.vx * 1e-2, m.vy * 1e-2, m.vz * 1e-2)  # type: ignore[attr-defined]  # fmt: skip
            self.samples.setdefault(sid, []).append(row)

    def latest(self, sys_id: int) -> TruthSample | None:
        with self._lock:
            rows = self.samples.get(sys_id)
            if not rows:
                return None
            t, lat, lon, alt, vn, ve, vd = rows[-1]
        return TruthSample(t, lat, lon, alt, (vn, ve, vd))

    def ground_alt(self, sys_id: int) -> float:
        """The first true altitude (AMSL) of a vehicle: where it stood on the ground."""
        with self._lock:
            rows = self.samples.get(sys_id)
            return rows[0][3] if rows else float("nan")

    def track(self, sys_id: int, frame: LocalFrame) -> np.ndarray:
        """(K, 5) rows: monotonic time, x, y (ENU about ``frame``), height above the
        vehicle's home, NaN (no pump in the truth: the layout of :class:`TrackRecorder`)."""
        with self._lock:
            rows = np.asarray(self.samples.get(sys_id, []), dtype=float).reshape(-1, 7)
        if not len(rows):
            return np.zeros((0, 5))
        x, y = frame.to_enu(rows[:, 2], rows[:, 1])
        h = rows[:, 3] - rows[0, 3]
        return np.column_stack([rows[:, 0], x, y, h, np.full(len(rows), np.nan)])

    def save(self, path: Path) -> None:
        """Every true state recorded, per system id (``sys<id>``: monotonic time, lat, lon,
        alt AMSL, vn, ve, vd), and ``wall_minus_mono``, to an ``.npz``: a failed flight's
        truth to look at after its PX4 is gone."""
        with self._lock:
            rows = {
                f"sys{k}": np.asarray(v, dtype=float).reshape(-1, 7)
                for k, v in self.samples.items()
            }
        np.savez_compressed(path, wall_minus_mono=time.time() - time.monotonic(), **rows)

    def close(self) -> None:
        self._stop.set()
        self._sock.close()
        self._thread.join(2.0)


class Px4Sitl:
    """N PX4 SITL instances in ``run_dir``, stopped by their PIDs on :meth:`stop`."""

    def __init__(
        self,
        root: Path,
        run_dir: Path,
        count: int,
        lat: float,
        lon: float,
        params: dict[str, float] | None = None,
        spacing_m: float = 3.0,
        speed_factor: float = 1.0,
    ) -> None:
        if not 1 <= count <= 9:
            raise ValueError(f"count: {count} PX4 instances (1…9)")
        self.root, self.run_dir, self.count = root, run_dir, count
        self.lat, self.lon, self.spacing_m = lat, lon, spacing_m
        self.params = dict(params or {})
        self.speed_factor = speed_factor
        self.pids: list[int] = []
        self.truth: GroundTruth | None = None

    def _env(self) -> dict[str, str]:
        env = {**os.environ, "PX4_RUN_DIR": str(self.run_dir)}
        env["PX4_SPACING_M"] = repr(self.spacing_m)
        if self.speed_factor != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = repr(self.speed_factor)
        for k, v in self.params.items():
            env[f"PX4_PARAM_{k}"] = str(v)
        return env

    def home_of(self, i: int) -> tuple[float, float]:
        """Instance i's home (lat, lon), as start.sh places it."""
        dlon = i * self.spacing_m / (111319.49 * np.cos(np.radians(self.lat)))
        return self.lat, self.lon + float(dlon)

    def start(self, timeout: float = 60.0) -> Px4Sitl:
        """Start every instance, add the truth streams, and wait until each is heard."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.truth = GroundTruth()
        try:
            r = subprocess.run(
                [str(self.root / "start.sh"), str(self.count), repr(self.lat), repr(self.lon)],
                env=self._env(),
                capture_output=True,
                text=True,
                timeout=60,
            )
            pids = self.run_dir / "pids"  # what start.sh did start, even when it then failed
            self.pids = [int(p) for p in pids.read_text().split()] if pids.is_file() else []
            if r.returncode != 0:
                raise RuntimeError(f"start.sh failed ({r.returncode}): {r.stderr.strip()}")
            deadline = time.monotonic() + timeout
            streamed = [False] * self.count
            while not all(streamed):
                for i in range(self.count):
                    if not streamed[i] and i + 1 in self.truth.heard:
                        streamed[i] = self._px4_cmd(
                            i, "mavlink", "stream", "-u", str(18570 + i), "-s",
                            "HIL_STATE_QUATERNION", "-r", "20",
                        )  # fmt: skip
                if time.monotonic() > deadline:
                    raise TimeoutError(f"PX4 instances not heard within {timeout} s: {streamed}")
                time.sleep(0.2)
            while not all(self.truth.latest(i + 1) for i in range(self.count)):
                if time.monotonic() > deadline:
                    raise TimeoutError("no ground truth from every PX4 instance")
                time.sleep(0.2)
        except BaseException:
            self.stop()
            raise
        return self

    def _px4_cmd(self, i: int, module: str, *args: str) -> bool:
        """Run a ``px4-MODULE`` command on instance i (from its working folder)."""
        r = subprocess.run(
            [str(self.run_dir / "bin" / f"px4-{module}"), "--instance", str(i), *args],
            cwd=self.run_dir / str(i),
            capture_output=True,
            timeout=10,
        )
        return r.returncode == 0

    def alive(self, i: int) -> bool:
        pid = self.pids[i]
        try:
            exe = os.readlink(f"/proc/{pid}/exe")
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            return False
        return exe == str((self.root / "bin/px4").resolve()) and state != "Z"

    def kill(self, i: int) -> None:
        """End instance i at once (SIGKILL): a vehicle that goes silent mid-air."""
        if self.alive(i):
            os.kill(self.pids[i], signal.SIGKILL)

    def console(self, i: int) -> str:
        """Instance i's console log (its ``INFO``/``WARN`` lines)."""
        p = self.run_dir / f"{i}.log"
        return p.read_text(errors="replace") if p.is_file() else ""

    def stop(self) -> None:
        """stop.sh: exactly the PIDs start.sh recorded; then the truth listener."""
        if (self.run_dir / "pids").is_file():
            subprocess.run(
                [str(self.root / "stop.sh")], env=self._env(), capture_output=True, timeout=60
            )
        if self.truth is not None:
            self.truth.close()
            self.truth = None

    def __enter__(self) -> Px4Sitl:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


__all__ = ["GroundTruth", "Px4Sitl", "TruthSample", "find_px4_sitl"]
