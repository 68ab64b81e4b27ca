"""Closed-form solution of the body-velocity dynamics under a held input (the "exact" integrator).

With a diagonal damping matrix (the paper's vehicle and every model-mismatch draw), each
body-velocity channel k of eq. 3b obeys the scalar linear ODE

    η̇_k = a_k(s) − d_k η_k,        d_k = D̄_kk / M̄_kk  [1/s],

where ``a(s)`` is the applied acceleration M̄⁻¹τ̄: constant (``a_c``) under the zero-order hold,
or, behind a first-order thruster lag of rate ``λ = 1/τ_lag``, ``a(s) = a_c + (a_0 − a_c) e^{−λs}``.
Its solution and its time integral (the pitch and yaw angles, eq. 3a) are

    η(s)      = η₀ e^{−ds} + a_c φ₁(d, s) + (a₀ − a_c) r(s)
    ∫₀ˢ η     = η₀ φ₁(d, s) + a_c φ₂(d, s) + (a₀ − a_c) R(s)

with φ₁(x, s) = (1 − e^{−xs})/x, φ₂(x, s) = (s − φ₁(x, s))/x, r(s) = e^{−λs} φ₁(d − λ, s) and
R(s) = ∫₀ˢ r = (φ₁(λ, s) − φ₁(d, s))/(d − λ). The coefficients depend only on the parameters and
the sample instants, so ``Sim`` computes them once per parameter change; a control step is then
a few multiply-adds per channel. Every function here is evaluated in a form that stays accurate
where the textbook formula cancels (x s → 0, d → λ); the tests hold them against
``scipy.linalg.expm`` of the augmented linear system.

The position (the only nonlinear part, ċ = u [cos θ cos ψ, cos θ sin ψ, sin θ]) is integrated by
Gauss-Legendre quadrature over the control period: its integrand is analytic in time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Array = np.ndarray

__all__ = [
    "phi1",
    "phi2",
    "lag_response",
    "lag_response_integral",
    "ResponseCoefficients",
    "response_coefficients",
    "gauss_legendre",
]

# Below these |x s| the closed forms lose digits to cancellation and their Taylor series
# (truncated after five terms: error below 1e-13 relative) take over.
_SERIES = 1e-2
# Where |d − λ| s is below this, R(s) is taken at the confluent limit d = λ (relative error
# O((d − λ)² s²) ≤ 1e-10); above it the divided difference loses at most eps/1e-5 ≈ 2e-11.
_CONFLUENT = 1e-5


def phi1(x: Array, s: Array) -> Array:
    """φ₁(x, s) = (1 − e^{−xs})/x, equal to s at x = 0; any sign of x."""
    x, s = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(s, dtype=float))
    safe = np.where(x == 0.0, 1.0, x)
    return np.where(x == 0.0, s, -np.expm1(-x * s) / safe)


def phi2(x: Array, s: Array) -> Array:
    """φ₂(x, s) = ∫₀ˢ φ₁(x, σ) dσ = (s − φ₁(x, s))/x, equal to s²/2 at x = 0."""
    x, s = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(s, dtype=float))
    z = x * s
    small = np.abs(z) < _SERIES
    safe = np.where(small, 1.0, x)
    closed = (s - (-np.expm1(-z) / safe)) / safe
    series = s * s * (0.5 - z / 6.0 + z * z / 24.0 - z**3 / 120.0 + z**4 / 720.0)
    return np.where(small, series, closed)


def _dphi1_dx(x: Array, s: Array) -> Array:
    """∂φ₁/∂x = (s e^{−xs} − φ₁)/x, equal to −s²/2 at x = 0."""
    z = x * s
    small = np.abs(z) < _SERIES
    safe = np.where(small, 1.0, x)
    closed = (s * np.exp(-z) - (-np.expm1(-z) / safe)) / safe
    series = -s * s * (0.5 - z / 3.0 + z * z / 8.0 - z**3 / 30.0 + z**4 / 144.0)
    return np.where(small, series, closed)


def lag_response(d: Array, lam: float, s: Array) -> Array:
    """r(s) = ∫₀ˢ e^{−d(s−σ)} e^{−λσ} dσ: the channel's response to a unit e^{−λs} input."""
    d, s = np.broadcast_arrays(np.asarray(d, dtype=float), np.asarray(s, dtype=float))
    return np.exp(-lam * s) * phi1(d - lam, s)


def lag_response_integral(d: Array, lam: float, s: Array) -> Array:
    """R(s) = ∫₀ˢ r = (φ₁(λ, s) − φ₁(d, s))/(d − λ), and −∂φ₁/∂x at the confluent d = λ."""
    d, s = np.broadcast_arrays(np.asarray(d, dtype=float), np.asarray(s, dtype=float))
    gap = d - lam
    confluent = np.abs(gap * s) < _CONFLUENT
    safe = np.where(confluent, 1.0, gap)
    divided = (phi1(lam, s) - phi1(d, s)) / safe
    return np.where(confluent, -_dphi1_dx(0.5 * (d + lam), s), divided)


@dataclass(frozen=True)
class ResponseCoefficients:
    """Coefficients of the closed form at sample instants s_g; arrays (..., 3, G).

    ``eta = eta0 * decay + a_c * p1 + (a0 - a_c) * r`` and
    ``angle - angle0 = eta0 * p1 + a_c * p2 + (a0 - a_c) * big_r`` (the last two terms only with lag).
    """

    instants: Array
    decay: Array
    p1: Array
    p2: Array
    r: Array | None
    big_r: Array | None


def response_coefficients(rate: Array, lag: float, instants: Array) -> ResponseCoefficients:
    """Coefficients for damping rates ``rate`` (..., 3) [1/s], lag [s] (0: none), instants (G,) [s]."""
    d = np.asarray(rate, dtype=float)[..., None]
    s = np.asarray(instants, dtype=float)
    if lag > 0:
        lam = 1.0 / lag
        r, big_r = lag_response(d, lam, s), lag_response_integral(d, lam, s)
    else:
        r = big_r = None
    return ResponseCoefficients(instants=s, decay=np.exp(-d * s), p1=phi1(d, s), p2=phi2(d, s), r=r, big_r=big_r)


def gauss_legendre(order: int, length: float) -> tuple[Array, Array]:
    """Nodes and weights of the ``order``-point Gauss-Legendre rule on [0, length]."""
    x, w = np.polynomial.legendre.leggauss(order)
    return 0.5 * length * (x + 1.0), 0.5 * length * w
