"""The HOV's own autopilot: it tracks the planned waypoint with the leader's row of eq. 46.

With the HOV outside the formation law, its reference hand velocity is
``v_f,n = v_d = v_t + k_t (p_t − p_n)`` (46c) and ``v̇_f,n = v̇_t + k_t (v_t − ṗ_n)``; eq.
46a/46d (``adaptive_tracking``) turn it into τ̄ with its own adaptive estimate ϕ̂ (reset per
episode). The escorts are told ``e_t`` and ``v_d`` (the broadcast of DESIGN.md).
"""

from __future__ import annotations

import numpy as np

from .adaptive import Gains, adaptive_tracking, pitch_guard

Array = np.ndarray

__all__ = ["TargetAutopilot", "desired_velocity"]


def desired_velocity(
    waypoint: Array,
    waypoint_velocity: Array,
    waypoint_accel: Array,
    hov_position: Array,
    hov_velocity: Array,
    k_t: float,
) -> tuple[Array, Array]:
    """v_d = v_t + k_t e_t (46c) and its rate v̇_t + k_t (v_t − ṗ_n), each (B, 3)."""
    e_t = waypoint - hov_position
    return waypoint_velocity + k_t * e_t, waypoint_accel + k_t * (waypoint_velocity - hov_velocity)


class TargetAutopilot:
    """Adaptive waypoint tracker of the HOV, batched over B scenes."""

    def __init__(self, gains: Gains, num_scenes: int, control_dt: float) -> None:
        self.gains = gains
        self.control_dt = control_dt
        self.phi_hat = np.zeros((num_scenes, 12))

    def reset(self, mask: Array | None = None) -> None:
        """ϕ̂ ← 0 for the scenes in ``mask`` (all by default), as the paper's ϕ̂(0) = 0."""
        if mask is None:
            self.phi_hat[:] = 0.0
        else:
            self.phi_hat[np.asarray(mask)] = 0.0

    def act(
        self,
        pitch: Array,
        yaw: Array,
        body_velocity: Array,
        hand_position: Array,
        hand_velocity: Array,
        hand_length: Array,
        waypoint: Array,
        waypoint_velocity: Array,
        waypoint_accel: Array,
    ) -> Array:
        """Body input τ̄ (B, 3) of the HOV; all arguments are the HOV's own (B, ...) quantities."""
        v_d, v_d_dot = desired_velocity(
            waypoint, waypoint_velocity, waypoint_accel, hand_position, hand_velocity, self.gains.k_t
        )
        tau_bar, self.phi_hat = adaptive_tracking(
            pitch,
            yaw,
            body_velocity,
            hand_velocity,
            hand_length,
            v_d,
            v_d_dot,
            self.phi_hat,
            self.gains.k_a,
            self.gains.gamma,
            self.control_dt,
        )
        g = self.gains
        return pitch_guard(tau_bar, pitch, body_velocity[..., 1], g.guard_angle, g.guard_stiffness, g.guard_damping)
