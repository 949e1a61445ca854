"""`gcs demo` (``make demo``): the paper's field flown by five simulated autopilots, end to end.

Starts five :mod:`gcs.sim` vehicles (PX4-like MAVLink on loopback, homes in a line 10 m south
of the field), the mission service (uvicorn, SQLite in ``--out``), then drives everything over
the REST API as a farm-management system and an operator would: create the field, plan it,
create and start the mission; prints the dashboard URL while it flies and, at the end, the
paper's table beside the plan's prediction and what was measured. Ctrl-C aborts the mission
(all vehicles RTL) and stops everything the demo started.
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from gcs.config import Settings, VehicleSpec
from gcs.geo import LocalFrame

ROOT = Path(__file__).resolve().parents[2]
PAPER = {"max_deviation_m": 0.12, "over_sprayed_pct": 0.31, "missed_pct": 0.34, "op_s": 239.0}
TANK_FILL_L = 10.0  # the simulated tank (gcs.control.model.VehicleParams.tank_capacity_l), full


def _free_base(n: int) -> int:
    from gcs.sim.ports import ports_free

    for base in range(24540, 60000, 10):
        if ports_free(base, n):
            return base
    raise RuntimeError("no free UDP ports")


def _fmt(v: Any, unit: str = "", digits: int = 2) -> str:
    return "—" if v is None else f"{v:.{digits}f}{unit}"


def table(plan_metrics: dict[str, Any], report: dict[str, Any]) -> str:
    """The paper's table: paper | plan's prediction | measured on the flown mission."""
    dev = (report.get("deviation") or {}).get("max_m")
    over_m2 = _fmt(report.get("over_sprayed_m2"), " m²", 0)
    rows = [
        ("max trajectory deviation", _fmt(PAPER["max_deviation_m"], " m"), "0 (by construction)",
         _fmt(dev, " m", 3)),
        ("over-sprayed", _fmt(PAPER["over_sprayed_pct"], " %"),
         _fmt(plan_metrics.get("predicted_over_sprayed_pct"), " %"),
         f"{_fmt(report.get('over_sprayed_pct'), ' %')} ({over_m2})"),
        ("missed", _fmt(PAPER["missed_pct"], " %"),
         _fmt(plan_metrics.get("predicted_missed_pct"), " %"),
         f"{_fmt(report.get('missed_pct'), ' %')} ({_fmt(report.get('missed_m2'), ' m²', 0)})"),
        ("operation time", _fmt(PAPER["op_s"], " s", 0),
         _fmt(plan_metrics.get("predicted_operation_time_s"), " s", 0),
         _fmt(report.get("operation_time_s"), " s", 0)),
    ]  # fmt: skip
    w = [max(len(r[k]) for r in [("metric", "paper", "plan", "measured"), *rows]) for k in range(4)]
    head = ("metric", "paper", "plan (predicted)", "measured (flown)")
    w = [max(w[k], len(head[k])) for k in range(4)]
    lines = ["  ".join(h.ljust(w[k]) for k, h in enumerate(head)), "  ".join("-" * x for x in w)]
    lines += ["  ".join(c.ljust(w[k]) for k, c in enumerate(r)) for r in rows]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    import uvicorn

    from gcs.api.app import create_app
    from gcs.sim import BootTiming, FleetConfig, SimFleet

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = json.loads((ROOT / "examples" / "paper_field.json").read_text())
    origin = spec["local"]["origin"]
    home_lon, home_lat = LocalFrame(origin["lon"], origin["lat"]).to_lonlat(5.0, -10.0)
    fleet = SimFleet(
        FleetConfig(
            count=5,
            base_port=_free_base(5),
            local_base_port=None,
            home_lat=float(home_lat),
            home_lon=float(home_lon),
            speedup=args.speedup,
            boot=BootTiming.fast(),
        )
    )
    key = secrets.token_urlsafe(16)
    db = out / "demo.db"
    db.unlink(missing_ok=True)
    settings = Settings(
        _env_file=None,
        host="127.0.0.1",
        port=args.port,
        database_url=f"sqlite:///{db}",
        data_dir=out,
        vehicles=[
            VehicleSpec(url=ep.mavsdk_url, name=f"drone{k + 1}")
            for k, ep in enumerate(fleet.endpoints)
        ],
        time_scale=args.speedup,
        api_keys={key: "operator"},
    )
    server = uvicorn.Server(
        uvicorn.Config(create_app(settings), host="127.0.0.1", port=args.port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, name="gcs-serve", daemon=True)
    mission: str | None = None
    base = f"http://127.0.0.1:{args.port}"
    api = httpx.Client(base_url=f"{base}/api/v1", headers={"X-API-Key": key}, timeout=60)
    try:
        fleet.start()
        thread.start()
        _wait(lambda: server.started, 20, "the service to start")
        _wait(
            lambda: api.get(f"{base}/health").json()["vehicles_connected"] == 5,
            30,
            "five vehicles to connect",
        )
        print(f"service on {base} with 5 simulated vehicles (speed-up {args.speedup:g}×)")
        field = _ok(api.post("/fields", json=spec))
        print(f"field {field['name']!r}: {field['area_m2']:.0f} m², {len(field['obstacles'])} "
              f"obstacles, sprayable {field['sprayable_area_m2']:.0f} m²")  # fmt: skip
        params = {"drones": 5, "refly_gaps": args.refly, "application_rate_l_ha": args.rate}
        plan = _ok(api.post("/plans", json={"field_id": field["id"], "params": params}))
        m = plan["metrics"]
        print(
            f"planned in {m['planning_time_s'] * 1000:.0f} ms: {m['lane_count']} lanes, predicted "
            f"{m['predicted_operation_time_s']:.0f} s, missed {m['predicted_missed_pct']:.2f} %, "
            f"over-sprayed {m['predicted_over_sprayed_pct']:.2f} %"
        )
        ids = [v["id"] for v in _ok(api.get("/vehicles"))]
        # the simulated tanks leave full; like PX4 they report no level, so the service
        # estimates it from the pump it commands, starting from this fill
        body = {"plan_id": plan["id"], "vehicle_ids": ids, "tank_fill_l": TANK_FILL_L}
        mission = _ok(api.post("/missions", json=body))["id"]
        _ok(api.post(f"/missions/{mission}/start"))
        print(f"\nmission {mission} started — dashboard: {base}/   (API key: {key})\n")
        state, last = "preflight", 0.0
        while state not in ("completed", "incomplete", "aborted", "failed"):
            time.sleep(1.0)
            st = _ok(api.get(f"/missions/{mission}"))
            state = st["state"]
            if time.monotonic() - last >= 5.0:
                last = time.monotonic()
                cov = api.get(f"/missions/{mission}/coverage")
                sprayed = ""
                if cov.status_code == 200:
                    c = cov.json()
                    sprayed = f", sprayed {100 * c['sprayed_m2'] / c['sprayable_m2']:.1f} %"
                phases = " ".join(v["phase"] for v in st["vehicles"])
                print(f"  {state}: {phases}{sprayed}", flush=True)
        report = _ok(api.get(f"/missions/{mission}/report"))
        print(f"\nmission {state}; the paper's table:\n")
        print(table(m, report))
        (out / "demo_report.json").write_text(json.dumps(report, indent=2))
        print(f"\nreport → {out / 'demo_report.json'}, tlog → {st['tlog_path']}")
        return 0 if state == "completed" else 1
    except KeyboardInterrupt:
        print("\nCtrl-C: aborting the mission (all vehicles return home) and stopping")
        if mission is not None:
            try:
                api.post(f"/missions/{mission}/abort")
                _wait(lambda: not any(s["armed"] for s in fleet.snapshot()), 60, "landing")
            except (httpx.HTTPError, TimeoutError, KeyboardInterrupt):
                pass
        return 130
    finally:
        server.should_exit = True
        if thread.is_alive():
            thread.join(timeout=15)
        fleet.stop()
        api.close()


def _ok(r: httpx.Response) -> Any:
    if r.status_code >= 400:
        raise SystemExit(f"gcs demo: {r.request.method} {r.request.url.path} → {r.status_code}: "
                         f"{r.text[:300]}")  # fmt: skip
    return r.json()


def _wait(cond: Any, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            if cond():
                return
        except httpx.HTTPError:
            pass
        if time.monotonic() > deadline:
            raise TimeoutError(f"gcs demo: waited {timeout:g} s for {what}")
        time.sleep(0.2)


def register(sub: argparse._SubParsersAction) -> None:
    d = sub.add_parser("demo", help="fly the paper's field with five simulated drones")
    d.add_argument("--out", default="out/demo", help="directory for the demo's files")
    d.add_argument("--port", type=int, default=8000, help="HTTP port of the service")
    d.add_argument("--speedup", type=float, default=3.0, help="simulation speed-up")
    d.add_argument("--plan-only", action="store_true", help="only plan and draw the field")
    d.add_argument(
        "--refly", action="store_true", help="plan gap re-fly legs after the main passes"
    )
    # a job's rate, the pump scaled with ground speed: at full flow the paper's field needs
    # 10.6 l a drone (the formation slows by each obstacle), more than the simulated 10 l tank
    d.add_argument("--rate", type=float, default=25.0, help="application rate [l/ha] (default 25)")
    d.set_defaults(func=lambda a: _plan_only(a) if a.plan_only else run(a))


def _plan_only(args: argparse.Namespace) -> int:
    from gcs.cli.plan import cmd_plan

    ns = argparse.Namespace(
        field=str(ROOT / "examples" / "paper_field.json"),
        out=str(Path(args.out) / "paper_plan.json"),
        svg=str(Path(args.out) / "paper_plan.png"),
        schema=None, drones=None, spray_radius=None, height=None, speed=None, heading=None,
        headland=None, apf=None, fill_gaps=False, refly=args.refly,
    )  # fmt: skip
    return cmd_plan(ns)


if __name__ == "__main__":
    sys.exit(
        run(argparse.Namespace(out="out/demo", port=8000, speedup=3.0, refly=False, rate=25.0))
    )
