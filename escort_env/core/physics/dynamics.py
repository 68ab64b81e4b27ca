"""Vehicle model of the paper (docs/equations.md §1, eq. 3-10), batched over any leading dimensions.

State of one vehicle: centre of mass ``c = (x, y, z)`` [m] (Earth frame, z up), pitch ``θ``
and yaw ``φ`` [rad], body velocities ``η = (v, w_θ, w_φ)`` [m/s, rad/s, rad/s].
Input ``τ̄ = (surge force [N], pitch torque [N·m], yaw torque [N·m])``.

Every function takes arrays with arbitrary leading dimensions ``...`` (for example
``(B, n)`` for B scenes of n vehicles) and works in float64. Small 3×3 algebra is written out
element by element instead of calling ``matmul``: the result is then bitwise identical
whatever the batch size (BLAS picks different kernels for different sizes), which is what lets
a batch of scenes step exactly like the same scenes run one by one.

The hand-point Jacobian ``J`` contains ``1/cos θ`` and is singular at ``θ = ±90°`` (docs/equations.md §6.1);
the simulator keeps ``|θ|`` below ``SimParams.pitch_limit`` so that every quantity here
stays finite along a simulated trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..validation import coerce_fields, require_at_most, require_positive

Array = np.ndarray

__all__ = [
    "VehicleParams",
    "heading",
    "attitude_trig",
    "hand_position",
    "hand_jacobian",
    "inverse_hand_jacobian",
    "hand_velocity",
    "hand_force_to_body",
    "euler_lagrange",
    "regressor",
    "parameter_vector",
    "body_acceleration",
    "kinetic_energy",
]


def _paper_damping() -> tuple[tuple[float, ...], ...]:
    return ((0.5, 0.0, 0.0), (0.0, 0.05, 0.0), (0.0, 0.0, 0.8))


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body parameters of one vehicle (paper §5.1 defaults).

    Attributes:
        mass: m [kg], surge inertia.
        inertia_pitch: I1 [kg·m²], moment of inertia about the body y axis.
        inertia_yaw: I2 [kg·m²], moment of inertia about the body z axis.
        damping: D̄, 3×3 [kg/s, kg·m²/s], acting on η = (v, w_θ, w_φ); its symmetric part
            must be positive semi-definite (damping only dissipates).
        hand_length: L [m], distance of the hand point ahead of the centre of mass.
    """

    mass: float = 10.0
    inertia_pitch: float = 0.8
    inertia_yaw: float = 0.03
    damping: tuple[tuple[float, ...], ...] = field(default_factory=_paper_damping)
    hand_length: float = 0.5

    #: the range of a mass or inertia [kg, kg·m²] and the largest damping entry
    MIN_INERTIA: ClassVar[float] = 1.0e-3
    MAX_INERTIA: ClassVar[float] = 1.0e9

    def __post_init__(self) -> None:
        coerce_fields(self)
        require_positive(self, ("mass", "inertia_pitch", "inertia_yaw", "hand_length"))
        for name in ("mass", "inertia_pitch", "inertia_yaw"):
            require_at_most(self, name, self.MAX_INERTIA, "kg or kg·m²", "a vehicle heavier than a supertanker")
            if getattr(self, name) < self.MIN_INERTIA:  # 1/m scales every acceleration: 0 overflows them
                raise ValueError(
                    f"VehicleParams.{name} must be at least {self.MIN_INERTIA:g} kg or kg·m², "
                    f"got {getattr(self, name)!r}"
                )
        require_at_most(self, "hand_length", 100.0, "m", "a hand point 100 m ahead of the vehicle")
        if self.hand_length < 1.0e-2:  # the moment arm L divides the inertias (I / L², eq. 3b): 0 overflows them
            raise ValueError(f"VehicleParams.hand_length must be at least 0.01 m, got {self.hand_length!r}")
        try:
            damping = np.asarray(self.damping, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(
                f"VehicleParams.damping must be a finite 3x3 matrix of numbers, got {self.damping!r}"
            ) from None
        if damping.shape != (3, 3) or not np.all(np.isfinite(damping)):
            raise ValueError(f"VehicleParams.damping must be a finite 3x3 matrix, got shape {damping.shape}")
        require_at_most(self, "damping", self.MAX_INERTIA, "", "damping no water gives")
        if np.linalg.eigvalsh(0.5 * (damping + damping.T)).min() < -1e-12:
            raise ValueError(
                "VehicleParams.damping must have a positive semi-definite symmetric part "
                f"(damping may only dissipate energy), got {damping.tolist()}"
            )
        # Normalise to a hashable tuple of tuples so that the dataclass stays frozen and equal
        # to one built from lists (YAML, JSON).
        object.__setattr__(self, "damping", tuple(tuple(float(x) for x in row) for row in damping))

    @property
    def inertia_diag(self) -> Array:
        """diag(M̄) = (m, I1, I2), shape (3,)."""
        return np.array([self.mass, self.inertia_pitch, self.inertia_yaw])

    @property
    def damping_matrix(self) -> Array:
        """D̄ as a (3, 3) array."""
        return np.array(self.damping, dtype=float)


def _trig(theta: Array, phi: Array) -> tuple[Array, Array, Array, Array]:
    theta = np.asarray(theta, dtype=float)
    phi = np.asarray(phi, dtype=float)
    return np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)


def attitude_trig(theta: Array, phi: Array) -> Array:
    """cos θ, sin θ, cos φ, sin φ stacked last, (..., 4): what every attitude-dependent quantity
    of a state (eq. 5-6, eq. 10's Y, the observations) is built from."""
    return np.stack(_trig(theta, phi), axis=-1)


def heading(theta: Array, phi: Array) -> Array:
    """Unit surge direction u(θ, φ) = (cθcφ, cθsφ, sθ), shape (..., 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    return np.stack(np.broadcast_arrays(ct * cp, ct * sp, st), axis=-1)


def hand_position(center: Array, theta: Array, phi: Array, L: Array | float) -> Array:
    """Hand point p = c + L u(θ, φ) (eq. 5), shape (..., 3)."""
    L = np.asarray(L, dtype=float)
    return np.asarray(center, dtype=float) + L[..., None] * heading(theta, phi)


def hand_jacobian(theta: Array, phi: Array, L: Array | float) -> Array:
    """T(θ, φ) with ṗ = T η (eq. 6), shape (..., 3, 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    L = np.asarray(L, dtype=float)
    ct, st, cp, sp, L = np.broadcast_arrays(ct, st, cp, sp, L)
    zero = np.zeros_like(ct)
    rows = (
        (ct * cp, -L * st * cp, -L * ct * sp),
        (ct * sp, -L * st * sp, L * ct * cp),
        (st, L * ct, zero),
    )
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def _jacobian_rows(theta: Array, phi: Array) -> tuple[Array, Array, Array]:
    """Rows (r1, q2, q3) of J without the 1/L factors (docs/equations.md §1.2), each (..., 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    ct, st, cp, sp = np.broadcast_arrays(ct, st, cp, sp)
    zero = np.zeros_like(ct)
    r1 = np.stack((ct * cp, ct * sp, st), axis=-1)
    q2 = np.stack((-st * cp, -st * sp, ct), axis=-1)
    q3 = np.stack((-sp / ct, cp / ct, zero), axis=-1)
    return r1, q2, q3


def _jacobian_row_rates(theta: Array, phi: Array, theta_dot: Array, phi_dot: Array) -> tuple[Array, Array, Array]:
    """Time derivatives (ṙ1, q̇2, q̇3) through θ̇ and φ̇, each (..., 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    td = np.asarray(theta_dot, dtype=float)
    pd = np.asarray(phi_dot, dtype=float)
    ct, st, cp, sp, td, pd = np.broadcast_arrays(ct, st, cp, sp, td, pd)
    zero = np.zeros_like(ct)
    r1_dot = np.stack((-td * st * cp - pd * ct * sp, -td * st * sp + pd * ct * cp, td * ct), axis=-1)
    q2_dot = np.stack((-td * ct * cp + pd * st * sp, -td * ct * sp - pd * st * cp, -td * st), axis=-1)
    q3_dot = np.stack((-td * sp * st / ct**2 - pd * cp / ct, td * cp * st / ct**2 - pd * sp / ct, zero), axis=-1)
    return r1_dot, q2_dot, q3_dot


def inverse_hand_jacobian(theta: Array, phi: Array, L: Array | float) -> Array:
    """J = T⁻¹ with η = J ṗ (eq. 7), shape (..., 3, 3). Singular at θ = ±90°."""
    L = np.asarray(L, dtype=float)[..., None]
    r1, q2, q3 = _jacobian_rows(theta, phi)
    r1, q2, q3, L = np.broadcast_arrays(r1, q2, q3, L)
    return np.stack((r1, q2 / L, q3 / L), axis=-2)


def hand_velocity(theta: Array, phi: Array, eta: Array, L: Array | float) -> Array:
    """ṗ = T(θ, φ) η (eq. 6) without forming T, shape (..., 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    eta = np.asarray(eta, dtype=float)
    v, wt, wp = eta[..., 0], eta[..., 1], eta[..., 2]
    L = np.asarray(L, dtype=float)
    return np.stack(
        (
            ct * cp * v - L * st * cp * wt - L * ct * sp * wp,
            ct * sp * v - L * st * sp * wt + L * ct * cp * wp,
            st * v + L * ct * wt + 0.0 * wp,
        ),
        axis=-1,
    )


def hand_force_to_body(theta: Array, phi: Array, tau: Array, L: Array | float) -> Array:
    """Body input τ̄ = Tᵀ τ that realises a hand-level input τ (τ = Jᵀ τ̄, eq. 9), (..., 3)."""
    ct, st, cp, sp = _trig(theta, phi)
    tau = np.asarray(tau, dtype=float)
    tx, ty, tz = tau[..., 0], tau[..., 1], tau[..., 2]
    L = np.asarray(L, dtype=float)
    return np.stack(
        (
            ct * cp * tx + ct * sp * ty + st * tz,
            L * (-st * cp * tx - st * sp * ty + ct * tz),
            L * (-ct * sp * tx + ct * cp * ty),
        ),
        axis=-1,
    )


def _outer(a: Array, b: Array) -> Array:
    return a[..., :, None] * b[..., None, :]


def _dot(a: Array, b: Array) -> Array:
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def euler_lagrange(
    theta: Array, phi: Array, theta_dot: Array, phi_dot: Array, params: VehicleParams
) -> tuple[Array, Array, Array]:
    """Hand-coordinate matrices of eq. 9: M = JᵀM̄J, C = JᵀM̄J̇, D = JᵀD̄J, each (..., 3, 3)."""
    L = params.hand_length
    r1, q2, q3 = _jacobian_rows(theta, phi)
    r1d, q2d, q3d = _jacobian_row_rates(theta, phi, theta_dot, phi_dot)
    rows = (r1, q2 / L, q3 / L)
    rates = (r1d, q2d / L, q3d / L)
    inertia = params.inertia_diag
    M = sum(inertia[k] * _outer(rows[k], rows[k]) for k in range(3))
    C = sum(inertia[k] * _outer(rows[k], rates[k]) for k in range(3))
    Dbar = params.damping_matrix
    D = sum(Dbar[a, b] * _outer(rows[a], rows[b]) for a in range(3) for b in range(3))
    return M, C, D


def regressor(
    theta: Array,
    phi: Array,
    theta_dot: Array,
    phi_dot: Array,
    p_dot: Array,
    mu: Array,
    mu_dot: Array,
) -> Array:
    """Regressor Y with M μ̇ + C μ + D ṗ = Y ϕ (eq. 10, docs/equations.md §1.4), shape (..., 3, 12).

    Y depends on neither L nor the masses: those are all inside ϕ (see ``parameter_vector``).
    """
    r1, q2, q3 = _jacobian_rows(theta, phi)
    r1d, q2d, q3d = _jacobian_row_rates(theta, phi, theta_dot, phi_dot)
    p_dot = np.asarray(p_dot, dtype=float)
    mu = np.asarray(mu, dtype=float)
    mu_dot = np.asarray(mu_dot, dtype=float)
    rows = (r1, q2, q3)
    cols = [row * (_dot(row, mu_dot) + _dot(rate, mu))[..., None] for row, rate in zip(rows, (r1d, q2d, q3d))]
    cols += [a * _dot(b, p_dot)[..., None] for a in rows for b in rows]
    cols = np.broadcast_arrays(*cols)
    return np.stack(cols, axis=-1)


def parameter_vector(params: VehicleParams) -> Array:
    """ϕ of eq. 10 in the order of docs/equations.md §1.4, shape (12,).

    ϕ = (m, I1/L², I2/L², D̄11, D̄12/L, D̄13/L, D̄21/L, D̄22/L², D̄23/L², D̄31/L, D̄32/L², D̄33/L²)
    """
    L = params.hand_length
    scale = np.array([1.0, L, L])  # J's rows carry 1, 1/L, 1/L
    Dbar = params.damping_matrix / np.outer(scale, scale)
    return np.concatenate(([params.mass, params.inertia_pitch / L**2, params.inertia_yaw / L**2], Dbar.ravel()))


def body_acceleration(
    eta: Array, tau_bar: Array, inertia_diag: Array, damping: Array, external: Array | None = None
) -> Array:
    """η̇ = M̄⁻¹ (τ̄ + τ_ext − D̄ η) (eq. 3b), shape (..., 3).

    Args:
        eta: body velocities (..., 3).
        tau_bar: body input (..., 3).
        inertia_diag: (m, I1, I2), broadcastable to (..., 3).
        damping: D̄, broadcastable to (..., 3, 3).
        external: optional extra generalised force (..., 3), e.g. a hydrostatic moment.
    """
    D = np.asarray(damping, dtype=float)
    damping_force = (
        D[..., :, 0] * eta[..., 0, None] + D[..., :, 1] * eta[..., 1, None] + D[..., :, 2] * eta[..., 2, None]
    )
    force = tau_bar - damping_force
    if external is not None:
        force = force + external
    return force / inertia_diag


def kinetic_energy(eta: Array, inertia_diag: Array) -> Array:
    """½ ηᵀ M̄ η [J], shape (...)."""
    eta = np.asarray(eta, dtype=float)
    return 0.5 * np.sum(np.asarray(inertia_diag) * eta**2, axis=-1)
