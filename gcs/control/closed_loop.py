"""Closed-loop simulation: N drones fly their trajectories through the model with SMC or PID.

Loop structure (all drones at once, numpy-vectorised over N)::

    every 1/motion_rate_hz (50 Hz, the setpoint-stream rate):
        reference ← trajectories at t (feed-forward p̈_d at t + preview);  pump ← spray flag
        thrust, Θ_d ← motion loop(p, v, reference, m̂ from the tank level)
        every dt (default 4 ms: 250 Hz, PX4's attitude-loop rate):
            environment ← disturbances(t)
            Γ ← attitude loop(Θ, ω, Θ_d)
            state ← model.step(state, thrust, Γ, dt)           (RK4)

Before t₀ the drones fly ``settle_time`` seconds on the reference extended backwards (hover
at the start, or cruise into it), so that they start the mission trimmed in the wind as a
real drone would after take-off; nothing of that lead-in enters the figures.

In the code: ``_Clock`` has the two rates and the tick counts, ``_Flight.command`` is the
motion loop, ``_Flight.physics`` the inner loop, ``_Flight.settle`` the lead-in and
``_Flight.fly`` the mission's ticks; ``_Records`` keeps what is recorded, ``_Stats`` the
running figures, ``_path_figures`` the path deviation after the flight.

The controllers see the true state (no estimator noise) and the true tank level, but not the
mass step, the true J or the wind. Both controllers meet identical air for a given
:class:`DisturbanceConfig` (the disturbance process depends on time and seed only).
4 ms against 1 ms changes the bench figures by < 5 %; a 240 s mission of 5 drones takes
≈ 25 s on one core.

Figures (over ``t ≥ stats_from``):

- *tracking error* ``‖p(t) − p_d(t)‖`` at the motion rate: max and RMS per drone. This is the
  strict one — the flown point against where the plan says the drone should be *now*.
- *path deviation*: distance from the flown point to the planned 3-D polyline (nearest
  segment within ±``window`` seconds), the paper's "max trajectory deviation" (≤ the
  tracking error by construction).
- *thrust rate* ``RMS(ΔT/Δt)`` of the thrust command at the motion rate [N/s]: the
  chattering figure (a sign-function SMC makes it jump between extremes every tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from gcs.control.allocation import acceleration_to_thrust_attitude
from gcs.control.disturbances import DisturbanceConfig, Disturbances, disturbance_bounds
from gcs.control.model import Environment, VehicleParams, VehicleState, step
from gcs.control.pid import PIDController, PIDGains
from gcs.control.setpoints import ReferenceBatch, ReferenceSampler, feedforward_acceleration
from gcs.control.smc import MotionOutput, SMCController, SMCGains
from gcs.planning.trajectory import Trajectory


@dataclass(frozen=True)
class SimConfig:
    """Everything a closed-loop run depends on (deterministic given these values)."""

    controller: Literal["smc", "pid"] = "smc"
    smc_gains: SMCGains = field(default_factory=SMCGains.tuned)
    smc_bounds_from_disturbance: bool = True  # set D_v, D_ω from the disturbance config
    pid_gains: PIDGains = field(default_factory=PIDGains.tuned)
    mass_feedforward: bool = True
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    dt: float = 0.004  # s, physics + attitude loop (250 Hz)
    motion_rate_hz: float = 50.0
    duration: float | None = None  # s after the first sample; None: to the last trajectory end
    settle_time: float = 5.0  # s flown before t₀ on the extrapolated start (not in the figures)
    initial_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, added to p(0)
    initial_velocity_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s
    stats_from: float = 0.0  # s after start: ignore the initial transient in the figures
    record_every: int = 1  # keep every k-th motion tick in the result arrays
    path_window: float = 5.0  # s, search window for the path deviation
    abort_error: float | None = 50.0  # m: stop (result.diverged) once a drone is this far off


@dataclass
class SimResult:
    """Flown tracks and figures; arrays are (N, M, …) with M recorded motion ticks."""

    t: np.ndarray  # (M,)
    position: np.ndarray  # (N, M, 3)
    velocity: np.ndarray  # (N, M, 3)
    attitude: np.ndarray  # (N, M, 3)
    reference: np.ndarray  # (N, M, 3) p_d(t)
    thrust: np.ndarray  # (N, M) commanded [N]
    mass: np.ndarray  # (N, M) true mass [kg]
    tank_l: np.ndarray  # (N, M)
    battery_wh: np.ndarray  # (N, M)
    spray: np.ndarray  # (N, M) bool
    tracking_error: np.ndarray  # (N, M) ‖p − p_d‖
    max_tracking_error: np.ndarray  # (N,)
    rms_tracking_error: np.ndarray  # (N,)
    max_path_deviation: np.ndarray  # (N,)
    rms_path_deviation: np.ndarray  # (N,)
    thrust_rate_rms: np.ndarray  # (N,) N/s
    max_tilt: np.ndarray  # (N,) rad, flown
    max_thrust_cmd: np.ndarray  # (N,) N
    max_torque_cmd: np.ndarray  # (N, 3) N·m
    sim_time: float
    config: SimConfig
    diverged: bool = False  # stopped early: a drone left the reference by > abort_error

    def summary(self) -> dict[str, float | bool]:
        """Fleet-wide figures (max over drones, RMS over all samples)."""
        return {
            "max_tracking_error_m": float(self.max_tracking_error.max()),
            "rms_tracking_error_m": float(np.sqrt(np.mean(self.rms_tracking_error**2))),
            "max_path_deviation_m": float(self.max_path_deviation.max()),
            "rms_path_deviation_m": float(np.sqrt(np.mean(self.rms_path_deviation**2))),
            "thrust_rate_rms_n_per_s": float(np.sqrt(np.mean(self.thrust_rate_rms**2))),
            "max_tilt_deg": float(np.degrees(self.max_tilt.max())),
            "mass_drop_fraction": float(1.0 - self.mass[:, -1].min() / self.mass[:, 0].max()),
            "sim_time_s": self.sim_time,
            "diverged": self.diverged,
        }


def _lead_in(sampler: ReferenceSampler, t: float) -> ReferenceBatch:
    """The reference, extended before its start at the first sample's velocity (a = 0, pump
    off): hovering at the start for a plan that starts at rest, cruising into it otherwise."""
    ref = sampler.sample(t)
    if t >= sampler.t_start:
        return ref
    first = sampler.sample(sampler.t_start)
    return ReferenceBatch(
        t=t,
        position=first.position + first.velocity * (t - sampler.t_start),
        velocity=first.velocity,
        acceleration=np.zeros_like(first.acceleration),
        yaw=first.yaw,
        spray=np.zeros_like(first.spray),
    )


def initial_state(
    trajectories: Sequence[Trajectory],
    params: VehicleParams,
    offset: np.ndarray | None = None,
    velocity_offset: np.ndarray | None = None,
    lead_in: float = 0.0,
) -> VehicleState:
    """Drones on their references ``lead_in`` s before the start, attitude and thrust matching
    the reference acceleration, full tank."""
    sampler = ReferenceSampler(trajectories)
    ref = _lead_in(sampler, sampler.t_start - lead_in)
    n = len(trajectories)
    m = np.full(n, params.full_mass)
    cmd = acceleration_to_thrust_attitude(ref.acceleration, ref.yaw, m, params)
    p = ref.position + (0.0 if offset is None else np.asarray(offset, float))
    v = ref.velocity + (0.0 if velocity_offset is None else np.asarray(velocity_offset, float))
    return VehicleState.create(params, p, v=v, att=cmd.att, thrust=cmd.thrust)


def path_deviation(
    flown_t: np.ndarray, flown_p: np.ndarray, traj: Trajectory, window: float = 5.0
) -> np.ndarray:
    """(M,) distance from each flown point to the planned polyline within ±window seconds."""
    a = traj.position[:-1]
    ab = traj.position[1:] - a
    ab2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
    dts = float(np.median(np.diff(traj.t)))
    half = max(int(np.ceil(window / dts)), 1)
    offsets = np.arange(-half, half + 1)
    out = np.empty(len(flown_t))
    centre = np.clip(np.searchsorted(traj.t, flown_t) - 1, 0, len(a) - 1)
    for lo in range(0, len(flown_t), 1024):
        hi = min(lo + 1024, len(flown_t))
        idx = np.clip(centre[lo:hi, None] + offsets[None, :], 0, len(a) - 1)  # (B, W)
        p = flown_p[lo:hi, None, :]
        ap = p - a[idx]
        s = np.clip(np.einsum("bwk,bwk->bw", ap, ab[idx]) / ab2[idx], 0.0, 1.0)
        d = ap - s[..., None] * ab[idx]
        out[lo:hi] = np.sqrt(np.einsum("bwk,bwk->bw", d, d).min(axis=1))
    return out


def _controller(
    cfg: SimConfig, trajectories: Sequence[Trajectory]
) -> SMCController | PIDController:
    """The configured controller on the nominal vehicle; the SMC's bounds D_v, D_ω from the
    disturbance config if asked (and the mass error when there is no mass feed-forward)."""
    nominal = cfg.vehicle
    if cfg.controller == "smc":
        gains = cfg.smc_gains
        if cfg.smc_bounds_from_disturbance:
            speed = max(float(np.linalg.norm(tr.velocity, axis=1).max()) for tr in trajectories)
            d_v, d_w = disturbance_bounds(cfg.disturbance, nominal, speed)
            if not cfg.mass_feedforward:
                # m̂ = full mass: the thrust is off by (m_full/m − 1)(u + G), part of d_v.
                excess = nominal.full_mass / nominal.dry_mass - 1.0
                d_v = d_v + excess * np.array([2.0, 2.0, 9.81])
            gains = gains.with_bounds(d_v, d_w)
        return SMCController(nominal, gains, cfg.mass_feedforward)
    if cfg.controller == "pid":
        return PIDController(nominal, cfg.pid_gains, cfg.mass_feedforward, n=len(trajectories))
    raise ValueError(f"unknown controller {cfg.controller!r}")


@dataclass(frozen=True)
class _Clock:
    """The loop's times: ``n_ticks`` motion ticks of ``dt_motion`` from ``t0`` (after
    ``n_lead`` lead-in ticks), each ``n_inner`` physics steps of ``dt``; ``n_rec`` recorded."""

    t0: float
    dt_motion: float
    n_inner: int
    dt: float
    n_ticks: int
    n_lead: int
    n_rec: int

    @classmethod
    def of(cls, cfg: SimConfig, sampler: ReferenceSampler) -> _Clock:
        t0 = sampler.t_start
        duration = cfg.duration if cfg.duration is not None else sampler.t_end - t0
        dt_motion = 1.0 / cfg.motion_rate_hz
        n_inner = max(round(dt_motion / cfg.dt), 1)
        n_ticks = int(np.floor(duration / dt_motion + 1e-9)) + 1
        return cls(
            t0=t0,
            dt_motion=dt_motion,
            n_inner=n_inner,
            dt=dt_motion / n_inner,
            n_ticks=n_ticks,
            n_lead=round(cfg.settle_time / dt_motion),
            n_rec=(n_ticks + cfg.record_every - 1) // cfg.record_every,
        )


class _Records:
    """The recorded motion ticks (every ``every``-th) and, when that decimates, every tick's
    flown point for the path deviation."""

    def __init__(self, n: int, clock: _Clock, every: int) -> None:
        n_rec = clock.n_rec
        self.every = every
        self.arrays = {
            "position": np.empty((n, n_rec, 3)),
            "velocity": np.empty((n, n_rec, 3)),
            "attitude": np.empty((n, n_rec, 3)),
            "reference": np.empty((n, n_rec, 3)),
            "thrust": np.empty((n, n_rec)),
            "mass": np.empty((n, n_rec)),
            "tank_l": np.empty((n, n_rec)),
            "battery_wh": np.empty((n, n_rec)),
            "spray": np.empty((n, n_rec), dtype=bool),
            "tracking_error": np.empty((n, n_rec)),
        }
        self.t = np.empty(n_rec)
        self.flown = np.empty((n, clock.n_ticks, 3)) if every > 1 else None

    def tick(
        self,
        k: int,
        t: float,
        p: np.ndarray,
        v: np.ndarray,
        state: VehicleState,
        ref: ReferenceBatch,
        thrust: np.ndarray,
        mass: np.ndarray,
        err: np.ndarray,
    ) -> None:
        """Motion tick k: its flown point, and all of it on a recorded tick."""
        if self.flown is not None:
            self.flown[:, k] = p
        if k % self.every != 0:
            return
        j = k // self.every
        rec = self.arrays
        self.t[j] = t
        rec["position"][:, j] = p
        rec["velocity"][:, j] = v
        rec["attitude"][:, j] = state.att
        rec["reference"][:, j] = ref.position
        rec["thrust"][:, j] = thrust
        rec["mass"][:, j] = mass
        rec["tank_l"][:, j] = state.tank_l
        rec["battery_wh"][:, j] = state.battery_wh
        rec["spray"][:, j] = ref.spray
        rec["tracking_error"][:, j] = err

    def trim(self, n_ticks: int) -> None:
        """Keep the first ``n_ticks`` motion ticks (a run that stopped early)."""
        n_kept = (n_ticks - 1) // self.every + 1
        if n_kept < len(self.t):
            self.arrays = {key: val[:, :n_kept] for key, val in self.arrays.items()}
            self.t = self.t[:n_kept]
            if self.flown is not None:
                self.flown = self.flown[:, :n_ticks]

    def flown_points(self) -> np.ndarray:
        """(N, ticks, 3) every motion tick's flown point."""
        return self.flown if self.flown is not None else self.arrays["position"]


class _Stats:
    """The running figures over the ticks at or after ``stats_from``."""

    def __init__(self, n: int) -> None:
        self.err_max = np.zeros(n)
        self.err_sq = np.zeros(n)
        self.n_stat = 0
        self.rate_sq = np.zeros(n)
        self.n_rate = 0
        self.tilt_max = np.zeros(n)
        self.thrust_max = np.zeros(n)
        self.torque_max = np.zeros((n, 3))
        self.prev_thrust: np.ndarray | None = None

    def tick(
        self,
        err: np.ndarray,
        thrust: np.ndarray,
        att: np.ndarray,
        dt_motion: float,
        counted: bool,
    ) -> None:
        """One motion tick: error, thrust rate, tilt and thrust if ``counted``."""
        if counted:
            self.err_max = np.maximum(self.err_max, err)
            self.err_sq += err * err
            self.n_stat += 1
            if self.prev_thrust is not None:
                self.rate_sq += ((thrust - self.prev_thrust) / dt_motion) ** 2
                self.n_rate += 1
            tilt = np.arccos(np.clip(np.cos(att[:, 0]) * np.cos(att[:, 1]), -1, 1))
            self.tilt_max = np.maximum(self.tilt_max, tilt)
            self.thrust_max = np.maximum(self.thrust_max, thrust)
        self.prev_thrust = thrust

    def torque(self, torque: np.ndarray) -> None:
        self.torque_max = np.maximum(self.torque_max, np.abs(torque))


class _Flight:
    """The two loops of the module docstring over one clock, controller, air and plant."""

    def __init__(
        self,
        cfg: SimConfig,
        sampler: ReferenceSampler,
        ctrl: SMCController | PIDController,
        dist: Disturbances,
        plant: VehicleParams,
        clock: _Clock,
    ) -> None:
        self.cfg, self.sampler, self.ctrl, self.dist = cfg, sampler, ctrl, dist
        self.plant, self.clock = plant, clock

    def command(
        self, state: VehicleState, t: float
    ) -> tuple[ReferenceBatch, np.ndarray, np.ndarray, np.ndarray]:
        """The motion loop at t: reference, flown p and v, the clipped thrust command."""
        sampler, ctrl, dt_motion = self.sampler, self.ctrl, self.clock.dt_motion
        ref = _lead_in(sampler, t)
        gains = ctrl.gains
        a_ff = feedforward_acceleration(
            lambda tt: _lead_in(sampler, tt), t, gains.preview, gains.ff_window
        )
        p, v = state.p.copy(), state.v.copy()
        cmd = ctrl.motion(p, v, ref.position, ref.velocity, a_ff, ref.yaw, state.tank_l, dt_motion)
        if isinstance(cmd, MotionOutput):
            cmd = cmd.command
        return ref, p, v, np.clip(cmd.thrust, 0.0, self.cfg.vehicle.max_thrust)

    def physics(
        self,
        state: VehicleState,
        thrust: np.ndarray,
        t: float,
        spray: np.ndarray | bool,
        stats: _Stats | None = None,
    ) -> tuple[VehicleState, Environment]:
        """The attitude loop and the model over one motion tick from t (torques into
        ``stats`` if given); the state after it and the air of its last step."""
        ctrl, dt = self.ctrl, self.clock.dt
        for i in range(self.clock.n_inner):
            env = self.dist.sample(t + i * dt)
            torque = ctrl.attitude(state.att, state.omega, dt)
            if stats is not None:
                stats.torque(torque)
            state = step(state, thrust, torque, dt, self.plant, env, spray)
        return state, env

    def settle(self, state: VehicleState) -> VehicleState:
        """The lead-in ticks before t₀: flown, but no figures and no records."""
        c = self.clock
        for k in range(-c.n_lead, 0):
            t = c.t0 + k * c.dt_motion
            _, _, _, thrust = self.command(state, t)
            state, _ = self.physics(state, thrust, t, False)
        return state

    def fly(self, state: VehicleState, rec: _Records, stats: _Stats) -> tuple[int, bool]:
        """The mission's ticks from t₀; (motion ticks flown, diverged)."""
        c, cfg = self.clock, self.cfg
        mass_offset = np.zeros(len(self.sampler.trajectories))  # the air's, since the last tick
        for k in range(c.n_ticks):
            t = c.t0 + k * c.dt_motion
            ref, p, v, thrust = self.command(state, t)
            err = np.linalg.norm(p - ref.position, axis=1)
            counted = t - c.t0 >= cfg.stats_from - 1e-9
            stats.tick(err, thrust, state.att, c.dt_motion, counted)
            diverged = (
                cfg.abort_error is not None and bool(np.any(err > cfg.abort_error))
            ) or not np.all(np.isfinite(p))
            mass = cfg.vehicle.mass(state.tank_l) + mass_offset
            rec.tick(k, t, p, v, state, ref, thrust, mass, err)
            if diverged:
                return k + 1, True
            if k == c.n_ticks - 1:
                break
            state, env = self.physics(state, thrust, t, ref.spray, stats if counted else None)
            mass_offset = env.mass_offset
        return c.n_ticks, False


def _path_figures(
    trajectories: Sequence[Trajectory],
    ticks_t: np.ndarray,
    flown: np.ndarray,
    cfg: SimConfig,
    t0: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(max, RMS) per drone of the path deviation over the ticks at or after ``stats_from``."""
    n = len(trajectories)
    sel = ticks_t - t0 >= cfg.stats_from - 1e-9
    pdev_max = np.zeros(n)
    pdev_rms = np.zeros(n)
    for i, tr in enumerate(trajectories):
        d = path_deviation(ticks_t[sel], flown[i][sel], tr, cfg.path_window)
        pdev_max[i] = d.max() if d.size else 0.0
        pdev_rms[i] = np.sqrt(np.mean(d * d)) if d.size else 0.0
    return pdev_max, pdev_rms


def simulate(trajectories: Sequence[Trajectory], config: SimConfig | None = None) -> SimResult:
    """Fly all trajectories closed-loop (see the module docstring); deterministic."""
    cfg = config or SimConfig()
    trajectories = list(trajectories)
    n = len(trajectories)
    sampler = ReferenceSampler(trajectories)
    nominal = cfg.vehicle
    plant = nominal.with_inertia_error(cfg.disturbance.inertia_error)
    dist = Disturbances(cfg.disturbance, n)
    ctrl = _controller(cfg, trajectories)
    clock = _Clock.of(cfg, sampler)
    state = initial_state(
        trajectories,
        nominal,
        np.asarray(cfg.initial_offset),
        np.asarray(cfg.initial_velocity_offset),
        lead_in=clock.n_lead * clock.dt_motion,
    )
    flight = _Flight(cfg, sampler, ctrl, dist, plant, clock)
    state = flight.settle(state)
    rec = _Records(n, clock, cfg.record_every)
    stats = _Stats(n)
    n_ticks, diverged = flight.fly(state, rec, stats)
    rec.trim(n_ticks)
    ticks_t = clock.t0 + np.arange(n_ticks) * clock.dt_motion
    pdev_max, pdev_rms = _path_figures(trajectories, ticks_t, rec.flown_points(), cfg, clock.t0)
    r = rec.arrays
    return SimResult(
        t=rec.t,
        position=r["position"],
        velocity=r["velocity"],
        attitude=r["attitude"],
        reference=r["reference"],
        thrust=r["thrust"],
        mass=r["mass"],
        tank_l=r["tank_l"],
        battery_wh=r["battery_wh"],
        spray=r["spray"],
        tracking_error=r["tracking_error"],
        max_tracking_error=stats.err_max,
        rms_tracking_error=np.sqrt(stats.err_sq / max(stats.n_stat, 1)),
        max_path_deviation=pdev_max,
        rms_path_deviation=pdev_rms,
        thrust_rate_rms=np.sqrt(stats.rate_sq / max(stats.n_rate, 1)),
        max_tilt=stats.tilt_max,
        max_thrust_cmd=stats.thrust_max,
        max_torque_cmd=stats.torque_max,
        sim_time=float((n_ticks - 1) * clock.dt_motion),
        config=cfg,
        diverged=diverged,
    )
