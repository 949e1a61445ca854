"""Trajectory-tracking benchmark: SMC (mass fed forward and not) against the PID baseline.

All rows fly the same plan through the same model (``gcs.control.model``) in the same air:
one :class:`DisturbanceConfig` (steady wind, 1−cos gusts, Dryden-like turbulence, torque
disturbance, J error, seeded), spray-mass depletion from the tank (≈ −33 % over the
mission), 50 Hz motion loop, 250 Hz attitude loop and RK4 physics. Figures, measured in one
run, side by side:

- max / RMS tracking error ``‖p(t) − p_d(t)‖`` [m] over all drones and the whole mission,
- max path deviation (distance to the planned polyline, the paper's "max deviation") [m],
- thrust-rate RMS ``RMS(ΔT/Δt)`` of the thrust command [N/s] — the chattering figure.

The paper's figures sit beside them: SMC 0.12 m in simulation, adaptive control 1.89 m.

Usage::

    python bench/tracking.py                   # the planner's plan of the paper's field
    python bench/tracking.py --plan plan.json  # a plan written by `gcs plan`
    python bench/tracking.py --plan builtin    # a hand-made reference of the same field
    python bench/tracking.py --plan plan.json --rederive   # … with v, a re-derived from p
    python bench/tracking.py --tune            # re-run the gain searches behind the presets

The built-in reference (until the planner's plan is passed): 6 lanes of 150 m, 15 m apart,
U-turns of 7.5 m radius, 5 m/s (3.9 m/s in turns, a_max 2 m/s²), 5 drones 3 m apart.
The last line printed is ``RESULT {json}`` for ``bench/run_all.py``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.control import reference
from gcs.control.closed_loop import SimConfig, simulate
from gcs.control.disturbances import DisturbanceConfig
from gcs.control.model import VehicleParams
from gcs.control.pid import PIDGains
from gcs.control.smc import SMCGains
from gcs.planning.trajectory import Trajectory

PAPER_SMC_SIM_M = 0.12
PAPER_ADAPTIVE_SIM_M = 1.89
GOAL_M = 0.05

_TRAJECTORIES: list[Trajectory] = []


def load_trajectories(plan: str | None, rederive: bool = False) -> tuple[list[Trajectory], str]:
    """The plan's trajectories (velocity and acceleration re-derived from the positions if
    asked), or the built-in paper-field reference."""
    if plan == "builtin":
        return reference.paper_field(), "built-in paper field (6 × 150 m lanes, 5 drones, 3 m)"
    from gcs.planning.plan import Plan

    if plan:
        p = Plan.model_validate_json(Path(plan).read_text())
        what = f"plan {plan} ({len(p.drones)} drones)"
    else:
        from gcs.planning.field_spec import load_field_spec
        from gcs.planning.plan import PlanParams
        from gcs.planning.planner import plan_field

        field = Path(__file__).resolve().parent.parent / "examples" / "paper_field.json"
        p = plan_field(load_field_spec(field), PlanParams())
        what = f"the planner's plan of examples/paper_field.json ({len(p.drones)} drones)"
    trajs = p.trajectories()
    if rederive:
        trajs = [reference.rederived(tr) for tr in trajs]
        what += ", v and a re-derived from p"
    return trajs, what


def rows(seed: int) -> list[tuple[str, SimConfig, str]]:
    """(label, config, paper value) for every row of the table."""
    dist = DisturbanceConfig.field_conditions(seed=seed)
    base = SimConfig(disturbance=dist)
    ideal = VehicleParams(motor_tau=0.0, max_torque=(1e4, 1e4, 1e4))
    sgn = replace(SMCGains.tuned(), layer_gain1=None, layer_gain2=None, phi1=0.0, phi2=0.0)
    paper_smc = f"{PAPER_SMC_SIM_M:.2f}"
    return [
        ("SMC tuned, mass ff", base, paper_smc),
        ("SMC tuned, no mass ff", replace(base, mass_feedforward=False), paper_smc),
        ("PID tuned, mass ff", replace(base, controller="pid"), f"{PAPER_ADAPTIVE_SIM_M:.2f}*"),
        (
            "SMC tuned-structure, mass ff",
            replace(base, smc_gains=SMCGains.tuned_structure()),
            paper_smc,
        ),
        ("SMC paper gains, mass ff", replace(base, smc_gains=SMCGains.paper()), paper_smc),
        (
            "SMC paper gains, ideal actuator",
            replace(base, smc_gains=SMCGains.paper(), vehicle=ideal),
            paper_smc,
        ),
        ("SMC tuned, sgn (no layer)", replace(base, smc_gains=sgn), paper_smc),
        (
            "PID PX4 defaults, mass ff",
            replace(base, controller="pid", pid_gains=PIDGains.px4_default()),
            "",
        ),
    ]


def _init(trajs: list[Trajectory]) -> None:
    _TRAJECTORIES[:] = trajs


THRUST_WINDOW = (20.0, 40.0)  # s of the leader's thrust kept for the chattering figure


def _run(cfg: SimConfig) -> dict:
    t0 = time.perf_counter()
    res = simulate(_TRAJECTORIES, cfg)
    out = res.summary()
    out["wall_s"] = time.perf_counter() - t0
    sel = (res.t >= THRUST_WINDOW[0]) & (res.t <= THRUST_WINDOW[1])
    out["thrust_window"] = (res.t[sel].tolist(), res.thrust[0, sel].tolist())
    return out


def thrust_figure(table: list, results: list[dict], path: Path) -> None:
    """The leader's thrust command over a lane and a turn: chattering is visible here."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(11, 4.5), constrained_layout=True)
    for (label, _, _), r in zip(table, results, strict=True):
        if label in ("SMC tuned, mass ff", "PID tuned, mass ff", "SMC tuned, sgn (no layer)"):
            t, thrust = r["thrust_window"]
            ax.plot(
                t,
                thrust,
                lw=0.8,
                label=f"{label} (dT/dt RMS {r['thrust_rate_rms_n_per_s']:.0f} N/s)",
            )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("thrust command, leader [N]")
    ax.set_title("Chattering: boundary layer vs sign function (same air, same plan)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _fmt(x: float, diverged: bool, digits: int = 3) -> str:
    return "diverged" if diverged else f"{x:.{digits}f}"


def bench(
    plan: str | None, seed: int, jobs: int, figure: Path | None = None, rederive: bool = False
) -> dict:
    trajs, what = load_trajectories(plan, rederive)
    dv, da = (max(x) for x in zip(*(reference.consistency(tr) for tr in trajs), strict=True))
    table = rows(seed)
    t0 = time.perf_counter()
    if jobs > 1:
        with Pool(jobs, initializer=_init, initargs=(trajs,)) as pool:
            results = pool.map(_run, [cfg for _, cfg, _ in table])
    else:
        _init(trajs)
        results = [_run(cfg) for _, cfg, _ in table]
    wall = time.perf_counter() - t0

    mission = max(tr.t[-1] for tr in trajs) - min(tr.t[0] for tr in trajs)
    print(f"Tracking benchmark — {what}, {mission:.0f} s mission, seed {seed}")
    print(
        f"reference self-consistency (99th pct): |v − dp/dt| {dv:.3f} m/s, "
        f"|a − dv/dt| {da:.2f} m/s²" + ("  ← inconsistent: try --rederive" if dv > 0.02 else "")
    )
    print(
        "air: wind (3.0, 1.5) m/s, 1−cos gusts ≤ 3 m/s, turbulence σ (1, 1, 0.5) m/s, "
        "torque σ 2 N·m, J error (+15, −10, +20) %"
    )
    print(
        f"mass: {VehicleParams().full_mass:.0f} kg full, −{results[0]['mass_drop_fraction']:.0%} "
        "by the end (spray)"
    )
    head = (
        f"{'controller':34s} {'max err':>9s} {'RMS err':>9s} {'max path':>9s} "
        f"{'dT/dt RMS':>10s} {'paper':>7s} {'wall':>6s}"
    )
    print(head)
    print(f"{'':34s} {'[m]':>9s} {'[m]':>9s} {'[m]':>9s} {'[N/s]':>10s} {'[m]':>7s} {'[s]':>6s}")
    print("-" * len(head))
    for (label, _, paper), r in zip(table, results, strict=True):
        dv = bool(r["diverged"])
        print(
            f"{label:34s} {_fmt(r['max_tracking_error_m'], dv):>9s} "
            f"{_fmt(r['rms_tracking_error_m'], dv):>9s} {_fmt(r['max_path_deviation_m'], dv):>9s} "
            f"{_fmt(r['thrust_rate_rms_n_per_s'], dv, 1):>10s} {paper:>7s} {r['wall_s']:6.1f}"
        )
    print("-" * len(head))
    print("* the paper's figure for adaptive control (IA-ADAT), its baseline; the PID is ours.")
    smc, pid = results[0], results[2]
    ok = smc["max_tracking_error_m"] <= GOAL_M and not smc["diverged"]
    print(
        f"goal SMC max error ≤ {GOAL_M} m: {'met' if ok else 'NOT met'}; "
        f"SMC/PID max-error ratio {smc['max_tracking_error_m'] / pid['max_tracking_error_m']:.2f}"
        f"; {len(table)} runs in {wall:.0f} s wall ({jobs} jobs)"
    )
    if figure is not None:
        thrust_figure(table, results, figure)
        print(f"thrust figure: {figure}")
    keys = [
        "max_tracking_error_m",
        "rms_tracking_error_m",
        "max_path_deviation_m",
        "thrust_rate_rms_n_per_s",
        "diverged",
        "wall_s",
    ]
    return {
        "bench": "tracking",
        "reference": what,
        "seed": seed,
        "mission_s": round(float(mission), 1),
        "reference_consistency_p99": {"v_m_s": round(dv, 4), "a_m_s2": round(da, 3)},
        "paper": {"smc_sim_max_m": PAPER_SMC_SIM_M, "adaptive_sim_max_m": PAPER_ADAPTIVE_SIM_M},
        "goal_smc_max_m": GOAL_M,
        "goal_met": bool(ok),
        "rows": {
            label: {k: (round(r[k], 5) if isinstance(r[k], float) else r[k]) for k in keys}
            for (label, _, _), r in zip(table, results, strict=True)
        },
    }


# -- gain searches behind the presets (slow; not part of the table) --------------------------


def _tune_case(args: tuple[str, object]) -> tuple[object, float, float, float]:
    kind, gains = args
    u_turns = reference.formation(reference.u_turn(lane=25), 5)
    big = [reference.step(jump=(2, 0, 0), duration=8)]
    small = [reference.step(jump=(0.05, 0, 0), duration=5)]
    key = "smc_gains" if kind == "smc" else "pid_gains"
    base = SimConfig(controller=kind, **{key: gains})  # type: ignore[arg-type]
    field = simulate(u_turns, replace(base, disturbance=DisturbanceConfig.field_conditions(1)))
    calm = simulate(u_turns, base)
    settle = max(
        simulate(big, replace(base, stats_from=6.0)).summary()["max_tracking_error_m"] / 0.02,
        simulate(small, replace(base, stats_from=3.5)).summary()["max_tracking_error_m"] / 0.01,
    )
    return gains, field.max_tracking_error.max(), calm.max_tracking_error.max(), settle


def tune(jobs: int) -> None:
    """Grid searches with one objective for both: max error over the U-turn in calm air and in
    field conditions, among candidates that settle a 2 m step (< 2 cm) and a 5 cm step
    (< 1 cm)."""
    smc = [
        replace(SMCGains.tuned(), c1=l1 / 2, k1=l1 / 2, k2=k2, k4=k4, ki1=ki, filter_omega=wf)
        for l1, k2, ki, k4, wf in itertools.product([4, 5, 6], [2, 4, 6], [4, 8], [8, 16], [40, 60])
    ]
    pid = [
        replace(
            PIDGains.tuned(),
            pos_p=(pp,) * 3,
            vel_p=(vp,) * 3,
            vel_i=(vi,) * 3,
            att_p=(ap, ap, ap / 2),
            rate_p=(rp, rp, rp / 2),
            rate_i=(rp / 4, rp / 4, rp / 8),
        )
        for pp, vp, vi, ap, rp in itertools.product(
            [2, 3, 4], [7, 10, 14], [3, 6], [8, 12], [30, 45]
        )
    ]
    cases = [("smc", g) for g in smc] + [("pid", g) for g in pid]
    with Pool(jobs) as pool:
        out = pool.map(_tune_case, cases)
    for kind in ("smc", "pid"):
        got = [
            (max(f, c), f, c, g)
            for (k, _), (g, f, c, s) in zip(cases, out, strict=True)
            if k == kind and s < 1.0
        ]
        got.sort(key=lambda x: x[0])
        print(f"{kind}: {len(got)} of {sum(k == kind for k, _ in cases)} candidates settle")
        for obj, f, c, g in got[:5]:
            print(f"  max {obj:.4f} (field {f:.4f}, calm {c:.4f})  {g}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--plan",
        help="plan JSON written by `gcs plan`, or 'builtin' for the hand-made reference "
        "(default: plan examples/paper_field.json now)",
    )
    ap.add_argument("--seed", type=int, default=7, help="disturbance seed")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("--tune", action="store_true", help="re-run the gain searches instead")
    ap.add_argument(
        "--rederive",
        action="store_true",
        help="re-derive the plan's velocity and acceleration from its positions",
    )
    ap.add_argument(
        "--figure",
        default="out/bench/tracking_thrust.png",
        help="where to write the thrust-command figure ('' for none)",
    )
    args = ap.parse_args(argv)
    if args.tune:
        tune(args.jobs)
        return 0
    figure = Path(args.figure) if args.figure else None
    result = bench(args.plan, args.seed, args.jobs, figure, args.rederive)
    print("RESULT " + json.dumps(result, ensure_ascii=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
