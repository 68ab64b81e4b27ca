"""Adaptive hand-level tracking, the part of eq. 46 that every controlled vehicle shares.

Given a reference hand velocity ``v_f`` and its rate ``v̇_f``, eq. 46a and 46d read

    ṽ  = ṗ − v_f
    τ  = −k_a ṽ + Y(θ, φ, θ̇, φ̇, ṗ, v_f, v̇_f) ϕ̂ + τ_extra        (46a; τ_extra = −κ Rᵀβ for the formation)
    ϕ̂̇ = −Γ Yᵀ ṽ                                               (46d)

and the body input is ``τ̄ = Tᵀ τ`` (τ = Jᵀτ̄, eq. 9). The formation expert (baselines) and the
HOV autopilot (``target``) both call ``tracking_input`` and keep their ϕ̂ in a
``ParameterEstimator``, advanced by one forward Euler step per control period; which of their
vehicles adapt this tick is ``adaptation_frozen``'s to say.

The paper's eq. 46d is a pure gradient law started at ϕ̂(0) = 0. Under disturbances that no
parameter explains (a thruster lag, a current, noisy or delayed views, a clipped input) such a
law drifts without bound: ϕ̂ reached 10⁷-10⁸ within seconds here, with a true mass of 10 kg.
``ParameterEstimator`` adds the standard remedies of robust adaptive control (Ioannou & Sun,
*Robust Adaptive Control*, ch. 8), each a field of ``Gains``:

* **projection** onto the box Π = ϕ₀ ± (ρ|ϕ₀| + ε) around the nominal ϕ₀ of the configuration
  (``adapt_bound`` = ρ, ``adapt_floor`` = ε), and ϕ̂(0) = ϕ₀ (``adapt_start="nominal"``);
* **σ-modification** ``ϕ̂̇ = −Γ (Yᵀṽ + σ (ϕ̂ − ϕ₀))`` (``adapt_sigma``);
* **freezing** (anti-windup): no update for a vehicle whose τ̄ was clipped, whose pitch guard
  acted, or whose view is stale, where the gradient would integrate an error the law cannot act on.

Why the projection keeps Theorem 1's argument: with W_m = κ W_β + ½ ṽᵀMṽ + ½ ϕ̃ᵀΓ⁻¹ϕ̃ (ϕ̃ = ϕ̂ − ϕ)
the unprojected law gives Ẇ_m = −κ k_v βᵀβ − k_a ṽᵀṽ. For Γ = γ I the box clip is the
Γ⁻¹-weighted Euclidean projection onto the convex Π; if the true ϕ lies in Π, projecting never
moves ϕ̂ away from it (‖Proj(x) − ϕ‖ ≤ ‖x − ϕ‖ for every x), so ϕ̃ᵀΓ⁻¹ϕ̃ after a projected step is no
larger than after the unprojected one and Ẇ_m ≤ −κ k_v βᵀβ − k_a ṽᵀṽ still holds, while ϕ̂ stays
bounded whatever the disturbance. Freezing sets ϕ̂̇ = 0, which drops the cross term ϕ̃ᵀYᵀṽ from
Ẇ_m: on those ticks the argument is lost (as it is anyway when τ̄ saturates) but ϕ̂ cannot wind up.
The ``paper`` preset keeps eq. 46d as printed: ϕ̂(0) = 0, no projection, no σ, no freezing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..compiled import control as control_kernels
from ..compiled.dispatch import accelerated
from ..physics.dynamics import hand_force_to_body, regressor
from ..validation import (
    MAX_GAIN,
    MAX_LENGTH,
    MAX_TIME,
    coerce_fields,
    require_at_most,
    require_nonnegative,
    require_positive,
)

Array = np.ndarray

__all__ = [
    "tracking_input",
    "adaptation_frozen",
    "ParameterEstimator",
    "pitch_guard",
    "Gains",
    "GAIN_PRESETS",
    "PRESET_CONTROL_DT",
]


@accelerated(control_kernels.tracking_input)
def tracking_input(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    extra: Array | None = None,
    trig: Array | None = None,
) -> tuple[Array, Array, Array]:
    """τ̄ of eq. 46a for a set of vehicles, with what eq. 46d needs.

    Args:
        pitch, yaw: (..., ) [rad].
        body_velocity: η (..., 3); its rates w_θ, w_φ are θ̇, φ̇.
        hand_velocity: measured ṗ (..., 3) [m/s].
        hand_length: L (...,) [m].
        v_ref, v_ref_dot: v_f and v̇_f (..., 3) [m/s, m/s²].
        phi_hat: ϕ̂ (..., 12).
        k_a: velocity-error gain [kg/s].
        extra: optional additional hand-level force (..., 3) [N], e.g. −κ Rᵀβ.
        trig: optional (..., 4) cos θ, sin θ, cos φ, sin φ of ``pitch`` and ``yaw``, when the
            caller has them (``Sim.attitude_trig``): the compiled kernel reads them instead of
            taking them again; the numpy reference always takes its own.

    Returns:
        (τ̄ (..., 3) body input before saturation, the regressor Y (..., 3, 12), ṽ (..., 3)).
    """
    v_err = hand_velocity - v_ref
    Y = regressor(pitch, yaw, body_velocity[..., 1], body_velocity[..., 2], hand_velocity, v_ref, v_ref_dot)
    tau = -k_a * v_err + np.einsum("...ij,...j->...i", Y, phi_hat)
    if extra is not None:
        tau = tau + extra
    return hand_force_to_body(pitch, yaw, tau, hand_length), Y, v_err


class ParameterEstimator:
    """ϕ̂ of a set of vehicles, (*shape, 12), adapted by eq. 46d with the remedies of the module
    docstring as ``gains`` asks.

    Args:
        shape: the leading shape, e.g. (B, m).
        nominal: ϕ₀ (12,) of the configuration's vehicle (``dynamics.parameter_vector``); None
            means zeros (then only the paper's form is meaningful).
        gains: ``Gains`` (``gamma``, ``adapt_start``, ``adapt_bound``, ``adapt_floor``, ``adapt_sigma``).
    """

    def __init__(self, shape: tuple[int, ...], nominal: Array | None, gains: "Gains") -> None:
        self.gains = gains
        self.nominal = np.zeros(12) if nominal is None else np.asarray(nominal, dtype=float).reshape(12)
        self.start = self.nominal if gains.adapt_start == "nominal" else np.zeros(12)
        if gains.adapt_bound is None:
            self.lower = self.upper = None
        else:
            half = gains.adapt_bound * np.abs(self.nominal) + gains.adapt_floor
            self.lower, self.upper = self.nominal - half, self.nominal + half
        self.phi_hat = np.broadcast_to(self.start, tuple(shape) + (12,)).copy()
        self._guard = np.array([gains.guard_angle, gains.guard_stiffness, gains.guard_damping])

    def reset(self, mask: Array | None = None) -> None:
        """ϕ̂ ← its start (ϕ₀, or 0 for the paper's law) in the rows of the boolean ``mask``."""
        if mask is None:
            self.phi_hat[:] = self.start
        else:
            self.phi_hat[np.asarray(mask)] = self.start

    def _tick_kernel(
        self,
        pitch,
        yaw,
        body_velocity,
        hand_velocity,
        hand_length,
        v_ref,
        v_ref_dot,
        dt,
        extra=None,
        limits=None,
        message_age=None,
        trig=None,
        saturate=False,
    ) -> Array:
        g = self.gains
        stale = None
        if g.adapt_freeze and message_age is not None:
            stale = np.max(message_age, axis=-1, keepdims=True) > g.stale_after
        tau_bar, self.phi_hat = control_kernels.adaptive_tick(
            pitch,
            yaw,
            body_velocity,
            hand_velocity,
            hand_length,
            v_ref,
            v_ref_dot,
            self.phi_hat,
            g.k_a,
            extra,
            self._guard,
            g.adapt_freeze,
            limits,
            stale,
            g.gamma * dt,
            g.adapt_sigma,
            self.nominal,
            self.lower,
            self.upper,
            trig,
            saturate,
        )
        return tau_bar

    @accelerated(_tick_kernel)
    def tick(
        self,
        pitch: Array,
        yaw: Array,
        body_velocity: Array,
        hand_velocity: Array,
        hand_length: Array,
        v_ref: Array,
        v_ref_dot: Array,
        dt: float,
        extra: Array | None = None,
        limits: Array | None = None,
        message_age: Array | None = None,
        trig: Array | None = None,
        saturate: bool = False,
    ) -> Array:
        """One control tick of a set of vehicles: τ̄ of eq. 46a (``tracking_input``; arguments as
        there, ``trig`` included) through the ``pitch_guard``, then ϕ̂ adapted over ``dt`` [s] by eq. 46d unless
        ``adaptation_frozen`` (``limits``, ``message_age`` as there). Returns τ̄ (..., 3), before
        saturation, or with ``saturate`` clipped to ``limits`` (the freezing sees it unclipped).
        The escorts' law and the HOV's autopilot both run this."""
        g = self.gains
        tau_bar, Y, v_err = tracking_input(
            pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, self.phi_hat, g.k_a, extra
        )
        tau_bar = pitch_guard(tau_bar, pitch, body_velocity[..., 1], g.guard_angle, g.guard_stiffness, g.guard_damping)
        self.update(Y, v_err, dt, adaptation_frozen(g, tau_bar, pitch, limits, message_age))
        if saturate and limits is not None:
            tau_bar = np.minimum(np.maximum(tau_bar, -limits), limits)  # np.clip's values, less overhead
        return tau_bar

    def update(self, Y: Array, v_err: Array, dt: float, frozen: Array | None = None) -> Array:
        """One step of ``dt`` [s] of ϕ̂̇ = −Γ (Yᵀṽ + σ (ϕ̂ − ϕ₀)), projected onto Π; rows where
        ``frozen`` (*shape) is True keep their ϕ̂. Returns the new ϕ̂."""
        g = self.gains
        rate = np.einsum("...ji,...j->...i", Y, v_err)
        if g.adapt_sigma:
            rate = rate + g.adapt_sigma * (self.phi_hat - self.nominal)
        step = self.phi_hat - (g.gamma * dt) * rate
        if self.lower is not None:
            step = np.clip(step, self.lower, self.upper)
        if frozen is not None:
            step = np.where(np.asarray(frozen)[..., None], self.phi_hat, step)
        self.phi_hat = step
        return step


def adaptation_frozen(
    gains: "Gains",
    tau_bar: Array,
    pitch: Array,
    limits: Array | None = None,
    message_age: Array | None = None,
) -> Array | None:
    """Which vehicles do not adapt this tick (the freezing of the module docstring), (...,) bool,
    or None when ``gains.adapt_freeze`` is off: τ̄ (..., 3) beyond the actuator ``limits`` (it will
    be clipped), the pitch (...,) beyond the guard angle, or a view (``message_age`` (B, n) [s])
    holding a message older than ``gains.stale_after``."""
    if not gains.adapt_freeze:
        return None
    frozen = np.abs(pitch) > gains.guard_angle
    if limits is not None:
        frozen |= np.any(np.abs(tau_bar) > limits, axis=-1)
    if message_age is not None:
        frozen |= np.max(message_age, axis=-1, keepdims=True) > gains.stale_after
    return frozen


@dataclass(frozen=True)
class Gains:
    """Gains of eq. 46.

    Attributes:
        k_a: velocity-error gain [kg/s] (46a).
        k_v: distance-error gain [1/s] (46b).
        k_t: waypoint-tracking gain [1/s] (46c).
        gamma: adaptation gain Γ = gamma · I (46d).
        pinv_damping: λ [m] of the regularised R⁺ (rigidity.regularized_pinv_apply).
        guard_angle, guard_stiffness, guard_damping: the pitch guard beyond the paper
            (``pitch_guard``) [rad, N·m/rad, N·m·s/rad].
        adapt_start: ϕ̂(0): ``"nominal"`` (ϕ₀ of the configuration) or ``"zero"`` (the paper).
        adapt_bound: ρ, the projection box's half-width relative to |ϕ₀|; None: no projection.
        adapt_floor: ε, the box's absolute margin (ϕ's units) for entries with ϕ₀ = 0.
        adapt_sigma: σ of the σ-modification [1/s·Γ⁻¹] (0: none).
        adapt_freeze: no adaptation while τ̄ is clipped, the pitch guard acts or the view is stale.
        stale_after: a view with a message older than this [s] counts as stale.
        cross_weight: κ, the weight of the formation term −κ Rᵀβ of eq. 46a (the paper: 1); with
            W_m = κ W_β + ½ ṽᵀMṽ + ½ ϕ̃ᵀΓ⁻¹ϕ̃ Theorem 1 holds for any κ > 0. The term is a spring of
            stiffness 2κσ²(R) that sensor noise on positions drives directly: a small κ keeps the
            noise out, a large one pulls a scattered start together faster.
        cross_delay: τ_ref [s]: behind an acoustic link of nominal delay τ the weight is
            κ / (1 + τ/τ_ref) (the spring acts on neighbours' positions τ old, and a delayed stiff
            spring loses its phase margin); None: no scheduling.
        cross_schedule: what τ is: ``"nominal"``, the link's configured delay, or ``"measured"``,
            the mean age of the messages the vehicle holds from the others, each tick (what the
            link really does: lateness, losses and range as they come).
        lag_response: T_r [s], the response time thruster-lag compensation gives the thrust
            (``actuation.LagCompensator``; it acts where the scenario has a thruster lag); None:
            none (the paper).
        cross_length: reference edge length ℓ [m] normalising the term, κ (ℓ/d̄)², with d̄ the RMS
            desired edge length, so that its stiffness does not grow with the formation's size;
            None: no normalisation (the paper's form).
        output_scale: a factor on the law's saturated τ̄ before it goes to the thrusters (1: the
            law as derived); a tuned preset's overall gain (``escort-env tune``).
    """

    k_a: float = 8.0
    k_v: float = 2.0
    k_t: float = 1.0
    gamma: float = 0.2
    pinv_damping: float = 1e-2
    guard_angle: float = 1.2
    guard_stiffness: float = 50.0
    guard_damping: float = 10.0
    adapt_start: str = "nominal"
    adapt_bound: float | None = 0.5
    adapt_floor: float = 0.05
    adapt_sigma: float = 0.0
    adapt_freeze: bool = True
    stale_after: float = 1.0
    cross_weight: float = 0.5
    cross_length: float | None = 10.0
    cross_delay: float | None = 0.05
    cross_schedule: str = "nominal"
    lag_response: float | None = 0.02
    output_scale: float = 1.0

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_positive(self, ("k_a", "k_v", "k_t", "pinv_damping", "guard_angle", "cross_weight", "stale_after"))
        require_nonnegative(self, ("gamma", "guard_stiffness", "guard_damping", "adapt_floor", "adapt_sigma"))
        if self.adapt_start not in ("nominal", "zero"):
            raise ValueError(f"Gains.adapt_start must be 'nominal' or 'zero', got {self.adapt_start!r}")
        if self.cross_schedule not in ("nominal", "measured"):
            raise ValueError(f"Gains.cross_schedule must be 'nominal' or 'measured', got {self.cross_schedule!r}")
        if self.adapt_bound is not None:
            require_nonnegative(self, ("adapt_bound",))
        if self.cross_length is not None:
            require_positive(self, ("cross_length",))
        if self.lag_response is not None:
            require_positive(self, ("lag_response",))
        if self.cross_delay is not None:
            require_positive(self, ("cross_delay",))
        for name in ("k_a", "k_v", "k_t", "gamma", "guard_stiffness", "guard_damping", "adapt_floor", "adapt_sigma"):
            require_at_most(self, name, MAX_GAIN, "", "a gain that saturates on any error")
        for name in ("cross_weight", "adapt_bound"):
            if getattr(self, name) is not None:
                require_at_most(self, name, MAX_GAIN, "", "a weight that drowns every other term")
        for name in ("pinv_damping", "cross_length"):
            if getattr(self, name) is not None:
                require_at_most(self, name, MAX_LENGTH, "m", "wider than the ocean is deep")
        for name in ("stale_after", "cross_delay", "lag_response"):
            if getattr(self, name) is not None:
                require_at_most(self, name, MAX_TIME, "s", "longer than any episode")
        require_at_most(self, "guard_angle", np.pi / 2, "rad", "the pitch singularity lies at π/2")
        require_positive(self, ("output_scale",))
        require_at_most(self, "output_scale", 10.0, "", "ten times what the law asks for")

    def delay_weight(self, delay: float | Array) -> float | Array:
        """The factor 1 / (1 + τ/τ_ref) on κ for a link of delay τ [s] (1 without scheduling)."""
        return 1.0 if self.cross_delay is None else 1.0 / (1.0 + delay / self.cross_delay)

    def cross_scale(self, distance: Array) -> Array:
        """The weight of −Rᵀβ per scene, κ (ℓ/d̄)², from the desired distances (B, l) [m] → (B,)."""
        if self.cross_length is None:
            return np.full(distance.shape[:-1], self.cross_weight)
        # np.mean's own sum and division (the same bits) without its per-call overhead
        d2 = np.maximum(np.add.reduce(np.square(distance), axis=-1) / distance.shape[-1], 1e-12)
        return self.cross_weight * self.cross_length**2 / d2


#: Gain presets and the control periods each tolerates (spiral, full law, actuator limits and
#: pitch guard on; held by ``tests/test_expert.py``):
#:
#: ===========  ==========================================  ===============================  ===============
#: preset       gains                                       settles (< 0.1 m within 5 s)     does not settle
#: ===========  ==========================================  ===============================  ===============
#: ``paper``    k_a = 5, k_v = 2, k_t = 0.5, Γ = 10 I,      level starts: 1-20 ms;           50 ms
#:              eq. 46d as printed, κ = 1                   random starts: 7/8 seeds at
#:                                                          5 ms, 5/8 at 10 ms, 1/8 at 20 ms
#: ``default``  k_a = 8, k_v = 2, k_t = 1, Γ = 0.2 I,       level and random starts: 5-50 ms 100 ms
#:              projected ϕ̂ from ϕ₀, κ = 0.5 (at 10 m
#:              edges; 0.1 behind a 0.2 s link),
#:              lag compensation T_r = 20 ms
#: ===========  ==========================================  ===============================  ===============
#:
#: docs/equations.md §3.5 reports the paper's gains diverging from 5 ms on without saturation;
#: with the actuator limits they stay bounded. The default's k_a, k_v, k_t, Γ were chosen by a
#: search at 10 ms from the paper's random attitudes (k_a = 10 was as fast on the spiral but
#: diverged on one seamount seed). Its robust adaptation and κ come from measurements under
#: ``realistic`` (README, "The expert under disturbances"; ``benchmarks/robust_figures.py``):
#: with the 0.1 s thruster lag compensated and the navigation filter on, κ = 0.5 holds the
#: formation to 0.03 m RMS under everything but the acoustic delay, and κ = 1 does not
#: (0.57 m); with the 0.2 s delay as well only κ ≤ 0.1 does (0.2: 0.16 m, 1: lost). From the
#: paper's random attitudes a small κ lets a vehicle that turns round late (through the pitch
#: guard) bump the formation past 0.1 m after 4 s; κ = 0.5 settles all 24 seeds within 0.9 s
#: (full law). Hence κ = 0.5 scheduled on the link's nominal delay τ as 0.5 / (1 + τ / 0.05 s).
#: the fields that make eq. 46 the law as printed: ϕ̂(0) = 0, no projection, no freezing,
#: κ = 1 unscaled and unscheduled, no lag compensation
_AS_PRINTED = dict(
    adapt_start="zero",
    adapt_bound=None,
    adapt_freeze=False,
    cross_weight=1.0,
    cross_length=None,
    cross_delay=None,
    lag_response=None,
)

GAIN_PRESETS: dict[str, Gains] = {
    "paper": Gains(k_a=5.0, k_v=2.0, k_t=0.5, gamma=10.0, **_AS_PRINTED),
    "default": Gains(),
    # the default's gains with eq. 46 as printed: the baseline the robustness curves compare against
    "plain": Gains(**_AS_PRINTED),
}

#: Control period [s] each preset is meant to run at.
PRESET_CONTROL_DT: dict[str, float] = {"paper": 0.001, "default": 0.01, "plain": 0.01}


def pitch_guard(
    tau_bar: Array, pitch: Array, pitch_rate: Array, guard_angle: float, stiffness: float, damping: float
) -> Array:
    """Override the pitch torque beyond ``guard_angle`` to steer back toward level (docs/equations.md §6.1).

    The hand-point law is blind to pitch: a vehicle that starts facing away from its
    reference may try to flip over in pitch, through the ``1/cos θ`` singularity of J. Beyond
    ``guard_angle`` [rad] a spring ``stiffness`` [N·m/rad] and damper ``damping`` [N·m·s/rad]
    are added to the pitch torque and a demand that pitches further out is dropped, so
    that turning happens in yaw, where J is regular.
    Inside the guard angle τ̄ is untouched and eq. 46 holds as designed.
    """
    excess = pitch - np.clip(pitch, -guard_angle, guard_angle)
    outward_rate = (excess * pitch_rate) > 0
    # Beyond the guard angle a demand that pitches further out is dropped: near the
    # singularity the law's demands grow like 1/cos θ and would overpower any spring.
    outward_push = (excess * tau_bar[..., 1]) > 0
    correction = -stiffness * excess - damping * np.where(outward_rate, pitch_rate, 0.0)
    out = np.array(tau_bar, dtype=float, copy=True)
    out[..., 1] = np.where(outward_push, 0.0, out[..., 1]) + correction
    return out
