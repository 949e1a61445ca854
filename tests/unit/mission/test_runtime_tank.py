"""The runtime with vehicles that report no tank level (PX4), on the in-memory fake links: the
estimate from the mission's fill and the pump commanded, a share the tank aboard cannot spray
split into sorties before take-off, the wait for the refill, and ``finish`` leaving the rest
in ``left``."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest
from shapely.geometry import box

from gcs.mission import MissionConfig, MissionRuntime
from gcs.mission.preflight import PreflightError
from gcs.mission.runtime import wait_for
from gcs.mission.state import Phase
from gcs.planning import sorties
from gcs.planning.field import Field
from gcs.planning.plan import PlanParams
from gcs.planning.planner import plan_field
from tests.unit.mission.test_runtime_fake import ORIGIN, FakeLink

FILL = 0.8  # litres: enough for the preflight (0.5), far less than a share needs


def _silent_tank(sys_id: int, east: float) -> FakeLink:
    """A fake that, like PX4, reports no tank level."""
    link = FakeLink(sys_id, east)
    link.tracker.update(tank_l=math.nan)
    return link


def _cfg(**kw: object) -> MissionConfig:
    return MissionConfig(
        time_scale=10.0, takeoff_stagger_s=0.0, transit_speed=20.0, rate_hz=50,
        preflight_timeout_s=1.0, **kw,  # type: ignore[arg-type]
    )  # fmt: skip


def _plan():
    return plan_field(
        Field(boundary=box(0, 0, 40, 30), origin=ORIGIN), PlanParams(drones=2, spray_radius=2.5)
    )


def _need(plan, i: int) -> float:
    tr = plan.drones[i].trajectory()
    speed = np.linalg.norm(tr.velocity, axis=1)
    return float(sorties.litres_along(tr.t, speed, tr.spray, plan.params).sum())


def test_without_a_fill_or_capacity_the_preflight_names_the_unknown_tank() -> None:
    rt = MissionRuntime(_plan(), [_silent_tank(1, 0.0), _silent_tank(2, 5.0)], _cfg())
    with pytest.raises(PreflightError, match=r"tank level unknown.*no fill was given"):
        asyncio.run(rt.run())
    assert all(link.calls.count("arm") == 0 for link in rt.links)


def test_the_plans_capacity_is_the_default_fill() -> None:
    field = Field(boundary=box(0, 0, 40, 30), origin=ORIGIN)
    plan = plan_field(field, PlanParams(drones=2, spray_radius=2.5, tank_capacity_l=5.0))
    links = [_silent_tank(1, 0.0), _silent_tank(2, 5.0)]
    rt = MissionRuntime(plan, links, _cfg())
    out = asyncio.run(asyncio.wait_for(rt.run(), 60))
    assert out["phases"] == ["landed", "landed"]
    for i, link in enumerate(links):
        s = link.state()
        # what it sprayed came off the estimate: 5 L less the planned liquid, within a tick
        assert s.tank_source == "estimated"
        assert s.tank_l == pytest.approx(5.0 - _need(plan, i), abs=0.08), i
    assert not any(e["split_for_tank"] for e in out["sorties"])
    assert any("taken as full, the plan's 5 L" in t for _, _, t in rt.events)


def test_a_share_the_tank_cannot_spray_is_split_before_take_off_and_waits_for_refills() -> None:
    plan = _plan()
    needs = [_need(plan, i) for i in (0, 1)]
    assert min(needs) > 1.5 * (FILL - plan.params.tank_reserve_l)  # the case: tanks too small
    links = [_silent_tank(1, 0.0), _silent_tank(2, 5.0)]
    rt = MissionRuntime(plan, links, _cfg(tank_fill_l=FILL))
    seen: dict[str, object] = {}

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: len(rt.tank_plan) == 2, 10, "the liquid planned")
        seen["plan"] = dict(rt.tank_plan)
        refused = False
        resumes = 0
        while not task.done():
            await asyncio.sleep(0.05)
            for i in (0, 1):
                bp = rt.open_breakpoint.get(i)
                if bp is None or rt.runs[i].phase != Phase.LANDED:
                    continue
                await asyncio.sleep(0.3)
                assert not task.done(), "a dry field must wait for its refill"
                s = links[i].state()
                # home with the reserve: the estimate integrated the pump commanded
                assert s.tank_source == "estimated"
                assert s.tank_l == pytest.approx(plan.params.tank_reserve_l, abs=0.08)
                if not refused:  # not refilled yet: the preflight says what to do
                    with pytest.raises(PreflightError, match=r"estimated.*refill"):
                        await rt.resume_from_breakpoint(i)
                    refused = True
                links[i].fill_tank(FILL)  # refilled on the ground
                await rt.resume_from_breakpoint(i)
                resumes += 1
        seen["resumes"] = resumes
        return await task

    out = asyncio.run(asyncio.wait_for(go(), 120))
    assert out["phases"] == ["landed", "landed"] and out["left"] == []
    tank_plan = seen["plan"]
    assert isinstance(tank_plan, dict)
    for i in (0, 1):
        e = tank_plan[i]
        assert e["split_for_tank"] and e["aboard_l"] == FILL and e["tank_source"] == "estimated"
        assert e["liquid_l"] == pytest.approx(needs[i], abs=1e-3)
        # every sortie but the last sprays what the fill less the reserve holds
        assert e["sorties"] >= math.ceil(needs[i] / (FILL - plan.params.tank_reserve_l))
        planned = [b["mission_time"] for b in e["breaks"]]
        flown = [b.mission_time for b in rt.breakpoints if b.vehicle == i]
        assert len(flown) == len(planned) == e["sorties"] - 1
        for p, f in zip(planned, flown, strict=True):
            assert p - 0.05 <= f < p + 1.0  # within a tick of mission time
    assert seen["resumes"] == sum(e["sorties"] - 1 for e in tank_plan.values())
    splits = [(mono, t) for mono, _, t in rt.events if "split into" in t]
    assert len(splits) == 2 and all("cannot spray" in t for _, t in splits), splits
    first_takeoff = min(t.mono for t in rt.transitions if t.dst == Phase.TAKEOFF)
    assert all(mono < first_takeoff for mono, _ in splits)  # said before anyone flew
    assert any("waiting for its refill" in t for _, _, t in rt.events)


def test_a_dry_estimated_tank_waits_and_finish_leaves_its_share_in_left() -> None:
    plan = _plan()
    links = [_silent_tank(1, 0.0), _silent_tank(2, 5.0)]
    rt = MissionRuntime(plan, links, _cfg(tank_fill_l=[10.0, 10.0]))

    async def go() -> dict:
        task = asyncio.create_task(rt.run())
        await wait_for(lambda: rt.stage == "plan" and rt.tau > 5.0, 10, "spraying")
        links[1].fill_tank(0.01)  # it had less than the operator said: the estimate runs dry
        await wait_for(lambda: rt.runs[1].phase == Phase.LANDED, 10, "home on a dry tank")
        await wait_for(lambda: rt.runs[0].phase == Phase.LANDED, 30, "vehicle 0 done")
        await asyncio.sleep(0.3)
        assert not task.done()  # no hold_for_refill, and still it waits for the refill
        rt.finish()
        return await asyncio.wait_for(task, 5)

    out = asyncio.run(go())
    assert out["phases"] == ["landed", "landed"] and out["open_breakpoints"] == {}
    (left,) = out["left"]
    assert left["vehicle"] == 1 and left["given_up"] and left["reason"].startswith("tank empty")
    assert 5.0 < left["mission_time"] < float(plan.drones[1].samples.t[-1])
