"""Kernel of the exact integrator's control period: the closed-form velocities and attitudes
with the Gauss-Legendre position integral and the per-channel rate bound (references:
``integrate.exact_rates``, ``integrate.kinematics`` and ``Integrator._rate_bound`` as
``Integrator._exact_interval`` combines them without a current field)."""

from __future__ import annotations

import numpy as np

from .arrays import as_rows, kept_per
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["exact_period", "hand_kinematics", "outside_envelope"]


@_rows
def _exact_period(
    lo,
    hi,
    decay,
    p1,
    p2,
    r,
    big_r,
    lagged,
    weights,
    center,
    pitch,
    yaw,
    eta0,
    a_c,
    a_0,
    uniform,
    has_uniform,
    length,
    rate,
    speed,
    pitch_limit,
    out_center,
    out_pitch,
    out_yaw,
    out_eta,
    bound,
    travel,
    near,
):  # pragma: no cover - compiled
    n = pitch.shape[1]
    G = weights.shape[0]
    eta = np.empty((3, G + 1))
    angle = np.empty((2, G + 1))
    for b in range(lo, hi):
        for i in range(n):
            for ch in range(3):
                gap = a_0[b, i, ch] - a_c[b, i, ch]
                for g in range(G + 1):
                    e = eta0[b, i, ch] * decay[b, i, ch, g] + a_c[b, i, ch] * p1[b, i, ch, g]
                    if lagged:
                        e = e + gap * r[b, i, ch, g]
                    eta[ch, g] = e
                    if ch > 0:
                        a = eta0[b, i, ch] * p1[b, i, ch, g] + a_c[b, i, ch] * p2[b, i, ch, g]
                        if lagged:
                            a = a + gap * big_r[b, i, ch, g]
                        angle[ch - 1, g] = a
            sx = 0.0
            sy = 0.0
            sz = 0.0
            for g in range(G):
                th = pitch[b, i] + angle[0, g]
                ps = yaw[b, i] + angle[1, g]
                ws = eta[0, g] * weights[g]
                horizontal = ws * np.cos(th)
                if g == 0:
                    sx, sy, sz = horizontal * np.cos(ps), horizontal * np.sin(ps), ws * np.sin(th)
                else:
                    sx += horizontal * np.cos(ps)
                    sy += horizontal * np.sin(ps)
                    sz += ws * np.sin(th)
            cx = center[b, i, 0] + sx
            cy = center[b, i, 1] + sy
            cz = center[b, i, 2] + sz
            if has_uniform:
                cx = cx + uniform[b, 0] * length
                cy = cy + uniform[b, 1] * length
                cz = cz + uniform[b, 2] * length
            out_center[b, i, 0], out_center[b, i, 1], out_center[b, i, 2] = cx, cy, cz
            out_pitch[b, i] = pitch[b, i] + angle[0, G]
            out_yaw[b, i] = yaw[b, i] + angle[1, G]
            for ch in range(3):
                out_eta[b, i, ch] = eta[ch, G]
                # max |η| over the period: within the hull of η₀ and a/d, and |η₀| + T|a|
                d = rate[b, i, ch]
                demand = max(np.abs(a_c[b, i, ch]), np.abs(a_0[b, i, ch]))
                start = np.abs(eta0[b, i, ch])
                drift = start + length * demand
                if d > 0:
                    hull = max(start, demand / d)
                    bound[b, i, ch] = min(hull, drift)
                else:
                    bound[b, i, ch] = min(np.inf, drift)
            # Integrator._exact_period's path-length bound and its test for the pitch envelope
            travel[b, i] = length * (bound[b, i, 0] + speed[b])
            near[b, i] = np.abs(pitch[b, i]) + length * bound[b, i, 1] > pitch_limit


_DUMMY = np.zeros((1, 1, 1, 1))


_laid_out: dict[tuple, tuple] = {}


def _coefficient_rows(coeffs, shape: tuple[int, ...]) -> tuple[Array, ...]:
    """The closed form's five coefficient arrays as the kernel reads them, (B, n, 3, G + 1) each
    (the integrator lays them out so already: no copy), the lag's two a placeholder without lag.
    Kept per coefficient set: the integrator caches its coefficients, and this runs every period."""

    def lay_out() -> tuple[Array, ...]:
        names = ("decay", "p1", "p2") + (("r", "big_r") if coeffs.r is not None else ())
        rows = tuple(as_rows(getattr(coeffs, name), shape + getattr(coeffs, name).shape[-1:]) for name in names)
        return rows + (_DUMMY,) * (5 - len(rows))

    return kept_per(_laid_out, coeffs, lay_out, shape)


def exact_period(
    coeffs,
    weights: Array,
    center: Array,
    pitch: Array,
    yaw: Array,
    eta0: Array,
    a_c: Array,
    a_0: Array,
    uniform: Array | None,
    length: float,
    rate: Array,
    speed: Array,
    pitch_limit: float,
) -> tuple[Array, ...]:
    """One control period of ``length`` [s] in closed form for every vehicle, no current field:
    (center (B, n, 3), pitch, yaw (B, n), η (B, n, 3), rate bound (B, n, 3), path-length bound
    (B, n) [m], whether the pitch may reach ±``pitch_limit`` (B, n)). ``coeffs`` holds the
    closed form's coefficients at the G nodes and the end (``exact.ResponseCoefficients``),
    ``rate`` the damping rates (B, n, 3) [1/s], ``uniform`` the current (B, 1, 3) or None,
    ``speed`` its speed (B,) [m/s]."""
    c = np.ascontiguousarray
    lagged = coeffs.r is not None
    out = (
        np.empty_like(center),
        np.empty_like(pitch),
        np.empty_like(yaw),
        np.empty_like(eta0),
        np.empty_like(eta0),
        np.empty_like(pitch),
        np.empty(pitch.shape, dtype=np.bool_),
    )
    _exact_period(
        pitch.shape[0],
        *_coefficient_rows(coeffs, eta0.shape),
        lagged,
        c(weights, dtype=np.float64),
        c(center),
        c(pitch),
        c(yaw),
        c(eta0),
        c(a_c),
        c(a_0),
        np.zeros((1, 3)) if uniform is None else c(uniform.reshape(-1, 3)),
        uniform is not None,
        float(length),
        as_rows(rate, eta0.shape),
        as_rows(speed, pitch.shape[:1]),
        float(pitch_limit),
        *out,
    )
    return out


@_rows
def _hand_kinematics(
    lo, hi, center, pitch, yaw, eta, L, water, per_vehicle, position, velocity, trig
):  # pragma: no cover
    n = pitch.shape[1]
    for b in range(lo, hi):
        for i in range(n):
            ct, st = np.cos(pitch[b, i]), np.sin(pitch[b, i])
            cp, sp = np.cos(yaw[b, i]), np.sin(yaw[b, i])
            trig[b, i, 0], trig[b, i, 1], trig[b, i, 2], trig[b, i, 3] = ct, st, cp, sp
            length = L[b, i]
            position[b, i, 0] = center[b, i, 0] + length * (ct * cp)
            position[b, i, 1] = center[b, i, 1] + length * (ct * sp)
            position[b, i, 2] = center[b, i, 2] + length * st
            v, wt, wp = eta[b, i, 0], eta[b, i, 1], eta[b, i, 2]
            k = i if per_vehicle else 0
            velocity[b, i, 0] = (ct * cp * v - length * st * cp * wt - length * ct * sp * wp) + water[b, k, 0]
            velocity[b, i, 1] = (ct * sp * v - length * st * sp * wt + length * ct * cp * wp) + water[b, k, 1]
            velocity[b, i, 2] = (st * v + length * ct * wt + 0.0 * wp) + water[b, k, 2]


def hand_kinematics(
    center: Array, pitch: Array, yaw: Array, eta: Array, L: Array, water: Array
) -> tuple[Array, Array, Array]:
    """Hand positions p = c + L u (eq. 5) and velocities ṗ = T η + water (eq. 6 plus the current
    at the centres: (B, n, 3), or (B, 3) where it is uniform in each scene), each (B, n, 3), and
    the attitude's cos θ, sin θ, cos φ, sin φ (B, n, 4) they were built from (references:
    ``dynamics.hand_position``, and ``dynamics.hand_velocity`` plus the water's velocity;
    ``dynamics.attitude_trig``)."""
    c = np.ascontiguousarray
    position, velocity = np.empty_like(center), np.empty_like(center)
    trig = np.empty(pitch.shape + (4,))
    per_vehicle = water.ndim == 3
    flow = c(water, dtype=np.float64).reshape(pitch.shape[0], -1, 3)
    _hand_kinematics(
        pitch.shape[0], c(center), c(pitch), c(yaw), c(eta), c(L), flow, per_vehicle, position, velocity, trig
    )
    return position, velocity, trig


@_rows(light=True)
def _outside_envelope(lo, hi, center, eta, pitch, yaw, position, speed, rate, out):  # pragma: no cover - compiled
    n = pitch.shape[1]
    for b in range(lo, hi):
        bad = False
        for i in range(n):
            # written as "not (|x| <= bound)" so that NaN counts as outside
            for c in range(3):
                if not np.abs(center[b, i, c]) <= position:
                    bad = True
            if not np.abs(eta[b, i, 0]) <= speed:
                bad = True
            if not (np.abs(eta[b, i, 1]) <= rate and np.abs(eta[b, i, 2]) <= rate):
                bad = True
            if not (np.isfinite(pitch[b, i]) and np.isfinite(yaw[b, i])):
                bad = True
        out[b] = bad


def outside_envelope(
    center: Array, eta: Array, pitch: Array, yaw: Array, position: float, speed: float, rate: float
) -> Array:
    """(B,) True where any vehicle of the scene is non-finite or outside the envelope (reference:
    ``Sim._outside_envelope``): |centre| ≤ ``position`` [m] per axis, |surge| ≤ ``speed`` [m/s],
    |pitch and yaw rates| ≤ ``rate`` [rad/s]."""
    c = np.ascontiguousarray
    out = np.empty(pitch.shape[0], dtype=np.bool_)
    _outside_envelope(
        pitch.shape[0], c(center), c(eta), c(pitch), c(yaw), float(position), float(speed), float(rate), out
    )
    return out
