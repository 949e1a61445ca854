"""The plan's clearance must hold for the tracking the vehicles achieve (#20): with
``tracking_allowance_m`` measured per control mode, a mission whose plan passes an obstacle
nearer than what its mode strays plus the drone's half-span is refused at creation, naming the
clearance to re-plan with; a plan with that clearance, or a mode that tracks closer, is taken.
"""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from gcs.api.app import create_app
from tests.api.test_api_inputs import (
    API,
    LAT0,
    LON0,
    OP,
    free_udp_port,
    new_field,
    new_plan,
    nothing_written,
    refused,
    settings_for,
)

TREE_FIELD = {
    "name": "tree",
    "local": {
        "origin": {"lon": LON0, "lat": LAT0},
        "exterior": [[0, 0], [60, 0], [60, 30], [0, 30]],
    },
    "obstacles": [{"kind": "tree", "center": [22.0, 14.0], "radius": 1.5, "height": 8}],
}


def test_a_plan_nearer_an_obstacle_than_the_mode_strays_is_refused(tmp_path: Path) -> None:
    urls = [f"udpin://127.0.0.1:{free_udp_port()}" for _ in range(2)]
    settings = settings_for(
        tmp_path, vehicles=urls, tracking_allowance_m={"trajectory": 1.5, "smc": 0.5},
        drone_half_span_m=0.5,
    )  # fmt: skip
    with TestClient(create_app(settings)) as c:
        fid = new_field(c, TREE_FIELD)["id"]
        tight = new_plan(c, fid, drones=2, spray_radius=2.5)
        kept = tight["metrics"]["min_obstacle_clearance_m"]
        assert kept < 2.0, kept  # the default clearance (1.2 m) keeps less than 1.5 + 0.5
        ids = ["drone1", "drone2"]
        with nothing_written(c):
            r = c.post(f"{API}/missions", json={"plan_id": tight["id"], "vehicle_ids": ids},
                       headers=OP)  # fmt: skip
            refused(r, 422, f"{kept:.2f} m", "trajectory", "1.50 m", "apf.clearance ≥",
                    location="plan_id")  # fmt: skip
        need = float(r.json()["detail"].rsplit("≥ ", 1)[1].split(" m")[0])
        # smc strays less: the same plan is taken for it
        body = {"plan_id": tight["id"], "vehicle_ids": ids, "control": "smc"}
        assert c.post(f"{API}/missions", json=body, headers=OP).status_code == 201
        # re-planned with the clearance the refusal named, trajectory control is taken
        wide = new_plan(c, fid, drones=2, spray_radius=2.5, apf={"clearance": need})
        assert wide["metrics"]["min_obstacle_clearance_m"] >= 2.0 - 0.05
        body = {"plan_id": wide["id"], "vehicle_ids": ids}
        r = c.post(f"{API}/missions", json=body, headers=OP)
        assert r.status_code == 201, r.text
