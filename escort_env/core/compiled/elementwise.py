"""Kernels for two elementwise passes of ``Sim.step`` over every vehicle: the input's check
and saturation, and the heading's wrap (references: ``Sim.validate_input`` with the
``np.minimum(np.maximum(...))`` saturation of ``Sim.step``, and ``state.wrap_angle``). At
B = 1024 numpy took 180 and 115 µs for them, a pass each over (B, n, 3) and (B, n) arrays
with temporaries; one loop takes a tenth of that."""

from __future__ import annotations

import numpy as np

from .switch import jit
from .switch import rows_kernel as _rows

Array = np.ndarray

__all__ = ["saturate_finite", "wrap_angles"]


@jit
def _saturate_finite(tau_bar, limits, out):  # pragma: no cover - compiled
    channels = limits.shape[0]
    # rows × channels rather than one flat loop with k % channels: an integer division per
    # value cost more than the rest of the loop
    flat_in, flat_out = tau_bar.reshape(-1, channels), out.reshape(-1, channels)
    for r in range(flat_in.shape[0]):
        for c in range(channels):
            x = flat_in[r, c]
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
    """``tau_bar`` (…, C) clipped to ±``limits`` (C,) per channel, and the flat index of its
    first non-finite value (-1 when all are finite; then the output is complete)."""
    out = np.empty_like(tau_bar)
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
