"""Closed loop through the model: convergence, disturbance bounds, limits, mass, SMC vs PID.

Bounds are real: the tuned SMC flies these cases at 0.3–1.1 cm (see bench/tracking.py for
the field-length figures); the bounds leave room for seeds, not for a broken controller.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.control import reference
from gcs.control.closed_loop import SimConfig, path_deviation, simulate
from gcs.control.disturbances import DisturbanceConfig
from gcs.control.model import VehicleParams
from gcs.control.smc import SMCGains

U3 = reference.formation(reference.u_turn(lane=15.0), 3)  # lane – 7.5 m U-turn – lane, 12 s
FIELD = DisturbanceConfig.field_conditions(seed=2)
BOUND_M = 0.025


def test_converges_from_an_offset_initial_state() -> None:
    line = [reference.line(length=60.0)]
    cfg = SimConfig(
        settle_time=0.0, initial_offset=(1.5, -1.0, 0.8), initial_velocity_offset=(0, 1.0, 0)
    )
    res = simulate(line, cfg)
    e = res.tracking_error[0]
    t = res.t
    assert e[0] == pytest.approx(np.linalg.norm([1.5, -1.0, 0.8]), abs=1e-6)
    assert e[t >= 4.0].max() < 0.01  # settled within 4 s
    assert e[t >= 8.0].max() < 0.002
    assert not res.diverged


@pytest.mark.parametrize(
    ("name", "disturbance", "bound"),
    [
        ("steady wind 4.5 m/s", DisturbanceConfig(wind_mean=(4.0, 2.0, 0.0)), BOUND_M),
        (
            "1−cos gusts 3 m/s",
            DisturbanceConfig(gust_amplitude=3.0, gust_rate_per_min=20, seed=2),
            BOUND_M,
        ),
        (
            "Dryden-like turbulence",
            DisturbanceConfig(turbulence_sigma=(1.0, 1.0, 0.5), seed=2),
            BOUND_M,
        ),
        ("torque disturbance", DisturbanceConfig(torque_sigma=(3.0, 3.0, 1.0), seed=2), BOUND_M),
        ("J error ±30 %", DisturbanceConfig(inertia_error=(0.3, -0.3, 0.3)), BOUND_M),
        ("−4 kg mass step", DisturbanceConfig(mass_step_time=6.0, mass_step_kg=-4.0), 0.05),
        ("all of it (field conditions)", FIELD, BOUND_M),
    ],
)
def test_tracking_error_stays_bounded_under_each_disturbance(name, disturbance, bound) -> None:
    res = simulate(U3, SimConfig(disturbance=disturbance, settle_time=2.0))
    assert not res.diverged
    assert res.max_tracking_error.max() < bound, name
    assert res.max_path_deviation.max() <= res.max_tracking_error.max() + 1e-9


def test_saturations_are_respected_on_a_large_step() -> None:
    params = VehicleParams()
    res = simulate(
        [reference.step(jump=(6.0, 0.0, -1.5), duration=10.0, t_step=0.5)],
        SimConfig(settle_time=0.0, disturbance=FIELD),
    )
    assert res.max_thrust_cmd.max() <= params.max_thrust
    assert np.all(res.max_torque_cmd <= np.array(params.max_torque) + 1e-9)
    assert res.max_torque_cmd[0, :2].max() == pytest.approx(params.max_torque[0])  # it did hit
    assert res.max_tilt.max() < params.max_tilt + np.radians(2.0)  # commanded ≤ 35°, flown too
    assert res.tracking_error[0, res.t > 8.0].max() < 0.02  # and still converged


def _tank_emptying(params: VehicleParams, seconds: float) -> VehicleParams:
    return replace(params, pump_flow_lpm=params.tank_capacity_l / seconds * 60.0)


def test_a_40_percent_mass_drop_keeps_the_bound_with_mass_feed_forward() -> None:
    trajs = reference.formation(reference.u_turn(lane=40.0, radius=7.5), 3)
    duration = trajs[0].duration
    spraying = float(np.sum(np.diff(trajs[0].t) * trajs[0].spray[:-1]))
    vehicle = _tank_emptying(
        VehicleParams(dry_mass=18.0, tank_capacity_l=12.0), spraying - 1.0
    )  # 30 kg → 18 kg: −40 %
    cfg = SimConfig(vehicle=vehicle, disturbance=FIELD, settle_time=2.0)
    ff = simulate(trajs, cfg)
    no_ff = simulate(trajs, replace(cfg, mass_feedforward=False))
    assert ff.summary()["mass_drop_fraction"] == pytest.approx(0.40, abs=0.005)
    assert duration > spraying
    assert ff.max_tracking_error.max() < BOUND_M

    # Without feed-forward the thrust is 30/m too high: the controller holds height only by
    # leaning on its robust and integral terms, and a standing height error remains.
    def height_error(res):
        return np.abs(res.position[:, :, 2] - res.reference[:, :, 2]).max()

    assert height_error(ff) < 0.003
    assert height_error(no_ff) > 3.0 * height_error(ff)
    assert no_ff.max_tracking_error.max() > ff.max_tracking_error.max()


def test_smc_beats_the_tuned_pid_in_the_same_gusts() -> None:
    """Same plan, same seed, same air: ordering of max and RMS error, not a time."""
    for seed in (0, 1):
        cfg = SimConfig(disturbance=DisturbanceConfig.field_conditions(seed=seed), settle_time=2.0)
        smc = simulate(U3, cfg)
        pid = simulate(U3, replace(cfg, controller="pid"))
        assert smc.max_tracking_error.max() < pid.max_tracking_error.max()
        assert np.sqrt(np.mean(smc.rms_tracking_error**2)) < np.sqrt(
            np.mean(pid.rms_tracking_error**2)
        )


def test_paper_gains_need_the_papers_ideal_actuator() -> None:
    """The paper's gains track on the paper's model (no actuator lag, unbounded torque) and
    lose the track once the actuator lags 30 ms and saturates at 80 N·m."""
    trajs = [reference.u_turn(lane=10.0)]
    ideal = VehicleParams(motor_tau=0.0, max_torque=(1e4, 1e4, 1e4))
    cfg = SimConfig(smc_gains=SMCGains.paper(), settle_time=1.0)
    assert simulate(trajs, replace(cfg, vehicle=ideal)).max_tracking_error.max() < 0.03
    assert simulate(trajs, cfg).max_tracking_error.max() > 0.3


def test_simulation_is_deterministic_and_records_what_it_flew() -> None:
    cfg = SimConfig(disturbance=FIELD, settle_time=1.0, record_every=5)
    a = simulate(U3[:1], cfg)
    b = simulate(U3[:1], cfg)
    assert np.array_equal(a.position, b.position)
    assert a.position.shape == (1, len(a.t), 3)
    assert a.t[1] - a.t[0] == pytest.approx(0.1)
    err = np.linalg.norm(a.position - a.reference, axis=2)
    assert np.allclose(err, a.tracking_error)
    assert err.max() <= a.max_tracking_error.max() + 1e-12


def test_path_deviation_measures_distance_to_the_planned_polyline() -> None:
    tr = reference.line(length=50.0)
    t = np.linspace(0, tr.duration, 50)
    p, _, _ = tr.sample_many(t)
    late = p - np.array([1.0, 0.0, 0.0])  # 1 m behind schedule but on the path
    off = p + np.array([0.0, 0.3, 0.0])  # 0.3 m to the side
    assert np.allclose(path_deviation(t[5:], late[5:], tr), 0.0, atol=1e-9)
    assert np.allclose(path_deviation(t, off, tr), 0.3)
