"""Thruster-lag compensation: command what makes the lagging thrust reach the law's demand.

The thrusters answer a command τ_c through a first-order lag of time constant T_a
(``disturbances.DisturbanceConfig.actuator_lag``): τ̇_a = (τ_c − τ_a) / T_a. A controller that
sends its demand τ_d as it is gets it late, and eq. 46a's formation spring with a 0.1 s lag is
an unstable loop at the paper's stiffness. The vehicle knows what it commanded, so it can run
the lag itself over a held period Δt (exactly, as the simulator does):

    τ̂_a⁺ = τ_c + (τ̂_a − τ_c) e^{−Δt/T_a}

and choose the command whose thrust after one period has closed a fraction
a = 1 − e^{−Δt/T_r} of the gap to the demand, as if the thrusters answered with the shorter
time constant T_r:

    τ_c = τ̂_a + (τ_d − τ̂_a) · a / (1 − e^{−Δt/T_a})

(T_r → 0 is dead-beat; T_r = T_a sends τ_d unchanged). τ_c is clipped to the actuator limits,
and τ̂_a is advanced with the command actually sent. The lag the controller assumes is its
nominal value; where the true one differs the compensation is wrong by that much.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray

__all__ = ["LagCompensator"]


class LagCompensator:
    """Per-vehicle lag compensation over B scenes.

    Args:
        shape: leading shape of the inputs, e.g. (B, m).
        lag: the nominal thruster time constant T_a [s] (0: no lag, commands pass unchanged).
        response_time: T_r [s], the time constant the compensated thrust should show; None: no
            compensation (commands pass unchanged), as ``Gains.lag_response = None`` asks.
        dt: control period Δt [s].
        limits: actuator limits (3,) the command is clipped to, or None.
    """

    def __init__(
        self, shape: tuple[int, ...], lag: float, response_time: float | None, dt: float, limits: Array | None
    ) -> None:
        if not (np.isfinite(lag) and lag >= 0):
            raise ValueError(f"thruster lag must be a time constant >= 0 s, got {lag!r}")
        if response_time is not None and not (np.isfinite(response_time) and response_time > 0):
            raise ValueError(f"lag compensation response_time must be > 0 s, got {response_time!r}")
        self.lag = float(lag) if response_time is not None else 0.0
        self.decay = float(np.exp(-dt / self.lag)) if self.lag > 0 else 0.0
        self.lead = (1.0 - np.exp(-dt / response_time)) / (1.0 - self.decay) if self.lag > 0 else 1.0
        self.limits = None if limits is None else np.asarray(limits, dtype=float)
        self.applied = np.zeros(tuple(shape) + (3,))  # τ̂_a

    def reset(self, mask: Array | None = None) -> None:
        """τ̂_a ← 0 (the simulator's lag state starts at rest) in the rows of ``mask``."""
        if mask is None:
            self.applied[:] = 0.0
        else:
            self.applied[np.asarray(mask)] = 0.0

    def command(self, demand: Array) -> Array:
        """The command τ_c (*shape, 3) for the demand τ_d; advances τ̂_a by one period."""
        if self.lag == 0.0:
            return demand
        tau_c = self.applied + self.lead * (demand - self.applied)
        if self.limits is not None:
            tau_c = np.clip(tau_c, -self.limits, self.limits)
        self.applied = tau_c + (self.applied - tau_c) * self.decay
        return tau_c
