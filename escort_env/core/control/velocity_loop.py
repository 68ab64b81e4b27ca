"""The inner loop of the velocity action mode: each vehicle tracks a commanded hand velocity.

In ``action_mode="velocity"`` an agent does not command its thrusters: it commands the velocity
of its hand point v_c [m/s] (world frame), and the vehicle's own feedback-linearising loop turns
it into τ̄ every control tick with the nominal model — the computed-torque form of eq. 46a with
the reference v_f = v_c held, v̇_f = 0 and the nominal parameters ϕ₀ (no adaptation):

    τ = −k_a (ṗ − v_c) + Y(θ, φ, θ̇, φ̇, ṗ, v_c, 0) ϕ₀,    τ̄ = Tᵀ τ   (eq. 9)

so that, on the nominal plant, ṗ follows v_c with the time constant m / k_a. It runs on what the
vehicle measures of itself (attitude, body velocity, hand velocity: ``World.motion`` and
``World.measured``), as the expert does, and shares ``adaptive.tracking_input`` with it: no
second copy of the law.

``VelocityExpert`` is the RG-SAPF expert expressed in this mode: its action is the formation
law's reference velocity v_f (eq. 46b) as a fraction of ``max_speed``, which the loop then
tracks in place of the expert's adaptive τ̄ (eq. 46a): the same comparison holds in both modes.
"""

from __future__ import annotations

import numpy as np

from ..physics.dynamics import VehicleParams, parameter_vector
from .adaptive import tracking_input
from .expert import RGSAPFExpert

Array = np.ndarray

__all__ = ["VelocityLoop", "VelocityExpert"]


class VelocityLoop:
    """τ̄ that makes each hand point follow a commanded velocity, for (B, A) vehicles.

    Args:
        vehicle: the nominal vehicle (what the loop's model assumes).
        limits: the actuator limits (3,) [N, N·m, N·m]: τ̄ is returned as a fraction of them,
            clipped to [−1, 1].
        max_speed: the speed an action of ±1 commands on each axis [m/s].
        k_a: the loop's velocity-error gain [kg/s] (bandwidth k_a / m).
    """

    def __init__(self, vehicle: VehicleParams, limits: Array, max_speed: float, k_a: float) -> None:
        self.phi = parameter_vector(vehicle)
        self.hand_length = float(vehicle.hand_length)
        self.limits = np.asarray(limits, dtype=float)
        self.max_speed = float(max_speed)
        self.k_a = float(k_a)

    def command(self, action: Array, pitch: Array, yaw: Array, body_velocity: Array, hand_velocity: Array) -> Array:
        """Normalised τ̄ (B, A, 3) for actions (B, A, 3) in [−1, 1] and the vehicles' measured
        pitch, yaw (B, A), body velocity and hand velocity (B, A, 3)."""
        v_c = self.max_speed * np.asarray(action, dtype=float)
        phi = np.broadcast_to(self.phi, v_c.shape[:-1] + self.phi.shape)
        length = np.full(v_c.shape[:-1], self.hand_length)
        tau, _, _ = tracking_input(
            pitch, yaw, body_velocity, hand_velocity, length, v_c, np.zeros_like(v_c), phi, self.k_a
        )
        return np.clip(tau / self.limits, -1.0, 1.0)


class VelocityExpert(RGSAPFExpert):
    """The expert's reference velocity v_f / ``max_speed`` as a velocity-mode action (B, m, 3),
    clipped to [−1, 1]; built by ``escort_env.policy.make_velocity_expert``."""

    def __init__(self, *args, max_speed: float = 1.5, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.max_speed = float(max_speed)

    def act(self, obs) -> Array:
        v_f, _, _, beta = self.reference(obs)
        self.last_beta = beta
        return np.clip(v_f / self.max_speed, -1.0, 1.0)
