"""Each vehicle's navigation filter as an AUV runs one: dead reckoning corrected by fixes.

A vehicle knows its attitude (θ, φ) (an AHRS) and its velocity through the water η (a DVL), so
it knows how its hand point moves relative to the water, u = T(θ, φ) η (eq. 6). What it does
not know is the water itself: the hand point moves by ṗ = u + c with c the current. The filter
dead-reckons p from u and estimates only c, a slow random walk, from the position fixes and (if
the vehicle has one) the measured velocity over ground. Per vehicle and axis, with the tick Δt,

    x = (p, c),   x⁺ = F x + (ū Δt, 0),   F = [[1, Δt], [0, 1]],   ū = (u_k + u_{k+1}) / 2
    Q = diag(σ_u² Δt², σ_c² Δt)            σ_c: the current's random walk [m/s/√s]
    fix:       z_p = p + n_p,   n_p ~ N(0, σ_p²)
    velocity:  z_v − u = c + n_v,   n_v ~ N(0, σ_v²)

is linear in x given u, so a Kalman filter is exact; its covariance P is kept per scene and
vehicle (the three axes share it: the noise is isotropic) so that fixes that come only now and
then, a DVL that drops out (u is then held and σ_u grows with the outage) and per-scene noise
levels all get the gain they call for. The constant-velocity filter of ``estimation`` instead
estimates the whole velocity from the readings, with a process noise sized for the vehicle's
accelerations (σ_a = 5 m/s²): the velocity it reports lags and carries the readings' noise.
"""

from __future__ import annotations

import numpy as np

Array = np.ndarray

__all__ = ["DeadReckoningFilter"]

_TINY = 1e-300  # keeps an innovation's variance > 0 where a sensor is exact and P has collapsed


def _variance(std: Array | float, B: int) -> Array:
    """σ² of a sensor, one per scene (σ a scalar or (B,)), as (B, 1) to broadcast over vehicles."""
    return np.broadcast_to(np.square(np.asarray(std, dtype=float)), (B,))[:, None]


class DeadReckoningFilter:
    """Filtered (hand position, hand velocity) of B scenes × n vehicles from dead reckoning.

    Args:
        dt: the control period Δt [s].
        current_std: σ_c, the current's random walk [m/s/√s] (``drift_std`` = 0), or the
            random walk of its rate of change [m/s²/√s] with a drift state (``drift_std`` > 0
            is then its σ at the start).
        hold_accel: how fast the held velocity of a vehicle whose DVL is out may drift from the
            truth [m/s²] (σ_u grows as ``hold_accel`` × the outage).
        input_std: σ_u of the dead-reckoned velocity with the DVL in [m/s] (0: exact sensors).
        drift: also estimate the current's rate of change ċ (x = (p, c, ċ)), so that a current
            that changes steadily is followed without lag.
    """

    def __init__(
        self, dt: float, current_std: float, hold_accel: float, input_std: float = 0.0, drift: bool = False
    ) -> None:
        self.dt = float(dt)
        self.current_std = float(current_std)
        self.hold_accel = float(hold_accel)
        self.input_std = float(input_std)
        self.dim = 3 if drift else 2
        k, dt = self.dim, self.dt
        self._F = np.eye(k)
        self._F[0, 1] = dt
        if drift:
            self._F[0, 2], self._F[1, 2] = 0.5 * dt * dt, dt
            # white noise on c̈ integrated over the tick (into c and ċ; p's share is negligible)
            self._Q = self.current_std**2 * np.array([[0, 0, 0], [0, dt**3 / 3, dt**2 / 2], [0, dt**2 / 2, dt]])
        else:
            self._Q = np.diag([0.0, self.current_std**2 * dt])
        self.position: Array | None = None  # p̂ (B, n, 3)
        self.current: Array | None = None  # ĉ (B, n, 3)
        self.velocity: Array | None = None  # u + ĉ (B, n, 3)
        self.state: Array | None = None  # x̂ (B, n, 3, k): per axis (p, c[, ċ])
        self.covariance: Array | None = None  # P (B, n, k, k), shared by the three axes
        #: the last fix's innovation z_p − p̂⁻ of each vehicle (B, n, 3) [m], held between fixes
        #: (zeros at an episode's start): how far the dead reckoning had drifted when it was fixed
        self.innovation: Array | None = None
        self._input: Array | None = None  # the last u (B, n, 3)
        self._outage: Array | None = None  # seconds since each DVL's last reading (B, n)

    def reset(
        self,
        position: Array,
        velocity: Array | None,
        relative: Array,
        position_std: Array | float,
        velocity_std: Array | float | None,
        mask: Array | None = None,
    ) -> tuple[Array, Array]:
        """Start the filters of the scenes in ``mask`` (B,) (all by default) at this tick's
        readings: a fix ``position`` (B, n, 3), the velocity over ground ``velocity`` (or None:
        the vehicle has no such sensor, and ĉ starts at 0 with σ = 1 m/s), the dead-reckoned
        ``relative`` velocity u (B, n, 3) and the sensors' σ (scalars or (B,) per scene)."""
        B, n = np.shape(position)[:2]
        k = self.dim
        if mask is None or self.state is None:
            self.state, self.covariance = np.zeros((B, n, 3, k)), np.zeros((B, n, k, k))
            self._input, self._outage = np.zeros((B, n, 3)), np.zeros((B, n))
            self.innovation = np.zeros((B, n, 3))
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        P = np.zeros((B, n, k, k))
        P[..., 0, 0] = _variance(position_std, B)
        x = np.zeros((B, n, 3, k))
        x[..., 0] = position
        if velocity is None or velocity_std is None:
            P[..., 1, 1] = 1.0
        else:
            x[..., 1] = velocity - relative
            P[..., 1, 1] = _variance(velocity_std, B)
        if k == 3:
            P[..., 2, 2] = 0.001**2  # ċ: a current changing by 1 mm/s each second
        self.state[rows], self.covariance[rows] = x[rows], P[rows]
        self._input[rows] = relative[rows]
        self._outage[rows] = 0.0
        self.innovation[rows] = 0.0
        return self._publish()

    def _publish(self) -> tuple[Array, Array]:
        self.position, self.current = self.state[..., 0], self.state[..., 1]
        self.velocity = self._input + self.current
        return self.position, self.velocity

    def _correct(self, index: int, innovation: Array, variance: Array, where: Array | None) -> None:
        """The Kalman update with a reading of state entry ``index`` per axis: ``innovation``
        (B, n, 3), the reading's noise variance (B, 1) or (B, n); ``where`` (B, n): where it came."""
        P = self.covariance
        column = P[..., :, index]  # P Hᵀ (B, n, k)
        gain = column / np.maximum(P[..., index, index] + variance, _TINY)[..., None]
        if where is not None:
            gain = np.where(np.asarray(where, dtype=bool)[..., None], gain, 0.0)
        self.state = self.state + gain[..., None, :] * innovation[..., None]
        self.covariance = P - gain[..., :, None] * column[..., None, :]

    def update(
        self,
        position: Array,
        velocity: Array | None,
        relative: Array,
        position_std: Array | float,
        velocity_std: Array | float | None,
        fix: Array | None = None,
        dvl: Array | None = None,
    ) -> tuple[Array, Array]:
        """One tick: dead-reckon by Δt, then correct with the readings that came.

        Args:
            position: fixes (B, n, 3) [m], read where ``fix`` (B, n) is true (None: everywhere).
            velocity: velocities over ground (B, n, 3) [m/s] or None (no such sensor).
            relative: u = T(θ, φ) η (B, n, 3) [m/s], read where ``dvl`` (B, n) is true (None:
                everywhere); elsewhere the last one is held.
            position_std, velocity_std: the sensors' σ [m, m/s], scalars or (B,).
        Returns the filtered (position, velocity), (B, n, 3) each.
        """
        dt = self.dt
        B, n = self.state.shape[:2]
        u_old = self._input
        if dvl is None:
            u_new, self._outage = np.asarray(relative, dtype=float), np.zeros((B, n))
        else:
            dvl = np.asarray(dvl, dtype=bool)
            u_new = np.where(dvl[..., None], relative, u_old)
            self._outage = np.where(dvl, 0.0, self._outage + dt)
        self._input = u_new
        # predict (the module docstring's model): trapezoidal dead reckoning over the tick
        F = self._F
        self.state = self.state @ F.T
        self.state[..., 0] += dt * 0.5 * (u_old + u_new)
        P = F @ self.covariance @ F.T + self._Q
        P[..., 0, 0] += np.square(self.input_std * dt) + np.square(self.hold_accel * self._outage * dt)
        self.covariance = P
        # a fix reads p; the velocity over ground, less u, reads c
        rp = _variance(position_std, B)
        innovation = position - self.state[..., 0]
        self.innovation = (
            innovation if fix is None else np.where(np.asarray(fix, dtype=bool)[..., None], innovation, self.innovation)
        )
        self._correct(0, innovation, rp, fix)
        if velocity is not None and velocity_std is not None:
            rv = _variance(velocity_std, B)
            self._correct(1, velocity - u_new - self.state[..., 1], rv, dvl)  # z_v − u needs this tick's u
        return self._publish()

    def position_std(self) -> Array:
        """The filter's own σ of each position coordinate (B, n) [m]."""
        return np.sqrt(np.maximum(self.covariance[..., 0, 0], 0.0))
