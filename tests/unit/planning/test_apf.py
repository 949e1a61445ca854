"""The improved APF on its own: forces, the local-minimum trap and the loop force."""

import numpy as np
import pytest
from shapely.geometry import box

from gcs.planning.apf import (
    HYSTERESIS,
    ApfConfig,
    ApfState,
    Obstacles,
    choose_sides,
    envelope,
    new_state,
    repulsion_magnitude,
    step,
)


def one_obstacle(radius: float = 3.0) -> Obstacles:
    return Obstacles(centers=np.array([[0.0, 0.0]]), radii=np.array([radius]))


def fly(cfg: ApfConfig, start, goal, seconds: float = 60.0, dt: float = 0.05) -> np.ndarray:
    """A single drone toward a fixed goal; returns the positions."""
    obs = one_obstacle()
    state = new_state(np.array([start], float), np.zeros((1, 2)), obs.count)
    g = np.array([goal], float)
    out = []
    for _ in range(int(seconds / dt)):
        step(state, g, np.zeros((1, 2)), obs, cfg, dt)
        out.append(state.p[0, 0].copy())
    return np.array(out)


def test_repulsion_is_zero_at_the_zone_edge_and_grows_toward_the_surface() -> None:
    d = np.array([2.0, 1.0, 0.5, 0.1, 3.0])
    mag = repulsion_magnitude(d, rho=2.0, b=1.0)
    assert mag[0] == pytest.approx(0.0, abs=1e-12)  # zero slope of U at d = ρ0
    assert mag[4] == 0.0  # outside the zone
    assert mag[1] < mag[2] < mag[3]
    # F = (2b/ρ0)(ρ0/d − d/ρ0): at d = 1, ρ0 = 2, b = 1 → 1·(2 − 0.5)
    assert mag[1] == pytest.approx(1.5)


def test_symmetric_obstacle_traps_plain_apf_and_the_loop_force_frees_it() -> None:
    """Obstacle dead on the start–goal line: the classic local minimum."""
    start, goal = (-12.0, 0.0), (12.0, 0.0)
    plain = fly(ApfConfig(use_loop=False, v_max=5.0), start, goal)
    improved = fly(ApfConfig(use_loop=True, v_max=5.0), start, goal)
    # Without the loop force the drone stalls in front of the obstacle, on the axis.
    assert np.linalg.norm(plain[-1] - goal) > 10.0
    assert abs(plain[-1, 1]) < 1e-6 and plain[-1, 0] < -3.0
    assert np.linalg.norm(plain[-1] - plain[-200]) < 1e-3  # it has stopped moving
    # With it the drone goes round and reaches the goal.
    assert np.linalg.norm(improved[-1] - goal) < 0.05
    # Never inside the obstacle (radius 3 m) on the way.
    assert np.min(np.linalg.norm(improved, axis=1)) >= 3.0


def test_loop_side_is_kept_through_the_encounter() -> None:
    """Side chosen once: the path goes round one side only (y keeps one sign)."""
    path = fly(ApfConfig(v_max=5.0), (-12.0, 0.0), (12.0, 0.0))
    ys = path[np.abs(path[:, 0]) < 3.0, 1]
    assert len(ys) > 0
    assert np.all(ys > 0) or np.all(ys < 0)


def test_goal_off_axis_goes_round_on_the_goal_side() -> None:
    path = fly(ApfConfig(v_max=5.0), (-12.0, 0.5), (12.0, 1.0))
    beside = path[np.abs(path[:, 0]) < 1.0]
    assert np.all(beside[:, 1] > 0)


def test_speed_and_acceleration_limits_hold() -> None:
    cfg = ApfConfig(v_max=4.0, a_max=1.5)
    path = fly(cfg, (-12.0, 0.2), (12.0, 0.0), dt=0.05)
    v = np.diff(path, axis=0) / 0.05
    assert np.linalg.norm(v, axis=1).max() <= 4.0 + 1e-6
    a = np.diff(v, axis=0) / 0.05
    # Braking may exceed a_max only to keep out of the obstacle; here it never needs to.
    assert np.linalg.norm(a, axis=1).max() <= 1.5 * 1.05


def test_drones_repel_each_other_below_the_separation_reach() -> None:
    cfg = ApfConfig(separation=1.5, separation_rho=1.5, b_sep=3.0)
    obs = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    # Two drones whose goals coincide: they settle apart, not on top of each other.
    state = new_state(np.array([[-1.0, 0.0], [1.0, 0.0]]), np.zeros((2, 2)), 0)
    goal = np.zeros((2, 2))
    for _ in range(2000):
        step(state, goal, np.zeros((2, 2)), obs, cfg, 0.02)
    assert np.linalg.norm(state.p[0, 0] - state.p[0, 1]) > 1.5


def test_formations_in_one_batch_do_not_see_each_other() -> None:
    """Two formations flown as one batch behave as if flown alone."""
    cfg = ApfConfig(v_max=5.0)
    obs = one_obstacle()
    alone = new_state(np.array([[-12.0, 0.5]]), np.zeros((1, 2)), 1)
    both = new_state(np.array([[[-12.0, 0.5]], [[-12.0, 0.5]]]), np.zeros((2, 1, 2)), 1)
    goal = np.array([[12.0, 0.0]])
    for _ in range(400):
        step(alone, goal, np.zeros((1, 2)), obs, cfg, 0.05)
        step(both, np.stack([goal, goal]), np.zeros((2, 1, 2)), obs, cfg, 0.05)
    assert np.allclose(both.p[0], alone.p[0]) and np.allclose(both.p[1], alone.p[0])


# --- Loop-force side: hysteresis ---------------------------------------------------------------

NO_OBSTACLES = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))


def test_loop_side_survives_the_goal_switching_sides_and_is_released_past_the_margin() -> None:
    """Side chosen on entry is kept even when the goal jumps to the other side of the obstacle.

    Recomputing ``sign(ẑ·[(p − o) × (g − p)])`` every step would flip it the moment the goal
    jumps; the side may only be released once the drone is ``HYSTERESIS·ρ0`` from the surface.
    """
    cfg = ApfConfig(v_max=5.0)
    obs = one_obstacle()
    state = new_state(np.array([[-12.0, 0.5]]), np.array([[5.0, 0.0]]), obs.count)
    goal = np.array([[12.0, 1.0]])  # above the axis: go round over the top
    chosen = 0
    sides, gaps, path = [], [], []
    for _ in range(400):
        step(state, goal, np.zeros((1, 2)), obs, cfg, 0.05)
        s = int(state.side[0, 0, 0])
        if chosen == 0 and s != 0:
            chosen = s
            # The goal jumps below and ahead: from here the cross product has the other sign.
            goal = np.array([[6.0, -6.0]])
            rel, to_goal = state.p[0, 0], goal[0] - state.p[0, 0]
            assert np.sign(rel[0] * to_goal[1] - rel[1] * to_goal[0]) == -chosen
        if chosen:
            sides.append(s)
            gaps.append(np.linalg.norm(state.p[0, 0]) - 3.0)
            path.append(state.p[0, 0].copy())
    assert chosen == -1  # goal above, drone coming from the west: clockwise, i.e. over the top
    sides, gaps = np.array(sides), np.array(gaps)
    released = np.flatnonzero(sides == 0)
    assert len(released) > 0, "the side was never released"
    first = released[0]
    # Constant from entry until release, through the whole encounter.
    assert np.all(sides[:first] == chosen)
    # The hysteresis band was crossed with the side still held...
    assert np.any((gaps[:first] > cfg.rho0) & (gaps[:first] <= HYSTERESIS * cfg.rho0))
    # ...and the release came only beyond it, and lasts while the drone stays out.
    assert gaps[first] > HYSTERESIS * cfg.rho0
    outside = np.flatnonzero(gaps > cfg.rho0)
    assert np.all(sides[outside[outside >= first]] == 0)
    # It went round on the side it chose: over the top, never crossing to the new goal's side.
    path = np.array(path)[:first]
    assert np.all(path[:, 1] > 0) and path[:, 0].max() > 0.0


def _side_state(p, side: int) -> ApfState:
    state = new_state(np.array([p], float), np.zeros((1, 2)), 1)
    state.side[:] = side
    return state


@pytest.mark.parametrize("side", [-1, 1])
def test_choose_sides_keeps_an_engaged_side_whatever_the_goal_does(side: int) -> None:
    cfg = ApfConfig()
    centre = np.zeros((1, 1, 1, 2))
    p = (-4.0, 0.0)
    for goal_y in (5.0, -5.0, 0.0):  # the goal on either side, and dead behind
        for d in (0.5, cfg.rho0 * 0.99, cfg.rho0 * 1.01, HYSTERESIS * cfg.rho0 * 0.99):
            state = _side_state(p, side)
            goal = np.array([[[8.0, goal_y]]])
            choose_sides(state, np.array([[[d]]]), centre, goal, np.zeros((1, 1, 2)), cfg)
            assert state.side[0, 0, 0] == side, (goal_y, d)


def test_choose_sides_releases_beyond_the_margin_and_chooses_afresh_on_re_entry() -> None:
    cfg = ApfConfig()
    centre = np.zeros((1, 1, 1, 2))
    goal = np.array([[[8.0, 5.0]]])  # above: a fresh choice from (−4, 0) gives −1
    zero_v = np.zeros((1, 1, 2))
    state = _side_state((-4.0, 0.0), 1)
    choose_sides(state, np.array([[[HYSTERESIS * cfg.rho0 * 1.01]]]), centre, goal, zero_v, cfg)
    assert state.side[0, 0, 0] == 0
    # Outside the zone nothing is chosen...
    choose_sides(state, np.array([[[cfg.rho0 * 1.01]]]), centre, goal, zero_v, cfg)
    assert state.side[0, 0, 0] == 0
    # ...and on re-entry the side is chosen from the geometry now, not remembered.
    choose_sides(state, np.array([[[cfg.rho0 * 0.5]]]), centre, goal, zero_v, cfg)
    assert state.side[0, 0, 0] == -1


@pytest.mark.parametrize("jit", [False, True])
def test_the_walls_of_one_building_share_the_side(jit: bool) -> None:
    """A drone circling a barn by its west wall keeps that side as the south wall's zone is
    entered: each wall choosing afresh, as it comes into reach, gave opposite tangents at
    the corner and the drone hovered there (a planner "stuck" on a random field)."""
    from gcs.planning import apf

    barn = box(0.0, 25.74, 14.66, 35.74)  # edges: 0 east, 1 north, 2 west, 3 south
    obs = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0), polygons=(barn,),
                    poly_clearance=1.2)  # fmt: skip
    assert obs.term_obstacle.tolist() == [0, 0, 0, 0]
    cfg = ApfConfig()
    goal = np.array([[26.6, 39.1]])  # north-east, beyond the barn
    for west in (-1, 1):
        state = new_state(np.array([[-2.5, 27.0]]), np.zeros((1, 2)), obs.count)
        state.side[0, 0, 2] = west  # engaged by the west wall; the south wall just in reach
        apf.USE_JIT = jit
        try:
            step(state, goal, np.zeros((1, 2)), obs, cfg, 0.1)
        finally:
            apf.USE_JIT = True
        assert state.side[0, 0].tolist() == [0, 0, west, west]
    # on entering both at once, both walls take the side the geometry gives
    state = new_state(np.array([[-2.5, 27.0]]), np.zeros((1, 2)), obs.count)
    choose_sides(state, *obs.distances(state.p)[::2], goal[None], np.zeros((1, 1, 2)), cfg,
                 obs.term_obstacle)  # fmt: skip
    assert state.side[0, 0, 2] == state.side[0, 0, 3] != 0


@pytest.mark.parametrize("jit", [False, True])
def test_a_drone_rejoining_its_line_while_its_slot_speeds_up_does_not_overshoot(jit: bool) -> None:
    """Back from a detour: 2.4 m right of its line, closing at 2.6 m/s, 1.4 m behind its slot,
    which speeds up from 2.5 to 5 m/s. Braking across the lane comes first in the a_max
    budget; with both changes shrunk alike the drone crossed its line by 1.07 m."""
    from gcs.planning import apf

    obs = Obstacles(centers=np.zeros((0, 2)), radii=np.zeros(0))
    state = new_state(np.array([[-1.4, -2.4]]), np.array([[2.5, 2.6]]), 0)
    x, v, dt, ys = 0.0, 2.5, 0.1, []
    apf.USE_JIT = jit
    try:
        for _ in range(150):
            v = min(5.0, v + 1.5 * dt)
            x += v * dt
            acc = step(state, np.array([[x, 0.0]]), np.array([[v, 0.0]]), obs, ApfConfig(), dt)
            assert np.linalg.norm(acc) <= ApfConfig().a_max + 1e-9
            ys.append(state.p[0, 0, 1])
    finally:
        apf.USE_JIT = True
    assert max(ys) < 0.05  # never across its line (into its neighbour's strip)
    # back on its line, and on its slot to one step (the goal's feed-forward leads by v·dt)
    assert abs(ys[-1]) < 0.01 and abs(state.p[0, 0, 0] - x) <= v * dt + 0.01


@pytest.mark.parametrize("jit", [False, True])
def test_a_neighbour_whose_line_clears_the_tree_stays_on_it(jit: bool, monkeypatch) -> None:
    """A drone on its slot, its line 0.5 m outside a tree grown by the clearance (inside the
    repulsion zone), the slot moving at 3 m/s: the tree stands in nobody's way there, so it
    is not repelled and keeps its line. The paper's repulsion on every drone in the zone
    pushed it 0.6 m off, over-spraying one side and leaving a gap on the other. (The braking
    envelope still holds its speed toward the tree: at 4 m/s it bends the pass by 0.26 m.)"""
    from gcs.planning import apf

    monkeypatch.setattr(apf, "USE_JIT", jit)
    obs = one_obstacle(3.0)
    ys = {}
    for repel_all in (False, True):
        cfg = ApfConfig(repel_all=repel_all)
        state = new_state(np.array([[-12.0, 3.5]]), np.array([[3.0, 0.0]]), obs.count)
        path = []
        for k in range(1, 81):
            goal = np.array([[-12.0 + 3.0 * 0.1 * k, 3.5]])
            step(state, goal, np.array([[3.0, 0.0]]), obs, cfg, 0.1)
            path.append(state.p[0, 0].copy())
        ys[repel_all] = np.array(path)[:, 1]
        assert np.linalg.norm(np.array(path), axis=1).min() >= 3.0
    assert np.abs(ys[False] - 3.5).max() < 1e-9
    assert ys[True].max() - 3.5 > 0.5


def test_the_tree_in_the_way_still_repels_and_loops_the_drone_round() -> None:
    """The gate is per drone: on the same step, the drone whose way to its goal crosses the
    tree is repelled and carried round, its neighbour clear of it is not."""
    obs = one_obstacle(3.0)
    p = np.array([[-4.0, 0.5], [-3.0, -3.9]])  # both within ρ0 = 2 of the grown surface
    state = new_state(p, np.zeros((1, 2, 2)), obs.count)
    goal = p + np.array([2.0, 0.0])  # near: the speed asked keeps inside the braking envelope
    threat = obs.threatened(p, goal, np.zeros((2, 2)))
    assert threat[:, 0].tolist() == [True, False]
    step(state, goal, np.zeros((2, 2)), obs, ApfConfig(), 0.1)
    # pulled straight east alone, the drone in the way is pushed off and round: up here
    assert state.v[0, 0, 1] > 0.1, state.v[0, 0]
    assert abs(state.v[0, 1, 1]) < 1e-12  # the neighbour only moves along its line


# --- Loop-force side: followers take the leader's side -----------------------------------------


def _formation_entry(leader_y: float, leader_x: float = -5.0) -> tuple[np.ndarray, np.ndarray]:
    """Leader off the axis, follower 1 dead on it, follower 2 below; goals straight east."""
    p = np.array([[leader_x, leader_y], [-5.5, 0.0], [-5.0, -2.0 * np.sign(leader_y)]])
    goal = p + np.array([17.0, 0.0])
    return p, goal


@pytest.mark.parametrize("leader_x", [-5.0, -9.0])  # leader in the zone already / not yet
def test_ambiguous_follower_takes_the_leaders_side_and_a_clear_one_keeps_its_own(
    leader_x: float,
) -> None:
    """Two formations in one batch, mirror images: each follower follows its own leader.

    Follower 1's goal is dead behind the obstacle (cross product 0): on its own it would go
    counter-clockwise (+1). Follower 2 has a clear side of its own, opposite the leader's.
    """
    cfg = ApfConfig(separation=1.0, separation_rho=0.5, rho0=3.0)
    obs = one_obstacle()
    p_up, g_up = _formation_entry(2.0, leader_x)  # leader above: its side is −1
    p_dn, g_dn = _formation_entry(-2.0, leader_x)  # leader below: its side is +1
    state = new_state(np.stack([p_up, p_dn]), np.zeros((2, 3, 2)), obs.count)
    step(state, np.stack([g_up, g_dn]), np.zeros((2, 3, 2)), obs, cfg, 0.05)
    side = state.side[:, :, 0]
    if leader_x == -5.0:
        assert side[0, 0] == -1 and side[1, 0] == 1  # leaders engaged on their own geometry
    else:
        assert side[0, 0] == 0 and side[1, 0] == 0  # leaders still outside the zone
    assert side[0, 1] == -1 and side[1, 1] == 1  # the ambiguous follower: its leader's side
    assert side[0, 2] == 1 and side[1, 2] == -1  # the clear follower: its own side


def test_ambiguous_follower_joins_the_side_the_leader_already_holds() -> None:
    """The leader engaged earlier with a side its current geometry would not give."""
    cfg = ApfConfig(separation=1.0, separation_rho=0.5, rho0=3.0)
    obs = one_obstacle()
    p, goal = _formation_entry(2.0)  # the leader's own geometry now says −1
    state = new_state(p, np.zeros((3, 2)), obs.count)
    state.side[0, 0, 0] = 1  # but it entered earlier and holds +1
    step(state, goal, np.zeros((3, 2)), obs, cfg, 0.05)
    assert state.side[0, 0, 0] == 1
    assert state.side[0, 1, 0] == state.side[0, 0, 0]
    assert state.side[0, 2, 0] == 1  # the clear follower keeps its own (+1 here too)


def test_formation_dead_behind_an_obstacle_goes_round_one_side() -> None:
    """Three slots east of one obstacle; leader slightly off the axis, follower on it."""
    cfg = ApfConfig(v_max=4.0, separation=1.0, separation_rho=0.5)
    obs = one_obstacle()
    start = np.array([[-12.0, 0.4], [-14.0, 0.0], [-16.0, 0.0]])
    goal = start + np.array([26.0, 0.0])
    state = new_state(start, np.zeros((3, 2)), obs.count)
    ys = []
    for _ in range(500):
        step(state, goal, np.zeros((3, 2)), obs, cfg, 0.05)
        beside = np.abs(state.p[0, :, 0]) < 1.0
        ys.extend(state.p[0, beside, 1])
        assert np.all(np.linalg.norm(state.p[0], axis=1) > 3.0)
    ys = np.array(ys)
    assert len(ys) > 0 and np.all(ys > 0)  # the leader's side (goal above the axis)
    assert np.allclose(state.p[0], goal, atol=0.1)


# --- Attraction: the a1/a2 switch at R_p -------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.3, 0.9, 0.999, 1.001, 1.1, 2.0])
def test_one_step_from_rest_pulls_with_a1_inside_and_a2_outside_the_formation_radius(
    fraction: float,
) -> None:
    """No obstacle, no neighbour, limits far out of reach: v after one step is gain·a(l)·e."""
    cfg = ApfConfig(a1=1.0, a2=0.4, formation_radius=15.0, v_max=1e3, a_max=1e6)
    dt = 0.01
    direction = np.array([0.6, -0.8])
    e = fraction * cfg.formation_radius * direction
    start = np.array([[3.0, 7.0]])
    # Arrival shaping √(2·a_brake·|e|) is ~5e3 m/s here: far above the pull, so it never binds.
    assert np.sqrt(2 * cfg.brake_fraction * cfg.a_max * np.linalg.norm(e)) > 100 * np.linalg.norm(e)
    state = new_state(start, np.zeros((1, 2)), 0)
    acc = step(state, start + e, np.zeros((1, 2)), NO_OBSTACLES, cfg, dt)
    gain = cfg.a1 if fraction < 1.0 else cfg.a2
    expected = cfg.gain * gain * e
    np.testing.assert_allclose(state.v[0, 0], expected, rtol=1e-9)
    np.testing.assert_allclose(acc[0, 0], expected / dt, rtol=1e-9)


def test_pull_drops_by_a2_over_a1_across_the_formation_radius() -> None:
    cfg = ApfConfig(a1=1.2, a2=0.3, formation_radius=10.0, v_max=1e3, a_max=1e6)
    speeds = []
    for dist in (10.0 - 1e-6, 10.0 + 1e-6):
        state = new_state(np.zeros((1, 2)), np.zeros((1, 2)), 0)
        step(state, np.array([[dist, 0.0]]), np.zeros((1, 2)), NO_OBSTACLES, cfg, 0.01)
        assert state.v[0, 0, 1] == pytest.approx(0.0, abs=1e-12)
        speeds.append(state.v[0, 0, 0])
    assert speeds[1] / speeds[0] == pytest.approx(cfg.a2 / cfg.a1, rel=1e-5)


# --- Braking envelopes ---------------------------------------------------------------------------


def test_envelope_is_the_largest_speed_that_stops_within_the_gap() -> None:
    gap = np.array([0.0, 0.01, 0.5, 3.0, 40.0])
    a, dt = 1.6, 0.05
    u = envelope(gap, a, dt)
    np.testing.assert_allclose(u * u, 2 * a * (gap - u * dt), atol=1e-12)  # the bound is tight
    assert u[0] == 0.0 and np.all(np.diff(u) > 0)
    assert np.all(u <= np.sqrt(2 * a * gap) + 1e-12)  # never more than the continuous √(2a·gap)
    assert envelope(np.array([-1.0]), a, dt)[0] == 0.0  # already inside: no closing speed


@pytest.mark.parametrize(("v_max", "use_loop"), [(6.0, False), (10.0, False), (6.0, True)])
def test_drone_flying_at_an_obstacle_at_v_max_stops_outside_it_within_a_max(
    v_max: float, use_loop: bool
) -> None:
    cfg = ApfConfig(v_max=v_max, a_max=2.0, use_loop=use_loop)
    obs = one_obstacle()
    dt = 0.05
    # Far enough that stopping from v_max at brake_fraction·a_max is possible.
    x0 = -(3.0 + cfg.rho0 + v_max**2 / (2 * cfg.brake_fraction * cfg.a_max) + 2.0)
    state = new_state(np.array([[x0, 0.0]]), np.array([[v_max, 0.0]]), obs.count)
    goal = np.array([[12.0, 0.0]])  # dead behind the obstacle
    a_brake = cfg.brake_fraction * cfg.a_max
    for _ in range(int(30 / dt)):
        p_old = state.p[0, 0].copy()
        acc = step(state, goal, np.zeros((1, 2)), obs, cfg, dt)
        gap = np.linalg.norm(state.p[0, 0]) - 3.0
        assert gap > 0.0  # never inside the grown obstacle
        # The envelope's share of the a_max budget is found by a few fixed-point rounds:
        # allow their residue, far below what an envelope ignoring a_max would need.
        assert np.linalg.norm(acc[0, 0]) <= cfg.a_max * (1.01 if use_loop else 1 + 1e-9)
        assert np.linalg.norm(state.v[0, 0]) <= v_max * (1 + 1e-9)
        # The commanded closing speed is always within the envelope of the remaining gap.
        n_hat = p_old / np.linalg.norm(p_old)
        closing = -float(state.v[0, 0] @ n_hat)
        gap_old = np.linalg.norm(p_old) - 3.0
        assert closing <= envelope(np.array(gap_old - 0.05), a_brake, dt) + 1e-9
    if not use_loop:
        assert state.p[0, 0, 0] < -3.0 and abs(state.p[0, 0, 1]) < 1e-9  # stopped in front
    else:
        assert np.linalg.norm(state.p[0, 0] - goal[0]) < 0.1  # and round it


@pytest.mark.parametrize("offset", [0.0, 0.3, 1.0])
def test_drones_flying_head_on_never_close_below_the_separation(offset: float) -> None:
    """Each aims at the other's start at v_max; they start far enough apart to be able to stop."""
    cfg = ApfConfig(v_max=6.0, a_max=2.0)
    dt = 0.05
    start = np.array([[-30.0, offset], [30.0, 0.0]])
    goal = start[::-1].copy()
    state = new_state(start, np.array([[6.0, 0.0], [-6.0, 0.0]]), 0)
    closest = np.inf
    for _ in range(int(40 / dt)):
        acc = step(state, goal, np.zeros((2, 2)), NO_OBSTACLES, cfg, dt)
        closest = min(closest, float(np.linalg.norm(state.p[0, 0] - state.p[0, 1])))
        assert np.linalg.norm(acc[0], axis=1).max() <= cfg.a_max * (1 + 1e-3)
    assert cfg.separation <= closest < cfg.separation + cfg.separation_rho
