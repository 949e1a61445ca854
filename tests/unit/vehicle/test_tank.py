"""The tank estimate of a vehicle that reports none (gcs.vehicle.tank), and how the telemetry
tracker and the preflight use it: litres = fill − ∫ commanded fraction × full flow dt in
mission time, only while armed, clamped at 0; a reported level wins."""

from __future__ import annotations

import math
import time

import pytest

from gcs.mission.preflight import check_vehicle
from gcs.vehicle.tank import TankEstimate
from gcs.vehicle.telemetry import TelemetryTracker, VehicleState


def _tank(fill: float = 10.0, flow: float = 3.0, scale: float = 1.0) -> TankEstimate:
    t = TankEstimate()
    t.configure(flow, scale, now=0.0)
    t.fill(fill, now=0.0)
    return t


def test_commanded_flow_is_integrated_in_mission_time_while_armed() -> None:
    t = _tank(flow=3.0, scale=3.0)  # 3 l/min at full command; the simulator at 3×
    t.set_armed(True, now=0.0)
    t.command(1.0, now=10.0)
    # 20 wall s at 3× = 1 mission min at full flow: 3 l
    assert t.level(30.0) == pytest.approx(7.0)
    t.command(0.5, now=30.0)
    assert t.level(50.0) == pytest.approx(5.5)  # 1 mission min at half flow: 1.5 l
    t.command(0.0, now=50.0)
    assert t.level(500.0) == pytest.approx(5.5)  # off: nothing more


def test_disarmed_outputs_do_not_drain_and_the_level_stops_at_zero() -> None:
    t = _tank(fill=2.0, flow=6.0)
    t.command(1.0, now=0.0)  # commanded on, but disarmed: PX4 outputs its disarmed values
    assert t.level(60.0) == pytest.approx(2.0)
    t.set_armed(True, now=60.0)
    assert t.level(70.0) == pytest.approx(1.0)  # 10 s at 6 l/min
    t.set_armed(False, now=70.0)
    assert t.level(200.0) == pytest.approx(1.0)
    t.set_armed(True, now=200.0)
    assert t.level(10_000.0) == 0.0  # clamped, never negative


def test_level_is_a_pure_query() -> None:
    t = _tank()
    t.set_armed(True, now=0.0)
    t.command(1.0, now=0.0)
    before = (t.used_l, t.t)
    assert t.level(60.0) == t.level(60.0) == pytest.approx(7.0)
    assert (t.used_l, t.t) == before


def test_a_refused_command_is_taken_back_unless_a_newer_one_was_sent() -> None:
    t = _tank(flow=6.0)
    t.set_armed(True, now=0.0)
    seq = t.command(1.0, now=0.0)
    t.refused(seq, now=10.0)  # the autopilot said no after 10 s: the pump stayed off
    assert t.level(100.0) == pytest.approx(9.0)  # the 10 s before the refusal counted
    on = t.command(1.0, now=100.0)
    t.command(0.5, now=110.0)
    t.refused(on, now=111.0)  # stale: the newer half-flow command stands
    assert t.fraction == 0.5


def test_unknown_until_filled_and_a_pump_at_unknown_flow_loses_track() -> None:
    t = TankEstimate()
    assert math.isnan(t.level(0.0)) and not t.known
    t.fill(5.0, now=0.0)
    t.set_armed(True, now=0.0)
    t.command(1.0, now=0.0)  # no flow configured yet
    assert math.isnan(t.level(10.0))
    t.command(0.0, now=10.0)
    assert math.isnan(t.level(20.0)) and not t.known
    t.fill(4.0, now=20.0)  # a new fill makes it known again
    assert t.level(30.0) == pytest.approx(4.0) and t.known
    with pytest.raises(ValueError, match="fill_l"):
        t.fill(-1.0, now=30.0)
    with pytest.raises(ValueError, match="flow_max_l_min"):
        t.configure(0.0, 1.0, now=30.0)


def test_tracker_reports_the_estimate_unless_the_vehicle_reports_a_level() -> None:
    tr = TelemetryTracker()
    assert tr.snapshot().tank_source == "unknown" and math.isnan(tr.snapshot().tank_l)
    now = time.monotonic()
    tr.tank_model(6.0, 1.0, now=now - 60.0)
    tr.tank_fill(10.0, now=now - 60.0)
    tr.update(now=now - 60.0, armed=True)  # the armed state comes from telemetry
    tr.tank_pump(1.0, now=now - 60.0)  # a minute at 6 l/min
    s = tr.snapshot()
    assert s.tank_source == "estimated" and s.tank_l == pytest.approx(4.0, abs=0.05)
    tr.update(tank_l=7.5)  # a vehicle that reports its level: that wins
    s = tr.snapshot()
    assert s.tank_source == "reported" and s.tank_l == 7.5
    assert tr.tank_fill_given() == 10.0


def _ready(**kw: object) -> VehicleState:
    base: dict[str, object] = dict(
        sys_id=3, gps_fix=3, home=(47.0, 8.0, 488.0), battery_pct=90.0, mode="HOLD",
        last_heard=100.0,
    )  # fmt: skip
    base.update(kw)
    return VehicleState(**base)  # type: ignore[arg-type]


def test_preflight_says_what_to_do_about_an_unknown_or_low_estimated_tank() -> None:
    (f,) = check_vehicle(0, _ready(), 100.0)
    assert f.check == "tank" and "no fill was given" in f.detail and "tank_fill_l" in f.detail
    (f,) = check_vehicle(0, _ready(tank_l=0.3, tank_source="estimated"), 100.0)
    assert f.check == "tank" and "≈0.30 L (estimated)" in f.detail and "refill" in f.detail
    assert check_vehicle(0, _ready(tank_l=3.0, tank_source="estimated"), 100.0) == []
    (f,) = check_vehicle(0, _ready(tank_l=0.3, tank_source="reported"), 100.0)
    assert f.detail == "0.30 L < 0.50 L"
