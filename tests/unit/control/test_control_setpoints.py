"""Setpoint streams: 50 Hz trajectory samples and the closed-loop SMC attitude stream."""

from __future__ import annotations

import inspect
import itertools
import tracemalloc

import numpy as np
import pytest

from gcs.control import reference
from gcs.control.frames import euler_enu_from_quat_ned_frd, quat_ned_frd_from_euler_enu
from gcs.control.model import GRAVITY, Environment, VehicleParams, VehicleState, step
from gcs.control.pid import PIDController, PIDGains
from gcs.control.setpoints import (
    ReferenceSampler,
    StateEstimate,
    fleet_trajectory_stream,
    smc_stream,
    trajectory_stream,
)
from gcs.control.smc import SMCGains
from gcs.planning.trajectory import Trajectory

P = VehicleParams()


def test_trajectory_stream_samples_the_plan_at_50_hz() -> None:
    tr = reference.u_turn(lane=20.0)
    gen = trajectory_stream(tr)
    assert inspect.isgenerator(gen)
    sps = list(gen)
    assert len(sps) == int(np.floor(tr.duration * 50 + 1e-9)) + 1
    assert np.allclose(np.diff([s.t for s in sps]), 0.02)
    for sp in sps[::37]:
        ref = tr.sample(sp.t)
        assert np.allclose(sp.position, ref.position) and np.allclose(sp.velocity, ref.velocity)
        assert np.allclose(sp.acceleration, ref.acceleration)
        assert sp.yaw == pytest.approx(ref.yaw) and sp.spray == ref.spray
    assert sps[0].spray and not sps[len(sps) // 2].spray  # pump off in the turn


def test_reference_sampler_matches_trajectory_sample_for_every_drone() -> None:
    trs = [*reference.formation(reference.u_turn(lane=10.0), 3), reference.circle(t0=2.0)]
    sampler = ReferenceSampler(trs)
    for t in np.linspace(-1.0, 25.0, 61):
        b = sampler.sample(float(t))
        for i, tr in enumerate(trs):
            s = tr.sample(float(t))
            assert np.allclose(b.position[i], s.position)
            assert np.allclose(b.acceleration[i], s.acceleration)
            assert np.isclose(np.cos(b.yaw[i] - s.yaw), 1.0) and b.spray[i] == s.spray


def test_reference_sampler_sprays_a_run_from_its_first_on_sample_to_its_last() -> None:
    """Between the last pump-on sample of a run and the next (off) sample the pump is off,
    as the planner's coverage model has it; so it is between an off sample and the first on."""
    tr = reference.u_turn(lane=20.0)
    switches = np.flatnonzero(np.diff(tr.spray.astype(int)))
    assert len(switches) >= 2  # on → off into the turn, off → on out of it
    sampler = ReferenceSampler([tr])
    for k in switches:  # the interval between sample k and k + 1 changes the flag
        mid = 0.5 * (tr.t[k] + tr.t[k + 1])
        assert not sampler.sample(mid).spray[0] and not tr.sample(mid).spray
        assert sampler.sample(tr.t[k]).spray[0] == tr.spray[k]
        assert sampler.sample(tr.t[k + 1]).spray[0] == tr.spray[k + 1]


def test_fleet_stream_of_a_20_minute_mission_has_bounded_memory() -> None:
    """5 drones × 20 min × 50 Hz = 60 000 ticks, produced lazily: memory does not grow."""
    leader = reference.path_trajectory(
        [reference.Line(3000.0), reference.Arc(7.5, np.pi), reference.Line(3000.0)],
        v_max=5.0,
        dt=0.1,
    )
    trs = reference.formation(leader, 5)
    assert leader.duration > 1200.0
    gen = fleet_trajectory_stream(trs)
    assert inspect.isgenerator(gen)
    n = len(list(itertools.islice(gen, 100)))  # warm up
    tracemalloc.start()  # trace a 3000-tick window: a growing list would show ≈ 1 MB here
    base, _ = tracemalloc.get_traced_memory()
    for b in itertools.islice(gen, 3000):
        n += 1
        assert b.position.shape == (5, 3)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak - base < 100_000  # bytes: a few ticks in flight, never the mission
    n += sum(1 for _ in gen)  # and the whole mission is there, tick by tick
    assert n == int(np.floor(leader.duration * 50 + 1e-9)) + 1


def test_smc_stream_hover_target_is_level_with_hover_thrust() -> None:
    p0 = np.array([[5.0, 2.0, 3.0]])
    hold = Trajectory(
        t=np.array([0.0, 10.0]),
        position=np.repeat(p0, 2, axis=0),
        velocity=np.zeros((2, 3)),
        acceleration=np.zeros((2, 3)),
        yaw=np.full(2, np.pi / 2),
        spray=np.zeros(2, bool),
    )
    gen = smc_stream([hold], P)
    assert inspect.isgenerator(gen) and next(gen) is None
    for tank in (10.0, 4.0):
        tgt = gen.send(StateEstimate(p0, np.zeros((1, 3)), np.array([tank]), t=1.0))
        assert tgt.thrust[0] == pytest.approx(P.mass(tank) * GRAVITY / P.max_thrust)
        assert np.allclose(tgt.q_ned_frd[0], [1.0, 0.0, 0.0, 0.0])  # facing north, level
    # 1 m east of the reference, facing north: lean west = left wing down = φ < 0 (FLU).
    east = p0 + np.array([1.0, 0.0, 0.0])
    tgt = gen.send(StateEstimate(east, np.zeros((1, 3)), np.array([10.0]), t=2.0))
    assert -P.max_tilt - 1e-9 <= tgt.attitude_enu[0, 0] < -0.05
    assert abs(tgt.attitude_enu[0, 1]) < 1e-9
    assert 0.0 <= tgt.thrust[0] <= 1.0
    assert np.isclose(np.linalg.norm(tgt.q_ned_frd[0]), 1.0)
    assert np.allclose(tgt.q_ned_frd, quat_ned_frd_from_euler_enu(tgt.attitude_enu))


def test_smc_stream_flies_a_px4_like_vehicle_closed_loop() -> None:
    """50 Hz stream → MAVLink quaternion + normalised thrust → a PX4-like attitude loop
    (the baseline's attitude P / rate PID) → the model. It must track the U-turn. (The
    PX4-like inner loop lags more than the SMC's own attitude loop: ≈ 5 cm here against
    ≈ 1 cm for the all-SMC closed loop of the same turn.)"""
    trs = reference.formation(reference.u_turn(lane=10.0), 2)
    gains = SMCGains.tuned()
    gen = smc_stream(trs, P, gains=gains)
    next(gen)
    autopilot = PIDController(P, PIDGains.tuned(), n=2)
    state = VehicleState.create(
        P, np.stack([tr.position[0] for tr in trs]), v=np.stack([tr.velocity[0] for tr in trs])
    )
    env = Environment.calm(2)
    errs = []
    t = 0.0
    while True:
        tgt = gen.send(StateEstimate(state.p, state.v, state.tank_l, t=t))
        att_d = euler_enu_from_quat_ned_frd(tgt.q_ned_frd)
        thrust = tgt.thrust * P.max_thrust
        for _ in range(5):
            torque = autopilot.attitude(state.att, state.omega, 0.004, att_d=att_d)
            state = step(state, thrust, torque, 0.004, P, env, tgt.spray)
        t += 0.02
        if tgt.done:
            break
        ref = np.stack([tr.sample(t).position for tr in trs])
        errs.append(np.linalg.norm(state.p - ref, axis=1).max())
    gen.close()
    assert t >= trs[0].duration
    assert max(errs) < 0.06
    assert state.tank_l[0] < P.tank_capacity_l  # the pump followed the stream's spray flag
