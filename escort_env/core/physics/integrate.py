"""The integrators: how one control period of the vehicle model (eq. 3) advances every vehicle.

``Integrator`` holds what integration needs beyond the state (rigid-body parameters and their
matrices, the currents, the actuator lag); its ``advance`` runs one control period with the
scheme ``SimParams.integrator`` names (the schemes and their fallbacks are described there).

The integration state is packed in one (..., 8) array (``pack``/``unpack``, layout below) so
that a Runge-Kutta stage is one array operation rather than one per field: at small B numpy's
per-call overhead, not arithmetic, is what the step costs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..compiled import physics as physics_kernels
from ..compiled.dispatch import accelerated
from ..sensing.disturbances import CurrentField
from .contacts import path_length
from .dynamics import heading
from .exact import ResponseCoefficients, gauss_legendre, response_coefficients
from .state import SimParams, SimState

Array = np.ndarray

__all__ = [
    "CENTER",
    "PITCH",
    "YAW",
    "ATTITUDE",
    "BODY_VELOCITY",
    "PITCH_RATE",
    "STATE_SIZE",
    "pack",
    "unpack",
    "pitch_envelope",
    "Motion",
    "Integrator",
]

# Layout of the packed state x (..., STATE_SIZE) = [c (3), θ, φ, η (3)], η = (v, w_θ, w_φ).
CENTER = slice(0, 3)  #: centre of mass c [m]
PITCH = 3  #: θ [rad]
YAW = 4  #: φ [rad]
ATTITUDE = slice(3, 5)  #: (θ, φ) [rad]
BODY_VELOCITY = slice(5, 8)  #: η [m/s, rad/s, rad/s]
PITCH_RATE = 6  #: w_θ [rad/s]
STATE_SIZE = 8

#: Gauss-Legendre points for the position integral of the exact path: per control period,
#: and per substep where the pitch envelope makes the motion piecewise.
QUADRATURE = 4
SUBSTEP_QUADRATURE = 2


def pack(center: Array, pitch: Array, yaw: Array, body_velocity: Array) -> Array:
    """The packed state (..., 8) of centres (..., 3) [m], attitudes (...) [rad] and η (..., 3)."""
    return np.concatenate((center, pitch[..., None], yaw[..., None], body_velocity), axis=-1)


def unpack(x: Array) -> tuple[Array, Array, Array, Array]:
    """(center (..., 3), pitch (...), yaw (...), body_velocity (..., 3)) of a packed state: views."""
    return x[..., CENTER], x[..., PITCH], x[..., YAW], x[..., BODY_VELOCITY]


def pitch_envelope(pitch: Array, pitch_rate: Array, limit: float) -> tuple[Array, Array, Array]:
    """(pitch clamped to ±limit [rad], pitch rate without its outward part where clamped, where
    the envelope acted): the projection applied after every substep (docs/equations.md §6.1)."""
    over = np.abs(pitch) > limit
    if not np.any(over):
        return pitch, pitch_rate, over
    outward = over & (pitch_rate * pitch > 0)
    return np.clip(pitch, -limit, limit), np.where(outward, 0.0, pitch_rate), over


def exact_rates(c: ResponseCoefficients, a_c: Array, a_0: Array, eta0: Array) -> tuple[Array, Array]:
    """η at the instants (b, n, 3, G) and the pitch/yaw increments (b, n, 2, G)."""
    eta = eta0[..., None] * c.decay + a_c[..., None] * c.p1
    angle = eta0[..., 1:3, None] * c.p1[:, :, 1:3] + a_c[..., 1:3, None] * c.p2[:, :, 1:3]
    if c.r is not None:
        gap = (a_0 - a_c)[..., None]
        eta = eta + gap * c.r
        angle = angle + gap[..., 1:3, :] * c.big_r[:, :, 1:3]
    return eta, angle


def kinematics(pitch: Array, yaw: Array, eta: Array, angle: Array, weights: Array) -> Array:
    """Weighted samples of ċ − current (eq. 3a) at the nodes: (b, n, G, 3) [m]."""
    th = pitch[..., None] + angle[..., 0, :]
    ps = yaw[..., None] + angle[..., 1, :]
    weighted_surge = eta[..., 0, :] * weights
    horizontal = weighted_surge * np.cos(th)
    return np.stack((horizontal * np.cos(ps), horizontal * np.sin(ps), weighted_surge * np.sin(th)), axis=-1)


@dataclass
class Motion:
    """One control period of every vehicle: the end state, where the pitch envelope acted (B, n),
    an upper bound on the path length covered ``travel`` (B, n) [m], and ``intermediate()``, the
    centres at the K − 1 substep instants before the end (B, n, 3) each, computed on demand."""

    center: Array
    pitch: Array
    yaw: Array
    body_velocity: Array
    pitch_limited: Array
    travel: Array
    intermediate: Callable[[], list[Array]]


def _empty_like(s: SimState) -> tuple[Array, Array, Array, Array]:
    return np.empty_like(s.center), np.empty_like(s.pitch), np.empty_like(s.yaw), np.empty_like(s.body_velocity)


class Integrator:
    """The vehicle model of B scenes × n vehicles and its integrators.

    Args:
        params: the simulator's parameters (scheme, periods, pitch envelope and restoring moment).
        num_scenes, num_vehicles: B, n.

    ``inertia_diag`` (B, n, 3) and ``damping`` (B, n, 3, 3) are set with ``set_vehicle`` and the
    uniform ``current`` (B, 3) [m/s] with ``set_current``: both keep derived quantities. The
    ``current_field`` (or None) and ``actuator_lag`` [s] (0: none) are plain attributes.
    """

    def __init__(self, params: SimParams, num_scenes: int, num_vehicles: int) -> None:
        B, n = num_scenes, num_vehicles
        self.params = params
        self.inertia_diag = np.zeros((B, n, 3))
        self.damping = np.zeros((B, n, 3, 3))
        self.set_current(np.zeros((B, 3)))
        self.current_field: CurrentField | None = None
        #: a per-scene factor (B,) on the field's velocity (``Sim.set_current_magnitude``), or None
        self.current_magnitude: Array | None = None
        self.actuator_lag = 0.0
        self._params_version = 0
        self._exact_cache: dict = {}

    # ------------------------------------------------------------------ parameters
    def set_vehicle(self, rows: Array, inertia_diag: Array, damping: Array) -> None:
        """Set M̄ diagonals (n, 3) and D̄ (n, 3, 3) of the scenes ``rows`` (validated by the caller)."""
        self.inertia_diag[rows] = inertia_diag
        self.damping[rows] = damping
        # Derived from the parameters once, not at every substep: M̄⁻¹D̄ (with a fast path when
        # every D̄ is diagonal, the paper's case) and (M̄ + h D̄)⁻¹ for the semi-implicit substep.
        h = self.params.physics_dt
        self._params_version += 1
        self._damping_rate = self.damping / self.inertia_diag[..., None]
        off_diagonal = self.damping * (1.0 - np.eye(3))
        self._diagonal_damping = not np.any(off_diagonal)
        self._damping_rate_diag = np.diagonal(self._damping_rate, axis1=-2, axis2=-1).copy()
        system = self.damping * h + self.inertia_diag[..., None] * np.eye(3)
        self._implicit_inverse = np.linalg.inv(system)

    def set_current(self, current: Array) -> None:
        """The uniform current (B, 3) [m/s] (validated by the caller)."""
        self.current = current
        self.has_current = bool(np.any(current != 0.0))

    def field_velocity(self, position: Array, time: Array, scale: Array | None = None) -> Array:
        """The current field's velocity at ``position`` (b, n, 3), times ``scale`` (broadcast
        to (b, n, 1); None: the scenes' own ``current_magnitude``, for positions of all B scenes)."""
        v = self.current_field.velocity(position, time)
        if scale is None and self.current_magnitude is not None:
            scale = self.current_magnitude[:, None, None]
        return v if scale is None else v * scale

    def applied_at(self, tau: Array, applied0: Array, offset: float) -> Array:
        """τ̄ actually applied ``offset`` seconds into the step: exact first-order lag, or τ̄."""
        if self.actuator_lag > 0:
            return tau + (applied0 - tau) * np.exp(-offset / self.actuator_lag)
        return tau

    # ------------------------------------------------------------------ one control period
    def advance(self, s: SimState, tau: Array, applied0: Array) -> Motion:
        """One control period from ``s`` under the saturated command ``tau`` (B, n, 3), the applied
        input starting from ``applied0`` (B, n, 3) (``tau`` itself without lag)."""
        if self.exact_applicable():
            return self._exact_period(s, tau, applied0)
        x, limited, centers = self.substep_path(s, tau, applied0)
        center, pitch, yaw, eta = _empty_like(s)
        center[:], pitch[:], yaw[:], eta[:] = unpack(x)
        return Motion(center, pitch, yaw, eta, limited, path_length(s.center, centers), lambda: centers[:-1])

    def exact_applicable(self) -> bool:
        """The closed form needs linear velocity dynamics (diagonal damping, no restoring moment)."""
        return self.params.integrator == "exact" and self._diagonal_damping and self.params.pitch_restoring == 0.0

    def _exact_period(self, s: SimState, tau: Array, applied0: Array) -> Motion:
        """``advance`` in closed form (where ``exact_applicable``), piecewise near the pitch envelope."""
        T = self.params.control_dt
        K = self.params.substeps
        limited = np.zeros(s.pitch_limited.shape, dtype=bool)  # not zeros_like: several µs more per call
        a_c = tau / self.inertia_diag
        a_0 = a_c if applied0 is tau else applied0 / self.inertia_diag
        coeffs, weights = self._exact_coefficients(T, QUADRATURE)
        # the uniform current's speed per scene (B,) [m/s]: part of the path-length bound
        speed = np.sqrt(np.sum(self.current**2, axis=-1)) if self.has_current else np.zeros(len(s.pitch))
        center, pitch, yaw, eta, travel, near, field = self._closed_form(s, a_c, a_0, coeffs, weights, speed)
        piecewise = bool(near.any())
        if piecewise:
            x, lim, centers = self._exact_substeps(s, near, tau, applied0)
            center[near], pitch[near], yaw[near], eta[near] = unpack(x)
            limited[near] = lim
            travel[near] = path_length(s.center[near], centers)

        def intermediate() -> list[Array]:
            out = self._exact_centers_at(s, a_c, a_0, field, np.arange(1, K) * self.params.physics_dt)
            if piecewise:
                for k in range(K - 1):
                    out[k][near] = centers[k]
            return out

        return Motion(center, pitch, yaw, eta, limited, travel, intermediate)

    def _closed_form_kernel(self, s: SimState, a_c: Array, a_0: Array, coeffs, weights, speed: Array):
        T = self.params.control_dt
        uniform = self.current[:, None, :] if self.has_current else None
        center, pitch, yaw, eta, _, travel, near = physics_kernels.exact_period(
            coeffs,
            weights,
            s.center,
            s.pitch,
            s.yaw,
            s.body_velocity,
            a_c,
            a_0,
            uniform,
            T,
            self._damping_rate_diag,
            speed,
            self.params.pitch_limit,
        )
        return center, pitch, yaw, eta, travel, near, None

    @accelerated(_closed_form_kernel, eligible=lambda self, *args: self.current_field is None)
    def _closed_form(self, s: SimState, a_c: Array, a_0: Array, coeffs, weights, speed: Array):
        """The period's closed form for every vehicle: centre, pitch, yaw, body velocity, the path
        length bound ``travel`` (B, n) [m], the vehicles whose pitch may reach its envelope in
        the period (``near``) and the field's samples (or None); ``speed``: the current's (B,)."""
        T = self.params.control_dt
        center, pitch, yaw, eta = _empty_like(s)
        bound = self._rate_bound(a_c, a_0, s.body_velocity)
        center[:], pitch[:], yaw[:], eta[:], field = self._exact_interval(
            coeffs, weights, s.center, s.pitch, s.yaw, s.body_velocity, a_c, a_0, T, s.time
        )
        speed = speed[:, None]
        if field is not None:
            speed = speed + 1.5 * field[0]  # margin: the samples bound the field's speed only approximately
        travel = T * (bound[..., 0] + speed)
        # Vehicles whose pitch may reach its envelope within the period: the envelope's
        # projection makes their motion piecewise, so they go substep by substep.
        near = np.abs(s.pitch) + T * bound[..., 1] > self.params.pitch_limit
        return center, pitch, yaw, eta, travel, near, field

    # ------------------------------------------------------------------ substep integrators
    def derivative(self, x: Array, accel_input: Array, time: Array) -> Array:
        """ẋ of the packed state (B, n, 8); ``accel_input`` is M̄⁻¹τ̄ (B, n, 3), ``time`` (B,) [s]."""
        out = np.empty_like(x)
        pitch, yaw = x[..., PITCH], x[..., YAW]
        eta = x[..., BODY_VELOCITY]
        surge = eta[..., 0]
        velocity = out[..., CENTER]
        horizontal = surge * np.cos(pitch)
        velocity[..., 0] = horizontal * np.cos(yaw)  # eq. 3a
        velocity[..., 1] = horizontal * np.sin(yaw)
        velocity[..., 2] = surge * np.sin(pitch)
        if self.has_current:
            velocity += self.current[:, None, :]
        if self.current_field is not None:
            velocity += self.field_velocity(x[..., CENTER], time)
        out[..., ATTITUDE] = eta[..., 1:3]
        if self._diagonal_damping:
            out[..., BODY_VELOCITY] = accel_input - self._damping_rate_diag * eta  # eq. 3b
        else:
            D = self._damping_rate
            out[..., BODY_VELOCITY] = accel_input - (
                D[..., :, 0] * eta[..., 0, None] + D[..., :, 1] * eta[..., 1, None] + D[..., :, 2] * eta[..., 2, None]
            )
        if self.params.pitch_restoring > 0:
            out[..., PITCH_RATE] -= self.params.pitch_restoring * np.sin(pitch) / self.inertia_diag[..., 1]
        return out

    def rk4(self, x: Array, accel: tuple[Array, Array, Array], h: float, time: Array) -> Array:
        """One RK4 substep; ``accel`` is M̄⁻¹τ̄ at the substep's start, middle and end."""
        k1 = self.derivative(x, accel[0], time)
        k2 = self.derivative(x + (0.5 * h) * k1, accel[1], time + 0.5 * h)
        k3 = self.derivative(x + (0.5 * h) * k2, accel[1], time + 0.5 * h)
        k4 = self.derivative(x + h * k3, accel[2], time + h)
        return x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)

    def semi_implicit(self, x: Array, accel: tuple[Array, Array, Array], h: float, time: Array) -> Array:
        """One semi-implicit substep of the packed state; ``accel`` as for ``rk4``."""
        # (M̄ + hD̄) η⁺ = M̄ η + h (τ̄ + τ_ext): damping implicit, unconditionally stable;
        # then the pose with the new velocity.
        rhs = self.inertia_diag * (x[..., BODY_VELOCITY] + h * accel[1])
        if self.params.pitch_restoring > 0:
            rhs[..., 1] -= h * self.params.pitch_restoring * np.sin(x[..., PITCH])
        inv = self._implicit_inverse
        out = np.empty_like(x)
        eta = out[..., BODY_VELOCITY]
        eta[...] = (
            inv[..., :, 0] * rhs[..., 0, None] + inv[..., :, 1] * rhs[..., 1, None] + inv[..., :, 2] * rhs[..., 2, None]
        )
        out[..., PITCH] = x[..., PITCH] + h * eta[..., 1]
        out[..., YAW] = x[..., YAW] + h * eta[..., 2]
        start, center = x[..., CENTER], out[..., CENTER]
        horizontal = eta[..., 0] * np.cos(out[..., PITCH])
        center[..., 0] = start[..., 0] + h * horizontal * np.cos(out[..., YAW])
        center[..., 1] = start[..., 1] + h * horizontal * np.sin(out[..., YAW])
        center[..., 2] = start[..., 2] + h * eta[..., 0] * np.sin(out[..., PITCH])
        if self.has_current:
            center += h * self.current[:, None, :]
        if self.current_field is not None:
            center += h * self.field_velocity(start, time)
        return out

    def substep_path(self, s: SimState, tau: Array, applied0: Array) -> tuple[Array, Array, list[Array]]:
        """RK4 or semi-implicit substeps for every scene: end state (B, n, 8), pitch-limited
        flags (B, n) and the centres at every substep instant."""
        h = self.params.physics_dt
        substep = self.semi_implicit if self.params.integrator == "semi_implicit" else self.rk4
        x = pack(s.center, s.pitch, s.yaw, s.body_velocity)
        limited = np.zeros(x.shape[:2], dtype=bool)
        centers = []
        for k in range(self.params.substeps):
            accel = tuple(self.applied_at(tau, applied0, (k + f) * h) / self.inertia_diag for f in (0.0, 0.5, 1.0))
            x = substep(x, accel, h, s.time + k * h)
            limited |= self._project_pitch(x)
            centers.append(x[..., CENTER])
        return x, limited, centers

    def _project_pitch(self, x: Array) -> Array:
        """Enforce |θ| ≤ pitch_limit on a packed state in place; returns where it acted (B, n)."""
        x[..., PITCH], x[..., PITCH_RATE], over = pitch_envelope(
            x[..., PITCH], x[..., PITCH_RATE], self.params.pitch_limit
        )
        return over

    # ------------------------------------------------------------------ exact integrator
    def _exact_coefficients(self, length: float, order: int) -> tuple[ResponseCoefficients, Array]:
        # Cached per parameter set: the closed form's coefficients at the quadrature nodes and
        # the interval's end depend only on the damping rates, the lag and the interval.
        key = (self.actuator_lag, self._params_version, length, order)
        cached = self._exact_cache.get((length, order))
        if cached is None or cached[0] != key:
            nodes, weights = gauss_legendre(order, length)
            coeffs = response_coefficients(self._damping_rate_diag, self.actuator_lag, np.append(nodes, length))
            cached = self._exact_cache[(length, order)] = (key, coeffs, weights)
        return cached[1], cached[2]

    def _exact_interval(
        self,
        c: ResponseCoefficients,
        weights: Array,
        center: Array,
        pitch: Array,
        yaw: Array,
        eta0: Array,
        a_c: Array,
        a_0: Array,
        length: float,
        time: Array,
        coarse_field: bool = False,
        uniform: Array | None = None,
        current_magnitude: Array | None = None,
    ) -> tuple[Array, Array, Array, Array, tuple[Array, Array] | None]:
        """(center, pitch, yaw, η, field) after one interval of the closed form (eq. 3 under a
        held τ̄). A current field is integrated by the same Gauss rule, sampled along the cubic
        Hermite interpolant of the path between the start and the predicted end (error O(T⁴));
        ``field`` is then the field's sampled speed bound (b, n) and mean velocity (b, n, 3).
        ``coarse_field``: the trapezoidal rule from the start to the predicted end instead (for
        1 ms substeps, where its O(h³) error per substep is below 1e-9 m). ``current_magnitude``: the
        factor on the field per row of ``center`` (``field_velocity``)."""
        G = len(weights)
        rates, angle = exact_rates(c, a_c, a_0, eta0)
        start = center
        center = center + kinematics(pitch, yaw, rates[..., :G], angle[..., :G], weights).sum(axis=-2)
        if uniform is None and self.has_current:
            uniform = self.current[:, None, :]
        if uniform is not None:
            center = center + uniform * length
        end_pitch, end_yaw, end_eta = pitch + angle[..., 0, G], yaw + angle[..., 1, G], rates[..., G]
        field = None

        def velocity(position: Array, t: Array) -> Array:
            return self.field_velocity(position, t, current_magnitude)

        if self.current_field is not None and coarse_field:
            v0 = velocity(start, time)
            mean = 0.5 * (v0 + velocity(center + v0 * length, time + length))
            center = center + mean * length
            field = (np.sqrt(np.sum(mean * mean, axis=-1)), mean)
        elif self.current_field is not None:
            uniform = 0.0 if uniform is None else uniform
            field_start = velocity(start, time)
            v_start = eta0[..., 0, None] * heading(pitch, yaw) + uniform + field_start
            own_end = end_eta[..., 0, None] * heading(end_pitch, end_yaw) + uniform
            mean = field_start
            for _ in range(2):  # predictor, then one corrector: the end's error drops to O(T³)
                predicted = center + mean * length
                v_end = own_end + velocity(predicted, time + length)
                samples = []
                for x in c.instants[:G] / length:
                    h00, h10, h01, h11 = 2 * x**3 - 3 * x**2 + 1, x**3 - 2 * x**2 + x, -2 * x**3 + 3 * x**2, x**3 - x**2
                    on_path = h00 * start + h10 * length * v_start + h01 * predicted + h11 * length * v_end
                    samples.append(velocity(on_path, time + x * length))
                mean = sum(w * v for w, v in zip(weights, samples)) / length
            center = center + mean * length
            field = (np.max([np.linalg.norm(v, axis=-1) for v in samples], axis=0), mean)
        return center, end_pitch, end_yaw, end_eta, field

    def _rate_bound(self, a_c: Array, a_0: Array, eta0: Array) -> Array:
        """max over the period of |η| per channel (b, n, 3): η stays in the hull of η₀ and a/d
        (the applied input moves monotonically from a₀ to a_c)."""
        d = self._damping_rate_diag
        T = self.params.control_dt
        demand = np.maximum(np.abs(a_c), np.abs(a_0))
        damped = d > 0
        hull = np.maximum(np.abs(eta0), demand / np.where(damped, d, 1.0))
        # and d|η|/dt ≤ |a|: the hull is loose when the terminal speed a/d is far away
        return np.minimum(np.where(damped, hull, np.inf), np.abs(eta0) + T * demand)

    def _exact_centers_at(
        self, s: SimState, a_c: Array, a_0: Array, field: tuple[Array, Array] | None, instants: Array
    ) -> list[Array]:
        """Centres of every scene at the given instants (K,) [s] of the period from ``s`` (for
        contact checks), composite Gauss."""
        nodes, weights = gauss_legendre(SUBSTEP_QUADRATURE, 1.0)
        starts = np.concatenate(([0.0], instants[:-1]))
        lengths = instants - starts
        points = (starts[:, None] + lengths[:, None] * nodes).ravel()
        coeffs = response_coefficients(self._damping_rate_diag, self.actuator_lag, points)
        eta, angle = exact_rates(coeffs, a_c, a_0, s.body_velocity)
        samples = kinematics(s.pitch, s.yaw, eta, angle, (lengths[:, None] * weights).ravel())
        steps = samples.reshape(*samples.shape[:2], len(instants), len(nodes), 3).sum(axis=-2)
        current = self.current[:, None, :] if self.has_current else 0.0
        path = s.center[..., None, :] + np.cumsum(steps, axis=-2)
        out = [path[..., k, :] + current * instants[k] for k in range(len(instants))]
        if field is not None:  # the field's mean velocity over the period (contact checks only)
            out = [c + field[1] * t for c, t in zip(out, instants)]
        return out

    def _exact_substeps(
        self, s: SimState, vehicles: Array, tau: Array, applied0: Array
    ) -> tuple[Array, Array, list[Array]]:
        """The closed form substep by substep from ``s``, with the pitch envelope projected after
        each (the envelope makes the motion piecewise), for the vehicles of the (B, n) mask
        ``vehicles`` only: each is treated as a scene of one, so its neighbours keep the
        one-period closed form. ``tau`` and ``applied0`` are (B, n, 3); returns the end state
        (k, 8), pitch-limited flags (k,) and the centres (k, 3) at every substep instant."""
        h = self.params.physics_dt
        full, weights = self._exact_coefficients(h, SUBSTEP_QUADRATURE)

        def pick(a: Array | None) -> Array | None:  # (B, n, ...) → (k, 1, ...)
            return None if a is None else a[vehicles][:, None]

        picked = {name: pick(getattr(full, name)) for name in ("decay", "p1", "p2", "r", "big_r")}
        coeffs = ResponseCoefficients(instants=full.instants, **picked)
        inertia = pick(self.inertia_diag)
        tau, applied0 = pick(tau), pick(applied0)
        center, pitch, yaw, eta = pick(s.center), pick(s.pitch), pick(s.yaw), pick(s.body_velocity)
        uniform = pick(np.broadcast_to(self.current[:, None, :], s.center.shape)) if self.has_current else None
        t0 = np.broadcast_to(s.time[:, None], s.pitch.shape)[vehicles]
        # the field's factor per picked vehicle, (k, 1, 1)
        scale = (
            None
            if self.current_magnitude is None
            else pick(np.broadcast_to(self.current_magnitude[:, None], s.pitch.shape))[..., None]
        )
        limited = np.zeros(pitch.shape, dtype=bool)
        a_c = tau / inertia
        centers = []
        for k in range(self.params.substeps):
            a_0 = self.applied_at(tau, applied0, k * h) / inertia
            center, pitch, yaw, eta, _ = self._exact_interval(
                coeffs,
                weights,
                center,
                pitch,
                yaw,
                eta,
                a_c,
                a_0,
                h,
                t0 + k * h,
                coarse_field=True,
                uniform=uniform,
                current_magnitude=scale,
            )
            pitch, rate, over = pitch_envelope(pitch, eta[..., 1], self.params.pitch_limit)
            if np.any(over):
                eta = np.concatenate((eta[..., :1], rate[..., None], eta[..., 2:]), axis=-1)
                limited |= over
            centers.append(center[:, 0])
        return pack(center, pitch, yaw, eta)[:, 0], limited[:, 0], centers
