"""Disturbances are seeded, reproducible, state-independent and have the stated shapes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs.control.disturbances import DisturbanceConfig, Disturbances, disturbance_bounds
from gcs.control.model import VehicleParams


def trace(cfg: DisturbanceConfig, n: int = 3, seconds: float = 120.0, dt: float = 0.01):
    d = Disturbances(cfg, n)
    envs = [d.sample(k * dt) for k in range(round(seconds / dt))]
    return (
        np.stack([e.wind for e in envs]),
        np.stack([e.torque for e in envs]),
        np.stack([e.mass_offset for e in envs]),
    )


def test_same_seed_same_air_other_seed_other_air() -> None:
    cfg = DisturbanceConfig.field_conditions(seed=4)
    a, b = trace(cfg), trace(cfg)
    c = trace(replace(cfg, seed=5))
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    assert not np.allclose(a[0], c[0])


def test_one_minus_cos_gusts_have_the_stated_shape() -> None:
    dt = 0.01
    cfg = DisturbanceConfig(gust_amplitude=3.0, gust_rate_per_min=3.0, gust_direction=0.0, seed=1)
    wind, _, _ = trace(cfg, n=2, seconds=300.0, dt=dt)
    g = wind[:, 0, 0]
    assert np.allclose(wind[:, 0], wind[:, 1])  # shared by the fleet
    assert np.allclose(wind[:, :, 1:], 0.0)  # along the given direction, horizontal
    assert g.min() >= 0.0
    on = g > 0.0
    starts = np.flatnonzero(~on[:-1] & on[1:]) + 1
    ends = np.flatnonzero(on[:-1] & ~on[1:]) + 1
    assert len(starts) >= 5  # ≈ 15 gusts expected in 5 minutes
    i0, i1 = starts[0], ends[ends > starts[0]][0]
    t = np.arange(len(g)) * dt
    t0, d = t[i0 - 1], t[i1] - t[i0 - 1]  # the first isolated gust
    a = g[i0:i1].max()
    assert 1.0 - dt <= d <= 4.0 + dt and 1.5 - 1e-9 <= a <= 3.0
    shape = 0.5 * a * (1.0 - np.cos(2 * np.pi * (t[i0:i1] - t0) / d))
    assert np.abs(g[i0:i1] - shape).max() < 0.02 * a
    # Zero slope at both ends: no step in the wind; slope never above πA/D_min.
    assert np.abs(np.diff(g)).max() <= np.pi * 3.0 / 1.0 * dt * 1.01


def test_turbulence_has_the_dryden_intensity_and_correlation_time() -> None:
    sigma = (1.0, 0.6, 0.3)
    cfg = DisturbanceConfig(turbulence_sigma=sigma, turbulence_length=(20.0, 20.0, 3.0), seed=2)
    wind, _, _ = trace(cfg, n=40, seconds=200.0, dt=0.02)
    assert np.allclose(wind.std(axis=(0, 1)), sigma, rtol=0.15)
    assert np.abs(wind.mean(axis=(0, 1))).max() < 0.2
    u = wind[:, :, 0]
    lag = round(4.0 / 0.02)  # τ_u = L/V = 20 m / 5 m/s = 4 s → correlation e⁻¹ at one τ
    rho = np.mean(u[:-lag] * u[lag:]) / np.mean(u * u)
    assert rho == pytest.approx(np.exp(-1.0), abs=0.12)
    assert abs(np.corrcoef(u[:, 0], u[:, 1])[0, 1]) < 0.3  # independent per drone


def test_mass_step_and_steady_wind() -> None:
    cfg = DisturbanceConfig(wind_mean=(2.0, -1.0, 0.0), mass_step_time=5.0, mass_step_kg=-4.0)
    wind, torque, dm = trace(cfg, n=2, seconds=10.0, dt=0.1)
    assert np.allclose(wind, [2.0, -1.0, 0.0])
    assert np.all(torque == 0.0)
    assert np.all(dm[:50] == 0.0) and np.all(dm[50:] == -4.0)


def test_sample_rejects_time_going_backwards() -> None:
    d = Disturbances(DisturbanceConfig(), 1)
    d.sample(1.0)
    with pytest.raises(ValueError):
        d.sample(0.5)


def test_bounds_grow_with_the_disturbance() -> None:
    p = VehicleParams()
    calm_v, calm_w = disturbance_bounds(DisturbanceConfig(), p, 5.0)
    f_v, f_w = disturbance_bounds(DisturbanceConfig.field_conditions(), p, 5.0)
    assert np.all(f_v > calm_v) and np.all(f_w > calm_w)
    # Still air at 5 m/s: the drag of the airframe itself, ½ρ C_dA v² / m_dry.
    assert calm_v[0] == pytest.approx(0.5 * 1.225 * 0.45 * 25.0 / 20.0)
