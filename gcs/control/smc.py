"""The paper's sliding-mode tracking controller: motion loop and attitude loop.

Motion loop (position → desired acceleration → thrust and Θ_d), per drone::

    e₁ = p − p_d,   ė₁ = v − ṗ_d,   e₂ = ė₁ + c₁e₁,   S₁ = k₁e₁ + e₂ = (k₁+c₁)e₁ + ė₁
    u  = p̈_d − (k₁+c₁)ė₁ − k₂S₁ − (η₁ + D_v) ⊙ sat(S₁/Φ₁) − S₁ (e₁·e₂)/(‖S₁‖² + ε₁)

and then ``T, φ_d, θ_d`` from ``u`` and ψ_d by :mod:`gcs.control.allocation` (this replaces
the paper's nonexistent ``h⁻¹``; ``hT = u + G`` then gives ``v̇ = u + d_v``). With ``d_v``
bounded by ``D_v`` this is the paper's law term by term:

- ``−sgn(S₁) − D_v sgn(S₁)`` → ``−(η₁ + D_v) ⊙ sat(S₁/Φ₁)``: a boundary layer of width Φ₁
  (sat(x) = clip(x, −1, 1) per component) instead of the sign function, against chattering.
  η₁ = 1 is the paper's unit gain. Φ₁ = 0 gives back the discontinuous ``sgn``.
- ``(S₁ᵀ)⁻¹ e₁ᵀe₂`` (a vector "inverse" of a row vector) → ``S₁(e₁·e₂)/(‖S₁‖² + ε₁)``: the
  vector whose inner product with S₁ is e₁·e₂ (cancelling that cross term of V̇₁),
  regularised by ε₁ so it stays bounded, by |e₁·e₂|/(2√ε₁), as S₁ → 0.
- Lyapunov: ``V₁ = ½e₁ᵀe₁ + ½S₁ᵀS₁`` gives, outside the layer and for ε₁ → 0,
  ``V̇₁ ≤ −c₁‖e₁‖² − k₂‖S₁‖² − η₁‖S₁‖₁``.

Attitude loop (Θ_d → torque), with Θ̇ = Wω::

    e₃ = Θ − Θ_d (ψ wrapped),   ė₃ = Wω − Θ̇_d,   e₄ = ė₃ + c₂e₃,   S₂ = k₃e₃ + e₄
    ν  = Θ̈_d − (k₃+c₂)ė₃ − k₄S₂ − η₂ sat(S₂/Φ₂) − S₂(e₃·e₄)/(‖S₂‖² + ε₂)
    Γ  = J [W⁻¹(ν − Ẇω) − D_ω ⊙ sat(S₂/Φ₂)] + ω × Jω

Choices where the paper is ambiguous:

- The paper's torque law has no J (its bracket is an angular acceleration): Γ = J·(…).
- ``W⁻¹[−Wf …]`` cancels the gyroscopic term f = J⁻¹(−ω × Jω); we write it as ``+ω × Jω``.
- The paper drops ``Ẇω`` from ``Θ̈ = Ẇω + Wω̇``; we keep it (exact, cheap, matters in turns).
- ``W⁻¹ W D_ω sgn(S₂)`` simplifies to ``D_ω sgn(S₂)`` in body axes, as printed.
- W⁻¹ is bounded everywhere but loses rank at θ = ±90°; the ``Wω`` and ``Ẇω`` terms use W
  with |cos θ| floored at ``COS_THETA_GUARD`` (cos 80°), and the output torque is clipped to
  the actuator limits, so the law stays finite at the singularity (the tilt limit keeps the
  vehicle far from it anyway).
- Θ_d comes from the motion loop at its (slower) rate; Θ̇_d and Θ̈_d come from a critically
  damped second-order command filter (bandwidth ω_f) on Θ_d, and e₃ uses the filtered Θ_d,
  as in command-filtered backstepping. Differentiating the motion loop's staircase output
  would inject impulses.
- D_v, D_ω are parameters set from the disturbance bounds
  (:func:`gcs.control.disturbances.disturbance_bounds`).
- Mass m̂: from the tank level (dry + ρ·litres) when ``mass_feedforward``; otherwise the
  full take-off mass for the whole flight, to show the effect.

Presets (:meth:`SMCGains.preset`), measured side by side in ``bench/tracking.py``:

- ``paper``: (c₁, k₁, k₂, c₂, k₃, k₄) = (8, 6, 10, 9, 5, 12), Φ = 0.5, filter 50 rad/s. Its
  motion loop, poles ≈ (s + 14)(s + 10 + (η₁+D_v)/Φ₁), is as fast as its attitude loop,
  (s + 14)(s + 12 + …): it tracks on the paper's own model (instant actuators, unbounded
  torque) but not once the rotors lag 30 ms and the torque saturates at 80 N·m.
- ``tuned-structure``: the paper's law with re-tuned gains only.
- ``tuned`` (:mod:`gcs.control.closed_loop`'s default): adds two terms the paper does not
  have, each switchable — an integral sliding surface (``ki1``) against steady drag and wind, and a
  feed-forward preview (``preview``) against the attitude/actuator lag in turn entries —
  and a rate limit on the command filter's feed-forward.
- ``autopilot``: ``tuned`` with a slower horizontal motion loop, for Θ_d flown by an
  autopilot's attitude controller that lags ≈ 0.15 s (gcs.sim's 25 kg sprayer; PX4 SITL's
  quad answers faster and flies ``tuned`` better); the motion gains may be given per axis
  (east, north, up).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from gcs.control.allocation import ThrustAttitude, acceleration_to_thrust_attitude
from gcs.control.frames import wrap_pi
from gcs.control.model import VehicleParams

Axes = tuple[float, float, float]
"""A motion-loop gain per axis (east, north, up)."""

COS_THETA_GUARD = float(np.cos(np.radians(80.0)))
"""The attitude law treats |θ| > 80° as 80° inside W and Ẇ."""


@dataclass(frozen=True)
class SMCGains:
    """Both loops' gains; defaults: the paper's (c₁, k₁, k₂, c₂, k₃, k₄) = (8, 6, 10, 9, 5, 12)."""

    # the motion loop's gains: one value for all three axes, or (east, north, up)
    c1: float | Axes = 8.0
    k1: float | Axes = 6.0
    k2: float | Axes = 10.0
    c2: float = 9.0
    k3: float = 5.0
    k4: float = 12.0
    eta1: float = 1.0  # the paper's unit-gain sgn(S₁) term [m/s²]
    eta2: float = 1.0  # the paper's unit-gain sgn(S₂) term [rad/s²]
    d_v: tuple[float, float, float] = (1.0, 1.0, 0.5)  # D_v [m/s²]
    d_w: tuple[float, float, float] = (1.0, 1.0, 1.0)  # D_ω [rad/s²]
    phi1: float = 0.5  # boundary layer of S₁ [m/s]; 0 = sgn (unless layer_gain1 is set)
    phi2: float = 0.5  # boundary layer of S₂ [rad/s]; 0 = sgn (unless layer_gain2 is set)
    layer_gain1: float | Axes | None = None  # κ₁: Φ₁ = (η₁ + D_v)/κ₁ per axis (Slotine's rule)
    layer_gain2: float | None = None  # κ₂: Φ₂ = (η₂ + D_ω)/κ₂ per axis
    eps1: float = 0.1  # regularisation of S₁(e₁·e₂)/‖S₁‖² [m²/s²]
    eps2: float = 0.1  # regularisation of S₂(e₃·e₄)/‖S₂‖² [rad²/s²]
    filter_omega: float = 50.0  # command filter bandwidth on Θ_d [rad/s]
    filter_rate_limit: tuple[float, float, float] = (np.inf, np.inf, np.inf)  # |Θ̇_d| [rad/s]
    ki1: float | Axes = 0.0  # integral surface S₁ += k_i σ, σ̇ = e₁ (0: the paper's S₁) [1/s²]
    sigma_max: float = 0.5  # |σ| clamp [m·s]
    integral_zone: float = 0.3  # σ integrates only while |e₁| < this, per axis [m]
    preview: float = 0.0  # feed-forward p̈_d(t + preview) [s] (0: the paper's p̈_d(t))
    ff_window: float = 0.0  # feed-forward = mean of p̈_d over this window around it [s]

    @property
    def integrates(self) -> bool:
        """Whether the integral sliding surface is on (``ki1`` > 0 on some axis)."""
        return bool(np.any(np.asarray(self.ki1) > 0.0))

    @staticmethod
    def paper() -> SMCGains:
        """The paper's gains and structure (the boundary layers Φ = 0.5 and ε are ours).

        Loses the track on the realistic vehicle (30 ms actuator lag, 80 N·m torque limit,
        50 Hz motion loop): its motion loop (poles ≈ 10–14 rad/s) is as fast as its attitude
        loop, so the cascade oscillates; on the paper's ideal actuator it tracks to ≈ 1 cm.
        """
        return SMCGains()

    @staticmethod
    def tuned_structure() -> SMCGains:
        """Re-tuned gains in the paper's structure (no integral, no preview; the command
        filter's feed-forward rate is limited to 2 rad/s roll/pitch, 1 rad/s yaw).

        Motion poles (s + λ₁)(s + k₂ + κ₁) = (s + 4)(s + 6), attitude (s + 30)(s + 12), a
        boundary layer of constant in-layer gain κ (Slotine's rule) and a 40 rad/s command
        filter: the fastest motion loop the lagging attitude can carry at 50 Hz.
        """
        return SMCGains(
            c1=2.0,
            k1=2.0,
            k2=2.0,
            c2=15.0,
            k3=15.0,
            k4=8.0,
            layer_gain1=4.0,
            layer_gain2=4.0,
            filter_omega=40.0,
            filter_rate_limit=(2.0, 2.0, 1.0),
        )

    @staticmethod
    def tuned() -> SMCGains:
        """:meth:`tuned_structure` plus two additions beyond the paper (the closed loop's default):

        - an integral sliding surface (k_i = 4 s⁻², conditional on being inside the layer)
          that removes the steady error of unmodelled drag and wind, which the paper's
          memoryless law can only shrink by gain the cascade cannot carry;
        - a feed-forward preview of 80 ms (p̈_d sampled ahead by ≈ the filter + actuator
          lag), so a planned acceleration step (entering a turn) arrives on time.

        Chosen by grid search (``bench/tracking.py --tune``) on max tracking error over a
        lane–U-turn–lane flown by 5 drones in calm air and in the bench's field conditions,
        rejecting any candidate that does not settle a 2 m and a 5 cm position step.
        """
        return replace(SMCGains.tuned_structure(), ki1=4.0, preview=0.08)

    @staticmethod
    def autopilot() -> SMCGains:
        """:meth:`tuned` for a motion loop whose Θ_d an autopilot's attitude controller flies
        with a lag of ≈ 0.15 s (the service's ``smc`` mode, ``GCS_SMC_GAINS=autopilot``).

        Through gcs.sim's cascade (PX4's attitude and rate loops on the 25 kg sprayer's
        inertia and torque limits) and a 20 Hz link, :meth:`tuned`'s horizontal loop
        (velocity gain 10 s⁻¹) limit-cycles at ≈ 1 Hz with ±35° of pitch and ±2 m/s along
        the lane, and the guard held every paper-field flight; this one completes it. PX4
        SITL's small SIH quad answers faster: there :meth:`tuned` tracks better (paper field,
        cross-track p95 0.61 m against 0.88 m), so it stays the default. Horizontally: poles
        (s + 1.5)(s + 3), no integral (the drag it was for is fed forward,
        :mod:`gcs.control.drag`), a 0.2 s preview (the attitude lag); vertically the thrust
        acts at once and :meth:`tuned`'s gains stay.
        """
        t = SMCGains.tuned()
        assert isinstance(t.c1, float) and isinstance(t.k1, float) and isinstance(t.k2, float)
        assert isinstance(t.layer_gain1, float) and isinstance(t.ki1, float)
        return replace(
            t,
            c1=(0.75, 0.75, t.c1),
            k1=(0.75, 0.75, t.k1),
            k2=(1.0, 1.0, t.k2),
            layer_gain1=(2.0, 2.0, t.layer_gain1),
            ki1=(0.0, 0.0, t.ki1),
            preview=0.2,
        )

    @staticmethod
    def preset(name: str) -> SMCGains:
        """``"paper"``, ``"tuned-structure"``, ``"tuned"`` or ``"autopilot"``."""
        presets = {
            "paper": SMCGains.paper,
            "tuned-structure": SMCGains.tuned_structure,
            "tuned": SMCGains.tuned,
            "autopilot": SMCGains.autopilot,
        }
        if name not in presets:
            raise ValueError(f"unknown SMC preset {name!r}; choose one of {sorted(presets)}")
        return presets[name]()

    def with_bounds(self, d_v: np.ndarray, d_w: np.ndarray) -> SMCGains:
        """The same gains with D_v, D_ω set from disturbance bounds."""
        return replace(
            self,
            d_v=tuple(float(x) for x in d_v),
            d_w=tuple(float(x) for x in d_w),
        )


def sat(x: np.ndarray, width: float | np.ndarray) -> np.ndarray:
    """Boundary-layer saturation sat(x/Φ) per component; Φ = 0 is the sign function."""
    if np.all(np.asarray(width) <= 0.0):
        return np.sign(x)
    return np.clip(x / width, -1.0, 1.0)


def layer_widths(gains: SMCGains) -> tuple[np.ndarray | float, np.ndarray | float]:
    """(Φ₁, Φ₂): fixed widths, or (η + D)/κ per axis when a layer gain κ is given.

    With Slotine's rule the robust term is a linear gain κ inside the layer whatever the
    disturbance bound, so a larger D widens the layer instead of raising the loop gain.
    """
    g = gains
    d1 = g.eta1 + np.asarray(g.d_v)
    w1 = g.phi1 if g.layer_gain1 is None else d1 / np.asarray(g.layer_gain1)
    w2 = g.phi2 if g.layer_gain2 is None else (g.eta2 + np.asarray(g.d_w)) / g.layer_gain2
    return w1, w2


def _cross_term(s: np.ndarray, a: np.ndarray, b: np.ndarray, eps: float) -> np.ndarray:
    """S (a·b)/(‖S‖² + ε): the reading of (Sᵀ)⁻¹ aᵀb, row-wise."""
    ab = np.einsum("ij,ij->i", a, b)
    ss = np.einsum("ij,ij->i", s, s)
    return s * (ab / (ss + eps))[:, None]


@dataclass(frozen=True)
class MotionOutput:
    """One motion-loop evaluation for N drones."""

    u: np.ndarray  # (N, 3) desired acceleration [m/s²] before the limits
    s1: np.ndarray  # (N, 3) sliding variable S₁
    e1: np.ndarray  # (N, 3) position error
    command: ThrustAttitude  # thrust [N] and Θ_d after the limits


def motion_law(
    p: np.ndarray,
    v: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    gains: SMCGains,
    sigma: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The motion loop's desired acceleration u (N, 3), with S₁ and e₁ (pure).

    ``sigma`` is ∫e₁ dt for the optional integral surface (``gains.ki1 > 0``); the law then
    also cancels its derivative, ``−k_i e₁``, so that Ṡ₁ keeps the paper's form — with e₁
    clipped to the integral zone, so a large error is flown out by the paper's law alone.
    """
    g = gains
    c1, k1, k2, ki1 = (np.asarray(x, dtype=float) for x in (g.c1, g.k1, g.k2, g.ki1))
    e1 = p - p_d
    de1 = v - v_d
    e2 = de1 + c1 * e1
    s1 = k1 * e1 + e2
    u = a_d - (k1 + c1) * de1
    if g.integrates and sigma is not None:
        s1 = s1 + ki1 * sigma
        u = u - ki1 * np.clip(e1, -g.integral_zone, g.integral_zone)
    robust = (g.eta1 + np.asarray(g.d_v)) * sat(s1, layer_widths(g)[0])
    u = u - k2 * s1 - robust - _cross_term(s1, e1, e2, g.eps1)
    return u, s1, e1


def _w_times(att: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Wω, Ẇω) for the current attitude and rates, W guarded at |cos θ| ≥ COS_THETA_GUARD."""
    sf, cf = np.sin(att[:, 0]), np.cos(att[:, 0])
    ct_raw = np.cos(att[:, 1])
    ct = np.copysign(np.maximum(np.abs(ct_raw), COS_THETA_GUARD), ct_raw)
    st = np.copysign(np.sqrt(1.0 - ct * ct), np.sin(att[:, 1]))
    inv_ct = 1.0 / ct
    tt = st * inv_ct
    q, r = omega[:, 1], omega[:, 2]
    a = q * sf + r * cf
    wo = np.empty_like(omega)
    wo[:, 0] = omega[:, 0] + a * tt
    wo[:, 1] = q * cf - r * sf
    wo[:, 2] = a * inv_ct
    # Ẇω with ω held: d/dt of each row of W, times ω; ȧ = (q cφ − r sφ) φ̇ = θ̇ φ̇.
    da = wo[:, 1] * wo[:, 0]
    wdot = np.empty_like(omega)
    wdot[:, 0] = da * tt + a * wo[:, 1] * inv_ct * inv_ct
    wdot[:, 1] = -a * wo[:, 0]
    wdot[:, 2] = (da + a * tt * wo[:, 1]) * inv_ct
    return wo, wdot


def _w_inv_apply(att: np.ndarray, x: np.ndarray) -> np.ndarray:
    """W⁻¹ x row-wise (ω = W⁻¹ Θ̇), defined for every attitude."""
    sf, cf = np.sin(att[:, 0]), np.cos(att[:, 0])
    st, ct = np.sin(att[:, 1]), np.cos(att[:, 1])
    out = np.empty_like(x)
    out[:, 0] = x[:, 0] - st * x[:, 2]
    ctx = ct * x[:, 2]
    out[:, 1] = cf * x[:, 1] + sf * ctx
    out[:, 2] = cf * ctx - sf * x[:, 1]
    return out


def inertia_torque(omega_dot: np.ndarray, omega: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """Γ = J ω̇ + ω × Jω for a diagonal J given as (3,)."""
    j = np.asarray(inertia, dtype=float)
    jw = omega * j
    gyro = omega[:, [1, 2, 0]] * jw[:, [2, 0, 1]] - omega[:, [2, 0, 1]] * jw[:, [1, 2, 0]]
    return j * omega_dot + gyro


def attitude_law(
    att: np.ndarray,
    omega: np.ndarray,
    att_d: np.ndarray,
    att_d_dot: np.ndarray,
    att_d_ddot: np.ndarray,
    inertia: np.ndarray,
    gains: SMCGains,
) -> tuple[np.ndarray, np.ndarray]:
    """The attitude loop's torque Γ (N, 3) [N·m, body] and S₂ (pure, before actuator limits)."""
    g = gains
    e3 = att - att_d
    e3[:, 2] = (e3[:, 2] + np.pi) % (2.0 * np.pi) - np.pi
    wo, wdot_o = _w_times(att, omega)
    de3 = wo - att_d_dot
    e4 = de3 + g.c2 * e3
    s2 = g.k3 * e3 + e4
    sat2 = sat(s2, layer_widths(g)[1])
    nu = (
        att_d_ddot
        - (g.k3 + g.c2) * de3
        - g.k4 * s2
        - g.eta2 * sat2
        - _cross_term(s2, e3, e4, g.eps2)
    )
    omega_dot = _w_inv_apply(att, nu - wdot_o) - np.asarray(g.d_w) * sat2
    return inertia_torque(omega_dot, omega, inertia), s2


@dataclass
class CommandFilter:
    """Critically damped 2nd-order filter ẍ = ω²(u − x) − 2ωẋ, with a limit on the ẋ it outputs.

    Gives a smooth Θ_d with its first two derivatives (command-filtered backstepping, Farrell
    et al.); the step is the exact solution for u held over dt. Beyond ``rate_limit`` the
    feed-forward rate ẋ is clipped (and ẍ zeroed) while x itself is not: on a large step the
    attitude loop's feedback, not a feed-forward the torque limits cannot deliver, brings
    the vehicle over (without it the flown tilt overshoots the 35° limit by ≈ 19°).
    Rate-limiting x as well, or clipping ẍ, was tried and rejected: both put a saturation
    inside the loop that limit-cycles after a large step. Yaw is filtered on the unwrapped
    angle: the input is moved to the branch nearest the filter state.
    """

    omega: float
    rate_limit: np.ndarray | float = np.inf  # per axis [rad/s]
    x: np.ndarray | None = None
    xd: np.ndarray | None = None

    def reset(self, x0: np.ndarray) -> None:
        self.x = np.array(x0, dtype=float)
        self.xd = np.zeros_like(self.x)

    def update(self, u: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance by dt toward u; returns (x, ẋ, ẍ) at the end of the step."""
        u = np.array(u, dtype=float)
        if self.x is None or self.xd is None:
            self.reset(u)
        assert self.x is not None and self.xd is not None
        u[:, 2] = self.x[:, 2] + wrap_pi(u[:, 2] - self.x[:, 2])
        w = self.omega
        y0 = self.x - u
        a = y0
        b = self.xd + w * y0
        ex = np.exp(-w * dt)
        x = u + (a + b * dt) * ex
        xd = (b - w * (a + b * dt)) * ex
        xdd = w * w * (a + b * dt) * ex - 2.0 * w * b * ex
        over = np.abs(xd) > self.rate_limit
        if np.any(over):
            xd = np.clip(xd, -self.rate_limit, self.rate_limit)
            xdd = np.where(over, 0.0, xdd)
        self.x, self.xd = x, xd
        return x.copy(), xd.copy(), xdd


@dataclass
class SMCController:
    """Both loops for N drones, with the command-filter state (the laws themselves are pure).

    ``params`` is the controller's (nominal) model: mass from the tank level, J, limits.
    """

    params: VehicleParams
    gains: SMCGains = field(default_factory=SMCGains)
    mass_feedforward: bool = True
    _filter: CommandFilter | None = None
    _att_d: np.ndarray | None = None
    _sigma: np.ndarray | None = None

    def mass_estimate(self, tank_l: np.ndarray) -> np.ndarray:
        """m̂: from the tank level, or the full take-off mass without feed-forward."""
        tank_l = np.asarray(tank_l, dtype=float)
        if self.mass_feedforward:
            return self.params.mass(tank_l)
        return np.full(tank_l.shape, self.params.full_mass)

    def motion(
        self,
        p: np.ndarray,
        v: np.ndarray,
        p_d: np.ndarray,
        v_d: np.ndarray,
        a_d: np.ndarray,
        yaw_d: np.ndarray,
        tank_l: np.ndarray,
        dt: float = 0.02,
    ) -> MotionOutput:
        """Motion loop: thrust [N] and Θ_d; Θ_d is also kept for :meth:`attitude`.

        ``a_d`` is the feed-forward the caller sampled (at ``t + gains.preview``); ``dt`` is
        the loop period, used only by the integral surface. The integral is conditional:
        σ grows only on axes inside the boundary layer, with |e₁| < ``integral_zone`` and no
        limit active (no wind-up while a large error is being flown out), and is clamped to
        ``sigma_max``.
        """
        g = self.gains
        if g.integrates and self._sigma is None:
            self._sigma = np.zeros_like(np.asarray(p, dtype=float))
        u, s1, e1 = motion_law(p, v, p_d, v_d, a_d, g, self._sigma)
        cmd = acceleration_to_thrust_attitude(u, yaw_d, self.mass_estimate(tank_l), self.params)
        if g.integrates and self._sigma is not None:
            inside = (np.abs(s1) < layer_widths(g)[0]) & (np.abs(e1) < g.integral_zone)
            inside &= ~cmd.saturated[:, None]
            self._sigma = np.clip(
                self._sigma + np.where(inside, e1 * dt, 0.0), -g.sigma_max, g.sigma_max
            )
        self._att_d = cmd.att
        return MotionOutput(u=u, s1=s1, e1=e1, command=cmd)

    def attitude(self, att: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
        """Attitude loop toward the last Θ_d: torque [N·m] within the actuator limits."""
        if self._att_d is None:
            raise RuntimeError("call motion() before attitude()")
        if self._filter is None:
            self._filter = CommandFilter(
                self.gains.filter_omega, rate_limit=np.asarray(self.gains.filter_rate_limit)
            )
            self._filter.reset(self._att_d)
        x, xd, xdd = self._filter.update(self._att_d, dt)
        torque, _ = attitude_law(
            att, omega, x, xd, xdd, np.asarray(self.params.inertia), self.gains
        )
        tmax = np.asarray(self.params.max_torque)
        return np.clip(torque, -tmax, tmax)
