"""bench/px4_paper.py's pure parts (#22): the paper's table and its goal check from made-up
flights, the truth's spans and the refill crew of bench/px4_vs_sim.py, and run_all knowing
the script as a PX4 one; nothing flies."""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.px4 import truth

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _load(name: str) -> Any:
    sys.path.insert(0, str(BENCH))  # px4_paper imports px4_vs_sim from beside it
    spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


paper = _load("px4_paper")
vs = paper.px4_vs_sim
run_all = _load("run_all")

GOAL = paper.GOALS["paper_field"]
PLAN = {"plan_missed": 1.29, "plan_over": 0.64, "plan_spray_time": 255.7, "plan_op_time": 281.0}


def flight(**truth: Any) -> dict[str, Any]:
    """A completed flight's figures: the truth within every goal unless overridden."""
    return {
        "state": "completed",
        "missed_truth": 0.30,
        "over_truth": 0.25,
        "xt_max": 0.11,
        "spray_time_truth": 230.0,
        "op_time_truth": 290.0,
        "missed_est": 0.28,
        "over_est": 0.27,
        "dev_max_est": 0.09,
        "op_time": 288.0,
        "refills": [],
        "holds_resumed": [],
        **PLAN,
        **truth,
    }


def row_of(text: str, label: str) -> str:
    (line,) = [ln for ln in text.splitlines() if ln.startswith(label)]
    return line


def cells(text: str, label: str) -> str:
    """The cells of the row ``label`` starts, one space apart."""
    return " ".join(row_of(text, label)[len(label) :].split())


# -- the goal check ----------------------------------------------------------------------------


def test_a_truth_within_every_bound_meets_the_goal() -> None:
    met = paper.goal_met(paper.truth_row(flight()), GOAL)
    assert met == {"missed": True, "over": True, "dev": True, "spray": True, "op": True,
                   "all": True}  # fmt: skip
    # the bound itself is met (≤)
    assert paper.goal_met(paper.truth_row(flight(xt_max=0.12)), GOAL)["dev"] is True


def test_one_figure_over_its_bound_misses_the_goal() -> None:
    met = paper.goal_met(paper.truth_row(flight(over_truth=0.32)), GOAL)
    assert met["over"] is False and met["missed"] is True and met["all"] is False


def test_a_missing_figure_is_unknown_not_met() -> None:
    met = paper.goal_met(paper.truth_row(flight(spray_time_truth=None)), GOAL)
    assert met["spray"] is None and met["all"] is None
    met = paper.goal_met(paper.truth_row(flight(op_time_truth=float("nan"))), GOAL)
    assert met["op"] is None and met["all"] is None
    # a miss beside an unknown is a miss
    met = paper.goal_met(paper.truth_row(flight(spray_time_truth=None, xt_max=0.2)), GOAL)
    assert met["all"] is False
    # the estimate has no spraying time: never met by it
    assert paper.goal_met(paper.estimate_row(flight()), GOAL)["spray"] is None


# -- the table ---------------------------------------------------------------------------------


def test_the_table_has_every_row_and_says_what_is_met() -> None:
    px4 = flight()
    sim = flight(xt_max=0.15, missed_truth=float("nan"))
    text = paper.table("examples/paper_field.json", "smc", {"px4": px4, "sim": sim}, {})
    head = text.strip().splitlines()[0]
    assert head.startswith("paper_field.json (smc control, pymavlink)") and "completed" in head
    assert cells(text, "paper ") == "0.34 0.31 0.12 (0.21) — 239"
    assert cells(text, "plan prediction") == "1.29 0.64 0.000 256 281"
    assert cells(text, "PX4 ground truth") == "0.30 0.25 0.110 230 290"
    # the service reports no spraying time
    assert cells(text, "PX4 estimate (service)") == "0.28 0.27 0.090 — 288"
    assert cells(text, "gcs.sim ground truth") == "— 0.25 0.150 230 290"  # NaN: missing
    assert cells(text, "goal (paper field)") == "≤ 0.34 ≤ 0.31 ≤ 0.12 ≤ 239 ≤ 300"
    assert cells(text, "met, PX4 truth") == "yes yes yes yes yes all met"
    assert cells(text, "met, gcs.sim truth (indicative)") == "— yes no yes yes not met"


def test_a_platform_not_flown_or_failed_says_why() -> None:
    failed = {"state": "not measured: RuntimeError: no heartbeat"}
    text = paper.table(
        "examples/paper_field.json", "smc", {"sim": failed}, {"px4": "PX4 SITL not found"}
    )
    assert "not flown: PX4 SITL not found" in row_of(text, "PX4 ground truth")
    assert "not flown: PX4 SITL not found" in row_of(text, "met, PX4 truth")
    assert "not measured: RuntimeError: no heartbeat" in row_of(text, "gcs.sim estimate")
    assert cells(text, "plan prediction") == "— — — — —"  # no plan was fetched
    # another field: no goal
    text = paper.table("examples/l_field_hole.json", "smc", {"px4": flight()}, {})
    assert "goal: set for the paper field only" in text and "met," not in text
    assert "not flown: not asked" in row_of(text, "gcs.sim ground truth")


def test_results_carry_the_rows_and_the_goal_check() -> None:
    by = {"smc": {"px4": flight(over_truth=0.5), "sim": flight()}}
    got = paper.results_of("examples/paper_field.json", by)["smc"]
    assert got["goal_met"]["px4"]["all"] is False and got["goal_met"]["sim"]["all"] is True
    assert got["rows"]["plan"]["missed"] == 1.29 and got["flights"] is by["smc"]
    assert paper.results_of("x/many_obstacles.json", by)["smc"]["goal_met"] is None


# -- px4_vs_sim's added parts -------------------------------------------------------------------


def test_spans_run_from_the_first_flagged_sample_to_the_last_over_the_fleet() -> None:
    t = np.arange(0.0, 10.0, 1.0)
    a = np.column_stack([t, t, t, np.where((t > 0) & (t < 9), 2.0, 0.0), (t >= 3) & (t <= 5)])
    b = np.column_stack([t + 1, t, t, np.where(t < 9, 2.0, 0.0), (t >= 6) & (t <= 7)])
    tracks = [a.astype(float), b.astype(float)]
    assert truth.span(tracks, [tr[:, 4] > 0.5 for tr in tracks]) == pytest.approx(8.0 - 3.0)
    airborne = [tr[:, 3] > truth.AIRBORNE_M for tr in tracks]
    assert truth.span(tracks, airborne) == pytest.approx(9.0 - 1.0)
    assert truth.span(tracks, [np.zeros(len(tr), bool) for tr in tracks]) is None


def test_pump_state_follows_its_acknowledged_switches_and_is_off_before_the_first() -> None:
    t = np.array([0.0, 1.0, 1.5, 2.0, 3.5, 9.0])
    on = truth.pump_state(t, [(1.0, True), (2.0, False), (3.0, True)])
    assert on.tolist() == [False, True, True, False, True, True]
    assert not truth.pump_state(t, []).any()


class FakeHttp:
    """The raw client: a resume answers the next of ``answers``."""

    def __init__(self, calls: list[tuple[str, Any]], answers: list[int]) -> None:
        self.calls, self.answers = calls, answers

    def post(self, path: str) -> Any:
        self.calls.append((path, None))
        return type("Response", (), {"status_code": self.answers.pop(0)})()


class FakeGcs:
    """The REST calls the refill crew makes, in order."""

    def __init__(self, answers: list[int]) -> None:
        self.calls: list[tuple[str, Any]] = []
        self.http = FakeHttp(self.calls, answers)

    def post(self, path: str, body: Any = None, status: int = 201) -> Any:
        assert status == 200
        self.calls.append((path, body))
        return {}


class FakeFleet:
    def __init__(self) -> None:
        self.refilled: list[tuple[int, float]] = []

    def refill(self, vehicle: int, tank_l: float) -> None:
        self.refilled.append((vehicle, tank_l))


def mission(phase: str, reason: str = "sortie done: 1 of 2, refill and resume", **bp: Any) -> dict:
    b = {"vehicle": 1, "vehicle_id": "v1", "mission_time": 120.5, "reason": reason, **bp}
    vehicles = [{"index": 0, "phase": "spraying"}, {"index": 1, "phase": phase}]
    return {"id": "m1", "vehicles": vehicles, "left": {"open_breakpoints": [b]}}


def test_the_refill_crew_refills_and_resumes_a_vehicle_home_on_a_tank_break() -> None:
    gcs, fleet = FakeGcs([409, 202]), FakeFleet()
    crew = vs.RefillCrew(gcs, fleet, 10.0)
    crew(mission("returning"))  # not home yet
    assert gcs.calls == [] and fleet.refilled == []
    crew(mission("landed"))  # still disarming: refused, tried again
    crew(mission("landed"))
    crew(mission("landed"))  # resumed once: not again
    assert fleet.refilled == [(1, 10.0), (1, 10.0)]
    assert gcs.calls == [("/vehicles/v1/tank", {"fill_l": 10.0}),
                         ("/api/v1/missions/m1/vehicles/1/resume", None)] * 2  # fmt: skip
    assert crew.done == [(1, 120.5)]


def test_the_refill_crew_leaves_other_breakpoints_alone() -> None:
    gcs = FakeGcs([])
    crew = vs.RefillCrew(gcs, None, 10.0)
    crew(mission("landed", reason="low battery"))
    crew(mission("landed", given_up=True))
    crew({"id": "m1", "vehicles": [], "left": None})
    assert gcs.calls == []


class FakeMissionGcs:
    """A mission that answers ``states`` in turn (the last one for ever), resumes recorded."""

    def __init__(self, states: list[str]) -> None:
        self.states, self.resumed = states, 0

    def get(self, path: str) -> dict[str, Any]:
        state = self.states.pop(0) if len(self.states) > 1 else self.states[0]
        return {"id": "m1", "state": state, "vehicles": [], "left": None}

    def events(self, mission_id: str) -> list[dict[str, str]]:
        return [{"kind": "fault", "text": "guard: 2.57 m from vehicle 3: all hold"}]

    def post(self, path: str, body: Any = None, status: int = 201) -> Any:
        assert path == "/missions/m1/resume" and status == 202
        self.resumed += 1

    def wait_final(self, mission_id: str, timeout: float) -> dict[str, Any]:
        raise TimeoutError("not final")


def test_a_hold_is_resumed_as_told_then_given_up(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(vs.time, "sleep", lambda s: None)
    gcs = FakeMissionGcs(["running", "paused", "running", "completed"])
    final, holds = vs.wait_final(gcs, "m1", 60.0, 1, give_up_held_s=5.0)
    assert final["state"] == "completed" and gcs.resumed == 1
    assert holds == ["guard: 2.57 m from vehicle 3: all hold"]
    # held again with no resume left: given up (a clock that moves 1 s a look)
    clock = iter(range(1000))
    monkeypatch.setattr(vs.time, "monotonic", lambda: float(next(clock)))
    gcs = FakeMissionGcs(["running", "paused", "paused"])
    with pytest.raises(vs.HeldError, match=r"held 5 s, 1 hold\(s\) resumed .*guard: 2.57 m"):
        vs.wait_final(gcs, "m1", 60.0, 1, give_up_held_s=5.0)
    assert gcs.resumed == 1
    # without a give-up: px4_vs_sim's wait, to its timeout
    gcs = FakeMissionGcs(["paused"])
    with pytest.raises(TimeoutError):
        vs.wait_final(gcs, "m1", 60.0, 0)


# -- run_all -----------------------------------------------------------------------------------


def test_run_all_runs_it_only_when_asked_with_a_px4_timeout() -> None:
    assert "px4_paper.py" in run_all.PX4_SCRIPTS and (BENCH / "px4_paper.py").is_file()
    assert run_all.timeout_of("px4_paper.py", 300.0) >= 2 * run_all.PX4_TIMEOUT_S
    assert run_all.timeout_of("px4_vs_sim.py", 300.0) == run_all.PX4_TIMEOUT_S
    assert run_all.timeout_of("plan.py", 300.0) == 300.0


SMALL_FIELD = {
    "name": "small",
    "local": {
        "origin": {"lon": 8.55, "lat": 47.37},
        "exterior": [[0, 5], [60, 5], [60, 35], [0, 35]],
    },
    "obstacles": [{"kind": "tree", "center": [22.0, 19.0], "radius": 1.5, "height": 8}],
}


def test_a_kept_flight_is_measured_again_without_flying(tmp_path: Path) -> None:
    """save_raw → remeasure gives the figures measure gave; --from-raw flies nothing."""
    from gcs.planning.field_spec import field_from_spec
    from gcs.planning.plan import PlanParams
    from gcs.planning.planner import plan_field

    plan = plan_field(field_from_spec(SMALL_FIELD), PlanParams(drones=2, speed=4.0))
    tracks = []
    for d in plan.drones:  # the plan flown perfectly, 1 cm to the left
        tr = d.trajectory()
        left = tr.position + np.array([0.0, 0.01, 0.0])
        tracks.append(np.column_stack([tr.t, left, tr.spray]))
    record = {
        "final": {"state": "completed"},
        "report": {"missed_pct": 1.0, "over_sprayed_pct": 2.0, "operation_time_s": 99.0},
        "events": [],
        "holds_resumed": ["guard: a hold"],
        "refills": [[0, 1]],
    }
    direct = vs.measure(plan, SMALL_FIELD, tracks, record)
    raw = tmp_path / "px4_smc"
    vs.save_raw(raw, tracks, plan, record)
    again = vs.remeasure(raw, SMALL_FIELD)
    assert_same_figures(again, direct)
    assert again["xt_max"] == pytest.approx(0.01, abs=1e-6)
    assert again["missed_est"] == 1.0 and again["holds_resumed"] == ["guard: a hold"]

    args = type("Args", (), {"raw_dir": tmp_path, "from_raw": True})()
    assert_same_figures(vs.fly_logged("px4", "smc", args, SMALL_FIELD), direct)


def assert_same_figures(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key, value in b.items():
        if isinstance(value, float):
            assert a[key] == pytest.approx(value), key
        else:
            assert a[key] == value, key


def test_px4_param_option_parses_and_refuses_naming_what_is_wrong() -> None:
    assert vs.px4_param("SIM_BAT_MIN_PCT=60") == ("SIM_BAT_MIN_PCT", 60.0)
    for bad, why in (("SIM_BAT_MIN_PCT", "NAME=VALUE"), ("x=1", "NAME=VALUE"), ("A=b", "'b'")):
        with pytest.raises(argparse.ArgumentTypeError, match=why):
            vs.px4_param(bad)
    ap = argparse.ArgumentParser()
    vs.add_flight_args(ap)
    args = ap.parse_args(["--px4-param", "MPC_XY_P=1.5", "--px4-param", "SIM_BAT_DRAIN=1800"])
    assert dict(args.px4_param) == {"MPC_XY_P": 1.5, "SIM_BAT_DRAIN": 1800.0}
