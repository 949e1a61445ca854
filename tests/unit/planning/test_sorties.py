"""Sorties within tank and battery (gcs.planning.sorties): every sortie within the usable
tank and battery, the next one resuming exactly at the break, the refill stops in the
operation time, and a tank too small to fly at all named."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from shapely.geometry import box

from gcs.planning.errors import PlanningError
from gcs.planning.field import Field
from gcs.planning.plan import PlanParams
from gcs.planning.planner import plan_field
from gcs.planning.sorties import flow_along, litres_along, plan_sorties

FIELD = Field(boundary=box(0, 0, 80, 45), origin=(8.5, 47.4))


def test_no_limits_no_sorties() -> None:
    plan = plan_field(FIELD, PlanParams(drones=3))
    assert all(d.sortie_breaks == [] for d in plan.drones) and plan.metrics.refill_stops == 0


def test_every_sortie_fits_the_tank_and_the_next_resumes_at_the_break() -> None:
    base = PlanParams(drones=3, application_rate_l_ha=25.0)
    params = base.model_copy(update={"tank_capacity_l": 1.5, "tank_reserve_l": 0.2})
    plan, free = plan_field(FIELD, params), plan_field(FIELD, base)
    assert plan.metrics.refill_stops >= 3
    for d in plan.drones:
        tr = d.trajectory()
        speed = np.linalg.norm(tr.velocity[:, :2], axis=1)
        q = flow_along(speed, tr.spray, params)
        litres = np.concatenate([[0.0], np.cumsum(q[1:] * np.diff(tr.t) / 60.0)])
        edges = [tr.t[0], *d.sortie_breaks, tr.t[-1]]
        assert d.sortie_breaks == sorted(d.sortie_breaks)
        for a, b in itertools.pairwise(edges):
            used = np.interp(b, tr.t, litres) - np.interp(a, tr.t, litres)
            assert used <= 1.3 + 1e-6  # tank − reserve
        # the whole share is flown: the sorties tile it (the trajectory itself is unchanged)
        assert d.samples.t == free.drones[d.index].samples.t
    added = plan.metrics.predicted_operation_time_s - free.metrics.predicted_operation_time_s
    assert added >= params.refill_s  # at least one refill of the slowest drone


def test_the_battery_limits_a_sortie_with_the_way_home_kept() -> None:
    params = PlanParams(drones=2, battery_capacity_wh=250.0, battery_reserve_pct=30.0)
    plan = plan_field(FIELD, params)
    assert plan.metrics.refill_stops >= 2
    tr = plan.drones[0].trajectory()
    s = plan_sorties(
        tr.t, tr.position[:, :2], np.linalg.norm(tr.velocity[:, :2], axis=1), tr.spray, params
    )
    assert s.breaks == plan.drones[0].sortie_breaks
    assert all(e <= 250.0 * 0.7 + 1e-6 for e in s.energy_wh)  # out, spray and home
    assert len(s.energy_wh) == len(s.breaks) + 1


def test_a_tank_too_small_to_fly_is_a_planning_error() -> None:
    with pytest.raises(PlanningError, match=r"drone 0: .*tank or battery is too small"):
        plan_field(FIELD, PlanParams(drones=1, battery_capacity_wh=5.0))
    with pytest.raises(PlanningError, match="reserves leave nothing"):
        plan_field(FIELD, PlanParams(drones=1, tank_capacity_l=0.1, tank_reserve_l=0.2))


def test_a_first_sortie_from_the_tank_aboard_and_the_rest_from_a_refill() -> None:
    """``aboard_l`` (what a vehicle has when the mission starts) bounds the first sortie,
    ``refill_l`` every later one; without a plan tank they still split the share."""
    params = PlanParams(drones=2, tank_reserve_l=0.2)  # no tank_capacity_l in the plan
    tr = plan_field(FIELD, params).drones[0].trajectory()
    speed, xy = np.linalg.norm(tr.velocity, axis=1), tr.position[:, :2]
    litres = np.cumsum(litres_along(tr.t, speed, tr.spray, params))
    assert plan_sorties(tr.t, xy, speed, tr.spray, params).breaks == []  # no limit at all
    s = plan_sorties(tr.t, xy, speed, tr.spray, params, aboard_l=0.7, refill_l=1.5)
    assert len(s.liquid_l) == len(s.breaks) + 1 >= 3
    assert s.liquid_l[0] <= 0.5 + 1e-9 and s.liquid_l[0] > 0.5 - 0.05  # aboard − reserve
    assert all(v <= 1.3 + 1e-9 for v in s.liquid_l[1:])  # refill − reserve
    assert sum(s.liquid_l) == pytest.approx(litres[-1], abs=1e-9)  # the whole share
    assert np.interp(s.breaks[0], tr.t, litres) == pytest.approx(s.liquid_l[0], abs=1e-9)
    # one given alone stands for both
    alone = plan_sorties(tr.t, xy, speed, tr.spray, params, aboard_l=1.5)
    assert alone.breaks == plan_sorties(tr.t, xy, speed, tr.spray, params, refill_l=1.5).breaks
