"""What goes wrong mid-mission, on five real PX4 SITL autopilots through the REST API (#20):
pause and resume; one vehicle sent home and resumed from its breakpoint after its landing; a
PX4 process killed;
a motor failure injected (``MAV_CMD_INJECT_FAILURE``, ``SYS_FAILURE_EN=1``); the service
restarted, on the 60 m × 30 m field with a tree (``SMALL_FIELD``). Backends and control modes
alternate between the scenarios (each runs five PX4 for two to four minutes), so every
pairing of the two flies; the paper's field flies whole in :mod:`test_px4_paper`.

In every one (``check_flight`` and the checks here): no obstacle touched and no two vehicles
closer than 1 m on PX4's truth; every vehicle disarmed at the end, none left in the air without
a command; every pump command acknowledged and the last one an off; every event in the log.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymavlink import mavutil

from gcs.geo import LocalFrame
from tests.px4.conftest import SMALL_FIELD, SMALL_PARAMS, Px4Gcs, check_flight, story

MAV_CMD_INJECT_FAILURE = 420
FAILURE_UNIT_SYSTEM_MOTOR = 101
FAILURE_TYPE_OFF = 1


def wait_phases(gcs: Px4Gcs, mid: str, want: dict[int, tuple[str, ...]], timeout: float) -> Any:
    """The mission once each listed vehicle is in one of its phases."""

    def check() -> Any:
        m = gcs.get(f"/missions/{mid}")
        return m if all(m["vehicles"][i]["phase"] in p for i, p in want.items()) else None

    return gcs.poll(check, timeout, f"vehicles of {mid} in {want}", 0.5)


def every(phases: tuple[str, ...]) -> dict[int, tuple[str, ...]]:
    return dict.fromkeys(range(5), phases)


def tau_past(gcs: Px4Gcs, mid: str, tau: float, timeout: float = 120) -> None:
    """Wait until the formation's recorded progress passed ``tau`` mission seconds."""
    gcs.poll(
        lambda: any(b["mission_time"] > tau for b in gcs.get(f"/missions/{mid}")["breakpoints"]),
        timeout,
        f"progress past τ = {tau}",
        0.5,
    )


def start(gcs: Px4Gcs, mission: dict[str, Any] | None = None) -> tuple[str, dict[str, Any]]:
    body = {"tank_fill_l": 10.0, "hold_for_refill": True, **(mission or {})}
    _, _, m = gcs.create_mission(SMALL_FIELD, SMALL_PARAMS, body)
    gcs.post(f"/missions/{m['id']}/start", status=202)
    return m["id"], m


def assert_pumps_off(gcs: Px4Gcs, mid: str, skip: tuple[int, ...] = ()) -> None:
    report = gcs.get(f"/missions/{mid}/report")
    for i, p in enumerate(report["pump"]):
        if i not in skip:
            assert not p["on_at_end"], f"vehicle {i}: the last pump command was an on: {p}"


def test_pause_resume_and_one_vehicle_sent_home(px4_gcs) -> None:
    gcs = px4_gcs(5, backend="mavsdk")
    mid, m = start(gcs)
    wait_phases(gcs, mid, every(("spraying",)), 180)
    tau_past(gcs, mid, 8.0)
    gcs.post(f"/missions/{mid}/pause", status=202)
    gcs.poll(
        lambda: all(v["mode"] == "HOLD" for v in gcs.get("/vehicles")), 15, "every vehicle in Hold"
    )
    gcs.post(f"/missions/{mid}/resume", status=202)
    gcs.poll(lambda: any("back where the plan paused" in e["text"] for e in gcs.events(mid)),
             60, "the formation regrouped")  # fmt: skip
    tau_past(gcs, mid, 14.0)
    got = gcs.post(f"/missions/{mid}/vehicles/2/rtl", status=202)
    (bp,) = [b for b in got["breakpoints"] if b["vehicle"] == 2 and b["reason"] == "operator RTL"]
    wait_phases(gcs, mid, {2: ("landed",)}, 120)
    # The mission waits for vehicle 2's resume (hold_for_refill); the others fly on. PX4
    # left it disarmed in OFFBOARD, where it refuses to arm without a stream ("Resolve
    # system health failures first"): the resume's preflight puts it in Hold, then waits
    # for the autopilot's pre-arm checks.
    gcs.post(f"/missions/{mid}/vehicles/2/resume", status=202)
    wait_phases(gcs, mid, {k: ("landed",) for k in range(5)}, 300)
    final = gcs.wait_final(mid, 300)
    texts = [e["text"] for e in gcs.events(mid)]
    assert [v["phase"] for v in final["vehicles"]] == ["landed"] * 5, story(texts)
    for what in ("pause", "resume", "rtl"):
        assert f"operator: {what}" in texts, story(texts)
    assert final["state"] == "completed", (final["state"], story(texts))
    resumed = [t for t in texts if "resuming from breakpoint" in t]
    assert resumed and f"τ = {bp['mission_time']:.2f} s" in resumed[0], story(texts)
    # PX4's truth: vehicle 2 took off twice (the mission's start and the resume)
    origin = SMALL_FIELD["local"]["origin"]
    tr = gcs.fleet.tracks(LocalFrame(origin["lon"], origin["lat"]))[2]
    up = tr[:, 3] > 1.0
    assert int(np.sum(up[1:] & ~up[:-1])) == 2, "vehicle 2 took off twice"
    check_flight(gcs, SMALL_FIELD, m)
    assert_pumps_off(gcs, mid)


def test_px4_killed_mid_mission(px4_gcs) -> None:
    gcs = px4_gcs(5, backend="pymavlink")
    mid, m = start(gcs, {"hold_for_refill": False, "control": "smc"})
    wait_phases(gcs, mid, every(("spraying",)), 180)
    tau_past(gcs, mid, 8.0)
    gcs.fleet.sitl.kill(3)
    final = gcs.wait_final(mid, 300)
    events = gcs.events(mid)
    texts = [e["text"] for e in events]
    lost = [e for e in events if e["vehicle"] == 3 and "lost" in e["text"]]
    assert lost and lost[0]["kind"] == "fault", story(texts)
    bps = [b for b in final["breakpoints"] if b["vehicle"] == 3 and b["reason"] == "lost"]
    assert bps and bps[0]["mission_time"] > 8.0, final["breakpoints"]
    phases = [v["phase"] for v in final["vehicles"]]
    assert phases[:3] + phases[4:] == ["landed"] * 4 and phases[3] == "failed", story(texts)
    # vehicle 3's share is left: the mission is not "completed"
    assert final["state"] == "incomplete", (final["state"], story(texts))
    assert final["left"]["missed_m2"] > 0, final["left"]
    check_flight(gcs, SMALL_FIELD, m, skip=(3,))
    assert_pumps_off(gcs, mid, skip=(3,))


def test_motor_failure_injected(px4_gcs) -> None:
    gcs = px4_gcs(5, backend="mavsdk", params={"SYS_FAILURE_EN": 1})
    mid, m = start(gcs, {"hold_for_refill": False, "control": "smc"})
    wait_phases(gcs, mid, every(("spraying",)), 180)
    tau_past(gcs, mid, 8.0)
    # through instance 1's GCS link: the service holds the API link
    link = mavutil.mavlink_connection("udpout:127.0.0.1:18571", source_system=246)
    link.mav.heartbeat_send(6, 8, 0, 0, 0)
    link.mav.command_long_send(
        2, 1, MAV_CMD_INJECT_FAILURE, 0, FAILURE_UNIT_SYSTEM_MOTOR, FAILURE_TYPE_OFF, 1, 0, 0, 0, 0
    )
    link.close()
    gcs.poll(lambda: "motor 0 off" in gcs.fleet.sitl.console(1), 10, "PX4 took the failure")
    final = gcs.wait_final(mid, 420)
    texts = [e["text"] for e in gcs.events(mid)]
    assert final["state"] in ("completed", "incomplete"), (final["state"], story(texts))
    phases = [v["phase"] for v in final["vehicles"]]
    assert all(p in ("landed", "failed") for p in phases), (phases, story(texts))
    assert [p for i, p in enumerate(phases) if i != 1] == ["landed"] * 4, (phases, story(texts))
    check_flight(gcs, SMALL_FIELD, m, skip=(1,))
    assert_pumps_off(gcs, mid)


def test_service_restarted_mid_mission(px4_gcs) -> None:
    """The service stops mid-mission: PX4's offboard-loss failsafe (Return) brings every
    vehicle home; the restarted service finds the mission interrupted with every vehicle's
    progress and every event kept, and the farm system can end it, incomplete with what is
    left. (Flying the rest after the restart does not work on PX4 yet: every instance then
    refused to re-arm, "Resolve system health failures first", while its SYS_STATUS said
    pre-arm OK; on gcs.sim it does, tests/api/test_api_flow.py.)"""
    gcs = px4_gcs(5, backend="pymavlink")
    mid, m = start(gcs, {"hold_for_refill": False})
    wait_phases(gcs, mid, every(("spraying",)), 180)
    tau_past(gcs, mid, 10.0)
    before = {e["id"]: e["text"] for e in gcs.events(mid)}
    gcs.stop_server()
    # no setpoints: each PX4's offboard-loss failsafe brings it home
    gcs.poll(lambda: not any(gcs.fleet.armed()), 150, "every PX4 home and disarmed")
    for i in range(5):
        lat, lon = gcs.fleet.sitl.home_of(i)
        here = gcs.fleet.truth.latest(i + 1)
        east = (here.lon - lon) * 111319.49 * math.cos(math.radians(lat))
        north = (here.lat - lat) * 111319.49
        assert math.hypot(east, north) < 3.0, (i, east, north)  # home, not in the crop
    gcs.start_server()
    gcs.wait_connected(timeout=60.0)
    again = gcs.get(f"/missions/{mid}")
    assert again["state"] == "interrupted", again
    bps = {b["vehicle"]: b["mission_time"] for b in again["breakpoints"]}
    assert set(bps) == set(range(5)) and min(bps.values()) > 10.0, again["breakpoints"]
    # nothing recorded is lost: every event from before the restart is still there
    after = {e["id"]: e["text"] for e in gcs.events(mid)}
    assert before.items() <= after.items()
    assert any("service restarted" in t for t in after.values()), after
    gcs.post(f"/missions/{mid}/finish", status=202)
    final = gcs.get(f"/missions/{mid}")
    assert final["state"] == "incomplete", final
    assert len(final["left"]["open_breakpoints"]) == 5, final["left"]
    check_flight(gcs, SMALL_FIELD, m, pumps=False)  # the pumps' runtime ended with its process
