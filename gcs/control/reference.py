"""Reference trajectories for tests and benchmarks, built as planner-style :class:`Trajectory`.

Paths are chains of straight segments and circular arcs in the horizontal plane at a fixed
height. The speed profile is the fastest one with ``v ≤ v_max``, ``v²/r ≤ a_max`` on arcs
and ``|v̇| ≤ a_max`` along the path (a forward–backward pass on a 1 cm arc-length grid); the
acceleration is ``v̇ t̂ + v²κ n̂``, so it steps where an arc meets a line, as a planner's
does. Spray is on along straight segments only. Yaw is the path heading (ENU, 0 = east).

Formations are translated copies: drone i flies the leader's trajectory shifted by a world
offset, which is the planner's lane-frame formation on straight lanes and U-turns
(``gcs.planning.formation``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.planning.trajectory import Trajectory


@dataclass(frozen=True)
class Line:
    """Straight segment from the current point along ``heading`` [rad ENU] for ``length`` [m]."""

    length: float


@dataclass(frozen=True)
class Arc:
    """Circular arc of ``radius`` [m] turning ``sweep`` [rad] (positive = left/CCW)."""

    radius: float
    sweep: float


def _geometry(
    start: tuple[float, float], heading: float, segments: list[Line | Arc], ds: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Fine arc-length grid: s, xy (M,2), heading (M,), curvature (M,), on-line flag (M,)."""
    xs, hs, ks, lines = (
        [np.array([start], float)],
        [np.array([heading])],
        [np.zeros(1)],
        [np.ones(1, bool)],
    )
    p = np.array(start, dtype=float)
    h = float(heading)
    for seg in segments:
        if isinstance(seg, Line):
            n = max(int(np.ceil(seg.length / ds)), 1)
            s = np.linspace(0, seg.length, n + 1)[1:]
            pts = p + s[:, None] * np.array([np.cos(h), np.sin(h)])
            xs.append(pts)
            hs.append(np.full(n, h))
            ks.append(np.zeros(n))
            lines.append(np.ones(n, bool))
            p = pts[-1]
        else:
            length = abs(seg.sweep) * seg.radius
            n = max(int(np.ceil(length / ds)), 1)
            sgn = np.sign(seg.sweep)
            centre = p + seg.radius * np.array([-np.sin(h), np.cos(h)]) * sgn
            ang = np.linspace(0, seg.sweep, n + 1)[1:]
            a0 = np.arctan2(p[1] - centre[1], p[0] - centre[0])
            pts = centre + seg.radius * np.column_stack([np.cos(a0 + ang), np.sin(a0 + ang)])
            xs.append(pts)
            hs.append(h + ang)
            ks.append(np.full(n, sgn / seg.radius))
            lines.append(np.zeros(n, bool))
            p = pts[-1]
            h = h + seg.sweep
    xy = np.concatenate(xs)
    seglen = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seglen)])
    return s, xy, np.concatenate(hs), np.concatenate(ks), np.concatenate(lines)


def _speed_profile(
    s: np.ndarray, kappa: np.ndarray, v_max: float, a_max: float, v0: float, v1: float
) -> np.ndarray:
    vlim = np.minimum(v_max, np.sqrt(a_max / np.maximum(np.abs(kappa), 1e-9)))
    v = vlim.copy()
    v[0] = min(v[0], v0)
    ds = np.diff(s)
    for i in range(1, len(s)):  # forward: accelerate at most a_max
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a_max * ds[i - 1]))
    v[-1] = min(v[-1], v1)
    for i in range(len(s) - 2, -1, -1):  # backward: decelerate at most a_max
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a_max * ds[i]))
    return v


def path_trajectory(
    segments: list[Line | Arc],
    *,
    start: tuple[float, float] = (0.0, 0.0),
    heading: float = 0.0,
    height: float = 3.0,
    v_max: float = 5.0,
    a_max: float = 2.0,
    v_start: float = 0.0,
    v_end: float = 0.0,
    dt: float = 0.05,
    t0: float = 0.0,
) -> Trajectory:
    """Time-parameterise a line/arc chain (see the module docstring)."""
    s, xy, hd, kappa, on_line = _geometry(start, heading, segments, ds=0.01)
    v = _speed_profile(s, kappa, v_max, a_max, v_start, v_end)
    vm = 0.5 * (v[1:] + v[:-1])
    dts = np.diff(s) / np.maximum(vm, 1e-6)
    ts = np.concatenate([[0.0], np.cumsum(dts)])
    t = np.arange(0.0, ts[-1] + 1e-9, dt)
    if t[-1] < ts[-1] - 1e-9:
        t = np.append(t, ts[-1])
    si = np.interp(t, ts, s)
    x = np.interp(si, s, xy[:, 0])
    y = np.interp(si, s, xy[:, 1])
    h = np.interp(si, s, hd)
    vi = np.interp(si, s, v)
    # Tangential acceleration v dv/ds on the grid; curvature held per grid cell (no blur).
    dvds = np.gradient(v, s)
    at = np.interp(si, s, v * dvds)
    idx = np.clip(np.searchsorted(s, si, side="right") - 1, 0, len(s) - 1)
    k = kappa[np.minimum(idx + 1, len(s) - 1)]
    tang = np.column_stack([np.cos(h), np.sin(h)])
    norm = np.column_stack([-np.sin(h), np.cos(h)])
    acc = at[:, None] * tang + (vi**2 * k)[:, None] * norm
    spray = on_line[np.minimum(idx + 1, len(s) - 1)]
    kk = len(t)
    return Trajectory(
        t=t + t0,
        position=np.column_stack([x, y, np.full(kk, height)]),
        velocity=np.column_stack([vi[:, None] * tang, np.zeros(kk)]),
        acceleration=np.column_stack([acc, np.zeros(kk)]),
        yaw=(h + np.pi) % (2 * np.pi) - np.pi,
        spray=spray,
    )


def translated(traj: Trajectory, offset: tuple[float, float, float]) -> Trajectory:
    """The same trajectory shifted by a world offset (a formation slot)."""
    return Trajectory(
        t=traj.t,
        position=traj.position + np.asarray(offset, dtype=float),
        velocity=traj.velocity,
        acceleration=traj.acceleration,
        yaw=traj.yaw,
        spray=traj.spray,
    )


def line(length: float = 100.0, speed: float = 5.0, height: float = 3.0, **kw: float) -> Trajectory:
    """A straight east-bound line flown at ``speed`` from start to end (no ramps)."""
    return path_trajectory(
        [Line(length)], v_max=speed, v_start=speed, v_end=speed, height=height, **kw
    )


def u_turn(
    lane: float = 60.0, radius: float = 7.5, speed: float = 5.0, a_max: float = 2.0, **kw: float
) -> Trajectory:
    """Lane – 180° turn (radius 7.5 m: lanes 15 m apart) – lane back, starting at speed."""
    return path_trajectory(
        [Line(lane), Arc(radius, np.pi), Line(lane)],
        v_max=speed,
        a_max=a_max,
        v_start=speed,
        v_end=speed,
        **kw,
    )


def circle(radius: float = 10.0, speed: float = 4.0, laps: float = 1.0, **kw: float) -> Trajectory:
    """A circle flown at constant speed (centripetal ``speed²/radius``)."""
    a = speed**2 / radius
    return path_trajectory(
        [Arc(radius, 2 * np.pi * laps)],
        v_max=speed,
        a_max=a * 1.0001,
        v_start=speed,
        v_end=speed,
        **kw,
    )


def step(
    start: tuple[float, float, float] = (0.0, 0.0, 3.0),
    jump: tuple[float, float, float] = (2.0, 0.0, 0.0),
    t_step: float = 1.0,
    duration: float = 10.0,
    yaw: float = 0.0,
    dt: float = 0.05,
) -> Trajectory:
    """Hover at ``start``, then a position step by ``jump`` at ``t_step`` (v = a = 0)."""
    t = np.arange(0.0, duration + 1e-9, dt)
    pos = np.tile(np.asarray(start, float), (len(t), 1))
    pos[t >= t_step] += np.asarray(jump, float)
    z = np.zeros((len(t), 3))
    return Trajectory(t, pos, z, z.copy(), np.full(len(t), yaw), np.zeros(len(t), bool))


def field_lanes(
    lanes: int = 6,
    lane_length: float = 150.0,
    spacing: float = 15.0,
    speed: float = 5.0,
    a_max: float = 2.0,
    height: float = 3.0,
    dt: float = 0.05,
) -> Trajectory:
    """Boustrophedon over the paper's 90 m × 150 m field: lanes along x, U-turns, from rest."""
    segs: list[Line | Arc] = []
    for i in range(lanes):
        segs.append(Line(lane_length))
        if i < lanes - 1:
            segs.append(Arc(spacing / 2.0, np.pi if i % 2 == 0 else -np.pi))
    return path_trajectory(
        segs,
        start=(0.0, spacing / 2.0),
        heading=0.0,
        height=height,
        v_max=speed,
        a_max=a_max,
        dt=dt,
    )


def formation(leader: Trajectory, n: int = 5, spacing: float = 3.0) -> list[Trajectory]:
    """Leader plus followers at ±spacing, ±2·spacing across the lanes (index 0 = leader)."""
    offs = [0.0]
    k = 1
    while len(offs) < n:
        offs.append(k * spacing)
        if len(offs) < n:
            offs.append(-k * spacing)
        k += 1
    return [translated(leader, (0.0, o, 0.0)) for o in offs]


def paper_field(n: int = 5, dt: float = 0.05) -> list[Trajectory]:
    """The built-in reference: 6 lanes × 150 m, 15 m apart, U-turns, 5 m/s, 5 drones 3 m apart."""
    return formation(field_lanes(dt=dt), n=n, spacing=3.0)


def consistency(traj: Trajectory, percentile: float = 99.0) -> tuple[float, float]:
    """(|v − dp/dt| [m/s], |a − dv/dt| [m/s²]) at the given percentile over the samples,
    derivatives by central differences.

    A tracking controller is told p_d, ṗ_d and p̈_d at once; if they disagree it is asked
    for two motions at the same time. A self-consistent plan scores ≈ 0 here (the
    percentile ignores the one-sample smear of acceleration steps).
    """
    v_num = np.gradient(traj.position, traj.t, axis=0)
    a_num = np.gradient(traj.velocity, traj.t, axis=0)
    dv = np.linalg.norm(v_num - traj.velocity, axis=1)
    da = np.linalg.norm(a_num - traj.acceleration, axis=1)
    return float(np.percentile(dv, percentile)), float(np.percentile(da, percentile))


def rederived(traj: Trajectory) -> Trajectory:
    """The same positions, yaw and spray with velocity and acceleration re-derived from the
    positions (central differences): a self-consistent reference from an inconsistent plan."""
    v = np.gradient(traj.position, traj.t, axis=0)
    a = np.gradient(v, traj.t, axis=0)
    return Trajectory(traj.t, traj.position, v, a, traj.yaw, traj.spray)
