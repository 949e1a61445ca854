"""Missions flown on five real PX4 SITL autopilots through the REST API, as a farm system would
drive them (#20): field, plan, mission with a tank fill (PX4 reports no tank: the service
estimates it from the flow it commands), start, until a final state.

Each flight is checked on PX4's ground truth (``check_flight``: no obstacle touched, no two
vehicles closer than 1 m, all disarmed, every pump command acknowledged), and on the service's
own record: every vehicle landed, the report and the tlog written, no fault event.

The field is the issue's 60 m × 30 m with one tree (where the formation once never assembled
and two vehicles came 0.31 m apart while descending), in MAVSDK and smc; the paper's own
field flies in pymavlink and trajectory control in ``test_px4_paper`` (and in both modes by
``bench/px4_vs_sim.py``), the other two pairings in ``test_px4_faults``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pymavlink import mavutil

from tests.px4.conftest import PAPER_HOME, check_flight, story

LAT, LON = PAPER_HOME
TREE = {"kind": "tree", "center": [22.0, 19.0], "radius": 1.5, "height": 8}
SMALL_FIELD = {
    "name": "px4-small",
    "local": {
        "origin": {"lon": LON, "lat": LAT},
        "exterior": [[0, 5], [60, 5], [60, 35], [0, 35]],
    },
    "obstacles": [TREE],
}
PARAMS = {"drones": 5, "spray_radius": 2.5, "speed": 4.0}


def tlog_sources(path: Path) -> dict[int, int]:
    log = mavutil.mavlink_connection(str(path))
    src: dict[int, int] = {}
    while (m := log.recv_match()) is not None:
        src[m.get_srcSystem()] = src.get(m.get_srcSystem(), 0) + 1
    return src


@pytest.mark.parametrize(
    ("backend", "control"),
    # pymavlink and trajectory fly the paper field (test_px4_paper), the other two pairings
    # test_px4_faults' missions (CI's time: five PX4 take 2–3 min a small field)
    [("mavsdk", "smc")],
)
def test_small_field_flown_on_five_px4(px4_gcs, backend: str, control: str) -> None:
    gcs = px4_gcs(5, backend=backend)
    vehicles = gcs.get("/vehicles")
    assert all(v["tank_l"] is None for v in vehicles), "PX4 reports no tank"
    _, _, mission = gcs.create_mission(
        SMALL_FIELD, PARAMS, {"control": control, "tank_fill_l": 10.0}
    )
    gcs.post(f"/missions/{mission['id']}/start", status=202)
    final = gcs.wait_final(mission["id"], 420)
    events = gcs.events(mission["id"])
    texts = [e["text"] for e in events]
    assert final["state"] == "completed", (final["state"], story(texts))
    assert [v["phase"] for v in final["vehicles"]] == ["landed"] * 5, story(texts)
    faults = [e for e in events if e["kind"] == "fault"]
    assert not faults, faults
    figures = check_flight(gcs, SMALL_FIELD, mission)
    assert figures["pump_commands"] >= 10  # every drone switched on and off at least once
    report = gcs.get(f"/missions/{mission['id']}/report")
    assert report["final"] and report["sprayable_m2"] > 1500
    # the tank came from the estimate: what the pumps were commanded to spray
    vehicles = gcs.get("/vehicles")
    assert all(v["tank_source"] == "estimated" and v["tank_l"] < 10.0 for v in vehicles), vehicles
    src = tlog_sources(Path(final["tlog_path"]))
    assert all(src.get(s, 0) > 100 for s in range(1, 6)), src
