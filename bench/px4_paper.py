"""The paper's table for three fields, flown on five PX4 SITL autopilots and on ``gcs.sim`` (#22).

Each field (``--fields``: the paper's, the L-shaped one with a pond, the one with twelve
obstacles) is flown through the real service by :func:`px4_vs_sim.fly`, per control mode
(``--modes``, SMC by default: the better one on PX4) and platform (``--platforms``: PX4 SITL at
1×, ``gcs.sim`` at ``--sim-speedup``× with the ``--sim-profile`` profile). For each flight the
table gives the paper's five figures in rows:

- paper: missed 0.34 %, over-sprayed 0.31 %, max deviation 0.12 m (its simulation; 0.21 m in
  its field test), operation time 239 s;
- plan prediction: the plan's own metrics, what flying it exactly gives (missed and
  over-sprayed on the planner's 0.25 m grid, deviation 0, ``spray_phase_time_s``: the
  formation's flight from the first lane's start to the last lane's end,
  ``predicted_operation_time_s``: take-off, transit, spraying, return, landing);
- estimate (service): the mission report, from what the vehicles report: missed and
  over-sprayed of the service's own map, the max distance of its pump-on samples to the
  planned pump-on paths (``spray_deviation``), first take-off to last landing; it has no
  spraying time;
- truth: the simulated state (PX4: ``HIL_STATE_QUATERNION``; ``gcs.sim``: its physics) with
  the pump's true state through the service's coverage map at 0.1 m (missed and over-sprayed
  of the sprayable area: field less holes and obstacle footprints, cells with 0 and ≥ 2
  distinct passes); max deviation: the max horizontal distance of a pump-on sample to its
  drone's planned path; spraying: first pump-on to last pump-on sample over the fleet;
  take-off → landing: first to last sample over 0.3 m above its home, over the fleet.

The goal (paper field only) is held against each truth row, column by column: missed
≤ 0.34 %, over-sprayed ≤ 0.31 % (main passes alone: no re-fly), max deviation ≤ 0.12 m,
spraying ≤ 239 s, take-off to last landing ≤ 300 s; PX4's truth is the goal's, ``gcs.sim``'s
only indicative. A field the tanks (``--tank-fill`` 10 l, 25 l/ha) cannot spray in one
sortie is split by the service; this script refills and resumes each vehicle home on its
break (``--refill``), so its spraying and operation times include the stops (the plan's do
not). A flight the service holds (its proximity guard pauses the mission) is resumed up to
``--resume-holds`` times (0 by default: nobody overrules the guard) and then given up after
``--give-up-held`` 60 s, its rows saying where it was held. Without PX4 SITL only ``gcs.sim``
flies and the PX4 rows say why.

Usage::

    python bench/px4_paper.py                                  # three fields, PX4 and gcs.sim
    python bench/px4_paper.py --platforms sim --fields examples/l_field_hole.json
    python bench/px4_paper.py --modes trajectory smc --backend mavsdk

Takes ≈ 1 h on PX4 (the three fields at 1×, ≈ 35 min of spraying) plus the simulator's
flights. Prints a table per field and mode and, last, ``RESULT {json}``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import px4_vs_sim  # noqa: E402

ROOT = px4_vs_sim.ROOT
FIELDS = tuple(
    str(ROOT / "examples" / f)
    for f in ("paper_field.json", "l_field_hole.json", "many_obstacles.json")
)
COLUMNS = (  # key, heading, format, width
    ("missed", "missed %", ".2f", 10),
    ("over", "over %", ".2f", 9),
    ("dev", "max dev m", ".3f", 12),
    ("spray", "spraying s", ".0f", 12),
    ("op", "take-off→landing s", ".0f", 20),
)
PAPER = {"missed": 0.34, "over": 0.31, "dev": 0.12, "dev_field": 0.21, "spray": None, "op": 239.0}
GOALS = {"paper_field": {"missed": 0.34, "over": 0.31, "dev": 0.12, "spray": 239.0, "op": 300.0}}
PLATFORMS = (("sim", "gcs.sim"), ("px4", "PX4"))
ROW_W = 32


# -- rows --------------------------------------------------------------------------------------


def plan_row(fig: dict[str, Any]) -> dict[str, Any]:
    """The plan's own prediction from a flight's figures (deviation 0: flown exactly)."""
    return {
        "missed": fig.get("plan_missed"),
        "over": fig.get("plan_over"),
        "dev": 0.0 if "plan_missed" in fig else None,
        "spray": fig.get("plan_spray_time"),
        "op": fig.get("plan_op_time"),
    }


def estimate_row(fig: dict[str, Any]) -> dict[str, Any]:
    """The service's figures (its report): no spraying time."""
    return {
        "missed": fig.get("missed_est"),
        "over": fig.get("over_est"),
        "dev": fig.get("dev_max_est"),
        "spray": None,
        "op": fig.get("op_time"),
    }


def truth_row(fig: dict[str, Any]) -> dict[str, Any]:
    """The truth's figures of a flight."""
    return {
        "missed": fig.get("missed_truth"),
        "over": fig.get("over_truth"),
        "dev": fig.get("xt_max"),
        "spray": fig.get("spray_time_truth"),
        "op": fig.get("op_time_truth"),
    }


def number(x: Any) -> bool:
    """A finite number (not a bool)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def goal_met(row: dict[str, Any], goal: dict[str, float]) -> dict[str, bool | None]:
    """Per column: the row's figure within the goal's bound (≤), None where either is
    missing; and ``all``: every column met (None if any is unknown and none missed)."""
    met: dict[str, bool | None] = {}
    for key, *_ in COLUMNS:
        x, bound = row.get(key), goal.get(key)
        met[key] = None if not number(x) or bound is None else bool(x <= bound)
    known = [m for m in met.values() if m is not None]
    met["all"] = False if False in known else (True if len(known) == len(COLUMNS) else None)
    return met


def rows_of(by_platform: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """The table's rows (name → column → figure) from one mode's flights; the plan's from
    the PX4 flight if there is one (the same plan on both unless one was re-planned)."""
    flown = [
        by_platform[p] for p, _ in reversed(PLATFORMS) if "plan_missed" in by_platform.get(p, {})
    ]
    rows: dict[str, dict[str, Any]] = {
        "paper": dict(PAPER),
        "plan": plan_row(flown[0] if flown else {}),
    }
    for p, _ in PLATFORMS:
        fig = by_platform.get(p, {})
        rows[f"{p}_estimate"] = estimate_row(fig)
        rows[f"{p}_truth"] = truth_row(fig)
    return rows


# -- the table ---------------------------------------------------------------------------------


def cell(x: Any, fmt: str) -> str:
    """A figure as printed: "—" where it is missing."""
    return format(x, fmt) if number(x) else "—"


def line(label: str, cells: list[str]) -> str:
    """One row: its label, then its cells right-aligned in the columns' widths."""
    widths = [c[3] for c in COLUMNS]
    return f"{label:<{ROW_W}}" + "".join(f"{c:>{w}}" for c, w in zip(cells, widths, strict=True))


def outcome(fig: dict[str, Any]) -> str:
    """A flight's end state, with the refills and the holds resumed it took."""
    out = str(fig.get("state", "?"))[:80]
    if fig.get("refills"):
        out += f", {len(fig['refills'])} refill(s)"
    if fig.get("holds_resumed"):
        out += f", {len(fig['holds_resumed'])} hold(s) resumed"
    return out


def absent(fig: dict[str, Any] | None, why_not: str | None) -> str | None:
    """Why a platform's rows are empty (None: it has figures)."""
    if fig is None:
        return f"not flown: {why_not or 'not asked (--platforms)'}"
    if not any(number(v) for v in truth_row(fig).values()):
        return str(fig.get("state", "not flown"))
    return None


def table(
    field: str,
    control: str,
    by_platform: dict[str, dict[str, Any]],
    why_not: dict[str, str | None],
    backend: str = "pymavlink",
) -> str:
    """One field's and mode's table (the module docstring says what each row is)."""
    stem = Path(field).stem
    rows = rows_of(by_platform)
    states = "; ".join(
        f"{name}: {outcome(by_platform[p])}" for p, name in PLATFORMS if p in by_platform
    )
    out = [
        f"\n{Path(field).name} ({control} control, {backend}){': ' + states if states else ''}",
        line("row", [c[1] for c in COLUMNS]),
    ]
    p = rows["paper"]
    out.append(line("paper", [
        cell(p["missed"], ".2f"), cell(p["over"], ".2f"),
        f"{p['dev']:.2f} ({p['dev_field']:.2f})", "—", cell(p["op"], ".0f"),
    ]))  # fmt: skip
    labelled = [("plan", "plan prediction", None)]
    for key, name in PLATFORMS:
        why = absent(by_platform.get(key), why_not.get(key))
        labelled += [(f"{key}_estimate", f"{name} estimate (service)", why)]
        labelled += [(f"{key}_truth", f"{name} ground truth", why)]
    for key, label, why in labelled:
        if why is not None:
            out.append(f"{label:<{ROW_W}}{why[:120]}")
        else:
            out.append(line(label, [cell(rows[key][k], f) for k, _, f, _ in COLUMNS]))
    out.append(
        "paper: max deviation in its simulation (its field test's); its 239 s is its "
        '"operation time"'
    )
    goal = GOALS.get(stem)
    if goal is None:
        out.append("goal: set for the paper field only")
        return "\n".join(out)
    out.append(line("goal (paper field)", [f"≤ {goal[k]:g}" for k, *_ in COLUMNS]))
    for key, name in reversed(PLATFORMS):
        label = f"met, {name} truth" + ("" if key == "px4" else " (indicative)")
        why = absent(by_platform.get(key), why_not.get(key))
        if why is not None:
            out.append(f"{label:<{ROW_W}}— ({why[:100]})")
            continue
        met = goal_met(rows[f"{key}_truth"], goal)
        cells = ["—" if met[k] is None else ("yes" if met[k] else "no") for k, *_ in COLUMNS]
        verdict = {True: "all met", False: "not met", None: "unknown"}[met["all"]]
        out.append(line(label, cells) + f"   {verdict}")
    return "\n".join(out)


def results_of(field: str, by_mode: dict[str, dict[str, dict[str, Any]]]) -> dict[str, Any]:
    """One field's RESULT entry: per mode the flights, the rows and each truth's goal check."""
    goal = GOALS.get(Path(field).stem)
    out: dict[str, Any] = {}
    for control, by in by_mode.items():
        rows = rows_of(by)
        met = {p: goal_met(rows[f"{p}_truth"], goal) for p, _ in PLATFORMS} if goal else None
        out[control] = {"flights": by, "rows": rows, "goal_met": met}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fields", nargs="+", default=list(FIELDS))
    ap.add_argument("--modes", nargs="+", default=["smc"], choices=["trajectory", "smc"])
    px4_vs_sim.add_flight_args(ap, raw_dir="px4_paper")
    ap.set_defaults(refill=True, timeout=3600.0, give_up_held=60.0)
    args = ap.parse_args()
    platforms, why = px4_vs_sim.platforms_to_fly(args)
    why_not: dict[str, str | None] = {"px4": why, "sim": None}
    raw_dir = args.raw_dir
    flights: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for field in args.fields:
        body = json.loads(Path(field).read_text())
        args.raw_dir = raw_dir / Path(field).stem  # each field's flights kept apart
        for control in args.modes:
            by = flights.setdefault(field, {}).setdefault(control, {})
            for platform in platforms:
                by[platform] = px4_vs_sim.fly_logged(
                    platform, control, args, body, f"{Path(field).name}: "
                )
    print(f"\nbackend {args.backend}, gcs.sim at {args.sim_speedup:g}× (profile "
          f"{args.sim_profile}), {args.rate:g} l/ha, tanks {args.tank_fill:g} l")  # fmt: skip
    for field, by_mode in flights.items():
        for control, by in by_mode.items():
            print(table(field, control, by, why_not, args.backend))
    result = {
        "paper": PAPER,
        "goals": GOALS,
        "px4_not_flown": why,
        "fields": {Path(f).stem: results_of(f, m) for f, m in flights.items()},
    }
    print("RESULT " + json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
