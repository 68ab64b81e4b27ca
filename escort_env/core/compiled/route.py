"""Kernel of the spiral route's reference (reference: ``guidance.Route.reference``).

At B = 1 the reference's three dozen numpy calls on (1,) arrays took about 35 µs a control
period, a fifth of the closed loop's. The powers x³ and x⁴ of the ramp stay numpy's: its float
power is CPU-dispatched (SIMD on AVX-512), so no compiled ``pow`` gives its bits."""

from __future__ import annotations

import numpy as np

from .jit_options import jit as _jit

Array = np.ndarray

__all__ = ["spiral_reference"]


@_jit
def _spiral(t, x, x3, x4, ramp, tr, phase, w, r, center, climb, rw, neg_rw, neg_rw2, p, v, acc):  # pragma: no cover
    cx, cy, cz = center[0], center[1], center[2]
    for b in range(t.shape[0]):
        if ramp:
            xb = x[b]
            sigma = tr * (x3[b] - 0.5 * x4[b]) if t[b] < tr else t[b] - tr / 2
            speed = 3 * (xb * xb) - 2 * x3[b]
            ramp_accel = 6 * xb * (1 - xb) / tr
        else:
            sigma, speed, ramp_accel = t[b], 1.0, 0.0
        a = phase + w * sigma
        ca, sa = np.cos(a), np.sin(a)
        p[b, 0] = cx + r * ca
        p[b, 1] = cy + r * sa
        p[b, 2] = cz + climb * sigma
        tx, ty, tz = neg_rw * sa, rw * ca, climb
        nx, ny = neg_rw2 * ca, neg_rw2 * sa
        v[b, 0], v[b, 1], v[b, 2] = speed * tx, speed * ty, speed * tz
        s2 = speed * speed
        acc[b, 0] = s2 * nx + ramp_accel * tx
        acc[b, 1] = s2 * ny + ramp_accel * ty
        acc[b, 2] = s2 * 0.0 + ramp_accel * tz


def spiral_reference(route, t: Array) -> tuple[Array, Array, Array]:
    """``Route.reference`` of a spiral route at times t (B,): (p, v, v̇), each (B, 3)."""
    t = np.ascontiguousarray(t, dtype=np.float64)
    tr = float(route.ramp_time)
    ramp = tr > 0
    if ramp:
        x = np.minimum(np.maximum(t / tr, 0.0), 1.0)  # np.clip's values
        x3, x4 = x**3, x**4
    else:
        x = x3 = x4 = t
    r, w = float(route.radius), float(route.angular_rate)
    p, v, acc = (np.empty(t.shape + (3,)) for _ in range(3))
    _spiral(
        t,
        x,
        x3,
        x4,
        ramp,
        tr,
        float(route.phase),
        w,
        r,
        np.asarray(route.center, dtype=np.float64),
        float(route.climb_rate),
        # the reference's scalar products, formed as it forms them: r·w, (−r)·w, (−r)·w²
        r * w,
        -r * w,
        -r * w**2,
        p,
        v,
        acc,
    )
    return p, v, acc
