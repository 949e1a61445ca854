"""The one clock and the setpoint stream of a mission (:class:`StreamMixin` of
:class:`gcs.mission.runtime.MissionRuntime`).

Groups and clocks. Vehicles that start the plan together form a *cohort* (the formation at
the start; one vehicle resuming from a breakpoint later). One mission clock ``c`` runs at
``time_scale`` × wall time (the simulator's speed-up; 1 for real vehicles) and is frozen while
paused; vehicle i flies its trajectory at ``τᵢ = c + δᵢ``, with δᵢ fixed when its cohort starts
the plan (the formation shares one δ, so the plan's separation holds).

One stream. A single asyncio task streams every vehicle: tick k is due at ``t0 + k/rate`` on the
loop's monotonic clock (not ``sleep(1/rate)`` after the work, which drifts by the work time);
a tick that is late by more than a period is skipped rather than sent in a burst, and counted.

Control modes. ``trajectory`` (default): ``SET_POSITION_TARGET_GLOBAL_INT`` with the plan's
velocity and acceleration feed-forward, altitude above each vehicle's home (sent as home's
AMSL altitude plus it to PX4, :meth:`VehicleLink.setpoint_altitude`): the plan's
ENU about the plan origin goes through :class:`gcs.geo.LocalFrame` to lat/lon, so no vehicle's
local frame is assumed (DESIGN §3); plan z is height above each vehicle's home (flat field).
``smc``: while spraying, the paper's SMC motion loop (:class:`gcs.control.smc.SMCController`,
one per vehicle, mass from the tank level in telemetry) runs on live telemetry (position in the
plan frame, ENU velocity) each tick and sends ``SET_ATTITUDE_TARGET`` (quaternion FRD→NED,
thrust normalised by ``vehicle.max_thrust``, which must be the airframe's true maximum); take-
off, transit and the descent stay position setpoints. Run it at ≥ 40 Hz of mission time.

Drag. In both modes the plan's acceleration feed-forward carries each vehicle's linear drag at
the plan's velocity, ``k̂ᵢ v_plan``, with k̂ᵢ identified in flight from its attitude and
velocity (:mod:`gcs.control.drag`; off with ``drag_feedforward=False``).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.control.frames import quat_ned_frd_from_euler_enu
from gcs.control.setpoints import feedforward_acceleration
from gcs.control.smc import SMCController
from gcs.geo import yaw_enu_to_ned
from gcs.mission.state import Phase
from gcs.vehicle.autopilot import Mode
from gcs.vehicle.link import PositionSetpoint


@dataclass
class StreamStats:
    ticks: int = 0
    skipped: int = 0
    lateness: deque[float] = field(default_factory=lambda: deque(maxlen=20000))

    def summary(self) -> dict[str, float]:
        a = np.asarray(self.lateness) if self.lateness else np.zeros(1)
        return {
            "ticks": self.ticks,
            "skipped": self.skipped,
            "late_p50_ms": float(np.percentile(a, 50) * 1e3),
            "late_p99_ms": float(np.percentile(a, 99) * 1e3),
            "late_max_ms": float(a.max() * 1e3),
        }


class StreamMixin:
    """The mission clock, the stream task and its tick, the setpoints it sends."""

    @property
    def tau(self) -> float:
        """The formation's mission time (the first live member's τᵢ)."""
        return self.tau_of(self.cohorts[0].members[0])

    def tau_of(self, i: int) -> float:
        """Vehicle i's mission time: where it is in its trajectory (its start before that)."""
        if math.isnan(self.delta[i]):
            return float(self.start_tau[i])
        return float(min(self.clock + self.delta[i], self.t_end[i] + self.cfg.end_hold_s))

    async def run(self) -> dict[str, Any]:
        """Fly the whole mission (preflight, then :meth:`fly`); returns :meth:`summary`."""
        await self.preflight()
        return await self.fly()

    async def fly(self) -> dict[str, Any]:
        """Everything after a passed :meth:`preflight`: take-off to the last landing."""
        first = self.cohorts[0]
        await self._launch(first)
        flying = any(self.runs[i].phase == Phase.TRANSIT for i in first.members)
        up = [
            i for i in first.members if self.links[i].state().armed or self.links[i].state().in_air
        ]
        if not flying and not up:
            raise RuntimeError("no vehicle got airborne")
        loop = asyncio.get_running_loop()
        self._t_base = loop.time()
        try:
            # nobody flies the plan, but one that failed in the air (a take-off short of its
            # layer) is kept commanded by the stream's watch until it is down
            await self._stream()
        finally:
            for t in list(self._tasks):
                t.cancel()
        if not flying:
            self._event(None, f"no vehicle got airborne: {up}, up when they failed, are down")
            raise RuntimeError("no vehicle got airborne")
        return self.summary()

    def _start_stream(self, i: int, now: float) -> None:
        self.runs[i].streaming = True
        self._stream_since[i] = now
        self._offboard_seen[i] = False
        self._hb_mark[i] = self.links[i].state().heartbeats + 1  # the next may be in flight

    async def _stream(self) -> None:
        loop = asyncio.get_running_loop()
        dt = 1.0 / self.cfg.rate_hz
        t0 = loop.time()
        k = 0
        while not self.finished:
            now = loop.time()
            due = t0 + k * dt
            self.stats.lateness.append(max(0.0, now - due))
            self._tick(now)
            self.stats.ticks += 1
            k += 1
            if loop.time() > t0 + k * dt + dt:  # more than a period late: skip, do not burst
                missed = int((loop.time() - t0) / dt) - k + 1
                self.stats.skipped += missed
                k += missed
            await asyncio.sleep(max(0.0, t0 + k * dt - loop.time()))

    def _clock_at(self, now: float) -> float:
        if self.paused or self.regrouping:
            return self.clock
        return self._clock_base + (now - self._t_base) * self.cfg.time_scale

    def _tick(self, now: float) -> None:
        """One tick of the stream: the clock, each vehicle's link watched (lost, taken over,
        its pump; :mod:`.failsafe`) and its phase stepped (:mod:`.phases`), the wind, the
        guard, the regroup after a resume, each cohort's assembly, the setpoints, the end."""
        mono = time.monotonic()
        states = [self.links[i].state() if i in self.cohort_of else None for i in range(self.n)]
        self.clock = self._clock_at(now)
        for i in self.cohort_of:
            self._watch_link(i, states[i], mono)
            if not self.runs[i].lost:
                self._step(i, states[i], mono)
                if states[i].in_air:
                    self._sample_drag(i, states[i], mono)
        self._check_wind(mono, states)
        self._guard_proximity(states)
        self._advance_regroup(states, now)
        for cohort in self.cohorts:
            self._advance_cohort(cohort, states, now)
        self._send_all(states, now)
        self._maybe_finish(states)

    def _transit_point(self, i: int, now: float) -> np.ndarray:
        cohort = self.cohort_of[i]
        target = np.array([*self._start[i, :2], self.transit_alt[i]])
        if cohort.stage == "descend":
            return self._start[i].copy()
        a = self._transit_from[i]
        d = target - a
        length = float(np.linalg.norm(d))
        run = (now - cohort.t0) * self.cfg.transit_speed * self.cfg.time_scale
        return target if length <= run or length < 1e-6 else a + d * (run / length)

    def _sample_drag(self, i: int, s: Any, mono: float) -> None:
        """Vehicle i's telemetry into its drag estimate (physical time: the simulator's
        speed-up included); an event once the estimate stands on its own samples."""
        est = self._drag[i]
        if not est.add(mono * self.cfg.time_scale, s.velocity_enu, s.attitude, s.wind_enu):
            return
        how = est.identified
        if how is not None and self._drag_told.get(i) != how:
            self._drag_told[i] = how
            used = "fed forward" if self.cfg.drag_feedforward else "not fed forward"
            self._event(i, f"drag identified in flight ({how}): {est.k:.2f} s⁻¹ ({used})")

    def _drag_feedforward(self, i: int, velocity_plan: np.ndarray) -> np.ndarray:
        """Vehicle i's identified drag at the plan's velocity [m/s², ENU] (``.drag``)."""
        if not self.cfg.drag_feedforward:
            return np.zeros(3)
        return self._drag[i].feedforward(velocity_plan, time.monotonic() * self.cfg.time_scale)

    def _smc_setpoint(self, i: int, s: Any, tau: float) -> tuple[np.ndarray, float]:
        """SET_ATTITUDE_TARGET (q FRD→NED, normalised thrust) of vehicle i's SMC at τ."""
        ctrl = self._smc.get(i)
        if ctrl is None:
            ctrl = self._smc[i] = SMCController(self.cfg.vehicle, self._gains, True)
        prev = self._smc_t.get(i)
        dt = 1.0 / self.cfg.rate_hz * self.cfg.time_scale if prev is None else tau - prev
        self._smc_t[i] = tau
        times = np.full(self.n, tau)
        ref = self.sampler.sample(times)
        g = ctrl.gains
        a_ff = feedforward_acceleration(self.sampler.sample, times, g.preview, g.ff_window)
        a_ff[i] += self._drag_feedforward(i, ref.velocity[i])
        p = np.array([[s.enu[0], s.enu[1], s.alt_rel]])
        v = np.array([s.velocity_enu])
        tank = s.tank_l if math.isfinite(s.tank_l) else self.cfg.vehicle.tank_capacity_l
        out = ctrl.motion(
            p,
            v,
            ref.position[i : i + 1],
            ref.velocity[i : i + 1],
            a_ff[i : i + 1],
            ref.yaw[i : i + 1],
            np.array([tank]),
            dt=float(min(max(dt, 1e-3), 0.1)),
        )
        cmd = out.command
        q = quat_ned_frd_from_euler_enu(cmd.att)[0]
        thrust = float(np.clip(cmd.thrust[0] / self.cfg.vehicle.max_thrust, 0.0, 1.0))
        return q, thrust

    def _send_all(self, states: Sequence[Any], now: float) -> None:
        live = self._live()
        if not live or self.paused:
            return
        in_plan = [i for i in live if self.cohort_of[i].stage == "plan"]
        taus = np.array([self.tau_of(i) for i in range(self.n)])
        ref = self.sampler.sample(taus) if in_plan else None
        pts = np.empty((len(live), 3))
        for j, i in enumerate(live):
            pts[j] = ref.position[i] if i in in_plan else self._transit_point(i, now)
        lon, lat = self.frame.to_lonlat(pts[:, 0], pts[:, 1])
        for j, i in enumerate(live):
            link, r = self.links[i], self.runs[i]
            if i in in_plan and self.regrouping:
                # the clock waits: fly to the frozen τ's position, pump off
                assert ref is not None
                yaw = float(yaw_enu_to_ned(ref.yaw[i]))
                link.send_setpoint(
                    PositionSetpoint(float(lat[j]), float(lon[j]), float(pts[j, 2]), yaw_ned=yaw)
                )
                if r.phase == Phase.SPRAYING:
                    self._set_flow(i, False, states[i], ref.velocity[i])
            elif i in in_plan:
                assert ref is not None
                if self.cfg.control == "smc" and r.phase == Phase.SPRAYING:
                    q, thrust = self._smc_setpoint(i, states[i], float(taus[i]))
                    link.send_attitude(q, thrust)
                else:
                    v = ref.velocity[i]
                    a = ref.acceleration[i] + self._drag_feedforward(i, v)
                    link.send_setpoint(
                        PositionSetpoint(
                            float(lat[j]),
                            float(lon[j]),
                            float(pts[j, 2]),
                            (float(v[1]), float(v[0]), float(-v[2])),
                            (float(a[1]), float(a[0]), float(-a[2])),
                            float(yaw_enu_to_ned(ref.yaw[i])),
                        )
                    )
                if r.phase == Phase.SPRAYING:
                    planned = bool(ref.spray[i])
                    if planned and self._in_drift_buffer(i, states[i], ref.position[i]):
                        planned = False
                    self._set_flow(i, planned, states[i], ref.velocity[i])
            else:
                yaw = float(yaw_enu_to_ned(self._start_yaw[i]))
                link.send_setpoint(
                    PositionSetpoint(float(lat[j]), float(lon[j]), float(pts[j, 2]), yaw_ned=yaw)
                )
            if (
                states[i].mode != Mode.OFFBOARD
                and now - self._stream_since[i] >= self.cfg.offboard_warmup_s
                and now - self._offboard_asked[i] > 1.5
            ):
                self._offboard_asked[i] = now
                self._hb_mark[i] = states[i].heartbeats
                self._spawn(link.start_offboard(), i, "offboard")


async def wait_for(cond: Any, timeout: float, what: str) -> None:
    """Poll ``cond()`` every 50 ms on the running loop; TimeoutError naming ``what``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise TimeoutError(f"{what}: not within {timeout} s")
        await asyncio.sleep(0.05)
