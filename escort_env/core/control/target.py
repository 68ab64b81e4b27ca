"""The HOV's own autopilot: it tracks the planned waypoint with the leader's row of eq. 46.

With the HOV outside the formation law, its reference hand velocity is
``v_f,n = v_d = v_t + k_t (p_t − p_n)`` (46c) and ``v̇_f,n = v̇_t + k_t (v_t − ṗ_n)``; eq.
46a/46d (``tracking_input``) turn it into τ̄ with its own adaptive estimate ϕ̂ (reset per
episode, adapted by the same ``ParameterEstimator`` as the escorts'). The escorts are told
``e_t`` and ``v_d`` (the HOV's broadcast).
"""

from __future__ import annotations

import numpy as np

from ..compiled import elementwise as elementwise_kernels
from ..compiled.dispatch import accelerated
from .adaptive import Gains
from .tracker import AdaptiveTracker

Array = np.ndarray

__all__ = ["TargetAutopilot", "desired_velocity"]


#: From this many scenes the kernel computes eq. 46c; below, numpy's four small calls cost less
#: than the kernel's checks and call.
KERNEL_ROWS = 64


def _float_rows(a, rows: int) -> bool:
    return type(a) is np.ndarray and a.dtype == np.float64 and a.shape == (rows, 3)


def _desired_velocity_eligible(waypoint, waypoint_velocity, waypoint_accel, hov_position, hov_velocity, k_t) -> bool:
    rows = np.shape(waypoint)[0] if np.ndim(waypoint) == 2 else 0
    if rows < KERNEL_ROWS or np.size(k_t) not in (1, rows):
        return False
    return all(_float_rows(a, rows) for a in (waypoint, waypoint_velocity, waypoint_accel, hov_position, hov_velocity))


@accelerated(
    lambda *arrays_and_gain: elementwise_kernels.desired_velocity(
        *arrays_and_gain[:5], np.asarray(arrays_and_gain[5], dtype=float).reshape(-1)
    ),
    eligible=_desired_velocity_eligible,
)
def desired_velocity(
    waypoint: Array,
    waypoint_velocity: Array,
    waypoint_accel: Array,
    hov_position: Array,
    hov_velocity: Array,
    k_t: float | Array,
) -> tuple[Array, Array]:
    """v_d = v_t + k_t e_t (46c) and its rate v̇_t + k_t (v_t − ṗ_n), each (B, 3); ``k_t`` a
    number or one per scene (B, 1)."""
    e_t = waypoint - hov_position
    return waypoint_velocity + k_t * e_t, waypoint_accel + k_t * (waypoint_velocity - hov_velocity)


class TargetAutopilot(AdaptiveTracker):
    """Adaptive waypoint tracker of the HOV, batched over B scenes.

    Args:
        gains: its gains (``Gains``; the adaptation remedies of ``adaptive`` apply as set there).
        num_scenes: B.
        control_dt: control period [s].
        nominal: ϕ₀ (12,) of the HOV's nominal model (None: zeros).
        actuator_limits: the limits the simulator clips τ̄ to, so that adaptation freezes while
            they bind (None: never frozen for saturation).
        actuator_lag: the HOV's nominal thruster lag [s], compensated as ``gains.lag_response`` asks.
    """

    def __init__(
        self,
        gains: Gains,
        num_scenes: int,
        control_dt: float,
        nominal: Array | None = None,
        actuator_limits: Array | None = None,
        actuator_lag: float = 0.0,
    ) -> None:
        super().__init__((num_scenes,), nominal, gains, control_dt, actuator_limits, actuator_lag)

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
        waypoint_gain: Array | None = None,
        attitude_trig: Array | None = None,
    ) -> Array:
        """Body input τ̄ (B, 3) of the HOV; all arguments are the HOV's own (B, ...) quantities.
        ``waypoint_gain`` (B,): a per-scene factor on k_t (None: the gains' k_t);
        ``attitude_trig`` (B, 4): its cos θ, sin θ, cos φ, sin φ if known (``Sim.attitude_trig``)."""
        g = self.gains
        k_t = g.k_t if waypoint_gain is None else g.k_t * np.asarray(waypoint_gain, dtype=float)[:, None]
        v_d, v_d_dot = desired_velocity(waypoint, waypoint_velocity, waypoint_accel, hand_position, hand_velocity, k_t)
        tau_bar = self.estimator.tick(
            pitch,
            yaw,
            body_velocity,
            hand_velocity,
            hand_length,
            v_d,
            v_d_dot,
            self.control_dt,
            limits=self.limits,
            trig=attitude_trig,
        )
        if self.gains.output_scale != 1.0:
            tau_bar = self.gains.output_scale * tau_bar  # a tuned preset's overall gain (Gains.output_scale)
        return self.compensator.command(tau_bar)
