"""Setpoint streams: what the vehicle layer sends to the autopilots, as bounded generators.

Two streams, both generators that compute one tick at a time (memory O(N), never a list of
the mission; a 20-minute, 5-drone mission at 50 Hz is 60 000 ticks computed on demand):

**Trajectory stream** (:func:`trajectory_stream`, :func:`fleet_trajectory_stream`): at 50 Hz,
per drone, position, velocity, acceleration feed-forward, yaw and spray on/off, sampled from
the plan's :class:`Trajectory` — what an autopilot's offboard position controller tracks
(``SET_POSITION_TARGET_LOCAL_NED`` / ``…_GLOBAL_INT``). Values stay in ENU; the vehicle layer
converts to each autopilot's NED frame at the MAVLink edge (``gcs.geo``), where it knows
that vehicle's origin.

**SMC stream** (:func:`smc_stream`): a closed-loop coroutine. Each tick the caller sends the
latest state estimate of its N vehicles (:class:`StateEstimate`: ENU position, velocity,
tank litres from telemetry, mission time) and receives an :class:`AttitudeTarget`:
the SMC motion loop's attitude as a quaternion and a normalised thrust, ready for
``SET_ATTITUDE_TARGET``::

    gen = smc_stream(trajectories, params)
    target = next(gen)            # prime: returns None
    target = gen.send(estimate)   # every 20 ms (50 Hz) from a monotonic loop

- Quaternion: (w, x, y, z), rotation body **FRD → world NED** (MAVLink/PX4 convention),
  converted from our ENU/FLU attitude by :func:`gcs.control.frames.quat_ned_frd_from_euler_enu`.
- Thrust: ``T / T_max`` in [0, 1], the collective thrust normalised by the vehicle's maximum
  (PX4 reads the field as normalised collective thrust; its hover value ≈ m g / T_max, so
  ``VehicleParams.max_thrust`` must be the airframe's true maximum for the mass law to hold).
- Mass: m̂ = dry mass + ρ × the tank level reported by telemetry (unless feed-forward is off).
- Time: the estimate's ``t`` (mission seconds) indexes the reference, so a late tick tracks
  the reference at the right time instead of drifting; ``t=None`` uses tick × 1/rate.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.control.frames import quat_ned_frd_from_euler_enu
from gcs.control.model import VehicleParams
from gcs.control.smc import SMCController, SMCGains
from gcs.planning.trajectory import Trajectory

STREAM_RATE_HZ = 50.0


@dataclass(frozen=True)
class ReferenceBatch:
    """The reference of N drones at time t (ENU, SI; yaw ENU rad)."""

    t: float
    position: np.ndarray  # (N, 3)
    velocity: np.ndarray  # (N, 3)
    acceleration: np.ndarray  # (N, 3)
    yaw: np.ndarray  # (N,)
    spray: np.ndarray  # (N,) bool


def feedforward_acceleration(
    sample: Callable[[Any], ReferenceBatch], t: float | np.ndarray, preview: float, window: float
) -> np.ndarray:
    """(N, 3) feed-forward p̈_d: the planned acceleration at ``t + preview``, or its mean over
    a ``window`` centred there (5 samples) — the plan is known ahead, so this smoothing
    costs no lag; it keeps content the vehicle cannot fly (a jittery plan) out of the
    attitude loop. ``preview = window = 0`` is the paper's p̈_d(t)."""
    if window <= 0.0:
        return sample(t + preview).acceleration
    offsets = np.linspace(-0.5 * window, 0.5 * window, 5)
    return np.mean([sample(t + preview + o).acceleration for o in offsets], axis=0)


class ReferenceSampler:
    """Vectorised sampling of N trajectories at one time (O(N) work per call, no copies).

    Same interpolation as :meth:`Trajectory.sample`: linear, yaw on the unwrapped angle,
    clamped outside each trajectory's span; spray on between two samples only where both
    are on, the planner's coverage model (the pump runs from a run's first pump-on sample
    to its last, ``gcs.coverage.raster``): holding the preceding sample's flag instead ran
    every pump one sample period (0.4 m at 4 m/s) past the end of its planned run.
    """

    def __init__(self, trajectories: Sequence[Trajectory]) -> None:
        if not trajectories:
            raise ValueError("need at least one trajectory")
        self.trajectories = list(trajectories)
        self._t = [tr.t for tr in self.trajectories]
        self._cols = [
            np.column_stack([tr.position, tr.velocity, tr.acceleration, np.unwrap(tr.yaw)])
            for tr in self.trajectories
        ]
        self._spray = [tr.spray for tr in self.trajectories]
        self.n = len(self.trajectories)
        self.t_start = min(float(t[0]) for t in self._t)
        self.t_end = max(float(t[-1]) for t in self._t)

    def sample(self, t: float | np.ndarray) -> ReferenceBatch:
        """All drones at time ``t``, or drone i at ``t[i]`` when ``t`` is an (N,) array (drones
        on their own clocks, e.g. one resuming from a breakpoint); ``batch.t`` is then the
        earliest of them."""
        times = np.broadcast_to(np.asarray(t, dtype=float), (self.n,))
        out = np.empty((self.n, 10))
        spray = np.empty(self.n, dtype=bool)
        for i, (ts, cols, sp) in enumerate(zip(self._t, self._cols, self._spray, strict=True)):
            tc = min(max(float(times[i]), ts[0]), ts[-1])
            k = int(np.searchsorted(ts, tc, side="right")) - 1
            k = min(max(k, 0), len(ts) - 2)
            w = (tc - ts[k]) / (ts[k + 1] - ts[k])
            out[i] = cols[k] + w * (cols[k + 1] - cols[k])
            spray[i] = sp[k] if w <= 0.0 else sp[k + 1] if w >= 1.0 else sp[k] and sp[k + 1]
        yaw = (out[:, 9] + np.pi) % (2 * np.pi) - np.pi
        t0 = float(t) if np.ndim(t) == 0 else float(np.min(times))
        return ReferenceBatch(t0, out[:, 0:3], out[:, 3:6], out[:, 6:9], yaw, spray)


@dataclass(frozen=True)
class TrajectorySetpoint:
    """One drone's offboard position setpoint (ENU)."""

    t: float
    position: np.ndarray  # (3,) m
    velocity: np.ndarray  # (3,) m/s
    acceleration: np.ndarray  # (3,) m/s², feed-forward
    yaw: float  # rad ENU
    spray: bool


def _ticks(t_start: float, t_end: float, rate_hz: float) -> Iterator[float]:
    dt = 1.0 / rate_hz
    k = 0
    while True:
        t = t_start + k * dt
        if t > t_end + 1e-9:
            return
        yield t
        k += 1


def trajectory_stream(
    trajectory: Trajectory, rate_hz: float = STREAM_RATE_HZ, hold: float = 0.0
) -> Generator[TrajectorySetpoint, None, None]:
    """One drone's setpoints at ``rate_hz`` over its trajectory (+ ``hold`` s at the end)."""
    sampler = ReferenceSampler([trajectory])
    for t in _ticks(float(trajectory.t[0]), float(trajectory.t[-1]) + hold, rate_hz):
        b = sampler.sample(t)
        yield TrajectorySetpoint(
            t, b.position[0], b.velocity[0], b.acceleration[0], float(b.yaw[0]), bool(b.spray[0])
        )


def fleet_trajectory_stream(
    trajectories: Sequence[Trajectory], rate_hz: float = STREAM_RATE_HZ, hold: float = 0.0
) -> Generator[ReferenceBatch, None, None]:
    """All drones' setpoints per tick, as one (N, …) batch, from the earliest start to the
    latest end (a finished drone holds its last point)."""
    sampler = ReferenceSampler(trajectories)
    for t in _ticks(sampler.t_start, sampler.t_end + hold, rate_hz):
        yield sampler.sample(t)


@dataclass(frozen=True)
class StateEstimate:
    """What telemetry says about N vehicles, in the control layer's frames (ENU/FLU)."""

    position: np.ndarray  # (N, 3) m
    velocity: np.ndarray  # (N, 3) m/s
    tank_l: np.ndarray  # (N,) litres left
    t: float | None = None  # mission time [s]
    attitude: np.ndarray | None = None  # (N, 3) ZYX Euler rad; unused by the motion loop


@dataclass(frozen=True)
class AttitudeTarget:
    """A ``SET_ATTITUDE_TARGET`` per vehicle (body rates not set: use the type_mask to ignore)."""

    t: float
    q_ned_frd: np.ndarray  # (N, 4) (w, x, y, z), body FRD → NED
    thrust: np.ndarray  # (N,) normalised collective thrust T/T_max ∈ [0, 1]
    attitude_enu: np.ndarray  # (N, 3) the same attitude as ENU/FLU Euler, for logs
    thrust_n: np.ndarray  # (N,) the same thrust in newtons
    spray: np.ndarray  # (N,) bool, the reference pump state
    done: bool  # the reference has ended (the target then holds the last point)


def smc_stream(
    trajectories: Sequence[Trajectory],
    params: VehicleParams,
    gains: SMCGains | None = None,
    mass_feedforward: bool = True,
    rate_hz: float = STREAM_RATE_HZ,
) -> Generator[AttitudeTarget | None, StateEstimate, None]:
    """The SMC motion loop as a coroutine: send a :class:`StateEstimate`, get an
    :class:`AttitudeTarget`. Runs until closed; after the reference ends it holds the end."""
    sampler = ReferenceSampler(trajectories)
    ctrl = SMCController(params, gains or SMCGains.tuned(), mass_feedforward)
    k = 0
    t_prev: float | None = None
    est = yield None
    while True:
        t = est.t if est.t is not None else sampler.t_start + k / rate_hz
        # The integral runs on the estimates' own clock: a late tick integrates its true
        # interval, clamped so one stall cannot wind it up.
        dt = 1.0 / rate_hz if t_prev is None else min(max(t - t_prev, 1e-3), 0.1)
        t_prev = t
        ref = sampler.sample(t)
        g = ctrl.gains
        a_ff = feedforward_acceleration(sampler.sample, t, g.preview, g.ff_window)
        out = ctrl.motion(
            np.asarray(est.position, float),
            np.asarray(est.velocity, float),
            ref.position,
            ref.velocity,
            a_ff,
            ref.yaw,
            np.asarray(est.tank_l, float),
            dt=dt,
        )
        cmd = out.command
        target = AttitudeTarget(
            t=t,
            q_ned_frd=quat_ned_frd_from_euler_enu(cmd.att),
            thrust=np.clip(cmd.thrust / params.max_thrust, 0.0, 1.0),
            attitude_enu=cmd.att,
            thrust_n=cmd.thrust,
            spray=ref.spray,
            done=t >= sampler.t_end,
        )
        k += 1
        est = yield target
