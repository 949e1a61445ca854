"""Issue 20's "completed with 43 % of the field dry", over REST with five gcs.sim vehicles that,
like PX4, report no tank level: the liquid the plan needs is more than the tanks hold, so the
mission is split into sorties before it flies (an event, and ``sorties`` in the mission), every
vehicle comes home at its break and the mission waits; one vehicle is refilled (the farm
system says so) and flies the rest of its share from its breakpoint; then the farm system
ends the mission, which is ``incomplete`` with the area left, never ``completed``.

A small field (60 m × 25 m: one 60 m lane each, about 0.8 l at full flow) and a fill of about
two thirds of that keep it to two sorties a vehicle and a few minutes."""

from __future__ import annotations

from typing import Any

import pytest

FARM = {"X-API-Key": "farm-key"}
ENDED = ("completed", "incomplete", "aborted", "failed")


def _events(gcs, mid: str) -> list[str]:
    return [e["text"] for e in gcs.get(f"/missions/{mid}/events", params={"limit": 1000})["items"]]


def _mission(gcs, mid: str) -> dict[str, Any]:
    return gcs.get(f"/missions/{mid}")


def test_tanks_too_small_split_the_mission_up_front_and_a_dry_field_is_never_completed(
    live_gcs,
) -> None:
    gcs = live_gcs(5)
    lat, lon = gcs.fleet.config.home_of(0)
    field = gcs.post(
        "/fields",
        {
            "name": "thirsty",
            "local": {
                "origin": {"lon": lon, "lat": lat},
                "exterior": [[0, 5], [60, 5], [60, 30], [0, 30]],
            },
        },
        headers=FARM,
    )
    params = {"drones": 5, "spray_radius": 2.5, "speed": 4.0}
    plan = gcs.post("/plans", {"field_id": field["id"], "params": params}, headers=FARM)
    flow = plan["params"]["pump_flow_max_l_min"]
    reserve = plan["params"]["tank_reserve_l"]
    need = [sum(b - a for a, b in d["spray_segments"]) * flow / 60.0 for d in plan["drones"]]
    # less than a share, more than half of one: two sorties each
    fill = round(reserve + 0.65 * min(need), 2)
    assert fill - reserve < min(need) and max(need) <= 2 * (fill - reserve), (need, fill)
    assert fill >= 0.5  # the preflight's least tank
    gcs.fleet.refill(tank_l=fill)  # the simulated tanks hold what the farm system says
    ids = [v["id"] for v in gcs.get("/vehicles")]
    body = {"plan_id": plan["id"], "vehicle_ids": ids, "tank_fill_l": fill}
    mid = gcs.post("/missions", body, headers=FARM)["id"]
    gcs.post(f"/missions/{mid}/start", status=202)

    # -- split before it flies ------------------------------------------------------------
    first = gcs.poll(lambda: (m := _mission(gcs, mid))["sorties"] and m, 60, "sorties planned",
                     0.1)  # fmt: skip
    assert not any(v["phase"] == "spraying" for v in first["vehicles"]), first["vehicles"]
    for i, s in enumerate(first["sorties"]):
        assert s["vehicle_id"] == ids[i] and s["split_for_tank"] and s["sorties"] == 2, s
        assert s["aboard_l"] == pytest.approx(fill) and s["tank_source"] == "estimated"
        assert s["liquid_l"] == pytest.approx(need[i], rel=0.05)
        (brk,) = s["breaks"]
        assert 0 <= brk["x"] <= 60 and 5 <= brk["y"] <= 30, brk  # mid-field, not at an end
    gcs.poll(  # the store gets the runtime's events once a second
        lambda: sum("split into 2 sorties" in t for t in _events(gcs, mid)) == 5,
        5,
        "an event per vehicle saying it is split",
    )

    # -- every vehicle home at its break: the mission waits -------------------------------
    def all_home() -> dict[str, Any] | None:
        m = _mission(gcs, mid)
        bps = {b["vehicle"]: b for b in m["breakpoints"]}
        home = all(v["phase"] == "landed" for v in m["vehicles"]) and all(
            bps.get(i, {}).get("reason", "").startswith("sortie done: 1 of 2") for i in range(5)
        )
        return m if home else None

    m = gcs.poll(all_home, 240, "all five home at their sortie breaks", 0.5)
    gcs.poll(lambda: not any(s["armed"] for s in gcs.fleet.snapshot()), 30, "all disarmed")
    assert m["state"] == "running" and m["flying"], m
    for v in gcs.get("/vehicles"):
        # home with the reserve, as planned: the estimate followed the pump commanded
        assert v["tank_source"] == "estimated" and v["tank_l"] == pytest.approx(reserve, abs=0.15)
    gcs.poll(
        lambda: sum("waiting for its refill" in t for t in _events(gcs, mid)) == 5,
        10,
        "each vehicle said to wait",
    )
    assert _mission(gcs, mid)["state"] == "running"  # still: the field is half dry

    # -- one vehicle refilled flies the rest of its share ---------------------------------
    r = gcs.http.post(f"/api/v1/missions/{mid}/vehicles/0/resume")
    assert r.status_code == 409 and "tank" in r.text and "refill" in r.text, r.text
    gcs.fleet.refill(0, tank_l=fill)
    v = gcs.post(f"/vehicles/{ids[0]}/tank", {"fill_l": fill}, status=200, headers=FARM)
    assert v["tank_l"] == pytest.approx(fill, abs=0.01) and v["tank_source"] == "estimated"
    assert v["mission"] == mid
    gcs.post(f"/missions/{mid}/vehicles/0/resume", status=202)

    def zero_done() -> bool:
        m = _mission(gcs, mid)
        b0 = next(b for b in m["breakpoints"] if b["vehicle"] == 0)
        return m["vehicles"][0]["phase"] == "landed" and not b0["remaining"]

    gcs.poll(zero_done, 180, "vehicle 0 flew the rest of its share", 0.5)
    assert _mission(gcs, mid)["state"] == "running"  # the other four still wait

    # -- the farm system ends it: incomplete, with what is left ---------------------------
    gcs.post(f"/missions/{mid}/finish", status=202, headers=FARM)
    done = gcs.poll(lambda: (m := _mission(gcs, mid))["state"] in ENDED and m, 30, "ended", 0.5)
    assert done["state"] == "incomplete", done
    left = done["left"]
    assert [b["vehicle_id"] for b in left["open_breakpoints"]] == ids[1:], left
    assert all(b["given_up"] and b["reason"].startswith("sortie done") for b in
               left["open_breakpoints"])  # fmt: skip
    # four vehicles' second sorties unflown: a good part of the field
    assert left["missed_pct"] > 15.0 and left["missed_m2"] > 0.15 * 1500, left
    report = gcs.get(f"/missions/{mid}/report")
    assert report["state"] == "incomplete" and report["final"]
    # the same breakpoints (a stored one keeps its mission time to the millisecond)
    same = [{**b, "mission_time": round(b["mission_time"], 3)} for b in left["open_breakpoints"]]
    got = [
        {**b, "mission_time": round(b["mission_time"], 3)}
        for b in report["left"]["open_breakpoints"]
    ]
    # ``left`` rounds its figures to 3 decimals, the report's own table does not
    assert got == same and report["missed_pct"] == pytest.approx(left["missed_pct"], abs=5e-4)
    assert [s["sorties"] for s in report["sorties"]] == [2] * 5
    assert any(t.startswith("mission incomplete:") for t in _events(gcs, mid))
    assert all(not s["armed"] for s in gcs.fleet.snapshot())
