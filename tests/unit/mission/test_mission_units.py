"""Mission state machine and preflight checks (no I/O)."""

from __future__ import annotations

import math

import pytest

from gcs.mission.preflight import check_vehicle
from gcs.mission.state import Phase, TransitionError, VehicleRun
from gcs.vehicle.telemetry import VehicleState


def test_transitions_are_stamped_and_checked() -> None:
    r = VehicleRun(2)
    log: list = []
    for dst in (Phase.PREFLIGHT, Phase.TAKEOFF, Phase.TRANSIT, Phase.SPRAYING, Phase.RETURNING):
        r.move(dst, f"to {dst}", log)
    r.move(Phase.LANDED, "disarmed", log)
    assert [t.dst for t in log][-1] == Phase.LANDED and r.done
    assert all(t.reason and t.utc.endswith("+00:00") for t in log)
    assert [t.mono for t in log] == sorted(t.mono for t in log)
    with pytest.raises(TransitionError, match="vehicle 2"):
        VehicleRun(2).move(Phase.SPRAYING, "skipping take-off")
    aborted = VehicleRun(0, phase=Phase.ABORTED)
    with pytest.raises(TransitionError):
        aborted.move(Phase.TAKEOFF, "terminal")


def _ready(**kw: object) -> VehicleState:
    base = dict(
        sys_id=3,
        gps_fix=3,
        home=(47.0, 8.0, 488.0),
        battery_pct=90.0,
        tank_l=10.0,
        mode="HOLD",
        last_heard=100.0,
    )
    base.update(kw)
    return VehicleState(**base)  # type: ignore[arg-type]


def test_preflight_passes_when_ready_and_names_vehicle_and_check() -> None:
    assert check_vehicle(1, _ready(), now=100.5) == []
    fails = check_vehicle(1, _ready(gps_fix=2, battery_pct=10.0, last_heard=90.0), now=100.0)
    assert {f.check for f in fails} == {"gps", "battery", "heartbeat"}
    assert all(f.vehicle == 1 and f.sys_id == 3 for f in fails)
    assert "vehicle 1 (sys 3): gps" in str(fails[0]) or any("gps" in str(f) for f in fails)
    assert [f.check for f in check_vehicle(0, _ready(tank_l=math.nan), 100.0)] == ["tank"]
    assert check_vehicle(0, _ready(tank_l=math.nan), 100.0, require_tank=False) == []
    assert [f.check for f in check_vehicle(0, _ready(home=None, armed=True), 100.0)] == [
        "home",
        "disarmed",
    ]


def test_fallback_mission_keeps_route_and_pump_segments() -> None:
    from shapely.geometry import box

    from gcs.geo import LocalFrame
    from gcs.mission.fallback import DO_SET_ACTUATOR, NAV_WAYPOINT, mission_items
    from gcs.planning.field import Field
    from gcs.planning.plan import PlanParams
    from gcs.planning.planner import plan_field

    plan = plan_field(
        Field(boundary=box(0, 0, 40, 30), origin=(8.5456, 47.3977)),
        PlanParams(drones=2, spray_radius=2.5),
    )
    items = mission_items(plan, 1)
    pumps = [it.params[0] for it in items if it.command == DO_SET_ACTUATOR]
    assert pumps == [1.0, 0.0] * len(plan.drones[1].spray_segments)
    wps = [it for it in items if it.command == NAV_WAYPOINT]
    tr = plan.drones[1].trajectory()
    frame = LocalFrame(plan.origin.lon, plan.origin.lat)
    first_x, first_y = frame.to_enu(wps[0].y / 1e7, wps[0].x / 1e7)
    last_x, last_y = frame.to_enu(wps[-1].y / 1e7, wps[-1].x / 1e7)
    assert math.dist((first_x, first_y), tr.position[0, :2]) < 0.05
    assert math.dist((last_x, last_y), tr.position[-1, :2]) < 0.05
    assert all(it.z == pytest.approx(plan.params.spray_height, abs=0.5) for it in wps)
