"""The plans the planner writes for the example fields are pinned: a refactor of the planner
must not change them (apart from their creation time and planning time).

``pinned_plans.json`` holds, per case (field × parameters), the sha256 of the plan document
in a canonical form (keys sorted, floats to 9 significant digits) and a few figures per drone,
so that a failure names the drone and what differs before it names the hash. Regenerate it
only for an intended change of behaviour: ``python tests/unit/planning/test_pinned_plans.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pytest

from gcs.planning.field_spec import load_field_spec
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field

EXAMPLES = Path(__file__).resolve().parents[3] / "examples"
GOLDEN = Path(__file__).with_name("pinned_plans.json")
FIELDS = ("l_field_hole.json", "many_obstacles.json", "paper_field.json", "paper_field.geojson")
# `gcs plan`'s defaults (PlanParams(), five drones) on every field, re-fly and gap fill on
# every field, and one case each for the stages the defaults leave off
VARIANTS: dict[str, dict[str, Any]] = {
    "default": {},
    "refly_fill": {"refly_gaps": True, "fill_gaps": True},
}
EXTRA: dict[str, tuple[str, dict[str, Any]]] = {
    "paper_field.json/dose_tank": (
        "paper_field.json",
        {"application_rate_l_ha": 25.0, "tank_capacity_l": 2.0, "battery_capacity_wh": 150.0},
    ),
    "l_field_hole.json/overlap_headland_3": (
        "l_field_hole.json",
        {"swath_overlap_m": 0.5, "headland": 2.0, "drones": 3, "refly_gaps": True},
    ),
    "many_obstacles.json/paper_apf_4": (
        "many_obstacles.json",
        {"apf_preset": "paper", "drones": 4},
    ),
}


def cases() -> dict[str, tuple[str, dict[str, Any]]]:
    out = {f"{f}/{v}": (f, kw) for f in FIELDS for v, kw in VARIANTS.items()}
    out.update(EXTRA)
    return out


def _canonical(value: Any) -> Any:
    if isinstance(value, float):
        return float(f"{value:.9g}")
    if isinstance(value, dict):
        return {k: _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    return value


def fingerprint(plan: Plan) -> dict[str, Any]:
    """The plan's hash (creation and planning time left out) and per-drone figures."""
    doc = plan.model_dump(mode="json")
    doc.pop("created_utc")
    doc["metrics"].pop("planning_time_s")
    text = json.dumps(_canonical(doc), sort_keys=True, separators=(",", ":"))
    drones = {}
    for d in plan.drones:
        s = d.samples
        drones[str(d.index)] = _canonical(
            {
                "samples": len(s.t),
                "t_end": s.t[-1],
                "sum_x": round(sum(s.x), 3),
                "sum_y": round(sum(s.y), 3),
                "sum_vx": round(sum(s.vx), 3),
                "sum_ax": round(sum(s.ax), 3),
                "spray_on": sum(s.spray),
                "segments": len(d.spray_segments),
                "sortie_breaks": d.sortie_breaks,
            }
        )
    metrics = _canonical(doc["metrics"])
    return {
        "sha256": hashlib.sha256(text.encode()).hexdigest(),
        "metrics": metrics,
        "drones": drones,
    }


def make(name: str) -> Plan:
    field_name, kw = cases()[name]
    field = load_field_spec(EXAMPLES / field_name)
    return predict_coverage(field, plan_field(field, PlanParams(**kw)))


@pytest.fixture(scope="module")
def golden() -> dict[str, Any]:
    return json.loads(GOLDEN.read_text())


@pytest.mark.parametrize("name", sorted(cases()))
def test_the_plan_is_the_pinned_one(name: str, golden: dict[str, Any]) -> None:
    want, got = golden[name], fingerprint(make(name))
    assert got["metrics"] == want["metrics"], f"{name}: plan metrics differ"
    assert sorted(got["drones"]) == sorted(want["drones"]), f"{name}: drone count differs"
    for i, figs in want["drones"].items():
        for key, value in figs.items():
            assert got["drones"][i][key] == value, f"{name}: drone {i} {key} differs"
    assert got["sha256"] == want["sha256"], f"{name}: plan document differs"


def test_every_case_is_pinned(golden: dict[str, Any]) -> None:
    assert sorted(golden) == sorted(cases())


if __name__ == "__main__":  # regenerate the golden data (an intended change only)
    GOLDEN.write_text(json.dumps({n: fingerprint(make(n)) for n in sorted(cases())}, indent=1))
    print(f"wrote {GOLDEN}")
