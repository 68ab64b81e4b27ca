"""Adaptive hand-level tracking, the part of eq. 46 that every controlled vehicle shares.

Given a reference hand velocity ``v_f`` and its rate ``v̇_f``, eq. 46a and 46d read

    ṽ  = ṗ − v_f
    τ  = −k_a ṽ + Y(θ, φ, θ̇, φ̇, ṗ, v_f, v̇_f) ϕ̂ + τ_extra        (46a; τ_extra = −Rᵀβ for the formation)
    ϕ̂̇ = −Γ Yᵀ ṽ                                               (46d)

and the body input is ``τ̄ = Tᵀ τ`` (τ = Jᵀτ̄, eq. 9). The formation expert (baselines) and the
HOV autopilot (``target``) both call ``adaptive_tracking``; ϕ̂ is advanced with a forward
Euler step of one control period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .dynamics import hand_force_to_body, regressor
from .validation import require_nonnegative, require_positive

Array = np.ndarray

__all__ = ["adaptive_tracking", "pitch_guard", "Gains", "GAIN_PRESETS", "PRESET_CONTROL_DT"]


def adaptive_tracking(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    gamma: float,
    dt: float,
    extra: Array | None = None,
) -> tuple[Array, Array]:
    """One control tick of eq. 46a/46d for a set of vehicles.

    Args:
        pitch, yaw: (..., ) [rad].
        body_velocity: η (..., 3); its rates w_θ, w_φ are θ̇, φ̇.
        hand_velocity: measured ṗ (..., 3) [m/s].
        hand_length: L (...,) [m].
        v_ref, v_ref_dot: v_f and v̇_f (..., 3) [m/s, m/s²].
        phi_hat: ϕ̂ (..., 12).
        k_a: velocity-error gain [kg/s].
        gamma: adaptation gain Γ (scalar times identity).
        dt: control period [s] over which ϕ̂̇ is integrated.
        extra: optional additional hand-level force (..., 3) [N], e.g. −Rᵀβ.

    Returns:
        (τ̄ (..., 3) body input before saturation, ϕ̂ after one period (..., 12)).
    """
    v_err = hand_velocity - v_ref
    Y = regressor(pitch, yaw, body_velocity[..., 1], body_velocity[..., 2], hand_velocity, v_ref, v_ref_dot)
    tau = -k_a * v_err + np.einsum("...ij,...j->...i", Y, phi_hat)
    if extra is not None:
        tau = tau + extra
    phi_next = phi_hat - (gamma * dt) * np.einsum("...ji,...j->...i", Y, v_err)
    return hand_force_to_body(pitch, yaw, tau, hand_length), phi_next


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
    """

    k_a: float = 8.0
    k_v: float = 2.0
    k_t: float = 1.0
    gamma: float = 0.2
    pinv_damping: float = 1e-2
    guard_angle: float = 1.2
    guard_stiffness: float = 50.0
    guard_damping: float = 10.0

    def __post_init__(self) -> None:
        require_positive(self, ("k_a", "k_v", "k_t", "pinv_damping", "guard_angle"))
        require_nonnegative(self, ("gamma", "guard_stiffness", "guard_damping"))


#: Gain presets and the control periods each tolerates (spiral, full law, actuator limits and
#: pitch guard on; held by ``tests/test_expert.py``):
#:
#: ===========  ======================================  =================================  ===============
#: preset       gains                                   settles (< 0.1 m within 5 s)       does not settle
#: ===========  ======================================  =================================  ===============
#: ``paper``    k_a = 5, k_v = 2, k_t = 0.5, Γ = 10 I   level starts: 1-20 ms;             50 ms
#:                                                      random starts: 7/8 seeds at 5 ms,
#:                                                      5/8 at 10 ms, 1/8 at 20 ms
#: ``default``  k_a = 8, k_v = 2, k_t = 1, Γ = 0.2 I    level and random starts: 5-20 ms   50 ms
#: ===========  ======================================  =================================  ===============
#:
#: MATH §3 reports the paper's gains diverging from 5 ms on without saturation; with the
#: actuator limits they stay bounded. ``default`` was chosen by a search at 10 ms from the
#: paper's random attitudes: with the full law every edge error is below 0.1 m within 2.2 s on
#: 24 of 24 seeds (the paper claims 4 s); k_a = 10 was as fast on the spiral but diverged on
#: one seamount seed (too close to the discrete-time limit of the light yaw direction).
GAIN_PRESETS: dict[str, Gains] = {
    "paper": Gains(k_a=5.0, k_v=2.0, k_t=0.5, gamma=10.0),
    "default": Gains(),
}

#: Control period [s] each preset is meant to run at.
PRESET_CONTROL_DT: dict[str, float] = {"paper": 0.001, "default": 0.01}


def pitch_guard(
    tau_bar: Array, pitch: Array, pitch_rate: Array, guard_angle: float, stiffness: float, damping: float
) -> Array:
    """Override the pitch torque beyond ``guard_angle`` to steer back toward level (MATH §6.1).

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
