"""The pump and its guard (:class:`PumpMixin` of :class:`gcs.mission.runtime.MissionRuntime`).

Pump. At each tick the planned spray flag of a spraying vehicle is compared with the pump state
last commanded; a change fires one ``set_pump`` (a task, so the stream never waits for an ack):
commands land on the plan's segment boundaries to within one tick. With a target rate
(``PlanParams.application_rate_l_ha``) the command is the flow for the vehicle's ground speed
from telemetry (:mod:`gcs.planning.dose`; off below ``pump_min_speed``), re-sent when it moves
by ``PUMP_STEP`` of full flow, at most every ``PUMP_MIN_INTERVAL_S`` of mission time, so the
dose holds through accelerations, detours and slow-downs. Every switch is logged in
``VehicleRun.pump_events`` as (τ, on, accepted), flow updates only counted.

Pump guard. It holds the *reported* pump to the mission: running anywhere but on a spray
segment of a vehicle flying its plan (after a failsafe, a lost command, a link that comes
back) is an event and gets a pump-off every ``pump_retry_s`` until the report agrees, even to
a lost vehicle; not running where it must is an event and the on is repeated. Every way
spraying ends (RTL, abort, pause, a failsafe) commands the pump off unless the vehicle
already reports it off. PX4 has no pump failsafe of
its own: while a link is down, nothing on the ground can stop a pump, and the vehicle's
offboard-loss failsafe flies home with it running until the link is back or it disarms
(disarmed outputs are off).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from gcs.mission.state import Phase
from gcs.planning import dose

PUMP_STEP = 0.03  # a flow change of this fraction of full flow is sent (dose control)
PUMP_MIN_INTERVAL_S = 0.2  # mission s: flow updates at most this often per vehicle


class PumpMixin:
    """Pump commands from the plan's flags and the dose, and the guard on the reported pump."""

    def _set_flow(self, i: int, planned: bool, s: Any, ref_velocity: np.ndarray) -> None:
        """Pump state and flow of a spraying vehicle: the plan's flag, and with a target
        rate the flow for its ground speed from telemetry (the plan's speed if it reports
        none), re-commanded when it moves by ``PUMP_STEP`` of full flow, at most every
        ``PUMP_MIN_INTERVAL_S``."""
        p, r = self.plan.params, self.runs[i]
        level = 1.0 if planned else 0.0
        if planned and p.application_rate_l_ha is not None:
            v = math.hypot(*s.velocity_enu[:2])
            if not math.isfinite(v):
                v = math.hypot(float(ref_velocity[0]), float(ref_velocity[1]))
            level = float(
                dose.pump_fraction(
                    v,
                    p.application_rate_l_ha,
                    p.swath,
                    p.pump_flow_min_l_min,
                    p.pump_flow_max_l_min,
                    p.pump_min_speed,
                )
            )
        on = level > 0.0
        if on != r.pump_on:
            self._pump(i, on, level)
        elif (
            on
            and abs(level - r.pump_level) >= PUMP_STEP
            and time.monotonic() - self._pump_sent[i] >= PUMP_MIN_INTERVAL_S / self.cfg.time_scale
        ):
            r.pump_updates += 1
            self._pump(i, True, level, log=False)

    def _pump(self, i: int, on: bool, level: float | None = None, log: bool = True) -> None:
        """Command vehicle i's pump (``level``: fraction of full flow; default full or off);
        ``log``: record it in ``pump_events`` (switches, not flow updates)."""
        r = self.runs[i]
        level = (r.pump_level if r.pump_level > 0 else 1.0) if on and level is None else level
        level = float(level) if on else 0.0
        r.pump_on, r.pump_level = on, level
        self._pump_sent[i] = time.monotonic()
        tau = self.tau_of(i)

        async def go() -> bool:
            ok = await self.links[i].set_pump(level)
            if log:
                r.pump_events.append((tau, on, bool(ok)))
            return ok

        self._spawn(go(), i, f"pump {'on' if on else 'off'}")

    def _guard_pump(self, i: int, s: Any, mono: float) -> None:
        """Hold the vehicle's reported pump to what the mission wants.

        The pump may run only while the vehicle sprays its plan (phase ``spraying``, not
        paused, not lost) with the pump commanded on. A pump reported running anywhere else
        (a failsafe took the vehicle off its trajectory, a command was lost, a vehicle heard
        again after a link loss) is an event and is commanded off every ``pump_retry_s``
        until the report agrees, even for a lost vehicle: switching a pump off is the one
        command a lost vehicle still gets. A pump reported idle while commanded on is an
        event and the command is repeated. Vehicles that do not report their pump (NaN) are
        left to the commands alone.
        """
        if not math.isfinite(s.pump) or mono - self._pump_sent[i] < self.cfg.pump_grace_s:
            return
        r = self.runs[i]
        want = r.pump_on and r.phase == Phase.SPRAYING and not r.lost and not self.paused
        running = s.pump > 0.0
        if running and not want:
            if not self._pump_stray[i]:
                self._pump_stray[i] = True
                where = f"{r.phase}{', lost' if r.lost else ''}{', paused' if self.paused else ''}"
                self._event(i, f"spraying outside a spray segment ({where}): pump off")
            if mono - self._pump_sent[i] >= self.cfg.pump_retry_s:
                self._pump(i, False)
        elif not running and self._pump_stray[i]:
            self._pump_stray[i] = False
            self._event(i, "pump off confirmed")
        if want and not running:
            if not self._pump_idle[i]:
                self._pump_idle[i] = True
                self._event(i, "pump not running though commanded on: command repeated")
            if mono - self._pump_sent[i] >= self.cfg.pump_retry_s:
                self._pump(i, True)
        elif running and self._pump_idle[i]:
            self._pump_idle[i] = False
