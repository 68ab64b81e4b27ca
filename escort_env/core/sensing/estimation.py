"""Each vehicle's navigation filter: a Kalman filter on its own noisy position and velocity.

The sensors (``disturbances.SensorNoise``) draw fresh noise every control tick. A controller
that reads them raw puts that noise straight into the formation's spring (−κ Rᵀβ, eq. 46a),
and, behind a lossy acoustic link, a held message carries another draw than a fresh one, so the
on-board copies of the law disagree by about the noise (0.2 m at σ = 0.15 m). A real vehicle
fuses its sensors first and broadcasts the result. ``NavigationFilter`` does that per vehicle
and axis with the constant-velocity model

    x = (p, ṗ),  x⁺ = F x + G a,  F = [[1, Δt], [0, 1]],  G = (Δt²/2, Δt),  a ~ N(0, σ_a²)
    z = x + n,   n ~ N(0, diag(σ_p², σ_v²))

at its steady-state gain K (the discrete algebraic Riccati equation, ``scipy.linalg``): the
noise is the same every tick, so the gain is too, and one (2, 2) matrix serves every scene,
vehicle and axis. With σ_p = 0.15 m, σ_v = 0.1 m/s and the default σ_a = 5 m/s² at 10 ms, the
steady-state position error is 0.012 m per coordinate, against the sensor's 0.15 m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..validation import coerce_fields, require_at_most, require_positive

Array = np.ndarray

__all__ = ["NavigationParams", "NavigationFilter", "steady_state_gain"]


@dataclass(frozen=True)
class NavigationParams:
    """Attributes:
    enabled: filter the sensors' readings (only where they are noisy).
    method: ``"dead_reckoning"`` (``navigation.DeadReckoningFilter``: the vehicle's attitude and
        velocity through the water dead-reckon its position, fixes correct it and estimate the
        current) or ``"constant_velocity"`` (this module's ``NavigationFilter``: position and
        velocity from the readings alone).
    accel_std: σ_a, the process noise: how hard a vehicle may accelerate between ticks [m/s²]
        (``constant_velocity``; ``dead_reckoning``: how fast a held velocity drifts while the
        DVL is out). Smaller smooths more and lags more.
    current_std: σ_c, the current's random walk [m/s/√s] (``dead_reckoning``): smaller trusts
        the current estimate longer; with ``current_drift``, the random walk of the current's
        rate of change [m/s²/√s].
    current_drift: also estimate how fast the current changes (``dead_reckoning``), so that a
        current that changes steadily (a tide, a gust, a shear the vehicle climbs through) is
        followed without lag.

    The defaults (dead reckoning with the drift state, σ = 1e-4 m/s²/√s) were chosen on seeds
    93000-93007 under ``realistic`` (docs/design.md, "Navigation"): a current estimate that lags
    a gust biases the velocity the HOV's autopilot steers on, and a bias b costs b / k_t of
    tracking; the drift state follows the gust and keeps the formation's gain.
    """

    enabled: bool = True
    method: str = "dead_reckoning"
    accel_std: float = 5.0
    current_std: float = 0.0001
    current_drift: bool = True

    METHODS = ("dead_reckoning", "constant_velocity")

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_positive(self, ("accel_std",))
        # beyond it every fix is trusted outright anyway; its square enters the Riccati equation
        require_at_most(self, "accel_std", 1.0e4, "m/s²", "a process noise of a thousand g")
        if self.method not in self.METHODS:
            raise ValueError(f"NavigationParams.method must be one of {self.METHODS}, got {self.method!r}")
        require_positive(self, ("current_std",))
        require_at_most(self, "current_std", 10.0, "m/s/√s", "a current that changes by 10 m/s in a second")


def steady_state_gain(dt: float, position_std: float, velocity_std: float, accel_std: float) -> Array:
    """The steady-state Kalman gain K (2, 2) of the module docstring's model (posterior form:
    x̂ = x̂⁻ + K (z − x̂⁻))."""
    if not (np.isfinite(position_std) and np.isfinite(velocity_std) and position_std >= 0 and velocity_std >= 0):
        raise ValueError(f"sensor noise σ must be finite and >= 0, got {position_std!r}, {velocity_std!r}")
    F = np.array([[1.0, dt], [0.0, 1.0]])
    G = np.array([[0.5 * dt * dt], [dt]])
    Q = accel_std**2 * (G @ G.T)
    # Each channel's σ is floored at what the model's own acceleration noise does to it in one
    # tick (σ_a Δt²/2, σ_a Δt). Q is rank one (position and velocity noise are one draw), so
    # with a noise-free velocity the exact filter gives the position readings zero weight and
    # dead-reckons forever (the model's error then drifts unchecked), and with a noise-free
    # position it differences the readings with a pole at -1. The expert on the spiral under
    # `realistic` (8 seeds) had a formation RMSE of 0.19 m and 0.16 m in those two cases against
    # 0.025 m with both sensors noisy; with the floors, 0.019 m and 0.014 m. Both gains stay
    # positive and both poles inside the unit circle (tests/test_robust.py); a sensor noisier
    # than its floor (every preset's) gets the gain it had.
    R = np.diag([max(position_std, 0.5 * accel_std * dt * dt) ** 2, max(velocity_std, accel_std * dt) ** 2])
    try:
        P = scipy.linalg.solve_discrete_are(F.T, np.eye(2), Q, R)  # the prior covariance
    except (np.linalg.LinAlgError, ValueError):
        # channels whose σ differ by many orders of magnitude (found by tests/adversarial.py: 100 m
        # against a noise-free velocity) leave the symplectic solver without a solution it can
        # separate; the Riccati recursion itself converges for any such pair
        P = _riccati_by_recursion(F, Q, R)
    return P @ np.linalg.inv(P + R)


def _riccati_by_recursion(F: Array, Q: Array, R: Array, iterations: int = 100_000) -> Array:
    """The prior covariance P = F (P − P (P + R)⁻¹ P) Fᵀ + Q iterated to its fixed point."""
    P = Q + np.eye(2)
    for _ in range(iterations):
        posterior = P - P @ np.linalg.solve(P + R, P)
        new = F @ posterior @ F.T + Q
        if np.allclose(new, P, rtol=1e-12, atol=1e-300):
            return new
        P = new
    return P


class NavigationFilter:
    """Filtered (position, velocity) of B scenes × n vehicles, one filter per vehicle and axis.

    Args:
        dt: control period [s]; position_std, velocity_std: the sensors' σ [m, m/s];
        params: ``NavigationParams``.
    """

    def __init__(self, dt: float, position_std: float, velocity_std: float, params: NavigationParams) -> None:
        self.dt = float(dt)
        self.gain = steady_state_gain(dt, position_std, velocity_std, params.accel_std)
        self.position: Array | None = None
        self.velocity: Array | None = None

    def reset(self, position: Array, velocity: Array, mask: Array | None = None) -> tuple[Array, Array]:
        """Start the filters of the scenes in ``mask`` (B,) (all by default) at this reading."""
        if mask is None or self.position is None:
            self.position, self.velocity = np.array(position, dtype=float), np.array(velocity, dtype=float)
        else:
            rows = np.asarray(mask, dtype=bool)
            self.position[rows], self.velocity[rows] = position[rows], velocity[rows]
        return self.position, self.velocity

    def update(self, position: Array, velocity: Array, fix: Array | None = None) -> tuple[Array, Array]:
        """One tick: predict by Δt, correct with this reading (B, n, 3) each; the new estimate.
        ``fix`` (B, n): where a position fix came (None: everywhere); elsewhere only the
        velocity reading corrects (the steady-state gain, kept: this filter's simplification)."""
        p_prior = self.position + self.dt * self.velocity
        v_prior = self.velocity
        rp, rv = position - p_prior, velocity - v_prior
        if fix is not None:
            rp = np.where(np.asarray(fix, dtype=bool)[..., None], rp, 0.0)
        K = self.gain
        self.position = p_prior + K[0, 0] * rp + K[0, 1] * rv
        self.velocity = v_prior + K[1, 0] * rp + K[1, 1] * rv
        return self.position, self.velocity
