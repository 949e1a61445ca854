"""``gcs sim``: run simulated PX4 vehicles on the PX4 SITL ports until Ctrl-C.

::

    gcs sim --vehicles 5 --home 47.3977,8.5456 [--wind 3,45] [--spacing 5]
            [--base-port 14540] [--speedup 1] [--fault gps_loss:vehicle=2,at=30,duration=10]
            [--report-tank]

Vehicle i (system id i+1) sends to ``127.0.0.1:(base_port+i)`` and listens on
``(local_base_port+i)``, as PX4 SITL does; a GCS connects with ``udpin://127.0.0.1:14540+i``
(MAVSDK) or ``udpin:127.0.0.1:14540+i`` (pymavlink). ``--wind SPEED,FROM`` is m/s and the
direction the wind blows from, degrees clockwise from north. ``--report-tank`` sends the
tank level (NAMED_VALUE_FLOAT "TANK_L"), which PX4 does not: without it a ground station knows
the liquid aboard only from the pump it commanded, as on PX4. ``--processes K`` shards the fleet
over K child processes (for 20–100 vehicles; each child gets consecutive instances).
``--json`` prints one JSON line with the endpoints instead of the table (for scripts, and
:class:`gcs.sim.process.SimProcess`). ``register(subparsers)`` adds the subcommand to ``gcs``.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from typing import Any

from gcs.sim.autopilot import BootTiming
from gcs.sim.faults import FaultKind, FaultSpec
from gcs.sim.fleet import FleetConfig, SimFleet
from gcs.sim.physics import NoiseConfig, WindConfig
from gcs.sim.profiles import PROFILES


def _pair(text: str, what: str) -> tuple[float, float]:
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{what} must be two numbers 'A,B', not {text!r}")
    try:
        return float(parts[0]), float(parts[1])
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{what} must be two numbers 'A,B', not {text!r}"
        ) from None


def _home(text: str) -> tuple[float, float]:
    lat, lon = _pair(text, "--home LAT,LON")
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise argparse.ArgumentTypeError(f"--home {text!r} is not a latitude,longitude")
    return lat, lon


def _wind(text: str) -> tuple[float, float]:
    speed, frm = _pair(text, "--wind SPEED,FROM_DEG")
    if speed < 0:
        raise argparse.ArgumentTypeError("--wind speed must be ≥ 0")
    return speed, frm


def _fault(text: str) -> FaultSpec:
    try:
        return FaultSpec.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--fault {text!r}: {exc}") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--vehicles",
        "--count",
        dest="vehicles",
        type=int,
        default=5,
        help="number of vehicles (default 5)",
    )
    p.add_argument("--home", type=_home, help="LAT,LON of vehicle 0 (default PX4's Zurich home)")
    p.add_argument("--lat", type=float, help="latitude of vehicle 0 (alternative to --home)")
    p.add_argument("--lon", type=float, help="longitude of vehicle 0 (alternative to --home)")
    p.add_argument("--alt", type=float, default=488.0, help="ground altitude AMSL [m]")
    p.add_argument("--spacing", type=float, default=5.0, help="distance between homes [m]")
    p.add_argument(
        "--line-bearing",
        type=float,
        default=90.0,
        help="bearing of the line of homes [deg from north] (default east)",
    )
    p.add_argument("--heading", type=float, default=0.0, help="initial heading [deg from north]")
    p.add_argument("--wind", type=_wind, help="SPEED,FROM_DEG: mean wind [m/s] and its direction")
    p.add_argument("--turbulence", type=float, help="turbulence σ [m/s] (default 0.15 × wind)")
    p.add_argument("--base-port", type=int, default=14540, help="vehicle i sends to base+i")
    p.add_argument(
        "--local-base-port",
        type=int,
        default=14580,
        help="vehicle i listens on this+i (0: ephemeral)",
    )
    p.add_argument("--gcs-host", default="127.0.0.1", help="where the vehicles send")
    p.add_argument("--bind", default="127.0.0.1", help="address the vehicles listen on")
    p.add_argument("--first-instance", type=int, default=0, help="instance number of vehicle 0")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated/wall time (default 1)")
    p.add_argument("--seed", type=int, default=0, help="random seed (noise, turbulence, loss)")
    p.add_argument(
        "--physics",
        choices=["full", "light"],
        default="full",
        help="full 6-DOF model or the light point-mass mode for big fleets",
    )
    p.add_argument(
        "--rate", type=float, default=None, help="physics rate [Hz] (default 250 full, 50 light)"
    )
    p.add_argument(
        "--telemetry",
        choices=["px4", "light"],
        default="px4",
        help="stream rates: PX4's (≈330 msg/s per vehicle) or a light profile",
    )
    p.add_argument(
        "--boot",
        choices=["px4", "fast"],
        default="px4",
        help="boot timing: PX4's (ready to arm ≈5.5 s) or fast (0.2 s)",
    )
    p.add_argument("--no-noise", action="store_true", help="exact estimator and GPS")
    p.add_argument(
        "--profile",
        choices=sorted(PROFILES),
        default="default",
        help="fidelity: default, or px4 (errs as PX4 SITL does: drag, estimator bias)",
    )
    p.add_argument(
        "--report-tank",
        action="store_true",
        help="send the tank level (NAMED_VALUE_FLOAT TANK_L); PX4 sends none, nor by default this",
    )
    p.add_argument(
        "--fault",
        type=_fault,
        action="append",
        default=[],
        help="inject a fault: KIND[:vehicle=N,at=S,duration=S,value=X] (repeatable)",
    )
    p.add_argument("--packet-loss", type=float, help="packet loss %% on every vehicle")
    p.add_argument("--control-port", type=int, help="serve the JSON control interface here")
    p.add_argument("--processes", type=int, default=1, help="shard the fleet over K processes")
    p.add_argument("--duration", type=float, help="stop after this many wall seconds")
    p.add_argument("--json", action="store_true", help="print the endpoints as one JSON line")


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``sim`` to the ``gcs`` command line (``func=`` set)."""
    p = subparsers.add_parser(
        "sim",
        help="run simulated PX4 vehicles on the PX4 SITL ports",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    add_arguments(p)
    p.set_defaults(func=cmd_sim)
    return p


def config_from_args(args: argparse.Namespace) -> FleetConfig:
    """The FleetConfig the arguments describe (ValueError with a readable message if not)."""
    lat, lon = FleetConfig.home_lat, FleetConfig.home_lon
    if args.home is not None:
        lat, lon = args.home
    if args.lat is not None:
        lat = args.lat
    if args.lon is not None:
        lon = args.lon
    faults = list(args.fault)
    if args.packet_loss is not None:
        faults.append(FaultSpec(FaultKind.PACKET_LOSS, value=args.packet_loss))
    wind = WindConfig()
    if args.wind is not None:
        wind = WindConfig(args.wind[0], args.wind[1], args.turbulence)
    elif args.turbulence is not None:
        wind = WindConfig(0.0, 0.0, args.turbulence)
    rate = args.rate if args.rate is not None else (50.0 if args.physics == "light" else 250.0)
    return FleetConfig(
        count=args.vehicles,
        base_port=args.base_port,
        local_base_port=None if args.local_base_port == 0 else args.local_base_port,
        gcs_host=args.gcs_host,
        bind_host=args.bind,
        first_instance=args.first_instance,
        home_lat=lat,
        home_lon=lon,
        home_alt=args.alt,
        spacing=args.spacing,
        line_bearing_deg=args.line_bearing,
        heading_deg=args.heading,
        wind=wind,
        noise=NoiseConfig.none() if args.no_noise else None,
        boot=BootTiming.fast() if args.boot == "fast" else BootTiming(),
        seed=args.seed,
        speedup=args.speedup,
        physics=args.physics,
        physics_rate_hz=rate,
        telemetry=args.telemetry,
        faults=tuple(faults),
        control_port=args.control_port,
        report_tank=args.report_tank,
        profile=args.profile,
    )


def _describe(fleet: SimFleet) -> dict[str, Any]:
    return {
        "endpoints": [
            {
                "instance": ep.instance,
                "sys_id": ep.sys_id,
                "local": list(ep.local),
                "target": list(ep.target),
                "mavsdk_url": ep.mavsdk_url,
                "pymavlink_url": ep.pymavlink_url,
            }
            for ep in fleet.endpoints
        ],
        "control": list(fleet.control_address) if fleet.control_address else None,
        "pid": None,
    }


def _wait(stop: threading.Event, duration: float | None) -> None:
    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, on_signal)
    try:
        stop.wait(duration)
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def cmd_sim(args: argparse.Namespace, stop: threading.Event | None = None) -> int:
    """Run the fleet until Ctrl-C / SIGTERM (or ``--duration``); 0 on a clean stop."""
    if args.vehicles < 1:
        print("gcs sim: --vehicles must be ≥ 1", file=sys.stderr)
        return 2
    if args.processes > 1:
        return _sharded(args)
    try:
        cfg = config_from_args(args)
        fleet = SimFleet(cfg)
        fleet.start()
    except (ValueError, OSError) as exc:
        print(f"gcs sim: {exc}", file=sys.stderr)
        return 2
    stop = stop or threading.Event()
    try:
        info = _describe(fleet)
        if args.json:
            print(json.dumps(info), flush=True)
        else:
            print(
                f"gcs sim: {cfg.count} PX4-like vehicles ({cfg.physics} physics at "
                f"{cfg.physics_rate_hz:g} Hz, {cfg.telemetry} telemetry, speedup "
                f"{cfg.speedup:g}); Ctrl-C stops",
                flush=True,
            )
            for ep in fleet.endpoints:
                lat, lon = cfg.home_of(ep.instance - cfg.first_instance)
                print(
                    f"  vehicle {ep.instance}: sysid {ep.sys_id}  home {lat:.7f},{lon:.7f}  "
                    f"listens {ep.local[0]}:{ep.local[1]}  sends to {ep.target[0]}:{ep.target[1]}"
                    f"  → MAVSDK {ep.mavsdk_url}",
                    flush=True,
                )
            if info["control"]:
                print(f"  control interface: tcp://{info['control'][0]}:{info['control'][1]}")
        _wait(stop, args.duration)
    finally:
        fleet.stop()
    if fleet.error is not None:
        print(f"gcs sim: simulator failed: {fleet.error!r}", file=sys.stderr)
        return 1
    if fleet.overruns:
        print(
            f"gcs sim: fell behind real time {fleet.overruns} times (max "
            f"{fleet.steps_behind_max} steps late): the host is overloaded; consider "
            "--physics light, --telemetry light or --processes",
            file=sys.stderr,
        )
    if not args.json:
        print("gcs sim: stopped", flush=True)
    return 0


def _child_argv(args: argparse.Namespace, first: int, count: int, k: int) -> list[str]:
    argv = [
        sys.executable,
        "-m",
        "gcs.sim",
        "--json",
        "--vehicles",
        str(count),
        "--first-instance",
        str(args.first_instance + first),
    ]
    skip = {
        "vehicles",
        "first_instance",
        "processes",
        "json",
        "func",
        "command",
        "fault",
        "home",
        "wind",
        "control_port",
        "duration",
    }
    for key, val in vars(args).items():
        if key in skip or val is None or val is False:
            continue
        flag = "--" + key.replace("_", "-")
        if key == "bind":
            flag = "--bind"
        argv += [flag] if val is True else [flag, str(val)]
    if args.home is not None:
        argv += ["--home", f"{args.home[0]},{args.home[1]}"]
    if args.wind is not None:
        argv += ["--wind", f"{args.wind[0]},{args.wind[1]}"]
    if args.control_port is not None:
        argv += ["--control-port", str(args.control_port + k)]
    for f in args.fault:
        if f.vehicle is None or first <= f.vehicle < first + count:
            shifted = f if f.vehicle is None else replace(f, vehicle=f.vehicle - first)
            argv += ["--fault", shifted.to_text()]
    return argv


def _sharded(args: argparse.Namespace) -> int:
    k = min(args.processes, args.vehicles)
    sizes = [args.vehicles // k + (1 if j < args.vehicles % k else 0) for j in range(k)]
    procs: list[subprocess.Popen[str]] = []
    first = 0
    try:
        for j, size in enumerate(sizes):
            procs.append(
                subprocess.Popen(
                    _child_argv(args, first, size, j), stdout=subprocess.PIPE, text=True
                )
            )
            first += size
        infos = []
        for pr in procs:
            line = pr.stdout.readline() if pr.stdout else ""
            if not line:
                print("gcs sim: a child simulator failed to start", file=sys.stderr)
                return 1
            infos.append(json.loads(line))
        eps = [e for info in infos for e in info["endpoints"]]
        if args.json:
            print(
                json.dumps({"endpoints": eps, "control": [i["control"] for i in infos]}), flush=True
            )
        else:
            print(f"gcs sim: {args.vehicles} vehicles in {k} processes; Ctrl-C stops", flush=True)
            for e in eps:
                print(f"  vehicle {e['instance']}: sysid {e['sys_id']}  → MAVSDK {e['mavsdk_url']}")
        _wait(threading.Event(), args.duration)
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.send_signal(signal.SIGINT)
        for pr in procs:
            try:
                pr.wait(10)
            except subprocess.TimeoutExpired:
                pr.kill()
                pr.wait()
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="gcs sim", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    return cmd_sim(args)


if __name__ == "__main__":
    sys.exit(main())
