"""Kernels of the expert's eq. 46a: the input with eq. 10's regressor, and the adaptive tick
around it (the pitch guard, freezing, eq. 46d) (reference: ``adaptive.tracking_input``,
``ParameterEstimator.tick``); eq. 46b's kernels are in ``formation``."""

from __future__ import annotations

import math

import numpy as np

from .arrays import as_rows, constant
from .jit_options import jit as _jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["tracking_input", "adaptive_tick"]


# ---------------------------------------------------------------------------- eq. 46a with eq. 10's Y
@_jit(inline=True)
def _tracking_row(
    r, theta, phi, trig, given, eta, p_dot, L, mu, mu_dot, phi_hat, k_a, extra, rows, rates, tau, tau_bar, Y, v_err
):  # pragma: no cover - compiled
    """Row r's τ̄ (into ``tau_bar[r]``), its regressor Y (3, 12) and velocity error ṽ (3,) (into
    ``Y`` and ``v_err``: the caller's rows of its outputs, or scratch); rows, rates (3, 3) and
    tau (3,) are scratch. Inlined: called as a function once per row with scratch arrays it made
    the adaptive tick 1.5x slower."""
    if given:  # the simulator's (cos θ, sin θ, cos φ, sin φ) of this state
        c_t, s_t, c_p, s_p = trig[r, 0], trig[r, 1], trig[r, 2], trig[r, 3]
    else:
        c_t, s_t, c_p, s_p = np.cos(theta[r]), np.sin(theta[r]), np.cos(phi[r]), np.sin(phi[r])
    td, pd = eta[r, 1], eta[r, 2]
    rows[0, 0], rows[0, 1], rows[0, 2] = c_t * c_p, c_t * s_p, s_t
    rows[1, 0], rows[1, 1], rows[1, 2] = -s_t * c_p, -s_t * s_p, c_t
    rows[2, 0], rows[2, 1], rows[2, 2] = -s_p / c_t, c_p / c_t, 0.0
    rates[0, 0] = -td * s_t * c_p - pd * c_t * s_p
    rates[0, 1] = -td * s_t * s_p + pd * c_t * c_p
    rates[0, 2] = td * c_t
    rates[1, 0] = -td * c_t * c_p + pd * s_t * s_p
    rates[1, 1] = -td * c_t * s_p - pd * s_t * c_p
    rates[1, 2] = -td * s_t
    rates[2, 0] = -td * s_p * s_t / c_t**2 - pd * c_p / c_t
    rates[2, 1] = td * c_p * s_t / c_t**2 - pd * s_p / c_t
    rates[2, 2] = 0.0
    for k in range(3):
        along = rows[k, 0] * mu_dot[r, 0] + rows[k, 1] * mu_dot[r, 1] + rows[k, 2] * mu_dot[r, 2]
        turn = rates[k, 0] * mu[r, 0] + rates[k, 1] * mu[r, 1] + rates[k, 2] * mu[r, 2]
        for i in range(3):
            Y[i, k] = rows[k, i] * (along + turn)
    col = 3
    for a in range(3):
        for b in range(3):
            proj = rows[b, 0] * p_dot[r, 0] + rows[b, 1] * p_dot[r, 1] + rows[b, 2] * p_dot[r, 2]
            for i in range(3):
                Y[i, col] = rows[a, i] * proj
            col += 1
    for i in range(3):
        v_err[i] = p_dot[r, i] - mu[r, i]
        acc = 0.0
        for q in range(12):
            acc += Y[i, q] * phi_hat[r, q]
        tau[i] = -k_a * v_err[i] + acc + extra[r, i]
    length = L[r]
    tx, ty, tz = tau[0], tau[1], tau[2]
    tau_bar[r, 0] = c_t * c_p * tx + c_t * s_p * ty + s_t * tz
    tau_bar[r, 1] = length * (-s_t * c_p * tx - s_t * s_p * ty + c_t * tz)
    tau_bar[r, 2] = length * (-c_t * s_p * tx + c_t * c_p * ty)


@_jit
def _tracking_rows(
    lo, hi, theta, phi, trig, given, eta, p_dot, L, mu, mu_dot, phi_hat, k_a, extra, tau_bar, Y, v_err
):  # pragma: no cover - compiled
    rows = np.empty((3, 3))
    rates = np.empty((3, 3))
    tau = np.empty(3)
    for r in range(lo, hi):
        _tracking_row(
            r,
            theta,
            phi,
            trig,
            given,
            eta,
            p_dot,
            L,
            mu,
            mu_dot,
            phi_hat,
            k_a,
            extra,
            rows,
            rates,
            tau,
            tau_bar,
            Y[r],
            v_err[r],
        )


def _zeros(shape: tuple[int, ...], dtype=np.float64) -> Array:
    """A read-only array of zeros, kept per shape: the kernels' stand-in for an absent input."""
    return constant(shape, 0, dtype)


def _vehicle_rows(pitch: Array, yaw: Array, hand_length: Array, v_ref: Array):
    """(leading shape, its row count N, ``flat``) of a set of vehicles' inputs: ``flat(x, tail,
    dtype)`` lays ``x`` out as the kernels read it, (N, *tail) C-contiguous (no copy when it is)."""
    shape = pitch.shape if type(pitch) is np.ndarray else np.shape(pitch)  # np.shape: a µs a call
    if (
        type(yaw) is not np.ndarray
        or type(hand_length) is not np.ndarray
        or type(v_ref) is not np.ndarray
        or yaw.shape != shape
        or hand_length.shape != shape
        or v_ref.shape[:-1] != shape
    ):
        shape = np.broadcast_shapes(shape, np.shape(yaw), np.shape(hand_length), np.shape(v_ref)[:-1])
    N = math.prod(shape)  # not np.prod: 3 µs a call, this runs twice per control step

    def flat(x: Array, tail: tuple[int, ...] = (), dtype=np.float64) -> Array:
        return as_rows(x, shape + tail, dtype).reshape((N,) + tail)

    return shape, N, flat


def _tracking_inputs(
    pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra, trig=None
):
    """What both eq. 46a kernels read, laid out: (leading shape, N, ``flat``, and the kernel
    arguments from θ to the extra term). ``trig`` (..., 4): cos θ, sin θ, cos φ, sin φ when the
    caller has them (``Sim.attitude_trig``); else the kernel takes them itself (libm's, as
    numpy's)."""
    shape, N, flat = _vehicle_rows(pitch, yaw, hand_length, v_ref)
    scalar, vector = (N,), (N, 3)
    lead3 = shape + (3,)
    # as_rows and reshape inline (this runs twice per control step, a dozen arrays each)
    theta = as_rows(pitch, shape).reshape(scalar)
    phi = theta if trig is not None else as_rows(yaw, shape).reshape(scalar)  # φ only for its trigonometry
    inputs = (
        theta,
        phi,
        _NO_TRIG if trig is None else as_rows(trig, shape + (4,)).reshape((N, 4)),
        trig is not None,
        as_rows(body_velocity, lead3).reshape(vector),
        as_rows(hand_velocity, lead3).reshape(vector),
        as_rows(hand_length, shape).reshape(scalar),
        as_rows(v_ref, lead3).reshape(vector),
        as_rows(v_ref_dot, lead3).reshape(vector),
        as_rows(phi_hat, shape + (12,)).reshape((N, 12)),
        float(k_a),
        _zeros(vector) if extra is None else as_rows(extra, lead3).reshape(vector),
    )
    return shape, N, flat, inputs


_NO_TRIG = np.zeros((1, 4))  # the kernels' stand-in when they take the trigonometry themselves
_tracking_input = _rows(_tracking_rows, light=True)


def tracking_input(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    extra: Array | None = None,
    trig: Array | None = None,
) -> tuple[Array, Array, Array]:
    """``adaptive.tracking_input`` (τ̄ (..., 3), Y (..., 3, 12), ṽ (..., 3)); ``trig`` (..., 4):
    cos θ, sin θ, cos φ, sin φ of ``pitch`` and ``yaw`` when the caller has them."""
    shape, N, _, inputs = _tracking_inputs(
        pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra, trig
    )
    tau_bar, v_err = np.empty((N, 3)), np.empty((N, 3))
    Y = np.empty((N, 3, 12))
    _tracking_input(N, *inputs, tau_bar, Y, v_err)
    return tau_bar.reshape(shape + (3,)), Y.reshape(shape + (3, 12)), v_err.reshape(shape + (3,))


@_rows(light=True)
def _adaptive_tick(
    lo,
    hi,
    pitch_,
    phi,
    trig,
    given,
    eta,
    p_dot,
    L,
    mu,
    mu_dot,
    phi_hat,
    k_a,
    extra,
    guard,
    freeze,
    limits,
    has_limits,
    stale,
    gamma_dt,
    sigma,
    nominal,
    lower,
    upper,
    bounded,
    saturate,
    tau_bar,
    phi_next,
):  # pragma: no cover - compiled
    guard_angle, stiffness, damping = guard[0], guard[1], guard[2]
    # a row's Y and ṽ are needed by that row alone: scratch, not (N, 3, 12) written to memory and
    # read back (at B = 1024, 8192 rows: 2.4 MB a tick)
    rows = np.empty((3, 3))
    rates = np.empty((3, 3))
    tau = np.empty(3)
    Y = np.empty((3, 12))
    v_err = np.empty(3)
    for r in range(lo, hi):
        _tracking_row(
            r,
            pitch_,
            phi,
            trig,
            given,
            eta,
            p_dot,
            L,
            mu,
            mu_dot,
            phi_hat,
            k_a,
            extra,
            rows,
            rates,
            tau,
            tau_bar,
            Y,
            v_err,
        )
        # the pitch guard (adaptive.pitch_guard)
        pitch = pitch_[r]
        rate = eta[r, 1]
        excess = pitch - min(max(pitch, -guard_angle), guard_angle)
        correction = -stiffness * excess - damping * (rate if excess * rate > 0 else 0.0)
        tau_bar[r, 1] = (0.0 if excess * tau_bar[r, 1] > 0 else tau_bar[r, 1]) + correction
        # freezing (adaptive.adaptation_frozen), then eq. 46d (ParameterEstimator.update)
        frozen = False
        if freeze:
            frozen = np.abs(pitch) > guard_angle or stale[r]
            if has_limits:
                for c in range(3):
                    if np.abs(tau_bar[r, c]) > limits[c]:
                        frozen = True
        for q in range(12):
            if frozen:
                phi_next[r, q] = phi_hat[r, q]
                continue
            change = Y[0, q] * v_err[0] + Y[1, q] * v_err[1] + Y[2, q] * v_err[2]
            if sigma != 0.0:
                change = change + sigma * (phi_hat[r, q] - nominal[q])
            value = phi_hat[r, q] - gamma_dt * change
            if bounded:
                value = min(max(value, lower[q]), upper[q])
            phi_next[r, q] = value
        if saturate:  # np.minimum(np.maximum(τ̄, −limits), limits)'s values, NaN kept as numpy keeps it
            for c in range(3):
                x = tau_bar[r, c]
                tau_bar[r, c] = -limits[c] if x < -limits[c] else limits[c] if x > limits[c] else x


def adaptive_tick(
    pitch: Array,
    yaw: Array,
    body_velocity: Array,
    hand_velocity: Array,
    hand_length: Array,
    v_ref: Array,
    v_ref_dot: Array,
    phi_hat: Array,
    k_a: float,
    extra: Array | None,
    guard: tuple[float, float, float],
    freeze: bool,
    limits: Array | None,
    stale: Array | None,
    gamma_dt: float,
    sigma: float,
    nominal: Array,
    lower: Array | None,
    upper: Array | None,
    trig: Array | None = None,
    saturate: bool = False,
) -> tuple[Array, Array]:
    """``ParameterEstimator.tick``: (τ̄ (..., 3) after the pitch guard, clipped to ``limits`` if
    ``saturate``; the new ϕ̂ (..., 12)) in one pass (eq. 46a with eq. 10's Y, the guard, the
    freezing, eq. 46d, which sees τ̄ before the clip); ``trig`` (..., 4) as in ``tracking_input``."""
    shape, N, flat, inputs = _tracking_inputs(
        pitch, yaw, body_velocity, hand_velocity, hand_length, v_ref, v_ref_dot, phi_hat, k_a, extra, trig
    )
    tau_bar, phi_next = np.empty((N, 3)), np.empty((N, 12))
    _adaptive_tick(
        N,
        *inputs,
        as_rows(guard, (3,)),
        bool(freeze),
        _zeros((3,)) if limits is None else as_rows(limits, (3,)),
        limits is not None,
        _zeros((N,), np.bool_) if stale is None else flat(stale, (), np.bool_),
        float(gamma_dt),
        float(sigma),
        as_rows(nominal, (12,)),
        _zeros((12,)) if lower is None else as_rows(lower, (12,)),
        _zeros((12,)) if upper is None else as_rows(upper, (12,)),
        lower is not None,
        bool(saturate) and limits is not None,
        tau_bar,
        phi_next,
    )
    return tau_bar.reshape(shape + (3,)), phi_next.reshape(shape + (12,))
