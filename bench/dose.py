"""Dose on the paper's field: a speed-scaled pump against a constant one, before and after re-fly.

The paper's field (``examples/paper_field.json``, 5 drones, default :class:`PlanParams`) with
a target of ``--rate`` l/ha (default 25: 2.25 l/min at the 5 m/s spray speed over the 3 m
swath, of the pump's 3.3 l/min). Each row feeds tracks into
:class:`gcs.coverage.live.LiveCoverage` at 0.1 m with a pump flow per sample and reports the
share of the sprayable area within ±10 % of the target, under- (sprayed but < 90 %) and
over-dosed (> 110 %), the mean dose, missed and over-sprayed %, and the operation time:

1. *plan as flown exactly*, constant flow (the baseline: a sprayer that sets its pump for the
   spray speed and leaves it) and speed-scaled flow (:func:`gcs.planning.dose.pump_fraction`
   of the planned speed, what the runtime commands);
2. the same plan flown in closed loop (the paper's 6-DOF model, tuned SMC, the air of
   ``bench/tracking.py``, seed 7), the flow scaled with the *flown* ground speed, beside the
   constant flow on the same tracks;
3. the plan with gap re-fly legs (``PlanParams.refly_gaps``) flown exactly, speed-scaled: the
   dose after re-fly (the legs start and end at rest, where the pump follows the speed down);
4. the closed-loop flight of row 2 re-flown at run time from its as-applied map
   (:mod:`gcs.planning.gaps`, as the service does with ``refly_target_missed_pct``), the
   re-fly flown in closed loop too: missed and dose after up to two rounds.

Operation time in the dose table is the spray phase (no take-off, transit or landing). A
second table gives the planned sorties (:mod:`gcs.planning.sorties`) for the simulated
vehicles' 10 l tank and a 4 l one: refill stops and the predicted operation time with them
(take-off to last landing) beside the same plan without a tank limit.
Prints a table and, last, ``RESULT {json}`` for ``bench/run_all.py``.

Usage: ``python bench/dose.py [--rate 25] [--seed 7]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import tracking  # bench/tracking.py: the same air and controller configs

from gcs.control.closed_loop import simulate
from gcs.coverage.live import LiveCoverage
from gcs.planning import dose
from gcs.planning.field import Field
from gcs.planning.field_spec import load_field_spec
from gcs.planning.gaps import FleetState, plan_gap_refly_round
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.planner import plan_field

ROOT = Path(__file__).resolve().parent.parent
FIELD = ROOT / "examples" / "paper_field.json"
RESOLUTION = 0.1


def flows(plan: Plan, speed: np.ndarray, spray: np.ndarray, scaled: bool) -> np.ndarray:
    """Pump flow [l/min] per sample: for the speed (scaled) or for the spray speed."""
    p = plan.params
    assert p.application_rate_l_ha is not None
    if not scaled:
        q = float(dose.flow_for(p.application_rate_l_ha, p.swath, p.speed))
        return np.where(spray, q, 0.0)
    frac = dose.pump_fraction(
        speed,
        p.application_rate_l_ha,
        p.swath,
        p.pump_flow_min_l_min,
        p.pump_flow_max_l_min,
        p.pump_min_speed,
    )
    return np.where(spray, frac * p.pump_flow_max_l_min, 0.0)


Track = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # t, xy, velocity xy, spray


def feed(cov: LiveCoverage, plan: Plan, tracks: dict[int, Track], scaled: bool) -> None:
    """Drone v's track into the map, its pump flow from its speed (scaled) or constant."""
    for v, (t, xy, vel, spray) in tracks.items():
        speed = np.hypot(vel[:, 0], vel[:, 1])
        on = spray & (flows(plan, speed, spray, scaled) > 0)
        cov.add_many(v, t, xy, on, flow_l_min=flows(plan, speed, spray, scaled), speed_m_s=speed)


def row(
    label: str,
    field: Field,
    plan: Plan,
    tracks: list[Track],
    scaled: bool,
    cov: LiveCoverage | None = None,
) -> dict[str, Any]:
    """One row: ``tracks`` per drone (t, xy, velocity xy, spray), into ``cov`` if given."""
    if cov is None:
        cov = LiveCoverage.from_plan(plan, field.sprayable(), resolution=RESOLUTION)
        feed(cov, plan, dict(enumerate(tracks)), scaled)
    f = cov.figures()
    d = f.dose
    assert d is not None
    return {
        "row": label,
        "within_10pct": d.within_pct,
        "under_pct": d.under_pct,
        "over_dosed_pct": d.over_pct,
        "mean_l_ha": d.mean_l_ha,
        "missed_pct": f.coverage.missed_pct,
        "over_sprayed_pct": f.coverage.over_sprayed_pct,
        "spray_phase_s": max(float(tr[0][-1]) for tr in tracks),
    }


def run_time_refly(
    field: Field, plan: Plan, flown: list[Track], config: Any, rounds: int = 2
) -> dict[str, Any]:
    """The closed-loop flight's as-applied map re-flown (:mod:`gcs.planning.gaps`, what the
    service does after the main passes), each round flown closed loop too, every drone
    starting where its share ended: the row after ``rounds`` rounds (or fewer, once no
    region is worth a leg). Its time is the main passes' plus each round's span."""
    cov = LiveCoverage.from_plan(plan, field.sprayable(), resolution=RESOLUTION)
    feed(cov, plan, dict(enumerate(flown)), True)
    where = np.array([tr[1][-1] for tr in flown])
    t_end = max(float(tr[0][-1]) for tr in flown)
    span = t_end
    flown_rounds = 0
    for k in range(1, rounds + 1):
        fleet = FleetState(where, [True] * len(where), np.full(len(where), np.nan))
        g, _ = plan_gap_refly_round(field, plan, cov.grid, np.array(cov.passes), fleet, k)
        if g is None:
            break
        trajs = g.plan.trajectories()
        res = simulate([trajs[i] for i in g.flyers], config)
        t0 = span + 30.0  # a gap in time: the re-fly is a pass of its own
        tracks = {}
        for j, i in enumerate(g.flyers):
            cov.add_planned_path(i, trajs[i].position, trajs[i].spray)
            tracks[i] = (t0 + res.t, res.position[j, :, :2], res.velocity[j, :, :2], res.spray[j])
            where[i] = res.position[j, -1, :2]
        feed(cov, plan, tracks, True)
        span += float(res.t[-1])
        flown_rounds += 1
    label = f"closed loop SMC, run-time re-fly ({flown_rounds} round{'s' * (flown_rounds != 1)})"
    out = row(label, field, plan, flown, True, cov)
    out["refly_rounds"] = flown_rounds
    out["spray_phase_s"] = span
    return out


def planned_tracks(plan: Plan) -> list[tuple[np.ndarray, ...]]:
    return [(tr.t, tr.position[:, :2], tr.velocity[:, :2], tr.spray) for tr in plan.trajectories()]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rate", type=float, default=25.0, help="target rate [l/ha]")
    ap.add_argument("--seed", type=int, default=7, help="the closed loop's air")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    field = load_field_spec(FIELD)
    plan = plan_field(field, PlanParams(application_rate_l_ha=args.rate))
    refly = plan_field(field, PlanParams(application_rate_l_ha=args.rate, refly_gaps=True))
    rows = [
        row("plan flown exactly, constant pump", field, plan, planned_tracks(plan), False),
        row("plan flown exactly, speed-scaled", field, plan, planned_tracks(plan), True),
    ]
    configs = {label: cfg for label, cfg, _ in tracking.rows(args.seed)}
    res = simulate(plan.trajectories(), configs["SMC tuned, mass ff"])
    flown = [
        (res.t, res.position[v, :, :2], res.velocity[v, :, :2], res.spray[v])
        for v in range(res.position.shape[0])
    ]
    rows += [
        row("closed loop SMC, constant pump", field, plan, flown, False),
        row("closed loop SMC, speed-scaled", field, plan, flown, True),
        row("with re-fly legs, flown exactly, speed-scaled", field, refly, planned_tracks(refly),
            True),
    ]  # fmt: skip
    rows.append(run_time_refly(field, plan, flown, configs["SMC tuned, mass ff"]))
    # sorties: the tank the simulated vehicles carry, and a smaller one
    sortie_rows = []
    for tank in (10.0, 4.0):
        for label, base in (("main passes", plan), ("with re-fly legs", refly)):
            p = plan_field(field, base.params.model_copy(update={"tank_capacity_l": tank}))
            sortie_rows.append(
                {
                    "row": f"{label}, {tank:g} l tank",
                    "refill_stops": p.metrics.refill_stops,
                    "operation_time_s": p.metrics.predicted_operation_time_s,
                    "without_refills_s": base.metrics.predicted_operation_time_s,
                }
            )
    q = float(dose.flow_for(args.rate, plan.params.swath, plan.params.speed))
    print(
        f"Dose on {FIELD.name}: target {args.rate:g} l/ha = {q:.2f} l/min at "
        f"{plan.params.speed:g} m/s over {plan.params.swath:g} m "
        f"(pump {plan.params.pump_flow_min_l_min:g}–{plan.params.pump_flow_max_l_min:g} l/min)"
    )
    head = (
        f"{'row':50} {'±10 %':>7} {'under':>7} {'over':>7} {'mean':>7} {'missed':>7} "
        f"{'oversp':>7} {'spray s':>8}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['row']:50} {r['within_10pct']:7.2f} {r['under_pct']:7.2f} "
            f"{r['over_dosed_pct']:7.2f} {r['mean_l_ha']:7.2f} {r['missed_pct']:7.3f} "
            f"{r['over_sprayed_pct']:7.3f} {r['spray_phase_s']:8.1f}"
        )
    print("-" * len(head))
    print("shares of the sprayable area, %; mean dose l/ha over the sprayed area")
    print()
    print(f"{'sorties (planned, refill ' + str(int(plan.params.refill_s)) + ' s)':50} "
          f"{'stops':>6} {'op time s':>10} {'no tank limit':>14}")  # fmt: skip
    for r in sortie_rows:
        print(
            f"{r['row']:50} {r['refill_stops']:6d} {r['operation_time_s']:10.1f} "
            f"{r['without_refills_s']:14.1f}"
        )
    print("paper: no dose figure; missed 0.34 %, over-sprayed 0.31 %, 239 s")
    print(f"dose.py took {time.perf_counter() - t0:.0f} s")
    result = {"rate_l_ha": args.rate, "rows": rows, "sorties": sortie_rows}
    print("RESULT " + json.dumps(result, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
