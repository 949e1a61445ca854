"""One plan flown on five PX4 SITL autopilots and on five ``gcs.sim`` vehicles, side by side.

The same field, plan parameters and mission body go through the real service (uvicorn, REST,
SQLite) twice per control mode: once with five PX4 v1.16 SITL instances
(:class:`gcs.sim.px4_sitl.Px4Sitl`, 1×, PX4's own clock) and once with five simulated
vehicles (:mod:`gcs.sim` in a child process, ``--sim-speedup`` × real time, fidelity profile
``--sim-profile``, by default ``px4``: :mod:`gcs.sim.profiles`), homes 3 m apart
east of the field's origin on both. For each flight, from the *truth* (PX4: its simulated
state ``HIL_STATE_QUATERNION`` on the GCS link; ``gcs.sim``: its physics' true position), not
from what the vehicles report:

- cross-track p50 / p95 / max [m]: horizontal distance of every pump-on sample to its
  drone's planned path, over all five drones;
- height spread [m]: standard deviation and p95 of |h − spray height| of the pump-on samples,
  h above the vehicle's home;
- missed and over-sprayed [% of the sprayable area]: the truth's tracks with the pump's true
  state (PX4: each acknowledged ``DO_SET_ACTUATOR``'s send time, from the service's tlog;
  ``gcs.sim``: its pump) through :class:`gcs.coverage.live.LiveCoverage` at 0.1 m, the way
  the service measures its own estimate; the service's figures (its report, from the
  vehicles' estimated positions) beside them;
- operation time (take-off to last landing, the service's report) [s].

:func:`fly` also returns, for ``bench/px4_paper.py``, the truth's spraying span (first pump-on
to last pump-on sample over the fleet) and airborne span (first to last sample over 0.3 m above
its home) [s], and the plan's own predictions (missed, over-sprayed, spray phase, operation).

A last column gives ``gcs.sim`` / PX4 for each figure, and whether it is within the issue's
factor of 1.5 (#20: every ``gcs.sim`` figure within 1.5× of PX4's).

Usage::

    python bench/px4_vs_sim.py                         # the paper's field, both modes
    python bench/px4_vs_sim.py --field examples/l_field_hole.json --modes smc
    python bench/px4_vs_sim.py --backend mavsdk --sim-speedup 1
    python bench/px4_vs_sim.py --platforms sim --sim-profile default   # the kind simulator

Needs PX4 SITL (``$GCS_PX4_SITL`` or ``../shared/px4-sitl``): without it, only the
``gcs.sim`` column is flown and the script says so. Takes ≈ 7 min per mode on PX4 (the
paper's field at 1×) plus the simulator's flights. Prints the table and, last,
``RESULT {json}``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from gcs.geo import LocalFrame  # noqa: E402
from gcs.planning.field_spec import field_from_spec  # noqa: E402
from gcs.planning.plan import Plan  # noqa: E402
from gcs.sim import BootTiming, FleetConfig  # noqa: E402
from gcs.sim.ports import find_free_base  # noqa: E402
from gcs.sim.process import RemoteFleet  # noqa: E402
from gcs.sim.profiles import PROFILES  # noqa: E402
from gcs.sim.px4_sitl import Px4Sitl, find_px4_sitl  # noqa: E402
from tests.px4.conftest import (  # noqa: E402
    FINAL,
    HALF_SPAN_M,
    PX4_PARAMS,
    TRACKING_ALLOWANCE_M,
    Px4Fleet,
    Px4Gcs,
)
from tests.px4.truth import PUMP_ON, px4_spray_tracks, truth_figures  # noqa: E402

HOME_SPACING_M = 3.0  # Px4Sitl's default: instance i sits 3 m·i east of the home
FACTOR = 1.5  # the goal: gcs.sim within this factor of PX4
FIGURES = (  # key, label, unit
    ("xt_p50", "cross-track p50", "m"),
    ("xt_p95", "cross-track p95", "m"),
    ("xt_max", "cross-track max", "m"),
    ("h_std", "height σ", "m"),
    ("h_p95", "height |Δh| p95", "m"),
    ("missed_truth", "missed (truth)", "%"),
    ("over_truth", "over-sprayed (truth)", "%"),
    ("missed_est", "missed (service)", "%"),
    ("over_est", "over-sprayed (service)", "%"),
    ("dev_max_est", "max deviation (service)", "m"),
    ("op_time", "operation time", "s"),
)


# -- the truth ---------------------------------------------------------------------------------


class SimTruth:
    """The simulator's true positions and pump, sampled through its control interface, as
    rows (t, x, y, h, pump) per vehicle in the plan's frame (t: the simulator's clock)."""

    def __init__(self, fleet: RemoteFleet, frame: LocalFrame, period_s: float = 0.02) -> None:
        self.fleet, self.frame, self.period_s = fleet, frame, period_s
        n = fleet.config.count
        homes = [fleet.config.home_of(i) for i in range(n)]
        self.home_frames = [LocalFrame(lon, lat) for lat, lon in homes]
        self.rows: list[list[tuple[float, ...]]] = [[] for _ in range(n)]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sim-truth", daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            snaps = self.fleet.snapshot()
            now = self.fleet.now
            for i, s in enumerate(snaps):
                x, y, z = s["enu_true"]
                lon, lat = self.home_frames[i].to_lonlat(x, y)
                px, py = self.frame.to_enu(lon, lat)
                h = z - (s["enu_est"][2] - s["alt_rel"])  # true height above the home
                self.rows[i].append((now, float(px), float(py), float(h), float(s["pump"])))

    def __enter__(self) -> SimTruth:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def tracks(self) -> list[np.ndarray]:
        return [np.asarray(r, dtype=float).reshape(-1, 5) for r in self.rows]


# -- one flight --------------------------------------------------------------------------------


def wait_final(
    gcs: Any,
    mission_id: str,
    timeout: float,
    resumes: int,
    refill: Callable[[dict[str, Any]], None] | None = None,
    give_up_held_s: float | None = None,
) -> tuple[dict, list[str]]:
    """The mission once final; up to ``resumes`` times a paused one is resumed (an operator
    answering the proximity guard's hold), the hold events returned beside it; ``refill``, if
    given, sees the mission once a second while it is not paused (a :class:`RefillCrew`);
    with ``give_up_held_s``, a mission paused that long with no resume left raises
    :class:`HeldError` (it would wait for ``timeout``)."""
    deadline = time.monotonic() + timeout
    holds: list[str] = []
    held_since: float | None = None
    watch = refill is not None or give_up_held_s is not None
    while time.monotonic() < deadline and (len(holds) < resumes or watch):
        m = gcs.get(f"/missions/{mission_id}")
        if m["state"] in FINAL:
            return m, holds
        if m["state"] == "paused" and len(holds) < resumes:
            faults = [e["text"] for e in gcs.events(mission_id) if e["kind"] == "fault"]
            holds.append(faults[-1] if faults else "paused")
            time.sleep(2.0)  # the vehicles brake in Hold
            gcs.post(f"/missions/{mission_id}/resume", status=202)
        elif m["state"] == "paused" and give_up_held_s is not None:
            held_since = time.monotonic() if held_since is None else held_since
            if time.monotonic() - held_since > give_up_held_s:
                faults = [e["text"] for e in gcs.events(mission_id) if e["kind"] == "fault"]
                raise HeldError(
                    f"held {give_up_held_s:g} s, {len(holds)} hold(s) resumed before "
                    f"(--resume-holds {resumes}): {faults[-1] if faults else 'paused'}"
                )
        else:
            held_since = None
            if refill is not None and m["state"] != "paused":
                refill(m)
        time.sleep(1.0)
    return gcs.wait_final(mission_id, max(deadline - time.monotonic(), 1.0)), holds


class HeldError(RuntimeError):
    """The service paused the mission (its proximity guard) and nobody resumes it."""


class RefillCrew:
    """The ground crew of a mission whose tanks cannot spray the field in one sortie: each
    vehicle landed on an open tank breakpoint (a planned sortie break, a dry tank) gets
    ``fill_l`` (``gcs.sim``: its simulated tank too; PX4 has none) said to the service and is
    resumed from its breakpoint; a resume refused (still disarming) is tried again next time,
    up to ``tries`` times a breakpoint. ``done``: (vehicle, mission time of the break) resumed."""

    def __init__(self, gcs: Any, fleet: RemoteFleet | None, fill_l: float, tries: int = 60):
        self.gcs, self.fleet, self.fill_l, self.tries = gcs, fleet, fill_l, tries
        self.done: list[tuple[int, float]] = []
        self._tried: dict[tuple[int, float], int] = {}

    def __call__(self, mission: dict[str, Any]) -> None:
        phases = {v["index"]: v["phase"] for v in mission["vehicles"]}
        for b in (mission.get("left") or {}).get("open_breakpoints", []):
            i, key = int(b["vehicle"]), (int(b["vehicle"]), float(b["mission_time"]))
            tank = str(b["reason"]).startswith(("sortie done", "tank empty"))
            if b.get("given_up") or not tank or phases.get(i) != "landed" or key in self.done:
                continue
            if self._tried.get(key, 0) >= self.tries:
                continue
            self._tried[key] = self._tried.get(key, 0) + 1
            if self.fleet is not None:
                self.fleet.refill(i, tank_l=self.fill_l)
            self.gcs.post(f"/vehicles/{b['vehicle_id']}/tank", {"fill_l": self.fill_l}, 200)
            r = self.gcs.http.post(f"/api/v1/missions/{mission['id']}/vehicles/{i}/resume")
            if r.status_code == 202:
                self.done.append(key)


@contextmanager
def px4_service(
    root: Path,
    work: Path,
    home: tuple[float, float],
    backend: str,
    params: dict[str, float] | None = None,
) -> Iterator[Any]:
    sitl = Px4Sitl(root, work / "px4", 5, *home, params={**PX4_PARAMS, **(params or {})})
    gcs = None
    try:
        sitl.start()
        gcs = Px4Gcs(Px4Fleet(sitl), work, ())
        yield gcs, gcs.fleet
    finally:
        try:
            if gcs is not None:
                gcs.stop_server()
        finally:  # PX4 is stopped also when the service would not stop
            sitl.stop()


@contextmanager
def sim_service(
    work: Path, home: tuple[float, float], speedup: float, profile: str, seed: int
) -> Iterator[Any]:
    cfg = FleetConfig(
        profile=profile,
        seed=seed,
        count=5,
        base_port=find_free_base(5),
        local_base_port=None,
        boot=BootTiming.fast(),
        speedup=speedup,
        home_lat=home[0],
        home_lon=home[1],
        spacing=HOME_SPACING_M,
    )
    fleet = RemoteFleet(cfg).start()
    gcs = None
    try:
        gcs = Px4Gcs(fleet, work, ())  # its REST helpers serve a simulated fleet as well
        yield gcs, fleet
    finally:
        try:
            if gcs is not None:
                gcs.stop_server()
        finally:
            fleet.stop()


def fly(
    platform: str, control: str, args: argparse.Namespace, body: dict[str, Any], work: Path
) -> dict[str, Any]:
    """Fly the field on ``platform`` ("px4" or "sim") in ``control`` mode; its figures."""
    lon0, lat0 = body["local"]["origin"]["lon"], body["local"]["origin"]["lat"]
    frame = LocalFrame(lon0, lat0)
    wall_minus_mono = time.time() - time.monotonic()
    ctx = (
        px4_service(args.px4_root, work, (lat0, lon0), args.backend, dict(args.px4_param))
        if platform == "px4"
        else sim_service(work, (lat0, lon0), args.sim_speedup, args.sim_profile, args.sim_seed)
    )
    with ctx as (gcs, fleet):
        gcs.settings = gcs.settings.model_copy(update={
            "default_backend": args.backend,
            "tracking_allowance_m": TRACKING_ALLOWANCE_M,
            "drone_half_span_m": HALF_SPAN_M,
        })  # fmt: skip
        gcs.start_server()
        gcs.wait_connected(timeout=90.0)
        truth = SimTruth(fleet, frame) if platform == "sim" else None
        params = {"drones": 5, "application_rate_l_ha": args.rate}
        mission_body = {"control": control, "tank_fill_l": args.tank_fill}
        _, plan_out, mission = gcs.create_mission(body, params, mission_body)
        plan = Plan.model_validate_json(gcs.http.get(f"/api/v1/plans/{plan_out['id']}/full").text)
        t0 = time.monotonic()
        crew = None
        if getattr(args, "refill", False):
            crew = RefillCrew(gcs, fleet if platform == "sim" else None, args.tank_fill)
        if truth is not None:
            truth.__enter__()
        given_up: HeldError | None = None
        try:
            gcs.post(f"/missions/{mission['id']}/start", status=202)
            held = getattr(args, "give_up_held", None)
            final, holds = wait_final(
                gcs, mission["id"], args.timeout, args.resume_holds, crew, held
            )
        except HeldError as e:  # given up: nothing measured, the plan's own figures kept
            given_up = e
        finally:
            if truth is not None:
                truth.__exit__()
        if given_up is not None:  # the flight so far kept, to see what held it
            partial = [] if truth is None else truth.tracks()
            save_raw(args.raw_dir / f"{platform}_{control}_held", partial, plan, {
                "events": gcs.events(mission["id"]),
            })  # fmt: skip
            return {"state": f"not measured: {given_up}", **plan_figures(plan)}
        report = gcs.get(f"/missions/{mission['id']}/report")
        events = gcs.events(mission["id"])
        if platform == "px4":
            tlog = Path(final["tlog_path"])
            tracks = px4_spray_tracks(fleet, frame, tlog, wall_minus_mono, t0)
        else:
            assert truth is not None
            tracks = [np.column_stack([t[:, :4], t[:, 4] > PUMP_ON]) for t in truth.tracks()]
    record = {
        "final": final,
        "report": report,
        "events": events,
        "holds_resumed": holds,
        "refills": [] if crew is None else [list(k) for k in crew.done],
    }
    # the flight's data, to re-measure without re-flying (remeasure)
    save_raw(args.raw_dir / f"{platform}_{control}", tracks, plan, record)
    return measure(plan, body, tracks, record)


def measure(
    plan: Plan, body: dict[str, Any], tracks: Sequence[np.ndarray], record: dict[str, Any]
) -> dict[str, Any]:
    """A flown plan's figures: the truth's (tracks) beside the service's (record's report)."""
    report, final = record["report"], record["final"]
    field = field_from_spec(body)
    out: dict[str, Any] = truth_figures(plan, field.sprayable(), list(tracks))
    dev = report.get("spray_deviation") or report.get("deviation") or {}
    out.update(
        state=final["state"],
        missed_est=report.get("missed_pct"),
        over_est=report.get("over_sprayed_pct"),
        dev_max_est=dev.get("max_m"),
        op_time=report.get("operation_time_s"),
        # the setpoint stream's worst late tick [ms]: past COM_OF_LOSS_T, PX4 leaves offboard
        stream_late_max_ms=(report.get("stream") or {}).get("late_max_ms"),
        clearance=plan.params.apf.clearance,
        holds_resumed=record.get("holds_resumed", []),
        refills=record.get("refills", []),
        **plan_figures(plan),
    )
    return out


def remeasure(raw: Path, body: dict[str, Any]) -> dict[str, Any]:
    """The figures of a flight :func:`save_raw` kept in ``raw``, without flying it again."""
    plan = Plan.model_validate_json((raw / "plan.json").read_text())
    record = json.loads((raw / "report.json").read_text())
    with np.load(raw / "tracks.npz") as z:
        tracks = [z[f"arr_{k}"] for k in range(len(z.files))]
    return measure(plan, body, tracks, record)


def save_raw(raw: Path, tracks: Sequence[np.ndarray], plan: Plan, record: dict[str, Any]) -> None:
    """A flight's tracks, plan and service record (report, events) into ``raw``."""
    raw.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(raw / "tracks.npz", *tracks)
    (raw / "report.json").write_text(json.dumps(record))
    (raw / "plan.json").write_text(plan.model_dump_json())


def plan_figures(plan: Plan) -> dict[str, Any]:
    """The plan's own predictions: missed, over-sprayed [%], spray phase, operation [s]."""
    m = plan.metrics
    return {
        "plan_missed": m.predicted_missed_pct,
        "plan_over": m.predicted_over_sprayed_pct,
        "plan_spray_time": m.spray_phase_time_s,
        "plan_op_time": m.predicted_operation_time_s,
    }


# -- the table ---------------------------------------------------------------------------------


def ratio(sim: Any, px4: Any) -> tuple[str, bool | None]:
    if not isinstance(sim, float | int) or not isinstance(px4, float | int) or px4 == 0:
        return "—", None
    r = sim / px4
    return f"{r:.2f}", 1.0 / FACTOR <= r <= FACTOR


def table(results: dict[str, dict[str, dict[str, Any]]]) -> str:
    lines = []
    for control, by in results.items():
        px4, sim = by.get("px4", {}), by.get("sim", {})
        states = [str(x.get("state", "not flown"))[:90] for x in (px4, sim)]
        states = [
            f"{st}, {len(x['holds_resumed'])} hold(s) resumed" if x.get("holds_resumed") else st
            for st, x in zip(states, (px4, sim), strict=True)
        ]
        lines += [
            f"\n{control} control (PX4: {states[0]}; gcs.sim: {states[1]})",
            f"{'figure':<26} {'PX4 SITL':>10} {'gcs.sim':>10} {'sim/PX4':>8}  within 1.5×",
        ]
        for key, label, unit in FIGURES:
            p, s = px4.get(key), sim.get(key)
            r, ok = ratio(s, p)
            fp = f"{p:.2f}" if isinstance(p, float | int) else "—"
            fs = f"{s:.2f}" if isinstance(s, float | int) else "—"
            met = "—" if ok is None else ("yes" if ok else "no")
            lines.append(f"{label + ' [' + unit + ']':<26} {fp:>10} {fs:>10} {r:>8}  {met}")
    return "\n".join(lines)


def px4_param(text: str) -> tuple[str, float]:
    """``NAME=VALUE`` of ``--px4-param``: a PX4 parameter name and its number."""
    name, sep, value = text.partition("=")
    if not sep or not re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", name):
        raise argparse.ArgumentTypeError(f"{text!r}: want NAME=VALUE, a PX4 parameter name")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: {value!r} is not a number") from None


def add_flight_args(ap: argparse.ArgumentParser, raw_dir: str = "px4_vs_sim") -> None:
    """The options :func:`fly` reads (and ``--platforms``), on ``ap``; ``raw_dir``: the default
    folder under the temporary directory the flights' data are kept in."""
    ap.add_argument("--backend", default="pymavlink", choices=["pymavlink", "mavsdk"])
    ap.add_argument("--sim-speedup", type=float, default=2.0)
    ap.add_argument(
        "--sim-profile",
        default="px4",
        choices=sorted(PROFILES),
        help="gcs.sim's fidelity profile (gcs.sim.profiles; px4: errs as PX4 SITL does)",
    )
    ap.add_argument("--sim-seed", type=int, default=0, help="gcs.sim's random seed")
    ap.add_argument(
        "--resume-holds",
        type=int,
        default=0,
        help="resume a mission the service paused (its proximity guard) up to this many times",
    )
    ap.add_argument(
        "--give-up-held",
        type=float,
        default=None,
        help="give a flight up once the service has held it this long [s] with no resume left "
        "(default: wait for --timeout)",
    )
    ap.add_argument("--rate", type=float, default=25.0, help="application rate [l/ha]")
    ap.add_argument("--tank-fill", type=float, default=10.0, help="tank fill per drone [l]")
    ap.add_argument("--timeout", type=float, default=900.0, help="per flight [s]")
    ap.add_argument(
        "--refill",
        action=argparse.BooleanOptionalAction,
        default=False,
        help="refill and resume a vehicle home on a tank break (a field the tanks cannot "
        "spray in one sortie), as a ground crew would",
    )
    ap.add_argument(
        "--px4-param",
        type=px4_param,
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a PX4 parameter set at boot, over the suite's (tests/px4/conftest.py); repeatable",
    )
    ap.add_argument("--platforms", nargs="+", default=["px4", "sim"])
    ap.add_argument("--raw-dir", type=Path, default=Path(tempfile.gettempdir()) / raw_dir)
    ap.add_argument(
        "--from-raw",
        action="store_true",
        help="measure the flights kept in --raw-dir again instead of flying them (the others fly)",
    )


def platforms_to_fly(args: argparse.Namespace) -> tuple[list[str], str | None]:
    """``args.platforms`` without "px4" if PX4 SITL is not found (said, and why returned);
    sets ``args.px4_root``."""
    args.px4_root, why = find_px4_sitl(ROOT)
    platforms = list(args.platforms)
    if args.px4_root is None and "px4" in platforms:
        print(f"PX4 not flown: {why}")
        platforms.remove("px4")
        return platforms, str(why)
    return platforms, None


def late(fig: dict[str, Any]) -> str:
    """The setpoint stream's worst late tick, said beside a flight's outcome."""
    ms = fig.get("stream_late_max_ms")
    return "" if ms is None else f", setpoint stream late up to {ms:.0f} ms"


def fly_logged(
    platform: str, control: str, args: argparse.Namespace, body: dict[str, Any], what: str = ""
) -> dict[str, Any]:
    """:func:`fly` in a fresh temporary directory, its outcome and time printed; a flight that
    raises gives ``{"state": "not measured: …"}`` (the other flights still fly). With
    ``--from-raw``, a flight kept in ``--raw-dir`` is measured again instead of flown."""
    raw = args.raw_dir / f"{platform}_{control}"
    if getattr(args, "from_raw", False) and (raw / "tracks.npz").exists():
        fig = remeasure(raw, body)
        print(
            f"{what}{control} on {platform}: {fig['state']}{late(fig)} (kept in {raw})", flush=True
        )
        return fig
    with tempfile.TemporaryDirectory(prefix=f"px4_vs_sim_{platform}_") as tmp:
        t = time.monotonic()
        try:
            fig = fly(platform, control, args, body, Path(tmp))
        except Exception as e:  # the other flights still fly
            traceback.print_exc()
            fig = {"state": f"not measured: {type(e).__name__}: {e}"}
        took = time.monotonic() - t
        print(
            f"{what}{control} on {platform}: {fig['state']}{late(fig)} ({took:.0f} s)", flush=True
        )
        for why in fig.get("holds_resumed", []):
            print(f"  held, resumed: {why}", flush=True)
    return fig


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--field", default=str(ROOT / "examples" / "paper_field.json"))
    ap.add_argument("--modes", nargs="+", default=["trajectory", "smc"])
    add_flight_args(ap)
    args = ap.parse_args()
    platforms, _ = platforms_to_fly(args)
    body = json.loads(Path(args.field).read_text())
    results: dict[str, dict[str, dict[str, Any]]] = {}
    for control in args.modes:
        for platform in platforms:
            fig = fly_logged(platform, control, args, body)
            results.setdefault(control, {})[platform] = fig
    print(f"\nfield {Path(args.field).name}, backend {args.backend}, gcs.sim at "
          f"{args.sim_speedup:g}× (profile {args.sim_profile}); coverage and cross-track "
          "from the truth")  # fmt: skip
    print(table(results))
    print("RESULT " + json.dumps(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
