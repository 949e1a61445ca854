"""The paper's field on five PX4 SITL autopilots through the REST API, and the figures
``bench/px4_paper.py`` reached on it held (#22), measured where the spray truly fell: PX4's
ground truth with each pump's acknowledged commands (:mod:`tests.px4.truth`).

What is held is what was measured, not the paper's goal, which no flight here meets
(``bench/RESULTS.md``, px4_paper.py): trajectory control, pymavlink, 25 l/ha, 10 l tanks (one
sortie). Four PX4 flights of this plan measured missed 7.4–9.8 % and over-sprayed 5.3–7.8 %,
max cross-track 1.67–1.79 m, 250 s spraying; the bounds leave about 1.5 points and 0.7 m above
the worst of them, so a change that makes the flight worse fails here and one that makes it
better is for the bench to say. The suite's flight checks (:func:`check_flight`) hold too, and
what a farm system relies on: PX4 reports no tank, so the service's tank is the estimate from
the flow it commanded; every pump command acknowledged; the report final; the tlog holds
every vehicle.

(The 60 m × 30 m field flew here on its own as well, MAVSDK and smc, until CI saw the
proximity guard hold it 8.8 s into its plan, a vehicle closing on the tree at 2.9 m/s 2 s
after MAVSDK logged "Dropping subscription callbacks": that pairing flies the motor-failure
scenario in :mod:`test_px4_faults`, and CI's 45 minutes had no room for a flight of its own.)
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from gcs.geo import LocalFrame
from gcs.planning.field_spec import field_from_spec
from gcs.planning.plan import Plan
from tests.px4.conftest import check_flight, story, tlog_sources
from tests.px4.truth import px4_spray_tracks, truth_figures

ROOT = Path(__file__).resolve().parents[2]
PAPER_FIELD = json.loads((ROOT / "examples" / "paper_field.json").read_text())
# the figures reached (worst of four PX4 flights, bench/RESULTS.md) and the margin above them
HELD = {"missed_truth": 11.3, "over_truth": 9.3, "xt_max": 2.5, "spray_time_truth": 280.0}


def test_paper_field_on_five_px4_holds_its_figures(px4_gcs) -> None:
    gcs = px4_gcs(5, backend="pymavlink")
    assert all(v["tank_l"] is None for v in gcs.get("/vehicles")), "PX4 reports no tank"
    params = {"drones": 5, "application_rate_l_ha": 25.0}
    mission_body = {"control": "trajectory", "tank_fill_l": 10.0}
    wall_minus_mono = time.time() - time.monotonic()
    _, plan_out, mission = gcs.create_mission(PAPER_FIELD, params, mission_body)
    plan = Plan.model_validate_json(gcs.http.get(f"/api/v1/plans/{plan_out['id']}/full").text)
    t0 = time.monotonic()
    gcs.post(f"/missions/{mission['id']}/start", status=202)
    final = gcs.wait_final(mission["id"], 720)
    events = gcs.events(mission["id"])
    texts = [e["text"] for e in events]
    assert final["state"] == "completed", (final["state"], story(texts))
    assert [v["phase"] for v in final["vehicles"]] == ["landed"] * 5, story(texts)
    assert not [e for e in events if e["kind"] == "fault"], story(texts)
    flown = check_flight(gcs, PAPER_FIELD, mission)
    assert flown["pump_commands"] >= 10  # every drone switched on and off at least once

    origin = PAPER_FIELD["local"]["origin"]
    frame = LocalFrame(origin["lon"], origin["lat"])
    tracks = px4_spray_tracks(gcs.fleet, frame, Path(final["tlog_path"]), wall_minus_mono, t0)
    region = field_from_spec(PAPER_FIELD).sprayable()
    figures = truth_figures(plan, region, tracks)
    print("truth figures:", json.dumps(figures))
    over = {k: (figures[k], bound) for k, bound in HELD.items() if not figures[k] <= bound}
    assert not over, f"worse than reached (figure, bound): {over}"
    # the truth is a flight, not an empty one: most of the field sprayed, every drone spraying
    assert figures["missed_truth"] < 50 and figures["spray_time_truth"] > 200, figures
    assert all(tr[:, 4].sum() > 100 for tr in tracks), "a pump never ran"
    report = gcs.get(f"/missions/{mission['id']}/report")
    assert report["final"] and report["missed_pct"] is not None
    assert report["sprayable_m2"] > 10_000
    # the tank came from the estimate: what the pumps were commanded to spray
    vehicles = gcs.get("/vehicles")
    assert all(v["tank_source"] == "estimated" and v["tank_l"] < 10.0 for v in vehicles), vehicles
    src = tlog_sources(Path(final["tlog_path"]))
    assert all(src.get(s, 0) > 100 for s in range(1, 6)), src
