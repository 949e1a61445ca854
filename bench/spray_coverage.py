"""Coverage on the paper's field: the plan's prediction, a closed-loop flight, a flown mission.

One plan of ``examples/paper_field.json`` (5 drones, default :class:`PlanParams` at 25 l/ha:
with the pump at full flow each drone needs 10.6 l, more than the simulated 10 l tank, and the
flown mission ended with every tank dry on the last lane), measured
four ways in one run, each with the paper's metrics (missed %, over-sprayed %, max trajectory
deviation, operation time):

1. *predicted* (the baseline): ``predict_coverage`` (the planner's own 0.25 m raster of the
   planned tracks with their pump flags), and the same tracks fed through
   :class:`gcs.coverage.live.LiveCoverage` at 0.1 m — what flying the plan exactly would give,
   measured the way the flown rows are; and the planner's prediction with gap re-fly legs
   (``PlanParams.refly_gaps``) beside them, to show what the legs buy and cost.
2. *closed loop*: the planner's trajectories flown through :mod:`gcs.control.closed_loop` (the
   paper's 6-DOF model with spray-mass depletion) with the tuned SMC, in the air
   ``bench/tracking.py`` uses (its "SMC tuned, mass ff" config: wind, gusts, turbulence,
   torque disturbance, J error, seed 7) and, beside it, the tuned PID in the same air; the
   flown tracks at 50 Hz with the reference's spray flags go into ``LiveCoverage`` at 0.1 m.
   Operation time here is the spray phase (no take-off or landing is simulated).
3. *flown*: a :mod:`gcs.sim` fleet of 5 PX4-like vehicles in a child process
   (:class:`gcs.sim.process.SimProcess`, its own GIL), homes 10 m south of the field origin
   5 m apart, at ``--speedup`` × real time, wind as in 2 (3.35 m/s from 243°, σ 1 m/s); 5
   :class:`MavlinkLink` s and :class:`MissionRuntime` (``time_scale`` = speedup, setpoints
   at ``--rate-hz`` wall) fly the plan from preflight to landing, while a task samples every
   link at ``--sample-hz`` of mission time (10 Hz: the mission service's rate on real
   vehicles, which fly at 1×): position in the plan frame (``state().enu``), airborne = armed
   or in air, on plan = phase *spraying*, and the pump two ways — as the vehicle reports it
   (``state().pump > 0.05``: the service's view) and as the runtime commanded it. Times are
   mission seconds = wall × speedup; the simulator's own clock, read at both ends, gives the
   speed-up it achieved (an overloaded host slows it), by which the operation time is
   scaled. Below 90 % of the nominal speed-up the flown rows are flagged *invalid*: the
   runtime's mission clock then runs ahead of the vehicles, which cannot keep up with a plan
   flown faster than planned (use a quiet machine or a smaller ``--speedup``). Operation
   time = first to last airborne sample (first take-off to last landing). Deviation =
   horizontal distance of the on-plan samples to the planned polyline.

The paper's figures (its field test, Table 3): 0.34 % missed, 0.31 % over-sprayed, 239 s; max
deviation 0.21 m in the field test and 0.12 m in its simulation. There is no project goal for
these figures yet. Prints a table and, last, ``RESULT {json}`` for ``bench/run_all.py``.

Usage: ``python bench/spray_coverage.py [--speedup 4] [--rate-hz 50] [--sample-hz 10]
[--physics full|light] [--no-flown]``. The full physics at 4× takes about one core of its own
(``gcs.sim.fleet``: 25 % per 5 vehicles at 1×): on a busy 2-core host use ``--speedup 3`` or
``--physics light`` (attitude as a 0.1 s lag, same PX4-like outer loops).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import sys
import time
from multiprocessing import Pool
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import numpy as np
import tracking  # bench/tracking.py: the same air and controller configs

from gcs.control.closed_loop import SimConfig, simulate
from gcs.control.model import VehicleParams
from gcs.coverage.live import LiveCoverage
from gcs.geo import LocalFrame
from gcs.mission import MissionConfig, MissionRuntime, Phase
from gcs.planning.field import Field
from gcs.planning.field_spec import load_field_spec
from gcs.planning.plan import Plan, PlanParams
from gcs.planning.plan_metrics import predict_coverage
from gcs.planning.planner import plan_field
from gcs.sim.control import ControlClient
from gcs.sim.ports import find_free_base
from gcs.sim.process import SimProcess
from gcs.vehicle.mavlink_link import MavlinkLink

ROOT = Path(__file__).resolve().parent.parent
FIELD = ROOT / "examples" / "paper_field.json"
RESOLUTION = 0.1  # m, the live map's cell (the service's default)
PAPER = {
    "missed_pct": 0.34,
    "over_sprayed_pct": 0.31,
    "max_deviation_m": 0.21,
    "max_deviation_sim_m": 0.12,
    "operation_time_s": 239.0,
}
CLOSED_LOOP_ROWS = {
    "SMC tuned, mass ff": "closed loop, SMC",
    "PID tuned, mass ff": "closed loop, PID",
}
HOME_SOUTH_M = 10.0
VALID_SPEEDUP_SHARE = 0.9  # the simulator must run at ≥ 90 % of its nominal speed-up
WIND_FROM_DEG = 243.43  # the closed loop's (3.0, 1.5) m/s ENU wind, as a METAR direction
WIND_SPEED = math.hypot(3.0, 1.5)

_STATE: dict[str, Any] = {}


RATE_L_HA = 25.0  # bench/dose.py's: at full flow each drone needs 10.6 l, the sim holds 10


def paper_plan() -> tuple[Field, Plan]:
    """The paper field and its 5-drone plan (default parameters at ``RATE_L_HA``, the pump
    scaled with ground speed), predicted coverage filled in."""
    field = load_field_spec(FIELD)
    plan = plan_field(field, PlanParams(application_rate_l_ha=RATE_L_HA))
    return field, predict_coverage(field, plan)


def figures_row(label: str, cov: LiveCoverage, **extra: Any) -> dict[str, Any]:
    """The paper's metrics from a live map, as one table row."""
    f = cov.figures().to_dict()
    return {
        "row": label,
        "missed_pct": f["missed_pct"],
        "over_sprayed_pct": f["over_sprayed_pct"],
        "missed_m2": f["missed_m2"],
        "over_sprayed_m2": f["over_sprayed_m2"],
        "max_deviation_m": f["deviation"]["max_m"],
        "p95_deviation_m": f["deviation"]["p95_m"],
        "max_spray_deviation_m": (f["spray_deviation"] or {}).get("max_m"),
        "operation_time_s": f["operation_time_s"],
        "samples": f["samples"],
        "passes": f["passes"],
        **extra,
    }


def predicted_rows(field: Field, plan: Plan) -> list[dict[str, Any]]:
    m = plan.metrics
    rows = [
        {
            "row": "predicted (planner, 0.25 m)",
            "missed_pct": m.predicted_missed_pct,
            "over_sprayed_pct": m.predicted_over_sprayed_pct,
            "max_deviation_m": 0.0,
            "operation_time_s": m.predicted_operation_time_s,
            "spray_phase_s": m.spray_phase_time_s,
        }
    ]
    cov = LiveCoverage.from_plan(plan, field.sprayable(), resolution=RESOLUTION)
    for v, tr in enumerate(plan.trajectories()):
        cov.add_many(v, tr.t, tr.position[:, :2], tr.spray)
    rows.append(figures_row("plan as flown exactly (live, 0.1 m)", cov))
    refly = predict_coverage(field, plan_field(field, PlanParams(refly_gaps=True)))
    r = refly.metrics
    rows.append(
        {
            "row": "predicted, with gap re-fly legs",
            "missed_pct": r.predicted_missed_pct,
            "over_sprayed_pct": r.predicted_over_sprayed_pct,
            "max_deviation_m": 0.0,
            "operation_time_s": r.predicted_operation_time_s,
            "spray_phase_s": r.spray_phase_time_s,
            "planning_time_s": r.planning_time_s,
        }
    )
    return rows


def _init(field: Field, plan: Plan) -> None:
    _STATE["field"], _STATE["plan"] = field, plan


def _closed_loop(job: tuple[str, SimConfig]) -> dict[str, Any]:
    """One closed-loop flight of the plan and its coverage (runs in a worker process)."""
    label, cfg = job
    field, plan = _STATE["field"], _STATE["plan"]
    t0 = time.perf_counter()
    res = simulate(plan.trajectories(), cfg)
    cov = LiveCoverage.from_plan(plan, field.sprayable(), resolution=RESOLUTION)
    for v in range(res.position.shape[0]):
        cov.add_many(v, res.t, res.position[v, :, :2], res.spray[v])
    s = res.summary()
    return figures_row(
        label,
        cov,
        max_tracking_error_m=s["max_tracking_error_m"],
        max_path_deviation_3d_m=s["max_path_deviation_m"],
        diverged=s["diverged"],
        wall_s=time.perf_counter() - t0,
    )


def closed_loop_rows(field: Field, plan: Plan, seed: int, jobs: int) -> list[dict[str, Any]]:
    configs = {label: cfg for label, cfg, _ in tracking.rows(seed)}
    work = [(name, configs[label]) for label, name in CLOSED_LOOP_ROWS.items()]
    if jobs > 1:
        with Pool(min(jobs, len(work)), initializer=_init, initargs=(field, plan)) as pool:
            return pool.map(_closed_loop, work)
    _init(field, plan)
    return [_closed_loop(w) for w in work]


# -- the flown mission ---------------------------------------------------------------------------


def free_base(n: int) -> int:
    """n consecutive free UDP ports below the kernel's ephemeral range (gcs.sim.ports)."""
    return find_free_base(n)


async def _sample(
    rt: MissionRuntime,
    maps: dict[str, LiveCoverage],
    speedup: float,
    hz: float,
    stop: asyncio.Event,
) -> list[list[tuple[float, bool, bool]]]:
    """Every 1/hz mission seconds: each link's state into both maps (reported / commanded
    pump); returns the (t, reported, commanded) pump samples per vehicle."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    pumps: list[list[tuple[float, bool, bool]]] = [[] for _ in rt.links]
    k = 0
    while not stop.is_set():
        t = (loop.time() - t0) * speedup
        for i, link in enumerate(rt.links):
            s = link.state()
            if not math.isfinite(s.lat):
                continue
            r = rt.runs[i]
            reported = s.pump > 0.05 if math.isfinite(s.pump) else r.pump_on
            air = s.armed or s.in_air
            on_plan = r.phase == Phase.SPRAYING and not rt.paused
            xy = s.enu[:2]
            maps["reported"].add(i, t, xy, reported, airborne=air, on_plan=on_plan)
            maps["commanded"].add(i, t, xy, r.pump_on, airborne=air, on_plan=on_plan)
            pumps[i].append((t, reported, r.pump_on))
        k += 1
        await asyncio.sleep(max(0.0, t0 + k / (hz * speedup) - loop.time()))
    return pumps


def pump_lags(pumps: list[list[tuple[float, bool, bool]]]) -> list[float]:
    """Mission seconds from each change of the commanded pump to the first sample where the
    reported pump agrees (None-free: a change never reported is left out)."""
    lags = []
    for rows in pumps:
        for j in range(1, len(rows)):
            t_c, _, cmd = rows[j]
            if cmd == rows[j - 1][2]:
                continue
            for t_r, rep, _ in rows[j:]:
                if rep == cmd:
                    lags.append(t_r - t_c)
                    break
    return lags


async def _fly(
    field: Field, plan: Plan, endpoints: list[dict[str, Any]], control: ControlClient, args: Any
) -> dict[str, Any]:
    links = [MavlinkLink(ep["pymavlink_url"]) for ep in endpoints]
    stop = asyncio.Event()
    sampler: asyncio.Task | None = None
    try:
        await asyncio.gather(*(link.connect(timeout=30) for link in links))
        await asyncio.gather(*(link.identify() for link in links))
        # the simulated tanks leave full and, like PX4's, report no level: the runtime
        # estimates it from this fill and the pump it commands
        full = VehicleParams().tank_capacity_l
        cfg = MissionConfig(time_scale=args.speedup, rate_hz=args.rate_hz, tank_fill_l=full)
        rt = MissionRuntime(plan, links, cfg)
        maps = {
            k: LiveCoverage.from_plan(plan, field.sprayable(), resolution=RESOLUTION)
            for k in ("reported", "commanded")
        }
        sim_t0, wall0 = control.call("ping")["t"], time.monotonic()
        sampler = asyncio.create_task(_sample(rt, maps, args.speedup, args.sample_hz, stop))
        summary = await asyncio.wait_for(rt.run(), 60.0 + 360.0 / args.speedup)
        await asyncio.sleep(0.5)
        stop.set()
        pumps = await sampler
        sim_t1, wall1 = control.call("ping")["t"], time.monotonic()
    finally:
        stop.set()
        if sampler is not None and not sampler.done():
            sampler.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sampler
        for link in links:
            await link.close()
    achieved = (sim_t1 - sim_t0) / (wall1 - wall0)
    stream = summary["stream"]
    lags = pump_lags(pumps)
    extra = {
        "phases": summary["phases"],
        "speedup_achieved": achieved,
        "stream_ticks": stream["ticks"],
        "stream_skipped": stream["skipped"],
        "stream_late_p99_ms": stream["late_p99_ms"],
        "pump_report_lag_s": {
            "changes": len(lags),
            "median": float(np.median(lags)) if lags else None,
            "max": float(np.max(lags)) if lags else None,
        },
        "wall_s": wall1 - wall0,
    }
    valid = achieved >= VALID_SPEEDUP_SHARE * args.speedup
    extra["valid"] = valid
    rows = []
    for key, label in (("reported", "reported pump"), ("commanded", "commanded pump")):
        row = figures_row(f"flown gcs.sim, {label}", maps[key], valid=valid)
        # the map's clock is wall × nominal speed-up; the simulator's clock says how fast it ran
        nominal = row["operation_time_s"]
        row["operation_time_nominal_s"] = nominal
        if nominal is not None:
            row["operation_time_s"] = nominal * achieved / args.speedup
        rows.append(row)
    return {"rows": rows, **extra}


def flown_rows(field: Field, plan: Plan, args: Any) -> dict[str, Any]:
    """Fly the plan on a simulated fleet in a child process (see the module docstring)."""
    frame = LocalFrame(plan.origin.lon, plan.origin.lat)
    lon, lat = frame.to_lonlat(0.0, -HOME_SOUTH_M)
    n = len(plan.drones)
    argv = [
        *("--vehicles", str(n), "--home", f"{float(lat):.8f},{float(lon):.8f}"),
        *("--spacing", "5", "--speedup", f"{args.speedup:g}", "--boot", "fast"),
        *("--base-port", str(free_base(n)), "--local-base-port", "0", "--control-port", "0"),
        *("--wind", f"{WIND_SPEED:.3f},{WIND_FROM_DEG:.2f}", "--turbulence", "1.0"),
        *("--physics", args.physics),
    ]
    with SimProcess(argv) as sim:
        control = sim.control()
        try:
            return asyncio.run(_fly(field, plan, sim.endpoints, control, args))
        finally:
            control.close()


# -- report -----------------------------------------------------------------------------------


def _f(x: float | None, fmt: str) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def print_table(rows: list[dict[str, Any]]) -> None:
    head = (
        f"{'row':40s} {'missed %':>9s} {'over %':>8s} {'max dev m':>10s} {'p95 dev m':>10s} "
        f"{'op time s':>10s}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        cells = [
            _f(r.get("missed_pct"), ".3f").rjust(9),
            _f(r.get("over_sprayed_pct"), ".3f").rjust(8),
            _f(r.get("max_deviation_m"), ".3f").rjust(10),
            _f(r.get("p95_deviation_m"), ".3f").rjust(10),
            _f(r.get("operation_time_s"), ".1f").rjust(10),
        ]
        print(f"{r['row']:40s} " + " ".join(cells))
    print("-" * len(head))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7, help="disturbance seed (tracking.py's)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--speedup", type=float, default=4.0, help="simulator speed-up")
    ap.add_argument("--rate-hz", type=float, default=50.0, help="setpoint stream, wall Hz (≤ 50)")
    ap.add_argument(
        "--sample-hz", type=float, default=10.0, help="coverage sampling, mission-time Hz"
    )
    ap.add_argument(
        "--physics",
        choices=["full", "light"],
        default="full",
        help="simulator physics (full at 4× needs about one core of its own)",
    )
    ap.add_argument("--no-flown", action="store_true", help="skip the gcs.sim mission")
    args = ap.parse_args(argv)
    if args.rate_hz > 50:
        ap.error("--rate-hz must be ≤ 50")
    t0 = time.perf_counter()
    field, plan = paper_plan()
    rows = predicted_rows(field, plan)
    rows += closed_loop_rows(field, plan, args.seed, args.jobs)
    flown: dict[str, Any] | None = None
    flown_error = None
    if not args.no_flown:
        try:
            flown = flown_rows(field, plan, args)
            rows += flown["rows"]
        except (RuntimeError, TimeoutError, OSError) as exc:
            flown_error = f"{type(exc).__name__}: {exc}"
    paper = {
        "row": "paper (field test; 0.12 m in simulation)",
        "missed_pct": PAPER["missed_pct"],
        "over_sprayed_pct": PAPER["over_sprayed_pct"],
        "max_deviation_m": PAPER["max_deviation_m"],
        "operation_time_s": PAPER["operation_time_s"],
    }
    print(
        f"Coverage on {FIELD.name}: {len(plan.drones)} drones, {plan.metrics.lane_count} lanes, "
        f"sprayable {plan.metrics.sprayable_area_m2:.0f} m², live map {RESOLUTION} m cells"
    )
    print_table([*rows, paper])
    for r in rows:
        if "max_tracking_error_m" in r:
            print(
                f"{r['row']}: max tracking error {r['max_tracking_error_m']:.3f} m, "
                f"3-D path deviation {r['max_path_deviation_3d_m']:.3f} m, "
                f"{r['wall_s']:.0f} s wall{' DIVERGED' if r['diverged'] else ''}"
            )
    if flown is not None:
        print(
            f"flown: {args.physics} physics, speedup {args.speedup:g} (achieved "
            f"{flown['speedup_achieved']:.2f}), stream "
            f"{args.rate_hz:g} Hz wall = {args.rate_hz / args.speedup:.1f} Hz mission time, "
            f"{flown['stream_skipped']} of {flown['stream_ticks']} ticks skipped, sampling "
            f"{args.sample_hz:g} Hz mission time, "
            f"phases {sorted(set(flown['phases']))}, {flown['wall_s']:.0f} s wall"
        )
        if not flown["valid"]:
            print(
                f"  INVALID: the simulator ran at {flown['speedup_achieved']:.2f}× of "
                f"{args.speedup:g}× (host overloaded): the vehicles could not follow the mission "
                "clock; the flown rows do not measure the system"
            )
        lag = flown["pump_report_lag_s"]
        print(
            "  'reported pump' is what the service maps (the vehicle's PUMP value, which the "
            "pymavlink link asks for at 10 Hz); 'commanded pump' the runtime's command at each "
            "sample; the report lags "
            f"the command by {_f(lag['median'], '.2f')} s median, {_f(lag['max'], '.2f')} s max "
            f"(mission time, {lag['changes']} changes)"
        )
    elif flown_error:
        print(f"flown mission FAILED: {flown_error}")
    print(
        "closed-loop and exact-plan operation times are the spray phase only; predicted and "
        "flown include take-off, transit and landing"
    )
    took = time.perf_counter() - t0
    print(f"spray_coverage.py took {took:.0f} s")
    result = {
        "bench": "coverage",
        "field": FIELD.name,
        "resolution_m": RESOLUTION,
        "rows": rows,
        "paper": PAPER,
        "flown_error": flown_error,
        "flown_config": {
            "speedup": args.speedup,
            "physics": args.physics,
            "rate_hz": args.rate_hz,
            "sample_hz": args.sample_hz,
            "speedup_achieved": None if flown is None else flown["speedup_achieved"],
            "valid": None if flown is None else flown["valid"],
        },
        "wall_s": took,
    }
    print("RESULT " + json.dumps(result, default=_json_default))
    return 0 if flown_error is None else 1


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


if __name__ == "__main__":
    sys.exit(main())
