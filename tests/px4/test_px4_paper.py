"""The paper's field on five PX4 SITL autopilots through the REST API, and the figures
``bench/px4_paper.py`` reached on it held (#22), measured where the spray truly fell: PX4's
ground truth with each pump's acknowledged commands (:mod:`tests.px4.truth`).

What is held is what was measured, not the paper's goal, which no flight here meets
(``bench/RESULTS.md``, px4_paper.py): trajectory control, pymavlink, 25 l/ha, 10 l tanks (one
sortie). Four PX4 flights of this plan measured missed 7.4–9.8 % and over-sprayed 5.3–7.8 %,
max cross-track 1.67–1.79 m, 250 s spraying; the bounds leave about 1.5 points and 0.7 m above
the worst of them, so a change that makes the flight worse fails here and one that makes it
better is for the bench to say. The suite's flight checks (:func:`check_flight`) hold too.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from gcs.geo import LocalFrame
from gcs.planning.field_spec import field_from_spec
from gcs.planning.plan import Plan
from tests.px4.conftest import check_flight, story
from tests.px4.truth import px4_spray_tracks, truth_figures

ROOT = Path(__file__).resolve().parents[2]
PAPER_FIELD = json.loads((ROOT / "examples" / "paper_field.json").read_text())
# the figures reached (worst of four PX4 flights, bench/RESULTS.md) and the margin above them
HELD = {"missed_truth": 11.3, "over_truth": 9.3, "xt_max": 2.5, "spray_time_truth": 280.0}


def test_paper_field_on_five_px4_holds_its_figures(px4_gcs) -> None:
    gcs = px4_gcs(5, backend="pymavlink")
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
    check_flight(gcs, PAPER_FIELD, mission)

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
