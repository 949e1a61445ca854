"""The compiled APF step (gcs.planning.apf_jit) is the numpy step: same positions,
velocities, accelerations and loop sides, step after step, in batches of formations that
enter obstacle zones, crowd each other and brake."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from gcs.planning import apf
from gcs.planning.apf import ApfConfig, Obstacles, new_state, step

L_BARN = Polygon([(12, 10), (20, 10), (20, 13), (15, 13), (15, 20), (12, 20)])  # concave
YARD = Polygon([(24, 12), (30, 12), (30, 19), (24, 19)], [[(26, 14), (28, 14), (28, 17)]])


def _run(jit: bool, seed: int, steps: int = 120) -> list[tuple[np.ndarray, ...]]:
    rng = np.random.default_rng(seed)
    b, n, m = 3, 5, 3
    polygons = (L_BARN, YARD) if seed >= 4 else ()  # a concave building; one with a court
    obs = Obstacles(
        centers=rng.uniform(5, 25, (m, 2)),
        radii=rng.uniform(0.5, 3.0, m),
        polygons=polygons,
        poly_clearance=1.2 if polygons else 0.0,
    )
    # every third run without the loop; every fourth with the paper's ungated repulsion
    cfg = ApfConfig(mu=1.5 if seed % 3 else 0.0, repel_all=seed % 4 == 3)
    # formations heading across the obstacles, some drones nearly on top of each other
    p0 = rng.uniform(-5, 5, (b, n, 2)) + np.array([0.0, 15.0])
    p0[:, 1] = p0[:, 0] + rng.normal(0, 0.3, (b, 2))
    v0 = np.tile([4.0, 0.0], (b, n, 1)) + rng.normal(0, 0.5, (b, n, 2))
    state = new_state(p0, v0, obs.count)
    goal = p0 + np.array([35.0, rng.uniform(-3, 3)])
    heading = rng.uniform(-0.4, 0.4) if seed % 2 else 0.0  # some goals not along x
    gvel = np.tile(rng.uniform(0, 4) * np.array([np.cos(heading), np.sin(heading)]), (b, n, 1))
    # every other run with some drones held to their own speed limit (a blocked drone's)
    limit = None
    if seed % 2 == 0:
        limit = np.where(rng.random((b, n)) < 0.5, rng.uniform(1.5, 3.0, (b, n)), np.inf)
    apf.USE_JIT = jit
    out = []
    try:
        for k in range(steps):
            acc = step(state, goal + gvel * 0.1 * k, gvel, obs, cfg, 0.1, limit)
            out.append((state.p.copy(), state.v.copy(), acc.copy(), state.side.copy()))
    finally:
        apf.USE_JIT = True
    return out


@pytest.mark.parametrize("seed", range(8))
def test_compiled_and_numpy_steps_agree(seed: int) -> None:
    fast, ref = _run(True, seed), _run(False, seed)
    for (p1, v1, a1, s1), (p2, v2, a2, s2) in zip(fast, ref, strict=True):
        np.testing.assert_allclose(p1, p2, atol=1e-9, rtol=0)
        np.testing.assert_allclose(v1, v2, atol=1e-9, rtol=0)
        np.testing.assert_allclose(a1, a2, atol=1e-7, rtol=0)
        np.testing.assert_array_equal(s1, s2)


def test_a_drone_speed_limit_caps_its_command_and_is_reached_within_a_max() -> None:
    """A drone held to 2 m/s (the planner's blocked drone) slows to it from 5 m/s at no more
    than a_max, and holds it while chasing a goal far ahead; its neighbour does not."""
    for jit in (True, False):
        apf.USE_JIT = jit
        try:
            state = new_state(np.array([[0.0, 0.0], [0.0, 5.0]]), np.array([[5.0, 0.0]] * 2), 0)
            none = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
            speeds, accs = [], []
            for _ in range(60):
                goal = state.p + np.array([40.0, 0.0])
                acc = step(state, goal, np.zeros((2, 2)), none, ApfConfig(), 0.1,
                           np.array([2.0, np.inf]))  # fmt: skip
                speeds.append(np.linalg.norm(state.v.reshape(-1, 2), axis=1))
                accs.append(np.linalg.norm(acc.reshape(-1, 2), axis=1))
        finally:
            apf.USE_JIT = True
        speeds, accs = np.array(speeds), np.array(accs)
        assert np.max(accs) <= ApfConfig().a_max * 1.001
        assert speeds[-1, 0] == pytest.approx(2.0, abs=1e-6)
        assert speeds[-1, 1] == pytest.approx(ApfConfig().v_max, abs=1e-6)


def test_the_runs_compared_exercise_the_loop_force() -> None:
    engaged = [any((s != 0).any() for *_, s in _run(False, seed)) for seed in range(8)]
    assert sum(engaged) >= 3, engaged  # loop sides were chosen, held and released


def test_polygon_distances_match_shapely_inside_and_out() -> None:
    from gcs.planning import apf_jit

    obs = Obstacles(centers=np.array([[0.0, 0.0]]), radii=np.array([1.0]),
                    polygons=(L_BARN, YARD), poly_clearance=0.5)  # fmt: skip
    rng = np.random.default_rng(3)
    pts = rng.uniform(8, 32, (1, 400, 2))
    d_ref, n_ref, c_ref = obs.distances(pts)
    d, n, c = apf_jit._distances(
        pts, obs.centers, obs.radii, obs._edges, obs._owner.astype(np.int64), obs._centroids, 0.5
    )
    np.testing.assert_allclose(d, d_ref, atol=1e-12)
    np.testing.assert_allclose(n, n_ref, atol=1e-12)
    np.testing.assert_allclose(c, c_ref, atol=1e-12)
    assert (d_ref < -0.5).any()  # some points inside a building, signed negative


@pytest.mark.parametrize("name", ["paper_field.json", "many_obstacles.json"])
def test_compiled_plans_are_the_numpy_plans(name: str) -> None:
    """The compiled window loop (apf_jit.fly_windows_loop) and step plan sample for sample
    what the numpy loop and step plan (many_obstacles has a building: polygon edges)."""
    from pathlib import Path

    from gcs.planning.field_spec import load_field_spec
    from gcs.planning.plan import PlanParams
    from gcs.planning.planner import plan_field

    field = load_field_spec(Path(__file__).parents[3] / "examples" / name)
    plans = []
    for jit in (True, False):
        apf.USE_JIT = jit
        try:
            plans.append(plan_field(field, PlanParams()))
        finally:
            apf.USE_JIT = True
    fast, ref = plans
    for a, b in zip(fast.drones, ref.drones, strict=True):
        for col in ("t", "x", "y", "vx", "vy", "ax", "ay", "spray"):
            assert getattr(a.samples, col) == getattr(b.samples, col), (name, a.index, col)
    skip = {"planning_time_s"}
    assert fast.metrics.model_dump(exclude=skip) == ref.metrics.model_dump(exclude=skip)


def test_compiled_flight_metrics_are_the_numpy_ones() -> None:
    """Clearance to circles (and a building), the closest pair, curvature and heading change:
    compiled and numpy agree, also on a tie and on drones that stop and turn back."""
    from gcs.planning.field import CircleObstacle, Field, PolygonObstacle
    from gcs.planning.plan_metrics import closest_pair, curvature_metrics, obstacle_clearance

    rng = np.random.default_rng(11)
    pos = rng.uniform(0, 40, (300, 4, 2))
    pos[7, 2], pos[7, 3] = (5.0, 5.0), (5.0, 5.0625)  # two ties at 1/16 m: the first is named
    pos[9, 0], pos[9, 1] = (9.0, 9.0), (9.0, 9.0625)
    vel = rng.normal(0, 2, (300, 4, 2))
    vel[50:60] = 0.0  # hovering: not moving, left out
    vel[:, 1] *= -1.0  # headings across ±π
    acc = rng.normal(0, 1, (300, 4, 2))
    field = Field(
        boundary=Polygon([(0, 0), (40, 0), (40, 40), (0, 40)]),
        obstacles=(
            CircleObstacle((10.0, 10.0), 2.0, 8.0, "tree"),
            PolygonObstacle(L_BARN, 6.0, "building"),
            CircleObstacle((30.0, 25.0), 4.0, 20.0, "tower"),
        ),
    )
    out = []
    for jit in (True, False):
        apf.USE_JIT = jit
        try:
            out.append(
                (
                    obstacle_clearance(field, pos),
                    closest_pair(pos),
                    curvature_metrics(vel, acc, moving=0.5),
                )
            )
        finally:
            apf.USE_JIT = True
    (c1, p1, k1), (c2, p2, k2) = out
    np.testing.assert_allclose(c1, c2, atol=1e-12)
    assert p1[1:] == p2[1:] == (7, 2, 3) and abs(p1[0] - p2[0]) < 1e-12
    np.testing.assert_allclose(k1, k2, rtol=1e-12)


def test_a_stuck_formation_is_named_the_same_either_way() -> None:
    from shapely.geometry import box

    from gcs.planning.errors import PlanningError
    from gcs.planning.field import CircleObstacle, Field
    from gcs.planning.plan import PlanParams
    from gcs.planning.planner import plan_field

    tree = CircleObstacle((75.0, 7.5), 3.0, 8.0, "tree")  # dead on the leader's line
    field = Field(boundary=box(0, 0, 150, 30), obstacles=(tree,), origin=(8.5, 47.4))
    no_loop = PlanParams(apf=PlanParams().apf.model_copy(update={"mu": 0.0}))
    messages = []
    for jit in (True, False):
        apf.USE_JIT = jit
        try:
            with pytest.raises(PlanningError, match="stuck") as e:
                plan_field(field, no_loop)
        finally:
            apf.USE_JIT = True
        messages.append(str(e.value))
    assert messages[0] == messages[1]


def test_the_runs_compared_exercise_the_braking_budget(monkeypatch) -> None:
    """Some steps of the compared runs brake across the goal's travel first (apf._budget's
    branch), so the compiled twin of that branch is held to the numpy one too."""
    braked = []
    real = apf._budget

    def budget(dv, v_old, goal_velocity, lim):
        gn = np.linalg.norm(goal_velocity, axis=-1, keepdims=True)
        u = np.where(gn > apf.MOVING, goal_velocity / np.maximum(gn, 1e-12), 0.0)
        across = dv - (dv * u).sum(-1, keepdims=True) * u
        v_across = v_old - (v_old * u).sum(-1, keepdims=True) * u
        fast = np.linalg.norm(v_across, axis=-1) > apf.BRAKE_ACROSS
        braked.append(int((((across * v_across).sum(-1) < 0) & fast).sum()))
        return real(dv, v_old, goal_velocity, lim)

    monkeypatch.setattr(apf, "_budget", budget)
    for seed in range(8):
        _run(False, seed)
    assert sum(braked) > 50, sum(braked)


def test_the_runs_compared_exercise_several_obstacle_terms_at_once(monkeypatch) -> None:
    """Some velocities of the compared runs exceed two or more obstacle terms' envelopes at
    once (a building's walls and corners), so the nearest-first projection of the compiled
    twin is held to the numpy one where its order matters."""
    several = []
    real = apf._obstacle_brake

    def brake(d, nrm, cfg, dt):
        apply_real = real(d, nrm, cfg, dt)
        allowed = apf.envelope(d - apf.D_STOP, cfg.brake_fraction * cfg.a_max, dt)

        def apply(v):
            toward = -(v[..., None, :] * nrm).sum(axis=-1)
            several.append(int(((toward > allowed).sum(axis=-1) >= 2).sum()))
            return apply_real(v)

        return apply

    monkeypatch.setattr(apf, "_obstacle_brake", brake)
    for seed in range(8):
        _run(False, seed)
    assert sum(several) > 20, sum(several)


def test_the_runs_compared_exercise_the_repulsion_gate(monkeypatch) -> None:
    """Drones of the compared runs sit in a tree's zone both with the tree in their way
    and clear of it, so the compiled gate is held to ``Obstacles.threatened``."""
    seen = {True: 0, False: 0}
    real = Obstacles.threatened

    def threatened(self, p, goal, goal_velocity):
        out = real(self, p, goal, goal_velocity)
        in_zone = self.distances(p)[0] < ApfConfig().rho0
        seen[True] += int((out & in_zone).sum())
        seen[False] += int((~out & in_zone).sum())
        return out

    monkeypatch.setattr(Obstacles, "threatened", threatened)
    for seed in range(8):
        _run(False, seed)
    assert seen[True] > 50 and seen[False] > 50, seen
