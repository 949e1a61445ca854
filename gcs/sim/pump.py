"""The sprayer of one simulated PX4: the pump's command and the tank.

Pump: a flow fraction 0..1 from DO_SET_ACTUATOR (value ≤ 0 off, NaN unchanged) or
DO_SET_SERVO (PWM between SPR_PWM_MIN and SPR_PWM_MAX); it only runs armed and is reset on
disarm (PX4 outputs disarmed values). Flow = fraction · SPR_FLOW_MAX; the pump goes out as
NAMED_VALUE_FLOAT "PUMP" (fraction) and, only with ``report_tank`` (``gcs sim --report-tank``),
the tank level as "TANK_L" (litres): PX4 reports no tank, so by default neither does this.

A refill (the control interface's, or a test's) fills the tank and optionally sets the battery.
"""

from __future__ import annotations

import math

import numpy as np


class Sprayer:
    """Pump and tank of :class:`gcs.sim.autopilot.Autopilot` (mixed into it)."""

    def _set_pump(self, fraction: float) -> None:
        self.pump_cmd = float(np.clip(fraction, 0.0, 1.0))
        self.phys.pump[self.i] = self.pump_cmd if self.armed else 0.0

    def _set_actuators(self, values: list[float]) -> None:
        pump_idx = self.params.int("SPR_PUMP_ACT") - 1
        for k, v in enumerate(values[:6]):
            if math.isfinite(v):
                self.actuators[k] = float(np.clip(v, -1.0, 1.0))
                if k == pump_idx:
                    self._set_pump(max(0.0, float(v)))

    def _set_servo(self, servo: int, pwm: int) -> None:
        if 1 <= servo <= 16:
            self.servo_pwm[servo - 1] = int(pwm)
        if servo == self.params.int("SPR_PUMP_SRV"):
            lo, hi = self.params["SPR_PWM_MIN"], self.params["SPR_PWM_MAX"]
            self._set_pump((pwm - lo) / (hi - lo) if hi > lo else 0.0)

    def refill(self, tank_l: float | None = None, battery: float | None = None) -> None:
        cap = float(self.phys.tank_capacity[self.i])
        self.phys.tank_l[self.i] = cap if tank_l is None else float(np.clip(tank_l, 0.0, cap))
        if battery is not None:
            self.phys.battery_wh[self.i] = (
                float(np.clip(battery, 0.0, 1.0)) * self.vehicle.battery_wh
            )
            self.battery_warning = 0
        self.tank_empty_reported = False
