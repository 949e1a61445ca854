"""Pure control laws: allocation, SMC motion and attitude laws, command filter, PID pieces."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.control.allocation import MIN_THRUST_FRACTION, acceleration_to_thrust_attitude
from gcs.control.frames import body_z
from gcs.control.model import GRAVITY, VehicleParams
from gcs.control.pid import PIDController, PIDGains
from gcs.control.smc import (
    CommandFilter,
    SMCController,
    SMCGains,
    attitude_law,
    layer_widths,
    motion_law,
    sat,
)

P = VehicleParams()
vec3 = st.tuples(*[st.floats(-30.0, 30.0)] * 3).map(np.array)


@settings(max_examples=300, deadline=None)
@given(vec3, st.floats(-3.1, 3.1), st.floats(18.0, 35.0))
def test_allocation_respects_limits_and_points_thrust_along_the_force(u, yaw, m) -> None:
    out = acceleration_to_thrust_attitude(u[None], np.array([yaw]), np.array([m]), P)
    t, att, f = out.thrust[0], out.att[0], out.force[0]
    assert MIN_THRUST_FRACTION * P.max_thrust - 1e-9 <= t <= P.max_thrust + 1e-9
    tilt = np.arccos(body_z(att)[2])
    assert tilt <= P.max_tilt + 1e-9
    assert np.allclose(body_z(att) * t, f, atol=1e-6)  # R(Θ_d) e₃ T = limited force
    assert att[2] == pytest.approx(yaw)
    want = m * (u + np.array([0.0, 0.0, GRAVITY]))
    if not out.saturated[0]:
        assert np.allclose(f, want, atol=1e-6)
    else:  # altitude first: the vertical component is kept whenever it fits
        assert f[2] == pytest.approx(
            np.clip(want[2], MIN_THRUST_FRACTION * P.max_thrust, P.max_thrust)
        )


def test_motion_law_is_pure_feed_forward_on_the_reference() -> None:
    a_d = np.array([[0.5, -2.0, 0.1]])
    z = np.zeros((1, 3))
    u, s1, e1 = motion_law(z, z, z, z, a_d, SMCGains.paper())
    assert np.allclose(u, a_d) and np.allclose(s1, 0) and np.allclose(e1, 0)


def test_motion_law_matches_the_papers_terms() -> None:
    """u = p̈_d − (k₁+c₁)ė₁ − k₂S₁ − (η₁ + D_v) sat(S₁/Φ₁) − S₁(e₁·e₂)/(‖S₁‖² + ε₁)."""
    g = replace(SMCGains.paper(), d_v=(0.7, 0.8, 0.9))
    rng = np.random.default_rng(3)
    p, v, pd, vd, ad = (rng.normal(size=(4, 3)) for _ in range(5))
    u, s1, _ = motion_law(p, v, pd, vd, ad, g)
    e1_ = p - pd
    de1 = v - vd
    e2 = de1 + g.c1 * e1_
    s1_ = g.k1 * e1_ + e2
    cross = s1_ * (np.sum(e1_ * e2, axis=1) / (np.sum(s1_ * s1_, axis=1) + g.eps1))[:, None]
    want = (
        ad
        - (g.k1 + g.c1) * de1
        - g.k2 * s1_
        - (1.0 + np.array(g.d_v)) * np.clip(s1_ / g.phi1, -1, 1)
        - cross
    )
    assert np.allclose(u, want) and np.allclose(s1, s1_)


def test_cross_term_is_bounded_as_the_surface_is_reached() -> None:
    """On S₁ = 0 with e₁ ≠ 0 the (S₁ᵀ)⁻¹ reading would divide by zero; ε keeps it finite."""
    g = SMCGains.paper()
    e1 = np.array([[0.3, 0.0, 0.0]])
    lam = g.k1 + g.c1
    v = -lam * e1 + np.array([[1e-9, 0.0, 0.0]])  # ė₁ = −λe₁: S₁ ≈ 0
    z = np.zeros((1, 3))
    u, s1, _ = motion_law(e1, v, z, z, z, g)
    u_no_cross, _, _ = motion_law(e1, v, z, z, z, replace(g, eps1=1e300))
    assert np.abs(s1).max() < 1e-8
    e2 = v + g.c1 * e1
    bound = abs(float(np.sum(e1 * e2))) / (2.0 * np.sqrt(g.eps1))
    assert np.all(np.isfinite(u))
    assert np.abs(u - u_no_cross).max() <= bound


def test_sat_is_a_boundary_layer_and_sign_at_zero_width() -> None:
    x = np.array([-2.0, -0.25, 0.0, 0.25, 2.0])
    assert np.allclose(sat(x, 0.5), [-1, -0.5, 0, 0.5, 1])
    assert np.allclose(sat(x, 0.0), np.sign(x))
    g = replace(SMCGains.tuned(), d_v=(3.0, 1.0, 0.0))
    w1, _ = layer_widths(g)
    assert np.allclose(w1, (1.0 + np.array([3.0, 1.0, 0.0])) / g.layer_gain1)


def test_attitude_law_at_rest_on_target_only_cancels_gyroscopics() -> None:
    att = np.array([[0.1, -0.2, 0.3]])
    omega = np.array([[0.5, -0.4, 0.2]])
    j = np.array(P.inertia)
    wo = omega[0]
    # Reference moving exactly with the vehicle: Θ_d = Θ, Θ̇_d = Wω, Θ̈_d = Ẇω.
    from gcs.control.smc import _w_times

    w_omega, wdot = _w_times(att, omega)
    tq, s2 = attitude_law(att, omega, att.copy(), w_omega, wdot, j, SMCGains.paper())
    assert np.allclose(s2, 0.0, atol=1e-12)
    assert np.allclose(tq[0], np.cross(wo, j * wo), atol=1e-9)


@pytest.mark.parametrize("theta", [np.pi / 2, -np.pi / 2, np.radians(89.999)])
def test_attitude_law_is_finite_at_the_singularity(theta: float) -> None:
    att = np.array([[0.2, theta, 0.0]])
    omega = np.array([[1.0, 2.0, -1.0]])
    tq, s2 = attitude_law(
        att,
        omega,
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.array(P.inertia),
        SMCGains.paper(),
    )
    assert np.all(np.isfinite(tq)) and np.all(np.isfinite(s2))
    ctrl = SMCController(P)
    z = np.zeros((1, 3))
    ctrl.motion(z, z, z, z, z, np.zeros(1), np.full(1, 10.0))
    out = ctrl.attitude(att, omega, 0.004)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= np.array(P.max_torque))


def test_command_filter_tracks_steps_with_consistent_derivatives() -> None:
    f = CommandFilter(omega=40.0)
    f.reset(np.zeros((1, 3)))
    target = np.array([[0.2, -0.1, 3.0]])
    xs, xds = [], []
    for _ in range(500):
        x, xd, _ = f.update(target, 0.002)
        xs.append(x[0]), xds.append(xd[0])
    xs, xds = np.array(xs), np.array(xds)
    assert np.allclose(xs[-1], target[0], atol=1e-6)
    assert np.all(np.diff(xs[:, 0]) >= -1e-12)  # critically damped: no overshoot
    assert np.allclose(np.gradient(xs[:, 0], 0.002)[5:-5], xds[5:-5, 0], rtol=0.02, atol=1e-3)
    # Yaw takes the short way round: from 3.0 rad to −3.0 rad is +0.28 rad, not −6 rad.
    f.update(np.array([[0.2, -0.1, -3.0]]), 1.0)
    assert f.x is not None and f.x[0, 2] == pytest.approx(2 * np.pi - 3.0, abs=1e-6)


def test_integral_surface_winds_only_inside_the_layer_and_is_clamped() -> None:
    g = replace(SMCGains.tuned(), sigma_max=0.05)
    ctrl = SMCController(P, g)
    z = np.zeros((1, 3))
    far = np.array([[5.0, 0.0, 0.0]])  # |S₁| ≫ Φ₁: no integration
    ctrl.motion(far, z, z, z, z, np.zeros(1), np.full(1, 10.0), dt=0.02)
    assert ctrl._sigma is not None and np.allclose(ctrl._sigma, 0.0)
    near = np.array([[0.01, 0.0, 0.0]])
    for _ in range(2000):
        ctrl.motion(near, z, z, z, z, np.zeros(1), np.full(1, 10.0), dt=0.02)
    assert ctrl._sigma[0, 0] == pytest.approx(0.05)


def test_mass_feedforward_scales_thrust_with_the_tank() -> None:
    z = np.zeros((2, 3))
    tank = np.array([10.0, 0.0])
    on = SMCController(P, SMCGains.tuned(), mass_feedforward=True).motion(
        z, z, z, z, z, np.zeros(2), tank
    )
    off = SMCController(P, SMCGains.tuned(), mass_feedforward=False).motion(
        z, z, z, z, z, np.zeros(2), tank
    )
    assert np.allclose(on.command.thrust, P.mass(tank) * GRAVITY)
    assert np.allclose(off.command.thrust, P.full_mass * GRAVITY)


def test_pid_attitude_accepts_an_external_target_and_needs_one() -> None:
    pid = PIDController(P, PIDGains.tuned(), n=1)
    with pytest.raises(RuntimeError):
        pid.attitude(np.zeros((1, 3)), np.zeros((1, 3)), 0.004)
    tq = pid.attitude(np.zeros((1, 3)), np.zeros((1, 3)), 0.004, att_d=np.array([[0.0, 0.1, 0]]))
    assert tq[0, 1] > 0.0 and abs(tq[0, 0]) < 1e-9  # pitch toward the target only
