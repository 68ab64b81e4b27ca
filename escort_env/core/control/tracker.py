"""What every adaptively controlled set of vehicles holds — the escorts under the formation law
and the HOV on its autopilot: the estimate ϕ̂ (eq. 46d) and the thrusters' lag compensation."""

from __future__ import annotations

import numpy as np

from .actuation import LagCompensator
from .adaptive import Gains, ParameterEstimator

Array = np.ndarray

__all__ = ["AdaptiveTracker"]


class AdaptiveTracker:
    """ϕ̂ and the lag compensator of the vehicles (*shape), with their actuator limits.

    Args:
        shape: the leading shape, e.g. (B,) for the HOV or (B, m) for m escorts.
        nominal: ϕ₀ (12,) of the vehicle model (None: zeros).
        gains: the law's ``Gains`` (adaptation and ``lag_response``).
        control_dt: control period [s].
        actuator_limits: (surge N, pitch N·m, yaw N·m), or None.
        actuator_lag: the thrusters' nominal time constant [s]; 0: no compensation.
    """

    def __init__(
        self,
        shape: tuple[int, ...],
        nominal: Array | None,
        gains: Gains,
        control_dt: float,
        actuator_limits: Array | None = None,
        actuator_lag: float = 0.0,
    ) -> None:
        self.gains = gains
        self.control_dt = control_dt
        self.limits = None if actuator_limits is None else np.asarray(actuator_limits, dtype=float)
        self.estimator = ParameterEstimator(shape, nominal, gains)
        self.compensator = LagCompensator(shape, actuator_lag, gains.lag_response, control_dt, self.limits)

    @property
    def phi_hat(self) -> Array:
        """ϕ̂ (*shape, 12)."""
        return self.estimator.phi_hat

    def reset(self, mask: Array | None = None) -> None:
        """ϕ̂ ← its start, and the compensator's state cleared, for the scenes in ``mask`` (all by default)."""
        self.estimator.reset(mask)
        self.compensator.reset(mask)
