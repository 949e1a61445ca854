"""Where the spray truly fell: PX4's true tracks (``HIL_STATE_QUATERNION``) with each pump's
true state, and the figures measured on them (#20, #22).

The pump's state is each ``MAV_CMD_DO_SET_ACTUATOR`` PX4 acknowledged as accepted, at the time
the service sent it (from the service's tlog: PX4 applies it on receipt, and loopback takes
microseconds), so the command's latency through the service is in, not the plan's switch
times. Shared by the PX4 suite and ``bench/px4_vs_sim.py`` / ``bench/px4_paper.py``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import shapely

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink: the service's tlog is MAVLink 2
from pymavlink import mavutil

from gcs.coverage.live import LiveCoverage
from gcs.geo import LocalFrame
from gcs.planning.plan import Plan

PUMP_ON = 0.05  # a commanded flow fraction above this is "on"
AIRBORNE_M = 0.3  # a true height above home over this is airborne (take-off to landing)


def pump_switches(tlog: Path, wall_minus_mono: float) -> dict[int, list[tuple[float, bool]]]:
    """Per system id, (monotonic time, on) of each pump command PX4 acknowledged as accepted:
    the time the service sent it (PX4 applies it on receipt; loopback takes microseconds)."""
    log = mavutil.mavlink_connection(str(tlog))
    sent: dict[int, tuple[float, float]] = {}
    out: dict[int, list[tuple[float, bool]]] = {}
    types = ["COMMAND_LONG", "COMMAND_INT", "COMMAND_ACK"]
    while (m := log.recv_match(type=types)) is not None:
        if m.get_type() == "COMMAND_ACK":
            sid = m.get_srcSystem()
            if m.command == mavutil.mavlink.MAV_CMD_DO_SET_ACTUATOR and sid in sent:
                t, value = sent.pop(sid)
                if m.result == mavutil.mavlink.MAV_RESULT_ACCEPTED:
                    out.setdefault(sid, []).append((t - wall_minus_mono, value > PUMP_ON))
        elif m.command == mavutil.mavlink.MAV_CMD_DO_SET_ACTUATOR:
            sent[m.target_system] = (m._timestamp, float(m.param1))
    return out


def pump_state(t: np.ndarray, switches: list[tuple[float, bool]]) -> np.ndarray:
    """The pump's state at times ``t`` from its switch times (off before the first)."""
    if not switches:
        return np.zeros(len(t), dtype=bool)
    ts = np.array([s[0] for s in switches])
    on = np.array([s[1] for s in switches])
    k = np.searchsorted(ts, t, side="right") - 1
    return np.where(k >= 0, on[np.clip(k, 0, None)], False)


def px4_spray_tracks(
    fleet: Any, frame: LocalFrame, tlog: Path, wall_minus_mono: float, since: float
) -> list[np.ndarray]:
    """Each PX4's true track from ``since`` (monotonic), rows (t, x, y, h, pump on), the pump
    from the tlog's acknowledged commands; ``fleet`` a ``Px4Fleet``."""
    switches = pump_switches(tlog, wall_minus_mono)
    tracks = []
    for i, tr in enumerate(fleet.tracks(frame)):
        tr = tr[tr[:, 0] >= since]
        tr[:, 4] = pump_state(tr[:, 0], switches.get(i + 1, []))
        tracks.append(tr)
    return tracks


def truth_figures(plan: Plan, region: Any, tracks: list[np.ndarray]) -> dict[str, float]:
    """Cross-track, height spread and coverage of true tracks (rows t, x, y, h, pump on)."""
    cov = LiveCoverage.from_plan(plan, region)
    xt: list[np.ndarray] = []
    dh: list[np.ndarray] = []
    for i, tr in enumerate(tracks):
        tr = tr[np.argsort(tr[:, 0], kind="stable")]
        on = tr[:, 4] > 0.5
        cov.add_many(i, tr[:, 0], tr[:, 1:3], on, on_plan=False)
        if on.any():
            path = shapely.LineString(plan.drones[i].trajectory().position[:, :2])
            xt.append(shapely.distance(path, shapely.points(tr[on, 1:3])))
            dh.append(tr[on, 3] - plan.params.spray_height)
    c = cov.coverage()
    d = np.concatenate(xt) if xt else np.array([np.nan])
    h = np.concatenate(dh) if dh else np.array([np.nan])
    return {
        "xt_p50": float(np.percentile(d, 50)),
        "xt_p95": float(np.percentile(d, 95)),
        "xt_max": float(d.max()),
        "h_std": float(np.std(h)),
        "h_p95": float(np.percentile(np.abs(h), 95)),
        "missed_truth": c.missed_pct,
        "over_truth": c.over_sprayed_pct,
        "spray_time_truth": span(tracks, [tr[:, 4] > 0.5 for tr in tracks]),
        "op_time_truth": span(tracks, [tr[:, 3] > AIRBORNE_M for tr in tracks]),
    }


def span(tracks: list[np.ndarray], flags: list[np.ndarray]) -> float | None:
    """First to last time flagged over all tracks (rows t, …) [s]; None if none is."""
    ts = [tr[f, 0] for tr, f in zip(tracks, flags, strict=True) if f.any()]
    if not ts:
        return None
    return float(max(t.max() for t in ts) - min(t.min() for t in ts))
