"""Planning time and path smoothness: the improved APF planner vs a grid A* baseline.

For each field: the median of N runs of the full 5-drone APF plan (lanes, route, APF flight,
spray, metrics) and of the A* baseline planning the same drones' lane endpoints on a grid at
the same resolution and clearance, their ratio, and the smoothness of both (total heading
change per drone, max curvature) measured with the same functions on paths resampled every
0.5 m. Prints a table and, last, ``RESULT {json}`` for bench/run_all.py.

Paper: APF 1.2 s, A* 2.1 s. Our goal: ≤ 50 ms for the paper's field and ≥ 10× faster than A*.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from gcs.planning.astar import OccupancyGrid, astar_waypoints
from gcs.planning.errors import PlanningError
from gcs.planning.field import Field, PolygonObstacle
from gcs.planning.field_spec import load_field_spec
from gcs.planning.formation import band_width, formation_offsets, swath_width
from gcs.planning.lanes import plan_lanes
from gcs.planning.metrics import max_curvature, path_length, total_heading_change
from gcs.planning.plan import PlanParams, effective_apf
from gcs.planning.planner import plan_field

ROOT = Path(__file__).resolve().parent.parent
FIELDS = ("paper_field", "l_field_hole", "many_obstacles")
RESOLUTION = 0.5  # m per A* cell


def resample(path: np.ndarray, step: float = 0.5) -> np.ndarray:
    """The polyline every ``step`` metres of arc length (fair smoothness comparison)."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-9])
    s, path = s[keep], path[keep]
    t = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(t, s, path[:, 0]), np.interp(t, s, path[:, 1])])


def astar_plan(field: Field, params: PlanParams) -> list[np.ndarray]:
    """Every drone's lane endpoints in flying order, joined by grid A* legs."""
    apf = effective_apf(params)
    swath = swath_width(params.spray_radius)
    lanes = plan_lanes(field.boundary, band_width(params.drones, swath))
    c, s = np.cos(lanes.heading), np.sin(lanes.heading)
    left = np.array([-s, c])
    circles, radii = field.circles()
    polys = [o.polygon for o in field.obstacles if isinstance(o, PolygonObstacle)]
    minx, miny, maxx, maxy = field.boundary.bounds
    margin = band_width(params.drones, swath) + 10.0
    grid = OccupancyGrid.from_obstacles(
        circles,
        radii,
        polys,
        apf.clearance,
        RESOLUTION,
        (minx - margin, miny - margin, maxx + margin, maxy + margin),
    )
    paths = []
    for off in formation_offsets(params.drones, swath)[:, 1]:
        wps = []
        for ln in lanes.lanes:
            wps += [np.array(ln.start) + off * left, np.array(ln.end) + off * left]
        paths.append(astar_waypoints(grid, np.array(wps)))
    return paths


def smoothness(paths: list[np.ndarray]) -> tuple[float, float]:
    rs = [resample(p) for p in paths]
    return (
        statistics.mean(total_heading_change(p) for p in rs),
        max(max_curvature(p) for p in rs),
    )


def timed(fn, runs: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    args = ap.parse_args(argv)
    params = PlanParams()
    rows = []
    print(
        f"{'field':<16} {'APF ms':>8} {'A* ms':>8} {'A*/APF':>7} "
        f"{'APF Δψ rad':>10} {'A* Δψ rad':>10} {'APF κmax':>9} {'A* κmax':>8}  note"
    )
    for name in FIELDS:
        field = load_field_spec(ROOT / "examples" / f"{name}.json")
        row: dict = {"field": name}
        try:
            t_apf, plan = timed(lambda f=field: plan_field(f, params), args.runs)
            apf_paths = [np.stack([d.samples.x, d.samples.y], axis=1) for d in plan.drones]
            row |= {"apf_s": t_apf}
            row["apf_heading"], row["apf_kappa"] = smoothness(apf_paths)
            row["apf_length"] = statistics.mean(path_length(p) for p in apf_paths)
        except PlanningError as exc:
            row["apf_error"] = str(exc)
        t_astar, astar_paths = timed(lambda f=field: astar_plan(f, params), args.runs)
        row["astar_s"] = t_astar
        row["astar_heading"], row["astar_kappa"] = smoothness(astar_paths)
        rows.append(row)
        if "apf_s" in row:
            print(
                f"{name:<16} {row['apf_s'] * 1e3:8.1f} {t_astar * 1e3:8.1f} "
                f"{t_astar / row['apf_s']:7.2f} {row['apf_heading']:10.1f} "
                f"{row['astar_heading']:10.1f} {row['apf_kappa']:9.2f} {row['astar_kappa']:8.2f}"
            )
        else:
            print(
                f"{name:<16} {'failed':>8} {t_astar * 1e3:8.1f} {'':>7} {'':>10} "
                f"{row['astar_heading']:10.1f} {'':>9} {row['astar_kappa']:8.2f}  "
                f"APF: {row['apf_error']}"
            )
    print("paper: APF 1200 ms, A* 2100 ms (ratio 1.75); goal: paper field ≤ 50 ms, ratio ≥ 10")
    print("RESULT " + json.dumps({"bench": "plan", "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
