"""How planning time grows with field area and fleet size: the APF planner vs the A* baseline.

Area: rectangles of 0.25, 1, 4 and 16 ha (5 : 3, the paper field's aspect, long side east)
with circular obstacles at a fixed density of 4 per ha (1.8 × the paper field's 3 per 1.35
ha): the field is cut into cells of 2500 m² (the field's aspect) and each cell holds one
obstacle of radius 2–5 m at a seeded random place at least its radius + 5 m inside the cell,
so obstacles neither cluster nor touch. 5 drones, default :class:`PlanParams`.
Fleet: the paper field (``examples/paper_field.json``) planned for 1, 3, 5 and 10 drones.

Each configuration: the median of ``--runs`` runs (fewer once a planner has spent
``--budget`` seconds on the row, at least one: the "runs" column) of the full APF plan
(:func:`plan_field`) and, in the same run, of the grid A* baseline exactly as
``bench/plan.py`` builds it (every drone's lane endpoints joined by A* legs on a 0.5 m grid,
same clearance), their ratio, and the growth exponent k of time ∝ size^k (least squares on
log–log over the rows; 1 = linear).
Ingest cost per vehicle is measured by ``bench/ingest.py`` (5, 20, 100 vehicles);
``--ingest N …`` measures it here too, at a smaller scale (trimmed streams, 3 s windows).

Usage: ``python bench/scaling.py [--runs 3] [--ingest 2 8]``. The last line is ``RESULT {json}``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from plan import astar_plan  # bench/plan.py: the same A* baseline
from shapely.geometry import box

from gcs.planning.errors import PlanningError
from gcs.planning.field import CircleObstacle, Field
from gcs.planning.field_spec import load_field_spec
from gcs.planning.plan import PlanParams
from gcs.planning.planner import plan_field

ROOT = Path(__file__).resolve().parent.parent
AREAS_HA = (0.25, 1.0, 4.0, 16.0)
FLEETS = (1, 3, 5, 10)
DENSITY_PER_HA = 4.0
ASPECT = 5.0 / 3.0  # east : north
ORIGIN = (114.65, 33.62)  # the paper field's (lon, lat)


def rectangle_field(hectares: float, seed: int = 0) -> Field:
    """A 5 : 3 rectangle of ``hectares`` with one obstacle per 2500 m² cell (see the module
    docstring); deterministic for a seed."""
    area = hectares * 1e4
    w, h = math.sqrt(area * ASPECT), math.sqrt(area / ASPECT)
    count = max(1, round(hectares * DENSITY_PER_HA))
    cols = max(1, round(math.sqrt(count)))  # cells of the field's own aspect
    rows = max(1, count // cols)
    rng = np.random.default_rng(seed)
    cw, ch = w / cols, h / rows
    obstacles = []
    for i in range(cols):
        for j in range(rows):
            r = float(rng.uniform(2.0, 5.0))
            m = r + 5.0
            x = float(rng.uniform(i * cw + m, (i + 1) * cw - m))
            y = float(rng.uniform(j * ch + m, (j + 1) * ch - m))
            obstacles.append(CircleObstacle(center=(x, y), radius=r))
    return Field(
        boundary=box(0.0, 0.0, w, h),
        obstacles=tuple(obstacles),
        origin=ORIGIN,
        name=f"{hectares:g} ha",
    )


def median_time(fn: Callable[[], Any], runs: int, budget_s: float) -> tuple[float, int]:
    """Median wall time of up to ``runs`` calls, fewer once ``budget_s`` is spent (≥ 1)."""
    times: list[float] = []
    while len(times) < runs and (not times or sum(times) < budget_s):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), len(times)


def measure(field: Field, params: PlanParams, runs: int, budget_s: float) -> dict[str, Any]:
    """APF and A* planning time for one field and fleet (APF failures are reported)."""
    row: dict[str, Any] = {"obstacles": len(field.obstacles), "area_ha": field.area / 1e4}
    try:
        row["apf_s"], row["apf_runs"] = median_time(
            lambda: plan_field(field, params), runs, budget_s
        )
    except PlanningError as exc:
        row["apf_error"] = str(exc)
    except Exception as exc:  # a planner bug must not hide the other rows: report it
        row["apf_error"] = f"{type(exc).__name__}: {exc}"
    row["astar_s"], row["astar_runs"] = median_time(
        lambda: astar_plan(field, params), runs, budget_s
    )
    if "apf_s" in row:
        row["ratio"] = row["astar_s"] / row["apf_s"]
    return row


def exponent(xs: list[float], ys: list[float | None]) -> float:
    """Least-squares slope of log y on log x (NaN with fewer than two points)."""
    pts = [(math.log(x), math.log(y)) for x, y in zip(xs, ys, strict=True) if y and y > 0]
    if len(pts) < 2:
        return math.nan
    lx, ly = np.array(pts).T
    return float(np.polyfit(lx, ly, 1)[0])


def _ms(x: float | None) -> str:
    return "failed" if x is None else f"{x * 1e3:.0f}"


def print_rows(title: str, key: str, rows: list[dict[str, Any]]) -> None:
    print(title)
    head = f"{key:>10} {'obstacles':>9} {'APF ms':>9} {'A* ms':>9} {'A*/APF':>7} {'runs':>5}"
    print(head)
    print("-" * len(head))
    for r in rows:
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else "—"
        print(
            f"{r[key]:>10g} {r['obstacles']:>9d} {_ms(r.get('apf_s')):>9} "
            f"{_ms(r['astar_s']):>9} {ratio:>7} {r.get('apf_runs', 0)}/{r['astar_runs']:<3}"
            + (f"  APF: {r['apf_error']}" if "apf_error" in r else "")
        )
    print("-" * len(head))


def ingest_small(sizes: list[int]) -> list[dict[str, Any]]:
    """Ingest CPU per vehicle at small fleets, with bench/ingest.py's measurement."""
    import ingest

    args = SimpleNamespace(seconds=3.0, untrimmed_seconds=0.0)
    out = []
    for n in sizes:
        r = ingest.measure(n, args)["trimmed"]
        out.append(
            {
                "vehicles": n,
                "received_msg_s": r["received_msg_s"],
                "cpu_pct": r["cpu_pct"],
                "cpu_pct_per_vehicle": r["cpu_pct"] / n,
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0, help="obstacle placement seed")
    ap.add_argument(
        "--budget", type=float, default=8.0, help="s per planner and row before runs stop early"
    )
    ap.add_argument("--ingest", type=int, nargs="*", default=[], help="fleet sizes to ingest")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    params = PlanParams()
    area_rows = []
    for ha in AREAS_HA:
        row = measure(rectangle_field(ha, args.seed), params, args.runs, args.budget)
        area_rows.append({"hectares": ha, **row})
    paper = load_field_spec(ROOT / "examples" / "paper_field.json")
    fleet_rows = []
    for n in FLEETS:
        row = measure(paper, PlanParams(drones=n), args.runs, args.budget)
        fleet_rows.append({"drones": n, **row})
    ha = [r["hectares"] for r in area_rows]
    drones = [r["drones"] for r in fleet_rows]
    growth = {
        "apf_vs_area": exponent(ha, [r.get("apf_s") for r in area_rows]),
        "astar_vs_area": exponent(ha, [r["astar_s"] for r in area_rows]),
        "apf_vs_drones": exponent(drones, [r.get("apf_s") for r in fleet_rows]),
        "astar_vs_drones": exponent(drones, [r["astar_s"] for r in fleet_rows]),
    }
    print_rows(
        f"plan time vs field area (5 drones, {DENSITY_PER_HA:g} obstacles/ha), "
        f"median of ≤ {args.runs}",
        "hectares",
        area_rows,
    )
    print(
        f"growth: APF ∝ area^{growth['apf_vs_area']:.2f}, A* ∝ area^{growth['astar_vs_area']:.2f}"
    )
    print()
    print_rows(
        f"plan time vs fleet size (paper field), median of ≤ {args.runs}", "drones", fleet_rows
    )
    print(
        f"growth: APF ∝ drones^{growth['apf_vs_drones']:.2f}, "
        f"A* ∝ drones^{growth['astar_vs_drones']:.2f}"
    )
    ingest_rows = ingest_small(args.ingest) if args.ingest else []
    if ingest_rows:
        print()
        print("ingest cost per vehicle (trimmed streams, 3 s):")
        for r in ingest_rows:
            print(
                f"  N={r['vehicles']}: {r['received_msg_s']:.0f} msg/s, CPU {r['cpu_pct']:.1f} % "
                f"= {r['cpu_pct_per_vehicle']:.2f} % per vehicle"
            )
    else:
        print("ingest cost per vehicle: see bench/ingest.py (5, 20, 100 vehicles)")
    took = time.perf_counter() - t0
    print(f"scaling.py took {took:.0f} s")
    result = {
        "bench": "scaling",
        "runs": args.runs,
        "density_per_ha": DENSITY_PER_HA,
        "area": area_rows,
        "fleet": fleet_rows,
        "growth": growth,
        "ingest": ingest_rows,
        "wall_s": took,
    }
    print("RESULT " + json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
