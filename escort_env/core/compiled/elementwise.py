"""Kernels for elementwise passes of the step: ``Sim.step``'s input check and saturation and its
heading wrap over every vehicle (references: ``Sim.validate_input`` with the
``np.minimum(np.maximum(...))`` saturation of ``Sim.step``, and ``state.wrap_angle``; the
fronts' action check uses the first too), and the guidance's scaled distances. At
B = 1024 numpy took 180 and 115 µs for the first two, a pass each over (B, n, 3) and (B, n)
arrays with temporaries; one loop takes a tenth of that."""

from __future__ import annotations

import numpy as np

from .jit_options import jit
from .rows import rows_kernel as _rows

Array = np.ndarray

__all__ = ["saturate_finite", "wrap_angles", "scaled_distances", "desired_velocity"]


@jit
def _saturate_finite(tau_bar, limits, out):  # pragma: no cover - compiled
    channels = limits.shape[0]
    # rows × channels rather than one flat loop with k % channels: an integer division per
    # value cost more than the rest of the loop
    flat_in, flat_out = tau_bar.reshape(-1, channels), out.reshape(-1, channels)
    for r in range(flat_in.shape[0]):
        for c in range(channels):
            x = np.float64(flat_in[r, c])  # exact from float32
            if not np.isfinite(x):
                return r * channels + c
            limit = limits[c]
            # np.maximum(x, -limit) then np.minimum(., limit), for finite x
            if x < -limit:
                x = -limit
            if x > limit:
                x = limit
            flat_out[r, c] = x
    return -1


def saturate_finite(tau_bar: Array, limits: Array) -> tuple[Array, int]:
    """``tau_bar`` (…, C), C-contiguous float32 or float64, clipped to ±``limits`` (C,) per channel
    as float64, and the flat index of its first non-finite value (-1 when all are finite; then
    the output is complete)."""
    out = np.empty(tau_bar.shape)
    return out, _saturate_finite(tau_bar, limits, out)


@_rows(light=True)
def _wrap_angles(lo, hi, angle, out):  # pragma: no cover - compiled
    two_pi = 2.0 * np.pi
    n = angle.shape[1]
    for r in range(lo, hi):
        # A float's % here is Python's (numpy's remainder: the sign of the divisor), a libm fmod
        # of ~8 ns. Inside (0, 2π) after the shift it returns its argument exactly, and headings
        # nearly always are there: a row whose angles all are takes the plain difference, the
        # rest the remainder. (A per-element branch does not save the fmod: the compiler, which
        # knows it has no side effects, computes it on both paths.)
        inside = True
        for c in range(n):
            shifted = angle[r, c] + np.pi
            inside = inside and shifted > 0.0 and shifted < two_pi
            out[r, c] = shifted - np.pi
        if not inside:
            for c in range(n):
                out[r, c] = (angle[r, c] + np.pi) % two_pi - np.pi


def wrap_angles(angle: Array) -> Array:
    """``angle`` (B, n) [rad] wrapped to [−π, π) (reference: ``state.wrap_angle``)."""
    out = np.empty_like(angle)
    _wrap_angles(angle.shape[0], angle, out)
    return out


@_rows(light=True)
def _scaled_distances(lo, hi, nominal, scale, rate, accel, distance, distance_rate, dv_rate):  # pragma: no cover
    for b in range(lo, hi):
        s, sd, sdd = scale[b], rate[b], accel[b]
        growth = sd**2 + s * sdd
        for e in range(nominal.shape[0]):
            d0 = nominal[e]
            distance[b, e] = s * d0
            distance_rate[b, e] = sd * d0
            dv_rate[b, e] = growth * d0**2


def scaled_distances(nominal: Array, scale: Array, rate: Array, accel: Array) -> tuple[Array, Array, Array]:
    """d = s d°, ḋ = ṡ d° and d/dt(d ḋ) = (ṡ² + s s̈) d°², each (B, l), for the nominal distances
    d° (l,) and the scale s, ṡ, s̈ (B,) (reference: ``Guidance.output``'s products: at
    B = 4096 their temporaries took half a millisecond)."""
    B, l = scale.shape[0], nominal.shape[0]
    out = np.empty((B, l)), np.empty((B, l)), np.empty((B, l))
    c = np.ascontiguousarray
    _scaled_distances(B, c(nominal, dtype=np.float64), c(scale), c(rate), c(accel), *out)
    return out


@_rows(light=True)
def _desired_velocity(lo, hi, p_t, v_t, a_t, p, p_dot, gain, per_scene, v_d, v_d_dot):  # pragma: no cover
    for b in range(lo, hi):
        k = gain[b if per_scene else 0]
        for c in range(3):
            v_d[b, c] = v_t[b, c] + k * (p_t[b, c] - p[b, c])
            v_d_dot[b, c] = a_t[b, c] + k * (v_t[b, c] - p_dot[b, c])


def desired_velocity(
    waypoint: Array, waypoint_velocity: Array, waypoint_accel: Array, position: Array, velocity: Array, gain: Array
) -> tuple[Array, Array]:
    """``target.desired_velocity`` for (B, 3) arrays (views of the vehicles' arrays welcome) and
    ``gain`` k_t, (1,) or one per scene (B,): v_d and v̇_d, (B, 3) each. numpy iterates a view's
    rows of three one at a time: at B = 4096 its five products took 0.15 ms a call."""
    B = waypoint.shape[0]
    out = np.empty((B, 3)), np.empty((B, 3))
    _desired_velocity(B, waypoint, waypoint_velocity, waypoint_accel, position, velocity, gain, gain.shape[0] > 1, *out)
    return out
