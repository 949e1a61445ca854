"""`gcs simulate plan.json`: fly a plan closed-loop through the model and write the flown tracks.

Outputs in ``--out`` (default ``./simulate-out``):

- ``flown.json``: per drone, the flown track (t, x, y, z, reference x, y, z, tracking error,
  thrust, mass, tank) at ``--record-hz`` and the run's figures (:meth:`SimResult.summary`);
- ``flown.csv``: the same samples, one row per drone and time;
- ``paths.png``: planned vs flown paths (plan view) and tracking error over time.

:func:`register` adds the subcommand to ``gcs`` (:mod:`gcs.cli`), which dispatches via
``args.func(args)``.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gcs.control import reference
from gcs.control.closed_loop import SimConfig, SimResult, simulate
from gcs.control.disturbances import DisturbanceConfig
from gcs.control.pid import PIDGains
from gcs.control.smc import SMCGains
from gcs.planning.trajectory import Trajectory


def _vector(text: str) -> tuple[float, float, float]:
    parts = [float(x) for x in text.split(",")]
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError("expected E,N or E,N,U in m/s, e.g. 3,1.5")
    return (parts[0], parts[1], parts[2] if len(parts) == 3 else 0.0)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``simulate`` subcommand."""
    p = subparsers.add_parser(
        "simulate",
        help="fly a plan closed-loop through the drone model (SMC or PID)",
        description=__doc__.splitlines()[0],
    )
    p.add_argument("plan", type=Path, help="plan JSON written by `gcs plan`")
    p.add_argument("--controller", choices=["smc", "pid"], default="smc")
    p.add_argument(
        "--gains",
        default="tuned",
        help="SMC: paper | tuned-structure | tuned; PID: px4-default | tuned (default tuned)",
    )
    p.add_argument(
        "--no-mass-feedforward",
        action="store_true",
        help="controller assumes the full take-off mass throughout (shows the effect)",
    )
    p.add_argument(
        "--wind",
        type=_vector,
        default=(0.0, 0.0, 0.0),
        metavar="E,N[,U]",
        help="steady wind [m/s, ENU], e.g. 3,1.5",
    )
    p.add_argument(
        "--gust",
        type=float,
        default=0.0,
        metavar="M/S",
        help="1−cos gust peak [m/s]; also sets turbulence σ = gust/3 (horizontal)",
    )
    p.add_argument("--seed", type=int, default=0, help="disturbance seed")
    p.add_argument(
        "--rederive",
        action="store_true",
        help="re-derive the plan's velocity and acceleration from its positions",
    )
    p.add_argument("--out", type=Path, default=Path("simulate-out"), help="output directory")
    p.add_argument("--record-hz", type=float, default=10.0, help="flown-track sample rate")
    p.set_defaults(func=run)


def _config(args: argparse.Namespace) -> SimConfig:
    dist = DisturbanceConfig(
        wind_mean=tuple(args.wind),
        gust_amplitude=args.gust,
        turbulence_sigma=(args.gust / 3.0, args.gust / 3.0, args.gust / 6.0),
        seed=args.seed,
    )
    cfg = SimConfig(
        controller=args.controller,
        mass_feedforward=not args.no_mass_feedforward,
        disturbance=dist,
        record_every=max(round(50.0 / args.record_hz), 1),
    )
    if args.controller == "smc":
        return replace(cfg, smc_gains=SMCGains.preset(args.gains))
    return replace(cfg, pid_gains=PIDGains.preset(args.gains))


def load_plan_trajectories(path: Path) -> list[Trajectory]:
    """A plan file's trajectories (index 0 = leader)."""
    from gcs.planning.plan import Plan

    return Plan.model_validate_json(path.read_text()).trajectories()


def write_outputs(result: SimResult, trajectories: list[Trajectory], out: Path) -> list[Path]:
    """flown.json, flown.csv, paths.png in ``out``; returns their paths."""
    out.mkdir(parents=True, exist_ok=True)
    n = result.position.shape[0]
    summary = result.summary()
    drones = []
    for i in range(n):
        drones.append(
            {
                "index": i,
                "max_tracking_error_m": float(result.max_tracking_error[i]),
                "rms_tracking_error_m": float(result.rms_tracking_error[i]),
                "max_path_deviation_m": float(result.max_path_deviation[i]),
                "t": np.round(result.t, 3).tolist(),
                "x": np.round(result.position[i, :, 0], 4).tolist(),
                "y": np.round(result.position[i, :, 1], 4).tolist(),
                "z": np.round(result.position[i, :, 2], 4).tolist(),
                "ref_x": np.round(result.reference[i, :, 0], 4).tolist(),
                "ref_y": np.round(result.reference[i, :, 1], 4).tolist(),
                "ref_z": np.round(result.reference[i, :, 2], 4).tolist(),
                "error_m": np.round(result.tracking_error[i], 5).tolist(),
                "thrust_n": np.round(result.thrust[i], 2).tolist(),
                "mass_kg": np.round(result.mass[i], 3).tolist(),
                "tank_l": np.round(result.tank_l[i], 3).tolist(),
                "spray": result.spray[i].tolist(),
            }
        )
    cfg = result.config
    doc = {
        "controller": cfg.controller,
        "mass_feedforward": cfg.mass_feedforward,
        "wind_mean": list(cfg.disturbance.wind_mean),
        "gust_amplitude": cfg.disturbance.gust_amplitude,
        "seed": cfg.disturbance.seed,
        "frame": "ENU metres about the plan origin",
        "summary": summary,
        "drones": drones,
    }
    paths = [out / "flown.json", out / "flown.csv", out / "paths.png"]
    paths[0].write_text(json.dumps(doc))
    with paths[1].open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "drone",
                "t",
                "x",
                "y",
                "z",
                "ref_x",
                "ref_y",
                "ref_z",
                "error_m",
                "thrust_n",
                "mass_kg",
                "tank_l",
                "spray",
            ]
        )
        for i in range(n):
            for j in range(len(result.t)):
                p, r = result.position[i, j], result.reference[i, j]
                w.writerow(
                    [
                        i,
                        f"{result.t[j]:.3f}",
                        f"{p[0]:.4f}",
                        f"{p[1]:.4f}",
                        f"{p[2]:.4f}",
                        f"{r[0]:.4f}",
                        f"{r[1]:.4f}",
                        f"{r[2]:.4f}",
                        f"{result.tracking_error[i, j]:.5f}",
                        f"{result.thrust[i, j]:.2f}",
                        f"{result.mass[i, j]:.3f}",
                        f"{result.tank_l[i, j]:.3f}",
                        int(result.spray[i, j]),
                    ]
                )
    _plot(result, trajectories, paths[2])
    return paths


def _plot(result: SimResult, trajectories: list[Trajectory], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, ax2) = plt.subplots(
        1, 2, figsize=(14, 6), gridspec_kw={"width_ratios": [1.3, 1.0]}, constrained_layout=True
    )
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, tr in enumerate(trajectories):
        c = colors[i % len(colors)]
        ax.plot(
            tr.position[:, 0],
            tr.position[:, 1],
            "-",
            color=c,
            lw=4.0,
            alpha=0.25,
            label="planned" if i == 0 else None,
        )
        ax.plot(
            result.position[i, :, 0],
            result.position[i, :, 1],
            "-",
            color=c,
            lw=0.9,
            label=f"flown #{i}",
        )
        ax2.plot(result.t, result.tracking_error[i] * 100.0, color=c, lw=0.8, label=f"#{i}")
    ax.set_aspect("equal")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    s = result.summary()
    cfg = result.config
    ax.set_title(
        f"{cfg.controller.upper()}{'' if cfg.mass_feedforward else ' (no mass ff)'}: planned vs "
        f"flown — max error {s['max_tracking_error_m']:.3f} m"
    )
    ax.legend(fontsize=7, loc="best")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("tracking error ‖p − p_d‖ [cm]")
    ax2.set_title(f"RMS {s['rms_tracking_error_m'] * 100:.2f} cm")
    ax2.grid(alpha=0.3)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    """Entry point of ``gcs simulate``: returns the process exit code."""
    try:
        trajectories = load_plan_trajectories(args.plan)
        if args.rederive:
            trajectories = [reference.rederived(tr) for tr in trajectories]
        cfg = _config(args)
    except (OSError, ValueError) as exc:
        print(f"gcs simulate: {exc}", file=sys.stderr)
        return 2
    dv = max(reference.consistency(tr)[0] for tr in trajectories)
    if dv > 0.02:
        print(
            f"gcs simulate: warning: the plan's velocities disagree with its positions "
            f"(99th percentile {dv:.3f} m/s); tracking will suffer (see --rederive)",
            file=sys.stderr,
        )
    t0 = time.perf_counter()
    result = simulate(trajectories, cfg)
    wall = time.perf_counter() - t0
    paths = write_outputs(result, trajectories, args.out)
    s = result.summary()
    print(
        f"{len(trajectories)} drones, {result.sim_time:.0f} s simulated in {wall:.1f} s "
        f"({result.sim_time / max(wall, 1e-9):.0f}× real time); max tracking error "
        f"{s['max_tracking_error_m']:.3f} m, RMS {s['rms_tracking_error_m']:.4f} m, "
        f"max path deviation {s['max_path_deviation_m']:.3f} m"
        + (" — DIVERGED" if result.diverged else "")
    )
    for p in paths:
        print(f"wrote {p}")
    return 1 if result.diverged else 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m gcs.cli.simulate`` (``gcs simulate`` without the rest)."""
    parser = argparse.ArgumentParser(prog="gcs")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
