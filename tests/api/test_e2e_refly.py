"""Gap re-fly at run time (#9), over REST with gcs.sim vehicles: a vehicle's tank runs dry
mid-lane, the main passes end with its share half flown, and the service re-flies what the
as-applied map shows missed with the vehicle that still has spray, until missed ≤ 0.1 %.

The plan lays its swaths 0.1 m over each other (``swath_overlap_m``; 19.5 m across takes four
5 m swaths 4.87 m apart, the outer ones 5 cm past the edges): without it the flown vehicles'
reported cross-track noise (3 cm σ) left slivers along every boundary between two passes,
0.7–0.9 % of this field, that no re-fly leg can close. Nine local runs (2 vehicles, 3×):
missed 0.0–0.063 % after the re-fly (one to two rounds), over-sprayed 2.1–4.4 % (the overlap
is 1.5 % of it).

The simulated vehicles report their tank level here (``report_tank``): the dry tank is the
simulator's own, emptied behind the service's back, which only a reported level can show.
"""

from __future__ import annotations

import time


def _fly_with_a_dry_tank(gcs) -> tuple[str, list[str]]:
    """A 40 m × 19.5 m field, 2 vehicles, swaths overlapping by 0.1 m, re-fly to 0.1 % over
    missed regions of 0.25 m² or more (the wedges a pass stopped short of the field's end
    leaves), up to 3 rounds; vehicle 0 runs dry 12 mission s into its share. Returns the
    mission id and the vehicle ids."""
    lat, lon = gcs.fleet.config.home_of(0)
    field = gcs.post(
        "/fields",
        {
            "name": "refly",
            "local": {
                "origin": {"lon": lon, "lat": lat},
                "exterior": [[0, 5], [40, 5], [40, 24.5], [0, 24.5]],
            },
        },
    )
    params = {"drones": 2, "spray_radius": 2.5, "speed": 4.0, "swath_overlap_m": 0.1}
    plan = gcs.post("/plans", {"field_id": field["id"], "params": params})
    ids = [v["id"] for v in gcs.get("/vehicles")]
    mission = gcs.post(
        "/missions",
        {
            "plan_id": plan["id"],
            "vehicle_ids": ids,
            "refly_target_missed_pct": 0.1,
            "refly_min_area_m2": 0.25,
            "refly_max_rounds": 3,
        },
    )
    mid = mission["id"]
    gcs.post(f"/missions/{mid}/start", status=202)
    gcs.poll(
        lambda: gcs.get(f"/missions/{mid}")["vehicles"][0]["phase"] == "spraying",
        120,
        "vehicle 0 spraying",
    )
    time.sleep(4.0)  # 12 s of mission time into its share
    gcs.fleet.refill(0, tank_l=0.0)  # dry: breakpoint, home
    return mid, ids


def _finished(gcs, mid: str) -> dict:
    return gcs.poll(
        lambda: (
            (m := gcs.get(f"/missions/{mid}"))["state"]
            in ("completed", "incomplete", "aborted", "failed")
            and m
        ),
        240,
        "mission finished",
        0.5,
    )


def _events(gcs, mid: str) -> list[str]:
    page = gcs.get(f"/missions/{mid}/events", params={"limit": 1000})
    return [e["text"] for e in page["items"]]


def test_a_dry_tank_gap_is_re_flown_by_the_vehicle_with_spray_left(live_gcs) -> None:
    gcs = live_gcs(2, report_tank=True)
    mid, ids = _fly_with_a_dry_tank(gcs)
    final = _finished(gcs, mid)
    assert final["state"] == "completed", final
    assert [v["phase"] for v in final["vehicles"]] == ["landed"] * 2
    report = gcs.get(f"/missions/{mid}/report")
    assert report["breakpoints"] and report["breakpoints"][0]["reason"].startswith("tank empty")
    rounds = report["refly"]
    assert rounds, report
    first = rounds[0]
    # the gap is vehicle 0's unflown share: flown by vehicle 1, the one with spray left
    assert first["vehicles"] == [ids[1]], rounds
    assert first["missed_before_pct"] > 5.0 and first["closable_before_m2"] > 100.0, rounds
    # Every missed region a leg can close is closed, and the target is met: the overlap
    # leaves no sliver between two passes, the re-fly closes the dry vehicle's share.
    assert rounds[-1]["closable_after_m2"] <= 0.001 * report["sprayable_m2"], rounds
    assert report["missed_pct"] <= 0.1, (report["missed_pct"], rounds)
    assert report["over_sprayed_pct"] <= 6.0, report["over_sprayed_pct"]
    assert rounds[-1]["missed_after_pct"] == round(report["missed_pct"], 3)
    events = _events(gcs, mid)
    assert any(t.startswith("gap re-fly 1:") and ids[1] in t for t in events), events
    # the field is done: a resume finds nothing left to fly
    r = gcs.http.post(f"/api/v1/missions/{mid}/resume")
    assert r.status_code == 409, r.text
    # the re-fly samples are measured against the re-fly path: the deviation stays small
    assert 0 < report["deviation"]["max_m"] < 1.5


def test_the_operator_stops_a_re_fly_and_the_mission_ends_incomplete(live_gcs) -> None:
    gcs = live_gcs(2, report_tank=True)
    mid, _ = _fly_with_a_dry_tank(gcs)
    gcs.poll(
        lambda: (
            any(t.startswith("gap re-fly 1:") for t in _events(gcs, mid))
            and gcs.get(f"/missions/{mid}")["vehicles"][1]["phase"] in ("transit", "spraying")
        ),
        240,
        "vehicle 1 out on the re-fly",
        0.5,
    )
    gcs.post(f"/missions/{mid}/abort", status=202)
    final = _finished(gcs, mid)
    # the main passes were flown, but vehicle 0's dry share is still unsprayed: incomplete
    assert final["state"] == "incomplete", final
    (left,) = final["left"]["open_breakpoints"]
    assert left["vehicle"] == 0 and left["reason"].startswith("tank empty"), final["left"]
    assert final["left"]["missed_pct"] > 0.1
    assert final["vehicles"][0]["phase"] == "landed"
    assert final["vehicles"][1]["phase"] in ("landed", "aborted"), final
    assert all(not s["armed"] for s in gcs.fleet.snapshot())
    events = _events(gcs, mid)
    assert "gap re-fly 1 stopped by the operator" in events, events
    assert not any(t.startswith("gap re-fly 2:") for t in events), events
    report = gcs.get(f"/missions/{mid}/report")
    assert len(report["refly"]) == 1 and report["missed_pct"] > 0.1, report["refly"]
    # not done: vehicle 0's open breakpoint is still there, for a resume
    assert [b["vehicle"] for b in final["breakpoints"] if b["remaining"]] == [0], final
