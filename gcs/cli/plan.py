"""``gcs plan FIELD``: plan a field file for a formation and write the plan JSON (and a picture).

``--schema PATH`` also (or only) writes the plan document's JSON Schema.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pydantic import ValidationError

from gcs.planning.errors import PlanningError
from gcs.planning.field import FieldError
from gcs.planning.field_spec import load_field_spec
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field


def _params(args: argparse.Namespace) -> PlanParams:
    fields = {
        "drones": args.drones,
        "spray_radius": args.spray_radius,
        "spray_height": args.height,
        "speed": args.speed,
        "lane_heading_deg": args.heading,
        "headland": args.headland,
        "apf_preset": args.apf,
        "fill_gaps": args.fill_gaps or None,
        "refly_gaps": getattr(args, "refly", False) or None,
        "application_rate_l_ha": getattr(args, "rate", None),
    }
    return PlanParams(**{k: v for k, v in fields.items() if v is not None})


def _metres(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.2f} m"


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan a field file and write the plan JSON (and a picture)."""
    if args.schema:
        Path(args.schema).parent.mkdir(parents=True, exist_ok=True)
        Path(args.schema).write_text(json.dumps(Plan.model_json_schema(), indent=2))
        print(f"wrote {args.schema}")
        if not args.field:
            return 0
    if not args.field:
        print("gcs plan: a FIELD file is required", file=sys.stderr)
        return 2
    try:
        field = load_field_spec(args.field)
        plan = predict_coverage(field, plan_field(field, _params(args)))
    except (FieldError, ValidationError, PlanningError, ValueError, OSError) as exc:
        print(f"gcs plan: {args.field}: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(plan.model_dump_json())
    m = plan.metrics
    print(
        f"planned {plan.field_name or args.field}: {len(plan.drones)} drones, {m.lane_count} lanes "
        f"in {m.cell_count} cell(s), spray phase {m.spray_phase_time_s:.1f} s, predicted "
        f"operation {m.predicted_operation_time_s:.1f} s, min clearance "
        f"{_metres(m.min_obstacle_clearance_m)}, min separation {_metres(m.min_separation_m)}, "
        f"predicted missed {m.predicted_missed_pct:.2f} % and over-sprayed "
        f"{m.predicted_over_sprayed_pct:.2f} %, "
        f"planned in {m.planning_time_s * 1000:.0f} ms → {out}"
    )
    if args.svg:
        from gcs.plot import draw_plan

        print(f"picture → {draw_plan(plan, field, args.svg)}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``plan`` to the ``gcs`` command line (``func=`` set)."""
    p = sub.add_parser("plan", help="plan a field for a formation of spraying drones")
    p.add_argument("field", nargs="?", help="field spec (JSON or GeoJSON)")
    p.add_argument("--drones", type=int, help="formation size (default 5)")
    p.add_argument("--spray-radius", type=float, help="spray radius at spray height [m]")
    p.add_argument("--height", type=float, help="spray height above home [m]")
    p.add_argument("--speed", type=float, help="spray speed [m/s]")
    p.add_argument(
        "--rate", type=float, help="target application rate [l/ha]: pump scaled with speed"
    )
    p.add_argument("--heading", type=float, help="lane direction [deg from east, CCW]")
    p.add_argument("--headland", type=float, help="lane inset from the boundary [m]")
    p.add_argument("--apf", choices=["default", "paper"], help="APF gain preset")
    p.add_argument(
        "--fill-gaps",
        action="store_true",
        help="pump on off-lane where it sprays ground no other pass covers",
    )
    p.add_argument(
        "--refly",
        action="store_true",
        help="after the main passes, re-fly the gaps they leave (lane-line and contour legs)",
    )
    p.add_argument("--out", default="plan.json", help="plan JSON to write")
    p.add_argument("--svg", help="picture to write (.svg or .png)")
    p.add_argument("--schema", help="also write the plan's JSON Schema here")
    p.set_defaults(func=cmd_plan)
