"""The whole job over REST, as CI proves it (#8): five gcs.sim vehicles, a small field with a
tree, planned with gap re-fly, flown through the live service; all land, the as-applied
coverage is within bounds, no vehicle entered the tree's clearance, separation held, and the
report and the tlog are written.

The issue asks for ≤ 1 % missed and over-sprayed, and that is what is asserted. The plan
predicts 0.34 % and 0.37 % (the service's 0.1 m map, the pump off below 1 m/s as the runtime
keeps it); three flown runs gave 0.48–0.59 % missed and 0.68–0.75 % over-sprayed (five with
a 4 m bypass margin: 0.53–0.60 % and 0.61–0.67 %). What the
flight adds is mostly the slivers and overlaps the vehicles' cross-track noise (3 cm σ of the
reported position, the estimator's wander) leaves along the 200 m of boundaries between
neighbouring swaths laid edge to edge. Before the drone whose lane the tree blocks went round
it at the bypass speed, it went round 3 m out at full speed and the plan alone left 0.84 %
missed and 0.73 % over-sprayed (flown: 1.02–1.10 % and 0.88–1.00 %). The plan
holds 20 l/ha with the pump scaled to ground speed; the dose is checked too. The service maps
every position report (not a 10 Hz poll of the latest), so these are the vehicles' own
tracks.

The simulator runs in its own process (``live_gcs``'s default), at 2× real time. In the test's
process it shared the GIL with the service: at 3× the stream ticks came late by p99 18–40 ms,
and the dose within ±10 % scattered between 78 and 90 % (73 % in CI). In its own process the
ticks are late by p99 3.6–4.7 ms, and seven runs gave 80.7–90.0 % within ±10 %. At 3× it
still scattered (83.4–92.1 %, three runs, mapped at 10 Hz): the pump follows the reported
ground speed, one report per 0.1 s of wall time, 0.3 s of mission time at 3×."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pymavlink import mavutil

from gcs.geo import LocalFrame
from gcs.sim.recorder import TrackRecorder

TREE = {"kind": "tree", "center": [22.0, 19.0], "radius": 1.5, "height": 8}


def test_small_field_flown_over_rest_end_to_end(live_gcs) -> None:
    gcs = live_gcs(5, speedup=2.0)  # see the module docstring
    lat, lon = gcs.fleet.config.home_of(0)
    frame = LocalFrame(lon, lat)
    field = gcs.post(
        "/fields",
        {
            "name": "e2e",
            "local": {
                "origin": {"lon": lon, "lat": lat},
                "exterior": [[0, 5], [40, 5], [40, 35], [0, 35]],
            },
            "obstacles": [TREE],
        },
    )
    # 20 l/ha over the 5 m swath at 4 m/s: 2.4 l/min of the pump's 3.3, scaled with speed
    params = {
        "drones": 5,
        "spray_radius": 2.5,
        "speed": 4.0,
        "refly_gaps": True,
        "application_rate_l_ha": 20.0,
    }
    plan = gcs.post("/plans", {"field_id": field["id"], "params": params})
    ids = [v["id"] for v in gcs.get("/vehicles")]
    # the simulated tanks start full and, as PX4's, report no level: the service estimates it
    body = {"plan_id": plan["id"], "vehicle_ids": ids, "tank_fill_l": 10.0}
    mission = gcs.post("/missions", body)
    with TrackRecorder(gcs.fleet, frame) as rec:
        gcs.post(f"/missions/{mission['id']}/start", status=202)
        final = gcs.poll(
            lambda: (
                (m := gcs.get(f"/missions/{mission['id']}"))["state"]
                in ("completed", "incomplete", "aborted", "failed")
                and m
            ),
            180,
            "mission finished",
            0.5,
        )
    assert final["state"] == "completed", final
    assert [v["phase"] for v in final["vehicles"]] == ["landed"] * 5
    assert all(not s["armed"] for s in gcs.fleet.snapshot())

    report = gcs.get(f"/missions/{mission['id']}/report")
    assert report["final"] and report["sprayable_m2"] > 1100
    assert report["missed_pct"] <= 1.0, report["missed_pct"]
    assert report["over_sprayed_pct"] <= 1.0, report["over_sprayed_pct"]
    assert 0 < report["deviation"]["max_m"] < 1.5
    assert 60 < report["operation_time_s"] < 400
    assert report["paper"]["missed_pct"] == 0.34
    # Dose: the pump scaled with ground speed holds 20 l/ha within ±10 % on most of the
    # field (the rest is lane edges off by the tracking error, pass starts, overlaps and the
    # lag of the speed the pump follows), and the mean on target.
    dose = report["dose"]
    assert dose["target_l_ha"] == 20.0 and abs(dose["mean_l_ha"] - 20.0) < 2.0, dose
    # Measured in its own process at 2×: 80.7–90.0 % (seven local runs); since the formation
    # slows by the tree, where the pump follows the speed's change late, 79.2–88.5 % (five
    # runs, 4 m bypass margin) and 85.4–88.7 % (three, 2 m)
    assert dose["within_10pct"] > 76.0, dose
    r_png = gcs.http.get(f"/api/v1/missions/{mission['id']}/dose.png")
    assert r_png.status_code == 200 and r_png.content[:4] == b"\x89PNG"
    assert r_png.headers["X-Dose-Classes"].split(";")[3] == "90-110%"

    # No incursion: at spray height nobody came within the tree's radius + 0.5 m.
    height = plan["params"]["spray_height"]
    tracks = [rec.track(i) for i in range(5)]
    low = [tr[(tr[:, 3] > 0.5 * height) & (tr[:, 3] < height + 1.0)] for tr in tracks]
    for tr in low:
        d = np.hypot(tr[:, 1] - TREE["center"][0], tr[:, 2] - TREE["center"][1])
        assert d.min() > TREE["radius"] + 0.5, d.min()
    # Separation: any two vehicles both at spray height stayed more than 1 m apart.
    t = tracks[0][:, 0]
    for a in range(5):
        for b in range(a + 1, 5):
            pa, pb = tracks[a], tracks[b]
            n = min(len(pa), len(pb))
            both = (np.abs(pa[:n, 3] - pb[:n, 3]) < 1.0) & (pa[:n, 3] > 0.5 * height)
            if both.any():
                gap = np.hypot(pa[:n, 1] - pb[:n, 1], pa[:n, 2] - pb[:n, 2])[both]
                assert gap.min() > 1.0, (a, b, float(gap.min()))
    assert len(t) > 100

    # The tlog holds both directions and every vehicle.
    path = Path(final["tlog_path"])
    assert path.is_file()
    log = mavutil.mavlink_connection(str(path))
    src: dict[int, int] = {}
    while (m := log.recv_match()) is not None:
        src[m.get_srcSystem()] = src.get(m.get_srcSystem(), 0) + 1
    assert src.get(245, 0) > 100 and all(src.get(s, 0) > 100 for s in range(1, 6))
