"""gcs.sim's PX4 profile (issue 20): its estimator bias statistics, its drag and the position
loop's response with them, against the figures :mod:`gcs.sim.profiles` was calibrated to.

Physics only (:class:`FleetPhysics` stepped in simulated time, fixed seeds, no sockets)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from gcs.control.model import VehicleParams
from gcs.sim import FleetConfig, SimFleet
from gcs.sim.physics import FleetPhysics, NoiseConfig
from gcs.sim.profiles import PROFILES, PX4_NOISE, profile

NAV_DT = 0.02  # the fleet advances the estimator at 50 Hz


def _bias_run(noise: NoiseConfig, n: int, seconds: float, seed: int) -> np.ndarray:
    """(steps, n, 3) Gauss–Markov part of the estimate error p̂ − p − h₀ẑ of n still vehicles,
    past a 10 s warm-up."""
    ph = FleetPhysics(n, VehicleParams(), noise=noise, seed=seed)
    out = np.empty((round(seconds / NAV_DT), n, 3))
    for k in range(out.shape[0]):
        ph.update_noise(NAV_DT)
        out[k] = ph.est_p - ph.p
        out[k, :, 2] -= ph.height_offset
    return out[round(10.0 / NAV_DT) :]


def _acf(x: np.ndarray, lag: int) -> float:
    """Autocorrelation at ``lag`` steps of (steps, runs) series, pooled over the runs."""
    x = x - x.mean(axis=0)
    return float(np.sum(x[:-lag] * x[lag:]) / np.sum(x * x) * len(x) / (len(x) - lag))


def test_px4_bias_has_the_measured_sigma_and_correlation_times() -> None:
    nz = PX4_NOISE
    assert (nz.pos_bias_h, nz.bias_tau, nz.pos_bias_v, nz.bias_tau_v) == (0.55, 3.0, 0.6, 6.0)
    e = _bias_run(replace(nz, bias_common=0.0), n=40, seconds=600.0, seed=7)
    for axis in (0, 1):
        assert e[:, :, axis].std() == pytest.approx(0.55, rel=0.04), "σ_h: the lanes' wander"
        assert _acf(e[:, :, axis], round(3.0 / NAV_DT)) == pytest.approx(math.exp(-1), abs=0.03)
        assert _acf(e[:, :, axis], round(1.0 / NAV_DT)) == pytest.approx(math.exp(-1 / 3), abs=0.03)
    assert e[:, :, 2].std() == pytest.approx(0.6, rel=0.05), "σ_v"
    assert _acf(e[:, :, 2], round(6.0 / NAV_DT)) == pytest.approx(math.exp(-1), abs=0.05), "τ_v"


def test_px4_bias_is_mostly_common_to_the_fleet() -> None:
    e = _bias_run(PX4_NOISE, n=40, seconds=600.0, seed=7)
    for axis in (0, 1, 2):
        c = np.corrcoef(e[:, :, axis].T)[np.triu_indices(40, 1)]
        assert c.mean() == pytest.approx(0.6, abs=0.1), "ρ (PX4's lanes: 0.58)"
    assert e[:, :, 0].std() == pytest.approx(0.55, rel=0.15), "the same σ_h per vehicle"
    alone = _bias_run(PX4_NOISE, n=1, seconds=60.0, seed=7)
    assert np.array_equal(alone[:, 0], e[: len(alone), 0]) is False, "a fleet of one: its own"


def test_each_vehicle_keeps_its_own_height_offset() -> None:
    ph = FleetPhysics(400, VehicleParams(), noise=PX4_NOISE, seed=3)
    assert ph.height_offset.std() == pytest.approx(0.18, rel=0.1)
    again = FleetPhysics(400, VehicleParams(), noise=PX4_NOISE, seed=3)
    assert np.array_equal(ph.height_offset, again.height_offset)
    ph.update_noise(NAV_DT)
    off = ph.est_p[:, 2] - ph.p[:, 2] - ph.bias[:, 2]
    assert np.allclose(off, ph.height_offset), "p̂_z = p_z + b_z + h₀"


def test_the_default_profile_is_the_kind_simulator_unchanged() -> None:
    d = profile("default")
    assert d.noise == NoiseConfig() and d.linear_drag == 0.0 and d.max_tilt_deg is None
    ph = FleetPhysics(3, VehicleParams(), seed=0)
    assert not ph.height_offset.any()
    assert np.array_equal(NoiseConfig().taus, [20.0, 20.0, 20.0])
    with pytest.raises(ValueError, match="known: default, px4"):
        FleetConfig(profile="gazebo")


def test_the_px4_profile_reaches_physics_gains_and_parameters() -> None:
    fleet = SimFleet(FleetConfig(count=2, local_base_port=None, profile="px4"))
    ph = fleet.phys
    assert ph.linear_drag == 1.0 and ph.noise == PX4_NOISE
    assert np.allclose(np.degrees(ph.gains.tilt_max), 45.0)
    assert fleet.vehicles[0].params["MPC_TILTMAX_AIR"] == pytest.approx(45.0)
    assert np.allclose(ph.gains.vel_int_max_xy, 9.80665)
    quiet = SimFleet(
        FleetConfig(count=1, local_base_port=None, profile="px4", noise=NoiseConfig.none())
    )
    assert quiet.phys.noise == NoiseConfig.none() and quiet.phys.linear_drag == 1.0


def test_linear_drag_decays_the_air_relative_velocity_exactly() -> None:
    ph = FleetPhysics(1, VehicleParams(), linear_drag=1.0, noise=NoiseConfig.none())
    wind = np.array([2.0, 0.0, 0.0])
    ph.wind_mean[:] = wind
    ph.state.x[0, 3:6] = (7.0, -3.0, 1.0)
    ph._linear_drag(0.5)
    rel0 = np.array([5.0, -3.0, 1.0])
    rel = rel0 * math.exp(-0.5)
    assert np.allclose(ph.state.x[0, 3:6], rel + wind)
    assert np.allclose(ph.state.x[0, 0:3], 0.25 * (rel - rel0)), "trapezoid: ½ Δv Δt"


def _airborne(name: str) -> FleetPhysics:
    prof = PROFILES[name]
    ph = FleetPhysics(
        1,
        prof.vehicle(VehicleParams()),
        noise=NoiseConfig.none(),
        linear_drag=prof.linear_drag,
    )
    ph.gains.vel_int_max_xy[:] = prof.vel_int_max_xy
    ph.state.x[0, 2] = 3.0
    ph.state.x[0, 12] = ph.mass()[0] * 9.80665  # hovering thrust
    ph.pinned[:] = ph.landed[:] = False
    return ph


def _fly(ph: FleetPhysics, ref, seconds: float) -> np.ndarray:
    """Stream ``ref(t) → (p, v, a)`` at 20 Hz for ``seconds``; rows (t, p − p_ref, tilt)."""
    armed = np.ones(1, dtype=bool)
    rows = []
    steps_per_sp = round(0.05 / ph.dt)
    for k in range(round(seconds / ph.dt)):
        t = k * ph.dt
        if k % steps_per_sp == 0:
            p, v, a = ref(t)
            ph.set_traj(0, p, v, a, yaw=0.0)
            rows.append((t, *(ph.p[0] - ref(t)[0]), math.hypot(*ph.att[0, :2])))
        ph.step(armed)
    return np.array(rows)


def _cruise(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.array([5.0 * t, 0.0, 3.0]), np.array([5.0, 0.0, 0.0]), np.zeros(3)


def test_px4_profile_leans_into_its_drag_on_a_lane_as_sih_does() -> None:
    ph = _airborne("px4")
    rows = _fly(ph, _cruise, 25.0)
    tail = rows[rows[:, 0] > 15.0]
    # SIH: 5 m/s of wind leans the quad 27.5° (theory atan(5/g) = 27°); + this airframe's own
    # quadratic drag, 0.23 m/s² at 5 m/s
    assert np.degrees(tail[:, 4].mean()) == pytest.approx(28.2, abs=1.0)
    assert ph.vel_int[0, 0] == pytest.approx(5.2, abs=0.3), "the integrator holds the drag"
    assert np.abs(tail[:, 2]).max() < 0.01, "on the lane"
    assert np.abs(tail[:, 1]).max() < 0.3, "≈ 0.1–0.2 m behind: the integrator still catching up"


def _u_turn(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper field's turn: east at 5 m/s, slowing at 2 m/s² to 3.1 m/s, a half circle of
    7.4 m (1.3 m/s²), speeding up at 2 m/s² back to 5 m/s westward; s(t) along the path."""
    r, v0, v1, a = 7.4, 5.0, 3.1, 2.0
    t1 = 8.0  # slowing from here
    t2 = t1 + (v0 - v1) / a
    s2 = v0 * t1 + (v0 + v1) / 2 * (t2 - t1)  # the arc starts here
    t3 = t2 + math.pi * r / v1
    t4 = t3 + (v0 - v1) / a
    if t < t1:
        s, v, dv = v0 * t, v0, 0.0
    elif t < t2:
        u = t - t1
        s, v, dv = v0 * t1 + v0 * u - a * u * u / 2, v0 - a * u, -a
    elif t < t4 and t >= t3:
        u = t - t3
        s, v, dv = s2 + math.pi * r + v1 * u + a * u * u / 2, v1 + a * u, a
    elif t >= t4:
        u = t - t4
        s = s2 + math.pi * r + (v0 + v1) / 2 * (t4 - t3) + v0 * u
        v, dv = v0, 0.0
    else:
        s, v, dv = s2 + v1 * (t - t2), v1, 0.0
    if s <= s2:  # eastward
        return np.array([s, 0.0, 3.0]), np.array([v, 0.0, 0.0]), np.array([dv, 0.0, 0.0])
    th = (s - s2) / r
    if th < math.pi:
        tangent, normal = (
            np.array([math.cos(th), math.sin(th)]),
            np.array([-math.sin(th), math.cos(th)]),
        )
        xy = np.array([s2 + r * math.sin(th), r - r * math.cos(th)])
        acc = dv * tangent + v * v / r * normal
        return np.array([*xy, 3.0]), np.array([*(v * tangent), 0.0]), np.array([*acc, 0.0])
    back = s - s2 - math.pi * r  # westward
    return np.array([s2 - back, 2 * r, 3.0]), np.array([-v, 0.0, 0.0]), np.array([-dv, 0.0, 0.0])


@pytest.mark.parametrize(("name", "lo", "hi"), [("default", 0.0, 0.5), ("px4", 1.5, 3.0)])
def test_the_u_turn_lag_is_px4s_only_with_the_px4_profile(name: str, lo: float, hi: float) -> None:
    rows = _fly(_airborne(name), _u_turn, 30.0)
    err = np.hypot(rows[:, 1], rows[:, 2])[rows[:, 0] > 7.0]
    assert lo <= err.max() <= hi, "PX4 SITL falls ≈ 2 m behind in the paper field's U-turns"


def test_the_px4_vehicle_differs_only_in_its_tilt_limit() -> None:
    base = VehicleParams()
    v = PROFILES["px4"].vehicle(base)
    assert v == replace(base, max_tilt=math.radians(45.0))
    assert PROFILES["default"].vehicle(base) is base
