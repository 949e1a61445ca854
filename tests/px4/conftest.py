"""The PX4 suite: the service flying real PX4 SITL autopilots over REST, checked on PX4's truth.

PX4 is found through ``GCS_PX4_SITL`` (a folder laid out like ``shared/px4-sitl``) or at
``shared/px4-sitl`` beside the repository (:func:`gcs.sim.px4_sitl.find_px4_sitl`); where there
is none every test here skips, saying why, so ``make test`` passes on a machine without it.

``px4_gcs(count, backend=..., params=...)`` starts ``count`` PX4 instances in the test's own
run folder (``tmp_path/px4``), PX4's ground truth (``HIL_STATE_QUATERNION``) on its GCS link,
and the real service (uvicorn, SQLite under ``tmp_path``) with ``GCS_VEHICLES`` =
``udpin://0.0.0.0:14540+i`` on that backend, at 1× (PX4's own clock). Teardown stops the
service, keeps PX4's truth in ``tmp_path/truth-<k>.npz`` (:meth:`GroundTruth.save`), then
stops exactly the PIDs ``start.sh`` recorded, also when the test failed.

The checks every mission of the suite makes (:func:`check_flight`), on the truth, not on
what the service was told: no vehicle inside an obstacle's footprint grown by ``touch_m``
below its top; no two vehicles closer than ``min_sep_m`` while either is in the air; every
vehicle down and disarmed at the end; no pump command left unacknowledged.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
import shapely
from pymavlink import mavutil

from gcs.geo import LocalFrame
from gcs.sim.px4_sitl import Px4Sitl, find_px4_sitl
from tests.api.conftest import API, LiveGcs, poll

PX4_ROOT, NO_PX4 = find_px4_sitl()
PAPER_HOME = (33.62, 114.65)  # examples/paper_field.json's origin (lat, lon)
FINAL = ("completed", "incomplete", "aborted", "failed")
# what each control mode strays from the plan on PX4 SITL (max cross-track, ground truth,
# bench/px4_vs_sim.py), and the SIH quadrotor's reach plus a margin: the service refuses a
# plan that passes an obstacle nearer than their sum, and the suite re-plans as it is told
TRACKING_ALLOWANCE_M = {"trajectory": 1.5, "smc": 0.6}
HALF_SPAN_M = 0.5
# SITL's simulated battery empties to 50 % in 60 s of flight (SIM_BAT_DRAIN): a sprayer's
# battery lasts a sortie of a quarter of an hour. SENS_IMU_AUTOCAL 0: on each landing SITL
# commits the accelerometer offset its EKF learned in flight (SIH's IMU has none), so every
# sortie would fly another calibration. (The refused re-arming after a landing, "Resolve
# system health failures first", was PX4 left disarmed in OFFBOARD: the runtime holds first.)
PX4_PARAMS = {"SIM_BAT_DRAIN": 900, "SENS_IMU_AUTOCAL": 0}
# the fault scenarios' field: the issue's 60 m × 30 m with one tree, where the formation once
# never assembled and two vehicles came 0.31 m apart while descending
TREE = {"kind": "tree", "center": [22.0, 19.0], "radius": 1.5, "height": 8}
SMALL_FIELD = {
    "name": "px4-small",
    "local": {
        "origin": {"lon": PAPER_HOME[1], "lat": PAPER_HOME[0]},
        "exterior": [[0, 5], [60, 5], [60, 35], [0, 35]],
    },
    "obstacles": [TREE],
}
SMALL_PARAMS = {"drones": 5, "spray_radius": 2.5, "speed": 4.0}


class Px4Fleet:
    """What :class:`LiveGcs` needs of a fleet, for PX4 instances (ports 14540+i, 1×)."""

    def __init__(self, sitl: Px4Sitl) -> None:
        self.sitl = sitl
        self.config = SimpleNamespace(count=sitl.count, speedup=1.0, home_of=sitl.home_of)
        self.endpoints = [
            SimpleNamespace(mavsdk_url=f"udpin://0.0.0.0:{14540 + i}") for i in range(sitl.count)
        ]
        self.overruns = 0
        self.error: BaseException | None = None

    @property
    def now(self) -> float:
        return time.monotonic()

    @property
    def truth(self) -> Any:
        assert self.sitl.truth is not None
        return self.sitl.truth

    def armed(self) -> list[bool]:
        """Each instance's armed flag from its own heartbeats on the GCS link."""
        return [self.truth.armed.get(i + 1, False) for i in range(self.sitl.count)]

    def tracks(self, frame: LocalFrame) -> list[np.ndarray]:
        """Each vehicle's true track, rows (t, x, y, height above home, NaN)."""
        return [self.truth.track(i + 1, frame) for i in range(self.sitl.count)]


class Px4Gcs(LiveGcs):
    """The service flying PX4 instances; ``fleet`` is a :class:`Px4Fleet`."""

    fleet: Px4Fleet

    def create_mission(
        self, field: dict[str, Any], params: dict[str, Any], mission: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
        """Field, plan and mission over REST as a farm system would (field, plan, mission)."""
        fld = self.post("/fields", field)
        plan = self.post("/plans", {"field_id": fld["id"], "params": params})
        ids = [v["id"] for v in self.get("/vehicles")]
        body = {"plan_id": plan["id"], "vehicle_ids": ids, **(mission or {})}
        r = self.http.post(f"{API}/missions", json=body)
        if r.status_code == 422 and "apf.clearance ≥" in r.text:
            # the plan is too tight for this control mode's tracking: re-plan as told
            need = float(r.json()["detail"].rsplit("≥ ", 1)[1].split(" m")[0])
            apf = {**params.get("apf", {}), "clearance": round(need + 0.01, 2)}
            plan = self.post("/plans", {"field_id": fld["id"], "params": {**params, "apf": apf}})
            body["plan_id"] = plan["id"]
            r = self.http.post(f"{API}/missions", json=body)
        assert r.status_code == 201, r.text
        return fld, plan, r.json()

    def wait_final(self, mission_id: str, timeout: float) -> dict[str, Any]:
        """The mission once in a final state; on a timeout, the error says where it was."""
        try:
            return self.poll(
                lambda: (m := self.get(f"/missions/{mission_id}"))["state"] in FINAL and m,
                timeout,
                f"mission {mission_id} in a final state",
                1.0,
            )
        except TimeoutError as e:
            m = self.get(f"/missions/{mission_id}")
            phases = [v["phase"] for v in m["vehicles"]]
            last = [ev["text"] for ev in self.events(mission_id)[-15:]]
            raise TimeoutError(f"{e}: {m['state']}, {phases}; last events {last}") from None

    def events(self, mission_id: str) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        after = None
        while True:
            page = self.get(
                f"/missions/{mission_id}/events", params={"after": after} if after else {}
            )
            out += page["items"]
            if page["next"] is None:
                return out
            after = page["next"]


@pytest.fixture
def px4_gcs(tmp_path: Path) -> Iterator[Callable[..., Px4Gcs]]:
    if PX4_ROOT is None:
        pytest.skip(NO_PX4)
    made: list[tuple[Px4Sitl, Px4Gcs | None]] = []

    def make(
        count: int = 5,
        backend: str = "pymavlink",
        home: tuple[float, float] = PAPER_HOME,
        params: dict[str, float] | None = None,
    ) -> Px4Gcs:
        assert PX4_ROOT is not None
        given = {**PX4_PARAMS, **(params or {})}
        sitl = Px4Sitl(PX4_ROOT, tmp_path / "px4", count, *home, params=given)
        made.append((sitl, None))
        sitl.start()
        gcs = Px4Gcs(Px4Fleet(sitl), tmp_path, ())
        gcs.settings = gcs.settings.model_copy(update={
            "default_backend": backend,
            "tracking_allowance_m": TRACKING_ALLOWANCE_M,
            "drone_half_span_m": HALF_SPAN_M,
        })  # fmt: skip
        made[-1] = (sitl, gcs)
        gcs.start_server()
        gcs.wait_connected(timeout=60.0)
        return gcs

    yield make
    errors: list[BaseException] = []
    for k, (sitl, gcs) in enumerate(made):
        try:
            if gcs is not None:
                gcs.stop_server()
            if sitl.truth is not None:  # beside the tlogs: what PX4 truly flew, to look at
                sitl.truth.save(tmp_path / f"truth-{k}.npz")
        except Exception as e:  # stop PX4 anyway, then report
            errors.append(e)
        sitl.stop()
    assert not errors, errors


def story(texts: list[str], last: int = 30) -> str:
    """The mission's last events, a line each, for a failed assertion (all of them go to
    stdout, which pytest shows with the failure)."""
    print("\n".join(texts))
    return "\n".join(texts[-last:])


def footprints(field: dict[str, Any]) -> list[tuple[Any, float, str]]:
    """(footprint polygon, top height, name) of each obstacle of a local-metres field body."""
    out = []
    for k, o in enumerate(field.get("obstacles", [])):
        if "center" in o:
            shape = shapely.Point(o["center"]).buffer(o["radius"], quad_segs=32)
        else:
            shape = shapely.Polygon(o["polygon"])
        out.append((shape, float(o.get("height", 10.0)), f"{o.get('kind', 'obstacle')} {k}"))
    return out


def check_flight(
    gcs: Px4Gcs,
    field: dict[str, Any],
    mission: dict[str, Any],
    touch_m: float = HALF_SPAN_M,
    min_sep_m: float = 1.0,
    skip: tuple[int, ...] = (),
    pumps: bool = True,
) -> dict[str, float]:
    """The suite's checks on PX4's truth (module docstring); returns the figures found.
    ``skip``: vehicles whose PX4 was killed or broken on purpose are not asked to be
    disarmed, nor to have their pump's last command acknowledged; their truth, while there
    is one, is still checked against obstacles and the others."""
    origin = field["local"]["origin"]
    frame = LocalFrame(origin["lon"], origin["lat"])
    tracks = gcs.fleet.tracks(frame)
    figures: dict[str, float] = {}
    # never touched: below an obstacle's top, no true position within touch_m of it
    worst = np.inf
    for shape, top, name in footprints(field):
        for i, tr in enumerate(tracks):
            low = tr[(tr[:, 3] > 0.3) & (tr[:, 3] < top + 1.0)]
            if not len(low):
                continue
            d = shapely.distance(shape, shapely.points(low[:, 1:3]))
            k = int(np.argmin(d))
            assert d[k] > touch_m, (
                f"vehicle {i} passed {d[k]:.2f} m from {name} at {low[k, 3]:.1f} m"
            )
            worst = min(worst, float(d[k]))
    figures["min_obstacle_m"] = worst
    # separation: pairwise, on a 20 Hz grid over the time both have a truth, either airborne
    sep = np.inf
    for a in range(len(tracks)):
        for b in range(a + 1, len(tracks)):
            ta, tb = tracks[a], tracks[b]
            grid = np.arange(max(ta[0, 0], tb[0, 0]), min(ta[-1, 0], tb[-1, 0]), 0.05)
            pa = np.column_stack([np.interp(grid, ta[:, 0], ta[:, k]) for k in (1, 2, 3)])
            pb = np.column_stack([np.interp(grid, tb[:, 0], tb[:, k]) for k in (1, 2, 3)])
            air = (pa[:, 2] > 0.3) | (pb[:, 2] > 0.3)
            if air.any():
                d = np.linalg.norm(pa[air] - pb[air], axis=1)
                k = int(np.argmin(d))
                assert d[k] > min_sep_m, f"vehicles {a} and {b} came {d[k]:.2f} m apart"
                sep = min(sep, float(d[k]))
    figures["min_separation_m"] = sep
    # everybody down and disarmed (the autopilots' own heartbeats)
    poll(
        lambda: not any(a for i, a in enumerate(gcs.fleet.armed()) if i not in skip),
        90,
        "every PX4 disarmed",
    )
    if not pumps:
        return figures
    # every pump command acknowledged
    report = gcs.get(f"/missions/{mission['id']}/report")
    for i, p in enumerate(report["pump"]):
        if i not in skip:
            assert p["commands"] == p["accepted"], f"vehicle {i}: pump commands {p}"
    figures["pump_commands"] = float(sum(p["commands"] for p in report["pump"]))
    return figures


def tlog_sources(path: Path) -> dict[int, int]:
    """Messages per source system id in a tlog."""
    log = mavutil.mavlink_connection(str(path))
    src: dict[int, int] = {}
    while (m := log.recv_match()) is not None:
        src[m.get_srcSystem()] = src.get(m.get_srcSystem(), 0) + 1
    return src
