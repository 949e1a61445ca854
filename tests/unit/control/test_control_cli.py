"""`gcs simulate`: registers as a subcommand, flies a plan file, writes JSON, CSV and PNG."""

from __future__ import annotations

import argparse
import csv
import json
import typing
from pathlib import Path

import numpy as np
import pytest

from gcs.cli import simulate as cli_simulate
from gcs.control import reference
from gcs.planning import plan as plan_mod
from gcs.planning.trajectory import Trajectory


def _fill(model: type, given: dict, n: int) -> dict:
    """Given fields plus zeros for any other required field (the plan model is evolving)."""
    out = dict(given)
    for name, f in model.model_fields.items():
        if name in out or not f.is_required():
            continue
        if typing.get_origin(f.annotation) is list:
            out[name] = [0.0] * n
        else:
            out[name] = 0 if f.annotation is int else 0.0
    return out


def write_plan(path: Path, trajs: list[Trajectory]) -> None:
    drones = []
    for i, tr in enumerate(trajs):
        cols = {
            "t": tr.t,
            "x": tr.position[:, 0],
            "y": tr.position[:, 1],
            "z": tr.position[:, 2],
            "vx": tr.velocity[:, 0],
            "vy": tr.velocity[:, 1],
            "vz": tr.velocity[:, 2],
            "ax": tr.acceleration[:, 0],
            "ay": tr.acceleration[:, 1],
            "az": tr.acceleration[:, 2],
            "yaw": tr.yaw,
            "spray": tr.spray,
        }
        samples = plan_mod.Samples(
            **_fill(plan_mod.Samples, {k: v.tolist() for k, v in cols.items()}, len(tr.t))
        )
        given = {
            "index": i,
            "role": "leader" if i == 0 else "follower",
            "offset": (0.0, 0.0),
            "samples": samples,
            "spray_segments": [],
        }
        drones.append(plan_mod.DronePlan(**_fill(plan_mod.DronePlan, given, 0)))
    p = plan_mod.Plan(
        origin=plan_mod.Origin(lon=8.0, lat=47.0),
        boundary={},
        params=plan_mod.PlanParams(drones=len(trajs)),
        lanes=[],
        drones=drones,
        metrics=plan_mod.PlanMetrics(**_fill(plan_mod.PlanMetrics, {}, len(trajs))),
    )
    path.write_text(p.model_dump_json())


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="gcs")
    sub = parser.add_subparsers(dest="command", required=True)
    cli_simulate.register(sub)
    return parser.parse_args(argv)


def test_simulate_writes_tracks_csv_and_picture(tmp_path: Path) -> None:
    trajs = reference.formation(reference.u_turn(lane=8.0), 2)
    plan = tmp_path / "plan.json"
    write_plan(plan, trajs)
    out = tmp_path / "out"
    args = parse(
        [
            "simulate",
            str(plan),
            "--wind",
            "3,1.5",
            "--gust",
            "2",
            "--seed",
            "4",
            "--out",
            str(out),
            "--record-hz",
            "10",
        ]
    )
    assert args.func is cli_simulate.run
    assert args.func(args) == 0
    doc = json.loads((out / "flown.json").read_text())
    assert doc["controller"] == "smc" and doc["mass_feedforward"] is True
    assert doc["wind_mean"] == [3.0, 1.5, 0.0]
    assert len(doc["drones"]) == 2
    d0 = doc["drones"][0]
    assert d0["t"][1] - d0["t"][0] == pytest.approx(0.1)
    assert len(d0["x"]) == len(d0["t"]) == len(d0["error_m"])
    assert doc["summary"]["max_tracking_error_m"] < 0.05
    assert d0["ref_x"][-1] == pytest.approx(trajs[0].position[-1, 0], abs=0.55)  # ≤ 1 record
    err = np.hypot(np.array(d0["x"]) - d0["ref_x"], np.array(d0["y"]) - d0["ref_y"])
    assert err.max() <= doc["summary"]["max_tracking_error_m"] + 1e-3
    with (out / "flown.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * len(d0["t"])
    assert {r["drone"] for r in rows} == {"0", "1"}
    png = (out / "paths.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_simulate_pid_without_feed_forward_and_bad_input(tmp_path: Path, capsys) -> None:
    plan = tmp_path / "plan.json"
    write_plan(plan, [reference.line(length=15.0)])
    args = parse(
        [
            "simulate",
            str(plan),
            "--controller",
            "pid",
            "--no-mass-feedforward",
            "--rederive",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert args.func(args) == 0
    doc = json.loads((tmp_path / "o" / "flown.json").read_text())
    assert doc["controller"] == "pid" and doc["mass_feedforward"] is False
    (tmp_path / "bad.json").write_text('{"not": "a plan"}')
    args = parse(["simulate", str(tmp_path / "bad.json"), "--out", str(tmp_path / "x")])
    assert args.func(args) == 2
    assert "gcs simulate" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()  # nothing half-written
    with pytest.raises(SystemExit):
        parse(["simulate", str(plan), "--wind", "north"])
